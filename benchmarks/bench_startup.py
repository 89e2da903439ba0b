"""The command line's own start-up: what parsing, the scenario and the checks cost
before a command's first simulation, and what ``--help`` and shell completion cost.

Each contender is one fresh process. With valgrind installed (``--ir``, the default when
it is) each is counted in instructions (callgrind's ``Ir``: the same count on a loaded
machine as on an idle one, unlike a clock); else, or with ``--wall``, timed (medians of
``--rounds`` alternating rounds). Contenders:

- ``python``: ``python -c pass``, the baseline of the ratios;
- ``--help``, ``sweep-angle --help``;
- ``complete command`` / ``complete option``: bash completion of ``twrctl sw`` and
  ``twrctl sweep-angle --co`` (as the console script ``twrctl`` is asked);
- ``floor``: ``python -c "import numpy, scipy.linalg, numba, h5py, pydantic"`` (ended by
  ``os._exit``, as the start-up contenders end, without the interpreter's teardown);
- ``sweep start-up``: ``twrctl sweep-angle scenarios/thesis/twr-ev3-freezing-A.yaml``
  at ``-j 1`` (no workers started ahead: one process is counted) up to the point
  where it builds the problem (parsing, the scenario, every check),
  after the import floor and the modules of the search itself (``twrctl.sim.setup``,
  ``twrctl.analysis.sweep``, ``twrctl.sim.warmup``), which ``search's modules``
  imports alone: the difference is the command line's own share. Both first import
  ``twrctl.cli`` (the environment it sets, as the entry point does).

    python benchmarks/bench_startup.py                   # this tree
    python benchmarks/bench_startup.py --tree /tmp/old   # another checkout of twrctl

Writes ``results/bench_startup.json`` (``results/bench_startup.<tree>.json`` for
``--tree``).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = "scenarios/thesis/twr-ev3-freezing-A.yaml"
FLOOR = "import numpy, scipy.linalg, numba, h5py, pydantic"
SEARCH = "import twrctl.sim.setup, twrctl.analysis.sweep, twrctl.sim.warmup"
#: the sweep command up to ``problem_from_scenario``, which ends the process
FRONT = f"""
import os, sys
import twrctl.cli
{FLOOR}
{SEARCH}
sys.argv = ["twrctl", "sweep-angle", {SCENARIO!r}, "-o", "results/bench_startup.sweep.json",
            "-j", "1"]
def stop(*args, **kwargs):
    sys.stdout.flush()
    os._exit(0)
twrctl.sim.setup.problem_from_scenario = stop
from twrctl.cli.entry import main
main()
raise SystemExit("the command ended before it built the problem")
"""
ENTRY = "import sys; sys.argv[0] = 'twrctl'; from twrctl.cli.entry import main; main()"


def contenders(py: str) -> dict[str, tuple[list[str], dict]]:
    def complete(words: str, cword: int):
        return [py, "-c", ENTRY], {"_TWRCTL_COMPLETE": "complete_bash", "COMP_WORDS": words,
                                   "COMP_CWORD": str(cword)}
    return {"python": ([py, "-c", "pass"], {}),
            "--help": ([py, "-m", "twrctl", "--help"], {}),
            "sweep-angle --help": ([py, "-m", "twrctl", "sweep-angle", "--help"], {}),
            "complete command": complete("twrctl sw", 1),
            "complete option": complete("twrctl sweep-angle --co", 2),
            "floor": ([py, "-c", f"import os\n{FLOOR}\nos._exit(0)"], {}),  # as the others end
            "search's modules": ([py, "-c", f"import os, twrctl.cli\n{FLOOR}\n{SEARCH}\n"
                                            "os._exit(0)"], {}),
            "sweep start-up": ([py, "-c", FRONT], {})}


def instructions(argv: list[str], env: dict, tree: Path) -> int:
    p = subprocess.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
                        *argv], cwd=tree, env=env, capture_output=True, text=True, check=True)
    for line in p.stderr.splitlines():
        if "Collected :" in line:
            return int(line.rsplit(":", 1)[1])
    raise RuntimeError(f"no instruction count from valgrind: {p.stderr[-500:]}")


def wall(argv: list[str], env: dict, tree: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tree", type=Path, default=ROOT, help="a checkout of twrctl to measure")
    ap.add_argument("--wall", action="store_true", help="time instead of counting")
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args()
    tree = args.tree.resolve()
    use_ir = not args.wall and shutil.which("valgrind") is not None
    env = {**os.environ, "PYTHONPATH": str(tree)}
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # measure what an installed package runs
    runs = contenders(sys.executable)
    for argv, extra in runs.values():  # byte-code and numba caches filled, outputs checked
        subprocess.run(argv, cwd=tree, env={**env, **extra}, check=True, capture_output=True)
    if use_ir:
        cost = {k: instructions(argv, {**env, **extra}, tree) / 1e6
                for k, (argv, extra) in runs.items()}
        unit = "M instructions"
    else:
        samples = {k: [] for k in runs}
        for r in range(max(3, args.rounds)):
            for k in (list(runs) if r % 2 == 0 else list(runs)[::-1]):
                argv, extra = runs[k]
                samples[k].append(wall(argv, {**env, **extra}, tree))
        cost = {k: 1000 * statistics.median(v) for k, v in samples.items()}
        unit = "ms (median wall)"
    cost["sweep start-up beyond the floor"] = cost["sweep start-up"] - cost["floor"]
    cost["command line's share of the sweep start-up"] = (cost["sweep start-up"]
                                                          - cost["search's modules"])
    print(f"tree {tree}; {unit}, and the ratio to `python -c pass`:")
    for k, v in cost.items():
        print(f"  {k:44s} {v:9.1f}  {v / cost['python']:6.2f}x")
    name = "bench_startup.json" if tree == ROOT else f"bench_startup.{tree.name}.json"
    (ROOT / "results").mkdir(exist_ok=True)
    (ROOT / "results" / name).write_text(json.dumps(
        {"tree": str(tree), "unit": unit, "cost": cost}, indent=2))


if __name__ == "__main__":
    main()
