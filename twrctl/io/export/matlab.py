"""MATLAB ``.mat`` files (scipy.io.savemat, format 5): traces, gain tables, designs.

Nested dicts become MATLAB structs, lists of strings cell arrays, and every
struct carries a ``units`` struct (or string) next to its numbers, so
``s = load('run.mat')`` gives ``s.time``, ``s.states.pitch``, ``s.units.states.pitch``,
``s.inputs.applied`` (N x m) with ``s.inputs.input`` its column labels, ...
Files are written atomically.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..guard.atomic import atomic_path


def _clean(obj):
    """Values savemat can store: None -> empty, lists of str -> cell arrays."""
    if obj is None:
        return np.zeros((0, 0))
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)) and obj and all(isinstance(v, str) for v in obj):
        return np.array(list(obj), dtype=object)
    if isinstance(obj, (list, tuple)):
        try:
            return np.asarray(obj, dtype=float)
        except (TypeError, ValueError):
            return np.array([_clean(v) for v in obj], dtype=object)
    return obj


def mat_bytes(variables: dict) -> bytes:
    """``variables`` (name -> value) as the bytes of a MATLAB v5 file."""
    import io

    import scipy.io

    buf = io.BytesIO()
    scipy.io.savemat(buf, _clean(variables), do_compression=True, long_field_names=True,
                     oned_as="column")
    return buf.getvalue()


def save_mat(path: str | Path, variables: dict) -> Path:
    """Write ``variables`` (name -> value) as a MATLAB v5 file, atomically."""
    path = Path(path)
    data = mat_bytes(variables)
    with atomic_path(path, suffix=".mat.tmp") as tmp:
        tmp.write_bytes(data)
    return path


def trace_variables(path: str | Path) -> dict:
    """A twrctl HDF5 trace as MATLAB variables (every signal with its units)."""
    import h5py

    from ..hdf5.read import open_h5

    out: dict = {}
    units: dict = {}
    with open_h5(path) as h5:
        out["time"] = h5["time"][()]
        units["time"] = str(h5["time"].attrs.get("units", "s"))
        for gname in ("states", "measured", "estimated", "inputs", "gains", "iterations"):
            if gname not in h5:
                continue
            g, gu = {}, {}
            for name, ds in h5[gname].items():
                if name == "time":
                    continue
                data = ds[()]
                if data.dtype.kind in "OS":
                    data = [v.decode() if isinstance(v, bytes) else str(v) for v in data]
                g[name] = data
                gu[name] = str(ds.attrs.get("units", ""))
            out[gname] = g
            units[gname] = gu
        attrs = {k: h5.attrs[k] for k in h5.attrs}
    out["units"] = units
    for key in ("system", "verdict", "verdict_reason", "twrctl_version", "created"):
        if key in attrs:
            out[key] = str(attrs[key])
    if "verdict_time" in attrs:
        out["verdict_time_s"] = float(attrs["verdict_time"])
    for key in ("metrics", "solver_stats"):
        if key in attrs:
            out[key] = {k: (np.nan if v is None else v)
                        for k, v in json.loads(attrs[key]).items()}
    if "scenario_json" in attrs:
        out["scenario_json"] = str(attrs["scenario_json"])
    elif "scenario" in attrs:  # a trace written before scenario_json existed
        import yaml

        out["scenario_json"] = json.dumps(yaml.safe_load(attrs["scenario"]), default=str)
    return out


def _field(name: str, taken: set) -> str:
    """A MATLAB field name for an HDF5 name (letters, digits, _; a letter first)."""
    import re

    f = re.sub(r"[^A-Za-z0-9_]", "_", name)
    f = f if f[:1].isalpha() else f"x{f}"
    while f in taken:
        f += "_"
    taken.add(f)
    return f[:63]


def _attr(v):
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.ndarray) and v.dtype.kind in "OS":
        return [x.decode() if isinstance(x, bytes) else str(x) for x in v]
    return v


def hdf5_variables(path: str | Path) -> dict:
    """Any twrctl HDF5 file (a map, a region of attraction, a study) as nested structs:
    groups become structs, datasets arrays, and each struct's ``units`` and ``attrs``
    hold the datasets' units and the group's attributes."""
    import h5py

    def walk(group) -> dict:
        out, units, taken = {}, {}, {"units", "attrs"}
        for name, obj in group.items():
            key = _field(name, taken)
            if isinstance(obj, h5py.Group):
                out[key] = walk(obj)
                continue
            data = obj[()]
            if getattr(data, "dtype", None) is not None and data.dtype.kind in "OS":
                data = [_attr(v) if isinstance(v, bytes) else str(v) for v in np.ravel(data)]
            out[key] = data
            units[key] = str(_attr(obj.attrs.get("units", "")))
        if units:
            out["units"] = units
        attrs = {_field(k, set()): _attr(v) for k, v in group.attrs.items()}
        if attrs:
            out["attrs"] = attrs
        return out

    from ..hdf5.read import open_h5

    with open_h5(path) as h5:
        return walk(h5)


def table_variables(table) -> dict:
    """A :class:`~twrctl.tables.table.LookupTable` as MATLAB variables: ``K`` (n3 x n4 x g, in
    the gains' SI units), the grids and their units."""
    meta = {k: v for k, v in table.meta.items() if not k.startswith("_")}
    out = {"x3_deg": np.asarray(table.x3_deg, float),
           "x4_deg_s": np.asarray(table.x4_deg_s, float),
           "gains": np.asarray(table.gains, float), "gain_names": list(table.gain_names),
           "units": {"x3_deg": "deg", "x4_deg_s": "deg/s",
                     **{n: str((meta.get("units") or {}).get(n, "")) for n in
                        table.gain_names}},
           "sha256": table.sha256(), "meta_json": json.dumps(meta, default=str)}
    if table.K5 is not None:
        out["K5"] = float(table.K5)
        out["units"]["K5"] = "V/(rad s)"
    return out
