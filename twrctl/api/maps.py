"""``controllability_map``: rank maps of a scenario's SDC model over a state grid."""
from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from ..io.guard.messages import InputError
from .inputs import (Overrides, PathLike, data_frame, grid_text, input_errors, need_package,
                     resolve_problem)

# ------------------------------------------------------------------ maps

_MAP_NAMES = {"cls": "class"}  # the HDF5 map's dataset names


class ControllabilityMap:
    """Rank and degree of controllability (or observability) over a state grid.

    Attributes
    ----------
    axes : list of GridAxis
        The grid: ``x3`` pitch [deg], ``x4`` pitch rate [deg/s] (and ``x6`` [V]
        for the 6-state soft-constrained system); ``axis.values()``.
    data : dict of ndarray
        Per cell, shape ``(n3, n4[, n6])``: ``rank``, ``rank_exact``,
        ``rank_structural``, ``sigma_ratio``, ``sigma_max``, ``tolerance``,
        ``class`` (0 full, 1 numerical, 2 structural, 3 exact, 4 undefined).
    spec : MapSpec
        Which matrices were tested (``spec.describe()``).
    trajectory : dict or None
        The statistics of the last :meth:`overlay` (``trajectory`` of the
        ``--json`` document).
    raw : twrctl.analysis.ctrb.MapResult
    """

    def __init__(self, raw, scenario=None, source: str | None = None):
        self.raw = raw
        self.scenario = scenario
        self.source = source
        self.spec = raw.spec
        self.axes = list(raw.axes)
        self.data = {_MAP_NAMES.get(k, k): v for k, v in raw.data.items()}
        self.trajectory: dict | None = None  # the last overlay's statistics

    #: the command whose ``--json`` is :meth:`document`
    command = "controllability-map"

    def __repr__(self) -> str:
        grid = " x ".join(f"{a.name} {a.n}" for a in self.axes)
        return f"<ControllabilityMap {self.spec.describe()}; {grid}>"

    def summary(self) -> dict:
        """Counts per rank and class, the tolerance rule, the upright's rank (as
        ``twrctl controllability-map --json``)."""
        return self.raw.summary()

    def _fields(self):
        from ..io.hdf5.maps import FIELD_DESCRIPTIONS, FIELD_UNITS

        return [(_MAP_NAMES.get(k, k), self.raw.data[k], FIELD_UNITS[k], FIELD_DESCRIPTIONS[k])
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
        from ..io.hdf5.maps import axis_label

        xr = need_package("xarray", "ControllabilityMap.to_xarray()")
        dims = [a.name for a in self.axes]
        coords = {a.name: (a.name, a.values(),
                           {"units": a.units,
                            "description": f"{axis_label(self.spec.system, a.name)} ({a.text()})"})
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
        pd = need_package("pandas", "ControllabilityMap.to_pandas()")
        index = pd.MultiIndex.from_product([a.values() for a in self.axes],
                                           names=[a.name for a in self.axes])
        fields = self._fields()
        return data_frame(pd, index, {n: d.ravel() for n, d, _, _ in fields},
                          {n: u for n, _, u, _ in fields}, units_in_names,
                          {"description": self.spec.describe()},
                          {a.name: a.units for a in self.axes})

    def overlay(self, run) -> dict:
        """Where a simulated trajectory runs through the map (``--overlay``/``--simulate``).

        Parameters
        ----------
        run : Simulation
            A recorded run (:func:`twrctl.simulate`) of the same plant.

        Returns
        -------
        dict
            ``samples``, ``inside`` (samples within the grid), ``deficient_cells``
            and ``fraction_deficient`` (samples in rank-deficient cells),
            ``cells_by_class``, ``fraction_deficient_at_samples`` and
            ``first_deficient_time_s``: the ``trajectory`` of
            ``controllability-map --json``.

        Raises
        ------
        InputError
            If the run has no x6 for a 6-state map, or was not recorded.
        """
        import numpy as np

        from ..analysis import ctrb as cm

        x, plant = run.raw.x, run.problem.plant
        if not len(x):
            raise InputError("overlay: the run was not recorded (simulate(..., record=True))")
        label = f"{getattr(run.scenario, 'name', run.problem.system)}, " \
                f"{run.problem.pitch_deg:g} deg ({run.verdict.outcome})"
        with input_errors():
            return self._overlay(run.time, x, plant, label)

    def overlay_trace(self, path: PathLike) -> dict:
        """Where the trajectory of an HDF5 trace (``twrctl simulate -o``) of the map's
        scenario runs through the map (``--overlay``); as :meth:`overlay`.

        Raises
        ------
        InputError
            If the trace is not one of this map's scenario, or has no x6 for a
            6-state map.
        """
        return self.overlay_points(*trace_trajectory(path, self.scenario), name=str(path))

    def overlay_points(self, t, x, label: str, name: str = "overlay") -> dict:
        """As :meth:`overlay`, for a trajectory ``x`` (samples x states, SI units, the
        TWR's order) at times ``t`` [s]; a mistake is an InputError naming ``name``."""
        try:
            return self._overlay(t, x, None, label)
        except InputError:
            raise
        except ValueError as exc:
            raise InputError(f"{name}: {exc}") from None

    def _overlay(self, t, x, plant, label: str) -> dict:
        """The trajectory's statistics (kept whole for the file and the figure, and
        as :attr:`trajectory`)."""
        import numpy as np

        from ..analysis import ctrb as cm

        pitch, rate, n = (2, 3, 5) if plant is None else (plant.pitch, plant.rate,
                                                         plant.n_states)
        x6 = x[:, n] if x.shape[1] > n else None
        stats = cm.overlay_stats(self.raw, t, np.degrees(x[:, pitch]), np.degrees(x[:, rate]),
                                 x6, label=label)
        self.raw.overlay = stats
        self.trajectory = {k: v for k, v in stats.items()
                           if k not in ("t", "coords", "deficient")}
        return self.trajectory

    def document(self, output: PathLike, figure: PathLike | None = None) -> dict:
        """``twrctl controllability-map --json`` (schema ``controllability-map``): the
        :meth:`summary`, the files written, the trajectory of an overlay."""
        doc = {**self.summary(), "output": str(output),
               "figure": None if figure is None else str(figure)}
        if self.trajectory is not None:
            doc["trajectory"] = self.trajectory
        return doc

    def save(self, path: PathLike) -> Path:
        """Write the HDF5 map ``controllability-map -o`` writes (atomically)."""
        from ..analysis import ctrb as cm

        attrs = {}
        if self.scenario is not None:
            import yaml

            from ..io.schema.scenario import resolved_dict

            resolved = resolved_dict(self.scenario)
            attrs = {"scenario": yaml.safe_dump(resolved, sort_keys=False),
                     "scenario_json": json.dumps(resolved, default=str),
                     "scenario_name": self.scenario.name,
                     "scenario_file": self.source or ""}
        return cm.write_map(path, self.raw, attrs=attrs)


def trace_trajectory(path: PathLike, scenario=None) -> tuple:
    """(t, x, label) of an HDF5 trace, checked to be one of ``scenario`` (when given)."""
    from ..io.hdf5.trace import read_trace
    from ..io.hdf5.tracecheck import check_trace_matches

    path = Path(path)
    tr = read_trace(path)
    if scenario is not None:
        check_trace_matches(tr, scenario, path)
    return tr["time"], tr["x"], (tr.get("scenario") or {}).get("name") or path.stem


#: the words a message uses for each parameter (the command line passes its flags)
NAMES = {"x3": "x3", "x4": "x4", "x6": "x6", "states": "states", "outputs": "outputs",
         "rtol": "rtol", "observability": "observability=True"}


def _outputs(outputs: Sequence[int] | None, words: Mapping[str, str]) -> tuple | None:
    """Measured states numbered like the thesis (1..n) -> indices, each once."""
    if outputs is None:
        return None
    out = tuple(int(i) - 1 for i in outputs)
    if len(set(out)) != len(out):  # (the builtin: this function has no set= parameter)
        raise InputError(f"{words['outputs']}: a state is listed twice in "
                         f"{[i + 1 for i in out]}")
    return out


def _spec(problem, words, observability: bool, states, outputs, rtol):
    """The matrices to test, every mistake in ``words``."""
    from ..analysis import ctrb as cm

    chosen = _outputs(outputs, words)
    try:
        return cm.spec_from_problem(problem, kind="obsv" if observability else "ctrb",
                                    n_states=states, outputs=chosen, rtol=rtol)
    except cm.MapSpecError as exc:  # the library names its parameter; we, ours
        name = {"n_states": "states"}.get(exc.parameter, exc.parameter)
        raise InputError(f"{words.get(name, name)}: {exc.message}") from None
    except ValueError as exc:
        raise InputError(str(exc)) from None


def _axes(spec, words, grids: Mapping) -> list:
    """The grid: each axis given (text or (lo, hi, step)) or the plant's default."""
    from ..analysis import ctrb as cm

    with input_errors():
        if grids.get("x6") is not None and spec.dims != 3:
            raise InputError(f"{words['x6']}: applies to the 6-state soft-constrained "
                             f"system ({words['states']} 6)")
        axes = [cm.parse_axis(grid_text(grids[a.name]), a.name, a.units, words[a.name])
                if grids.get(a.name) is not None else a
                for a in cm.default_axes(spec.system, spec.n_states, spec.kind)]
        cm.check_size(spec, axes)
    return axes


@dataclass
class MapPlan:
    """A map set up and checked, not yet computed (:func:`plan_map`).

    Attributes
    ----------
    spec : MapSpec
        Which matrices are tested.
    axes : list of GridAxis
        The grid.
    problem : Problem
    scenario : Scenario or None
    source : str or None
        The scenario's file.
    own_states : int
        The size of the scenario's own system (a map of another size is named for it).
    """

    spec: Any
    axes: list
    problem: Any
    scenario: Any
    source: str | None
    own_states: int

    @property
    def suffix(self) -> str:
        """``ctrb`` / ``obsv``, or ``ctrb-6state`` for a size other than the scenario's."""
        kind = self.spec.kind
        return kind if self.spec.n_states == self.own_states else \
            f"{kind}-{self.spec.n_states}state"

    def compute(self, progress=None) -> ControllabilityMap:
        """Compute the map (``progress(done, total)`` cells)."""
        from ..analysis import ctrb as cm

        return ControllabilityMap(cm.compute_map(self.spec, self.axes, progress=progress),
                                  self.scenario, self.source)


def plan_map(scenario, *, set: Overrides = None, observability: bool = False,
             states: int | None = None, outputs: Sequence[int] | None = None,
             x3=None, x4=None, x6=None, rtol: float | None = None, force: bool = False,
             names: Mapping[str, str] | None = None) -> MapPlan:
    """Set up and check the map of :func:`controllability_map` without computing it
    (same parameters); ``names`` are the words its messages use for the parameters
    (``twrctl controllability-map`` passes its flags: ``{"x3": "--x3", ...}``)."""
    from ..analysis import ctrb as cm
    from ..io.guard.limits import MAX_MAP_CELLS, check_cells

    words = {**NAMES, **(names or {})}
    if rtol is not None and not 0 < rtol < 1:
        raise InputError(f"{words['rtol']}: must be in (0, 1), got {rtol:g}")
    problem, sc, source = resolve_problem(scenario, set)
    if x6 is not None and states is None:  # x6: the soft constraint's augmented system
        states = problem.plant.n_states + 1
    if outputs is not None and not observability:
        raise InputError(f"{words['outputs']}: applies to {words['observability']} "
                         "maps only")
    spec = _spec(problem, words, observability, states, outputs, rtol)
    axes = _axes(spec, words, {"x3": x3, "x4": x4, "x6": x6})
    check_cells([a.n for a in axes], " x ".join(words[a.name] for a in axes), MAX_MAP_CELLS,
                force=force)
    return MapPlan(spec, axes, problem, sc, source, cm.spec_from_problem(problem).n_states)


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
    states : int, optional
        The size of the system mapped, among those the plant offers (the TWR: 5
        as the thesis, 4 without x5, or 6 with the soft constraint's x6, the
        default when ``saturation.kind`` is soft).
    outputs : sequence of int, optional
        Measured states for observability, numbered like the thesis (1..n).
    x3, x4, x6 : str or (lo, hi, step), optional
        Grids in deg, deg/s and V: ``"LO:HI:STEP"``, ``"LO:HI:Nn"`` (N values)
        or a tuple (lo, hi, step). Default: the plant's map grid (for the
        thesis's plants its ranges, 401 x 401).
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

    See Also
    --------
    plan_map : the same checks, without computing.

    Examples
    --------
    >>> m = twrctl.controllability_map("scenarios/thesis/twr-ev3-freezing-B.yaml",
    ...                                x3="-90:90:41n", x4="-1e5:1e5:41n")
    >>> m.summary()["upright_rank"]
    5
    """
    return plan_map(scenario, set=set, observability=observability, states=states,
                    outputs=outputs, x3=x3, x4=x4, x6=x6, rtol=rtol,
                    force=force).compute(progress)
