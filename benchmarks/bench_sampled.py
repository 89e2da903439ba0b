"""The sampled (robot) loop: time per plant step of each gain source, and one table build.

Each mode of ``twrctl.sim.sampled`` runs the 10 s robot scenario (dt = 0.1 ms,
100,000 plant steps, a tick every 15 ms) without a trace: the table read by nearest
neighbour and by bilinear interpolation, the frozen model's CARE at every tick
(``table: exact``, continuous design) and the fixed LQR gain. Each is reported as
nanoseconds per plant step and as a ratio to the exact engine on the same plant and
step in the same run (freezing Model A, thesis conventions), so a loaded machine moves
both. The best of ``--repeat`` runs counts. Also timed: one build of the robot's
41 x 53 discrete table (the DARE of every cell). Run:

    python benchmarks/bench_sampled.py              # 7 repeats
    python benchmarks/bench_sampled.py --repeat 3

The script runs on older trees too (``PYTHONPATH=<tree> python bench_sampled.py``),
to compare a change's per-step times with its base's in the same session.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twrctl.io.schema.scenario import load  # noqa: E402
from twrctl.sim.engine import simulate  # noqa: E402
from twrctl.sim.sampled import simulate_sampled  # noqa: E402
from twrctl.sim.setup import problem_from_scenario  # noqa: E402

ROBOT = ROOT / "scenarios" / "robot"
MODES = {  # name: (scenario, --set overrides)
    "table, nearest": ("twr-ev3-freezing-A.yaml", []),
    "table, bilinear": ("twr-ev3-freezing-A.yaml", ["implementation.lookup=bilinear"]),
    "exact CARE every tick": ("twr-ev3-freezing-A.yaml", ["implementation.table=exact",
                                                          "implementation.design=continuous"]),
    "fixed LQR gain": ("twr-ev3-lqr.yaml", []),
}


def _problem(name: str, sets: list[str]):
    path = ROBOT / name
    return problem_from_scenario(load(path, sets), source=str(path))


def _table(problem):
    """The problem's table (a handle resolved, or the table itself on older trees)."""
    table = problem.implementation[1]
    return table.get() if hasattr(table, "get") else table


def best(fn, repeat: int) -> float:
    fn()  # compiled (numba's cache) and warm
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    warnings.simplefilter("ignore")  # the timing profile's margin warning
    out: dict = {}
    base = _problem("twr-ev3-freezing-A.yaml", [])
    engine = replace(base, implementation=None)
    t_engine = best(lambda: simulate(engine, record=False), args.repeat) / engine.n_steps
    out["exact engine, freezing A"] = {"ns_per_step": round(1e9 * t_engine, 1), "ratio": 1.0}
    for mode, (name, sets) in MODES.items():
        p = _problem(name, sets)
        impl, table = p.implementation[0], _table(p)
        t = best(lambda: simulate_sampled(p, impl, table, record=False), args.repeat) / p.n_steps
        out[mode] = {"ns_per_step": round(1e9 * t, 1), "ratio": round(t / t_engine, 3)}
    t_build = best(lambda: _table(_problem("twr-ev3-freezing-A.yaml", [])), 3)
    out["one 41 x 53 discrete table build (incl. setup)"] = {"s": round(t_build, 3)}
    width = max(map(len, out))
    for k, v in out.items():
        print(f"{k:<{width}}  " + "  ".join(f"{a} {b}" for a, b in v.items()))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
