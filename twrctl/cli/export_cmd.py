"""``twrctl export``: a trace (or a gain table) as a MATLAB .mat file."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .jsondoc import emit
from .app import UserError, app, console, guarded


def _variables(path: Path) -> dict:
    from ..io.matlab import hdf5_variables, table_variables, trace_variables

    if path.suffix.lower() in (".h5", ".hdf5"):
        from ..io.h5kind import h5_kind

        kind = h5_kind(path)
        is_trace = kind == "trace"
        if kind == "table":  # `lut -f h5`: the table's variables, as from any table file
            from ..tables.formats import read

            return table_variables(read(path))
        try:
            return trace_variables(path) if is_trace else hdf5_variables(path)
        except (OSError, KeyError) as exc:
            raise UserError(f"{path}: cannot read this HDF5 file ({exc})") from None
    from ..tables.formats import read

    return table_variables(read(path))  # LutError is a user error: one line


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
    from ..io.matlab import save_mat

    out = output or source.with_suffix(".mat")
    if out.suffix.lower() != ".mat":
        raise UserError(f"-o {out}: expected a .mat file")
    if not source.exists():
        raise UserError(f"{source}: file not found")
    from ..io.targets import check_output

    check_output(out, inputs=[source])
    variables = _variables(source)
    save_mat(out, variables)
    data = {"input": str(source), "output": str(out), "format": "mat",
            "variables": list(variables)}
    if as_json:
        emit("export", data)
        return
    console.print(f"wrote {out}: {', '.join(variables)}", highlight=False)
