"""A study file expanded: field paths checked, axes built, one cell per combination.

:func:`load_study` reads and checks a study file (:mod:`.spec`), checks every
field path against the scenario schema, expands the axes and validates every
cell's scenario; a cell whose scenario does not validate is kept as an error
(with the message) and the study goes on. No simulation runs here.
"""
from __future__ import annotations

import itertools
import json
import math
import typing
from dataclasses import dataclass, fields as dc_fields
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from ...io.guard.limits import LimitError, check_run, check_sweep
from ...io.guard.messages import brief
from ...io.schema.scenario import (MotorSpec, ParamsSpec, Scenario, ScenarioError, read_raw,
                            resolved_dict, set_path, validate)
from ...io.schema.yamlload import YamlError, first_non_finite, read_text as _read_text
from ...models import registry
from ...models.params import Motor, field_names
from ..cache import cell_key
from .spec import (MAX_CELLS, ComputeSpec, RefCell, StudyAxisSpec, StudyFile, study_error,
                   linspace_spec, parse_spec)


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
class StudyAxis:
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
    axes: list[StudyAxis]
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


def _apply(raw: dict, settings: dict[str, Any], source: str) -> dict:
    for path, value in settings.items():
        raw = set_path(raw, [k for k in str(path).split(".") if k], value, source=source)
    return raw


def _expand_axis(i: int, ax: StudyAxisSpec, system: str, source: str) -> StudyAxis:
    where = f"axes[{i}]"
    if ax.cases is not None:
        if not ax.cases:
            raise study_error(source, f"{where}.cases", "an axis of cases has no cases")
        for j, case in enumerate(ax.cases):
            for path in case.set:
                bad = check_field_path(str(path), system)
                if bad:
                    raise study_error(source, f"{where}.cases[{j}].set.{path}",
                               f"not a scenario field: {bad}")
        labels = [c.label for c in ax.cases]
        settings = [dict(c.set) for c in ax.cases]
        name = ax.name
    else:
        bad = check_field_path(ax.path, system)
        if bad:
            raise study_error(source, f"{where}.path", f"{brief(ax.path)} is not a scenario field: {bad}")
        if ax.values is not None:
            values = list(ax.values)
        else:
            try:
                values = (linspace_spec(ax.range) if isinstance(ax.range, str)
                          else ax.range.values())
            except ValueError as exc:
                raise study_error(source, f"{where}.range", str(exc)) from None
        if not values:
            raise study_error(source, f"{where}.values" if ax.values is not None else f"{where}.range",
                       f"the axis over {ax.path} has no values")
        if ax.labels is not None and len(ax.labels) != len(values):
            raise study_error(source, f"{where}.labels", f"{len(ax.labels)} labels for "
                                                  f"{len(values)} values")
        labels = ax.labels or [_label(v) for v in values]
        settings = [{ax.path: v} for v in values]
        name = ax.name or ax.path
    if len(set(labels)) != len(labels):
        dup = next(lb for lb in labels if labels.count(lb) > 1)
        raise study_error(source, where, f"label {brief(dup)} appears twice on axis {brief(name)}")
    return StudyAxis(name, ax.path if ax.cases is None else None, labels, settings, ax.unit)


def _match_refs(spec: StudyFile, axes: list[StudyAxis], source: str) -> None:
    names = [a.name for a in axes]
    for j, rc in enumerate(spec.reference.cells):
        for k, v in rc.at.items():
            if k not in names:
                raise study_error(source, f"reference.cells[{j}].at.{k}",
                           f"no axis named {brief(k)} (axes: {', '.join(names)})")
            labels = axes[names.index(k)].labels
            if _label(v) not in labels:
                raise study_error(source, f"reference.cells[{j}].at.{k}",
                           f"axis {brief(k)} has no value labelled {brief(_label(v))} "
                           f"(labels: {', '.join(labels)})")


def _reference_for(spec: StudyFile, axes: list[StudyAxis], labels: tuple[str, ...],
                   source: str) -> RefCell | None:
    names = [a.name for a in axes]
    hits = [(j, rc) for j, rc in enumerate(spec.reference.cells)
            if all(labels[names.index(k)] == _label(v) for k, v in rc.at.items())]
    if len(hits) > 1:
        raise study_error(source, f"reference.cells[{hits[1][0]}]",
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
    from ...io.schema.scenario import apply_override

    source = str(path)
    p = Path(path)
    text = read_text(p, "study (YAML)")
    raw = read_raw(p, what="study")
    bad = first_non_finite(raw)
    if bad:  # in an axis, a case or set: a study of non-finite values is a typo
        raise study_error(source, bad[0], f"expected a finite number, got {bad[1]}")
    spec = parse_spec(raw, source)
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
            raise study_error(source, f"set.{path_}", f"not a scenario field: {bad}")
    base_raw = _apply(base_raw, spec.set, source)
    for ov in sets:
        base_raw = apply_override(base_raw, ov)
    base_sc = validate(base_raw, source=base_src + (" (with the study's set)" if spec.set
                                                    or sets else ""))
    system = base_sc.plant.system
    axes = [_expand_axis(i, ax, system, source) for i, ax in enumerate(spec.axes)]
    names = [a.name for a in axes]
    if len(set(names)) != len(names):
        raise study_error(source, "axes", f"two axes are named {[n for n in names if names.count(n) > 1][0]!r}")
    if spec.table.columns is not None and spec.table.columns not in names:
        raise study_error(source, "table.columns", f"no axis named {brief(spec.table.columns)} "
                                            f"(axes: {', '.join(names)})")
    n_cells = math.prod(len(a.labels) for a in axes)
    if n_cells > max_cells and not force:
        raise study_error(source, "axes", f"{' x '.join(str(len(a.labels)) for a in axes)} = "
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
