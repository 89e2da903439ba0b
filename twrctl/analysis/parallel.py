"""Run independent jobs on every core: a process pool by default.

Results come back in submission order and do not depend on the number of
jobs. ``jobs=1`` runs in-process (no pool). On Linux the pool forks, so the
workers inherit the already compiled kernels.
"""
from __future__ import annotations

import multiprocessing as mp
import os
from concurrent.futures import Executor, ProcessPoolExecutor
from typing import Any, Callable, Iterable, Iterator

_POOL: ProcessPoolExecutor | None = None
_POOL_JOBS = 0

#: serial work [s] below which a pool of workers costs more than it saves (forking, each
#: worker's start, the speculative runs of a bisection); `python benchmarks/bench_warm.py`
POOL_WORTH_S = 0.5


def default_jobs() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def free_cores() -> int:
    """The cores of :func:`default_jobs` that other processes leave free (their 1-minute
    load average; this process, working now, counts as free), at least 1."""
    cores = default_jobs()
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):  # pragma: no cover - no load average
        return cores
    return max(1, min(cores, int(cores - load + 1.5)))


def pool_size(serial_s: float, jobs: int) -> int:
    """Workers worth starting for ``serial_s`` seconds of work left that ``jobs``
    workers may share: 1 (stay in this process) when the work is cheap or the other
    cores are busy."""
    return 1 if serial_s < POOL_WORTH_S else min(jobs, free_cores())


def _context():
    return mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()


_BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def single_blas_thread() -> None:
    """One BLAS thread in this process: the solves are 4x4 to 15x15, and idle BLAS
    threads spin on the cores other processes need (measured: 1.7x slower runs). The
    command line sets the environment before NumPy loads (twrctl/cli/__init__.py); this
    limits the libraries already loaded (pool workers, tests, benchmarks): NumPy's, and
    scipy's if scipy is loaded. scipy is not imported for this (a run whose CAREs the
    numpy path certifies never needs it); one loaded later reads the environment set
    here."""
    import numpy  # noqa: F401  - NumPy's BLAS (scipy's wheel ships its own)
    from threadpoolctl import threadpool_limits
    for var in _BLAS_THREADS:
        os.environ[var] = "1"
    threadpool_limits(1)


def _worker_init() -> None:
    from ..io.interrupts import reset_in_child

    reset_in_child()  # Ctrl-C is the parent's: it stops the pool (no worker tracebacks)
    single_blas_thread()


def shared_pool(jobs: int) -> ProcessPoolExecutor:
    """A process pool kept for the life of the process (sweeps reuse it)."""
    global _POOL, _POOL_JOBS
    if _POOL is None or _POOL_JOBS != jobs:
        if _POOL is not None:
            _POOL.shutdown(cancel_futures=True)
        _POOL = ProcessPoolExecutor(max_workers=jobs, mp_context=_context(),
                                    initializer=_worker_init)
        _POOL_JOBS = jobs
    return _POOL


def shutdown_pool(interrupted: bool = False) -> None:
    """Stop the shared pool; ``interrupted``: end the workers' tasks now (SIGTERM) instead
    of waiting for them."""
    global _POOL
    if _POOL is not None:
        if interrupted:
            for proc in list(getattr(_POOL, "_processes", {}).values()):
                if proc.is_alive():
                    proc.terminate()
        _POOL.shutdown(wait=not interrupted, cancel_futures=True)
        _POOL = None


def _star(args):
    fn, a = args
    return fn(*a)


def map_jobs(fn: Callable, arglist: Iterable[tuple], *, jobs: int | None = None,
             executor: Executor | None = None) -> Iterator[Any]:
    """``fn(*args)`` for each args tuple, in order, on ``jobs`` processes."""
    arglist = list(arglist)
    if not arglist:
        return iter(())
    jobs = default_jobs() if jobs is None else max(1, int(jobs))
    if executor is None and (jobs == 1 or len(arglist) == 1):
        return (fn(*a) for a in arglist)
    ex = executor or shared_pool(jobs)
    return ex.map(_star, [(fn, a) for a in arglist])
