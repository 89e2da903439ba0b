"""A gain table as HDF5 (h5py): one dataset per gain, the grid as dimension scales.

Layout::

    /x3_deg      (n3,)      deg     pitch grid, a dimension scale
    /x4_deg_s    (n4,)      deg/s   pitch-rate grid, a dimension scale
    /K1 .. /Kg   (n3, n4)   SI      one gain per dataset (``units``, ``description``),
                                    float64 or float32 as stored; or /P31 .. /P34
    attrs: format (twrctl-lut), version, gain_names (JSON list), K5 (when fixed),
           sha256 (of the gains as stored), meta_json (every other field), twrctl_version

So ``xarray.open_dataset(f, engine="h5netcdf")`` gives K1..K4 over ``x3_deg`` x
``x4_deg_s`` with their units, and MATLAB's ``h5read(f, '/K3')`` reads one gain. This
module knows HDF5, not tables: :func:`h5_bytes` takes the table's parts, :func:`h5_parts`
gives them back (:mod:`twrctl.tables.formats` makes the table).
"""
from __future__ import annotations

import io
import json

import numpy as np

MAGIC = b"\x89HDF\r\n\x1a\n"


def h5_bytes(x3_deg: np.ndarray, x4_deg_s: np.ndarray, gains: np.ndarray, names: list[str],
             units: dict[str, str], attrs: dict, dtype: str = "float64") -> bytes:
    """The HDF5 file of a table: grids, one dataset per gain, ``attrs`` at the root
    (dict and list values as JSON)."""
    import h5py

    from .common import attach

    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        scales = []
        for key, grid, unit, what in (("x3_deg", x3_deg, "deg", "pitch"),
                                      ("x4_deg_s", x4_deg_s, "deg/s", "pitch rate")):
            ds = f.create_dataset(key, data=np.asarray(grid, float))
            ds.attrs["units"] = unit
            ds.attrs["description"] = f"{what} grid of the table"
            ds.make_scale(key)
            scales.append(ds)
        for k, name in enumerate(names):
            ds = f.create_dataset(name, data=np.asarray(gains[:, :, k], dtype=dtype))
            ds.attrs["units"] = units.get(name, "")
            ds.attrs["description"] = f"{name} of u = -K x at each (pitch, rate) cell"
            attach(ds, *scales)
        for key, value in attrs.items():
            if value is not None:
                f.attrs[key] = json.dumps(value) if isinstance(value, (dict, list)) else value
    return buf.getvalue()


def h5_parts(data: bytes) -> dict:
    """The parts :func:`h5_bytes` wrote: ``x3_deg``, ``x4_deg_s``, ``gains`` (n3, n4, g),
    ``names``, ``attrs`` (strings as written). OSError / KeyError / ValueError when it is
    not such a file."""
    from .read import open_h5

    with open_h5(io.BytesIO(data), "the table's HDF5") as f:
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
        names = json.loads(attrs["gain_names"])
        if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
            raise ValueError("gain_names is not a list of names")
        gains = np.stack([np.asarray(f[n][()], dtype=float) for n in names], axis=-1)
        return {"x3_deg": np.asarray(f["x3_deg"][()], float),
                "x4_deg_s": np.asarray(f["x4_deg_s"][()], float), "gains": gains,
                "names": names, "attrs": attrs}
