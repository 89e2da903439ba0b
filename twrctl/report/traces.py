"""Traces: the thesis's 2x3 panel (Figs. 6.34-6.37) of one or several simulations.

Takes trace paths, dicts as :func:`twrctl.io.hdf5.trace.read_trace` returns them, or
simulation results (``problem.system``, ``t``, ``x``, ``u_cmd``, ``u``, ``verdict``).
"""
from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np

from ..io.schema.plants import EV3_BATTERY_V, figure_facts, is_fixed_gain
from .figures import new_figure, save_figure, suptitle

#: points per line in trace plots (min/max decimation keeps every peak)
MAX_POINTS = 6000


def _as_trace(item) -> dict:
    """A trace dict (as :func:`twrctl.io.hdf5.trace.read_trace` returns) from a path or result."""
    if isinstance(item, (str, Path)):
        from ..io.hdf5.trace import read_trace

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
    return is_fixed_gain(kind)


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
    return figure_facts(system).panels


def plot_traces(paths_or_traces, out_png, labels=None, title: str | None = None) -> Path:
    """The 2x3 panel of Figs. 6.34-6.37 for one or several traces, in degrees.

    Linear controllers (LQR, LQG) are drawn dashed as in the thesis; x6 of a
    soft-constrained run gets its own panel on a symmetric-log axis.
    """
    return save_figure(traces_figure(paths_or_traces, labels, title), out_png)


def traces_figure(paths_or_traces, labels=None, title: str | None = None):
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
    facts = figure_facts(system)
    n6 = None if facts.x6 is None else facts.x6 + 1  # columns with the input state x6
    has_x6 = n6 is not None and any(tr["x"].shape[1] >= n6 for tr in traces)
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
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=c, ls="--" if _is_linear(tr) else "-", lw=1.5)
               for tr, c in zip(traces, colours)]
    ncol = min(4, len(labels))
    chars = max(16, int(fig.get_figwidth() * 72 / (0.6 * 9) / ncol) - 8)
    fig.legend(handles, [textwrap.fill(lab, chars) for lab in labels],
               loc="outside lower center", ncol=ncol, fontsize=9, frameon=False)
    plant = facts.title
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
    return EV3_BATTERY_V
