"""The whole ``twrctl reproduce --check --no-cache`` timed as one command, end to end.

Runs exactly ``twrctl reproduce --check --no-cache -j N`` (the venv's own ``twrctl``,
from the repository's root) in a subprocess: an empty cell cache, every item computed
into a temporary folder and compared with the committed files, as a user types it.
Before it, untimed, every kernel the items run on is compiled into numba's cache (a
user's every run after the first); ``--fresh-numba`` instead points numba's cache at a
new, empty folder (the first run after an install: every kernel compiled inside the
timed run). Nothing under results/ is touched but the figures file.

What it reports, from the command's own progress lines (stderr), time-stamped as they
arrive: each item's wall time (its ``[i/n] item`` start line to its ``done`` line), the
soft limits' probe tasks (their seconds, and how busy they kept the N workers), the
command's exit code and summary line, the total wall time, and the machine's load
average before, during (sampled every 10 s) and after: this machine is shared, so a
loaded run's time is an upper bound of an idle run's, not a different number. The
budget (issue 24) is 15 minutes on this 2-core machine.

    python benchmarks/bench_reproduce.py                 # the command, -j 2
    python benchmarks/bench_reproduce.py --fresh-numba   # the first run after an install
    python benchmarks/bench_reproduce.py -- --only period --only roa-ev3-hard-8.3V

(arguments after ``--`` are passed to the command). Writes
``results/bench_reproduce.json`` (untracked; ``--out`` elsewhere).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BUDGET_S = 15 * 60

_STARTED = re.compile(r"^\[(\d+)/(\d+)\] (\S+)(?: \(.*\))?: (?:about|time left)")
_DONE = re.compile(r"^\[(\d+)/(\d+)\] (\S+): done in ")
# soft_limits' probe task lines: "[3/80 41 s] ('hold', 0.0, 1): 20.2 deg (12.3 s, ...)"
_TASK = re.compile(r"^\s*\[(\d+)/(\d+) \d+ s\] (\(.*?\)): (\S+) deg \(([\d.]+) s")


def twrctl_command() -> list[str]:
    """This venv's ``twrctl`` (the one beside the interpreter), else the one on PATH."""
    here = Path(sys.executable).parent / "twrctl"
    if here.exists():
        return [str(here)]
    found = shutil.which("twrctl")
    if not found:
        raise SystemExit("bench_reproduce: no twrctl command (install the package first)")
    return [found]


def warm_numba() -> float:
    """Compile (into numba's cache) every kernel the manifest's items run on; seconds."""
    from twrctl.analysis.reproduce import load_manifest
    from twrctl.analysis.reproduce.run import default_prepare
    from twrctl.analysis.roa import load_recipe
    from twrctl.analysis.study import load_study
    from twrctl.io.schema.scenario import load
    from twrctl.sim.setup import problem_from_scenario
    from twrctl.sim.warmup import problems_of

    t0 = time.perf_counter()
    m = load_manifest(ROOT / "results" / "manifest.yaml")
    resolved, problems = [], []
    for it in m.items:
        if it.kind == "study":
            resolved += [c.resolved for c in load_study(m.source(it.sources[0])).cells
                         if c.resolved]
        elif it.kind == "roa":
            path = m.source(it.sources[0])
            rec = load_recipe(path)
            for f in [rec.scenario] + ([rec.compare] if rec.compare else []):
                problems.append(problem_from_scenario(load(path.parent / f, rec.set)))
    default_prepare(problems_of(resolved) + problems)
    return time.perf_counter() - t0


def parse(lines: list[tuple[float, str]], t0: float) -> dict:
    """Per-item wall seconds and the soft limits' tasks from time-stamped stderr lines."""
    starts: dict[str, float] = {}
    items, tasks = [], []
    for t, text in lines:
        m = _STARTED.match(text)
        if m:
            starts[m.group(3)] = t
            continue
        m = _DONE.match(text)
        if m:
            name = m.group(3)
            items.append({"item": name, "start_s": round(starts.get(name, t) - t0, 1),
                          "seconds": round(t - starts.get(name, t), 1)})
            continue
        m = _TASK.match(text)
        if m:
            tasks.append({"task": m.group(3), "value": m.group(4),
                          "seconds": float(m.group(5)), "done_s": round(t - t0, 1)})
    return {"items": items, "soft_tasks": tasks}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-j", "--jobs", type=int, default=2)
    ap.add_argument("--fresh-numba", action="store_true",
                    help="an empty numba cache too (every kernel compiled first)")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench_reproduce.json")
    ap.add_argument("extra", nargs="*", help="after --: more arguments of the command")
    a = ap.parse_args(argv)
    cmd = twrctl_command() + ["reproduce", "--check", "--no-cache", "-j", str(a.jobs),
                              *a.extra]
    env = {k: v for k, v in os.environ.items() if k != "TWRCTL_CACHE"}
    work = Path(tempfile.mkdtemp(prefix="bench-reproduce-"))
    if a.fresh_numba:
        env["NUMBA_CACHE_DIR"] = str(work / "numba")
    warm_s = None if a.fresh_numba else warm_numba()
    if warm_s is not None:
        print(f"numba cache filled first (untimed): {warm_s:.1f} s", flush=True)
    load: list[tuple[float, float]] = []
    stop = threading.Event()

    def sample(t0: float) -> None:
        while not stop.wait(10.0):
            load.append((round(time.perf_counter() - t0, 1), os.getloadavg()[0]))

    lines: list[tuple[float, str]] = []
    print("$ twrctl " + " ".join(cmd[1:]), flush=True)
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    sampler = threading.Thread(target=sample, args=(t0,), daemon=True)
    sampler.start()
    try:
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                bufsize=1)
        out_lines: list[str] = []
        reader = threading.Thread(target=lambda: out_lines.extend(proc.stdout), daemon=True)
        reader.start()
        for text in proc.stderr:  # the progress lines, time-stamped as they arrive
            lines.append((time.perf_counter(), text.rstrip("\n")))
            print(f"{lines[-1][0] - t0:7.1f}  {lines[-1][1]}", file=sys.stderr, flush=True)
        rc = proc.wait()
        reader.join()
    finally:
        total = time.perf_counter() - t0
        stop.set()
        shutil.rmtree(work, ignore_errors=True)
    load1 = os.getloadavg()
    got = parse(lines, t0)
    soft = got["soft_tasks"]
    soft_item = next((i for i in got["items"] if i["item"] == "soft-limits"), None)
    busy = (sum(t["seconds"] for t in soft) / (a.jobs * soft_item["seconds"])
            if soft and soft_item and soft_item["seconds"] else None)
    summary = [x for x in out_lines if x.startswith("reproduce --check")]
    during = [v for _, v in load]
    figures = {
        "command": " ".join(["twrctl", *cmd[1:]]), "jobs": a.jobs,
        "fresh_numba": a.fresh_numba, "numba_warmup_s": warm_s, "exit_code": rc, "total_s": round(total, 1),
        "budget_s": BUDGET_S, "within_budget": total <= BUDGET_S,
        "summary": summary[-1].strip() if summary else "",
        "items": got["items"], "soft_tasks": soft, "soft_workers_busy": busy,
        "cpu_count": os.cpu_count(), "loadavg_before": load0, "loadavg_after": load1,
        "loadavg_during": {"min": min(during), "mean": sum(during) / len(during),
                           "max": max(during)} if during else None,
        "load_samples": load, "stdout": out_lines,
        "stderr": [f"{t - t0:.1f} {s}" for t, s in lines]}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(figures, indent=2) + "\n", encoding="utf-8")
    for it in got["items"]:
        print(f"{it['item']:24s} {it['seconds']:8.1f} s   (from {it['start_s']:.0f} s)")
    if busy is not None:
        print(f"soft-limits tasks: {len(soft)}, {sum(t['seconds'] for t in soft):.0f} s of "
              f"compute, workers {100 * busy:.0f}% busy; longest {max(t['seconds'] for t in soft):.0f} s")
    dl = figures["loadavg_during"]
    print(f"{'total':24s} {total:8.1f} s   exit {rc} (-j {a.jobs}, {os.cpu_count()} cores; "
          f"budget {BUDGET_S} s: {'within' if total <= BUDGET_S else 'OVER'}); load average "
          f"{load0[0]:.1f} before, {load1[0]:.1f} after"
          + (f", {dl['min']:.1f}-{dl['max']:.1f} during (mean {dl['mean']:.1f})" if dl else ""))
    print(figures["summary"])
    print(f"figures: {a.out}")
    return 0 if rc == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
