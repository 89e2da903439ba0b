"""Check a table against a design: is it made for it, and how far is a lookup from exact.

:func:`check_table` refuses a table made for another design or grid (one rule
for the simulator and ``deploy``); :func:`interpolation_error` measures the
worst nearest / bilinear lookup error at the grid's midpoints.
"""
from __future__ import annotations

import numpy as np

from . import build
from .design import Design, design_sha256, plant_of
from .lookups import lookup
from .table import LookupTable, LutError, grid_axis


def interpolation_error(table: LookupTable, problem: Design, what: str | None = None) -> dict:
    """Worst lookup error against exact values at the midpoints of the grid.

    The midpoints are every point of the half-step grid that is not a node (cell
    centres and edge midpoints). Per gain: the largest absolute error, the same
    as a percentage of the gain's largest magnitude in the table, and where.
    """
    what = what or table.meta.get("what", "gains")
    lo3, hi3, st3 = table.axis("x3")
    lo4, hi4, st4 = table.axis("x4")
    f3 = grid_axis(lo3, hi3, st3 / 2)
    f4 = grid_axis(lo4, hi4, st4 / 2)
    exact, failed = build.exact_values(problem, f3, f4, what)
    g = table.gains.shape[2]
    exact = exact[:, :, :g]
    mid = np.ones(exact.shape[:2], bool)
    mid[::2, ::2] = False
    for (i, j) in failed:
        mid[i, j] = False
    X3, X4 = np.meshgrid(f3, f4, indexing="ij")
    scale = np.nanmax(np.abs(table.gains), axis=(0, 1))
    units = table.meta.get("units") or {}
    out = {"points": int(mid.sum()), "skipped_points": len(failed), "gains": table.gain_names}
    for method in ("nearest", "bilinear"):
        approx = lookup(table, X3[mid], X4[mid], method)
        err = np.abs(approx - exact[mid])
        worst = np.nanargmax(np.where(np.isfinite(err), err, -1), axis=0)
        out[method] = [
            {"gain": table.gain_names[k], "units": units.get(table.gain_names[k], ""),
             "max_abs_si": float(err[worst[k], k]),
             "max_rel_pct": float(100 * err[worst[k], k] / scale[k]) if scale[k] else 0.0,
             "x3_deg": float(X3[mid][worst[k]]), "x4_deg_s": float(X4[mid][worst[k]])}
            for k in range(g)]
    return out


def check_table(table: LookupTable, problem: Design, *, grid=None, what: str = "gains",
                source: str | None = None) -> None:
    """Refuse a table that was not made for this design (or this grid)."""
    def bad(msg: str, fld: str | None = None):
        raise LutError(msg, source=source, field=fld)

    sysname = table.meta.get("system")
    if sysname not in (None, problem.system):
        bad(f"the table is for system {sysname!r}, the scenario simulates {problem.system!r}",
            "system")
    ng = table.gains.shape[2]
    plant = plant_of(problem)
    nv = plant.measured
    want = (nv, nv + 1) if what == "gains" and plant.integral is not None else (nv,)
    if ng not in want:
        bad(f"the table has {ng} gains per cell ({', '.join(table.gain_names)}); this "
            f"controller needs {' or '.join(map(str, want))}", "gains")
    if what == "gains" and not all(n.startswith("K") for n in table.gain_names):
        bad(f"the table holds {', '.join(table.gain_names)}, not feedback gains K", "gains")
    if grid is not None:
        for name, (lo, hi, step) in zip(("x3", "x4"), grid):
            tlo, thi, tst = table.axis(name)
            if not np.allclose([tlo, thi, tst], [lo, hi, step], rtol=0, atol=1e-9):
                bad(f"the table's {name} grid is {tlo:g}:{thi:g}:{tst:g}, the scenario's "
                    f"implementation.grid.{name} is {lo:g}:{hi:g}:{step:g}", "grid")
    h = table.meta.get("scenario_sha256")
    if h:
        if h != design_sha256(problem, what):
            dT = problem.design_period_s if problem.design == "discrete" else None
            have = {"design": "continuous", "design_period_s": None,  # older tables
                    **{k: v for k, v in table.meta.items() if v is not None}}
            want = {"model": problem.form, "controller": problem.controller}
            if what == "gains":
                want.update(design=problem.design, design_period_s=dT)
            diffs = [f"{k} {have[k]!r} (scenario: {v!r})" for k, v in want.items()
                     if k in have and have[k] != v]
            why = "; ".join(diffs) if diffs else "the design parameters, Q or R differ"
            bad(f"the table was built for another design ({why}); rebuild it with "
                "`twrctl lut` for this scenario", "scenario_sha256")
        return
    # no design checksum (thesis CSV layout): check the upright cell against the design
    i = int(np.argmin(np.abs(table.x3_deg)))
    j = int(np.argmin(np.abs(table.x4_deg_s)))
    exact, _ = build.exact_values(problem, table.x3_deg[i:i + 1], table.x4_deg_s[j:j + 1], what)
    got, ref = table.gains[i, j, :4], exact[0, 0, :4]
    if not np.allclose(got, ref, rtol=0.01, atol=0.01 * np.abs(ref).max()):
        bad(f"the table carries no design checksum and its upright cell {np.round(got, 4)} "
            f"differs from this design's gains {np.round(ref, 4)} by more than 1%", "table")
