"""``simulate``: one run, its signals by name with their units (the HDF5 trace's names)."""
from __future__ import annotations

import functools
import json
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .inputs import (Overrides, PathLike, assignments, data_frame, need_package,
                     resolve_problem, resolve_scenario)

# ------------------------------------------------------------------ named signals

class Signals(Mapping):
    """Signals sharing one time axis, by name, each with its unit.

    ``signals["pitch"]`` is a 1-D array (one value per sample), ``signals.units``
    maps each name to its unit, ``signals.values`` is the 2-D array (sample,
    signal) in the order of ``signals.names``.
    """

    def __init__(self, names: Sequence[str], values: np.ndarray, units: Sequence[str],
                 descriptions: Sequence[str] | None = None):
        values = np.asarray(values)
        if values.ndim != 2 or values.shape[1] != len(names):
            raise ValueError(f"{len(names)} names for values of shape {values.shape}")
        self.names = list(names)
        self.values = values
        self.units = dict(zip(self.names, units))
        self.descriptions = dict(zip(self.names, descriptions or [""] * len(self.names)))

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.values[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"{name!r}: the signals are {', '.join(self.names)}") from None

    def __iter__(self):
        return iter(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def __repr__(self) -> str:
        inner = ", ".join(f"{n} [{self.units[n]}]" for n in self.names)
        return f"Signals({inner}; {self.values.shape[0]} samples)"


@dataclass(frozen=True)
class GainTrace:
    """The feedback gain used at each sample, ``u = -K x``.

    ``K`` has shape (sample, row, state); ``rows`` names its rows (the inputs,
    or the soft constraint's one command ``w``), ``states`` its columns, and
    ``units[state]`` the unit of that column (e.g. ``"V/(rad)"``).
    """

    K: np.ndarray
    rows: list[str]
    states: list[str]
    units: dict[str, str]

    def __getitem__(self, key: tuple[str, str]) -> np.ndarray:
        """``gains["left_motor", "pitch"]``: one entry of K over time."""
        row, state = key
        return self.K[:, self.rows.index(row), self.states.index(state)]


def _xr_dataset(xr, time, variables: Iterable, labels: dict, attrs: dict | None = None):
    data_vars = {v.name: xr.Variable(v.dims, v.data, {"units": v.units,
                                                        "description": v.description,
                                                        **v.extra})
                 for v in variables}
    dims = {d for v in data_vars.values() for d in v.dims}
    coords = {"time": ("time", time, {"units": "s",
                                      "description": "simulation time of each sample"})}
    for d, (labs, desc) in labels.items():
        if d in dims:
            coords[d] = (d, np.asarray(labs), {"units": "1", "description": desc})
    return xr.Dataset(data_vars, coords={k: v for k, v in coords.items()
                                         if k in dims}, attrs=attrs or {})


# ------------------------------------------------------------------ simulate

class Simulation:
    """One simulated run: labelled signals, the verdict and the summary metrics.

    Attributes
    ----------
    time : ndarray
        Sample times [s].
    states : Signals
        The simulated states by name (``states["pitch"]`` in rad; units in
        ``states.units``), in SI units.
    inputs : Signals
        The input applied to the plant, one signal per input (V for the
        robot's motors, N for the cart).
    commanded : Signals
        The controller's output before saturation (with the soft constraint:
        its one command ``w = dx6/dt`` in V/s).
    measured, estimated : Signals or None
        The first four states as the controller saw them (sensor models) and as
        the filter estimated them, when there are sensors or a filter.
    gains : GainTrace
        The gain used at each sample.
    verdict : Judgement
        ``outcome``, a :class:`~twrctl.sim.result.Verdict` (a ``str`` enum:
        ``"stabilised"``, ``"not settled"``, ``"diverged"``, ``"controller
        failure"``, ``"estimator failure"``), ``time`` [s] when it was decided,
        ``reason``.
    metrics : dict
        The summary of ``twrctl simulate --json`` (peak pitch, settling time,
        ...); each key ends with its unit, listed in ``metric_units``.
    problem : Problem
        The numbers that were simulated.
    scenario : Scenario or None
        The scenario (None when a Problem was simulated).
    raw : SimResult
        The engine's result (plain arrays).
    """

    def __init__(self, raw, scenario=None, source: str | None = None):
        from ..sim.metrics import metric_units

        self.raw = raw
        self.scenario = scenario
        self.source = source
        self.problem = raw.problem
        self.metric_units = {k: metric_units(k) for k in raw.metrics}

    # the signals are made on first use (the command line only prints the summary)
    @functools.cached_property
    def _layout(self) -> dict:
        """group -> (signals, label dims), as in the trace"""
        from ..io.hdf5.trace import trace_layout

        return trace_layout(self.raw)

    @property
    def _groups(self) -> dict:
        return {g: vs for g, (vs, _) in self._layout.items()}

    def _signals(self, group: str) -> Signals | None:
        vs = self._groups.get(group)
        if vs is None:
            return None
        return Signals([v.name for v in vs], np.column_stack([v.data for v in vs]),
                       [v.units for v in vs], [v.description for v in vs])

    states = functools.cached_property(lambda self: self._signals("states"))
    measured = functools.cached_property(lambda self: self._signals("measured"))
    estimated = functools.cached_property(lambda self: self._signals("estimated"))

    @functools.cached_property
    def commanded(self) -> Signals:
        (cmd, _), labels = self._layout["inputs"]
        return Signals(labels[cmd.dims[1]][0], cmd.data, [cmd.units] * cmd.data.shape[1])

    @functools.cached_property
    def inputs(self) -> Signals:
        (_, app), labels = self._layout["inputs"]
        return Signals(labels["input"][0], app.data, [app.units] * app.data.shape[1])

    @functools.cached_property
    def gains(self) -> GainTrace:
        (K, *_), labels = self._layout["gains"]
        return GainTrace(K.data, list(labels[K.dims[1]][0]), list(labels["state"][0]),
                         dict(zip(labels["state"][0], K.extra["units_by_state"])))

    time = property(lambda self: self.raw.t, doc="Sample times [s].")
    # as python-control's TimeResponseData: t, and (signals x time) arrays
    t = property(lambda self: self.raw.t, doc="Sample times [s] (= ``time``).")
    x = property(lambda self: self.states.values.T,
                 doc="The states, (states x time), rows as ``states.names`` (SI units).")
    u = property(lambda self: self.inputs.values.T,
                 doc="The applied inputs, (inputs x time), rows as ``inputs.names``.")
    y = property(lambda self: (self.measured or self.states).values.T,
                 doc="What the controller measured, (outputs x time); the states when "
                     "it measures them exactly.")
    verdict = property(lambda self: self.raw.verdict, doc="The run's verdict.")
    metrics = property(lambda self: self.raw.metrics, doc="Summary metrics (unit-suffixed).")
    solver_stats = property(lambda self: self.raw.solver_stats,
                            doc="Riccati solver statistics (calls, rescues, cond(P), ...).")

    @property
    def stabilised(self) -> bool:
        """True when the verdict is ``"stabilised"``."""
        return self.raw.verdict.stabilised

    def __repr__(self) -> str:
        name = self.scenario.name if self.scenario is not None else self.problem.system
        v = self.raw.verdict
        at = f" at t = {v.time:.4g} s" if v.time is not None else ""
        return (f"<Simulation {name!r}: {v.outcome}{at}; {len(self.time)} samples, "
                f"states {', '.join(self.states.names)}>")

    #: the command whose ``--json`` is :meth:`document`
    command = "simulate"

    def summary(self) -> dict:
        """The document ``twrctl simulate --json`` prints (without its trace path)."""
        v = self.raw.verdict
        return {"scenario": self.scenario.name if self.scenario is not None else None,
                "verdict": v.outcome, "verdict_time_s": v.time, "reason": v.reason,
                **self.raw.metrics, "solver": self.raw.solver_stats}

    def document(self, trace: PathLike | None = None) -> dict:
        """``twrctl simulate --json`` (schema ``simulate``): the :meth:`summary` and the
        trace written (None: none)."""
        return {**self.summary(), "trace": None if trace is None else str(trace)}

    def to_xarray(self, group: str | None = None):
        """The run as an :class:`xarray.Dataset` with ``time`` as coordinate.

        Parameters
        ----------
        group : {None, "states", "measured", "estimated", "inputs", "gains", "iterations"}
            One group of the HDF5 trace, with the names, dimensions, label
            coordinates and ``units`` attributes that
            ``xarray.open_dataset(trace, engine="h5netcdf", group=group)`` gives
            for the trace ``twrctl simulate`` writes. None (default): every group
            in one Dataset, the states by name, the measured and estimated ones
            as ``measured_<name>`` / ``estimated_<name>``.

        Returns
        -------
        xarray.Dataset

        Raises
        ------
        ImportError
            If xarray is not installed.
        KeyError
            If the run has no such group.

        Examples
        --------
        >>> sim = twrctl.simulate("scenarios/thesis/twr-ev3-freezing-A.yaml",
        ...                       set={"simulation.duration": 3})
        >>> ds = sim.to_xarray()
        >>> ds.pitch.attrs["units"], ds.K.sel(input="left_motor", state="pitch").shape
        ('rad', (30001,))
        >>> sorted(sim.to_xarray("inputs").data_vars)
        ['applied', 'commanded']
        """
        xr = need_package("xarray", "Simulation.to_xarray()")
        attrs = {"system": self.problem.system, "verdict": str(self.raw.verdict.outcome),
                 "verdict_reason": self.raw.verdict.reason,
                 "metrics": json.dumps(self.raw.metrics)}
        if group is not None:
            if group not in self._groups:
                raise KeyError(f"{group!r}: this run has the groups "
                               f"{', '.join(self._groups)}")
            return _xr_dataset(xr, self.time, *self._layout[group], attrs)
        merged, labels = [], {}
        for g, (vs, labs) in self._layout.items():
            for v in vs:
                if g in ("measured", "estimated"):
                    v = replace(v, name=f"{g}_{v.name}")
                merged.append(v)
            for d, lab in labs.items():
                labels.setdefault(d, lab)
        return _xr_dataset(xr, self.time, merged, labels, attrs)

    def to_pandas(self, group: str | None = None, units_in_names: bool = False):
        """The run as a :class:`pandas.DataFrame` indexed by ``time`` [s].

        Parameters
        ----------
        group : {None, "states", "measured", "estimated", "inputs", "gains"}
            One group (as in :meth:`to_xarray`), or None for all of them.
        units_in_names : bool, default False
            False: columns are the signal names (``pitch``, ``applied_left_motor``,
            ``K_left_motor_pitch``) and ``df.attrs["units"]`` maps each to its
            unit. True: the unit is in the column name (``"pitch [rad]"``).

        Returns
        -------
        pandas.DataFrame
            One row per sample; multi-column signals are flattened as
            ``<signal>_<label>`` (``applied_left_motor``).

        Raises
        ------
        ImportError
            If pandas is not installed.

        Examples
        --------
        >>> sim = twrctl.simulate("scenarios/thesis/cartpole-lqr.yaml",
        ...                       set={"simulation.duration": 3})
        >>> df = sim.to_pandas()
        >>> df.attrs["units"]["cart_position"], df.index.name
        ('m', 'time')
        >>> list(sim.to_pandas("inputs", units_in_names=True).columns)
        ['commanded_cart_force [N]', 'applied_cart_force [N]']
        """
        pd = need_package("pandas", "Simulation.to_pandas()")
        groups = [g for g in self._groups if g != "iterations"]
        if group is not None:
            if group not in groups:
                raise KeyError(f"{group!r}: the groups of a DataFrame are {', '.join(groups)}")
            groups = [group]
        cols: dict[str, np.ndarray] = {}
        units: dict[str, str] = {}
        for g in groups:
            for v in self._groups[g]:
                base = f"{g}_{v.name}" if g in ("measured", "estimated") else v.name
                if v.data.ndim == 1:
                    cols[base], units[base] = v.data, v.units
                    continue
                heads = [self._layout[g][1][d][0] for d in v.dims[1:]]
                per = v.extra.get("units_by_state")
                for idx in np.ndindex(*v.data.shape[1:]):
                    key = "_".join([base] + [str(h[i]) for h, i in zip(heads, idx)])
                    cols[key] = v.data[(slice(None),) + idx]
                    units[key] = per[idx[-1]] if per else v.units
        index = pd.Index(self.time, name="time")
        return data_frame(pd, index, cols, units, units_in_names,
                          {"verdict": str(self.raw.verdict.outcome)}, {"time": "s"})

    def write_trace(self, path: PathLike) -> Path:
        """Write the HDF5 trace ``twrctl simulate -o`` writes (atomically); its path."""
        from ..io.schema.scenario import resolved_dict
        from ..io.hdf5.trace import write_trace

        return write_trace(path, self.raw,
                           resolved_dict(self.scenario) if self.scenario is not None else None)


def simulate(scenario, *, set: Overrides = None, record: bool = True,
             record_every: int | None = None, force: bool = False,
             x0: Sequence[float] | None = None, duration: float | None = None,
             gain=None, prepare=None) -> Simulation:
    """Simulate one scenario: the closed loop from its initial state.

    The same run as ``twrctl simulate SCENARIO``: same engine, same numbers.

    Parameters
    ----------
    scenario : str, Path, Scenario or Problem
        A scenario file, a scenario from :func:`load_scenario`, or the numeric
        :class:`~twrctl.sim.problem.Problem` (``dataclasses.replace`` it to vary
        a number).
    set : list of str or dict, optional
        Scenario field overrides, as ``--set`` (see :func:`load_scenario`).
    record : bool, default True
        Record the trajectory. False: only the verdict and the metrics (faster,
        no memory for the trace; the signals are then empty).
    record_every : int, optional
        Record every N-th step (``simulation.record_every``).
    force : bool, default False
        Run beyond the resource limits (steps, memory), as ``--force``.
    x0 : array_like, optional
        The initial state in SI units (rad, rad/s, m), in the order of
        ``sim.states.names``, as ``control.initial_response`` takes ``X0``. The
        engine starts the position (wheel angle, cart position), the pitch and the
        pitch rate where they are given; every other state starts at 0.
    duration : float, optional
        Seconds to simulate (``simulation.duration``).
    gain : array_like, Design or (K, S, E), optional
        A fixed gain of your own, ``u = -K x`` (inputs x states, SI units; one row
        is used for every input), for an ``lqr`` or ``lqg`` scenario: e.g. the
        ``K`` of :func:`twrctl.lqr` or of ``control.lqr``.
    prepare : callable, optional
        ``prepare(problem, scenario)``, called once everything is checked, before
        the run (the command line compiles the kernels there, saying so).

    Returns
    -------
    Simulation
        The labelled signals, the verdict and the metrics; ``sim.t`` and the
        (signals x time) arrays ``sim.x``, ``sim.u``, ``sim.y`` as in
        python-control's ``TimeResponseData``.

    Raises
    ------
    ScenarioError
        If the scenario or an override is invalid.
    LimitError
        If the run exceeds a resource limit and ``force`` is False.

    See Also
    --------
    max_angle : the largest initial pitch that is still stabilised.

    Notes
    -----
    The first run of a plant and controller kind compiles its kernels for this
    CPU (15-30 s); numba caches them next to the sources, so later runs (and
    later sessions) start at once. The command line says so while it compiles;
    the API compiles silently.

    Examples
    --------
    >>> sim = twrctl.simulate("scenarios/thesis/twr-ev3-lqr-hard-8v3.yaml",
    ...                       set={"initial.pitch": 21})
    >>> print(sim.verdict.outcome)
    diverged
    >>> round(float(sim.states["pitch"][0]), 6), sim.states.units["pitch"]
    (0.366519, 'rad')
    """
    from ..sim.engine import simulate as run
    from ..sim.problem import Problem

    if isinstance(scenario, Problem):
        if set:
            resolve_problem(scenario, set)  # (refused: set= applies to a scenario)
        if record_every is not None:
            scenario = replace(scenario, record_every=int(record_every))
        problem, sc, source = with_start(scenario, x0, duration, gain), None, None
    else:
        overrides = assignments(set) + ([] if record_every is None else
                                        [f"simulation.record_every={int(record_every)}"])
        problem, sc, source = checked_problem(scenario, overrides, record, force, x0,
                                              duration, gain)
    if prepare is not None:
        prepare(problem, sc)
    return Simulation(run(problem, record=record), sc, source)


def checked_problem(scenario, overrides: Overrides, record: bool, force: bool, x0=None,
                    duration=None, gain=None) -> tuple:
    """(Problem, Scenario, source) of a scenario, its run checked against the resource
    limits before anything is built (a table the scenario builds is one)."""
    from ..io.guard.limits import check_run
    from ..io.schema.scenario import resolved_dict
    from ..sim.setup import problem_from_scenario

    sc, source = resolve_scenario(scenario, overrides)
    raw = resolved_dict(sc)
    if duration is not None:
        check_duration(duration, sc.criterion.window)
        raw["simulation"]["duration"] = float(duration)
    check_run(raw, record=record, force=force, source=source)
    problem = problem_from_scenario(sc, source=source)
    return with_start(problem, x0, duration, gain), sc, source


def check_duration(duration, window: float) -> None:
    """A run's length: seconds, longer than the judged window."""
    import math

    from ..io.guard.messages import InputError

    try:
        ok = math.isfinite(float(duration)) and float(duration) > window
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise InputError(f"duration: expected seconds longer than the settling window "
                         f"criterion.window = {window:g} s, got {duration!r}")


def with_start(problem, x0=None, duration=None, gain=None):
    """``problem`` from the state ``x0`` (SI), for ``duration`` s, under ``gain``."""
    import math

    from ..io.guard.messages import InputError

    if duration is not None:
        check_duration(duration, problem.criterion.window)
        problem = replace(problem, duration=float(duration))
    if gain is not None:  # (a design's module loads h5py's trace names: only then)
        from .designs import gain_matrix

        problem = replace(problem, K=gain_matrix(gain, problem))
    if x0 is None:
        return problem
    pl = problem.plant
    x = np.asarray(x0, float).ravel()
    if x.shape != (problem.n_states,) or not np.all(np.isfinite(x)):
        raise InputError(f"x0: expected {problem.n_states} finite numbers (SI units, the "
                         f"order of the states), got {np.shape(x0)}")
    free = {pl.pitch, pl.rate} | ({pl.position} if pl.position is not None else set())
    bad = [i for i in range(len(x)) if i not in free and x[i] != 0]
    if bad:
        raise InputError(f"x0: only the position, pitch and pitch rate can start away from "
                         f"0 (state {bad[0] + 1} is {x[bad[0]]:g})")
    problem = replace(problem, pitch_deg=math.degrees(x[pl.pitch]),
                      rate_deg_s=math.degrees(x[pl.rate]), wheel_follows_pitch=False,
                      position0=float(x[pl.position]) if pl.position is not None else 0.0)
    return problem
