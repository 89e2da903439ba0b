"""Controllability / observability maps: rank, sigma ratio, why rank is lost; a trajectory.

Takes a map result (``spec``, ``axes``, ``data``, ``overlay``, ``counts()``, as
:mod:`twrctl.analysis.ctrb` returns or :func:`twrctl.analysis.ctrb.read_map` reads);
2-D maps in three panels, 3-D maps as a volume with sections.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..io.hdf5.maps import CLASS_NAMES, axis_label
from .figures import footnote, legend_below, new_figure, save_figure, suptitle

#: longest axis drawn cell by cell; finer maps are shown by blocks (worst cell wins)
MAX_CELLS_PER_AXIS = 1000

CLASS_COLOURS = {"full": "#e6e6e6", "numerical": "#f0a030", "structural": "#b2182b",
                 "exact": "#542788", "undefined": "#000000"}
#: display order when several cells share one pixel block (worst first)
_SEVERITY = np.array([0, 1, 3, 2, 4])  # full, numerical, structural, exact, undefined


def _rank_cmap(n: int):
    from matplotlib import colormaps
    from matplotlib.colors import BoundaryNorm, ListedColormap

    base = colormaps["viridis"].resampled(n)
    return ListedColormap([base(i) for i in range(n)]), BoundaryNorm(np.arange(0.5, n + 1),
                                                                      n)


def _class_cmap():
    from matplotlib.colors import BoundaryNorm, ListedColormap

    return (ListedColormap([CLASS_COLOURS[c] for c in CLASS_NAMES]),
            BoundaryNorm(np.arange(-0.5, len(CLASS_NAMES)), len(CLASS_NAMES)))


def _coarsen(a: np.ndarray, how: str) -> np.ndarray:
    """Shrink a 2-D field to at most MAX_CELLS_PER_AXIS per axis keeping the worst cell."""
    for axis in range(2):
        n = a.shape[axis]
        if n <= MAX_CELLS_PER_AXIS:
            continue
        k = math.ceil(n / MAX_CELLS_PER_AXIS)
        starts = np.arange(0, n, k)
        if how == "class":
            sev = np.minimum.reduceat(-_SEVERITY[a.astype(int)], starts, axis=axis)
            a = np.argsort(_SEVERITY)[-sev]
        else:
            a = np.fmin.reduceat(a, starts, axis=axis)
    return a


def _coarse_axis(v: np.ndarray) -> np.ndarray:
    if len(v) <= MAX_CELLS_PER_AXIS:
        return v
    k = math.ceil(len(v) / MAX_CELLS_PER_AXIS)
    return v[::k]


def _edges(v: np.ndarray) -> np.ndarray:
    """Cell edges around grid values (a single value gets a unit-wide cell)."""
    if len(v) == 1:
        half = max(abs(v[0]) * 1e-3, 0.5)
        return np.array([v[0] - half, v[0] + half])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def _log_ratio(r: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log10(np.where(r > 0, r, 1e-300))


def _label(ax, system: str | None = None) -> str:
    return f"{axis_label(system, ax.name)} [{ax.units}]"


def _panel(fig, axp, xa, ya, field2d: np.ndarray, kind: str,
           spec, title: str):
    """One heat map (field2d indexed [x, y]) with a colour bar."""
    x, y = _coarse_axis(xa.values()), _coarse_axis(ya.values())
    xe, ye = _edges(x), _edges(y)
    how = "class" if kind == "class" else "min"
    z = _coarsen(field2d, how).T
    if kind == "rank":
        cmap, norm = _rank_cmap(spec.n_states)
        im = axp.pcolormesh(xe, ye, np.where(z < 1, np.nan, z), cmap=cmap, norm=norm,
                            rasterized=True)
        cb = fig.colorbar(im, ax=axp, ticks=range(1, spec.n_states + 1))
        cb.set_label(f"rank (full = {spec.n_states})")
    elif kind == "ratio":
        lz = _log_ratio(z)
        finite = lz[np.isfinite(lz) & (lz > -300)]
        lo = max(float(finite.min()) if finite.size else -20.0, -40.0)
        hi = float(finite.max()) if finite.size else 0.0
        im = axp.pcolormesh(xe, ye, np.clip(lz, lo, None), cmap="magma", vmin=lo,
                            vmax=max(hi, lo + 1), rasterized=True)
        cb = fig.colorbar(im, ax=axp)
        cb.set_label("log10(sigma_min / sigma_max)")
        tol = math.log10(spec.relative_tolerance())
        cb.ax.axhline(tol, color="cyan", lw=2)
        if len(x) > 1 and len(y) > 1 and lo < tol < hi:
            axp.contour(x, y, lz, levels=[tol], colors="cyan", linewidths=1.2)
        axp.plot([], [], color="cyan", label=f"tolerance {spec.relative_tolerance():.2g}")
        legend_below(axp)
    else:
        from matplotlib.patches import Patch

        cmap, norm = _class_cmap()
        axp.pcolormesh(xe, ye, z, cmap=cmap, norm=norm, rasterized=True)
        present = sorted(set(np.unique(z).astype(int)))
        handles = [Patch(facecolor=CLASS_COLOURS[CLASS_NAMES[i]], edgecolor="k",
                         label=CLASS_NAMES[i]) for i in present]
        legend_below(axp, handles=handles, title="rank loss", title_fontsize=8,
                     ncol=len(handles))
    axp.set_xlabel(_label(xa, spec.system))
    axp.set_ylabel(_label(ya, spec.system))
    axp.set_title(title, fontsize=10)
    # plain tick text: figures draw with TeX parsing off (user text), so no mathtext here
    axp.ticklabel_format(axis="both", style="sci", scilimits=(-3, 4), useMathText=False)


def _draw_path(axp, xs, ys, deficient=None):
    """A trajectory in red stars (the thesis's style); the view stays on the map."""
    if xs is None:
        return
    xlim, ylim = axp.get_xlim(), axp.get_ylim()
    step = max(1, len(xs) // 1500)
    axp.plot(xs, ys, color="red", lw=0.8, alpha=0.8)
    axp.plot(xs[::step], ys[::step], ls="none", marker="*", ms=4, color="red",
             label="trajectory")
    if deficient is not None and deficient.any():
        axp.plot(xs[deficient][::step], ys[deficient][::step], ls="none", marker="x", ms=5,
                 color="cyan", label="sample rank deficient")
    axp.plot(xs[:1], ys[:1], marker="o", ms=7, mfc="white", mec="red", ls="none",
             label="start")
    axp.set_xlim(xlim)
    axp.set_ylim(ylim)


def _section(result, fixed: str):
    """2-D slice of a 3-D map through the grid value of ``fixed`` nearest 0."""
    names = [a.name for a in result.axes]
    k = names.index(fixed)
    ax = result.axes[k]
    i = int(np.argmin(np.abs(ax.values())))
    keep = [a for a in result.axes if a.name != fixed]
    sl = [slice(None)] * 3
    sl[k] = i
    data = {name: v[tuple(sl)] for name, v in result.data.items()}
    return keep, data, f"{fixed} = {ax.values()[i]:.3g} {ax.units}"


def plot_map(result, out_png, title: str | None = None) -> Path:
    """Rank, sigma ratio and loss-of-rank class of a map; a trajectory when overlaid."""
    return save_figure(map_figure(result, title), out_png)


def map_figure(result, title: str | None = None):
    """The figure of :func:`plot_map`: 2-D maps in three panels, 3-D as volume + sections."""
    ov = result.overlay
    spec = result.spec
    head = title or spec.describe()
    if result.spec.dims == 2:
        fig = new_figure(18, 5.6)
        axs = fig.subplots(1, 3)
        xa, ya = result.axes
        d = result.data
        _panel(fig, axs[0], xa, ya, d["rank"], "rank", spec,
               "(a) rank, MATLAB rule")
        _panel(fig, axs[1], xa, ya, d["sigma_ratio"], "ratio", spec,
               "(b) degree of controllability" if spec.kind == "ctrb"
               else "(b) degree of observability")
        _panel(fig, axs[2], xa, ya, d["cls"], "class", spec,
               "(c) why rank is lost (exact arithmetic)")
        if ov is not None:
            for a in axs:
                _draw_path(a, ov["coords"][0], ov["coords"][1], ov.get("deficient"))
            legend_below(axs[0])
    else:
        fig = new_figure(22, 10)
        axs = fig.subplots(2, 4)
        fig.delaxes(axs[0, 0])
        vol = fig.add_subplot(2, 4, 1, projection="3d")
        _volume(vol, result)
        _class_bars(axs[1, 0], result)
        names = ["x3", "x4", "x6"]
        for col, fixed in enumerate(("x4", "x3", "x6"), start=1):
            keep, data, where = _section(result, fixed)
            _panel(fig, axs[0, col], keep[0], keep[1], data["rank"], "rank", spec,
                   f"rank at {where}")
            _panel(fig, axs[1, col], keep[0], keep[1], data["sigma_ratio"], "ratio", spec,
                   f"sigma ratio at {where}")
            if ov is not None:
                c = dict(zip(names, ov["coords"]))
                for row in (0, 1):
                    _draw_path(axs[row, col], c[keep[0].name], c[keep[1].name])
    foot = f"tolerance: {spec.tolerance_rule()}"
    if ov is not None:
        foot = (f"trajectory {ov.get('label', '')}: {100 * ov['fraction_deficient']:.1f} % of "
                f"{ov['inside']} samples in rank-deficient cells"
                + (f" ({ov['outside']} outside the map)" if ov["outside"] else "")
                + "; " + foot)
    suptitle(fig, head)
    footnote(fig, foot)
    return fig


def _volume(ax3, result):
    """The three faces of the (x3, x4, x6) cube facing the viewer, coloured by rank."""
    spec = result.spec
    cmap, norm = _rank_cmap(spec.n_states)
    a3, a4, a6 = result.axes
    rank = result.data["rank"]
    sub = [slice(None, None, max(1, math.ceil(a.n / 60))) for a in result.axes]
    v3, v4, v6 = (a.values()[s] for a, s in zip(result.axes, sub))
    r = rank[tuple(sub)]

    def face(u, v, colour, place):
        U, V = np.meshgrid(u, v, indexing="ij")
        X, Y, Z = place(U, V)
        ax3.plot_surface(X, Y, Z, facecolors=cmap(norm(colour)), shade=False, rstride=1,
                         cstride=1, linewidth=0, antialiased=False)

    face(v3, v4, r[:, :, -1], lambda U, V: (U, V, np.full_like(U, v6[-1])))  # top
    face(v3, v6, r[:, 0, :], lambda U, V: (U, np.full_like(U, v4[0]), V))  # front
    face(v4, v6, r[-1, :, :], lambda U, V: (np.full_like(U, v3[-1]), U, V))  # side
    ov = result.overlay
    if ov is not None:
        ax3.plot(*ov["coords"], color="red", lw=1)
    from matplotlib.patches import Patch
    from matplotlib.ticker import MaxNLocator

    for axis, a in ((ax3.xaxis, a3), (ax3.yaxis, a4), (ax3.zaxis, a6)):
        axis.set_major_locator(MaxNLocator(4))
        axis.set_tick_params(labelsize=7)
        axis.set_label_text(f"{a.name} [{a.units}]", fontsize=8)
    ax3.set_title("rank on the faces of the grid", fontsize=10)
    ax3.view_init(elev=25, azim=-60)
    handles = [Patch(facecolor=cmap(norm(i)), label=f"rank {i}")
               for i in sorted(set(np.unique(rank).astype(int)) - {-1})]
    legend_below(ax3, handles=handles, fontsize=7)


def _class_bars(axp, result):
    counts = result.counts()
    names = [n for n in CLASS_NAMES if counts[n] or n in ("full", "numerical")]
    total = sum(counts.values())
    vals = [100.0 * counts[n] / total for n in names]
    axp.barh(names, vals, color=[CLASS_COLOURS[n] for n in names], edgecolor="k")
    for i, v in enumerate(vals):
        axp.text(v + 1, i, f"{v:.1f} %", va="center", fontsize=9)
    axp.set_xlim(0, 115)
    axp.invert_yaxis()
    axp.set_xlabel("share of grid cells [%]")
    axp.set_title("why rank is lost (exact arithmetic)", fontsize=10)
