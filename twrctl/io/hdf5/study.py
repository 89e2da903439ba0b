"""The HDF5 file of a study (``twrctl study``): one dataset per per-cell quantity.

Layout: per-cell datasets shaped like the study's axes (numbers with ``units`` and
``description``, text as UTF-8 strings), each axis's labels as a dimension scale
of every per-cell dataset (so ``xarray.open_dataset(f, engine="h5netcdf")
.value.sel(supply="12")`` works), ``/axes/<i>`` with the axis's name, field path,
units, labels and per-value settings (JSON), and the file attributes the caller
gives (the study file as written, its command, the base scenario ...). Plain data
in: :mod:`twrctl.analysis.study` builds it.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class CellData:
    """One per-cell dataset: ``values`` in the cells' order (row-major over the axes);
    numbers (NaN: none) or, with ``text=True``, strings."""

    values: list
    units: str | None = None
    description: str | None = None
    text: bool = False


@dataclass(frozen=True)
class StudyAxisData:
    """One axis of a study as the file records it."""

    name: str
    path: str  # "" for an axis of labelled cases
    units: str
    labels: list[str]
    settings: list[dict[str, Any]] = field(default_factory=list)  # per value: path -> value


def scale_names(axes: list[StudyAxisData], taken: set[str]) -> list[str]:
    """A dataset name per axis: its name ('/' -> '_'), prefixed when it would clash."""
    out = []
    for i, a in enumerate(axes):
        name = a.name.replace("/", "_") or f"axis_{i}"
        name = f"axis_{name}" if name in taken else name
        taken.add(name)
        out.append(name)
    return out


def write_study(path, shape: tuple[int, ...], cells: dict[str, CellData],
                axes: list[StudyAxisData], attrs: dict[str, Any]) -> Path:
    """Write a study's results atomically (see the module's layout)."""
    import h5py
    import numpy as np

    from .common import describe, h5_output, text_dataset

    path = Path(path)
    with h5_output(path) as f:
        for name, c in cells.items():
            if c.text:
                d = text_dataset(f, name, c.values, shape)
            else:
                d = f.create_dataset(name, data=np.array(c.values, dtype=float).reshape(shape))
            if c.units is not None:
                d.attrs["units"] = c.units
            if c.description is not None:
                d.attrs["description"] = c.description
        for i, (a, name) in enumerate(zip(axes, scale_names(axes, set(cells) | {"axes"}))):
            d = describe(text_dataset(f, name, a.labels), a.units or "1",
                         f"labels of axis {i} ({a.path or 'cases'})")
            d.make_scale(name)
            for k in cells:
                f[k].dims[i].attach_scale(d)
        g = f.create_group("axes")
        for i, a in enumerate(axes):
            ga = g.create_group(f"{i}")
            ga.attrs["name"] = a.name
            ga.attrs["path"] = a.path
            ga.attrs["units"] = a.units
            text_dataset(ga, "labels", a.labels)
            text_dataset(ga, "settings", [json.dumps(x) for x in a.settings])
        f.attrs.update(attrs)
    return path
