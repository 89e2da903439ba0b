"""The soft-limits page's cost per cell, before and after reusing what is exactly known
(issue 24, part 4: ``twrctl reproduce`` within 15 minutes).

Before (issue 24a): per distinct soft cell a full ``stop`` search (the table's own cell,
computed again), a full ``hold`` search and one more ``hold`` run at its first failing
angle (for the reason), plus three probe walks. After: the ``stop`` search is the
table's cached record (0 s here), the ``hold`` search takes the stabilised verdicts of
that ``stop`` search (:class:`twrctl.analysis.soft_limits.Seeded`) and its first failing
run's reason from the run it judged; the walks are unchanged (not timed). Both in the
same process, one BLAS thread, the baseline (before) first; the limits must agree.
Writes ``results/bench_soft_limits.json`` (untracked).

    python benchmarks/bench_soft_limits.py                 # cell: Table 6.1, soft A 8.3 V
    python benchmarks/bench_soft_limits.py --cells 0 1     # soft cells by index
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")  # as the command line runs

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twrctl.analysis import soft_limits  # noqa: E402
from twrctl.analysis.study.run import compute_cell  # noqa: E402
from twrctl.analysis.sweep import max_angle  # noqa: E402
from twrctl.io.schema.scenario import validate  # noqa: E402
from twrctl.sim.engine import simulate  # noqa: E402
from twrctl.sim.setup import problem_from_scenario  # noqa: E402


def _before(cell) -> tuple[float, dict, dict]:
    """24a's per-cell searches: the stop search and the unseeded hold search + rerun."""
    t0 = time.perf_counter()
    stop = compute_cell(cell.resolved, cell.compute)
    t_stop = time.perf_counter() - t0
    sc = validate(cell.resolved, source="bench")
    p = replace(problem_from_scenario(sc), on_solver_failure="hold")
    sw = sc.sweep
    t0 = time.perf_counter()
    res = max_angle(p, lo=sw.lo, hi=sw.hi, tol=sw.tol, coarse_step=sw.coarse_step, jobs=1)
    hold = {"value": res.max_angle_deg, "first_failing": res.first_unstable_deg,
            "runs": len(res.trials)}
    if res.first_unstable_deg is not None:
        r = simulate(p.with_pitch(res.first_unstable_deg), record=False, stop_early=True)
        hold.update(verdict=str(r.verdict.outcome), reason=r.verdict.reason,
                    held_steps=r.metrics.get("held_steps"))
    return t_stop, stop, {**hold, "seconds": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", nargs="*", type=int, default=[0])
    a = ap.parse_args(argv)
    cells = soft_limits.soft_cells()
    out = {}
    for i in a.cells:
        c = cells[i]
        name = f"{c.table} {', '.join(c.labels)}"
        load0 = os.getloadavg()[0]
        t_stop, stop, old = _before(c)
        stable = tuple(x for x, v in stop["trials"] if v == "stabilised")
        new = soft_limits.probe(c.resolved, "hold", 0.0, 1, stable=stable)
        same = all(old.get(k) == new.get(k) for k in
                   ("value", "first_failing", "verdict", "reason", "held_steps"))
        before, after = t_stop + old["seconds"], new["seconds"]
        out[name] = {"before_s": before, "after_s": after, "ratio": after / before,
                     "stop_s": t_stop, "hold_before_s": old["seconds"],
                     "stop_deg": stop["value"], "hold_deg": new["value"],
                     "runs_before": old["runs"] + 1, "runs_after": new["runs"],
                     "seeded": new["seeded"], "identical": same,
                     "load_before": load0, "load_after": os.getloadavg()[0]}
        print(f"{name}: before {before:.1f} s (stop {t_stop:.1f} + hold {old['seconds']:.1f}),"
              f" after {after:.1f} s (hold seeded with {new['seeded']} verdicts, "
              f"{new['runs']} runs), {after / before:.2f}x; stop {stop['value']}, hold "
              f"{new['value']} deg; identical: {same}; load {load0:.1f} -> "
              f"{os.getloadavg()[0]:.1f}", flush=True)
        if not same:
            print(f"  DIFFERENT: before {old}, after {new}", flush=True)
    dest = ROOT / "results" / "bench_soft_limits.json"
    dest.parent.mkdir(exist_ok=True)
    dest.write_text(json.dumps(out, indent=2) + "\n")
    return 0 if all(v["identical"] for v in out.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
