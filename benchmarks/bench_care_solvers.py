"""The CARE solvers of one step, per call, in one run: numpy's candidate
(``care.care_eig``, what the engine offers the tracker when it asks for a starting
solution), numpy's certified solution (``care.care_fast``: candidate, exact
Newton-Kleinman, Lyapunov certificate; what the designs use) and scipy's
``solve_continuous_are`` (``care.care``, the reference), on the freezing scenario's SDC
models of both plants; and what importing scipy.linalg costs a fresh process that has
NumPy and numba loaded (what the warm path no longer pays for its CAREs). ``--warm N``:
also ``twrctl simulate`` of freezing Model A (no trace, numba cache filled) in fresh
processes, N rounds, alternately in this tree and in the tree of ``--against`` (a git
revision, exported to ``~/.cache/twrctl-bench``), with the scipy modules each loaded:
medians and their ratio.

    python benchmarks/bench_care_solvers.py [--repeat 200] [--warm 7 [--against main]]
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twrctl.analysis.parallel import single_blas_thread  # noqa: E402
from twrctl.control import care as C  # noqa: E402
from twrctl.io.schema.scenario import load  # noqa: E402
from twrctl.sim.setup import problem_from_scenario  # noqa: E402

THESIS = ROOT / "scenarios" / "thesis"
CASES = {"twr-ev3-freezing-A.yaml": [(0, 0), (30, -100), (87.2, 0)],
         "cartpole-freezing.yaml": [(0, 0), (45, 50), (80.5, 0)]}


def per_call(fn, repeat: int) -> float:
    """Median seconds of one call over ``repeat`` calls (after one warm-up call)."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def sdc_at(prob, pitch_deg: float, rate_deg_s: float):
    """The design model's A(x), B(x) at this pitch and pitch rate, every other state 0."""
    x = np.zeros(prob.plant.n_states)
    x[[prob.plant.pitch, prob.plant.rate]] = np.radians([pitch_deg, rate_deg_s])
    return prob.sdc(x)


def import_cost(rounds: int = 5) -> float:
    """Median seconds of ``import scipy.linalg`` in fresh processes with NumPy and numba
    already imported."""
    code = ("import time, numpy, numba; t = time.perf_counter(); import scipy.linalg; "
            "print(time.perf_counter() - t)")
    out = [float(subprocess.run([sys.executable, "-c", code], capture_output=True,
                                text=True, check=True).stdout) for _ in range(rounds)]
    return statistics.median(out)


_RUN = ("import sys, time; t = time.perf_counter()\n"
        "from twrctl.cli.app import run_app\n"
        "code = run_app(['--quiet', 'simulate', {scenario!r}, '--no-trace'])\n"
        "print(time.perf_counter() - t, code, len([m for m in sys.modules if m.startswith('scipy')]))")


def warm_pair(rounds: int, against: str) -> list[tuple[float, int]]:
    """(median wall seconds from interpreter start to the result, scipy modules loaded)
    of the freezing Model A simulate, in fresh processes, in this tree and in the tree of
    git revision ``against``, alternately."""
    from bench_first_run import _tree  # noqa: PLC2701  (the benchmarks' one tree export)
    scenario = str(THESIS / "twr-ev3-freezing-A.yaml")
    code = _RUN.format(scenario=scenario)
    trees = (ROOT, _tree(against))
    envs = [{**os.environ, "PYTHONPATH": str(tree)} for tree in trees]
    for tree, env in zip(trees, envs):  # fill each tree's numba cache (untimed)
        subprocess.run([sys.executable, "-c", code], env=env, cwd=tree, capture_output=True,
                       check=True)
    times: list[list[float]] = [[], []]
    mods = [0, 0]
    for r in range(rounds):
        for k in ((0, 1) if r % 2 == 0 else (1, 0)):
            t0 = time.perf_counter()
            out = subprocess.run([sys.executable, "-c", code], capture_output=True,
                                 text=True, check=True, env=envs[k], cwd=trees[k]).stdout.split()
            assert out[-2] == "0", out
            times[k].append(time.perf_counter() - t0)
            mods[k] = int(out[-1])
    return [(statistics.median(times[k]), mods[k]) for k in range(2)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=200)
    ap.add_argument("--warm", type=int, default=0, metavar="ROUNDS")
    ap.add_argument("--against", default="main", help="git revision to compare --warm with")
    args = ap.parse_args()
    single_blas_thread()  # as the command line and the pool workers run
    print(f"{'model':34s} {'care_eig':>10s} {'care_fast':>10s} {'scipy care':>11s}  "
          f"scipy / fast   |P_fast - P_scipy| / |P|")
    for name, states in CASES.items():
        prob = problem_from_scenario(load(THESIS / name))
        Q, R = prob.Q, prob.R
        for pitch, rate in states:
            A, B = sdc_at(prob, pitch, rate)
            G = C.gram(B, R)
            t_eig = per_call(lambda: C.care_eig(A, G, Q), args.repeat)
            t_fast = per_call(lambda: C.care_fast(A, B, Q, R), args.repeat)
            t_ref = per_call(lambda: C.care(A, B, Q, R), args.repeat)
            ref = C.care(A, B, Q, R)
            rel = np.abs(C.care_fast(A, B, Q, R) - ref).max() / np.abs(ref).max()
            label = f"{prob.plant.short} {pitch:g} deg, {rate:g} deg/s"
            print(f"{label:34s} {t_eig * 1e6:8.1f}us {t_fast * 1e6:8.1f}us "
                  f"{t_ref * 1e6:9.1f}us  {t_ref / t_fast:8.2f}x      {rel:.1e}")
    print(f"import scipy.linalg in a fresh process (NumPy and numba loaded): "
          f"{import_cost() * 1e3:.0f} ms (median of 5)")
    if args.warm:
        (new, n_new), (old, n_old) = warm_pair(args.warm, args.against)
        print(f"twrctl simulate freezing A --no-trace, fresh processes, median of "
              f"{args.warm}: this tree {new:.3f} s ({n_new} scipy modules), {args.against} "
              f"{old:.3f} s ({n_old} scipy modules): new / old {new / old:.2f}x")


if __name__ == "__main__":
    main()
