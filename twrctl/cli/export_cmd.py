"""``twrctl export``: a trace (or a gain table) as a MATLAB .mat file."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ..api.jsondoc import emit
from .app import UserError, app, console, guarded


@app.command("export")
@guarded
def export(
    source: Path = typer.Argument(..., help="A trace (.h5, from 'twrctl simulate'), a gain "
                                            "table (from 'twrctl lut'), or a map, region of "
                                            "attraction or study (.h5)."),
    output: Optional[Path] = typer.Option(None, "-o", "--output",
                                          help="The .mat file (default: SOURCE with .mat)."),
    as_json: bool = typer.Option(False, "--json", help="Print the JSON document (twrctl "
                                                       "schema export)."),
):
    """Write a trace, a table, a map or a study as a MATLAB .mat file (scipy.io, v5)."""
    from ..api.exports import export_mat

    if output is not None and output.suffix.lower() != ".mat":
        raise UserError(f"-o {output}: expected a .mat file")
    done = export_mat(source, output)
    if as_json:
        emit(done.command, done.document())
        return
    console.print(f"wrote {done.output}: {', '.join(done.variables)}", highlight=False)
