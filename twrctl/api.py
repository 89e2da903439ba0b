"""The public Python API of twrctl: what the commands do, from a notebook.

Every function here is a thin layer over the library calls the command line
makes, so the same scenario gives the same numbers from Python as from
``twrctl``; what it adds is results whose signals carry their names and units,
with ``to_xarray()`` and ``to_pandas()`` where those packages are installed.

>>> import twrctl
>>> sim = twrctl.simulate("scenarios/thesis/twr-ev3-freezing-A.yaml",
...                       set={"initial.pitch": 30, "simulation.duration": 3})
>>> sim.verdict.outcome, sim.states.units["pitch"]
('stabilised', 'rad')

The functions take a scenario as a path, as a loaded :class:`Scenario`
(:func:`load_scenario`) or, where only the numbers matter (:func:`simulate`,
:func:`max_angle`), as a :class:`~twrctl.sim.problem.Problem`. ``set``
overrides scenario fields by their dotted path, as ``--set`` does: a list of
``"path=value"`` strings (values read as YAML) or a mapping ``{path: value}``.

A mistake in the input (a misspelt field, a value out of range, a grid too
large) raises :class:`twrctl.io.messages.InputError` (a ``ValueError``) whose
message is the line the command prints.
"""
from __future__ import annotations

import contextlib
import json
import math
import weakref
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence, Union

import numpy as np

__all__ = [
    "load_scenario", "simulate", "max_angle", "controllability_map", "build_table",
    "run_study",
    "Signals", "GainTrace", "Simulation", "AngleSearch", "ControllabilityMap", "GainTable",
    "StudyResults",
]

PathLike = Union[str, Path]
Overrides = Union[None, str, Sequence[str], Mapping[str, Any]]

# the file each loaded scenario came from (for messages naming it); dropped with it
_SOURCES: dict[int, str] = {}


def _optional(package: str, what: str):
    """Import an optional package, or say which one is missing and how to get it."""
    import importlib

    try:
        return importlib.import_module(package)
    except ImportError as exc:
        raise ImportError(f"{what} needs the '{package}' package, which is not installed "
                          f"(pip install {package}, or pip install \"twrctl[frames]\")"
                          ) from exc


# ------------------------------------------------------------------ scenarios

def _assignments(overrides: Overrides) -> list[str]:
    """``set=`` as ``--set`` strings: "path=value" items, or {path: value} (JSON is YAML)."""
    if overrides is None:
        return []
    if isinstance(overrides, str):
        return [overrides]
    if isinstance(overrides, Mapping):
        return [f"{k}={json.dumps(v, default=str)}" for k, v in overrides.items()]
    return [str(s) for s in overrides]


def load_scenario(path: PathLike, set: Overrides = None):
    """Read, override and validate a scenario file.

    Parameters
    ----------
    path : str or Path
        The scenario YAML file.
    set : list of str or dict, optional
        Field overrides by dotted path, as ``twrctl --set`` takes them:
        ``["initial.pitch=87.2", "model=AB"]`` (values are read as YAML) or
        ``{"initial.pitch": 87.2, "model": "AB"}``. Angles are in degrees
        unless a unit says otherwise (``"0.5 rad"``).

    Returns
    -------
    scenario : Scenario
        The validated scenario (:class:`twrctl.io.scenario.Scenario`, a
        pydantic model; ``scenario.model_dump()`` is every field with its
        default filled in).

    Raises
    ------
    ScenarioError
        If the file cannot be read, a field is misspelt or a value is out of
        range; the message names the file, the field and what was expected.

    See Also
    --------
    simulate, max_angle

    Examples
    --------
    >>> sc = twrctl.load_scenario("scenarios/thesis/twr-ev3-lqr.yaml",
    ...                           set={"initial.pitch": 20})
    >>> sc.initial.pitch
    20.0
    """
    from .io.scenario import load

    sc = load(path, _assignments(set))
    _remember(sc, str(path))
    return sc


def _remember(sc, source: str) -> None:
    key = id(sc)
    _SOURCES[key] = source
    weakref.finalize(sc, _SOURCES.pop, key, None)


def _scenario(scenario, overrides: Overrides = None):
    """(Scenario, source) from a path or a Scenario, with the overrides applied."""
    from .io.scenario import Scenario, apply_override, resolved_dict, validate

    sets = _assignments(overrides)
    if isinstance(scenario, (str, Path)):
        return load_scenario(scenario, sets), str(scenario)
    if not isinstance(scenario, Scenario):
        raise TypeError(f"expected a scenario path or a Scenario, got "
                        f"{type(scenario).__name__}")
    source = _SOURCES.get(id(scenario), "<scenario>")
    if not sets:
        return scenario, source
    raw = resolved_dict(scenario)
    for s in sets:
        raw = apply_override(raw, s)
    sc = validate(raw, source=source)
    _remember(sc, source)
    return sc, source


def _problem(scenario, overrides: Overrides = None):
    """(Problem, Scenario or None, source) from a path, a Scenario or a Problem."""
    from .sim.problem import Problem
    from .sim.setup import problem_from_scenario

    if isinstance(scenario, Problem):
        if overrides:
            raise TypeError("set= applies to a scenario, not to a Problem (use "
                            "dataclasses.replace on the Problem)")
        return scenario, None, None
    sc, source = _scenario(scenario, overrides)
    return problem_from_scenario(sc, source=source), sc, source


@contextlib.contextmanager
def _input_errors():
    """A library ``ValueError`` about an argument (a grid, a state count) as the
    :class:`InputError` the command reports in the same words."""
    from .io.messages import InputError

    try:
        yield
    except InputError:
        raise
    except ValueError as exc:
        raise InputError(str(exc)) from None


def _grid_text(grid) -> str | None:
    """A grid as the command line writes it: "LO:HI:STEP", "LO:HI:Nn" or (lo, hi, step)."""
    if grid is None or isinstance(grid, str):
        return grid
    lo, hi, step = grid
    return f"{float(lo)!r}:{float(hi)!r}:{float(step)!r}"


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


@dataclass
class _Var:
    """One signal of a trace group: what the HDF5 trace stores under ``group/name``."""

    name: str
    dims: tuple[str, ...]
    data: np.ndarray
    units: str
    description: str
    extra: dict = field(default_factory=dict)


def _trace_groups(raw) -> tuple[dict[str, list[_Var]], dict[str, tuple[list[str], str]]]:
    """The groups of :func:`twrctl.io.trace.write_trace` (names, dims, units) as data, and
    the label coordinates (dim -> (labels, description))."""
    from .io.trace import input_labels, input_units, state_table

    system = raw.problem.system
    table = state_table(system, raw.x.shape[1])
    n_t = len(raw.t)
    u, u_cmd = (a if a.ndim == 2 else a.reshape(n_t, -1)
                for a in (np.asarray(raw.u), np.asarray(raw.u_cmd)))
    m, m_cmd = u.shape[1], u_cmd.shape[1]
    soft = bool(getattr(raw.problem, "is_soft", False)) and m_cmd != m
    iu = input_units(system)
    cu = "V/s" if soft else iu
    labels = {"input": (input_labels(system, m), "input of each column")}
    cmd_dim = "input" if m_cmd == m else "command"
    if cmd_dim == "command":
        labels["command"] = (["w"] if soft else [f"c{k + 1}" for k in range(m_cmd)],
                             "controller output of each column")
    groups: dict[str, list[_Var]] = {
        "states": [_Var(name, ("time",), raw.x[:, j], units, desc)
                   for j, (name, units, desc) in enumerate(table)]}
    for attr, group, what in (("y", "measured", "as the controller saw it"),
                              ("xhat", "estimated", "estimated by the filter")):
        arr = getattr(raw, attr, None)
        if arr is not None:
            groups[group] = [_Var(name, ("time",), arr[:, j], units, f"{desc}, {what}")
                             for j, (name, units, desc) in enumerate(state_table(system)[:4])]
    groups["inputs"] = [
        _Var("commanded", ("time", cmd_dim), u_cmd, cu, "controller output before saturation"),
        _Var("applied", ("time", "input"), u, iu, "input applied to the plant")]
    K = np.asarray(raw.K)
    row_dim = "input" if K.shape[1] == m else "command"
    if row_dim == "command" and "command" not in labels:
        labels["command"] = ([f"c{k + 1}" for k in range(K.shape[1])],
                             "controller output of each row of K")
    names = [n for n, _, _ in table]
    labels["state"] = (names[:K.shape[-1]], "state of each column of K")
    groups["gains"] = [_Var("K", ("time", row_dim, "state"), K, f"{cu} per state unit",
                            "feedback gain used at each sample, u = -K x",
                            {"units_by_state": [f"{cu}/({un})" for _, un, _ in
                                                table][:K.shape[-1]]})]
    if getattr(raw, "cond_P", None) is not None:
        groups["gains"].append(_Var("cond_P", ("time",), raw.cond_P, "1",
                                    "cond(P) of the soft constraint's CARE at each sample"))
    its = getattr(raw, "iterates", None)
    if its is not None:
        labels["iteration"] = (list(range(1, its.shape[0] + 1)), "iterate number k")
        conv = [np.nan if c is None else c for c in raw.metrics.get("convergence", [])]
        groups["iterations"] = [
            _Var("trajectories", ("iteration", "time" if its.shape[1] == n_t else "sample",
                                  "state"), its, ", ".join(un for _, un, _ in table),
                 "every iterate of the iteration scheme at the recorded samples"),
            _Var("convergence", ("iteration",), np.asarray(conv, float), "mixed (max norm)",
                 "max over time and states of |x^k - x^(k-1)|")]
    return groups, labels


def _xr_dataset(xr, time, variables: Iterable[_Var], labels: dict, attrs: dict | None = None):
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


def _frame(pd, index, columns: dict[str, np.ndarray], units: dict[str, str],
           units_in_names: bool, attrs: dict | None = None):
    """A DataFrame whose units are in ``df.attrs["units"]`` (or in the column names)."""
    if units_in_names:
        columns = {f"{k} [{units[k]}]": v for k, v in columns.items()}
    df = pd.DataFrame(columns, index=index)
    df.attrs.update(attrs or {})
    df.attrs["units"] = {} if units_in_names else dict(units)
    return df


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
    verdict : Verdict
        ``outcome`` (``"stabilised"``, ``"not settled"``, ``"diverged"``,
        ``"controller failure"``, ``"estimator failure"``), ``time`` [s] when it
        was decided, ``reason``.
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
        from .sim.engine import metric_units

        self.raw = raw
        self.scenario = scenario
        self.source = source
        self.problem = raw.problem
        groups, labels = _trace_groups(raw)
        self._groups, self._labels = groups, labels

        def signals(group):
            vs = groups.get(group)
            if vs is None:
                return None
            return Signals([v.name for v in vs], np.column_stack([v.data for v in vs]),
                           [v.units for v in vs], [v.description for v in vs])
        self.states = signals("states")
        self.measured = signals("measured")
        self.estimated = signals("estimated")
        cmd, app = groups["inputs"]
        self.commanded = Signals(labels[cmd.dims[1]][0], cmd.data,
                                 [cmd.units] * cmd.data.shape[1])
        self.inputs = Signals(labels["input"][0], app.data, [app.units] * app.data.shape[1])
        K = groups["gains"][0]
        self.gains = GainTrace(K.data, list(labels[K.dims[1]][0]), list(labels["state"][0]),
                               dict(zip(labels["state"][0], K.extra["units_by_state"])))
        self.metric_units = {k: metric_units(k) for k in raw.metrics}

    time = property(lambda self: self.raw.t, doc="Sample times [s].")
    verdict = property(lambda self: self.raw.verdict, doc="The run's verdict.")
    metrics = property(lambda self: self.raw.metrics, doc="Summary metrics (unit-suffixed).")
    solver_stats = property(lambda self: self.raw.solver_stats,
                            doc="Riccati solver statistics (calls, rescues, cond(P), ...).")

    @property
    def stabilised(self) -> bool:
        """True when the verdict is ``"stabilised"``."""
        return self.raw.verdict.outcome == "stabilised"

    def __repr__(self) -> str:
        name = self.scenario.name if self.scenario is not None else self.problem.system
        v = self.raw.verdict
        at = f" at t = {v.time:.4g} s" if v.time is not None else ""
        return (f"<Simulation {name!r}: {v.outcome}{at}; {len(self.time)} samples, "
                f"states {', '.join(self.states.names)}>")

    def summary(self) -> dict:
        """The document ``twrctl simulate --json`` prints (without its trace path)."""
        v = self.raw.verdict
        return {"scenario": self.scenario.name if self.scenario is not None else None,
                "verdict": v.outcome, "verdict_time_s": v.time, "reason": v.reason,
                **self.raw.metrics, "solver": self.raw.solver_stats}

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
        xr = _optional("xarray", "Simulation.to_xarray()")
        attrs = {"system": self.problem.system, "verdict": self.raw.verdict.outcome,
                 "verdict_reason": self.raw.verdict.reason,
                 "metrics": json.dumps(self.raw.metrics)}
        if group is not None:
            if group not in self._groups:
                raise KeyError(f"{group!r}: this run has the groups "
                               f"{', '.join(self._groups)}")
            return _xr_dataset(xr, self.time, self._groups[group], self._labels, attrs)
        merged = []
        for g, vs in self._groups.items():
            for v in vs:
                if g in ("measured", "estimated"):
                    v = _Var(f"{g}_{v.name}", v.dims, v.data, v.units, v.description)
                merged.append(v)
        return _xr_dataset(xr, self.time, merged, self._labels, attrs)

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
        pd = _optional("pandas", "Simulation.to_pandas()")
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
                heads = [self._labels[d][0] for d in v.dims[1:]]
                per = v.extra.get("units_by_state")
                for idx in np.ndindex(*v.data.shape[1:]):
                    key = "_".join([base] + [str(h[i]) for h, i in zip(heads, idx)])
                    cols[key] = v.data[(slice(None),) + idx]
                    units[key] = per[idx[-1]] if per else v.units
        index = pd.Index(self.time, name="time")
        return _frame(pd, index, cols, units, units_in_names,
                      {"time_units": "s", "verdict": self.raw.verdict.outcome})

    def write_trace(self, path: PathLike) -> Path:
        """Write the HDF5 trace ``twrctl simulate -o`` writes (atomically); its path."""
        from .io.scenario import resolved_dict
        from .io.trace import write_trace

        return write_trace(path, self.raw,
                           resolved_dict(self.scenario) if self.scenario is not None else None)


def simulate(scenario, *, set: Overrides = None, record: bool = True,
             record_every: int | None = None, force: bool = False) -> Simulation:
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

    Returns
    -------
    Simulation
        The labelled signals, the verdict and the metrics.

    Raises
    ------
    ScenarioError
        If the scenario or an override is invalid.
    LimitError
        If the run exceeds a resource limit and ``force`` is False.

    See Also
    --------
    max_angle : the largest initial pitch that is still stabilised.

    Examples
    --------
    >>> sim = twrctl.simulate("scenarios/thesis/twr-ev3-lqr-hard-8v3.yaml",
    ...                       set={"initial.pitch": 21})
    >>> sim.verdict.outcome
    'diverged'
    >>> round(float(sim.states["pitch"][0]), 6), sim.states.units["pitch"]
    (0.366519, 'rad')
    """
    from dataclasses import replace

    from .io.limits import check_run
    from .io.scenario import resolved_dict
    from .sim.engine import simulate as run

    if record_every is not None:
        overrides = _assignments(set) + [f"simulation.record_every={int(record_every)}"]
    else:
        overrides = set
    from .sim.problem import Problem

    if isinstance(scenario, Problem) and record_every is not None:
        problem, sc, source = replace(scenario, record_every=int(record_every)), None, None
    else:
        problem, sc, source = _problem(scenario, overrides)
    if sc is not None:
        check_run(resolved_dict(sc), record=record, force=force, source=source)
    return Simulation(run(problem, record=record), sc, source)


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
                {"outcome": np.array([t.outcome for t in tr], dtype=object),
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
        pd = _optional("pandas", "AngleSearch.to_pandas()")
        angles, cols, units = self._columns()
        df = _frame(pd, pd.Index(angles, name="pitch"), cols, units, units_in_names,
                    {"max_angle_deg": self.max_angle_deg})
        df.attrs["index_units"] = "deg"
        return df

    def to_xarray(self):
        """The verdicts over the ``pitch`` coordinate [deg] as an :class:`xarray.Dataset`.

        Raises
        ------
        ImportError
            If xarray is not installed.
        """
        xr = _optional("xarray", "AngleSearch.to_xarray()")
        angles, cols, units = self._columns()
        attrs = {k: v for k, v in self.raw.as_dict().items() if k != "trials"}
        return xr.Dataset(
            {k: ("pitch", v.astype(str) if v.dtype == object else v, {"units": units[k]})
             for k, v in cols.items()},
            coords={"pitch": ("pitch", np.asarray(angles, float),
                              {"units": "deg", "description": "initial pitch"})},
            attrs={k: ("" if v is None else v) for k, v in attrs.items()
                   if not isinstance(v, bool)} | {"monotone": int(self.monotone)})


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
    from .analysis.sweep import max_angle as search
    from .io.limits import check_jobs, check_run, check_sweep
    from .io.scenario import SweepSpec, resolved_dict

    problem, sc, source = _problem(scenario, set)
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


# ------------------------------------------------------------------ maps

_MAP_NAMES = {"cls": "class"}  # the HDF5 map's dataset names


class ControllabilityMap:
    """Rank and degree of controllability (or observability) over a state grid.

    Attributes
    ----------
    axes : list of Axis
        The grid: ``x3`` pitch [deg], ``x4`` pitch rate [deg/s] (and ``x6`` [V]
        for the 6-state soft-constrained system); ``axis.values()``.
    data : dict of ndarray
        Per cell, shape ``(n3, n4[, n6])``: ``rank``, ``rank_exact``,
        ``rank_structural``, ``sigma_ratio``, ``sigma_max``, ``tolerance``,
        ``class`` (0 full, 1 numerical, 2 structural, 3 exact, 4 undefined).
    spec : MapSpec
        Which matrices were tested (``spec.describe()``).
    raw : twrctl.analysis.ctrb.MapResult
    """

    def __init__(self, raw, scenario=None, source: str | None = None):
        self.raw = raw
        self.scenario = scenario
        self.source = source
        self.spec = raw.spec
        self.axes = list(raw.axes)
        self.data = {_MAP_NAMES.get(k, k): v for k, v in raw.data.items()}

    def __repr__(self) -> str:
        grid = " x ".join(f"{a.name} {a.n}" for a in self.axes)
        return f"<ControllabilityMap {self.spec.describe()}; {grid}>"

    def summary(self) -> dict:
        """Counts per rank and class, the tolerance rule, the upright's rank (as
        ``twrctl controllability-map --json``)."""
        return self.raw.summary()

    def _fields(self):
        from .analysis.ctrb import _DESC, _UNITS

        return [(_MAP_NAMES.get(k, k), self.raw.data[k], _UNITS[k], _DESC[k])
                for k in self.raw.data]

    def to_xarray(self):
        """The map as an :class:`xarray.Dataset` over the state grid.

        Coordinates ``x3`` [deg], ``x4`` [deg/s] (``x6`` [V]) and the variables of
        the HDF5 map ``twrctl controllability-map`` writes (``rank``,
        ``sigma_ratio``, ..., ``class``), each with ``units``; as
        ``xarray.open_dataset(map_h5, engine="h5netcdf")`` reads that file.

        Raises
        ------
        ImportError
            If xarray is not installed.

        Examples
        --------
        >>> m = twrctl.controllability_map("scenarios/thesis/twr-ev3-freezing-A.yaml",
        ...                                x3="-90:90:5n", x4="-1e5:1e5:5n")
        >>> ds = m.to_xarray()
        >>> int(ds["rank"].sel(x3=0, x4=0)), ds.x4.attrs["units"]
        (5, 'deg/s')
        """
        from .analysis.ctrb import LABELS

        xr = _optional("xarray", "ControllabilityMap.to_xarray()")
        dims = [a.name for a in self.axes]
        coords = {a.name: (a.name, a.values(), {"units": a.units,
                                                 "description": f"{LABELS[a.name]} ({a.text()})"})
                  for a in self.axes}
        return xr.Dataset(
            {name: (dims, data, {"units": units, "description": desc})
             for name, data, units, desc in self._fields()},
            coords=coords,
            attrs={"description": self.spec.describe(), "kind": self.spec.kind,
                   "system": self.spec.system, "model_form": self.spec.form,
                   "n_states": self.spec.n_states,
                   "tolerance_rule": self.spec.tolerance_rule()})

    def to_pandas(self, units_in_names: bool = False):
        """One row per cell, indexed by (``x3``, ``x4``[, ``x6``]); units in
        ``df.attrs["units"]`` (index units too) or in the column names.

        Raises
        ------
        ImportError
            If pandas is not installed.
        """
        pd = _optional("pandas", "ControllabilityMap.to_pandas()")
        index = pd.MultiIndex.from_product([a.values() for a in self.axes],
                                           names=[a.name for a in self.axes])
        fields = self._fields()
        df = _frame(pd, index, {n: d.ravel() for n, d, _, _ in fields},
                    {n: u for n, _, u, _ in fields}, units_in_names,
                    {"description": self.spec.describe()})
        df.attrs["index_units"] = {a.name: a.units for a in self.axes}
        return df

    def save(self, path: PathLike) -> Path:
        """Write the HDF5 map ``controllability-map -o`` writes (atomically)."""
        from .analysis import ctrb as cm

        attrs = {}
        if self.scenario is not None:
            import yaml

            from .io.scenario import resolved_dict

            resolved = resolved_dict(self.scenario)
            attrs = {"scenario": yaml.safe_dump(resolved, sort_keys=False),
                     "scenario_json": json.dumps(resolved, default=str),
                     "scenario_name": self.scenario.name,
                     "scenario_file": self.source or ""}
        return cm.save(path, self.raw, attrs=attrs)


def controllability_map(scenario, *, set: Overrides = None, observability: bool = False,
                        states: int | None = None, outputs: Sequence[int] | None = None,
                        x3=None, x4=None, x6=None, rtol: float | None = None,
                        force: bool = False, progress=None) -> ControllabilityMap:
    """Controllability (or observability) of a scenario's SDC model over a state grid.

    The map of ``twrctl controllability-map`` (thesis 6.4): for every cell of
    pitch x pitch rate (x x6) the rank of ``[B AB ... A^(n-1)B]`` (or of
    ``[C; CA; ...]``) by MATLAB's rule, the ratio sigma_min/sigma_max, the
    exact rank and the structural rank.

    Parameters
    ----------
    scenario : str, Path or Scenario
        Its plant, model form and design parameters are mapped.
    set : list of str or dict, optional
        Scenario field overrides, as ``--set``.
    observability : bool, default False
        Map the observability matrix (C = I unless ``outputs``).
    states : {None, 4, 5, 6}
        The TWR system mapped: 5 (thesis), 4 (without x5) or 6 (soft
        constraint; the default when ``saturation.kind`` is soft).
    outputs : sequence of int, optional
        Measured states for observability, numbered like the thesis (1..n).
    x3, x4, x6 : str or (lo, hi, step), optional
        Grids in deg, deg/s and V: ``"LO:HI:STEP"``, ``"LO:HI:Nn"`` (N values)
        or a tuple (lo, hi, step). Default: the thesis's ranges (401 x 401).
    rtol : float, optional
        Relative rank tolerance in (0, 1) (default MATLAB's
        ``max(size) * eps(sigma_max)``).
    force : bool, default False
        Map beyond the cell limit.
    progress : callable, optional
        ``progress(done, total)`` cells.

    Returns
    -------
    ControllabilityMap

    Raises
    ------
    ScenarioError
        If the scenario or an override is invalid.
    InputError
        If a grid, ``states``, ``outputs`` or ``rtol`` is invalid, or the grid
        would not fit in memory.
    LimitError
        If the grid is beyond the cell limit and ``force`` is False.

    Examples
    --------
    >>> m = twrctl.controllability_map("scenarios/thesis/twr-ev3-freezing-B.yaml",
    ...                                x3="-90:90:41n", x4="-1e5:1e5:41n")
    >>> m.summary()["upright_rank"]
    5
    """
    from .analysis import ctrb as cm
    from .io.limits import MAX_MAP_CELLS, check_cells
    from .io.messages import InputError

    if rtol is not None and not 0 < rtol < 1:
        raise InputError(f"rtol: must be in (0, 1), got {rtol:g}")
    if x6 is not None and states is None:
        states = 6
    problem, sc, source = _problem(scenario, set)
    with _input_errors():
        spec = cm.spec_from_problem(problem, kind="obsv" if observability else "ctrb",
                                    n_states=states,
                                    outputs=None if outputs is None else
                                    tuple(int(i) - 1 for i in outputs), rtol=rtol)
        given = {"x3": x3, "x4": x4, "x6": x6}
        if x6 is not None and spec.n_states != 6:
            raise InputError("x6: applies to the 6-state soft-constrained system (states=6)")
        axes = [cm.parse_axis(_grid_text(given[a.name]), a.name, a.units)
                if given[a.name] is not None else a
                for a in cm.default_axes(spec.system, spec.n_states, spec.kind)]
        cm.check_size(spec, axes)
    check_cells([a.n for a in axes], " x ".join(a.name for a in axes), MAX_MAP_CELLS,
                force=force)
    return ControllabilityMap(cm.compute_map(spec, axes, progress=progress), sc, source)


# ------------------------------------------------------------------ gain tables

class GainTable:
    """Gains tabulated over pitch x pitch rate, as the robot reads them.

    Attributes
    ----------
    x3_deg, x4_deg_s : ndarray
        The grid: pitch [deg] and pitch rate [deg/s].
    gains : ndarray
        (n3, n4, g), SI units (``u = -K x`` with x in rad, rad/s).
    gain_names : list of str
        ``K1..K4`` (``K5`` with ``k5=True``) or ``P31..P34``.
    units : dict
        The unit of each gain (``"V/rad"``, ``"V/(rad/s)"``, ...).
    K5 : float or None
        The fixed K5 used with a K1..K4 table [V/(rad s)].
    raw : twrctl.io.lut.LookupTable
    """

    def __init__(self, raw, scenario=None):
        from .io.lut import gain_units

        self.raw = raw
        self.scenario = scenario
        self.units = gain_units(raw)

    x3_deg = property(lambda self: self.raw.x3_deg)
    x4_deg_s = property(lambda self: self.raw.x4_deg_s)
    gains = property(lambda self: self.raw.gains)
    gain_names = property(lambda self: list(self.raw.gain_names))
    K5 = property(lambda self: self.raw.K5)
    meta = property(lambda self: self.raw.meta)

    def __getitem__(self, name: str) -> np.ndarray:
        """``table["K3"]``: one gain over the grid, (n3, n4)."""
        return self.raw.gains[:, :, self.gain_names.index(name)]

    def __repr__(self) -> str:
        n3, n4, g = self.raw.shape
        return f"<GainTable {', '.join(self.gain_names)} over {n3} pitches x {n4} rates>"

    def sha256(self) -> str:
        """The checksum every twrctl table format stores."""
        return self.raw.sha256()

    def lookup(self, pitch_deg, rate_deg_s, method: str = "nearest") -> np.ndarray:
        """Gains at given pitches [deg] and rates [deg/s], as the robot looks them up
        (``method`` ``"nearest"`` or ``"bilinear"``); shape (points, g)."""
        from .analysis.lut import lookup

        return lookup(self.raw, np.atleast_1d(np.asarray(pitch_deg, float)),
                      np.atleast_1d(np.asarray(rate_deg_s, float)), method)

    def write(self, path: PathLike, fmt: str | None = None, **kw) -> Path:
        """Write the table as ``twrctl lut -o`` does (format from the suffix, or ``fmt``:
        csv, tidy, json, bin, c, mat; ``dtype=``, ``prefix=`` for bin/c)."""
        from .io import lut as io

        return io.write(path, self.raw, fmt, **kw)

    def to_xarray(self):
        """The table as an :class:`xarray.Dataset`: one variable per gain over the
        coordinates ``x3`` [deg] and ``x4`` [deg/s], each with its ``units``.

        Raises
        ------
        ImportError
            If xarray is not installed.
        """
        xr = _optional("xarray", "GainTable.to_xarray()")
        attrs = {k: v for k, v in self.raw.meta.items()
                 if isinstance(v, (str, int, float)) and not isinstance(v, bool)}
        if self.K5 is not None:
            attrs["K5"] = self.K5
            attrs["K5_units"] = self.units.get("K5", "")
        attrs["sha256"] = self.sha256()
        return xr.Dataset(
            {n: (("x3", "x4"), self[n], {"units": self.units.get(n, "")})
             for n in self.gain_names},
            coords={"x3": ("x3", self.x3_deg, {"units": "deg", "description": "pitch"}),
                    "x4": ("x4", self.x4_deg_s, {"units": "deg/s",
                                                 "description": "pitch rate"})},
            attrs=attrs)

    def to_pandas(self, units_in_names: bool = False):
        """One row per cell (the tidy layout), indexed by (``x3``, ``x4``); units in
        ``df.attrs["units"]`` or in the column names (``"K1 [V/rad]"``).

        Raises
        ------
        ImportError
            If pandas is not installed.
        """
        pd = _optional("pandas", "GainTable.to_pandas()")
        index = pd.MultiIndex.from_product([self.x3_deg, self.x4_deg_s], names=["x3", "x4"])
        df = _frame(pd, index, {n: self[n].ravel() for n in self.gain_names},
                    {n: self.units.get(n, "") for n in self.gain_names}, units_in_names,
                    {"K5": self.K5})
        df.attrs["index_units"] = {"x3": "deg", "x4": "deg/s"}
        return df


def build_table(scenario, *, set: Overrides = None, x3=None, x4=None, k5: bool = False,
                what: str = "gains", force: bool = False) -> GainTable:
    """Tabulate a scenario's gains (or the EKF's P row) for the robot.

    The table of ``twrctl lut`` (thesis appendix A.6.14-15): the CARE of the
    scenario's model at every cell, solved by the certified tracker marching
    over the grid.

    Parameters
    ----------
    scenario : str, Path or Scenario
    set : list of str or dict, optional
        Scenario field overrides, as ``--set``.
    x3, x4 : str or (lo, hi, step), optional
        Pitch [deg] and pitch-rate [deg/s] grids, ``"LO:HI:STEP"`` or
        ``"LO:HI:Nn"`` or a tuple (default: ``implementation.grid``, else the
        thesis's -20:20:1 x -130:130:5).
    k5 : bool, default False
        Also tabulate K5 (the thesis keeps it fixed at the linear design's).
    what : {"gains", "ekf-row"}
        K1..K4, or the third row of the EKF's P (P31..P34).
    force : bool, default False
        Build beyond the cell limit.

    Returns
    -------
    GainTable

    Raises
    ------
    ScenarioError
        If the scenario or an override is invalid.
    LutError
        If a grid is invalid or a cell has no stabilising gain (the message
        lists the cells; e.g. Model B at pitch 0).
    LimitError
        If the grid is beyond the cell limit and ``force`` is False.

    Examples
    --------
    >>> table = twrctl.build_table("scenarios/robot/twr-ev3-freezing-A.yaml",
    ...                            x3="-20:20:5", x4="-130:130:65")
    >>> table.to_xarray().K3.sel(x3=0, x4=0).attrs["units"]
    'V/rad'
    """
    from .analysis.lut import THESIS_X3, THESIS_X4, build_table as build
    from .io import lut as io
    from .io.limits import MAX_TABLE_CELLS, check_cells

    if k5 and what != "gains":
        raise io.LutError("k5: applies to what='gains'")
    sc, source = _scenario(scenario, set)
    impl = sc.implementation
    g3, g4 = impl.grid.as_tuples() if impl is not None else (THESIS_X3, THESIS_X4)
    with _input_errors():
        g3 = io.parse_axis(_grid_text(x3), "x3") if x3 is not None else g3
        g4 = io.parse_axis(_grid_text(x4), "x4") if x4 is not None else g4
    check_cells([round((g[1] - g[0]) / g[2]) + 1 for g in (g3, g4)], "x3 x x4",
                MAX_TABLE_CELLS, force=force)
    return GainTable(build(sc, g3, g4, include_k5=k5, what=what, source=source), sc)


# ------------------------------------------------------------------ studies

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
        from .analysis.study import render_rows, value_units

        self.study = study
        self.run = run
        self.rows = render_rows(study, run)
        self.axes = list(study.axes)
        self.value_units = value_units(study)

    name = property(lambda self: self.study.spec.name)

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
        from .analysis.study import _CELL_FIELDS

        taken, out = set(_CELL_FIELDS) | {"axes"}, []
        for i, a in enumerate(self.axes):
            name = a.name.replace("/", "_") or f"axis_{i}"
            name = f"axis_{name}" if name in taken else name
            taken.add(name)
            out.append(name)
        return out

    def to_pandas(self, units_in_names: bool = False):
        """One row per cell: a column per axis (its value, or the case's label), then ``status``,
        ``value``, ``reference``, ``difference``, ``matches``, ``note``; units in
        ``df.attrs["units"]`` or the column names.

        Raises
        ------
        ImportError
            If pandas is not installed.
        """
        pd = _optional("pandas", "StudyResults.to_pandas()")
        cols, units = self._columns()
        axes = {}
        for i, a in enumerate(self.axes):  # numbers where the axis is a path over numbers
            values = dict(zip(a.labels, a.numeric or a.labels))
            axes[a.name] = [values[r.labels[i]] for r in self.rows]
        data = {**axes, **cols, "matches": [r.matches for r in self.rows]}
        units = {**{a.name: a.unit or "1" for a in self.axes}, **units, "matches": "1"}
        df = _frame(pd, pd.RangeIndex(len(self.rows), name="cell"), data, units,
                    units_in_names, {"study": self.name})
        return df

    def to_xarray(self):
        """The cells as an :class:`xarray.Dataset`, one dimension per axis with its
        labels as coordinate (``value``, ``reference``, ``difference``, ``status``,
        ``note``), as ``xarray.open_dataset`` reads the study's HDF5 file.

        Raises
        ------
        ImportError
            If xarray is not installed.
        """
        xr = _optional("xarray", "StudyResults.to_xarray()")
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
        from .analysis.study import write_outputs

        return write_outputs(self.study, self.run, _stem(output), figure)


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
        The study YAML file (a base scenario and axes over its fields).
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
    from .analysis.cache import open_cache
    from .analysis.executors import make_executor
    from .analysis.study import load_study, run_study as run
    from .io.limits import check_jobs

    check_jobs(jobs, "jobs")
    st = load_study(path, _assignments(set), force=force)
    if isinstance(cache, bool) and cache:
        cache = None
    ex = make_executor(executor, jobs=jobs, scheduler=scheduler,
                       scheduler_file=scheduler_file)
    try:
        store = open_cache(cache or None, enabled=cache is not False)
        try:
            result = run(st, ex, store, progress=progress)
        finally:
            store.close()
    finally:
        ex.close()
    return StudyResults(st, result)
