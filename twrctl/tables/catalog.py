"""The gain-table formats by name: the one list (``lut -f``, the JSON contract, the docs).

Light to import (no numpy), so the command line builds its choices and its help from
it; :mod:`twrctl.tables.formats` gives each format its writer, reader and recogniser.
README's and docs/guide/tables.md's tables of formats are checked against it
(tests/test_one_home.py).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FormatInfo:
    """A table format as a user chooses it."""

    name: str  # the ``lut -f`` choice
    suffixes: tuple[str, ...]  # file suffixes, the first the one written
    about: str  # what it is, in a few words (``lut --help``, the docs' table)
    on_brick: bool  # a file the robot's program could read: ``lut`` reports its size

    @property
    def suffix(self) -> str:
        return self.suffixes[0]


#: every format, in the command line's order
CATALOG = (
    FormatInfo("csv", ("csv",), "the thesis's 165 x 54 layout", True),
    FormatInfo("tidy", ("tidy.csv",), "one row per cell", True),
    FormatInfo("json", ("json",), "what the robot reads", True),
    FormatInfo("bin", ("bin",), "binary, with a header", True),
    FormatInfo("c", ("h",), "C89 header", True),
    FormatInfo("mat", ("mat",), "MATLAB", False),
    FormatInfo("h5", ("h5",), "HDF5, one dataset per gain", False),
)
FORMATS = tuple(f.name for f in CATALOG)
#: what ``lut`` writes when neither ``-f`` nor ``-o`` names a format
DEFAULT_FORMAT = "json"


def info(name: str) -> FormatInfo:
    """The format called ``name`` (KeyError naming the known ones)."""
    for f in CATALOG:
        if f.name == name:
            return f
    raise KeyError(f"unknown table format {name!r} (known: {', '.join(FORMATS)})")


def help_text() -> str:
    """``lut --format``'s help: every format and what it is, and the default."""
    return ("; ".join(f"{f.name}: {f.about}" for f in CATALOG)
            + f". Default: from -o, else {DEFAULT_FORMAT}.")
