"""``plot_files``: the thesis's 2x3 panel of traces, or a map redrawn."""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Sequence

from .inputs import PathLike


def plot_files(files: Sequence[PathLike], output: PathLike, *,
               labels: Sequence[str] | None = None, title: str | None = None,
               names: Mapping[str, str] | None = None) -> str:
    """Draw HDF5 traces (``twrctl simulate -o``, overlaid, one plant) or one map
    (``twrctl controllability-map -o``) to ``output`` (.png, .pdf or .svg), as
    ``twrctl plot`` does.

    Parameters
    ----------
    files : sequence of str or Path
        Traces of one plant, or one map file.
    output : str or Path
        The picture.
    labels : sequence of str, optional
        Legend label of each trace, in order.
    title : str, optional
        Figure title.
    names : dict, optional
        The word messages use for ``labels`` (``twrctl plot`` passes ``--label``).

    Returns
    -------
    str
        What was drawn: ``"map"`` or ``"traces"``.

    Raises
    ------
    InputError
        If a file is neither a trace nor a map, a map is given with other files,
        the labels do not match the traces, or the traces are of different plants.
    """
    from ..io.hdf5.kind import expect_kind
    from ..io.guard.messages import InputError

    files, out = [Path(f) for f in files], Path(output)
    kinds = [expect_kind(p, ("trace", "map")) for p in files]
    if "map" in kinds:
        if len(files) > 1:
            raise InputError("a map is plotted on its own: give one map file, or traces only")
        from ..analysis.ctrb import read_map
        from ..report.maps import plot_map

        plot_map(read_map(files[0]), out, title=title)
        return "map"
    if labels and len(labels) != len(files):
        word = (names or {}).get("labels", "labels")
        raise InputError(f"{word}: {len(labels)} labels for {len(files)} traces")
    from ..io.hdf5.trace import read_trace
    from ..io.hdf5.tracecheck import check_same_plant
    from ..report.traces import plot_traces

    traces = [read_trace(p) for p in files]
    check_same_plant(traces, files)
    plot_traces(traces, out, labels=list(labels) if labels else None, title=title)
    return "traces"
