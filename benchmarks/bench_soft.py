"""A soft-constraint sweep against its hard-constraint sweep, in the same process (issue 24,
part 3: within 3x).

For each cell, the thesis scenario with the hard constraint (the baseline) and the same
cell with the soft constraint under ``on_solver_failure: stop`` and ``hold`` (double
precision, the default) are swept alternately (``max_angle``, the sweep's own grid and
tolerance, one process, one BLAS thread as the command line runs), ``--rounds`` times;
the medians and the ratios soft/hard are printed and written to
``results/bench_soft.json``. A first untimed round fills the numba cache.

    python benchmarks/bench_soft.py                 # 3 rounds, cells A 8.3 V, A 12 V, B-EKF 8.3 V
    python benchmarks/bench_soft.py --rounds 1 --cells A-8.3
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")  # as the command line runs

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twrctl.analysis.sweep import max_angle  # noqa: E402
from twrctl.io.schema.scenario import apply_override, load, resolved_dict, validate  # noqa: E402
from twrctl.sim.setup import problem_from_scenario  # noqa: E402

TARGET = 3.0
HARD = "scenarios/thesis/twr-ev3-freezing-A-hard-8v3.yaml"
# cell -> overrides of the hard baseline (the soft cell is the same with saturation.kind=soft)
CELLS = {
    "A-8.3": [],
    "A-12": ["saturation.vmax=12"],
    "B-EKF-8.3": ["model=B", "controller.kind=freezing-ekf"],
}


def _problem(sets: list[str]):
    d = resolved_dict(load(ROOT / HARD))
    for s in sets:
        d = apply_override(d, s)
    sc = validate(d, source="bench")
    return problem_from_scenario(sc), sc.sweep


def _sweep(prob, sw) -> tuple[float, float | None]:
    t0 = time.perf_counter()
    res = max_angle(prob, lo=sw.lo, hi=sw.hi, tol=sw.tol, coarse_step=sw.coarse_step, jobs=1)
    return time.perf_counter() - t0, res.max_angle_deg


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--cells", nargs="*", default=list(CELLS))
    a = ap.parse_args(argv)
    out = {}
    for cell in a.cells:
        hard, sw = _problem(CELLS[cell])
        soft, _ = _problem(CELLS[cell] + ["saturation.kind=soft"])
        runs = {"hard": hard, "soft-stop": replace(soft, on_solver_failure="stop"),
                "soft-hold": replace(soft, on_solver_failure="hold")}
        limits = {k: _sweep(p, sw)[1] for k, p in runs.items()}  # warm-up: numba cache
        times: dict[str, list[float]] = {k: [] for k in runs}
        for r in range(a.rounds):
            order = list(runs) if r % 2 == 0 else list(runs)[::-1]  # load hits all alike
            for k in order:
                times[k].append(_sweep(runs[k], sw)[0])
        med = {k: statistics.median(v) for k, v in times.items()}
        out[cell] = {"median_s": med, "max_angle_deg": limits,
                     "ratio_stop": med["soft-stop"] / med["hard"],
                     "ratio_hold": med["soft-hold"] / med["hard"], "rounds": a.rounds}
        print(f"{cell}: hard {med['hard']:.2f} s ({limits['hard']} deg), soft stop "
              f"{med['soft-stop']:.2f} s ({limits['soft-stop']} deg, "
              f"{out[cell]['ratio_stop']:.2f}x), soft hold {med['soft-hold']:.2f} s "
              f"({limits['soft-hold']} deg, {out[cell]['ratio_hold']:.2f}x); target "
              f"<= {TARGET:g}x", flush=True)
    dest = ROOT / "results" / "bench_soft.json"
    dest.parent.mkdir(exist_ok=True)
    dest.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
