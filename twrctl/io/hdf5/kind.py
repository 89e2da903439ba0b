"""Which twrctl file an HDF5 file is, from its attributes and top-level names (no data read).

* ``trace``: ``twrctl simulate`` (:mod:`twrctl.io.hdf5.trace`): attribute ``system``,
  groups ``states`` and ``time``;
* ``map``: ``twrctl controllability-map`` (:mod:`twrctl.io.hdf5.maps`): attribute
  ``kind`` ``ctrb`` or ``obsv`` and the group ``grid``;
* ``roa``: ``twrctl roa`` (:mod:`twrctl.io.hdf5.roa`): ``pitch_deg``, ``rate_deg_s``, ``maps``;
* ``study``: ``twrctl study`` (:mod:`twrctl.io.hdf5.study`): attribute ``study``, ``value``
  and ``axes``;
* ``table``: ``twrctl lut -f h5`` (:mod:`twrctl.io.hdf5.table`): attributes ``format``
  ``twrctl-lut`` and ``gain_names``, the grids ``x3_deg`` and ``x4_deg_s``.
"""
from __future__ import annotations

from pathlib import Path

from ..guard.messages import InputError

KINDS = ("trace", "map", "roa", "study", "table")
#: what makes each a twrctl file: attributes, top-level names
_SIGNS = {"map": (("kind",), ("grid",)),
          "trace": (("system",), ("states", "time")),
          "roa": ((), ("pitch_deg", "rate_deg_s", "maps")),
          "study": (("study",), ("value", "axes")),
          "table": (("format", "gain_names"), ("x3_deg", "x4_deg_s"))}
_MADE_BY = {"trace": "'twrctl simulate'", "map": "'twrctl controllability-map'",
            "roa": "'twrctl roa'", "study": "'twrctl study'", "table": "'twrctl lut -f h5'"}


class H5KindError(InputError):
    """Not an HDF5 file, or not one of the kinds asked for."""


def kind_of(h5) -> str | None:
    """The kind (:data:`KINDS`) of an open ``h5py.File``, None for another HDF5 file."""
    for kind, (attrs, names) in _SIGNS.items():
        if all(a in h5.attrs for a in attrs) and all(n in h5 for n in names):
            if kind == "map" and h5.attrs.get("kind") not in ("ctrb", "obsv"):
                continue
            if kind == "table" and h5.attrs.get("format") != "twrctl-lut":
                continue
            return kind
    return None


def h5_kind(path) -> str | None:
    """The kind of the HDF5 file at ``path`` (None: HDF5 but not twrctl's); H5KindError
    when it is not an HDF5 file at all."""
    from .read import open_h5

    try:
        with open_h5(path) as h5:
            return kind_of(h5)
    except OSError:
        raise H5KindError(f"{path}: not an HDF5 file") from None


def expect_kind(path: Path, kinds: tuple[str, ...]) -> str:
    """The kind of ``path`` when it is one of ``kinds``; H5KindError (naming the commands
    that write them) otherwise. The file must exist and be readable."""
    from ..guard.targets import check_input

    what = " or ".join(kinds)
    check_input(path, f"{what} (HDF5)")
    kind = h5_kind(path)
    if kind in kinds:
        return kind
    made = " nor ".join(f"a {k} (from {_MADE_BY[k]})" for k in kinds)
    raise H5KindError(f"{path}: neither {made}" if len(kinds) > 1 else
                      f"{path}: not {made}")
