"""Running a study: each cell not in the cache computed on an executor, records kept.

Cells are cached by :mod:`twrctl.analysis.cache` as they arrive, so an interrupted
or extended study resumes, and runs sharing one cache share the work.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

from ...io.guard.messages import brief
from ...io.schema.scenario import ScenarioError, validate
from ..cache import code_version
from ..executors import TaskFailure, blocks
from .expand import Study


def error_record(msg: str) -> dict:
    """The record of a cell that could not be computed, with the reason."""
    return {"status": "error", "message": msg, "twrctl_version": code_version()}


def compute_cell(resolved: dict, compute: dict, value_metric: str = "peak_pitch_deg") -> dict:
    """One cell's result record (runs on a worker; errors become records)."""
    from ...sim.engine import simulate
    from ...sim.setup import problem_from_scenario
    from ..sweep import max_angle

    t0 = time.perf_counter()
    try:
        sc = validate(resolved, source="cell")
        problem = problem_from_scenario(sc, source="cell")
    except ScenarioError as exc:
        return error_record(str(exc).removeprefix("cell: "))
    try:
        if compute["kind"] == "max_angle":
            r = max_angle(problem, lo=compute["lo"], hi=compute["hi"], tol=compute["tol"],
                          coarse_step=compute["coarse_step"], jobs=1)
            out = {"value": r.max_angle_deg, "first_unstable_deg": r.first_unstable_deg,
                   "monotone": r.monotone, "note": r.note, "runs": len(r.trials),
                   "trials": [[t.angle_deg, t.outcome] for t in
                              sorted(r.trials, key=lambda t: t.angle_deg)]}
        else:
            r = simulate(problem, record=False)
            out = {"verdict": r.verdict.outcome, "verdict_time": r.verdict.time,
                   "reason": r.verdict.reason, "metrics": r.metrics,
                   "value": r.metrics.get(value_metric)}
    except (ValueError, ArithmeticError) as exc:
        return error_record(f"{type(exc).__name__}: {exc}")
    return {"status": "ok", **out, "elapsed_s": round(time.perf_counter() - t0, 4),
            "twrctl_version": code_version()}


def compute_cells(jobs: list[tuple[dict, dict]], value_metric: str) -> list[dict]:
    """A coarse task: several cells, one after the other."""
    return [compute_cell(res, comp, value_metric) for res, comp in jobs]


@dataclass
class StudyRun:
    records: list[dict | None]  # aligned with study.cells
    computed: int = 0
    cached: int = 0
    failed: int = 0
    wall_s: float = 0.0
    executor: str = "local"
    workers: int = 1
    cells_per_task: int = 1
    shared: int = 0  # cells another run on the same cache computed meanwhile
    repaired: int = 0  # damaged cache records moved aside and recomputed


def _number(v, finite_only: bool = True) -> bool:
    return (isinstance(v, (int, float)) and not isinstance(v, bool)
            and (math.isfinite(v) or not finite_only))


def record_problem(kind: str) -> Callable[[dict], str | None]:
    """What is wrong with a cached record of a ``kind`` cell (None: it may be used)."""
    def check(rec: dict) -> str | None:
        if rec.get("twrctl_version") != code_version():
            return "written by another twrctl version"
        v = rec.get("value")
        if kind == "max_angle":
            if v is not None and not (_number(v) and -90 <= v <= 90):
                return f"value {brief(v, 40)} is not an angle"
            fu = rec.get("first_unstable_deg")
            if fu is not None and not _number(fu):
                return "first_unstable_deg is not a number"
            tr = rec.get("trials", [])
            if not (isinstance(tr, list) and all(
                    isinstance(t, list) and len(t) == 2 and _number(t[0])
                    and isinstance(t[1], str) for t in tr)):
                return "trials are not [angle, outcome] pairs"
        else:
            if v is not None and not _number(v, finite_only=False):
                return f"value {brief(v, 40)} is not a number"
            if not isinstance(rec.get("metrics"), dict) or not isinstance(
                    rec.get("verdict"), str):
                return "no metrics or verdict"
        return None
    return check


def cell_states(study: Study, cache) -> list[str]:
    """What a run would do with each cell: ``error`` (its scenario does not validate),
    ``cached`` (a usable record is in ``cache``) or ``to compute``; nothing is computed."""
    hit = cache.get_many((c.key for c in study.cells if c.key),
                         record_problem(study.spec.compute.kind))
    return ["error" if c.error else ("cached" if c.key in hit else "to compute")
            for c in study.cells]


def run_study(study: Study, executor, cache, *,
              progress: Callable[[int, int, int], None] | None = None,
              cost: dict[str, float] | None = None, batch: int | None = None) -> StudyRun:
    """Compute every cell not in ``cache``; results are cached as they arrive, and runs
    sharing the cache share the work (:func:`twrctl.analysis.cache.share`).

    ``progress(done, total, cached)`` is called after each finished task. ``cost``
    (expected seconds by cell key) starts the costliest cells first, so that a long one
    does not run alone at the end; ``batch``: cells claimed and submitted at once
    (default: a few per worker, leaving the rest to a concurrent run on the cache; a
    larger batch waits less for a batch's slowest cell). Neither changes a record."""
    from ..cache import share

    t0 = time.perf_counter()
    cells = study.cells
    records: list[dict | None] = [None] * len(cells)
    check = record_problem(study.spec.compute.kind)
    hit = cache.get_many((c.key for c in cells if c.key), check)
    todo: dict[str, list[int]] = {}  # key -> the cells it decides
    for i, c in enumerate(cells):
        if c.reference is not None and c.reference.skip:
            records[i] = {"status": "skipped",
                          "message": c.reference.text or "not computed (skip)"}
        elif c.error is not None:
            records[i] = error_record(c.error)
        elif c.key in hit:
            records[i] = {**hit[c.key], "cached": True}
        else:
            todo.setdefault(c.key, []).append(i)
    n_todo = sum(len(v) for v in todo.values())
    run = StudyRun(records, cached=sum(c.key in hit for c in cells), executor=executor.name,
                   workers=executor.workers)
    metric = study.spec.compute.value
    if progress:
        progress(0, n_todo, run.cached)

    def compute(keys: list[str]) -> None:
        first = [todo[k][0] for k in keys]
        # a bisection is one task; cheap single simulations go in blocks
        if study.spec.compute.kind == "max_angle":
            groups = [[i] for i in first]
        else:
            groups = [[first[j] for j in r] for r in blocks(len(first), executor.workers)]
        run.cells_per_task = max([run.cells_per_task] + [len(g) for g in groups])
        args = [([(cells[i].resolved, cells[i].compute) for i in g], metric) for g in groups]
        for gi, res in executor.run(compute_cells, args):
            group = groups[gi]
            if isinstance(res, TaskFailure):
                res = [error_record(f"task failed on the {executor.name} executor: "
                              f"{res.error}")] * len(group)
                run.failed += len(group)
            for i, rec in zip(group, res):
                if rec.get("twrctl_version") != code_version():
                    rec = error_record(f"the worker runs twrctl {rec.get('twrctl_version')}, this "
                                 f"client {code_version()}: results would not match the "
                                 "cache key")
                for k in todo[cells[i].key]:
                    records[k] = rec
                    run.computed += 1
            cache.put_many((cells[i].key, records[i]) for i in group)
            if progress:
                progress(run.computed, n_todo, run.cached + run.shared)

    def found(got: dict[str, dict]) -> None:
        for key, rec in got.items():
            for k in todo[key]:
                records[k] = {**rec, "cached": True}
                run.shared += 1
        if progress:
            progress(run.computed, n_todo, run.cached + run.shared)

    # a batch of claims keeps the pool busy and leaves the rest to a concurrent run
    per_task = 1 if study.spec.compute.kind == "max_angle" else 32
    keys = list(todo)
    if cost:  # longest first (a stable sort: the study's order among equals)
        keys.sort(key=lambda k: -cost.get(k, 0.0))
    share(cache, keys, compute, found, check=check,
          batch=batch or max(2, 2 * executor.workers) * per_task)
    run.repaired = cache.damaged
    run.wall_s = time.perf_counter() - t0
    return run
