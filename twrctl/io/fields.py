"""Annotated field types shared by the scenario schemas (range checks with clear messages)."""
from __future__ import annotations

import math
from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict


class StrictModel(BaseModel):
    """Base of every schema section: unknown fields refused, defaults validated, and no
    infinite or NaN number wherever a float is meant (YAML's ``.inf`` and ``.nan``)."""

    model_config = ConfigDict(extra="forbid", validate_default=True, allow_inf_nan=False)


def _positive(v: float) -> float:
    if not (v > 0 and math.isfinite(v)):
        raise ValueError("must be > 0")
    return v


def _at_least_one(v: int) -> int:
    if v < 1:
        raise ValueError("must be >= 1")
    return v


def non_negative(note: str = ""):
    """A validator for finite values >= 0; ``note`` is appended to the message."""
    def check(v: float) -> float:
        if not (v >= 0 and math.isfinite(v)):
            raise ValueError("must be >= 0" + (f" {note}" if note else ""))
        return v
    return AfterValidator(check)


Positive = Annotated[float, AfterValidator(_positive)]
Count = Annotated[int, AfterValidator(_at_least_one)]
POSITIVE = AfterValidator(_positive)
