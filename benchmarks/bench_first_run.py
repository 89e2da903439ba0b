"""The first run a newcomer meets: the quick start's main command from an empty numba cache.

Each trial points ``NUMBA_CACHE_DIR`` at a new folder (as after ``pip install``) and
runs ``python -m twrctl sweep-angle scenarios/thesis/twr-ev3-freezing-A.yaml`` in a
fresh process: the wall time to its answer, the CPU time of the process (user + sys,
the honest figure on a loaded machine), the estimate the announce line gave, each
kernel's compile time (from its progress lines) and the cache entries written. Runs on
that cache give the warm command, timed in pairs with the import floor
(``python -c "import numpy, scipy.linalg, numba, h5py, pydantic"``).

Per-step speed is measured in the same run, in fresh processes on the same machine, for
this tree and for the engine before issue 16 (``--against``, a git revision exported
with ``git archive``; its kernels are compiled once into a cache kept in
``~/.cache/twrctl-bench``), as ratios to the naive per-step scipy loop of
``bench_engine.py``:

    python benchmarks/bench_first_run.py              # 2 cold trials, speed x2 rounds
    python benchmarks/bench_first_run.py --quick      # 1 cold trial, 1 round
    python benchmarks/bench_first_run.py --speed-only --rounds 6 --against main
                                                      # per-step speed only

Writes ``results/bench_first_run.json``.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = "scenarios/thesis/twr-ev3-freezing-A.yaml"
BEFORE = "23fc907"  # the engine before issue 16 (issue 17's extended precision merged)
FLOOR = "import numpy, scipy.linalg, numba, h5py, pydantic"
PATHS = ("freezing A 30 deg, no trace", "freezing A 30 deg, recorded trace",
         "freezing A 87.2 deg, no trace", "LQR 30 deg, no trace",
         "soft freezing A 10 deg, no trace", "freezing + EKF A 30 deg, no trace")


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_command(cache: Path, out: Path) -> dict:
    """The main command in a fresh process on the given numba cache."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    cpu0, t0 = _child_cpu(), time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "twrctl", "sweep-angle", SCENARIO, "-o",
                        str(out)], cwd=ROOT, env=env, capture_output=True, text=True,
                       check=True)
    wall, cpu = time.perf_counter() - t0, _child_cpu() - cpu0
    kernels = {m[0]: float(m[1]) for m in
               re.findall(r"\] (.+): compiled in ([\d.]+) s", p.stderr)}
    est = re.search(r"about (\d+) s on this machine", p.stderr)
    answer = re.search(r"maximum stabilisable initial pitch: (\S+)", p.stdout)
    return {"wall_s": wall, "cpu_s": cpu, "kernels_s": kernels,
            "estimate_s": float(est[1]) if est else None,
            "answer_deg": answer[1] if answer else None,
            "cache_entries": len(list(cache.rglob("*.nbc")))}


def step_times() -> dict:
    """Seconds per step of each path (best of 5, process CPU time) and a hash of each
    recorded run's states and gains, with the twrctl on sys.path (a child process per
    tree): equal hashes mean the two trees compute the same numbers, bit for bit."""

    from twrctl.analysis.parallel import single_blas_thread
    from twrctl.io.schema.scenario import load
    from twrctl.sim.engine import simulate
    from twrctl.sim.setup import problem_from_scenario
    single_blas_thread()
    sc = ROOT / "scenarios" / "thesis"

    def prob(name, pitch):
        return problem_from_scenario(load(sc / f"{name}.yaml")).with_pitch(pitch)

    frz, lqr = prob("twr-ev3-freezing-A", 30), prob("twr-ev3-lqr", 30)
    soft, ekf = prob("twr-ev3-freezing-A-soft-8v3", 10), prob("twr-ev3-freezing-ekf-A", 30)
    cases = [(frz, False), (frz, True), (frz.with_pitch(87.2), False), (lqr, False),
             (soft, False), (ekf, False)]
    out, prints = {}, {}
    for name, (p, rec) in zip(PATHS, cases):
        r = simulate(p)  # compile / load; its trajectory and gains, as a fingerprint
        prints[name] = hashlib.sha256(r.x.tobytes() + r.K.tobytes()).hexdigest()[:16]
        best = float("inf")
        for _ in range(5):
            t0 = time.process_time()
            simulate(p, record=rec)
            best = min(best, time.process_time() - t0)
        out[name] = best / p.n_steps
    return {"s_per_step": out, "fingerprint": prints}


def _tree(rev: str) -> Path:
    """The source tree of a git revision, exported once (with its numba cache)."""
    rev = subprocess.run(["git", "rev-parse", "--short", rev], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout.strip()  # a branch moves: its commit
    dest = Path.home() / ".cache" / "twrctl-bench" / rev
    if not (dest / "twrctl").is_dir():
        dest.mkdir(parents=True, exist_ok=True)
        arch = subprocess.run(["git", "archive", rev], cwd=ROOT, capture_output=True,
                              check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=arch, check=True)
    return dest


def timed_in(tree: Path, cache: Path) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(tree),
           "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    p = subprocess.run([sys.executable, __file__, "--steps-only"], env=env, cwd=tree,
                       capture_output=True, text=True, check=True)
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--against", default=BEFORE, help="git revision to compare speed with")
    ap.add_argument("--steps-only", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--speed-only", action="store_true",
                    help="only the per-step speed against --against (no cold runs)")
    ap.add_argument("--rounds", type=int, default=None, help="alternating speed rounds")
    args = ap.parse_args()
    if args.steps_only:
        print(json.dumps(step_times()))
        return
    trials = 0 if args.speed_only else 1 if args.quick else 2
    rounds = args.rounds or (1 if args.quick else 2)
    res = {"scenario": SCENARIO, "cold": [], "warm_wall_s": None}
    if args.speed_only:
        _speed(args, rounds, res)
        return
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(trials):
            cache = Path(tmp) / f"numba-{k}"
            res["cold"].append(run_command(cache, Path(tmp) / "s.json"))
            c = res["cold"][-1]
            print(f"cold {k + 1}: first answer ({c['answer_deg']} deg) in {c['wall_s']:.1f} s "
                  f"wall, {c['cpu_s']:.1f} s CPU; announced about {c['estimate_s']} s; "
                  f"{c['cache_entries']} cache entries; per kernel: "
                  + ", ".join(f"{n} {s:.1f} s" for n, s in c["kernels_s"].items()))
        warm = run_command(Path(tmp) / "numba-0", Path(tmp) / "s.json")
        res["warm_wall_s"] = warm["wall_s"]
        print(f"warm: {warm['wall_s']:.2f} s wall, {warm['cpu_s']:.2f} s CPU")
        floor, cmd = [], []
        for _ in range(3 if args.quick else 7):  # pairwise: the load hits both alike
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", FLOOR], check=True)
            floor.append(time.perf_counter() - t0)
            cmd.append(run_command(Path(tmp) / "numba-0", Path(tmp) / "s.json")["wall_s"])
        f, c = statistics.median(floor), statistics.median(cmd)
        res.update(import_floor_s=floor, warm_command_s=cmd)
        print(f"warm command {c:.2f} s vs import floor ({FLOOR!r}) {f:.2f} s wall, medians "
              f"of {len(cmd)} pairs: {c / f:.2f}x")

    _speed(args, rounds, res)


def _speed(args, rounds: int, res: dict) -> None:
    """Per-step speed of this tree and of ``args.against``, alternating fresh processes."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    sys.path.insert(0, str(ROOT))
    from bench_engine import naive_freezing_steps, single_blas_thread

    from twrctl.io.schema.scenario import load
    from twrctl.sim.setup import problem_from_scenario
    single_blas_thread()
    frz = problem_from_scenario(load(ROOT / SCENARIO)).with_pitch(30)
    old_tree = _tree(args.against)
    best = {"this tree": {}, args.against: {}}
    naive = float("inf")
    prints = {}
    for _ in range(rounds):  # alternate the trees: the machine's load hits both alike
        naive = min(naive, naive_freezing_steps(frz, 1500))
        for label, tree, cache in (("this tree", ROOT, ROOT / ".bench-numba-cache"),
                                   (args.against, old_tree, old_tree / ".numba-cache")):
            got = timed_in(tree, cache)
            prints[label] = got["fingerprint"]
            for name, sec in got["s_per_step"].items():
                best[label][name] = min(best[label].get(name, float("inf")), sec)
    print(f"naive per-step scipy loop (freezing A): {1 / naive:,.0f} steps/s")
    print(f"{'path':40s} {'x naive, now':>13s} {'x naive, ' + args.against:>16s} "
          f"{'now / before':>13s}  same numbers")
    res["per_step"] = []
    for name in PATHS:
        a, b = best["this tree"][name], best[args.against][name]
        same = prints["this tree"][name] == prints[args.against][name]
        print(f"{name:40s} {naive / a:13,.0f} {naive / b:16,.0f} {b / a:13.2f}  "
              f"{'yes' if same else 'NO'}")
        res["per_step"].append({"path": name, "s_per_step": a, "before_s_per_step": b,
                                "ratio_to_naive": naive / a, "speed_vs_before": b / a,
                                "bit_identical": same})
    if args.speed_only:  # (the full run's record is not overwritten by a part of it)
        return
    (ROOT / "results").mkdir(exist_ok=True)
    (ROOT / "results" / "bench_first_run.json").write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
