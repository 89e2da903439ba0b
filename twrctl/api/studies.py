"""``run_study``: every cell of a study file, one row per cell."""
from __future__ import annotations

import contextlib
import math
from pathlib import Path

import numpy as np

from .inputs import Overrides, PathLike, assignments, data_frame, need_package

# ------------------------------------------------------------------ studies

#: the per-cell datasets of the study's HDF5 file (io/hdf5/study.py, analysis/study/report.py)
_FILE_CELLS = ("value", "reference", "difference", "status", "note", "record")


class StudyResults:
    """A study's cells: the value of each (a maximum angle or a metric), its reference.

    Attributes
    ----------
    axes : list
        The study's axes (``name``, ``labels``, ``unit``).
    rows : list of Row
        One per cell, in the order of the product of the axes: ``labels``,
        ``status`` (ok, error, skipped), ``value``, ``reference``,
        ``difference``, ``matches``, ``notes``.
    value_units : str
        The unit of every value (``"deg"`` for maximum angles).
    study, run
        The expanded study and its run (cached and computed counts, workers,
        wall time).
    """

    def __init__(self, study, run):
        from ..analysis.study import render_rows, value_units

        self.study = study
        self.run = run
        self.rows = render_rows(study, run)
        self.axes = list(study.axes)
        self.value_units = value_units(study)

    name = property(lambda self: self.study.spec.name)
    #: the command whose ``--json`` is :meth:`document`
    command = "study"

    def document(self, files: dict) -> dict:
        """``twrctl study --json`` (schema ``study``): the counts, every row, and the
        ``files`` :meth:`write` wrote."""
        from ..analysis.study import tally

        st, run = self.study, self.run
        counts = tally(self.rows)
        compute = st.spec.compute
        return {
            "study": self.name,
            "quantity": compute.kind if compute.kind == "max_angle" else compute.value,
            "value_units": self.value_units, "cells": len(st.cells),
            "computed": run.computed, "cached": run.cached, "errors": counts["errors"],
            "compared": counts["compared"], "matching": counts["matching"],
            "tolerance": st.spec.reference.tolerance if counts["compared"] else None,
            "workers": run.workers, "executor": run.executor,
            "wall_time_s": round(run.wall_s, 3), "rows": [row_document(st, r)
                                                          for r in self.rows],
            "output": str(files["hdf5"]), "markdown": str(files["markdown"]),
            "csv": str(files["csv"]), "figure": str(files["figure"])}

    def __repr__(self) -> str:
        shape = " x ".join(str(len(a.labels)) for a in self.axes)
        return (f"<StudyResults {self.name!r}: {shape} cells, {self.run.computed} computed, "
                f"{self.run.cached} cached>")

    def _columns(self) -> tuple[dict[str, list], dict[str, str]]:
        """The per-cell fields of the study's HDF5 file, one entry per cell."""
        ref_unit = self.study.spec.reference.unit
        cols = {"status": [r.status for r in self.rows],
                "value": [math.nan if r.value is None else r.value for r in self.rows],
                "reference": [math.nan if r.reference is None else r.reference
                              for r in self.rows],
                "difference": [math.nan if r.difference is None else r.difference
                               for r in self.rows],
                "note": [" — ".join(r.notes) for r in self.rows]}
        units = {"status": "1", "value": self.value_units, "reference": ref_unit,
                 "difference": ref_unit, "note": "1"}
        return cols, units

    def _dims(self) -> list[str]:
        """Axis names as the study's HDF5 file names its label scales."""
        from ..io.hdf5.study import StudyAxisData, scale_names

        return scale_names([StudyAxisData(a.name, a.path or "", a.unit, a.labels)
                            for a in self.axes], set(_FILE_CELLS) | {"axes"})

    def to_pandas(self, units_in_names: bool = False):
        """One row per cell: a column per axis (its value, or the case's label), then ``status``,
        ``value``, ``reference``, ``difference``, ``matches``, ``note``; units in
        ``df.attrs["units"]`` or the column names.

        Raises
        ------
        ImportError
            If pandas is not installed.
        """
        pd = need_package("pandas", "StudyResults.to_pandas()")
        cols, units = self._columns()
        axes = {}
        for i, a in enumerate(self.axes):  # numbers where the axis is a path over numbers
            values = dict(zip(a.labels, a.numeric or a.labels))
            axes[a.name] = [values[r.labels[i]] for r in self.rows]
        data = {**axes, **cols, "matches": [r.matches for r in self.rows]}
        units = {**{a.name: a.unit or "1" for a in self.axes}, **units, "matches": "1"}
        return data_frame(pd, pd.RangeIndex(len(self.rows), name="cell"), data, units,
                          units_in_names, {"study": self.name})

    def to_xarray(self):
        """The cells as an :class:`xarray.Dataset`, one dimension per axis with its
        labels as coordinate (``value``, ``reference``, ``difference``, ``status``,
        ``note``), as ``xarray.open_dataset`` reads the study's HDF5 file.

        Raises
        ------
        ImportError
            If xarray is not installed.
        """
        xr = need_package("xarray", "StudyResults.to_xarray()")
        shape = self.study.shape
        dims = self._dims()
        cols, units = self._columns()
        text = ("status", "note")  # strings: no units (as in the file)
        data = {k: (dims, np.asarray(v, dtype=str if k in text else float).reshape(shape),
                    {} if k in text else {"units": units[k]}) for k, v in cols.items()}
        coords = {d: (d, np.asarray(a.labels), {"units": a.unit or "1"})
                  for d, a in zip(dims, self.axes)}
        return xr.Dataset(data, coords=coords, attrs={"study_name": self.name})

    def write(self, output: PathLike | None = None, figure: PathLike | None = None) -> dict:
        """Write the study's HDF5, Markdown, CSV and picture as ``twrctl study -o``
        does (default: the study's ``output``); the paths written."""
        from ..analysis.study import write_outputs

        return write_outputs(self.study, self.run, _stem(output), figure)


def labels_of(study, labels) -> dict:
    """A cell's labels by axis name."""
    return {a.name: lab for a, lab in zip(study.axes, labels)}


def row_document(study, r) -> dict:
    """One row of the ``study`` document."""
    return {"labels": labels_of(study, r.labels), "status": r.status, "value": r.value,
            "reference": r.reference, "difference": r.difference, "matches": r.matches,
            "notes": list(r.notes)}


class StudySetup:
    """A study file read, expanded and checked, not yet run (:func:`plan_study`).

    Attributes
    ----------
    study : Study
        The expanded study: ``spec``, ``axes``, ``cells`` (each with its
        ``labels``, ``error`` and cache ``key``).
    """

    #: the command whose ``--json`` is :meth:`document`
    command = "study --dry-run"

    def __init__(self, study):
        self.study = study

    name = property(lambda self: self.study.spec.name)

    def invalid_cells(self) -> list:
        """The cells that do not validate (recorded as errors), those skipped aside."""
        return [c for c in self.study.cells
                if c.error and not (c.reference and c.reference.skip)]

    def states(self, cache) -> list[str]:
        """What a run would do with each cell (``cached``, ``to compute``, ``error``)."""
        from ..analysis.study import cell_states

        return cell_states(self.study, cache)

    def document(self, states: list[str]) -> dict:
        """``twrctl study --dry-run --json`` (schema ``study --dry-run``)."""
        st = self.study
        return {"study": self.name, "cells": len(st.cells),
                "rows": [{"labels": labels_of(st, c.labels), "status": state,
                          "error": c.error or None} for c, state in zip(st.cells, states)]}

    def problems_to_compute(self, cache) -> list:
        """The problems of the cells the cache does not hold (to compile beforehand)."""
        from ..sim.warmup import problems_of

        cells = self.study.cells
        hit = cache.get_many(c.key for c in cells if c.key)
        return problems_of(c.resolved for c in cells
                           if c.key and c.resolved and c.key not in hit)

    def run(self, executor, cache, progress=None) -> StudyResults:
        """Run every cell on ``executor`` with ``cache`` (``progress(done, total,
        cached)``)."""
        from ..analysis.study import run_study as run

        return StudyResults(self.study, run(self.study, executor, cache, progress=progress))


def plan_study(path: PathLike, *, set: Overrides = None, force: bool = False) -> StudySetup:
    """Read, expand and check a study file (as :func:`run_study`) without running it."""
    from ..analysis.study import load_study
    from ..io.schema.examples import resolve

    return StudySetup(load_study(resolve(path) if isinstance(path, str) else path,
                                 assignments(set), force=force))


@contextlib.contextmanager
def study_resources(executor: str = "local", *, jobs: int | None = None,
                    scheduler: str | None = None, scheduler_file: str | None = None,
                    cache: PathLike | bool | None = None, announce=None, report=None):
    """(executor, cell cache) for running studies, both closed afterwards: ``cache``
    as :func:`run_study` takes it; ``announce`` and ``report`` receive the
    executor's and the cache's notes."""
    from ..analysis.cache import open_cache
    from ..analysis.executors import make_executor

    if isinstance(cache, bool) and cache:
        cache = None
    ex = make_executor(executor, jobs=jobs, scheduler=scheduler,
                       scheduler_file=None if scheduler_file is None else str(scheduler_file),
                       announce=announce)
    try:
        store = open_cache(cache or None, enabled=cache is not False, report=report)
    except BaseException:
        ex.close()
        raise
    try:
        yield ex, store
    finally:
        store.close()
        ex.close()


def _stem(output: PathLike | None) -> Path | None:
    if output is None:
        return None
    p = Path(output)
    return p.with_suffix("") if p.suffix.lower() == ".h5" else p


def run_study(path: PathLike, *, set: Overrides = None, jobs: int | None = None,
              executor: str = "local", scheduler: str | None = None,
              scheduler_file: str | None = None, cache: PathLike | bool | None = None,
              force: bool = False, progress=None) -> StudyResults:
    """Run a study file: every cell of the product of its axes.

    The study of ``twrctl study STUDY.yaml``, with the same cell cache: cells
    computed before (by either) are read back, not recomputed.

    Parameters
    ----------
    path : str or Path
        The study YAML file (a base scenario and axes over its fields), or
        ``"example:NAME"`` for a packaged one (``"example:table-6-5"``).
    set : list of str or dict, optional
        Overrides of the base scenario's fields, as ``--set``.
    jobs : int, optional
        Worker processes (default: every core).
    executor : {"local", "dask"}
        The local process pool, or a Dask cluster (``scheduler`` address or
        ``scheduler_file``; without either a local cluster of ``jobs``).
    cache : str, Path, bool or None
        The cell cache folder; None (default): ``$TWRCTL_CACHE`` or
        ``results/.cache`` as the command uses; False: no cache.
    force : bool, default False
        Run beyond the resource limits.
    progress : callable, optional
        ``progress(done, total, cached)`` after each task.

    Returns
    -------
    StudyResults
        One row per cell; ``write()`` writes the command's four files.

    Raises
    ------
    ScenarioError
        If the study file, its base scenario or a cell's field path is invalid.
    LimitError
        If the study is beyond the limits and ``force`` is False.
    RuntimeError
        If the executor cannot be set up (``ExecutorError``).

    Examples
    --------
    >>> res = twrctl.run_study("studies/period.yaml", jobs=2)  # doctest: +SKIP
    >>> res.to_pandas().head()  # doctest: +SKIP
    """
    from ..io.guard.limits import check_jobs

    check_jobs(jobs, "jobs")
    setup = plan_study(path, set=set, force=force)
    with study_resources(executor, jobs=jobs, scheduler=scheduler,
                         scheduler_file=scheduler_file, cache=cache) as (ex, store):
        return setup.run(ex, store, progress)
