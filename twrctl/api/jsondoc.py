"""Writing ``--json`` documents (light: no models imported; the models that define
them are in :mod:`twrctl.api.contract`)."""
from __future__ import annotations

import json
import math

SCHEMA_VERSION = 1


def short(x: float) -> float:
    """``x`` as the shortest decimal within 4 units in the last place: a number on a
    decimal grid reached by arithmetic (``571 * 1e-3`` = 0.5710000000000001, a verdict's
    time, a sweep's angle) prints as the grid's value (0.571); any other number, one
    that differs from every short decimal by more than that, is printed exactly."""
    r = float(f"{x:.12g}")
    return r if abs(r - x) <= 4 * math.ulp(x) else x


def finite(obj):
    """NaN and infinities -> None (JSON has no NaN), recursively; floats :func:`short`."""
    if isinstance(obj, float):
        return short(obj) if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    if hasattr(obj, "item") and hasattr(obj, "dtype"):  # numpy scalar
        return finite(obj.item())
    return obj


def document(command: str, data: dict) -> dict:
    """``data`` as a contract document: schema_version and command first, finite numbers."""
    return finite({"schema_version": SCHEMA_VERSION, "command": command, **data})


def dumps(command: str, data: dict, **kw) -> str:
    return json.dumps(document(command, data), allow_nan=False, **kw)


def emit(command: str, data: dict) -> None:
    """Print the document on stdout (one line)."""
    print(dumps(command, data))
