"""Where coarse tasks run: the local process pool, or a Dask distributed cluster.

An executor runs ``fn(*args)`` for each args tuple and yields ``(index, result)``
*as tasks finish* (not in order), so callers can stream results into the cache.
A task that fails for good yields a :class:`TaskFailure` instead of a result;
the caller records it and carries on. Lost workers are retried: the local pool
is rebuilt and the unfinished tasks resubmitted (``retries`` times); on Dask the
scheduler reschedules a dead worker's tasks by itself and ``retries`` also
covers tasks that raised.
"""
from __future__ import annotations

import os
from concurrent.futures import FIRST_COMPLETED, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Sequence

from .parallel import default_jobs, shared_pool, shutdown_pool


class ExecutorError(RuntimeError):
    """The executor cannot be set up (no dask installed, scheduler unreachable ...)."""


@dataclass
class TaskFailure:
    """Stands in for the result of a task that failed after every retry."""

    error: str


def _describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


class LocalExecutor:
    """The machine's process pool (``jobs=1``: in this process, no pool)."""

    name = "local"

    def __init__(self, jobs: int | None = None, retries: int = 2):
        self.jobs = default_jobs() if jobs is None else max(1, int(jobs))
        self.retries = retries

    @property
    def workers(self) -> int:
        return self.jobs

    def run(self, fn: Callable, arglist: Sequence[tuple]) -> Iterator[tuple[int, Any]]:
        arglist = list(arglist)
        if self.jobs == 1 or len(arglist) <= 1:
            for i, args in enumerate(arglist):
                try:
                    yield i, fn(*args)
                except (KeyboardInterrupt, SystemExit):
                    raise
                except Exception as exc:  # noqa: BLE001 - reported per task
                    yield i, TaskFailure(_describe(exc))
            return
        todo = list(range(len(arglist)))
        attempts = 0
        while todo:
            pool = shared_pool(self.jobs)
            futures = {pool.submit(fn, *arglist[i]): i for i in todo}
            broken = False
            try:
                pending = set(futures)
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for f in done:
                        i = futures[f]
                        try:
                            res = f.result()
                        except BrokenProcessPool:
                            broken = True
                            continue
                        except Exception as exc:  # noqa: BLE001
                            res = TaskFailure(_describe(exc))
                        todo.remove(i)
                        yield i, res
                    if broken:
                        break
            finally:
                for f in futures:
                    f.cancel()
            if broken:  # a worker died: a fresh pool, the unfinished tasks again
                shutdown_pool()
                attempts += 1
                if attempts > self.retries:
                    for i in list(todo):
                        todo.remove(i)
                        yield i, TaskFailure("a worker process died (tried "
                                             f"{self.retries + 1} times)")

    def close(self) -> None:
        pass


class DaskExecutor:
    """A ``distributed`` cluster reached at ``scheduler`` (tcp://HOST:8786) or through
    a scheduler file; or an existing ``client``; with none of these, a ``LocalCluster``
    of ``jobs`` single-threaded worker processes on this machine, started here and shut
    down by :meth:`close`."""

    name = "dask"

    def __init__(self, scheduler: str | None = None, scheduler_file: str | None = None, *,
                 retries: int = 2, timeout: float = 30.0, client=None,
                 jobs: int | None = None, announce: Callable[[str], None] | None = None):
        try:
            import distributed
        except ImportError:
            raise ExecutorError("the dask executor needs dask and distributed: "
                                "pip install 'twrctl[dask]'") from None
        self._distributed = distributed
        self.retries = retries
        self._own = client is None
        self._cluster = None
        if client is None and scheduler is None and scheduler_file is None:
            n = default_jobs() if jobs is None else max(1, int(jobs))
            try:
                self._cluster = distributed.LocalCluster(
                    n_workers=n, threads_per_worker=1, processes=True,
                    dashboard_address=None, host="127.0.0.1")
                client = distributed.Client(self._cluster, set_as_default=False)
            except (OSError, TimeoutError, ValueError, RuntimeError) as exc:
                if self._cluster is not None:
                    self._cluster.close()
                raise ExecutorError(f"cannot start a local Dask cluster: "
                                    f"{_describe(exc)}") from None
            if announce is not None:
                announce(f"started a local Dask cluster of {n} worker process(es) at "
                         f"{self._cluster.scheduler_address} (no --scheduler given)")
        if client is None:
            if scheduler_file is not None and not os.path.exists(scheduler_file):
                raise ExecutorError(f"scheduler file {scheduler_file} does not exist")
            try:
                client = distributed.Client(address=scheduler, scheduler_file=scheduler_file,
                                            timeout=timeout, set_as_default=False)
            except (OSError, TimeoutError, ValueError) as exc:
                where = scheduler or f"the scheduler named in {scheduler_file}"
                raise ExecutorError(f"cannot reach the Dask scheduler at {where}: "
                                    f"{_describe(exc)}") from None
        self.client = client

    @property
    def workers(self) -> int:
        info = self.client.scheduler_info()
        n = sum(w.get("nthreads", 1) for w in info.get("workers", {}).values())
        return max(1, n)

    def run(self, fn: Callable, arglist: Sequence[tuple]) -> Iterator[tuple[int, Any]]:
        arglist = list(arglist)
        futures = [self.client.submit(fn, *args, retries=self.retries, pure=False)
                   for args in arglist]
        index = {f.key: i for i, f in enumerate(futures)}
        finished = set()
        try:
            for f in self._distributed.as_completed(futures, loop=self.client.loop):
                i = index[f.key]
                finished.add(i)
                try:
                    res = f.result()
                except Exception as exc:  # noqa: BLE001 - KilledWorker, task errors
                    res = TaskFailure(_describe(exc))
                f.release()
                yield i, res
        finally:
            left = [f for i, f in enumerate(futures) if i not in finished]
            if left:
                self.client.cancel(left)

    def close(self) -> None:
        if self._own:
            self.client.close()
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None


def make_executor(kind: str = "local", *, jobs: int | None = None,
                  scheduler: str | None = None, scheduler_file: str | None = None,
                  retries: int = 2, announce: Callable[[str], None] | None = None):
    """``local`` (process pool of ``jobs``) or ``dask`` (a distributed cluster; without
    a scheduler, a local one of ``jobs`` workers)."""
    if kind == "local":
        if scheduler or scheduler_file:
            raise ExecutorError("--scheduler/--scheduler-file need --executor dask")
        return LocalExecutor(jobs, retries=retries)
    if kind == "dask":
        if jobs is not None and (scheduler or scheduler_file):
            raise ExecutorError("-j/--jobs sizes a local cluster; the cluster at "
                                "--scheduler/--scheduler-file has its own workers")
        return DaskExecutor(scheduler, scheduler_file, retries=retries, jobs=jobs,
                            announce=announce)
    raise ExecutorError(f"unknown executor {kind!r} (local or dask)")


def blocks(n: int, workers: int, *, per_worker: int = 4, max_size: int = 64) -> list[range]:
    """Split ``n`` cells into coarse tasks: about ``per_worker`` tasks per worker,
    no task larger than ``max_size`` cells (so progress and retries stay fine)."""
    if n <= 0:
        return []
    size = max(1, min(max_size, -(-n // max(1, workers * per_worker))))
    return [range(i, min(n, i + size)) for i in range(0, n, size)]
