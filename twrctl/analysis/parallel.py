"""Run independent jobs on every core: a process pool by default.

Results come back in submission order and do not depend on the number of
jobs. ``jobs=1`` runs in-process (no pool). On Linux the pool forks, so the
workers inherit the already compiled kernels.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import time
import threading
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from typing import Any, Callable, Iterable, Iterator

_POOL: ProcessPoolExecutor | None = None
_POOL_JOBS = 0
_WARM: set = set()  # the no-op futures by which prestart() forks the workers

#: serial work [s] below which a pool of workers costs more than it saves (forking, each
#: worker's start, the speculative runs of a bisection); `python benchmarks/bench_warm.py`
POOL_WORTH_S = 0.5


def default_jobs() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _running_now() -> int | None:
    """Runnable tasks on the machine now, this one included (the kernel's count in
    /proc/loadavg; the least of a few looks 1 ms apart: a passing process is not
    load), or None where there is no such count."""
    seen = []
    for i in range(4):
        try:
            with open("/proc/loadavg", encoding="ascii") as fh:
                seen.append(int(fh.read().split()[3].split("/")[0]))
        except (OSError, ValueError, IndexError):
            return None
        if i < 3:
            time.sleep(0.001)
    return min(seen)


def free_cores() -> int:
    """The cores of :func:`default_jobs` that other processes leave free now, at least 1
    (this process, working now, counts as free): the runnable tasks of this moment
    where the system counts them, else the 1-minute load average (which also counts
    the commands that ran in the last minute and have ended)."""
    cores = default_jobs()
    running = _running_now()
    if running is not None:
        return max(1, min(cores, cores - running + 1))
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


def die_with_parent(parent: int) -> None:
    """This (forked) process ends when ``parent`` does, however it ends (a signal the
    parent handled, SIGHUP, SIGKILL): Linux's parent-death signal, and an exit at once
    when the parent is already gone. Elsewhere nothing (the pool's own shutdown)."""
    import signal

    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux
        return
    if os.getppid() != parent:  # the parent died before the line above
        os._exit(1)


def _worker_init(warm: Callable[[], None] | None = None, parent: int | None = None) -> None:
    from ..io.guard.interrupts import reset_in_child

    if parent is not None:  # no worker outlives the command (twrctl.io.guard.interrupts)
        die_with_parent(parent)
    reset_in_child()  # Ctrl-C is the parent's: it stops the pool (no worker tracebacks)
    single_blas_thread()
    if warm is not None:  # a worker started ahead: its own start-up while the parent's runs
        try:  # the reference CARE of a freezing run's violent steps (a head start only:
            import scipy.linalg  # noqa: F401  - the runs themselves need no scipy)
        except ImportError:
            pass

        from ..sim import engine  # noqa: F401  - the engine, its kernels' modules
        import warnings
        with warnings.catch_warnings():  # the parent says what is to be said
            warnings.simplefilter("ignore")
            try:
                warm()
            except Exception:  # a head start only: the parent reports every problem
                pass


def shared_pool(jobs: int, *, warm: Callable[[], None] | None = None
                ) -> ProcessPoolExecutor:
    """A process pool kept for the life of the process (sweeps reuse it); ``warm``: its
    workers import the engine and scipy as they start, then call it
    (:func:`prestart`)."""
    global _POOL, _POOL_JOBS
    if _POOL is None or _POOL_JOBS != jobs:
        if _POOL is not None:
            _POOL.shutdown(cancel_futures=True)
        _POOL = ProcessPoolExecutor(max_workers=jobs, mp_context=_context(),
                                    initializer=_worker_init, initargs=(warm, os.getpid()))
        _POOL_JOBS = jobs
    return _POOL


def prestart(jobs: int, warm: Callable[[], None] | None = None) -> int:
    """Start the ``jobs`` - 1 workers a search beside this process will use now, at the
    start of a command, so that their start-up (NumPy, numba, the engine, scipy) runs on
    the other cores while this process does its own (imports, the scenario, the
    problem). They inherit nothing loaded later; ``warm``, called in each as it starts,
    can load what its runs will need (a kernel from numba's cache; its errors are
    ignored: the parent meets and reports them). Returns the workers started (0 with
    ``jobs=1`` or without fork); :func:`shutdown_pool` ends idle ones at once."""
    n = max(1, int(jobs)) - 1
    if n < 1 or "fork" not in mp.get_all_start_methods():
        return 0
    pool = shared_pool(n, warm=warm or (lambda: None))
    for _ in range(n):  # the executor forks its workers on the first submission
        _WARM.add(pool.submit(int))
    return n


def shutdown_pool(interrupted: bool = False) -> None:
    """Stop the shared pool; ``interrupted``: end the workers' tasks now (SIGTERM) instead
    of waiting for them. Idle workers (a :func:`prestart` the search did not use, or a
    finished search) end at once, without waiting for a start-up of theirs to finish."""
    global _POOL
    if _POOL is not None:
        pending = getattr(_POOL, "_pending_work_items", {}) or {}
        idle = all(w.future in _WARM for w in pending.values())
        if interrupted or idle:
            for proc in list(getattr(_POOL, "_processes", {}).values()):
                if proc.is_alive():
                    proc.terminate()
        _POOL.shutdown(wait=not (interrupted or idle), cancel_futures=True)
        _POOL = None
        _WARM.clear()


def in_thread(fn: Callable, *args) -> Future:
    """``fn(*args)`` in a daemon thread of this process, as a future (a compiled kernel
    releases the GIL, so the caller goes on meanwhile; at exit nothing waits for it)."""
    fut: Future = Future()
    fut.set_running_or_notify_cancel()

    def target():
        try:
            fut.set_result(fn(*args))
        except BaseException as exc:  # (KeyboardInterrupt is the main thread's)
            fut.set_exception(exc)
    threading.Thread(target=target, daemon=True, name="twrctl-thread").start()
    return fut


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
