"""``twrctl plot``: the thesis's 2x3 panel of one or several traces (or redraw a map)."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer


from .app import app, console, guarded
from .out import escape


def default_output(paths: list[Path]) -> Path:
    stem = paths[0].stem
    if len(paths) > 1:
        stem += f"-and-{len(paths) - 1}-more"
    return Path("results") / f"{stem}.plot.png"


@app.command("plot")
@guarded
def plot(
    files: List[Path] = typer.Argument(..., help="HDF5 traces from 'twrctl simulate' "
                                                 "(overlaid), or one map file."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", "--figure",
                                          help="The picture: .png, .pdf or .svg by its "
                                               "suffix (default results/<first>.plot.png)."),
    labels: Optional[List[str]] = typer.Option(None, "--label",
                                               help="Legend label of each trace, in order "
                                                    "(repeat the option)."),
    title: Optional[str] = typer.Option(None, "--title", help="Figure title."),
):
    """Plot traces: wheel angle, pitch, wheel integral, wheel rate, pitch rate, voltage.

    Angles are shown in degrees; several traces share the axes with a legend
    (linear controllers dashed, as in thesis Figs. 6.34-6.37); x6 of a soft
    constraint appears on a symmetric-log axis.
    """
    from ..api.plots import plot_files
    from ..io.guard.targets import check_output
    from .options import check_figure

    check_figure(output, "-o")
    out = check_output(output or default_output(files), inputs=files)
    if plot_files(files, out, labels=labels, title=title, names={"labels": "--label"}) == "map":
        console.print(f"map drawn to {escape(str(out))}", highlight=False)
        return
    console.print(f"{len(files)} trace(s) plotted to {escape(str(out))}", highlight=False)
