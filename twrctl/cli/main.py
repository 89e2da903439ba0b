"""The command line's former single module, kept as an import path.

``twrctl.cli.main:app`` is the app (:mod:`twrctl.cli.app`, every command reachable)
and ``twrctl.cli.main:main`` the process entry, for console scripts made from an
older entry point; ``python -m twrctl.cli.main`` runs the command line.
"""
from __future__ import annotations

from .app import app, run_app  # noqa: F401 - re-exported
from .app import run as main

if __name__ == "__main__":  # pragma: no cover
    # the package's entry: signals first (twrctl.cli.entry), then the app
    from twrctl.cli.entry import main as _entry

    _entry()
