"""``build_table``: a scenario's gains over pitch x pitch rate, as the robot reads them."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .inputs import (Overrides, PathLike, data_frame, grid_text, input_errors, need_package,
                     resolve_scenario)

# ------------------------------------------------------------------ gain tables

#: the grid's dimension names, as the table's HDF5 and .mat files name them
DIMS = ("x3_deg", "x4_deg_s")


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
    problem : Problem
        The design the table was built for.
    raw : twrctl.tables.table.LookupTable
    """

    def __init__(self, raw, scenario=None, problem=None, source: str | None = None):
        from ..tables.table import gain_units

        self.raw = raw
        self.scenario = scenario
        self.problem = problem
        self.source = source
        self.units = gain_units(raw)
        self._budgets: dict = {}

    #: the command whose ``--json`` is :meth:`document`
    command = "lut"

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
        from ..tables.lookups import lookup

        return lookup(self.raw, np.atleast_1d(np.asarray(pitch_deg, float)),
                      np.atleast_1d(np.asarray(rate_deg_s, float)), method)

    def write(self, path: PathLike, fmt: str | None = None, **kw) -> Path:
        """Write the table as ``twrctl lut -o`` does (format from the suffix, or ``fmt``:
        :data:`twrctl.tables.catalog.FORMATS`; ``dtype=``, ``prefix=`` for bin/c)."""
        from ..tables import formats

        return formats.write(path, self.raw, fmt, **kw)

    def interpolation_error(self) -> dict:
        """The worst nearest and bilinear lookup error against the exact gains at the
        grid's midpoints, per gain (what ``twrctl lut`` prints and its ``--json``
        reports as ``interpolation_error``)."""
        from ..tables.check import interpolation_error

        return interpolation_error(self.raw, self.problem, self.raw.meta.get("what", "gains"))

    def budget(self, dtype: str = "float64"):
        """What the table costs on the brick (``storage``, ``ram_python_bytes``,
        ``sizes_by_format_bytes``, ...) stored at ``dtype``."""
        from ..tables.budget import brick_budget

        if dtype not in self._budgets:
            self._budgets[dtype] = brick_budget(self.raw, dtype)
        return self._budgets[dtype]

    def period(self):
        """Can the brick hold the controller's period (the scenario's
        ``implementation.timing`` profile, else the default one).

        Raises
        ------
        InputError
            If the timing profile cannot be read.
        """
        from ..io.guard.messages import InputError
        from ..io.schema.timing import TimingProfileError, period_report

        impl = self.scenario.implementation if self.scenario is not None else None
        try:
            return period_report(self.raw.meta.get("period_s"),
                                 impl.timing if impl is not None else "none", self.source)
        except TimingProfileError as exc:
            raise InputError(f"{self.source}: implementation.timing: {exc}") from None

    def document(self, output: PathLike, fmt: str, dtype: str = "float64",
                 interpolation_error: dict | None = None) -> dict:
        """``twrctl lut --json`` (schema ``lut``) of the table written to ``output`` in
        format ``fmt`` at ``dtype``: grid, gains and units, size, the brick's budget,
        the period, the worst lookup errors (computed unless given)."""
        from ..tables.table import grid_dict

        t, budget = self.raw, self.budget(dtype)
        err = self.interpolation_error() if interpolation_error is None else \
            interpolation_error
        return {"scenario": self.scenario.name if self.scenario is not None else None,
                "output": str(output), "format": fmt,
                "shape": list(t.shape), "gains": t.gain_names,
                "gain_units": self.units, "K5_V_per_rad_s": t.K5, "grid": grid_dict(t),
                "design": t.meta.get("design"), "period": self.period().as_dict(),
                "size_bytes": Path(output).stat().st_size, "storage": budget.storage,
                "ram_python_bytes": budget.ram_python_bytes,
                "ram_budget_bytes": budget.ram_budget_bytes,
                "sizes_by_format_bytes": budget.sizes_by_format_bytes, "sha256": t.sha256(),
                "interpolation_error": err}

    def to_xarray(self):
        """The table as an :class:`xarray.Dataset`: one variable per gain over the
        coordinates ``x3_deg`` [deg] and ``x4_deg_s`` [deg/s], each with its
        ``units``: the names of the table's HDF5 file (``lut -f h5``, which
        ``xarray.open_dataset(f, engine="h5netcdf")`` reads) and of its ``.mat``.

        Raises
        ------
        ImportError
            If xarray is not installed.
        """
        xr = need_package("xarray", "GainTable.to_xarray()")
        attrs = {k: v for k, v in self.raw.meta.items()
                 if isinstance(v, (str, int, float)) and not isinstance(v, bool)}
        if self.K5 is not None:
            attrs["K5"] = self.K5
            attrs["K5_units"] = self.units.get("K5", "")
        attrs["sha256"] = self.sha256()
        return xr.Dataset(
            {n: (DIMS, self[n], {"units": self.units.get(n, "")})
             for n in self.gain_names},
            coords={DIMS[0]: (DIMS[0], self.x3_deg, {"units": "deg", "description": "pitch"}),
                    DIMS[1]: (DIMS[1], self.x4_deg_s, {"units": "deg/s",
                                                       "description": "pitch rate"})},
            attrs=attrs)

    def to_pandas(self, units_in_names: bool = False):
        """One row per cell (the tidy layout), indexed by (``x3_deg``, ``x4_deg_s``); units in
        ``df.attrs["units"]`` or in the column names (``"K1 [V/rad]"``).

        Raises
        ------
        ImportError
            If pandas is not installed.
        """
        pd = need_package("pandas", "GainTable.to_pandas()")
        index = pd.MultiIndex.from_product([self.x3_deg, self.x4_deg_s], names=list(DIMS))
        return data_frame(pd, index, {n: self[n].ravel() for n in self.gain_names},
                          {n: self.units.get(n, "") for n in self.gain_names}, units_in_names,
                          {"K5": self.K5}, dict(zip(DIMS, ("deg", "deg/s"))))


def build_table(scenario, *, set: Overrides = None, x3=None, x4=None, k5: bool = False,
                what: str = "gains", force: bool = False,
                names: tuple[str, str] | None = None) -> GainTable:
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
        plant's table grid: the thesis's -20:20:1 x -130:130:5 for the robot).
    k5 : bool, default False
        Also tabulate K5 (the thesis keeps it fixed at the linear design's).
    what : {"gains", "ekf-row"}
        K1..K4, or the third row of the EKF's P (P31..P34).
    force : bool, default False
        Build beyond the cell limit.
    names : (str, str), optional
        The words messages use for ``x3`` and ``x4`` (``twrctl lut`` passes its
        flags).

    Returns
    -------
    GainTable

    Raises
    ------
    ScenarioError
        If the scenario or an override is invalid.
    LutError
        If a grid is invalid; ``TableBuildError`` (a LutError) if a cell has no
        stabilising gain: the message lists the cells (e.g. Model B at pitch 0),
        ``.failures`` holds them and ``.table`` the table with NaN there.
    LimitError
        If the grid is beyond the cell limit and ``force`` is False.

    Examples
    --------
    >>> table = twrctl.build_table("scenarios/robot/twr-ev3-freezing-A.yaml",
    ...                            x3="-20:20:5", x4="-130:130:65")
    >>> table.to_xarray().K3.sel(x3_deg=0, x4_deg_s=0).attrs["units"]
    'V/rad'
    """
    from ..io.guard.limits import MAX_TABLE_CELLS, check_cells
    from ..sim.setup import problem_from_scenario, table_of
    from ..tables.table import LutError, parse_axis

    n3, n4 = names or ("x3", "x4")
    if k5 and what != "gains":
        raise LutError("k5: applies to what='gains'")
    sc, source = resolve_scenario(scenario, set)
    impl = sc.implementation
    g3, g4 = impl.grid.as_tuples() if impl is not None else sc.plant.registered.table_grid
    with input_errors():
        g3 = parse_axis(grid_text(x3), n3) if x3 is not None else g3
        g4 = parse_axis(grid_text(x4), n4) if x4 is not None else g4
    check_cells([round((g[1] - g[0]) / g[2]) + 1 for g in (g3, g4)], f"{n3} x {n4}",
                MAX_TABLE_CELLS, force=force)
    problem = problem_from_scenario(sc, source=source)
    # as lut: the problem's own table when it is the one asked for (one build)
    return GainTable(table_of(problem, sc, g3, g4, include_k5=k5, what=what), sc, problem,
                     source)
