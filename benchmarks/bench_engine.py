"""Engine benchmarks: steps per second of each path, as ratios to a naive baseline.

The baseline is measured in the same process on the same scenario: the thesis's
algorithm written the obvious way, a Python loop that builds A(x), B(x) with
NumPy and calls scipy's ``solve_continuous_are`` at every step (Euler, dt =
1e-4). Each engine path is then timed on a full 10 s run. The soft constraint, the
freezing + EKF loop and the iteration scheme have their own baselines (the first row
of their group): the same naive loop with the soft constraint's two CAREs, the
engine's scipy path on the EKF scenario, and the iteration's inner step in NumPy.
Run:

    python benchmarks/bench_engine.py            # all paths + sweeps
    python benchmarks/bench_engine.py --quick    # fewer repeats, no thesis-set sweep

Prints a table and writes ``results/benchmarks.json``. The sweep timings are
in-process (kernels already loaded) and, for the target of issue 5, the wall time
of the command itself (``python -m twrctl sweep-angle ...``: interpreter start,
imports, numba's start-up and the sweep) in fresh processes.
"""
from __future__ import annotations

import argparse
import glob
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import scipy.linalg

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twrctl.analysis.parallel import default_jobs, shutdown_pool, single_blas_thread  # noqa: E402
from twrctl.analysis.sweep import max_angle  # noqa: E402
from twrctl.io.schema.scenario import load  # noqa: E402
from twrctl.models import cartpole, soft, twr  # noqa: E402
from twrctl.sim.engine import simulate  # noqa: E402
from twrctl.sim.iteration import simulate_iteration  # noqa: E402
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


def naive_soft_steps(problem, n_steps: int) -> float:
    """The same naive loop for the soft constraint: the 6-state augmented CARE and the
    thesis's K5-helper CARE (phi = clamp(x6)) with scipy at every step."""
    c, Q, R11, vmax = problem.design_const, problem.Q, float(np.atleast_2d(problem.R)[0, 0]), \
        problem.vmax
    Ra = problem.soft.Ra
    x = np.zeros(6)
    x[:5] = problem.x0[:5]
    t0 = time.perf_counter()
    for _ in range(n_steps):
        A, B = twr.sdc_matrices(x[:5], c, problem.form, problem.switch_deg)
        gains = []
        for variant in ("sine", "clamp"):
            Aa, Ba = soft.augmented(A, B, x[5], vmax, variant)
            Qa, Raa = soft.augmented_weights(Q, R11, x[5], vmax, variant, Ra)
            gains.append((Ba.T @ scipy.linalg.solve_continuous_are(Aa, Ba, Qa, Raa)) / Ra)
        K = gains[0][0].copy()
        K[4] = gains[1][0][4]  # K5 from the helper CARE (A.6.11)
        w = -K @ x
        v = soft.phi(x[5], vmax, soft.PHI_SINE)
        xn = x.copy()
        xn[:5] = x[:5] + problem.dt * twr.dynamics(x[:5], np.array([v, v]), problem.plant_const)
        xn[5] = x[5] + problem.dt * w
        x = xn
    return (time.perf_counter() - t0) / n_steps


def naive_iteration_steps(problem, n_steps: int) -> float:
    """The iteration scheme's inner step written the obvious way (Python + NumPy): A, B
    frozen on the previous iterate, P marched forward (A.6.8), the state stepped."""
    c, Q, F = problem.design_const, problem.Q, problem.iteration.F
    Rinv = 1.0 / float(np.atleast_2d(problem.R)[0, 0])
    x, P, dt = problem.x0.copy(), F.copy(), problem.dt
    prev = np.tile(x, (n_steps + 1, 1))  # the previous iterate (here: the first, frozen at x0)
    t0 = time.perf_counter()
    for i in range(n_steps):
        A, B = cartpole.sdc_matrices(prev[i], c)
        P = P + dt * (Q + P @ A + A.T @ P - (P @ B) @ (B.T @ P) * Rinv)
        u = -(Rinv * B.T @ P) @ x
        x = x + dt * (A @ x + B @ u)
    return (time.perf_counter() - t0) / n_steps


def cli_sweep_wall(scenario: Path, repeats: int) -> list[float]:
    """Wall time of ``python -m twrctl sweep-angle <scenario>`` in fresh processes."""
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "twrctl", "sweep-angle", str(scenario),
                            "-o", str(Path(tmp) / "s.json"), "--json"], check=True,
                           capture_output=True, cwd=ROOT)
            out.append(time.perf_counter() - t0)
    return out


def cpu_name() -> str:
    """The processor's model name (Linux), else the machine type."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"{line.split(':', 1)[1].strip()} ({platform.machine()})"
    except OSError:
        pass
    return platform.processor() or platform.machine()


def best_of(fn, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    single_blas_thread()  # as the CLI runs: the baseline's small LAPACK calls gain nothing
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--naive-steps", type=int, default=3000)
    args = ap.parse_args()
    reps = 2 if args.quick else 5

    frz = problem_from_scenario(load(SC / "twr-ev3-freezing-A.yaml")).with_pitch(30)
    lqr = problem_from_scenario(load(SC / "twr-ev3-lqr.yaml")).with_pitch(30)
    sft = problem_from_scenario(load(SC / "twr-ev3-freezing-A-soft-8v3.yaml")).with_pitch(10)
    simulate(frz.with_pitch(5))  # compile outside the timings
    simulate(sft.with_pitch(5))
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
    rows.append(("LQR (fixed gain), no trace",
                 best_of(lambda: simulate(lqr, record=False), reps) / n))
    naive_soft = naive_soft_steps(sft, max(200, args.naive_steps // 6))
    soft_rows = [("naive soft: 6-state CARE + K5-helper CARE with scipy (baseline)", naive_soft),
                 ("soft freezing A at 10 deg, fast path, no trace",
                  best_of(lambda: simulate(sft, record=False), reps) / sft.n_steps)]
    # freezing + EKF: the control CARE and the filter's CARE at every step; baseline: the
    # engine's scipy path on the same scenario (scipy for both)
    ekf = problem_from_scenario(load(SC / "twr-ev3-freezing-ekf-A.yaml")).with_pitch(30)
    simulate(ekf.with_pitch(5))
    ekf_rows = [("freezing + EKF A, scipy path (both CAREs; baseline, 2,000 steps)",
                 best_of(lambda: simulate(_short(ekf, 2000, "scipy"), record=False), 1) / 2000),
                ("freezing + EKF A, fast path, no trace",
                 best_of(lambda: simulate(ekf, record=False), reps) / ekf.n_steps)]
    # the iteration scheme (cart-pole): per LTV step of an iteration (40 x 200,000 per run)
    itp = problem_from_scenario(load(SC / "cartpole-iteration.yaml"))
    simulate_iteration(replace(itp, duration=0.01), record=False)
    it_steps = itp.n_steps * itp.iteration.n_iter
    it_rows = [("naive iteration step: Python + NumPy (baseline)",
                naive_iteration_steps(itp, args.naive_steps * 5)),
               ("iteration scheme at 60 deg, compiled, 40 iterations, no trace",
                best_of(lambda: simulate_iteration(itp, record=False), 2) / it_steps)]

    print(f"machine: {cpu_name()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"{'path':66s} {'steps/s':>12s} {'x naive':>9s}")
    out = {"machine": platform.platform(), "cpu": cpu_name(), "cores": os.cpu_count(),
           "paths": []}
    for group in (rows, soft_rows, ekf_rows, it_rows):
        base = group[0][1]
        for name, sec in group:
            print(f"{name:66s} {1 / sec:12,.0f} {base / sec:9.1f}")
            out["paths"].append({"path": name, "steps_per_s": 1 / sec,
                                 "ratio_to_naive": base / sec})

    jobs = default_jobs()
    t0 = time.perf_counter()
    res = max_angle(frz, jobs=jobs)
    t_sweep = time.perf_counter() - t0
    print(f"sweep-angle freezing Model A: {res.max_angle_deg} deg in {t_sweep:.2f} s wall "
          f"({len(res.trials)} runs, {jobs} jobs)")
    out["sweep_freezing_A_s"] = t_sweep
    walls = cli_sweep_wall(SC / "twr-ev3-freezing-A.yaml", 3 if args.quick else 7)
    print(f"twrctl sweep-angle twr-ev3-freezing-A.yaml, whole command, fresh processes: "
          f"median {statistics.median(walls):.2f} s, best {min(walls):.2f} s, "
          f"worst {max(walls):.2f} s wall ({len(walls)} runs)")
    out["cli_sweep_freezing_A_s"] = walls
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
    return replace(problem, duration=steps * problem.dt, solver=solver,
                   criterion=replace(problem.criterion, window=steps * problem.dt / 2))


if __name__ == "__main__":
    main()
