"""The table a scenario's controller uses: built from its design, or read from a file.

``implementation.table`` is ``build`` (tabulate the design over
``implementation.grid``), ``exact`` (no table: the Riccati equation at every
tick) or the path of a table written by ``twrctl lut``, relative to the scenario
file (:func:`twrctl.io.schema.paths.beside`, the one rule for paths in a scenario). A
read table is checked against the design and the grid (:func:`check_table`).

:class:`TableHandle` gets that table once, when first needed, and keeps it: the
simulator, ``lut`` and ``deploy`` share one handle per problem, so a command
builds a table once (a sweep's runs and a parallel sweep's workers included).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..io.schema.paths import beside
from ..io.schema.scenario import ScenarioError
from .build import table_from_problem
from .check import check_table
from ..models.kinds import LAWS
from .design import Design
from .formats import read
from .table import LookupTable, LutError

Grid = tuple[tuple[float, float, float], tuple[float, float, float]]
_UNSET = object()


def table_path(spec: str, source: str | None) -> Path:
    """The file a scenario's ``implementation.table`` names."""
    return beside(spec.strip(), source)


def needs_table(spec: str, controller: str) -> bool:
    """Does ``implementation.table: spec`` give this controller a table?"""
    spec = spec.strip()
    return not (spec == "exact" or (spec == "build" and LAWS[controller].fixed_gain))


def resolve_table(problem: Design, spec: str, grid: Grid, *, lookup: str = "nearest",
                  period_s: float | None = None, name: str | None = None,
                  source: str | None = None) -> LookupTable | None:
    """The table ``spec`` names for ``problem`` (None: fixed LQR gain or exact gains);
    LutError (a :class:`~twrctl.tables.build.TableBuildError` for cells without a gain)
    otherwise."""
    spec = spec.strip()
    if not needs_table(spec, problem.controller):
        return None
    if spec == "build":
        return table_from_problem(problem, *grid, name=name, lookup=lookup, period_s=period_s)
    path = table_path(spec, source)
    table = read(path)
    check_table(table, problem, grid=grid, source=str(path))
    return table


@dataclass(eq=False)
class TableHandle:
    """A scenario's table, resolved (built or read and checked) once, when first needed."""

    design: Design
    spec: str  # implementation.table: build | exact | a path
    grid: Grid
    lookup: str = "nearest"
    period_s: float | None = None
    name: str | None = None
    source: str | None = None  # the scenario file (relative paths are beside it)
    _result: object = field(default=_UNSET, repr=False)

    @classmethod
    def of(cls, design: Design, impl, name: str | None = None,
           source: str | None = None) -> "TableHandle":
        """The handle of an ``implementation:`` section (:class:`ImplementationSpec`)."""
        return cls(design, impl.table, impl.grid.as_tuples(), impl.lookup, impl.period, name,
                   source)

    @property
    def resolved(self) -> bool:
        return self._result is not _UNSET

    def get(self, as_field: str | None = "implementation.table") -> LookupTable | None:
        """The table (None: no table). A table that cannot be had raises a
        ScenarioError naming the scenario and ``as_field``, or with ``as_field=None``
        the LutError itself (its cells, for ``lut`` and ``deploy``)."""
        if self._result is _UNSET:
            try:
                self._result = resolve_table(self.design, self.spec, self.grid,
                                             lookup=self.lookup, period_s=self.period_s,
                                             name=self.name, source=self.source)
            except LutError as exc:
                self._result = exc
        if isinstance(self._result, LutError):
            if as_field is None:
                raise self._result
            raise ScenarioError(str(self._result), source=self.source,
                                field=as_field) from None
        return self._result  # type: ignore[return-value]

    def with_grid(self, grid: Grid | None) -> "TableHandle":
        """This handle, or (another grid) a new one for the same table source."""
        if grid is None or tuple(map(tuple, grid)) == tuple(map(tuple, self.grid)):
            return self
        return TableHandle(self.design, self.spec, grid, self.lookup, self.period_s,
                           self.name, self.source)

    def __getstate__(self):  # a worker process gets the table, not the work of making it
        if self._result is _UNSET:
            try:
                self.get(None)
            except LutError:
                pass
        return self.__dict__.copy()
