"""The warm command against the import floor, measured in pairs (issue 16, item 2).

The quick start's main command on a filled numba cache,
``python -m twrctl sweep-angle scenarios/thesis/twr-ev3-freezing-A.yaml``, and the
import floor, ``python -c "import numpy, scipy.linalg, numba, h5py, pydantic"``, run
alternately in fresh processes (the order swapped every round, so the machine's load
hits both alike), with the same command at ``-j 1`` (in this process) and ``-j 2`` (this
process and one worker), searching 0 to 0.2 deg (one run: everything but the search),
and with numba's standard cache load (``TWRCTL_NUMBA_FAST_LOAD=0``: what ``twrctl.jit``
saves) as further contenders; medians of ``--rounds`` (at least 7) each, and the ratio.
Then where the rest goes: the command's stages timed in one fresh process (numpy, numba
and pydantic, twrctl's imports, scenario -> problem with the first kernel load, the
search; and whether the floor's scipy and h5py were loaded at all), and ``python -X
importtime`` of the command at ``-j 1`` (one thread): its imports that the floor does not
make, largest first, each with the module that pulled it in.

    python benchmarks/bench_warm.py                # 7 rounds
    python benchmarks/bench_warm.py --rounds 11
    python benchmarks/bench_warm.py --others       # and the other warm commands

``--others`` then times the other commands a user runs warm, each against the floor in
the same alternating rounds: ``simulate`` writing its HDF5 trace, ``simulate --no-trace``,
``lut``, ``design``, and ``sweep-angle`` of the LQR, hard-saturation and Model B scenarios.

Both sides run with Python's bytecode cache, as after an install (twrctl's modules are
compiled first, as pip compiles the floor's; without it each process compiles twrctl's
sources again, about 50 ms here).

Writes ``results/bench_warm.json``. Target (issue 16): the command within 1.5x the floor.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = "scenarios/thesis/twr-ev3-freezing-A.yaml"
FLOOR = "import numpy, scipy.linalg, numba, h5py, pydantic"
TARGET = 1.5

STAGES = r"""
import json, os, sys, time
t = [time.perf_counter()]
def lap():
    t.append(time.perf_counter())
    return t[-1] - t[-2]
for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(v, "1")   # as the command line does
import numpy, numba, pydantic
out = {"numpy_numba_pydantic_imports_s": lap()}
import twrctl.cli.app, twrctl.cli.sweep_cmd
from twrctl.analysis.sweep import max_angle
from twrctl.io.schema.scenario import load
from twrctl.sim.setup import problem_from_scenario
out["twrctl_imports_s"] = lap()
sc = load(sys.argv[1], [])
problem = problem_from_scenario(sc, source=sys.argv[1])
out["problem_s"] = lap()
kw = dict(lo=sc.sweep.lo, hi=sc.sweep.hi, tol=sc.sweep.tol, coarse_step=sc.sweep.coarse_step)
res = max_angle(problem, jobs=1, **kw)
out["search_j1_s"] = lap()
out["runs"] = len(res.trials)
out["scipy_h5py_loaded"] = sorted(m for m in ("scipy", "h5py") if m in sys.modules)
print(json.dumps(out))
os._exit(0)
"""


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(argv: list[str], env: dict) -> tuple[float, float]:
    """Wall and CPU seconds of one fresh process."""
    cpu0, t0 = _child_cpu(), time.perf_counter()
    subprocess.run(argv, cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0, _child_cpu() - cpu0


def importtime(argv: list[str], env: dict) -> list[tuple[str, int, int]]:
    """(module, self us, depth) of each import ``-X importtime`` reports, in its order
    (a module's imports are listed before it, one level deeper)."""
    p = subprocess.run([argv[0], "-X", "importtime", *argv[1:]], cwd=ROOT, env=env,
                       check=True, capture_output=True, text=True)
    rows = []
    for line in p.stderr.splitlines():
        if not line.startswith("import time:") or "cumulative" in line:
            continue
        own, _, name = line[len("import time:"):].split("|", 2)
        rows.append((name.strip(), int(own), (len(name) - len(name.lstrip(" ")) - 1) // 2))
    return rows


def offenders(cmd_rows, floor_rows, top: int = 12) -> list[dict]:
    """The command's imports that the floor does not make, by their own time plus that
    of what they alone pull in (a module the floor imports counts nothing: the floor
    pays it), largest first, each with the chain of modules that imported it."""
    floor = {r[0] for r in floor_rows}
    parent: dict[int, int] = {}
    pending: dict[int, list[int]] = {}
    for i, (_, _, depth) in enumerate(cmd_rows):
        for child in pending.pop(depth + 1, []):
            parent[child] = i
        pending.setdefault(depth, []).append(i)
    extra = [0] * len(cmd_rows)
    for i, (name, own, _) in enumerate(cmd_rows):  # children come first
        if name not in floor:
            extra[i] += own
            if i in parent:
                extra[parent[i]] += extra[i]

    def chain(i):
        out = []
        while i in parent:
            i = parent[i]
            out.append(cmd_rows[i][0])
        return out

    picked = []
    for i, (name, _, _) in enumerate(cmd_rows):
        up = chain(i)
        if name in floor or (up and up[0] not in floor
                             and up[0].split(".")[0] == name.split(".")[0]):
            continue  # the floor's, or counted in its parent of the same package
        picked.append((name, extra[i], up))
    picked.sort(key=lambda r: -r[1])
    return [{"module": n, "ms": c / 1000, "imported_by": up[:3]}
            for n, c, up in picked[:top]]


def alternate(contenders: dict, rounds: int, env: dict) -> tuple[dict, dict]:
    """Wall and CPU seconds of each contender over ``rounds`` rounds, one fresh process
    each, the order swapped every round (the machine's load hits all alike)."""
    wall = {k: [] for k in contenders}
    cpu = {k: [] for k in contenders}
    for r in range(rounds):
        for name in (list(contenders) if r % 2 == 0 else list(contenders)[::-1]):
            w, c = timed(contenders[name], env)
            wall[name].append(w)
            cpu[name].append(c)
    return wall, cpu


def others(rounds: int, env: dict) -> dict:
    """The other warm commands against the floor, alternating, ``rounds`` each: name ->
    (median wall [s], ratio of the medians, median of the pairwise ratios)."""
    tmp = ROOT / "results" / "bench_warm.tmp"
    tmp.mkdir(parents=True, exist_ok=True)
    py = [sys.executable, "-m", "twrctl"]
    sweep = [*py, "sweep-angle"]
    cmds = {"floor": [sys.executable, "-c", FLOOR],
            "simulate (HDF5 trace)": [*py, "simulate", SCENARIO, "-o", str(tmp / "t.h5")],
            "simulate --no-trace": [*py, "simulate", SCENARIO, "--no-trace"],
            "lut": [*py, "lut", SCENARIO, "-o", str(tmp / "lut.h5")],
            "design": [*py, "design", SCENARIO],
            "sweep-angle LQR": [*sweep, "scenarios/thesis/twr-ev3-lqr.yaml",
                                "-o", str(tmp / "s1.json")],
            "sweep-angle hard 8.3 V": [*sweep, "scenarios/thesis/twr-ev3-freezing-A-hard-8v3.yaml",
                                       "-o", str(tmp / "s2.json")],
            "sweep-angle Model B": [*sweep, "scenarios/thesis/twr-ev3-freezing-B.yaml",
                                    "-o", str(tmp / "s3.json")]}
    for argv in cmds.values():  # each kernel compiled and cached before the rounds
        subprocess.run(argv, cwd=ROOT, env=env, check=True, capture_output=True)
    wall = alternate(cmds, rounds, env)[0]
    fl = statistics.median(wall["floor"])
    return {k: (statistics.median(v), statistics.median(v) / fl,
                statistics.median(c / f for c, f in zip(v, wall["floor"])))
            for k, v in wall.items() if k != "floor"}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--scenario", default=SCENARIO)
    ap.add_argument("--others", action="store_true",
                    help="also time the other warm commands against the floor")
    args = ap.parse_args()
    rounds = max(7, args.rounds)
    # Python's bytecode cache on, as after an install (pip compiles the floor's modules;
    # this machine's environment sets PYTHONDONTWRITEBYTECODE=1, which would leave
    # twrctl's modules to be compiled from source in every process): twrctl's first
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(ROOT)
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(ROOT / "twrctl")],
                   env=env, check=True)
    out = ROOT / "results" / "bench_warm.sweep.json"
    out.parent.mkdir(exist_ok=True)
    cmd = [sys.executable, "-m", "twrctl", "sweep-angle", args.scenario, "-o", str(out)]
    contenders = {"floor": [sys.executable, "-c", FLOOR], "command": cmd,
                  "command -j 1": cmd + ["-j", "1"], "command -j 2": cmd + ["-j", "2"],
                  # numba's standard cache load (its registry start-up): what twrctl.jit saves
                  "standard load": ["env", "TWRCTL_NUMBA_FAST_LOAD=0", *cmd],
                  # all but the search: one run (0 deg is the equilibrium, not run)
                  "one run": cmd + ["--lo", "0", "--hi", "0.2", "--tol", "0.1",
                                    "--coarse-step", "0.2"]}
    subprocess.run(cmd, cwd=ROOT, env=env, check=True, capture_output=True)  # fill cache
    wall, cpu = alternate(contenders, rounds, env)
    med = {k: statistics.median(v) for k, v in wall.items()}
    ratio = med["command"] / med["floor"]
    cpu_ratio = statistics.median(cpu["command"]) / statistics.median(cpu["floor"])
    pairs = statistics.median(c / f for c, f in zip(wall["command"], wall["floor"]))
    load = os.getloadavg()[0]
    print(f"machine: {os.cpu_count()} cores, load {load:.1f}; {rounds} rounds, fresh "
          "processes, numba cache filled")
    for name in contenders:
        print(f"  {name:14s} median {med[name]:.3f} s wall (min {min(wall[name]):.3f}, "
              f"max {max(wall[name]):.3f}), median CPU {statistics.median(cpu[name]):.3f} s")
    print(f"warm command / import floor: {ratio:.2f}x (medians; median of the {rounds} "
          f"pairwise ratios {pairs:.2f}x); -j 1: {med['command -j 1'] / med['floor']:.2f}x, "
          f"-j 2 (a pool): {med['command -j 2'] / med['floor']:.2f}x; target {TARGET}x: "
          f"{'reached' if ratio <= TARGET else 'not reached'}; CPU time: {cpu_ratio:.2f}x; "
          f"the command searching 0 to 0.2 deg (one run, all but the search): "
          f"{med['one run'] / med['floor']:.2f}x; with numba's standard cache load: "
          f"{med['standard load'] / med['floor']:.2f}x")

    p = subprocess.run([sys.executable, "-c", STAGES, args.scenario], cwd=ROOT, env=env,
                       check=True, capture_output=True, text=True)
    stages = json.loads(p.stdout)
    print("stages of the command in one process: "
          + ", ".join(f"{k.removesuffix('_s').replace('_', ' ')} {v:.3f} s"
                      for k, v in stages.items() if k.endswith("_s"))
          + f" ({stages['runs']} runs; loaded of the floor's scipy and h5py: "
          f"{', '.join(stages['scipy_h5py_loaded']) or 'neither'})")

    # at -j 1: the default imports scipy in a thread during its first run, and the two
    # threads' lines would interleave in one import tree
    cmd_rows = importtime(cmd + ["-j", "1"], env)
    floor_rows = importtime(contenders["floor"], env)
    sums = {k: (sum(r[1] for r in rows) / 1000, len(rows))
            for k, rows in (("command", cmd_rows), ("floor", floor_rows))}
    print("imports (-X importtime, the sum of every module's own time): "
          + "; ".join(f"{k} {ms:.0f} ms in {n} modules" for k, (ms, n) in sums.items()))
    top = offenders(cmd_rows, floor_rows)
    print("imports beyond the floor (-X importtime; own time plus what only they pull "
          "in; largest first):")
    for o in top:
        print(f"  {o['ms']:7.1f} ms  {o['module']}"
              + (f"  (from {' <- '.join(o['imported_by'])})" if o["imported_by"] else ""))
    rest = {}
    if args.others:
        rest = others(rounds, env)
        print(f"other warm commands against the floor ({rounds} alternating rounds):")
        for name, (m, r, pr) in rest.items():
            print(f"  {name:24s} median {m:.3f} s  {r:.2f}x (pairwise {pr:.2f}x)")
    res = {"scenario": args.scenario, "floor": FLOOR, "load": load, "wall_s": wall,
           "others": {k: {"median_s": m, "ratio": r, "pairwise_ratio": pr}
                      for k, (m, r, pr) in rest.items()},
           "cpu_s": cpu, "medians_s": med, "ratio": ratio, "pairwise_ratio": pairs,
           "cpu_ratio": cpu_ratio,
           "target": TARGET, "stages": stages, "import_sums_ms": sums,
           "imports_beyond_floor": top}
    (ROOT / "results" / "bench_warm.json").write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
