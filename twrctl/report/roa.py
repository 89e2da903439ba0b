"""A region of attraction: the first map's verdicts as coloured cells, every map's boundary.

Takes region-of-attraction maps (``name``, ``pitch_deg``, ``rate_deg_s``,
``verdict`` codes, the resolved ``scenario`` dict and ``contours()``, as
:mod:`twrctl.analysis.roa` computes them) and the names and colours of the codes.
"""
from __future__ import annotations

from pathlib import Path

from .figures import fit_text, legend_below, new_figure, save_figure


def saturation_text(scenario: dict) -> str:
    """"hard 8.3 V", "no input constraint" ... from a resolved scenario."""
    sat = scenario.get("saturation") or {}
    if sat.get("kind", "none") == "none":
        return "no input constraint"
    from ..io.schema.plants import input_unit
    unit = input_unit(scenario.get("plant", {}).get("system"))
    vmax = sat.get("vmax")
    return f"{sat['kind']} {vmax:g} {unit}" if vmax is not None else f"{sat['kind']} (motor's limit)"


def plot_roa(path, maps, names: dict[int, str], colours: dict[int, str],
             title: str | None = None) -> Path:
    """Write :func:`roa_figure` to ``path`` (format from the suffix)."""
    return save_figure(roa_figure(maps, names, colours, title), path)


def roa_figure(maps, names: dict[int, str], colours: dict[int, str],
               title: str | None = None):
    """The first map's verdicts (code -> ``names``/``colours``, the stabilised code 0) as
    cells, each map's boundary on top; legend below the map, title at most two lines."""
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    m0 = maps[0]
    order = sorted(colours)
    fig = new_figure(7.5, 6.6)  # first: it sets matplotlib up
    cmap = ListedColormap([colours[c] for c in order])
    norm = BoundaryNorm([c - 0.5 for c in order] + [order[-1] + 0.5], cmap.N)
    ax = fig.subplots()
    ax.pcolormesh(m0.pitch_deg, m0.rate_deg_s, m0.verdict, cmap=cmap, norm=norm,
                  shading="nearest", alpha=0.85)
    handles = [Patch(color=colours[c], label=f"{names[c]} ({m0.name})" if c == 0
                     else names[c]) for c in order if (m0.verdict == c).any()]
    styles = ["k-", "b--", "m-.", "c:"]
    for k, m in enumerate(maps):
        lines = m.contours()
        for c, line in enumerate(lines):
            ax.plot(line[:, 0], line[:, 1], styles[k % len(styles)], lw=2,
                    label=f"boundary: {m.name}, {saturation_text(m.scenario)}"
                    if c == 0 else None)
        if not lines:
            ax.plot([], [], styles[k % len(styles)], lw=2,
                    label=f"boundary: {m.name} (none inside the grid)")
    ax.set_xlabel("initial pitch x3(0) [deg]")
    ax.set_ylabel("initial pitch rate x4(0) [deg/s]")
    ax.set_title(fit_text(title or f"Region of attraction: {m0.name}, "
                          f"{saturation_text(m0.scenario)}", fig.get_figwidth() * 0.85, 10),
                 fontsize=10)
    line_handles, _ = ax.get_legend_handles_labels()
    legend_below(ax, handles=handles + line_handles, fontsize=7, ncol=2)
    return fig
