"""The gain table itself: :class:`LookupTable`, its grid axes, units, metadata and checksum.

A :class:`LookupTable` holds gains over a pitch x pitch-rate grid (degrees and
deg/s on the axes, SI gains: ``u = -K x`` with x in rad, rad/s; both motors get
the same voltage). The checksum (``sha256``) is over the float64 little-endian
C-order bytes of the gains *as stored* (after any rounding to float32), so every
file format with a checksum verifies it the same way.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from .. import __version__
from ..io.schema.implementation import check_axis
from ..io.schema.scenario import ScenarioError

FORMAT = "twrctl-lut"
VERSION = 1
#: SI units of each gain of the robot (u = -K x, x in rad, rad/s, x5 in rad s)
GAIN_UNITS = {"K1": "V/rad", "K2": "V/(rad/s)", "K3": "V/rad", "K4": "V/(rad/s)",
              "K5": "V/(rad s)", "P31": "rad^2", "P32": "rad^2/s", "P33": "rad^2",
              "P34": "rad^2/s"}

__all__ = ["FORMAT", "VERSION", "GAIN_UNITS", "LutError", "LookupTable",
           "check_axis", "grid_axis", "parse_axis", "table_sha256", "default_meta",
           "meta_out", "gain_units", "grid_dict", "check_finite"]


class LutError(ScenarioError):
    """A table (file) is unreadable, inconsistent or not for this scenario; ``str()`` names
    the file, the field and the problem."""


@dataclass
class LookupTable:
    x3_deg: np.ndarray  # (n3,) pitch grid [deg]
    x4_deg_s: np.ndarray  # (n4,) pitch-rate grid [deg/s]
    gains: np.ndarray  # (n3, n4, g), SI
    gain_names: list[str]  # ["K1".."K4"] (+ "K5") or ["P31".."P34"]
    K5: float | None = None  # the fixed K5 used with a K1..K4 table [V/(rad s)]
    meta: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.gains.shape)  # type: ignore[return-value]

    def axis(self, name: str) -> tuple[float, float, float]:
        """(lo, hi, step) of ``"x3"`` or ``"x4"``."""
        a = self.x3_deg if name == "x3" else self.x4_deg_s
        step = float(a[1] - a[0]) if len(a) > 1 else 0.0
        return float(a[0]), float(a[-1]), step

    def sha256(self) -> str:
        return table_sha256(self.gains)


def grid_axis(lo: float, hi: float, step: float) -> np.ndarray:
    """``lo, lo+step, .., hi`` (count from the rounded ratio; see :func:`check_axis`)."""
    n = int(round((hi - lo) / step)) + 1
    return np.round(lo + step * np.arange(n), 9)


def parse_axis(text: str, name: str = "axis") -> tuple[float, float, float]:
    """``"lo:hi:step"`` or ``"lo:hi:Nn"`` (:mod:`twrctl.io.schema.ranges`) -> (lo, hi, step),
    checked with :func:`check_axis`."""
    from ..io.schema.ranges import parse_range

    r = parse_range(text, name)
    lo, hi, step = r.lo, r.hi, round(r.step, 12)
    check_axis(lo, hi, step, name)
    return lo, hi, step


def table_sha256(gains: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(gains, dtype="<f8").tobytes()).hexdigest()


def default_meta(**kw) -> dict:
    meta = {"format": FORMAT, "version": VERSION, "system": None, "controller": None,
            "model": None, "switch_angle_deg": None, "scenario": None,
            "scenario_sha256": None, "period_s": None, "vmax": None, "lookup": "nearest",
            "twrctl_version": __version__, "units": {}}
    meta.update(kw)
    return meta


def meta_out(table: LookupTable) -> dict:
    """The metadata a file carries: every default key, the table's own, units filled in."""
    meta = default_meta()
    meta.update({k: v for k, v in table.meta.items()
                 if k not in ("format", "version") and not k.startswith("_")})
    units = dict(table.meta.get("units") or {})
    names = table.gain_names + (["K5"] if table.K5 is not None else [])
    meta["units"] = {n: units.get(n) or GAIN_UNITS.get(n, "") for n in names}
    return meta


def gain_units(table: LookupTable) -> dict[str, str]:
    """SI unit of each gain (and K5) of the table."""
    return meta_out(table)["units"]


def grid_dict(table: LookupTable) -> dict:
    """``{"x3_deg": {lo, hi, step}, "x4_deg_s": {...}}``: the grid in every twrctl file
    and JSON document."""
    out = {}
    for key, name in (("x3_deg", "x3"), ("x4_deg_s", "x4")):
        lo, hi, step = table.axis(name)
        out[key] = {"lo": lo, "hi": hi, "step": step}
    return out


def check_finite(table: LookupTable) -> None:
    bad = np.argwhere(~np.isfinite(table.gains))
    if len(bad):
        i, j, k = bad[0]
        raise LutError(f"{len(bad)} non-finite entries, the first {table.gain_names[k]} at "
                       f"pitch {table.x3_deg[i]:g} deg, rate {table.x4_deg_s[j]:g} deg/s: "
                       "refusing to write")
