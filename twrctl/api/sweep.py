"""``max_angle``: the largest stabilisable initial pitch (the sweep-angle search)."""
from __future__ import annotations

import numpy as np

from .inputs import Overrides, data_frame, need_package, resolve_problem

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
    from ..analysis.sweep import max_angle as search
    from ..io.limits import check_jobs, check_run, check_sweep
    from ..io.scenario import SweepSpec, resolved_dict

    problem, sc, source = resolve_problem(scenario, set)
    sw = sc.sweep if sc is not None else SweepSpec()
    lo, hi, tol, coarse_step = check_sweep(
        sw.lo if lo is None else lo, sw.hi if hi is None else hi,
        sw.tol if tol is None else tol, sw.coarse_step if coarse_step is None else coarse_step,
        force=force, names=("lo", "hi", "tol", "coarse_step"), source=source)
    if sc is not None:
        check_run(resolved_dict(sc), record=False, force=force, source=source)
    check_jobs(jobs, "jobs")
    res = search(problem, lo=lo, hi=hi, tol=tol, coarse_step=coarse_step, jobs=jobs,
                 progress=progress)
    return AngleSearch(res, sc)
