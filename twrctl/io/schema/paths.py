"""Paths named inside a file: one rule for every path a scenario (or study) names.

A relative path in a scenario -- ``implementation.table``, ``implementation.timing``
-- is relative to the folder of the scenario file, as a study's ``base`` is
relative to the study file; a scenario without a file (built in Python) resolves
it against the working directory. ``--set`` values are fields of the scenario and
follow the same rule. ``~`` is expanded.
"""
from __future__ import annotations

from pathlib import Path


def beside(spec: str | Path, source: str | Path | None) -> Path:
    """The path ``spec`` names in the file ``source`` (see the module doc)."""
    p = Path(spec).expanduser()
    if p.is_absolute() or source is None:
        return p
    return Path(source).parent / p
