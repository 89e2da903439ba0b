"""Writing a 10 s trace: twrctl's writer (chunks deflated on every core, written raw)
against the same file through h5py's own filter pipeline, in one process.

The README's main scenario is simulated once with its full-rate trace (100,001 samples);
then ``write_trace`` and a copy of it whose datasets h5py compresses itself (the same
chunks, shuffle and deflate level: the writer before ``io.h5common.compressed_dataset``)
write it alternately, ``--rounds`` times each; medians, their ratio, and both file sizes.

    python benchmarks/bench_trace_write.py
    python benchmarks/bench_trace_write.py --rounds 15
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twrctl.io import h5common, trace  # noqa: E402
from twrctl.io.scenario import load, resolved_dict  # noqa: E402
from twrctl.sim.engine import simulate  # noqa: E402
from twrctl.sim.setup import problem_from_scenario  # noqa: E402

SCENARIO = ROOT / "scenarios" / "thesis" / "twr-ev3-freezing-A.yaml"


def h5py_pipeline(group, name, data, *, rows=h5common.CHUNK_ROWS,
                  level=h5common.DEFLATE_LEVEL):
    """The baseline: the same dataset, compressed by h5py's filter pipeline."""
    import numpy as np
    data = np.asarray(data)
    if not data.size or data.dtype.kind not in "biuf" or data.ndim < 1:
        return group.create_dataset(name, data=data)
    return group.create_dataset(name, data=data, chunks=(min(rows, len(data)),) + data.shape[1:],
                                compression="gzip", compression_opts=level, shuffle=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=9)
    args = ap.parse_args()
    sc = load(SCENARIO, [])
    res = simulate(problem_from_scenario(sc, source=str(SCENARIO)))
    scen = resolved_dict(sc)
    times = {"twrctl": [], "h5py pipeline": []}
    sizes = {}
    with tempfile.TemporaryDirectory() as tmp:
        def write(which: str) -> float:
            path = Path(tmp) / f"{which.split()[0]}.h5"
            t0 = time.perf_counter()
            if which == "twrctl":
                trace.write_trace(path, res, scen)
            else:  # the writer's one dataset function swapped for the baseline's
                ours, trace.compressed_dataset = trace.compressed_dataset, h5py_pipeline
                try:
                    trace.write_trace(path, res, scen)
                finally:
                    trace.compressed_dataset = ours
            dt = time.perf_counter() - t0
            sizes[which] = os.path.getsize(path)
            return dt
        for r in range(max(3, args.rounds)):
            for which in (list(times) if r % 2 == 0 else list(times)[::-1]):
                times[which].append(write(which))
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"a 10 s trace ({len(res.t):,} samples), {len(times['twrctl'])} alternating rounds, "
          f"{len(os.sched_getaffinity(0))} cores:")
    for k, v in med.items():
        print(f"  {k:14s} median {v:.3f} s (min {min(times[k]):.3f}), "
              f"{sizes[k] / 1e6:.2f} MB")
    print(f"h5py pipeline / twrctl: {med['h5py pipeline'] / med['twrctl']:.2f}x")


if __name__ == "__main__":
    main()
