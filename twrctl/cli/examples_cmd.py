"""``twrctl examples``: the packaged scenarios and studies; ``examples copy DIR``.

Every command takes ``example:NAME`` where it takes a scenario or study file
(``twrctl sweep-angle example:thesis/twr-ev3-freezing-A``): see
:mod:`twrctl.io.schema.examples`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .app import UserError, app, guarded, line, note


@app.command("examples")
@guarded
def examples(
    action: Optional[str] = typer.Argument(None, metavar="copy",
                                           help="copy: copy scenarios/ and studies/ into "
                                                "DIR (without: list them)."),
    folder: Optional[Path] = typer.Argument(None, metavar="DIR", show_default=False,
                                            help="The folder to copy into (made if "
                                                 "missing; no file in it is replaced)."),
):
    """List the packaged scenarios and studies (one line each: name, kind, title), or
    copy them into a folder. Any command takes example:NAME for such a file."""
    from ..io.schema.examples import PREFIX, catalogue, copy_to, root

    if action is None:
        if folder is not None:  # pragma: no cover - click fills action first
            raise UserError("examples: give `copy DIR` to copy")
        shown = catalogue()
        width = max((len(e.name) for e in shown), default=0) + len(PREFIX)
        for e in shown:
            if e.kind != "base":
                line(f"{PREFIX + e.name:<{width}}  {e.kind:<8}  {e.title}")
        note(f"{len(shown)} files in {root()}; `twrctl examples copy DIR` copies them")
        return
    if action != "copy":
        raise UserError(f"examples: unknown action {action!r} (expected: copy DIR)")
    if folder is None:
        raise UserError("examples copy: missing the folder to copy into (twrctl examples "
                        "copy DIR)")
    written = copy_to(folder)
    line(f"copied {len(written)} files into {folder}/scenarios and {folder}/studies")
