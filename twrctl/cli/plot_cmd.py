"""``twrctl plot``: the thesis's 2x3 panel of one or several traces (or redraw a map)."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from rich.markup import escape

from ..io.messages import InputError
from .app import UserError, app, console, guarded


def file_kind(path: Path) -> str:
    """"trace" or "map" for a twrctl HDF5 file; UserError for anything else."""
    import h5py

    from ..io.targets import check_input

    check_input(path, "trace or map (HDF5)")
    try:
        with h5py.File(path, "r") as h5:
            if h5.attrs.get("kind") in ("ctrb", "obsv") and "grid" in h5:
                return "map"
            if "system" in h5.attrs and "states" in h5 and "time" in h5:
                return "trace"
    except OSError:
        raise UserError(f"{path}: not an HDF5 file") from None
    raise UserError(f"{path}: neither a trace (from 'twrctl simulate') nor a map (from "
                    "'twrctl controllability-map')")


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
    from ..analysis.plots import plot_map, plot_traces
    from .options import check_figure

    from ..io.targets import check_output

    check_figure(output, "-o")
    out = check_output(output or default_output(files))
    kinds = [file_kind(p) for p in files]
    if "map" in kinds:
        if len(files) > 1:
            raise UserError("a map is plotted on its own: give one map file, or traces only")
        from ..analysis import ctrb as cm
        from ..io.tracecheck import check_map_file

        check_map_file(files[0], str(files[0]))
        try:
            result = cm.load(files[0])
        except (KeyError, ValueError, TypeError, IndexError, OSError) as exc:
            raise UserError(f"{files[0]}: not a complete twrctl map ({type(exc).__name__}: "
                            f"{exc})") from None
        plot_map(result, out, title=title)
        console.print(f"map drawn to {escape(str(out))}", highlight=False)
        return
    if labels and len(labels) != len(files):
        raise UserError(f"--label: {len(labels)} labels for {len(files)} traces")
    from ..io.trace import read_trace

    traces = []
    for p in files:
        try:
            tr = read_trace(p)
        except InputError:
            raise
        except (OSError, KeyError, ValueError) as exc:
            raise UserError(f"{p}: cannot read the trace ({type(exc).__name__}: "
                            f"{exc})") from None
        tr["path"] = str(p)
        traces.append(tr)
    systems = {tr["system"] for tr in traces}
    if len(systems) > 1:
        which = ", ".join(f"{p} ({tr['system']})" for p, tr in zip(files, traces))
        raise UserError(f"traces of different plants cannot share axes: {which}")
    plot_traces(traces, out, labels=labels or None, title=title)
    console.print(f"{len(traces)} trace(s) plotted to {escape(str(out))}", highlight=False)
