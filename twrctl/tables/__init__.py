"""Gain lookup tables: one room for building, checking, looking up and storing them.

Modules, one job each (they import only :mod:`twrctl.io`, :mod:`twrctl.models`,
:mod:`twrctl.control` and each other, never the simulator, analyses, deploy or
the CLI):

``table``   the :class:`LookupTable` type, its grid axes, units, metadata, sha256
``design``  what a table is made for (:class:`Design`: the design fields of a problem),
            the fixed gain, the design checksum
``build``   the exact gains of every cell (CARE / DARE on the grid), :func:`table_from_problem`
``check``   :func:`check_table` (is a table made for this design and grid),
            :func:`interpolation_error`
``lookups`` compiled nearest / bilinear lookups, :func:`lookup` at arrays of points
``catalog`` the one list of formats (names, suffixes; light: the CLI's choices)
``formats`` every format's writer, reader and recogniser; :func:`read`, :func:`write`
``source``  the table a scenario names (build, exact or a file beside it), got once
``budget``  what a table costs on the EV3 brick

A scenario's table: ``twrctl.sim.setup.build_table(scenario)`` (scenario ->
problem -> :func:`table_from_problem`).
"""
from __future__ import annotations

import importlib

_NAMES = {
    "table": ("LookupTable", "LutError", "grid_axis", "parse_axis", "gain_units", "grid_dict",
              "table_sha256", "GAIN_UNITS"),
    "design": ("Design", "linear_gain", "design_sha256"),
    "build": ("THESIS_X3", "THESIS_X4", "WHATS", "CellFailure", "TableBuildError",
              "solve_grid", "solve_grid_discrete", "exact_values", "table_from_problem"),
    "check": ("check_table", "interpolation_error"),
    "lookups": ("lookup", "lookup_nearest", "lookup_bilinear"),
    "formats": ("REGISTRY", "FORMATS", "EXTENSIONS", "READABLE", "read", "write",
                "format_from_suffix", "check_prefix"),
    "source": ("TableHandle", "resolve_table", "table_path"),
    "budget": ("BrickBudget", "brick_budget", "ram_bytes_python"),
}
_WHERE = {name: mod for mod, names in _NAMES.items() for name in names}
__all__ = sorted(_WHERE)


def __getattr__(name: str):  # lazy: importing the room compiles nothing
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
