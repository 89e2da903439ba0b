"""Writing ``--json`` documents (light: no models imported; the models that define
them are in :mod:`twrctl.cli.contract`)."""
from __future__ import annotations

import json
import math

SCHEMA_VERSION = 1


def finite(obj):
    """NaN and infinities -> None (JSON has no NaN), recursively."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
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
