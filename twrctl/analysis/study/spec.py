"""What a study file says: its schema (pydantic), checked before any work starts.

A study file (YAML) names a base scenario, the overrides that make it the
study's starting point, the axes (lists, ranges, or labelled cases that set
several fields at once), what to compute per cell (the maximum stabilisable
initial pitch, or one simulation's metrics) and, optionally, reference values
(the thesis's) to print beside twrctl's. This module says what to run; it imports
nothing that runs it (:mod:`.run`).
"""
from __future__ import annotations

import math
from typing import Any, Literal, Union

from pydantic import Field, ValidationError, field_validator, model_validator

from ...io.schema.fields import StrictModel
from ...io.guard.messages import brief
from ...io.schema.scenario import ScenarioError, explain

#: product of axes allowed without ``--force``
MAX_CELLS = 10_000
#: values on one axis, ever (the list is built before the cells are counted)
MAX_AXIS_VALUES = 1_000_000


def linspace_spec(text: str, what: str = "range") -> list[float]:
    """``"lo:hi:step"`` or ``"lo:hi:Nn"`` (:mod:`twrctl.io.schema.ranges`) -> the values."""
    from ...io.schema.ranges import parse_range

    r = parse_range(text, what)
    if r.n > MAX_AXIS_VALUES:
        raise ValueError(f"{what} {brief(text)}: {r.n:,} values, more than "
                         f"{MAX_AXIS_VALUES:,} on one axis")
    return r.values()


class RangeSpec(StrictModel):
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


class CaseSpec(StrictModel):
    label: str
    set: dict[str, Any] = Field(default_factory=dict)


class StudyAxisSpec(StrictModel):
    """One axis: a field ``path`` with ``values`` or a ``range``; or labelled ``cases``."""

    name: str | None = None
    path: str | None = None
    values: list[Any] | None = None
    range: Union[str, RangeSpec, None] = None
    labels: list[str] | None = None
    unit: str = ""
    cases: list[CaseSpec] | None = None

    @model_validator(mode="after")
    def _shape(self) -> "StudyAxisSpec":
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


class ComputeSpec(StrictModel):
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
    from ...sim.metrics import metric_names as names

    return [n for n in names() if n != "convergence"]


class RefCell(StrictModel):
    at: dict[str, Any]
    value: float | None = None
    text: str = ""  # shown instead of a number ("Incapable", "not given")
    note: str = ""  # why twrctl differs or cannot run this cell
    skip: bool = False  # do not compute (e.g. the thesis says the method cannot)


class StudyReference(StrictModel):
    source: str = ""
    unit: str = "deg"
    tolerance: float = 0.1
    cells: list[RefCell] = Field(default_factory=list)


class TableSpec(StrictModel):
    columns: str | None = None  # axis whose values become columns (default: the last)
    digits: int = 1


class StudyFile(StrictModel):
    name: str
    description: str = ""
    base: Union[str, dict[str, Any]]
    set: dict[str, Any] = Field(default_factory=dict)
    compute: ComputeSpec = Field(default_factory=ComputeSpec)
    axes: list[StudyAxisSpec]
    reference: StudyReference = Field(default_factory=StudyReference)
    table: TableSpec = Field(default_factory=TableSpec)
    output: str | None = None  # path stem of the outputs, relative to the working dir

    @field_validator("axes")
    @classmethod
    def _some(cls, v):
        if not v:
            raise ValueError("a study needs at least one axis")
        return v


def study_error(source: str, field_: str | None, msg: str) -> ScenarioError:
    """A mistake in the study file ``source`` at ``field_`` (one line, exit 2)."""
    return ScenarioError(msg, source=source, field=field_)


def parse_spec(raw: dict, source: str) -> StudyFile:
    try:
        return StudyFile.model_validate(raw)
    except ValidationError as exc:
        loc, msg = explain(exc)
        raise study_error(source, loc, msg) from None
