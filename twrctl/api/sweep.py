"""``max_angle``: the largest stabilisable initial pitch (the sweep-angle search)."""
from __future__ import annotations

import numpy as np

from dataclasses import dataclass
from typing import Any

from .inputs import Overrides, PathLike, data_frame, need_package, resolve_scenario

# ------------------------------------------------------------------ maximum angle

class AngleSearch:
    """The maximum stabilisable initial pitch and every verdict it rests on.

    Attributes
    ----------
    max_angle_deg : float or None
        The largest stabilised pitch below the first failure [deg] (None: the
        lowest angle already fails).
    first_unstable_deg : float or None
        The first failing pitch [deg].
    monotone : bool
        False when coarse angles above the first failure are stabilised again
        (``note`` says where).
    trials : list of Trial
        Every judged angle: ``angle_deg``, ``outcome``, ``time`` [s], ``phase``.
    raw : twrctl.analysis.sweep.SweepResult
    """

    def __init__(self, raw, scenario=None):
        self.raw = raw
        self.scenario = scenario

    max_angle_deg = property(lambda self: self.raw.max_angle_deg)
    first_unstable_deg = property(lambda self: self.raw.first_unstable_deg)
    monotone = property(lambda self: self.raw.monotone)
    note = property(lambda self: self.raw.note)
    trials = property(lambda self: sorted(self.raw.trials, key=lambda t: t.angle_deg))

    def __repr__(self) -> str:
        ans = "none" if self.max_angle_deg is None else f"{self.max_angle_deg:g} deg"
        return f"<AngleSearch: maximum {ans}, {len(self.trials)} runs>"

    #: the command whose ``--json`` is :meth:`document`
    command = "sweep-angle"

    def document(self, output: PathLike, figure: PathLike | None = None) -> dict:
        """``twrctl sweep-angle --json`` (schema ``sweep-angle``), also the file it
        writes: :meth:`as_dict` and the files written."""
        out = {**self.as_dict(), "output": str(output)}
        if figure is not None:
            out["figure"] = str(figure)
        return out

    def as_dict(self) -> dict:
        """The search as ``twrctl sweep-angle --json`` reports it (without file paths)."""
        out = {"scenario": self.scenario.name if self.scenario is not None else None,
               **self.raw.as_dict()}
        if self.scenario is not None and self.scenario.reference.max_angle_deg is not None:
            out["thesis_max_angle_deg"] = self.scenario.reference.max_angle_deg
        return out

    def _columns(self):
        tr = self.trials
        return ([t.angle_deg for t in tr],
                {"outcome": np.array([str(t.outcome) for t in tr], dtype=object),
                 "time": np.array([np.nan if t.time is None else t.time for t in tr], float),
                 "phase": np.array([t.phase for t in tr], dtype=object)},
                {"outcome": "1", "time": "s", "phase": "1"})

    def to_pandas(self, units_in_names: bool = False):
        """One row per judged angle, indexed by ``pitch`` [deg]: outcome, time [s], phase.

        Raises
        ------
        ImportError
            If pandas is not installed.
        """
        pd = need_package("pandas", "AngleSearch.to_pandas()")
        angles, cols, units = self._columns()
        return data_frame(pd, pd.Index(angles, name="pitch"), cols, units, units_in_names,
                          {"max_angle_deg": self.max_angle_deg}, {"pitch": "deg"})

    def to_xarray(self):
        """The verdicts over the ``pitch`` coordinate [deg] as an :class:`xarray.Dataset`.

        Raises
        ------
        ImportError
            If xarray is not installed.
        """
        xr = need_package("xarray", "AngleSearch.to_xarray()")
        angles, cols, units = self._columns()
        r = self.raw  # netCDF attributes: no None, no bool
        attrs = {"max_angle_deg": np.nan if r.max_angle_deg is None else r.max_angle_deg,
                 "first_unstable_deg": np.nan if r.first_unstable_deg is None
                 else r.first_unstable_deg,
                 "lo_deg": r.lo, "hi_deg": r.hi, "tol_deg": r.tol,
                 "monotone": int(r.monotone), "note": r.note}
        return xr.Dataset(
            {k: ("pitch", v.astype(str) if v.dtype == object else v, {"units": units[k]})
             for k, v in cols.items()},
            coords={"pitch": ("pitch", np.asarray(angles, float),
                              {"units": "deg", "description": "initial pitch"})},
            attrs=attrs)


@dataclass
class SweepPlan:
    """A maximum-angle search set up and checked, not yet run (:func:`plan_sweep`):
    the ``problem``, its ``scenario`` (None for a Problem) and the checked bounds
    ``lo``, ``hi``, ``tol``, ``coarse_step`` [deg]."""

    problem: Any
    scenario: Any
    lo: float
    hi: float
    tol: float
    coarse_step: float
    jobs: int | None = None

    def run(self, progress=None, trials: list | None = None) -> AngleSearch:
        """Search (``progress(done, estimated_total)`` after each verdict; each verdict
        is also appended to ``trials`` as it comes, for an interrupted search)."""
        from ..analysis.sweep import max_angle as search

        res = search(self.problem, lo=self.lo, hi=self.hi, tol=self.tol,
                     coarse_step=self.coarse_step, jobs=self.jobs, progress=progress,
                     trials=trials)
        return AngleSearch(res, self.scenario)

    def interrupted(self, trials: list, output: PathLike) -> dict:
        """The ``sweep-angle`` document of a search stopped before its answer: the
        verdicts so far (``trials`` of :meth:`run`), no answer."""
        name = self.scenario.name if self.scenario is not None else None
        return {"scenario": name, "interrupted": True, "max_angle_deg": None,
                "first_unstable_deg": None, "lo_deg": self.lo, "hi_deg": self.hi,
                "tol_deg": self.tol, "monotone": True,
                "note": "interrupted before the search ended",
                "trials": [t.as_dict() for t in sorted(trials, key=lambda t: t.angle_deg)],
                "output": str(output)}


def plan_sweep(scenario, *, set: Overrides = None, lo: float | None = None,
               hi: float | None = None, tol: float | None = None,
               coarse_step: float | None = None, jobs: int | None = None,
               force: bool = False, names: tuple[str, str, str, str] | None = None,
               ) -> SweepPlan:
    """Set up and check the search of :func:`max_angle` without running it (same
    parameters); ``names`` are the words its messages use for lo, hi, tol and
    coarse_step (``twrctl sweep-angle`` passes its flags; the messages then name no
    file). The run's limits are checked before the problem is built (a table the
    scenario builds is part of it)."""
    from ..io.guard.limits import check_jobs, check_run, check_sweep
    from ..io.schema.scenario import SweepSpec, resolved_dict
    from ..sim.problem import Problem
    from ..sim.setup import problem_from_scenario

    if isinstance(scenario, Problem):
        if set:
            raise TypeError("set= applies to a scenario, not to a Problem (use "
                            "dataclasses.replace on the Problem)")
        sc, source = None, None
    else:
        sc, source = resolve_scenario(scenario, set)
    sw = sc.sweep if sc is not None else SweepSpec()
    lo, hi, tol, coarse_step = check_sweep(
        sw.lo if lo is None else lo, sw.hi if hi is None else hi,
        sw.tol if tol is None else tol, sw.coarse_step if coarse_step is None else coarse_step,
        force=force, names=names or ("lo", "hi", "tol", "coarse_step"),
        source=None if names else source)
    if sc is not None:
        check_run(resolved_dict(sc), record=False, force=force, source=source)
    check_jobs(jobs, "--jobs" if names else "jobs")
    problem = scenario if sc is None else problem_from_scenario(sc, source=source)
    return SweepPlan(problem, sc, lo, hi, tol, coarse_step, jobs)


def max_angle(scenario, *, set: Overrides = None, lo: float | None = None,
              hi: float | None = None, tol: float | None = None,
              coarse_step: float | None = None, jobs: int | None = None,
              force: bool = False, progress=None) -> AngleSearch:
    """The maximum stabilisable initial pitch: a coarse scan, then bisection.

    The search of ``twrctl sweep-angle``: every angle on the grid ``lo + k *
    tol`` that the answer rests on is simulated (early stop, no trace); the
    answer is the largest stabilised angle below the first failure. The angles
    judged depend only on the verdicts, never on ``jobs``.

    Parameters
    ----------
    scenario : str, Path, Scenario or Problem
        What to search; a Problem has no ``sweep:`` section, so its bounds
        default to the schema's (0..90 deg, 0.1 deg, coarse step 10 deg).
    set : list of str or dict, optional
        Scenario field overrides, as ``--set``.
    lo, hi, tol, coarse_step : float, optional
        The search range, its resolution and the coarse scan's step [deg]
        (default: the scenario's ``sweep:`` section).
    jobs : int, optional
        Worker processes (default: every core; 1: in this process).
    force : bool, default False
        Search beyond the resource limits (runs, grid points, steps).
    progress : callable, optional
        ``progress(done, estimated_total)`` after each verdict.

    Returns
    -------
    AngleSearch
        ``max_angle_deg``, ``first_unstable_deg``, ``monotone``, ``note`` and
        every trial.

    Raises
    ------
    ScenarioError
        If the scenario or an override is invalid.
    LimitError
        If the bounds are not finite, not ordered, outside [-90, 90] deg, or the
        search is beyond the limits and ``force`` is False.

    Examples
    --------
    >>> res = twrctl.max_angle("scenarios/thesis/twr-ev3-lqr-hard-8v3.yaml", jobs=1)
    >>> res.max_angle_deg
    20.9
    """
    return plan_sweep(scenario, set=set, lo=lo, hi=hi, tol=tol, coarse_step=coarse_step,
                      jobs=jobs, force=force).run(progress)
