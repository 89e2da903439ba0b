"""Compile what a run needs before it starts: one kernel at a time, saying how long.

A run needs its CARE trackers (one per CARE size it solves) and the closed loop
compiled for its plant / controller / estimator (:class:`~.kernel.Spec`); numba keeps
them in its on-disk cache. :func:`plan` lists the ones missing from that cache with an
estimate of their compile time on this machine: the wall time of their last compile
here (recorded in the user's cache folder, ``~/.cache/twrctl``), or a reference time, each scaled by a short
calibration loop timed now against the one timed then (the load of a shared machine
shows in both). :func:`compile_all` compiles them in order (a sweep's worker processes
then fork with everything compiled) and records the times.
"""
from __future__ import annotations

import json
import os
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from ..control import tracker as tracking
from ..jit import in_cache, typeof
from . import codes as C
from .kernel import Spec, kernel
from .problem import Problem

RECORD = "twrctl-compile-times.json"
_DEFAULT = Spec(C.PLANT_TWR, C.CTRL_FREEZING, False, C.EST_NONE)
# wall seconds of each compile measured on this 2-core machine (the first one includes
# numba's own start-up), with the calibration loop's time there: the estimate before
# anything was recorded
REFERENCE = {"tracker-4": 6.0, "tracker-5": 7.0, "tracker-6": 8.0,
             "loop": 5.0}  # (+4 s with the soft constraint's gain, +2 s with the EKF)
REFERENCE_CALIBRATION = 0.010


@dataclass
class Job:
    """One kernel to compile: its name (key of the records), what it is, the estimate."""
    name: str
    label: str
    estimate_s: float
    compile: Callable[[], None]


def calibration() -> float:
    """Wall seconds of a fixed pure-Python loop (about 10 ms here): the speed of this
    machine now, for scaling recorded compile times."""
    best = float("inf")
    for _ in range(3):  # the best of three: a moment's preemption is not the machine
        t0 = time.perf_counter()
        s = 0
        for i in range(300_000):
            s += i % 7
        best = min(best, time.perf_counter() - t0)
    return best


def _record_path() -> Path:
    """Where this machine's compile times are kept: the user's cache folder, so a new
    install (an empty numba cache) still has them."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "twrctl" / RECORD


def _tracker_job(n: int, label: str, est: float) -> Job:
    def go():
        a = typeof(np.zeros((n, n)))
        tracking.tracker(n).compile((a, a, a, typeof(tracking.new_tracker(n)), typeof(1e-10),
                                     typeof(8)))
    return Job(f"tracker-{n}", label, est, go)


def _short(problem: Problem) -> Problem:
    """Two steps of the problem (enough to compile its loop)."""
    d = 2 * problem.dt
    return replace(problem, duration=d, criterion=replace(problem.criterion, window=d))


def _quietly(fn, *args, **kwargs):
    with warnings.catch_warnings():  # two steps of a run: its numbers are not the point
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


def _uses_engine(problem: Problem) -> bool:
    from .law import ENGINE
    return problem.law.loop == ENGINE


def spec_of(problem: Problem) -> Spec:
    """The kernel a problem runs on (as :func:`~.engine.simulate` configures it)."""
    from .engine import config
    return Spec.of(config(problem))


def plan(problems: list[Problem]) -> list[Job]:
    """The kernels these problems need that numba's cache does not hold, in compile
    order (trackers before the loops that call them), with estimated wall seconds."""
    from .engine import simulate
    jobs: dict[str, Job] = {}
    rec, scale = None, 1.0
    for p in problems:
        if not _uses_engine(p):
            continue
        spec = spec_of(p)
        loop = kernel(spec)
        if in_cache(loop):
            continue
        if rec is None:  # something to compile: the times to estimate it by
            rec, scale = _records()
        sizes = []
        if p.law.care:
            sizes.append(spec.n_care)
        if p.law.ekf:  # (A.6.12's filter: and x6)
            sizes.append(p.plant.measured + (p.law.estimator == "ekf-x6"))
        for n in sizes:
            name = f"tracker-{n}"
            if name not in jobs and not in_cache(tracking.tracker(n)):
                jobs[name] = _tracker_job(n, f"CARE tracker, {n} states",
                                          scale * rec.get(name, REFERENCE.get(name, REFERENCE["tracker-4"])))
        what = (f"{p.system}, {p.controller}" + (", soft constraint" if spec.soft else "")
                + (f", {p.estimator.kind}" if p.law.filtered else ""))
        name = f"loop-{spec.tag}"
        if name not in jobs:
            short = _short(p)
            jobs[name] = Job(name, f"closed loop ({what})",
                             scale * rec.get(name, REFERENCE["loop"] + 4.0 * spec.soft
                                             + 2.0 * p.law.ekf),
                             lambda short=short: _quietly(simulate, short, record=False))
    return sorted(jobs.values(), key=lambda j: not j.name.startswith("tracker"))


def problems_of(resolved) -> list[Problem]:
    """One problem per distinct kernel among scenario dicts (a study's cells): the first
    cell that validates for each plant / controller / saturation / estimator."""
    from ..io.schema.scenario import ScenarioError, validate
    from .setup import problem_from_scenario
    seen: dict[str, Problem | None] = {}
    for r in resolved:
        key = json.dumps([r.get("plant", {}).get("system"), r.get("controller", {}).get("kind"),
                          r.get("saturation", {}).get("kind"), r.get("estimator")],
                         sort_keys=True, default=str)
        if seen.get(key) is None:
            try:
                seen[key] = problem_from_scenario(validate(r, source="cell"), source="cell")
            except (ScenarioError, ValueError):
                seen[key] = None
    return [p for p in seen.values() if p is not None]


def preload(problem: Problem) -> bool:
    """Load the kernel ``problem`` runs on from numba's cache (two steps of it), in a
    process that will run such problems; never compile: False (nothing done) when the
    cache does not hold it, or the problem does not run on the engine."""
    if not _uses_engine(problem) or not in_cache(kernel(spec_of(problem))):
        return False
    from .engine import simulate
    _quietly(simulate, _short(problem), record=False)
    return True


def default_missing() -> bool:
    """Whether the most used loop (freezing, two-wheeled robot) is missing from the cache."""
    return not in_cache(kernel(_DEFAULT))


def _records() -> tuple[dict, float]:
    """Recorded compile times on this machine and the factor to scale them by now."""
    now = calibration()
    try:
        data = json.loads(_record_path().read_text())
        return data["seconds"], now / data["calibration"]
    except Exception:  # nothing recorded yet (or unreadable): the reference times
        return {}, now / REFERENCE_CALIBRATION


def _save(times: dict[str, float]) -> None:
    if not times:
        return
    path = _record_path()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            data = json.loads(path.read_text())
        except Exception:
            data = {"seconds": {}}
        cal = calibration()
        # store times as if measured at the calibration stored (one scale per file)
        old = data.get("calibration", cal)
        data["seconds"].update({k: v * old / cal for k, v in times.items()})
        data["calibration"] = old
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(data, indent=1))
        os.replace(tmp, path)
    except OSError:  # a read-only cache folder: nothing recorded, nothing lost
        pass


def compile_all(jobs: list[Job],
                progress: Callable[[int, int, Job, float | None], None] | None = None
                ) -> dict[str, float]:
    """Compile the jobs in order; ``progress(i, n, job, None)`` before each and
    ``progress(i, n, job, seconds)`` after. Returns and records the wall seconds."""
    times = {}
    for i, job in enumerate(jobs, 1):
        if progress:
            progress(i, len(jobs), job, None)
        t0 = time.perf_counter()
        job.compile()
        times[job.name] = time.perf_counter() - t0
        if progress:
            progress(i, len(jobs), job, times[job.name])
    _save(times)
    return times
