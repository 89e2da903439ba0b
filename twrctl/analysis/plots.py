"""Pictures: traces (the thesis's 2x3 panel), controllability maps, sweeps (matplotlib, Agg).

Every function takes data and an output path and writes one picture atomically,
in the format the path's suffix names (``.png``, ``.pdf``, ``.svg``; anything else
is refused before any work, see :func:`figure_format`). No global pyplot state is
touched (figures are built on their own Agg canvas), so they are safe in workers
and tests. Legends sit outside the data areas and titles are wrapped to at most
two lines (:func:`fit_text`), so neither covers data nor runs off the figure.
"""
from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import matplotlib
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..io.atomic import atomic_path
from ..models import registry
from ..models.kinds import KINDS, fixed_gain
from . import ctrb as cm

DPI = 110
matplotlib.rcParams["text.parse_math"] = False  # names and labels are user text, not TeX
#: longest axis drawn cell by cell; finer maps are shown by blocks (worst cell wins)
MAX_CELLS_PER_AXIS = 1000
#: points per line in trace plots (min/max decimation keeps every peak)
MAX_POINTS = 6000

CLASS_COLOURS = {"full": "#e6e6e6", "numerical": "#f0a030", "structural": "#b2182b",
                 "exact": "#542788", "undefined": "#000000"}
#: display order when several cells share one pixel block (worst first)
_SEVERITY = np.array([0, 1, 3, 2, 4])  # full, numerical, structural, exact, undefined
OUTCOME_COLOURS = {"stabilised": "#1a9850", "not settled": "#fdae61", "diverged": "#d73027",
                   "controller failure": "#542788"}


#: picture formats by suffix (matplotlib's names)
FIGURE_FORMATS = {".png": "png", ".pdf": "pdf", ".svg": "svg"}


class FigureFormatError(ValueError):
    """A picture path whose suffix names no supported format."""


def figure_format(path) -> str:
    """``"png"``, ``"pdf"`` or ``"svg"`` from the path's suffix; FigureFormatError else."""
    suffix = Path(path).suffix.lower()
    if suffix not in FIGURE_FORMATS:
        raise FigureFormatError(
            f"{path}: cannot tell the picture format from the suffix {suffix or '(none)'!r}; "
            f"use {', '.join(FIGURE_FORMATS)}")
    return FIGURE_FORMATS[suffix]


def new_figure(w: float, h: float) -> Figure:
    """A figure on its own Agg canvas with constrained layout (legends outside the axes
    get room)."""
    fig = Figure(figsize=(w, h), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path, dpi: int = DPI) -> Path:
    """Write ``fig`` atomically in the format of ``path``'s suffix."""
    path = Path(path)
    fmt = figure_format(path)
    with atomic_path(path, suffix=f".{fmt}.tmp") as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi)
    return path


def fit_text(text: str, width_in: float, fontsize: float, max_lines: int = 2) -> str:
    """``text`` wrapped to a width of ``width_in`` inches at ``fontsize`` points, at most
    ``max_lines`` lines (the rest is cut with an ellipsis)."""
    chars = max(20, int(width_in * 72 / (0.58 * fontsize)))
    lines = [ln for part in str(text).split("\n")
             for ln in (textwrap.wrap(part, chars) or [""])]
    if len(lines) > max_lines:
        lines = lines[:max_lines]
        lines[-1] = textwrap.shorten(lines[-1] + " ...", chars - 1, placeholder="") + "\u2026"
    return "\n".join(lines)


def suptitle(fig: Figure, text: str, fontsize: float = 11) -> None:
    """The figure's title, wrapped to its width, at most two lines."""
    fig.suptitle(fit_text(text, fig.get_figwidth() * 0.95, fontsize), fontsize=fontsize)


def footnote(fig: Figure, text: str, fontsize: float = 9) -> None:
    """Secondary information below the axes (at most two lines)."""
    fig.supxlabel(fit_text(text, fig.get_figwidth() * 0.95, fontsize), fontsize=fontsize)


def legend_below(axp, handles=None, ncol: int = 3, fontsize: float = 8, **kw):
    """An axes legend under its axes, never over its data; labels are wrapped so the
    legend is no wider than its axes."""
    if handles is None:
        handles, labels = axp.get_legend_handles_labels()
    else:
        labels = [h.get_label() for h in handles]
    ncol = max(1, min(ncol, len(labels)))
    width_in = axp.get_position().width * axp.figure.get_figwidth()
    chars = max(12, int(width_in * 72 / (0.6 * fontsize) / ncol) - 4)
    labels = [textwrap.fill(str(lab), chars) for lab in labels]
    return axp.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0),
                      frameon=False, borderaxespad=kw.pop("borderaxespad", 5.0), ncol=ncol,
                      fontsize=fontsize, **kw)


def legend_right(axp, **kw):
    """An axes legend to the right of its axes, never over its data."""
    kw.setdefault("fontsize", 8)
    return axp.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                      **kw)


# ------------------------------------------------------------------ maps

def _rank_cmap(n: int):
    from matplotlib import colormaps

    base = colormaps["viridis"].resampled(n)
    return ListedColormap([base(i) for i in range(n)]), BoundaryNorm(np.arange(0.5, n + 1),
                                                                      n)


def _class_cmap():
    return (ListedColormap([CLASS_COLOURS[c] for c in cm.CLASS_NAMES]),
            BoundaryNorm(np.arange(-0.5, len(cm.CLASS_NAMES)), len(cm.CLASS_NAMES)))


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


def _label(ax: cm.Axis, system: str) -> str:
    return f"{cm.axis_label(system, ax.name)} [{ax.units}]"


def _panel(fig, axp, xa: cm.Axis, ya: cm.Axis, field2d: np.ndarray, kind: str,
           spec: cm.MapSpec, title: str):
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
        cmap, norm = _class_cmap()
        axp.pcolormesh(xe, ye, z, cmap=cmap, norm=norm, rasterized=True)
        present = sorted(set(np.unique(z).astype(int)))
        handles = [Patch(facecolor=CLASS_COLOURS[cm.CLASS_NAMES[i]], edgecolor="k",
                         label=cm.CLASS_NAMES[i]) for i in present]
        legend_below(axp, handles=handles, title="rank loss", title_fontsize=8,
                     ncol=len(handles))
    axp.set_xlabel(_label(xa, spec.system))
    axp.set_ylabel(_label(ya, spec.system))
    axp.set_title(title, fontsize=10)
    axp.ticklabel_format(axis="both", style="sci", scilimits=(-3, 4), useMathText=True)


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


def _section(result: cm.MapResult, fixed: str):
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


def plot_map(result: cm.MapResult, out_png, title: str | None = None) -> Path:
    """Rank, sigma ratio and loss-of-rank class of a map; a trajectory when overlaid."""
    return save_figure(map_figure(result, title), out_png)


def map_figure(result: cm.MapResult, title: str | None = None) -> Figure:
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


def _volume(ax3, result: cm.MapResult):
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


def _class_bars(axp, result: cm.MapResult):
    counts = result.counts()
    names = [n for n in cm.CLASS_NAMES if counts[n] or n in ("full", "numerical")]
    total = sum(counts.values())
    vals = [100.0 * counts[n] / total for n in names]
    axp.barh(names, vals, color=[CLASS_COLOURS[n] for n in names], edgecolor="k")
    for i, v in enumerate(vals):
        axp.text(v + 1, i, f"{v:.1f} %", va="center", fontsize=9)
    axp.set_xlim(0, 115)
    axp.invert_yaxis()
    axp.set_xlabel("share of grid cells [%]")
    axp.set_title("why rank is lost (exact arithmetic)", fontsize=10)


# ------------------------------------------------------------------ traces

def _as_trace(item) -> dict:
    """A trace dict (as :func:`twrctl.io.trace.read_trace` returns) from a path or result."""
    if isinstance(item, (str, Path)):
        from ..io.trace import read_trace

        tr = read_trace(item)
        tr.setdefault("path", str(item))
        return tr
    if isinstance(item, dict):
        return item
    if hasattr(item, "verdict") and hasattr(item, "x"):  # a SimResult
        return {"system": item.problem.system, "time": item.t, "x": item.x,
                "u_cmd": item.u_cmd, "u": item.u,
                "attrs": {"verdict": item.verdict.outcome}}
    raise TypeError(f"cannot plot {type(item).__name__}: give a trace path, a dict from "
                    "read_trace or a SimResult")


def _default_label(tr: dict, i: int) -> str:
    sc = tr.get("scenario") or {}
    base = sc.get("name") or (Path(tr["path"]).stem if tr.get("path") else f"trace {i + 1}")
    verdict = str(tr.get("attrs", {}).get("verdict", ""))
    return base if verdict in ("", "stabilised") else f"{base} ({verdict})"


def _initial_pitch(tr: dict) -> float | None:
    pitch = ((tr.get("scenario") or {}).get("initial") or {}).get("pitch")
    return None if pitch is None else float(pitch)


def _is_linear(tr: dict) -> bool:
    kind = ((tr.get("scenario") or {}).get("controller") or {}).get("kind", "")
    return kind in KINDS and fixed_gain(kind)


def decimate(t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS):
    """Keep the min and max of each bucket so that no peak disappears from a plot."""
    n = len(t)
    if n <= max_points:
        return t, y
    buckets = max_points // 2
    edges = np.linspace(0, n, buckets + 1).astype(int)
    idx = []
    for a, b in zip(edges[:-1], edges[1:]):
        if b <= a:
            continue
        seg = y[a:b]
        if not np.isfinite(seg).any():
            idx.append(a)
            continue
        i, j = a + int(np.nanargmin(seg)), a + int(np.nanargmax(seg))
        idx.extend(sorted((i, j)))
    idx = np.unique(np.asarray(idx + [n - 1]))
    return t[idx], y[idx]


def _panels(system: str):
    """(title, unit, column or key, scale) of the panels, in the thesis's order for its
    plants (the plant registry's trace panels)."""
    return registry.get(system).trace_panels()


def plot_traces(paths_or_traces, out_png, labels=None, title: str | None = None) -> Path:
    """The 2x3 panel of Figs. 6.34-6.37 for one or several traces, in degrees.

    Linear controllers (LQR, LQG) are drawn dashed as in the thesis; x6 of a
    soft-constrained run gets its own panel on a symmetric-log axis.
    """
    return save_figure(traces_figure(paths_or_traces, labels, title), out_png)


def traces_figure(paths_or_traces, labels=None, title: str | None = None) -> Figure:
    """The figure of :func:`plot_traces` (paths, read_trace dicts or SimResults)."""
    items = list(paths_or_traces) if isinstance(paths_or_traces, (list, tuple)) else \
        [paths_or_traces]
    if not items:
        raise ValueError("no traces to plot")
    traces = [_as_trace(it) for it in items]
    systems = {tr["system"] for tr in traces}
    if len(systems) > 1:
        raise ValueError(f"cannot overlay traces of different plants: {', '.join(sorted(systems))}")
    system = systems.pop()
    if labels is not None and len(labels) != len(traces):
        raise ValueError(f"{len(labels)} labels for {len(traces)} traces")
    pitches = {_initial_pitch(tr) for tr in traces}
    same = len(pitches) == 1 and None not in pitches
    if labels is None:
        labels = [_default_label(tr, i) for i, tr in enumerate(traces)]
        if not same:
            labels = [lab if _initial_pitch(tr) is None else
                      f"{lab}, x3(0) = {_initial_pitch(tr):g} deg"
                      for lab, tr in zip(labels, traces)]
    labels = list(labels)
    pl = registry.get(system)
    n6 = pl.n_states + 1  # the soft constraint's input state x6
    has_x6 = pl.has(registry.SOFT) and any(tr["x"].shape[1] >= n6 for tr in traces)
    fig = new_figure(16, 9.5 if has_x6 else 7.5)
    if has_x6:
        gs = fig.add_gridspec(3, 3, height_ratios=[1, 1, 0.8])
        axs = [fig.add_subplot(gs[r, c]) for r in range(2) for c in range(3)]
        ax6 = fig.add_subplot(gs[2, :])
    else:
        ncol = max(1, math.ceil(len(_panels(system)) / 2))
        axs = list(np.atleast_1d(fig.subplots(2, ncol)).ravel())
        ax6 = None
    colours = [f"C{i % 10}" for i in range(len(traces))]
    for tr, lab, col in zip(traces, labels, colours):
        ls = "--" if _is_linear(tr) else "-"
        t = np.asarray(tr["time"], float)
        for axp, (name, unit, key, scale) in zip(axs, _panels(system)):
            y = (np.asarray(tr[key])[:, 0] if isinstance(key, str)
                 else np.asarray(tr["x"])[:, key]) * scale
            axp.plot(*decimate(t, y), ls=ls, color=col, lw=1.2, label=lab)
        if ax6 is not None and tr["x"].shape[1] >= n6:
            ax6.plot(*decimate(t, np.asarray(tr["x"])[:, n6 - 1]), ls=ls, color=col, lw=1.2,
                     label=lab)
    for axp in axs[len(_panels(system)):]:
        axp.set_visible(False)
    for axp, (name, unit, _, _) in zip(axs, _panels(system)):
        axp.set_title(name, fontsize=10)
        axp.set_ylabel(f"{name.split()[0]} [{unit}]")
        axp.set_xlabel("time [s]")
        axp.grid(True, alpha=0.3)
    if ax6 is not None:
        vmax = _trace_vmax(traces)
        ax6.set_yscale("symlog", linthresh=vmax)
        ax6.axhline(vmax, color="grey", lw=0.8, ls=":")
        ax6.axhline(-vmax, color="grey", lw=0.8, ls=":")
        ax6.set_title(f"x6 soft-constraint state (symmetric log, linear within +-{vmax:g} V)",
                      fontsize=10)
        ax6.set_ylabel("x6 [V]")
        ax6.set_xlabel("time [s]")
        ax6.grid(True, alpha=0.3)
    handles = [Line2D([], [], color=c, ls="--" if _is_linear(tr) else "-", lw=1.5)
               for tr, c in zip(traces, colours)]
    ncol = min(4, len(labels))
    chars = max(16, int(fig.get_figwidth() * 72 / (0.6 * 9) / ncol) - 8)
    fig.legend(handles, [textwrap.fill(lab, chars) for lab in labels],
               loc="outside lower center", ncol=ncol, fontsize=9, frameon=False)
    plant = pl.title
    if same:
        plant += f" from an initial pitch of {pitches.pop():g} deg"
    suptitle(fig, title or plant + (f", {len(traces)} traces" if len(traces) > 1 else ""),
             fontsize=12)
    return fig


def _trace_vmax(traces) -> float:
    for tr in traces:
        sat = (tr.get("scenario") or {}).get("saturation") or {}
        if sat.get("vmax"):
            return float(sat["vmax"])
    return 8.3


# ------------------------------------------------------------------ sweeps

def plot_sweep(sweep_result, out_png, title: str | None = None) -> Path:
    """Every tried initial pitch: verdict against angle, and the order they were tried."""
    return save_figure(sweep_figure(sweep_result, title), out_png)


def sweep_figure(sweep_result, title: str | None = None) -> Figure:
    """The figure of :func:`plot_sweep`."""
    trials = list(sweep_result.trials)
    outcomes = [o for o in OUTCOME_COLOURS if any(t.outcome == o for t in trials)]
    outcomes += sorted({t.outcome for t in trials} - set(outcomes))
    row = {o: i for i, o in enumerate(outcomes)}
    fig = new_figure(14, 4.8)
    a1, a2 = fig.subplots(1, 2, width_ratios=[1.6, 1])
    for phase, marker in (("coarse", "o"), ("bisect", "^")):
        sel = [t for t in trials if t.phase == phase]
        if not sel:
            continue
        a1.scatter([t.angle_deg for t in sel], [row[t.outcome] for t in sel], marker=marker,
                   s=46, c=[OUTCOME_COLOURS.get(t.outcome, "k") for t in sel],
                   edgecolors="k", linewidths=0.5, zorder=3)
        a1.plot([], [], ls="none", marker=marker, mfc="lightgrey", mec="k",
                label=f"{phase} ({len(sel)} runs)")
    a1.set_yticks(range(len(outcomes)), outcomes)
    a1.set_ylim(-0.6, len(outcomes) - 0.4)
    a1.set_xlabel("initial pitch [deg]")
    a1.set_title("verdict of every tried angle", fontsize=10)
    a1.grid(True, axis="x", alpha=0.3)
    order = np.arange(1, len(trials) + 1)
    a2.scatter(order, [t.angle_deg for t in trials], s=30, zorder=3,
               c=[OUTCOME_COLOURS.get(t.outcome, "k") for t in trials], edgecolors="k",
               linewidths=0.5)
    a2.plot(order, [t.angle_deg for t in trials], color="grey", lw=0.6)
    a2.set_xlabel("run number (order tried)")
    a2.set_ylabel("initial pitch [deg]")
    a2.set_title("search: coarse scan, then bisection", fontsize=10)
    a2.grid(True, alpha=0.3)
    mx, fu = sweep_result.max_angle_deg, sweep_result.first_unstable_deg
    for axp, vertical in ((a1, True), (a2, False)):
        line = axp.axvline if vertical else axp.axhline
        if mx is not None:
            line(mx, color=OUTCOME_COLOURS["stabilised"], lw=1.5,
                 label=f"max stabilised {mx:g} deg")
        if fu is not None:
            line(fu, color=OUTCOME_COLOURS["diverged"], lw=1.2, ls="--",
                 label=f"first failure {fu:g} deg")
    legend_below(a1)
    head = title or "maximum stabilisable initial pitch"
    res = "none (the lowest angle fails)" if mx is None else f"{mx:g} deg"
    note = f"\n{sweep_result.note}" if getattr(sweep_result, "note", "") else ""
    suptitle(fig, f"{head}: {res} (resolution {sweep_result.tol:g} deg){note}")
    return fig
