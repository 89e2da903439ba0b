"""``twrctl lut``: tabulate a scenario's gains for the robot (thesis appendix A.6.14-15)."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from ..api.jsondoc import emit
from ..tables.catalog import DEFAULT_FORMAT, help_text as format_help
from .app import ForceOpt, SetOpt, UserError, app, console, guarded
from .out import escape
from .options import Dtype, GridOpt, LutFormat, LutWhat


def axis_option(text: str | None, name: str, default=None):
    """``--x3``/``--x4`` text -> (lo, hi, step), or ``default`` when not given."""
    from ..tables.table import parse_axis

    if text is None:
        return default
    try:
        return parse_axis(text, f"--{name}")
    except ValueError as exc:
        raise UserError(str(exc)) from None


@app.command("lut")
@guarded
def lut(
    scenario: Path = typer.Argument(..., help="Scenario YAML file."),
    x3: Optional[str] = GridOpt("--x3", "Pitch grid in deg (default: implementation.grid, "
                                        "else -20:20:1)."),
    x4: Optional[str] = GridOpt("--x4", "Pitch-rate grid in deg/s (default: "
                                        "implementation.grid, else -130:130:5)."),
    fmt: Optional[LutFormat] = typer.Option(None, "--format", "-f",
                                            help=format_help()),
    output: Optional[Path] = typer.Option(None, "-o", "--output",
                                          help="Table file (default results/<scenario>.lut."
                                               "<ext>)."),
    what: LutWhat = typer.Option(LutWhat.gains, "--what",
                                 help="gains (K1..K4) or ekf-row (P31..P34)."),
    k5: bool = typer.Option(False, "--k5", help="Also tabulate K5 (the thesis keeps it "
                                                "fixed at the linear design's value)."),
    dtype: Dtype = typer.Option(Dtype.float64, "--dtype", help="Stored precision (bin "
                                                                "and c)."),
    prefix: str = typer.Option("twr_lut", "--prefix", help="C header: prefix of every "
                                                           "name (a C identifier), so that "
                                                           "several tables share a program."),
    sets: Optional[List[str]] = SetOpt,
    as_json: bool = typer.Option(False, "--json", help="Print the JSON document (twrctl "
                                                       "schema lut)."),
    force: bool = ForceOpt,
):
    """Tabulate K1..K4 (or K5, or the EKF's P row) over a pitch x pitch-rate grid."""
    from ..api.tables import build_table
    from ..tables import formats
    from ..tables.table import LutError

    fmt = fmt.value if fmt is not None else None
    what, dtype = what.value, dtype.value
    try:
        formats.check_prefix(prefix)
    except LutError as exc:
        raise UserError(f"--prefix: {exc}") from None
    if k5 and what != "gains":
        raise UserError("--k5 applies to --what gains")
    if output is not None and fmt is None:
        try:
            fmt = formats.format_from_suffix(output)
        except LutError as exc:
            raise UserError(str(exc)) from None
    fmt = fmt or DEFAULT_FORMAT
    from ..io.guard.targets import check_output

    suffix = formats.EXTENSIONS[fmt]
    out = check_output(output or Path("results") / f"{scenario.stem}.lut.{suffix}",
                       inputs=[scenario])
    try:  # the problem's own table when it is the one asked for: one build per command
        table = build_table(scenario, set=sets, x3=x3, x4=x4, k5=k5, what=what, force=force,
                            names=("--x3", "--x4"))
    except LutError as exc:
        raise UserError(f"{scenario}: {exc}") from None
    table.write(out, fmt, dtype=dtype, prefix=prefix)
    summary = table.document(out, fmt, dtype)
    if as_json:
        emit(table.command, summary)
        return
    _print(table, summary, dtype, what)


def _print(table, summary: dict, dtype: str, what: str) -> None:
    """What was written, its cost on the brick, the worst lookup errors."""
    from rich.table import Table

    out, fmt, size, err = (summary[k] for k in ("output", "format", "size_bytes",
                                                "interpolation_error"))
    budget, period = table.budget(dtype), table.period()
    n3, n4, g = table.raw.shape
    console.print(f"[bold]{escape(table.scenario.name)}[/]: {what} of "
                  f"{table.meta['controller']} on model "
                  f"{table.meta['model']}, {n3} pitches x {n4} rates x {g} "
                  f"({', '.join(table.gain_names)})"
                  + (f", K5 fixed at {table.K5:.6g} V/(rad s)" if table.K5 is not None else ""),
                  highlight=False)
    console.print(f"wrote {escape(out)} ({fmt}, {size:,} bytes; {budget.storage}; as "
                  f"Python lists about {budget.ram_python_bytes / 1024:,.0f} KiB = "
                  f"{budget.ram_pct:.2f} % of the brick's 64 MB RAM)", highlight=False)
    console.print(f"{table.meta.get('design') or 'continuous'} design; {period.describe()}",
                  highlight=False)
    console.print("other formats: " + ", ".join(f"{k} {v:,} B" for k, v in
                                                summary["sizes_by_format_bytes"].items()),
                  highlight=False)
    t = Table(title=f"worst lookup error at {err['points']} grid midpoints (vs exact; % of "
                    "the gain's largest magnitude)", title_justify="left", box=None)
    for col in ("gain", "nearest", "at deg, deg/s", "bilinear", "at deg, deg/s"):
        t.add_column(col, no_wrap=True)
    for a, b in zip(err["nearest"], err["bilinear"]):
        t.add_row(a["gain"], f"{a['max_abs_si']:.3g} = {a['max_rel_pct']:.2g} %",
                  f"{a['x3_deg']:g}, {a['x4_deg_s']:g}",
                  f"{b['max_abs_si']:.3g} = {b['max_rel_pct']:.2g} %",
                  f"{b['x3_deg']:g}, {b['x4_deg_s']:g}")
    console.print(t)
    if err["skipped_points"]:
        console.print(f"[yellow]note:[/] {err['skipped_points']} midpoints have no exact "
                      "value (no stabilising CARE solution) and were skipped")
