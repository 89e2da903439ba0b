"""HDF5 pieces every twrctl file writer shares (h5py objects in, nothing read back).

* :func:`describe`: a dataset's ``units`` and ``description`` attributes;
* :func:`attach`: dimension scales on a dataset's axes in order (``None`` skips one);
* :func:`text_dataset`: a dataset of UTF-8 strings (labels, per-cell text);
* :func:`scenario_attrs`: a resolved scenario as the attributes ``scenario`` (YAML) and
  ``scenario_json``.
"""
from __future__ import annotations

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
