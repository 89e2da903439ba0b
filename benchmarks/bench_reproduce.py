"""The whole ``twrctl reproduce`` from an empty cell cache: total and per-item wall seconds.

Runs the items of ``results/manifest.yaml`` in this process, as ``twrctl reproduce -o
TMP --cache EMPTY -j N`` does, into a temporary folder (nothing under results/ is
touched), and prints each item's wall time, the cells it computed, the total, and the
machine's load average before and after (this machine is shared: a loaded run is
slower, not wrong). ``--fresh-numba`` points numba's cache at a new folder too (the
first run after an install: every kernel compiled first).

``--no-soft`` measures without the soft constraint's cells: the table studies run
without their soft-constraint cells (dropped from the study in this benchmark only,
nothing written), and the soft-limits item is left out. Before the soft cells became
fast (issue 24, part 3) each took 78-452 s, so the full run took over an hour.

    python benchmarks/bench_reproduce.py                  # everything, -j 2
    python benchmarks/bench_reproduce.py --no-soft        # the rest, measured fully
    python benchmarks/bench_reproduce.py --only period --only roa-ev3-hard-8.3V

Writes ``results/bench_reproduce.json`` (untracked).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _soft(cell) -> bool:
    return cell.resolved is not None and cell.resolved["saturation"]["kind"] == "soft"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-j", "--jobs", type=int, default=2)
    ap.add_argument("--only", action="append", default=None)
    ap.add_argument("--no-soft", action="store_true")
    ap.add_argument("--fresh-numba", action="store_true")
    a = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="bench-reproduce-"))
    if a.fresh_numba:
        os.environ["NUMBA_CACHE_DIR"] = str(work / "numba")
    from twrctl.analysis.cache import open_cache
    from twrctl.analysis.executors import make_executor
    from twrctl.analysis.reproduce import Reporter, load_manifest, reproduce
    from twrctl.analysis.reproduce.run import default_prepare
    from twrctl.analysis.study import load_study, run_study
    from twrctl.sim.warmup import problems_of

    m = load_manifest(ROOT / "results" / "manifest.yaml")
    items = m.select(a.only)
    dropped = []
    if a.no_soft:
        dropped = [i for i in items if i.kind == "soft-limits"
                   or (i.kind == "study" and any(_soft(c) for c in
                                                 load_study(m.source(i.sources[0])).cells))]
        items = [i for i in items if i not in dropped]
    load0 = os.getloadavg()
    cache = open_cache(work / "cache")
    ex = make_executor("local", jobs=a.jobs)
    rows = []
    t0 = time.perf_counter()
    try:
        for it in dropped:  # the tables without their soft cells, computed, not written
            if it.kind != "study":
                continue
            st = load_study(m.source(it.sources[0]))
            st = replace(st, cells=[c for c in st.cells if not _soft(c)])
            default_prepare(problems_of(c.resolved for c in st.cells if c.resolved))
            t = time.perf_counter()
            run = run_study(st, ex, cache)
            rows.append({"item": f"{it.name} (no soft cells)", "seconds": time.perf_counter() - t,
                         "computed": run.computed, "cached": run.cached + run.shared})
            print(f"{rows[-1]['item']:36s} {rows[-1]['seconds']:8.1f} s  "
                  f"{run.computed} computed", flush=True)

        def done(i, n, item, seconds, left):
            print(f"{item.name:36s} {seconds:8.1f} s", flush=True)
        run = reproduce(m, items, work / "results", executor=ex, cache=cache,
                        report=Reporter(done=done), command="bench_reproduce")
        rows += [{"item": r.item, "seconds": r.seconds, "computed": r.computed,
                  "cached": r.cached} for r in run.items]
    finally:
        ex.close()
        cache.close()
        from twrctl.analysis.parallel import shutdown_pool
        shutdown_pool()
    total = time.perf_counter() - t0
    load1 = os.getloadavg()
    print(f"{'total':36s} {total:8.1f} s  (-j {a.jobs}; load average {load0[0]:.1f} before, "
          f"{load1[0]:.1f} after, {os.cpu_count()} cores)")
    out = ROOT / "results" / "bench_reproduce.json"
    out.write_text(json.dumps({"jobs": a.jobs, "no_soft": a.no_soft, "fresh_numba":
                               a.fresh_numba, "items": rows, "total_s": total,
                               "loadavg_before": load0, "loadavg_after": load1}, indent=2))
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
