"""``twrctl schema``: the JSON Schema of a command's ``--json`` document."""
from __future__ import annotations

import json
from typing import Optional

import typer

from .app import UserError, app, guarded


@app.command("schema")
@guarded
def schema(
    command: Optional[str] = typer.Argument(None, help="A command with --json, e.g. "
                                                       "simulate, lut, 'deploy ev3' "
                                                       "(default: all)."),
    markdown: bool = typer.Option(False, "--markdown",
                                  help="The table of keys with units (as in the docs: "
                                       "Working with other tools) instead."),
):
    """Print the JSON Schema of a command's --json output (the versioned contract)."""
    from ..api.contract import MODELS, json_schema, markdown_table

    if markdown:
        print(markdown_table(), end="")
        return
    if command is not None and command not in MODELS:
        raise UserError(f"schema: unknown command {command!r} (known: {', '.join(MODELS)})")
    names = [command] if command else list(MODELS)
    doc = {n: json_schema(n) for n in names}
    print(json.dumps(doc[command] if command else doc, indent=2))
