"""``twrctl plot``: the thesis's 2x3 panel of one or several traces (or redraw a map)."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer


from .app import UserError, app, console, guarded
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
    from ..io.h5kind import expect_kind
    from ..io.targets import check_output
    from .options import check_figure

    check_figure(output, "-o")
    out = check_output(output or default_output(files), inputs=files)
    kinds = [expect_kind(p, ("trace", "map")) for p in files]
    if "map" in kinds:
        if len(files) > 1:
            raise UserError("a map is plotted on its own: give one map file, or traces only")
        from ..analysis.ctrb import read_map
        from ..report.maps import plot_map

        plot_map(read_map(files[0]), out, title=title)
        console.print(f"map drawn to {escape(str(out))}", highlight=False)
        return
    if labels and len(labels) != len(files):
        raise UserError(f"--label: {len(labels)} labels for {len(files)} traces")
    from ..io.trace import read_trace
    from ..io.tracecheck import check_same_plant
    from ..report.traces import plot_traces

    traces = [read_trace(p) for p in files]
    check_same_plant(traces, files)
    plot_traces(traces, out, labels=labels or None, title=title)
    console.print(f"{len(traces)} trace(s) plotted to {escape(str(out))}", highlight=False)
