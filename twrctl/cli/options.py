"""The command line's shared vocabulary: option types, choices, progress bars.

Every command follows the same rules:

- ``-o/--output`` is the command's main product (a trace, a map, a table, ...);
- ``--figure PATH`` is its picture, in the format the suffix names (.png, .pdf,
  .svg); the older names (``--png``, ``--plot``) still work, hidden, with a
  deprecation warning;
- grids are ``LO:HI:STEP`` (a step) or ``LO:HI:Nn`` (N values), see
  :mod:`twrctl.io.schema.ranges`;
- choices are enums (shown as ``[a|b|c]`` in ``--help``, anything else refused
  before any work);
- progress bars show the elapsed and the remaining time; ``twrctl --quiet``
  silences them and every note on stderr (errors still print).
"""
from __future__ import annotations

import enum
from pathlib import Path

import typer

from ..tables.catalog import FORMATS
from .app import UserError, err_console, state, warn

RANGE_METAVAR = "LO:HI:STEP|LO:HI:Nn"


def choices(name: str, *values: str) -> type[enum.Enum]:
    """A str enum of ``values`` (typer shows it as ``<a|b|c>`` and refuses the rest)."""
    return enum.Enum(name, {v.replace("-", "_"): v for v in values}, type=str)


Executor = choices("Executor", "local", "dask")
LutFormat = choices("LutFormat", *FORMATS)
LutWhat = choices("LutWhat", "gains", "ekf-row")
Dtype = choices("Dtype", "float64", "float32")


def GridOpt(flag: str, help: str, default=None):
    """A grid option: LO:HI:STEP or LO:HI:Nn (``...`` as ``default``: required)."""
    return typer.Option(default, flag, metavar=RANGE_METAVAR, help=help)


def FigureOpt(default_help: str):
    return typer.Option(None, "--figure", metavar="PATH",
                        help=f"Picture: .png, .pdf or .svg by its suffix ({default_help}).")


def HiddenAlias(name: str):
    """A deprecated option name kept working (hidden from --help)."""
    return typer.Option(None, name, hidden=True)


def alias(new_value, old_value, old: str, new: str):
    """The value of ``new``, or of its deprecated alias ``old`` (with a warning)."""
    if old_value is None or old_value is False:
        return new_value
    if new_value not in (None, False):
        raise UserError(f"{old} is the old name of {new}: give one of them")
    warn(f"{old} is deprecated, use {new}")
    return old_value


def check_figure(path: Path | None, option: str = "--figure") -> Path | None:
    """Refuse a picture path whose suffix names no format, before any work."""
    if path is not None:  # matplotlib only when there is a picture to check
        from ..report.figures import FigureFormatError, figure_format

        try:
            figure_format(path)
        except FigureFormatError as exc:
            raise UserError(f"{option}: {exc}") from None
    return path


def quiet(*also: bool) -> bool:
    """No progress bars: ``--quiet``, a machine-readable run, or stderr not a terminal."""
    import sys

    return state["quiet"] or any(also) or not sys.stderr.isatty()


class _Silent:
    """A progress bar that shows nothing (``--quiet``, ``--json``, stderr not a terminal),
    without loading rich's progress machinery."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        return None

    def add_task(self, *args, **kwargs) -> int:
        return 0

    def update(self, *args, **kwargs) -> None:
        return None


def progress(label: str, disable: bool, counter: str = "{task.completed}/{task.total}"):
    """A transient stderr progress bar with the elapsed and the remaining time."""
    if disable:
        return _Silent()
    from rich.progress import (BarColumn, Progress, TextColumn, TimeElapsedColumn,
                               TimeRemainingColumn)

    return Progress(TextColumn(f"[bold]{label}"), BarColumn(), TextColumn(counter),
                    TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(),
                    console=err_console.rich, transient=True)


def check_ssh_options(host: str, user: str, port: int, identity=None) -> None:
    """The connection options of ``deploy``, before anything connects: a TCP port, a host
    name and a login that can be names (never empty, never spaces, never an option to
    ssh), identity files that are readable files."""
    if not 1 <= port <= 65535:
        raise UserError(f"--port {port}: expected a TCP port from 1 to 65535 (SSH: 22)")
    for option, value, bad in (("--host", host, " \t\r\n/@"), ("--user", user, " \t\r\n:@/")):
        if not value or value.startswith("-") or any(c in bad or ord(c) < 32 for c in value):
            raise UserError(f"{option} {value!r}: expected a {option[2:]} name (not empty, no "
                            "spaces, not starting with '-')")
    from ..io.guard.targets import check_input

    for key in identity or []:
        check_input(Path(key).expanduser(), "private key file (--identity)")
