"""``export_mat``: a trace, a gain table, a map or a study as a MATLAB .mat file."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .inputs import PathLike


@dataclass(frozen=True)
class Export:
    """A file written as MATLAB ``.mat``: what was read, what was written, its
    top-level ``variables``."""

    input: Path
    output: Path
    variables: list

    #: the command whose ``--json`` is :meth:`document`
    command = "export"

    def document(self) -> dict:
        """``twrctl export --json`` (schema ``export``)."""
        return {"input": str(self.input), "output": str(self.output), "format": "mat",
                "variables": list(self.variables)}


def mat_variables(path: Path) -> dict:
    """The variables of a twrctl file (trace, table in any format, map, region of
    attraction or study) as MATLAB gets them."""
    from ..io.export.matlab import hdf5_variables, table_variables, trace_variables
    from ..io.guard.messages import InputError
    from ..tables.formats import read

    if path.suffix.lower() in (".h5", ".hdf5"):
        from ..io.hdf5.kind import h5_kind

        kind = h5_kind(path)
        if kind == "table":  # `lut -f h5`: the table's variables, as from any table file
            return table_variables(read(path))
        try:
            return trace_variables(path) if kind == "trace" else hdf5_variables(path)
        except (OSError, KeyError) as exc:
            raise InputError(f"{path}: cannot read this HDF5 file ({exc})") from None
    return table_variables(read(path))  # LutError is a user error: one line


def export_mat(source: PathLike, output: PathLike | None = None) -> Export:
    """Write a trace (``twrctl simulate``), a gain table (``twrctl lut``, any format),
    a map, a region of attraction or a study (.h5) as a MATLAB .mat file (scipy.io,
    v5), as ``twrctl export`` does.

    Parameters
    ----------
    source : str or Path
        The file to export.
    output : str or Path, optional
        The .mat file (default: ``source`` with .mat).

    Returns
    -------
    Export

    Raises
    ------
    InputError
        If ``output`` is not a .mat file, ``source`` is missing or not a twrctl
        file, or ``output`` would replace ``source``.
    """
    from ..io.export.matlab import save_mat
    from ..io.guard.messages import InputError
    from ..io.guard.targets import check_output

    source = Path(source)
    out = Path(output) if output is not None else source.with_suffix(".mat")
    if out.suffix.lower() != ".mat":
        raise InputError(f"output {out}: expected a .mat file")
    if not source.exists():
        raise InputError(f"{source}: file not found")
    check_output(out, inputs=[source])
    variables = mat_variables(source)
    save_mat(out, variables)
    return Export(source, out, list(variables))
