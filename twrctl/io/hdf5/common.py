"""HDF5 pieces every twrctl file writer shares (h5py objects in, nothing read back).

* :func:`describe`: a dataset's ``units`` and ``description`` attributes;
* :func:`attach`: dimension scales on a dataset's axes in order (``None`` skips one);
* :func:`text_dataset`: a dataset of UTF-8 strings (labels, per-cell text);
* :func:`scenario_attrs`: a resolved scenario as the attributes ``scenario`` (YAML) and
  ``scenario_json``;
* :func:`h5_output`: an HDF5 file built in memory, then written atomically.
"""
from __future__ import annotations

import contextlib
import json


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


@contextlib.contextmanager
def h5_output(path, suffix: str = ".h5.tmp"):
    """An ``h5py.File`` built in memory (HDF5's core driver, no backing store); when the
    block ends its bytes replace ``path`` atomically (:func:`twrctl.io.guard.atomic.atomic_path`).

    HDF5's C library never writes to disk here: a full disk or a file-size limit
    (``ulimit -f``) is one ``OSError`` from Python's own write of the bytes (no HDF5
    error stack from half-flushed objects, no crash in the library), and the
    temporary file is removed."""
    import h5py

    from ..guard.atomic import atomic_path

    with atomic_path(path, suffix=suffix) as tmp:
        h5 = h5py.File(f"{tmp}.in-memory", "w", driver="core", backing_store=False)
        try:
            yield h5
            h5.flush()
            image = h5.id.get_file_image()
        finally:
            h5.close()
        with open(tmp, "wb") as fh:
            fh.write(image)
