"""The HDF5 file of regions of attraction (``twrctl roa``).

Layout: the grid ``pitch_deg`` (columns) and ``rate_deg_s`` (rows) as dimension
scales, the caller's file attributes (the verdict codes, the command ...), and one
group ``maps/<k>`` per map: verdict codes and decision times per (rate, pitch),
the boundary per rate (``boundary/pitch_min_deg``, ``pitch_max_deg``) and the 0.5
contour polylines of the stabilised set (``boundary/contour/<c>``). Plain data in:
:mod:`twrctl.analysis.roa` builds it.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True)
class RoaMapData:
    """One map as the file records it."""

    name: str
    source: str
    verdict: np.ndarray  # (n_rate, n_pitch) codes
    time_s: np.ndarray  # (n_rate, n_pitch) when the verdict was decided
    pitch_min_deg: np.ndarray  # (n_rate,) NaN: no stabilised run around 0
    pitch_max_deg: np.ndarray
    contours: list[np.ndarray]  # (k, 2) polylines: pitch deg, rate deg/s
    stabilised_fraction: float
    scenario: dict = field(default_factory=dict)  # the resolved scenario


def write_roa(path, pitch_deg, rate_deg_s, maps: list[RoaMapData],
              attrs: dict[str, Any]) -> Path:
    """Write regions of attraction over one grid atomically (see the module's layout)."""
    import h5py

    from .common import attach, h5_output, scenario_attrs

    path = Path(path)
    with h5_output(path) as f:
        pitch = f.create_dataset("pitch_deg", data=pitch_deg)
        pitch.attrs.update(units="deg", description="initial body pitch x3(0), columns")
        rate = f.create_dataset("rate_deg_s", data=rate_deg_s)
        rate.attrs.update(units="deg/s", description="initial pitch rate x4(0), rows")
        pitch.make_scale("pitch_deg")  # xarray (h5netcdf): the maps' coordinates
        rate.make_scale("rate_deg_s")
        f.attrs.update(attrs)
        for k, m in enumerate(maps):
            g = f.create_group(f"maps/{k}")
            g["pitch_deg"], g["rate_deg_s"] = pitch, rate  # hard links, no copies
            g.attrs.update(name=m.name, source=m.source, **scenario_attrs(m.scenario),
                           stabilised_fraction=float(m.stabilised_fraction))
            d = g.create_dataset("verdict", data=m.verdict, compression="gzip")
            d.attrs.update(units="1", description="verdict code per (rate, pitch); codes "
                                                  "in the file attribute 'codes'")
            attach(d, rate, pitch)
            d = g.create_dataset("verdict_time", data=m.time_s, compression="gzip")
            d.attrs.update(units="s", description="when the verdict was decided")
            attach(d, rate, pitch)
            g["boundary/rate_deg_s"] = rate
            for name, v in (("pitch_min_deg", m.pitch_min_deg),
                            ("pitch_max_deg", m.pitch_max_deg)):
                d = g.create_dataset(f"boundary/{name}", data=v)
                d.attrs.update(units="deg", description="per rate: the edge of the "
                               "stabilised run of pitches around 0 (NaN: none)")
                attach(d, rate)
            for c, line in enumerate(m.contours):
                d = g.create_dataset(f"boundary/contour/{c}", data=line)
                d.attrs.update(units="deg, deg/s", description="0.5 contour of the "
                               "stabilised set: columns pitch, rate")
    return path
