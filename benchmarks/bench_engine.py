"""Engine benchmarks: steps per second of each path, as ratios to a naive baseline.

The baseline is measured in the same process on the same scenario: the thesis's
algorithm written the obvious way, a Python loop that builds A(x), B(x) with
NumPy and calls scipy's ``solve_continuous_are`` at every step (Euler, dt =
1e-4). Each engine path is then timed on a full 10 s run. Run:

    python benchmarks/bench_engine.py            # all paths + sweeps
    python benchmarks/bench_engine.py --quick    # fewer repeats, no thesis-set sweep

Prints a table and writes ``results/benchmarks.json``.
"""
from __future__ import annotations

import argparse
import glob
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import scipy.linalg

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twrctl.analysis.parallel import default_jobs, shutdown_pool  # noqa: E402
from twrctl.analysis.sweep import max_angle  # noqa: E402
from twrctl.io.scenario import load  # noqa: E402
from twrctl.models import twr  # noqa: E402
from twrctl.sim.engine import simulate  # noqa: E402
from twrctl.sim.setup import problem_from_scenario  # noqa: E402

SC = ROOT / "scenarios" / "thesis"


def naive_freezing_steps(problem, n_steps: int) -> float:
    """Seconds per step of the naive per-step scipy loop (the named baseline)."""
    c = problem.design_const
    Q, R = problem.Q, problem.R
    Rinv = np.linalg.inv(R)
    x = problem.x0.copy()
    t0 = time.perf_counter()
    for _ in range(n_steps):
        A, B = twr.sdc_matrices(x, c, problem.form, problem.switch_deg)
        P = scipy.linalg.solve_continuous_are(A, B, Q, R)
        K = Rinv @ B.T @ P
        u = -K @ x
        x = x + problem.dt * twr.dynamics(x, u, problem.plant_const)
    return (time.perf_counter() - t0) / n_steps


def best_of(fn, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--naive-steps", type=int, default=3000)
    args = ap.parse_args()
    reps = 2 if args.quick else 5

    frz = problem_from_scenario(load(SC / "twr-ev3-freezing-A.yaml")).with_pitch(30)
    lqr = problem_from_scenario(load(SC / "twr-ev3-lqr.yaml")).with_pitch(30)
    simulate(frz.with_pitch(5))  # compile outside the timings
    naive = naive_freezing_steps(frz, args.naive_steps)
    rows = [("naive: Python loop + scipy CARE every step (baseline)", naive)]
    n = frz.n_steps
    rows.append(("freezing A, scipy path (reference, 2,000 steps)",
                 best_of(lambda: simulate(_short(frz, 2000, "scipy"), record=False), 1) / 2000))
    rows.append(("freezing A, fast path, recorded trace",
                 best_of(lambda: simulate(frz), reps) / n))
    rows.append(("freezing A, fast path, no trace",
                 best_of(lambda: simulate(frz, record=False), reps) / n))
    rows.append(("freezing A at 87.2 deg (violent), fast path",
                 best_of(lambda: simulate(frz.with_pitch(87.2), record=False), reps) / n))
    rows.append(("LQR (fixed gain), recorded trace", best_of(lambda: simulate(lqr), reps) / n))

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}")
    print(f"{'path':58s} {'steps/s':>12s} {'x naive':>9s}")
    out = {"machine": platform.platform(), "cores": os.cpu_count(), "paths": []}
    for name, sec in rows:
        print(f"{name:58s} {1 / sec:12,.0f} {naive / sec:9.1f}")
        out["paths"].append({"path": name, "steps_per_s": 1 / sec, "ratio_to_naive": naive / sec})

    jobs = default_jobs()
    t0 = time.perf_counter()
    res = max_angle(frz, jobs=jobs)
    t_sweep = time.perf_counter() - t0
    print(f"sweep-angle freezing Model A: {res.max_angle_deg} deg in {t_sweep:.2f} s wall "
          f"({len(res.trials)} runs, {jobs} jobs)")
    out["sweep_freezing_A_s"] = t_sweep
    core = ["twr-ev3-lqr", "twr-ev3-lqr-hard-8v3", "twr-ev3-freezing-A", "twr-ev3-freezing-B",
            "twr-ev3-freezing-AB", "twr-ev3-freezing-A-hard-8v3", "twr-ec60-lqr-hard-48v",
            "twr-ec60-freezing-hard-48v", "cartpole-lqr", "cartpole-freezing"]
    probs = [problem_from_scenario(load(SC / f"{n}.yaml")) for n in core]
    t0 = time.perf_counter()
    got = [max_angle(pr, jobs=jobs).max_angle_deg for pr in probs]
    t_core = time.perf_counter() - t0
    print(f"the {len(core)} cases of the core table (issue 2) swept in {t_core:.1f} s wall: "
          f"{dict(zip(core, got))}")
    out["sweep_core_s"] = t_core
    if not args.quick:
        t0 = time.perf_counter()
        got = {}
        for f in sorted(glob.glob(str(SC / "*.yaml"))):
            sc = load(f)
            got[Path(f).stem] = max_angle(problem_from_scenario(sc), jobs=jobs).max_angle_deg
        t_all = time.perf_counter() - t0
        print(f"all {len(got)} thesis scenarios swept in {t_all:.1f} s wall: {got}")
        out["sweep_all_thesis_s"] = t_all
        out["sweep_all_thesis"] = got
    shutdown_pool()
    (ROOT / "results").mkdir(exist_ok=True)
    (ROOT / "results" / "benchmarks.json").write_text(json.dumps(out, indent=2))


def _short(problem, steps, solver):
    from dataclasses import replace
    return replace(problem, duration=steps * problem.dt, solver=solver,
                   criterion=replace(problem.criterion, window=steps * problem.dt / 2))


if __name__ == "__main__":
    main()
