"""The maximum-angle search: the verdict of every tried initial pitch, and their order."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures import legend_below, new_figure, save_figure, suptitle

OUTCOME_COLOURS = {"stabilised": "#1a9850", "not settled": "#fdae61", "diverged": "#d73027",
                   "controller failure": "#542788", "estimator failure": "#ff7f00"}


def plot_sweep(sweep_result, out_png, title: str | None = None) -> Path:
    """Every tried initial pitch: verdict against angle, and the order they were tried."""
    return save_figure(sweep_figure(sweep_result, title), out_png)


def sweep_figure(sweep_result, title: str | None = None):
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
