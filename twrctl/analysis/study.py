"""Studies: a base scenario, axes over any of its fields, one result per cell.

A study file (YAML) names a base scenario, the overrides that make it the
study's starting point, the axes (lists, ranges, or labelled cases that set
several fields at once), what to compute per cell (the maximum stabilisable
initial pitch, or one simulation's metrics) and, optionally, reference values
(the thesis's) to print beside twrctl's. Every mistake in the file is reported
before any work starts; a cell whose scenario does not validate is recorded as
an error (with the message) and the study goes on. Cells are cached by
:mod:`twrctl.analysis.cache`, so an interrupted or extended study resumes.
"""
from __future__ import annotations

import itertools
import json
import math
import re
import time
import typing
from dataclasses import dataclass, fields as dc_fields
from pathlib import Path
from typing import Any, Callable, Literal, Union

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ..io.scenario import (MotorSpec, ParamsSpec, Scenario, ScenarioError, explain, read_raw,
                           resolved_dict, set_path, validate)
from ..models import registry
from ..models.params import Motor, field_names
from ..io.limits import LimitError, check_run, check_sweep
from ..io.messages import brief
from ..io.yamlload import YamlError, first_non_finite, read_text as _read_text
from .cache import cell_key, code_version
from .executors import TaskFailure, blocks

#: product of axes allowed without ``--force``
MAX_CELLS = 10_000
#: values on one axis, ever (the list is built before the cells are counted)
MAX_AXIS_VALUES = 1_000_000


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


# ------------------------------------------------------------------ schema



def linspace_spec(text: str, what: str = "range") -> list[float]:
    """``"lo:hi:step"`` or ``"lo:hi:Nn"`` (:mod:`twrctl.io.ranges`) -> the values."""
    from ..io.ranges import parse_range

    r = parse_range(text, what)
    if r.n > MAX_AXIS_VALUES:
        raise ValueError(f"{what} {brief(text)}: {r.n:,} values, more than "
                         f"{MAX_AXIS_VALUES:,} on one axis")
    return r.values()


class RangeSpec(_Strict):
    """``start`` to ``stop`` inclusive, in ``num`` values or ``step`` increments."""

    start: float
    stop: float
    num: int | None = None
    step: float | None = None

    @model_validator(mode="after")
    def _one(self) -> "RangeSpec":
        if (self.num is None) == (self.step is None):
            raise ValueError("give exactly one of num and step")
        return self

    def values(self) -> list[float]:
        if self.num is not None:
            return linspace_spec(f"{self.start}:{self.stop}:{self.num}n")
        if self.step == 0 or (self.stop - self.start) * self.step < 0:
            return [] if self.start != self.stop else [self.start]
        n = int(math.floor((self.stop - self.start) / self.step + 1e-9)) + 1
        if n > MAX_AXIS_VALUES:
            raise ValueError(f"range: step {self.step:g} from {self.start:g} to {self.stop:g} "
                             f"is {n:,} values, more than {MAX_AXIS_VALUES:,} on one axis")
        return [round(self.start + k * self.step, 12) for k in range(n)]


class CaseSpec(_Strict):
    label: str
    set: dict[str, Any] = Field(default_factory=dict)


class AxisSpec(_Strict):
    """One axis: a field ``path`` with ``values`` or a ``range``; or labelled ``cases``."""

    name: str | None = None
    path: str | None = None
    values: list[Any] | None = None
    range: Union[str, RangeSpec, None] = None
    labels: list[str] | None = None
    unit: str = ""
    cases: list[CaseSpec] | None = None

    @model_validator(mode="after")
    def _shape(self) -> "AxisSpec":
        if self.cases is not None:
            if self.path or self.values is not None or self.range is not None:
                raise ValueError("an axis has either cases or path with values/range")
            if self.name is None:
                raise ValueError("an axis of cases needs a name")
            return self
        if not self.path:
            raise ValueError("an axis needs a path (a scenario field such as "
                             "controller.kind) or cases")
        if (self.values is None) == (self.range is None):
            raise ValueError("give exactly one of values and range")
        return self


class ComputeSpec(_Strict):
    """What each cell computes. Sweep bounds default to the cell's ``sweep`` section."""

    kind: Literal["max_angle", "simulate"] = "max_angle"
    lo: float | None = None
    hi: float | None = None
    tol: float | None = None
    coarse_step: float | None = None
    value: str = "peak_pitch_deg"  # simulate: the metric shown in the table

    @model_validator(mode="after")
    def _bounds(self) -> "ComputeSpec":
        for name in ("tol", "coarse_step"):
            v = getattr(self, name)
            if v is not None and not v > 0:
                raise ValueError(f"{name}: must be > 0 deg, got {v:g}")
        if self.lo is not None and self.hi is not None and not self.lo < self.hi:
            raise ValueError(f"lo ({self.lo:g}) must be below hi ({self.hi:g})")
        if self.kind == "simulate" and self.value not in metric_names():
            raise ValueError(f"value: unknown metric {brief(self.value)} (metrics: "
                             f"{', '.join(metric_names())})")
        return self


def metric_names() -> list[str]:
    """The metrics a simulation reports (the keys of ``SimResult.metrics``)."""
    from ..sim.engine import metric_names as names

    return [n for n in names() if n != "convergence"]


class RefCell(_Strict):
    at: dict[str, Any]
    value: float | None = None
    text: str = ""  # shown instead of a number ("Incapable", "not given")
    note: str = ""  # why twrctl differs or cannot run this cell
    skip: bool = False  # do not compute (e.g. the thesis says the method cannot)


class StudyReference(_Strict):
    source: str = ""
    unit: str = "deg"
    tolerance: float = 0.1
    cells: list[RefCell] = Field(default_factory=list)


class TableSpec(_Strict):
    columns: str | None = None  # axis whose values become columns (default: the last)
    digits: int = 1


class StudyFile(_Strict):
    name: str
    description: str = ""
    base: Union[str, dict[str, Any]]
    set: dict[str, Any] = Field(default_factory=dict)
    compute: ComputeSpec = Field(default_factory=ComputeSpec)
    axes: list[AxisSpec]
    reference: StudyReference = Field(default_factory=StudyReference)
    table: TableSpec = Field(default_factory=TableSpec)
    output: str | None = None  # path stem of the outputs, relative to the working dir

    @field_validator("axes")
    @classmethod
    def _some(cls, v):
        if not v:
            raise ValueError("a study needs at least one axis")
        return v


# ------------------------------------------------------------------ field paths

def _submodel(annotation) -> type[BaseModel] | None:
    """The pydantic model inside an annotation (unwrapping Optional/Annotated)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        m = _submodel(arg)
        if m is not None:
            return m
    return None


MOTOR_FIELDS = [f.name for f in dc_fields(Motor) if f.name not in ("name", "source")]


def check_field_path(path: str, system: str) -> str | None:
    """None if ``path`` names a scenario field, else what is wrong with it."""
    keys = [k for k in path.split(".")]
    if not all(keys):
        return f"{brief(path)} is not a dotted field path"
    model: type[BaseModel] | None = Scenario
    for i, k in enumerate(keys):
        here = ".".join(keys[:i]) or "the scenario"
        if model is None:
            return f"{here} is a value, it has no field {brief(k)}"
        if k not in model.model_fields:
            extra: list[str] = []
            try:
                plant = registry.get(system)
            except (KeyError, registry.PlantError):
                plant = None  # the scenario's validation says so
            if model is ParamsSpec and plant is not None:
                extra = field_names(plant.params)
            elif model is MotorSpec and plant is not None:
                extra = MOTOR_FIELDS if plant.motor else []
            if k in extra and i == len(keys) - 1:
                return None
            known = list(model.model_fields) + extra
            return f"{here} has no field {brief(k)} (fields: {', '.join(known)})"
        model = _submodel(model.model_fields[k].annotation)
    return None


# ------------------------------------------------------------------ expansion

def _label(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (dict, list)):
        return json.dumps(v, separators=(",", ":"))
    return "null" if v is None else str(v)


@dataclass
class Axis:
    name: str
    path: str | None  # None for an axis of cases
    labels: list[str]
    settings: list[dict[str, Any]]  # per value: dotted path -> value
    unit: str = ""

    @property
    def numeric(self) -> list[float] | None:
        """The values as numbers, when this is a path axis over numbers."""
        if self.path is None:
            return None
        vals = [s[self.path] for s in self.settings]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            return [float(v) for v in vals]
        return None


@dataclass
class Cell:
    index: tuple[int, ...]
    labels: tuple[str, ...]
    resolved: dict | None  # None when the cell's scenario is invalid
    compute: dict | None  # the computation, bounds filled in
    key: str | None
    error: str | None = None
    reference: RefCell | None = None


@dataclass
class Study:
    spec: StudyFile
    source: str
    text: str  # the study file as written (stored with results)
    axes: list[Axis]
    cells: list[Cell]
    base_resolved: dict

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a.labels) for a in self.axes)

    @property
    def output_stem(self) -> Path:
        if self.spec.output:
            return Path(self.spec.output)
        return Path("results") / "studies" / Path(self.source).stem

    def command(self) -> str:
        return f"twrctl study {self.source}"


def _err(source: str, field_: str | None, msg: str) -> ScenarioError:
    return ScenarioError(msg, source=source, field=field_)


def _parse_spec(raw: dict, source: str) -> StudyFile:
    try:
        return StudyFile.model_validate(raw)
    except ValidationError as exc:
        loc, msg = explain(exc)
        raise _err(source, loc, msg) from None


def _apply(raw: dict, settings: dict[str, Any], source: str) -> dict:
    for path, value in settings.items():
        raw = set_path(raw, [k for k in str(path).split(".") if k], value, source=source)
    return raw


def _expand_axis(i: int, ax: AxisSpec, system: str, source: str) -> Axis:
    where = f"axes[{i}]"
    if ax.cases is not None:
        if not ax.cases:
            raise _err(source, f"{where}.cases", "an axis of cases has no cases")
        for j, case in enumerate(ax.cases):
            for path in case.set:
                bad = check_field_path(str(path), system)
                if bad:
                    raise _err(source, f"{where}.cases[{j}].set.{path}",
                               f"not a scenario field: {bad}")
        labels = [c.label for c in ax.cases]
        settings = [dict(c.set) for c in ax.cases]
        name = ax.name
    else:
        bad = check_field_path(ax.path, system)
        if bad:
            raise _err(source, f"{where}.path", f"{brief(ax.path)} is not a scenario field: {bad}")
        if ax.values is not None:
            values = list(ax.values)
        else:
            try:
                values = (linspace_spec(ax.range) if isinstance(ax.range, str)
                          else ax.range.values())
            except ValueError as exc:
                raise _err(source, f"{where}.range", str(exc)) from None
        if not values:
            raise _err(source, f"{where}.values" if ax.values is not None else f"{where}.range",
                       f"the axis over {ax.path} has no values")
        if ax.labels is not None and len(ax.labels) != len(values):
            raise _err(source, f"{where}.labels", f"{len(ax.labels)} labels for "
                                                  f"{len(values)} values")
        labels = ax.labels or [_label(v) for v in values]
        settings = [{ax.path: v} for v in values]
        name = ax.name or ax.path
    if len(set(labels)) != len(labels):
        dup = next(lb for lb in labels if labels.count(lb) > 1)
        raise _err(source, where, f"label {brief(dup)} appears twice on axis {brief(name)}")
    return Axis(name, ax.path if ax.cases is None else None, labels, settings, ax.unit)


def _match_refs(spec: StudyFile, axes: list[Axis], source: str) -> None:
    names = [a.name for a in axes]
    for j, rc in enumerate(spec.reference.cells):
        for k, v in rc.at.items():
            if k not in names:
                raise _err(source, f"reference.cells[{j}].at.{k}",
                           f"no axis named {brief(k)} (axes: {', '.join(names)})")
            labels = axes[names.index(k)].labels
            if _label(v) not in labels:
                raise _err(source, f"reference.cells[{j}].at.{k}",
                           f"axis {brief(k)} has no value labelled {brief(_label(v))} "
                           f"(labels: {', '.join(labels)})")


def _reference_for(spec: StudyFile, axes: list[Axis], labels: tuple[str, ...],
                   source: str) -> RefCell | None:
    names = [a.name for a in axes]
    hits = [(j, rc) for j, rc in enumerate(spec.reference.cells)
            if all(labels[names.index(k)] == _label(v) for k, v in rc.at.items())]
    if len(hits) > 1:
        raise _err(source, f"reference.cells[{hits[1][0]}]",
                   f"cell {dict(zip(names, labels))} is matched by reference.cells"
                   f"[{hits[0][0]}] too")
    return hits[0][1] if hits else None


def compute_for(spec: ComputeSpec, sc: Scenario) -> dict:
    """The computation of one cell with every bound filled in (part of its cache key)."""
    if spec.kind == "max_angle":
        sw = sc.sweep
        return {"kind": "max_angle",
                "lo": sw.lo if spec.lo is None else spec.lo,
                "hi": sw.hi if spec.hi is None else spec.hi,
                "tol": sw.tol if spec.tol is None else spec.tol,
                "coarse_step": sw.coarse_step if spec.coarse_step is None else spec.coarse_step}
    return {"kind": "simulate"}


#: scenario fields a computation does not read (left out of its cache key)
IGNORED = {"max_angle": ("initial.pitch", "sweep", "simulation.record_every"),
           "simulate": ("simulation.record_every", "sweep")}


def read_text(path: Path, what: str) -> str:
    try:
        return _read_text(path, what)
    except YamlError as exc:
        raise ScenarioError(str(exc)) from None


def load_study(path: str | Path, sets: list[str] | tuple[str, ...] = (), *,
               force: bool = False, max_cells: int = MAX_CELLS) -> Study:
    """Read, check and expand a study file; no simulation runs here."""
    from ..io.scenario import apply_override

    source = str(path)
    p = Path(path)
    text = read_text(p, "study (YAML)")
    raw = read_raw(p, what="study")
    bad = first_non_finite(raw)
    if bad:  # in an axis, a case or set: a study of non-finite values is a typo
        raise _err(source, bad[0], f"expected a finite number, got {bad[1]}")
    spec = _parse_spec(raw, source)
    if isinstance(spec.base, str):
        base_path = (p.parent / spec.base)
        base_raw = read_raw(base_path, what="base scenario")
        base_src = str(base_path)
    else:
        base_raw, base_src = dict(spec.base), f"{source}: base"
    for path_, _ in spec.set.items():
        system = (base_raw.get("plant") or {}).get("system", "twr") if isinstance(
            base_raw.get("plant"), dict) else "twr"
        bad = check_field_path(str(path_), system)
        if bad:
            raise _err(source, f"set.{path_}", f"not a scenario field: {bad}")
    base_raw = _apply(base_raw, spec.set, source)
    for ov in sets:
        base_raw = apply_override(base_raw, ov)
    base_sc = validate(base_raw, source=base_src + (" (with the study's set)" if spec.set
                                                    or sets else ""))
    system = base_sc.plant.system
    axes = [_expand_axis(i, ax, system, source) for i, ax in enumerate(spec.axes)]
    names = [a.name for a in axes]
    if len(set(names)) != len(names):
        raise _err(source, "axes", f"two axes are named {[n for n in names if names.count(n) > 1][0]!r}")
    if spec.table.columns is not None and spec.table.columns not in names:
        raise _err(source, "table.columns", f"no axis named {brief(spec.table.columns)} "
                                            f"(axes: {', '.join(names)})")
    n_cells = math.prod(len(a.labels) for a in axes)
    if n_cells > max_cells and not force:
        raise _err(source, "axes", f"{' x '.join(str(len(a.labels)) for a in axes)} = "
                                   f"{n_cells} cells is beyond the limit of {max_cells}; "
                                   "narrow the axes or pass --force")
    _match_refs(spec, axes, source)
    cells = []
    for idx in itertools.product(*(range(len(a.labels)) for a in axes)):
        labels = tuple(a.labels[i] for a, i in zip(axes, idx))
        cell_raw = base_raw
        for a, i in zip(axes, idx):
            cell_raw = _apply(cell_raw, a.settings[i], source)
        ref = _reference_for(spec, axes, labels, source)
        try:
            sc = validate(cell_raw, source="cell")
        except ScenarioError as exc:
            cells.append(Cell(idx, labels, None, None, None, error=str(exc).removeprefix(
                "cell: "), reference=ref))
            continue
        res = resolved_dict(sc)
        comp = compute_for(spec.compute, sc)
        _check_cell_cost(res, comp, labels, source, force)
        key = cell_key(res, comp, ignore=IGNORED[comp["kind"]])
        cells.append(Cell(idx, labels, res, comp, key, reference=ref))
    return Study(spec, source, text, axes, cells, resolved_dict(base_sc))


def _check_cell_cost(resolved: dict, comp: dict, labels: tuple[str, ...], source: str,
                     force: bool) -> None:
    """A cell beyond a resource limit refuses the whole study before any work starts."""
    where = f"{source}: cell ({', '.join(labels)})"
    try:
        check_run(resolved, record=False, force=force, source=where)
        if comp["kind"] == "max_angle":
            check_sweep(comp["lo"], comp["hi"], comp["tol"], comp["coarse_step"], force=force,
                        names=("compute.lo", "compute.hi", "compute.tol",
                               "compute.coarse_step"), source=where)
    except LimitError as exc:
        raise ScenarioError(str(exc)) from None


# ------------------------------------------------------------------ per-cell work

def _error(msg: str) -> dict:
    return {"status": "error", "message": msg, "twrctl_version": code_version()}


def compute_cell(resolved: dict, compute: dict, value_metric: str = "peak_pitch_deg") -> dict:
    """One cell's result record (runs on a worker; errors become records)."""
    from ..sim.engine import simulate
    from ..sim.setup import problem_from_scenario
    from .sweep import max_angle

    t0 = time.perf_counter()
    try:
        sc = validate(resolved, source="cell")
        problem = problem_from_scenario(sc, source="cell")
    except ScenarioError as exc:
        return _error(str(exc).removeprefix("cell: "))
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
        return _error(f"{type(exc).__name__}: {exc}")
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


def run_study(study: Study, executor, cache, *,
              progress: Callable[[int, int, int], None] | None = None) -> StudyRun:
    """Compute every cell not in ``cache``; results are cached as they arrive, and runs
    sharing the cache share the work (:func:`twrctl.analysis.cache.share`).

    ``progress(done, total, cached)`` is called after each finished task."""
    from .cache import share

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
            records[i] = _error(c.error)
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
                res = [_error(f"task failed on the {executor.name} executor: "
                              f"{res.error}")] * len(group)
                run.failed += len(group)
            for i, rec in zip(group, res):
                if rec.get("twrctl_version") != code_version():
                    rec = _error(f"the worker runs twrctl {rec.get('twrctl_version')}, this "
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
    share(cache, list(todo), compute, found, check=check,
          batch=max(2, 2 * executor.workers) * per_task)
    run.repaired = cache.damaged
    run.wall_s = time.perf_counter() - t0
    return run


# ------------------------------------------------------------------ tables

@dataclass
class Row:
    """One cell as it is rendered."""

    labels: tuple[str, ...]
    status: str  # ok | error | skipped
    value: float | None
    shown: str  # twrctl's value as printed
    reference: float | None
    reference_shown: str
    difference: float | None
    matches: bool | None  # None: nothing to compare
    notes: list[str]  # the explanations printed for the cell (the author's first)
    message: str = ""


def _fmt(v: float | None, digits: int) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def render_rows(study: Study, run: StudyRun) -> list[Row]:
    spec = study.spec
    tol = spec.reference.tolerance
    digits = spec.table.digits
    out = []
    for c, rec in zip(study.cells, run.records):
        rec = rec or _error("not computed")
        ref = c.reference
        rv = ref.value if ref else None
        rshown = (ref.text or _fmt(rv, digits)) if ref and (ref.text or rv is not None) \
            else "—"
        status = rec["status"]
        value = rec.get("value") if status == "ok" else None
        if status == "ok":
            if spec.compute.kind == "max_angle" and value is None:
                shown = f"< {c.compute['lo'] + c.compute['tol']:g}"
            else:
                shown = _fmt(value, digits)
                if spec.compute.kind == "simulate" and rec.get("verdict") != "stabilised":
                    shown += f" ({rec.get('verdict')})"
        else:
            shown = status
        diff = None if (value is None or rv is None) else round(value - rv, 10)
        matches = None if diff is None else abs(diff) <= tol + 1e-9
        auto = []  # what the run itself says
        if status == "error":
            auto.append(rec.get("message", ""))
        elif status == "ok" and rec.get("note"):
            auto.append(rec["note"])
        need = status != "ok" or matches is False
        if need and status == "ok" and rec.get("first_unstable_deg") is not None:
            first = rec["first_unstable_deg"]
            how = next((o for a, o in rec.get("trials", []) if a == first), "failed")
            auto.append(f"twrctl's first failing pitch, {first:g} deg, ended in {how}")
        notes = [n for n in [ref.note if ref else ""] + auto if n]
        if need and not (ref and ref.note):
            notes.insert(0, "could not run" if status == "error" else
                         "differs; no explanation recorded" if matches is False else "")
        out.append(Row(c.labels, status, value, shown, rv, rshown, diff, matches,
                       [n for n in notes if n], rec.get("message", "")))
    return out


def _column_axis(study: Study) -> int | None:
    if len(study.axes) < 2:
        return None
    names = [a.name for a in study.axes]
    return names.index(study.spec.table.columns) if study.spec.table.columns else len(names) - 1


def markdown(study: Study, run: StudyRun, rows: list[Row]) -> str:
    spec = study.spec
    unit = spec.reference.unit if spec.compute.kind == "max_angle" else ""
    has_ref = any(r.reference is not None or r.reference_shown != "—" for r in rows)
    col = _column_axis(study)
    row_axes = [i for i in range(len(study.axes)) if i != col]
    col_labels = study.axes[col].labels if col is not None else [""]
    notes: list[str] = []

    def cell_text(r: Row) -> list[str]:
        shown = r.shown
        for n in r.notes:  # the same explanation keeps one number
            if n not in notes:
                notes.append(n)
        if r.notes:
            shown += f" [{', '.join(str(notes.index(n) + 1) for n in r.notes)}]"
        if not has_ref:
            return [shown]
        d = "—" if r.difference is None else f"{r.difference:+.{spec.table.digits}f}"
        if r.matches is True:
            d += " ✓"
        return [r.reference_shown, shown, d]

    sub = ["thesis", "twrctl", "Δ"] if has_ref else [spec.compute.value
                                                     if spec.compute.kind == "simulate"
                                                     else "max angle"]
    head = [study.axes[i].name for i in row_axes]
    for cl in col_labels:
        u = study.axes[col].unit if col is not None else ""
        prefix = f"{cl} {u}".strip() + " " if col is not None else ""
        head += [f"{prefix}{s}" for s in sub]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    by_labels = {r.labels: r for r in rows}
    for idx in itertools.product(*(range(len(study.axes[i].labels)) for i in row_axes)):
        cells = [study.axes[i].labels[j] for i, j in zip(row_axes, idx)]
        for k in range(len(col_labels)):
            full = list(idx)
            if col is not None:
                full.insert(col, k)
            labels = tuple(study.axes[a].labels[j] for a, j in enumerate(full))
            cells += cell_text(by_labels[labels])
        lines.append("| " + " | ".join(cells) + " |")
    n_ref = sum(r.matches is not None for r in rows)
    n_ok = sum(r.matches is True for r in rows)
    n_err = sum(r.status == "error" for r in rows)
    n_skip = sum(r.status == "skipped" for r in rows)
    total_cpu = sum((rec or {}).get("elapsed_s", 0.0) for rec in run.records)
    head_lines = [f"# {spec.name}", ""]
    if spec.description:
        head_lines += [spec.description.strip(), ""]
    what = ("maximum stabilisable initial pitch [deg]" if spec.compute.kind == "max_angle"
            else f"{spec.compute.value} of one simulation")
    head_lines += [
        f"Regenerate with: `{study.command()}`", "",
        f"Each cell: {what}." + (f" Thesis values from {spec.reference.source}; Δ = twrctl − "
                                 f"thesis; ✓ = within {spec.reference.tolerance:g} {unit}."
                                 if has_ref else ""), "",
        f"{len(rows)} cells: {n_ok} of {n_ref} compared match the thesis, "
        f"{n_ref - n_ok} differ, {n_err} could not run, {n_skip} not computed. "
        f"twrctl {code_version()}; cell compute time {total_cpu:.0f} s "
        f"({run.computed} computed in this run in {run.wall_s:.0f} s wall on "
        f"{run.workers} {run.executor} worker(s), {run.cached} from the cache).", ""]
    tail = ["", "Notes:", ""] + [f"{i}. {n}" for i, n in enumerate(notes, 1)] if notes else []
    return "\n".join(head_lines + lines + tail) + "\n"


def csv_text(study: Study, rows: list[Row]) -> str:
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([a.name for a in study.axes] + ["status", "twrctl", "reference",
                                              "reference_text", "difference", "matches",
                                              "note"])
    for r in rows:
        ref_text = r.reference_shown if r.reference is None and r.reference_shown != "—" else ""
        w.writerow(list(r.labels) + [
            r.status, "" if r.value is None else repr(r.value),
            "" if r.reference is None else repr(r.reference), ref_text,
            "" if r.difference is None else f"{r.difference:.6g}",
            "" if r.matches is None else str(r.matches).lower(), " — ".join(r.notes)])
    return buf.getvalue()


def value_units(study: Study) -> str:
    if study.spec.compute.kind == "max_angle":
        return "deg"
    from ..sim.engine import metric_units

    return metric_units(study.spec.compute.value)


_CELL_FIELDS = ("value", "reference", "difference", "status", "note", "record")


def _label_scales(f, study: Study, string_dtype) -> None:
    """Each axis's labels as a dimension scale of every per-cell dataset, so that
    ``xarray.open_dataset(f, engine="h5netcdf").value.sel(supply="12")`` works."""
    import numpy as np

    taken = set(_CELL_FIELDS) | {"axes"}
    for i, a in enumerate(study.axes):
        name = a.name.replace("/", "_") or f"axis_{i}"
        name = f"axis_{name}" if name in taken else name
        taken.add(name)
        d = f.create_dataset(name, data=np.array(a.labels, dtype=object), dtype=string_dtype)
        d.attrs["units"] = a.unit or "1"
        d.attrs["description"] = f"labels of axis {i} ({a.path or 'cases'})"
        d.make_scale(name)
        for k in _CELL_FIELDS:
            f[k].dims[i].attach_scale(d)


def write_hdf5(path: Path, study: Study, run: StudyRun, rows: list[Row]) -> None:
    import datetime as _dt

    import h5py
    import numpy as np

    from ..io.atomic import atomic_path

    shape = study.shape
    nan = float("nan")

    def arr(vals, dtype=float):
        return np.array(vals, dtype=dtype).reshape(shape)

    s = h5py.string_dtype()
    with atomic_path(path, suffix=".h5.tmp") as tmp, h5py.File(tmp, "w") as f:
        d = f.create_dataset("value", data=arr([nan if r.value is None else r.value
                                                for r in rows]))
        d.attrs["units"] = value_units(study)
        d.attrs["description"] = ("maximum stabilisable initial pitch" if
                                  study.spec.compute.kind == "max_angle"
                                  else study.spec.compute.value) + "; NaN = no value"
        d = f.create_dataset("reference", data=arr([nan if r.reference is None else r.reference
                                                    for r in rows]))
        d.attrs["units"] = study.spec.reference.unit
        d.attrs["description"] = f"reference value ({study.spec.reference.source}); NaN = none"
        d = f.create_dataset("difference", data=arr([nan if r.difference is None
                                                     else r.difference for r in rows]))
        d.attrs["units"] = study.spec.reference.unit
        for name, vals in (("status", [r.status for r in rows]),
                           ("note", [" — ".join(r.notes) for r in rows]),
                           ("record", [json.dumps(rec) for rec in run.records])):
            f.create_dataset(name, data=np.array(vals, dtype=object).reshape(shape), dtype=s)
        _label_scales(f, study, s)
        g = f.create_group("axes")
        for i, a in enumerate(study.axes):
            ga = g.create_group(f"{i}")
            ga.attrs["name"] = a.name
            ga.attrs["path"] = a.path or ""
            ga.attrs["units"] = a.unit
            ga.create_dataset("labels", data=np.array(a.labels, dtype=object), dtype=s)
            ga.create_dataset("settings", data=np.array([json.dumps(x) for x in a.settings],
                                                        dtype=object), dtype=s)
        f.attrs.update({"study": study.text, "study_name": study.spec.name,
                        "command": study.command(), "twrctl_version": code_version(),
                        "compute": json.dumps(study.spec.compute.model_dump()),
                        "base_scenario": yaml.safe_dump(study.base_resolved, sort_keys=False),
                        "base_scenario_json": json.dumps(study.base_resolved, default=str),
                        "created": _dt.datetime.now(_dt.timezone.utc).isoformat()})


def plot(path: Path, study: Study, rows: list[Row]) -> None:
    """Heat map for two numeric axes; lines over a numeric column axis of 3 or more values
    (one per combination of the other axes; a cell without a value is a gap); otherwise
    grouped bars with the reference marked. In the format of ``path``'s suffix."""
    from .plots import save_figure

    save_figure(study_figure(study, rows), path)


def study_figure(study: Study, rows: list[Row]):
    """The figure of :func:`plot` (legends beside the data, title at most two lines)."""
    import matplotlib

    matplotlib.rcParams["text.parse_math"] = False  # names and labels are user text
    import numpy as np

    from .plots import fit_text, legend_right, new_figure

    units = value_units(study)
    label = ("max. initial pitch" if study.spec.compute.kind == "max_angle"
             else study.spec.compute.value) + f" [{units}]"
    by = {r.labels: r for r in rows}
    num = [a.numeric for a in study.axes]
    if len(study.axes) == 2 and all(n and len(n) > 1 for n in num):
        ay, ax_ = study.axes
        z = np.array([[np.nan if by[(ly, lx)].value is None else by[(ly, lx)].value
                       for lx in ax_.labels] for ly in ay.labels])
        fig = new_figure(7, 5)
        axp = fig.subplots()
        m = axp.pcolormesh(num[1], num[0], z, shading="nearest", cmap="viridis")
        fig.colorbar(m, ax=axp, label=label)
        for (iy, ix), v in np.ndenumerate(z):
            if np.isfinite(v):
                axp.text(num[1][ix], num[0][iy], f"{v:.{study.spec.table.digits}f}",
                         ha="center", va="center", fontsize=7, color="w")
        axp.set_xlabel(f"{ax_.name} [{ax_.unit}]" if ax_.unit else ax_.name)
        axp.set_ylabel(f"{ay.name} [{ay.unit}]" if ay.unit else ay.name)
    elif (col := _column_axis(study)) is not None and num[col] and len(num[col]) > 2:
        # a numeric column axis with 3 or more values: one line per combination of the others
        row_axes = [i for i in range(len(study.axes)) if i != col]
        groups = list(itertools.product(*(range(len(study.axes[i].labels)) for i in row_axes)))
        cax = study.axes[col]
        fig = new_figure(9.5, 5)
        axp = fig.subplots()
        styles = itertools.cycle([(ls, mk) for ls in ("-", "--", ":", "-.")
                                  for mk in ("o", "s", "^", "v", "D")])
        for g in groups:
            vs, refs = [], []
            for k in range(len(cax.labels)):
                full = list(g)
                full.insert(col, k)
                r = by[tuple(study.axes[a].labels[j] for a, j in enumerate(full))]
                vs.append(np.nan if r.value is None else r.value)
                refs.append(np.nan if r.reference is None else r.reference)
            ls, mk = next(styles)
            axp.plot(num[col], vs, ls=ls, marker=mk, ms=4,
                     label=", ".join(study.axes[i].labels[j] for i, j in zip(row_axes, g)))
            if any(np.isfinite(refs)):
                axp.plot(num[col], refs, "kx", ms=7)
        axp.set_xlabel(f"{cax.name} [{cax.unit}]" if cax.unit else cax.name)
        axp.set_ylabel(label)
        legend_right(axp, fontsize=7)
        axp.grid(alpha=0.3)
    else:
        col = _column_axis(study)
        row_axes = [i for i in range(len(study.axes)) if i != col]
        groups = list(itertools.product(*(range(len(study.axes[i].labels)) for i in row_axes)))
        series = study.axes[col].labels if col is not None else [""]
        fig = new_figure(9.5, 1.2 + 0.45 * len(groups) * max(1, len(series)) ** 0.6)
        axp = fig.subplots()
        h = 0.8 / len(series)
        for k, sl in enumerate(series):
            ys, vs, refs = [], [], []
            for gi, g in enumerate(groups):
                full = list(g)
                if col is not None:
                    full.insert(col, k)
                r = by[tuple(study.axes[a].labels[j] for a, j in enumerate(full))]
                ys.append(gi + (k - (len(series) - 1) / 2) * h)
                vs.append(np.nan if r.value is None else r.value)
                if r.value is None:
                    axp.text(0, ys[-1], f" {r.shown}", va="center", fontsize=7, color="0.4")
                refs.append(np.nan if r.reference is None else r.reference)
            u = study.axes[col].unit if col is not None else ""
            axp.barh(ys, vs, height=h * 0.9, label=f"{sl} {u}".strip() or "twrctl")
            axp.plot(refs, ys, "k|", markersize=12, mew=2,
                     label="thesis" if k == 0 and any(np.isfinite(refs)) else None)
        axp.set_yticks(range(len(groups)))
        axp.set_yticklabels([", ".join(study.axes[i].labels[j] for i, j in zip(row_axes, g))
                             for g in groups], fontsize=8)
        axp.invert_yaxis()
        axp.set_xlabel(label)
        legend_right(axp)
        axp.grid(axis="x", alpha=0.3)
    axp.set_title(fit_text(study.spec.name, fig.get_figwidth() * 0.7, 10), fontsize=10)
    return fig


def output_paths(study: Study, stem: Path | None = None,
                 figure: Path | None = None) -> dict[str, Path]:
    """The four outputs of a study: HDF5, Markdown, CSV and a picture (PNG unless
    ``figure`` names another path) next to each other."""
    stem = Path(stem) if stem is not None else study.output_stem
    if not stem.name or stem.name in (".", ".."):
        from ..io.targets import TargetError
        raise TargetError(f"-o {stem}: expected a path stem such as results/studies/name")
    out = {k: stem.with_name(stem.name + ext) for k, ext in
           (("hdf5", ".h5"), ("markdown", ".md"), ("csv", ".csv"), ("figure", ".png"))}
    if figure is not None:
        out["figure"] = Path(figure)
    return out


def write_outputs(study: Study, run: StudyRun, stem: Path | None = None,
                  figure: Path | None = None) -> dict[str, Path]:
    """HDF5, Markdown, CSV and the picture next to each other (each written atomically)."""
    from ..io.atomic import write_text

    rows = render_rows(study, run)
    out = output_paths(study, stem, figure)
    write_hdf5(out["hdf5"], study, run, rows)
    write_text(out["markdown"], markdown(study, run, rows))
    write_text(out["csv"], csv_text(study, rows))
    plot(out["figure"], study, rows)
    return out
