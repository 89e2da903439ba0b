"""``controllability_map``: rank maps of a scenario's SDC model over a state grid."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

from ..io.messages import InputError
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
        from ..io.map_h5 import FIELD_DESCRIPTIONS, FIELD_UNITS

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
        from ..io.map_h5 import axis_label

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
            x6 = x[:, plant.n_states] if x.shape[1] > plant.n_states else None
            stats = cm.overlay_stats(self.raw, run.time, np.degrees(x[:, plant.pitch]),
                                     np.degrees(x[:, plant.rate]), x6, label=label)
        return {k: v for k, v in stats.items() if k not in ("t", "coords", "deficient")}

    def save(self, path: PathLike) -> Path:
        """Write the HDF5 map ``controllability-map -o`` writes (atomically)."""
        from ..analysis import ctrb as cm

        attrs = {}
        if self.scenario is not None:
            import yaml

            from ..io.scenario import resolved_dict

            resolved = resolved_dict(self.scenario)
            attrs = {"scenario": yaml.safe_dump(resolved, sort_keys=False),
                     "scenario_json": json.dumps(resolved, default=str),
                     "scenario_name": self.scenario.name,
                     "scenario_file": self.source or ""}
        return cm.write_map(path, self.raw, attrs=attrs)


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

    Examples
    --------
    >>> m = twrctl.controllability_map("scenarios/thesis/twr-ev3-freezing-B.yaml",
    ...                                x3="-90:90:41n", x4="-1e5:1e5:41n")
    >>> m.summary()["upright_rank"]
    5
    """
    from ..analysis import ctrb as cm
    from ..io.limits import MAX_MAP_CELLS, check_cells

    if rtol is not None and not 0 < rtol < 1:
        raise InputError(f"rtol: must be in (0, 1), got {rtol:g}")
    problem, sc, source = resolve_problem(scenario, set)
    if x6 is not None and states is None:  # x6: the soft constraint's augmented system
        states = problem.plant.n_states + 1
    if outputs is not None:
        if not observability:
            raise InputError("outputs: applies to observability maps only "
                             "(observability=True)")
        outputs = tuple(int(i) - 1 for i in outputs)
        if len(set(outputs)) != len(outputs):
            raise InputError(f"outputs: a state is listed twice in {[i + 1 for i in outputs]}")
    try:
        spec = cm.spec_from_problem(problem, kind="obsv" if observability else "ctrb",
                                    n_states=states, outputs=outputs, rtol=rtol)
    except cm.MapSpecError as exc:  # in this function's words
        raise InputError(f"{ {'n_states': 'states'}.get(exc.parameter, exc.parameter)}: "
                         f"{exc.message}") from None
    with input_errors():
        given = {"x3": x3, "x4": x4, "x6": x6}
        if x6 is not None and spec.dims != 3:
            raise InputError(f"x6: applies to the soft-constrained system of "
                             f"{problem.plant.n_states + 1} states")
        axes = [cm.parse_axis(grid_text(given[a.name]), a.name, a.units)
                if given[a.name] is not None else a
                for a in cm.default_axes(spec.system, spec.n_states, spec.kind)]
        cm.check_size(spec, axes)
    check_cells([a.n for a in axes], " x ".join(a.name for a in axes), MAX_MAP_CELLS,
                force=force)
    return ControllabilityMap(cm.compute_map(spec, axes, progress=progress), sc, source)
