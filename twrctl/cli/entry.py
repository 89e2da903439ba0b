"""The ``twrctl`` console entry point: signals first, then the (heavy) imports.

Importing the command line loads NumPy, SciPy, pydantic and numba (about a
second). A Ctrl-C or SIGTERM in that second must not print an import traceback:
:func:`twrctl.io.guard.interrupts.install` is in place before any of it is imported,
and until a command starts a signal ends the process at once with 130 / 143.
"""
from __future__ import annotations


def main() -> None:
    from . import streams

    streams.make_safe()  # closed descriptors on /dev/null before anything opens a file
    from ..io.guard import interrupts

    interrupts.install("exit")
    from .app import run

    run()


if __name__ == "__main__":  # pragma: no cover
    main()
