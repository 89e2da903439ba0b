"""The HDF5 file of a controllability / observability map (``twrctl controllability-map``).

Layout: file attributes (what was mapped, the tolerance rule, the summary, the
caller's own such as the scenario), ``/grid/<axis>`` dimension scales hard-linked
beside the fields, one gzip dataset per field (``rank``, ``rank_exact``,
``rank_structural``, ``sigma_ratio``, ``sigma_max``, ``tolerance``, ``class``)
indexed by the grid's axes (attribute ``dims``), and ``/overlay`` when a
trajectory was drawn on the map. Plain data in and out: :mod:`twrctl.analysis.ctrb`
turns it into a ``MapResult``.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .common import attach, h5_output
from ..guard.messages import InputError

#: the codes of the ``class`` dataset (why rank is lost), in order 0..4
CLASS_NAMES = ("full", "numerical", "structural", "exact", "undefined")
#: what each mapped state is called on a figure and in the grid's descriptions
AXIS_LABELS = {"x3": "x3 pitch", "x4": "x4 pitch rate", "x6": "x6 soft-constraint state"}


def axis_label(system: str | None, name: str) -> str:
    """What a map axis is for a plant: the axes x3 / x4 are its pitch and rate states
    (the plant registry; "x3 pitch" for the TWR and the cart-pole), x6 the soft
    constraint's state."""
    from ...models import registry
    try:
        pl = registry.get(system)
    except (KeyError, registry.PlantError):
        return AXIS_LABELS.get(name, name)
    k = {"x3": pl.pitch, "x4": pl.rate}.get(name)
    if k is None:
        return AXIS_LABELS.get(name, name)
    return pl.state_label(k)

FIELD_UNITS = {"rank": "1", "rank_exact": "1", "rank_structural": "1", "sigma_ratio": "1",
               "sigma_max": "state units of the test matrix", "tolerance": "as sigma_max",
               "cls": "class code"}
FIELD_DESCRIPTIONS = {
    "rank": "rank by the tolerance rule (attribute tolerance_rule), as MATLAB rank(ctrb(A,B))",
    "rank_exact": "rank over the rationals of the test matrix of the floating-point A(x), "
                  "B(x) (GF(p) arithmetic, no tolerance)",
    "rank_structural": "generic rank of the zero pattern of A(x), B(x) (and C)",
    "sigma_ratio": "smallest over largest singular value of the test matrix",
    "sigma_max": "largest singular value of the test matrix",
    "tolerance": "absolute tolerance used by the rank rule",
    "cls": "0 full, 1 numerical, 2 structural, 3 exact, 4 undefined (attribute classes)",
}
class MapFileError(InputError):
    """Not a complete twrctl map file; ``str()`` names the file and what is missing."""


#: per-sample overlay entries stored as datasets, not attributes
_OVERLAY_ARRAYS = ("t", "coords", "deficient")


def _dataset(field: str) -> str:
    return "class" if field == "cls" else field


def write_map(path, attrs: dict, grid: list[tuple[str, np.ndarray, str, str]],
              fields: dict[str, np.ndarray], overlay: dict | None = None) -> Path:
    """Write a map atomically.

    ``grid``: per axis ``(name, values, units, text)`` in the fields' index order
    (``text`` is the range as the user writes it, e.g. ``-90:90:401n``); ``fields``:
    name -> array over the grid; ``overlay``: the trajectory drawn on the map (``t``,
    ``coords`` per axis, ``deficient`` per sample; every other entry an attribute).
    """
    import h5py

    path = Path(path)
    with h5_output(path) as h5:
        h5.attrs.update(attrs)
        g = h5.create_group("grid")
        scales = []
        for name, values, units, text in grid:
            ds = g.create_dataset(name, data=values)
            ds.attrs["units"] = units
            ds.attrs["description"] = axis_label(attrs.get("system"), name) + f" ({text})"
            ds.make_scale(name)  # xarray (h5netcdf): the fields' coordinates
            h5[name] = ds  # a hard link beside the fields, no copy
            scales.append(ds)
        dims = ",".join(name for name, *_ in grid)
        for k, v in fields.items():
            ds = h5.create_dataset(_dataset(k), data=v, compression="gzip",
                                   compression_opts=4, shuffle=True)
            ds.attrs["units"] = FIELD_UNITS[k]
            ds.attrs["description"] = FIELD_DESCRIPTIONS[k]
            ds.attrs["dims"] = dims
            attach(ds, *scales)
        if overlay is not None:
            go = h5.create_group("overlay")
            for k, v in overlay.items():
                if k in _OVERLAY_ARRAYS:
                    continue
                go.attrs[k] = json.dumps(v) if isinstance(v, dict) else (
                    np.nan if v is None else v)
            ds = go.create_dataset("time", data=overlay["t"])
            ds.attrs["units"] = "s"
            for (name, _, units, _), v in zip(grid, overlay["coords"]):
                ds = go.create_dataset(name, data=v)
                ds.attrs["units"] = units
            ds = go.create_dataset("deficient", data=overlay["deficient"].astype(np.int8))
            ds.attrs["units"] = "1"
            ds.attrs["description"] = "1 where the pair at the sample itself is rank deficient"
    return path


def read_map(path, fields=tuple(FIELD_UNITS)) -> dict:
    """A map file as plain data: ``attrs`` (dict), ``grid`` (per axis ``(name, values,
    units)`` in index order), ``fields`` (name -> array) and ``overlay`` (dict or None).
    Refused with one line (:class:`MapFileError`, or TraceError from the bounded check of
    :func:`twrctl.io.hdf5.tracecheck.check_map_file`) when it is not a complete map."""
    from .tracecheck import check_map_file

    check_map_file(path, str(path))
    try:
        return _read(path, fields)
    except (KeyError, ValueError, TypeError, IndexError, OSError) as exc:
        raise MapFileError(f"{path}: not a complete twrctl map ({type(exc).__name__}: "
                           f"{exc})") from None


def _read(path, fields) -> dict:
    import h5py

    from .read import open_h5

    with open_h5(path) as h5:
        attrs = {k: h5.attrs[k] for k in h5.attrs}
        names = [n for n in str(h5[_dataset(fields[0])].attrs.get("dims", "")).split(",") if n]
        if not names:  # written before the attribute: the grid in its usual order
            names = [n for n in ("x3", "x4", "x6") if n in h5["grid"]]
        grid = [(n, h5["grid"][n][()], str(h5["grid"][n].attrs["units"])) for n in names]
        data = {k: h5[_dataset(k)][()] for k in fields}
        overlay = None
        if "overlay" in h5:
            go = h5["overlay"]
            overlay = {k: go.attrs[k] for k in go.attrs}
            overlay["t"] = go["time"][()]
            overlay["coords"] = [go[n][()] for n in names if n in go]
            overlay["deficient"] = go["deficient"][()].astype(bool)
    return {"attrs": attrs, "grid": grid, "fields": data, "overlay": overlay}
