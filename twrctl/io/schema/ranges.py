"""One range syntax for every grid on the command line and in study files.

``LO:HI:STEP``  from LO to HI inclusive in steps of STEP (STEP must divide HI - LO),
                e.g. ``-20:20:1`` (41 values);
``LO:HI:Nn``    N evenly spaced values from LO to HI inclusive (a count: the
                number ends in ``n``), e.g. ``-90:90:401n``.

A bare third number is always a step; a count always carries its ``n``. The
error for a step that does not divide the range names the count form (a bare
count was the older syntax of the map, roa and study grids).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

SYNTAX = "LO:HI:STEP (a step) or LO:HI:Nn (N values, e.g. -90:90:401n)"
_RANGE = re.compile(r"^\s*([^:]+):([^:]+):([^:]+?)([nN]?)\s*$")


@dataclass(frozen=True)
class Range:
    """``n`` values from ``lo`` to ``hi`` inclusive (``step`` = 0 for a single value)."""

    lo: float
    hi: float
    n: int

    @property
    def step(self) -> float:
        return (self.hi - self.lo) / (self.n - 1) if self.n > 1 else 0.0

    def values(self) -> list[float]:
        if self.n == 1:
            return [self.lo]
        return [round(self.lo + (self.hi - self.lo) * k / (self.n - 1), 12)
                for k in range(self.n)]

    def as_dict(self) -> dict:
        """The grid format of every twrctl file and JSON output: ``{lo, hi, step}``."""
        return {"lo": self.lo, "hi": self.hi, "step": self.step}

    def text(self) -> str:
        return f"{self.lo:g}:{self.hi:g}:{self.n}n"


def parse_range(text: str, what: str = "range", units: str = "") -> Range:
    """``"lo:hi:step"`` or ``"lo:hi:Nn"`` -> :class:`Range`; ValueError naming ``what``."""
    u = f" {units}" if units else ""
    mt = _RANGE.match(str(text))
    if not mt:
        raise ValueError(f"{what}: expected {SYNTAX}, got {text!r}")
    try:
        lo, hi, third = float(mt.group(1)), float(mt.group(2)), float(mt.group(3))
    except ValueError:
        raise ValueError(f"{what}: expected numbers in {SYNTAX}, got {text!r}") from None
    if not all(math.isfinite(v) for v in (lo, hi, third)):
        raise ValueError(f"{what}: lo, hi and the step or count must be finite, got {text!r}")
    if hi < lo:
        raise ValueError(f"{what}: inverted range, lo ({lo:g}{u}) is above hi ({hi:g}{u})")
    if mt.group(4):  # a count
        if third != int(third) or third < 1:
            raise ValueError(f"{what}: the count N in LO:HI:Nn must be a whole number >= 1, "
                             f"got {mt.group(3)!r}")
        n = int(third)
        if n == 1 and hi != lo:
            raise ValueError(f"{what}: one value needs lo == hi, got {text!r}")
        if n > 1 and hi == lo:
            raise ValueError(f"{what}: empty range {lo:g}:{hi:g} for {n} values")
        return Range(lo, hi, n)
    step = third
    if not step > 0:
        raise ValueError(f"{what}: the step must be > 0, got {step:g} (for a count write "
                         f"{lo:g}:{hi:g}:Nn)")
    if hi == lo:
        return Range(lo, hi, 1)
    k = (hi - lo) / step
    if abs(k - round(k)) > 1e-9 * max(1.0, abs(k)) or round(k) < 1:
        hint = (f"; for {int(step)} values write {lo:g}:{hi:g}:{int(step)}n"
                if step == int(step) else "")
        raise ValueError(f"{what}: the step {step:g}{u} does not divide the range "
                         f"{lo:g}..{hi:g}{u} ({k:.6g} steps){hint}")
    return Range(lo, hi, int(round(k)) + 1)
