"""HDF5 pieces every twrctl file writer shares (h5py objects in, nothing read back).

* :func:`describe`: a dataset's ``units`` and ``description`` attributes;
* :func:`attach`: dimension scales on a dataset's axes in order (``None`` skips one);
* :func:`text_dataset`: a dataset of UTF-8 strings (labels, per-cell text);
* :func:`compressed_dataset`: a numeric dataset, chunked along its first axis, shuffled
  and deflated (HDF5's standard filters: h5py, MATLAB, netCDF readers decode it), its
  chunks compressed on every core;
* :func:`scenario_attrs`: a resolved scenario as the attributes ``scenario`` (YAML) and
  ``scenario_json``.
"""
from __future__ import annotations

import json
import os

#: rows of a chunk of :func:`compressed_dataset` (a trace's 100,001 samples: 7 chunks)
CHUNK_ROWS = 16384
#: deflate level: 4 costs about 20 % more time than 1 for about 5 % smaller traces
DEFLATE_LEVEL = 4


def describe(ds, units: str, description: str):
    """Set ``ds``'s ``units`` and ``description``; ``ds`` back."""
    ds.attrs["units"] = units
    ds.attrs["description"] = description
    return ds


def attach(ds, *scales) -> None:
    """Attach ``scales[i]`` as the scale of ``ds``'s axis ``i`` (``None``: no scale)."""
    for axis, scale in enumerate(scales):
        if scale is not None:
            ds.dims[axis].attach_scale(scale)


def text_dataset(group, name: str, values, shape: tuple[int, ...] | None = None):
    """A dataset ``group/name`` of variable-length UTF-8 strings (``values`` reshaped to
    ``shape`` when given)."""
    import h5py
    import numpy as np

    data = np.array(list(values), dtype=object)
    return group.create_dataset(name, data=data if shape is None else data.reshape(shape),
                                dtype=h5py.string_dtype())


def scenario_attrs(scenario: dict) -> dict[str, str]:
    """The attributes of a resolved scenario: ``scenario`` (YAML, in the scenario's
    order) and ``scenario_json`` (for MATLAB's jsondecode)."""
    import yaml

    return {"scenario": yaml.safe_dump(scenario, sort_keys=False),
            "scenario_json": json.dumps(scenario, default=str)}


def _shuffled_chunk(data, r0: int, rows: int) -> bytes:
    """Rows ``r0 .. r0 + rows`` of ``data`` as HDF5's shuffle filter stores them (byte k
    of every element, for k = 0 .. itemsize-1), padded to a whole chunk with zeros (HDF5
    stores an edge chunk whole; zero is the fill value)."""
    import numpy as np

    part = np.ascontiguousarray(data[r0:r0 + rows])
    if len(part) < rows:
        pad = np.zeros((rows - len(part),) + data.shape[1:], dtype=data.dtype)
        part = np.concatenate([part, pad])
    return part.view(np.uint8).reshape(-1, data.dtype.itemsize).T.tobytes()


def compressed_dataset(group, name: str, data, *, rows: int = CHUNK_ROWS,
                       level: int = DEFLATE_LEVEL):
    """A numeric dataset ``group/name`` holding ``data``: chunks of ``rows`` rows (the
    trailing axes whole), HDF5's shuffle and deflate filters. The chunks are shuffled and
    deflated here, on up to every core (zlib releases the GIL), and written as they are
    stored (``write_direct_chunk``); the filters are recorded in the dataset, so every
    HDF5 reader decodes it as if h5py had compressed it (a 10 s trace on 2 cores: 1.6x
    faster than h5py's filter pipeline, ``python benchmarks/bench_trace_write.py``). An
    empty array is stored contiguous, without filters."""
    import numpy as np

    data = np.asarray(data)
    if not data.size or data.dtype.kind not in "biuf" or data.ndim < 1:
        return group.create_dataset(name, data=data)
    rows = max(1, min(int(rows), len(data)))
    ds = group.create_dataset(name, shape=data.shape, dtype=data.dtype,
                              chunks=(rows,) + data.shape[1:], compression="gzip",
                              compression_opts=level, shuffle=True)
    starts = range(0, len(data), rows)
    tail = (0,) * (data.ndim - 1)

    def deflate(r0: int) -> bytes:
        import zlib
        return zlib.compress(_shuffled_chunk(data, r0, rows), level)

    workers = min(len(starts), _cores())
    if workers > 1:
        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(workers) as pool:
            chunks = list(pool.map(deflate, starts))
    else:
        chunks = [deflate(r0) for r0 in starts]
    for r0, chunk in zip(starts, chunks):
        ds.id.write_direct_chunk((r0,) + tail, chunk)
    return ds


def _cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)
