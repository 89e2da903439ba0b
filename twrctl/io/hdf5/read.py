"""Opening an HDF5 file a user gives: read-only, and its links checked before any use.

Every twrctl reader of HDF5 (traces, maps, regions of attraction, studies, tables,
``export``) opens files through :func:`open_h5`. HDF5 links are paths the library
follows on access; a hostile or damaged file can hold

- an external link (``/states -> other.h5:/x``), which would make the reader open
  another file, perhaps one the user never named: never followed, refused;
- a dataset whose data lives in other files (external storage, a virtual dataset
  of other files' data): refused the same way;
- a soft link that loops (``/a -> /a``: HDF5's "too many links") or names nothing
  (a dangling link): refused, naming the link;
- a user-defined link class: refused.

Each refusal is an :class:`H5LinkError` (an input error: one line, exit 2) naming
the file and the object. Walking the links reads no data.
"""
from __future__ import annotations

import contextlib
from pathlib import Path

from ..guard.messages import InputError, clip

#: links walked before a file is refused as too complex (a trace has ~20)
MAX_LINKS = 100_000


class H5LinkError(InputError):
    """An HDF5 file whose links or storage point outside it or nowhere."""


def _name(name: str) -> str:
    return "/" + clip(name.lstrip("/"), 160)


def check_links(h5, source: str) -> None:
    """Refuse an open ``h5py.File`` with external links or storage, user-defined links, or
    soft links that loop or name nothing (:class:`H5LinkError` naming the object)."""
    import h5py

    soft: list[tuple[str, str]] = []
    refused: list[str] = []  # raised after the walk (never inside HDF5's callback)
    count = 0

    def link(name: str):
        nonlocal count
        count += 1
        if count > MAX_LINKS:
            refused.append(f"{source}: more than {MAX_LINKS:,} links; not a twrctl file")
            return True  # stops the walk
        lk = h5.get(name, getlink=True)
        if isinstance(lk, h5py.ExternalLink):
            refused.append(f"{source}: {_name(name)} is an external link to "
                           f"{clip(lk.filename, 120)}:{clip(lk.path, 80)}; external links "
                           "are never followed (not a twrctl file)")
        elif isinstance(lk, h5py.SoftLink):
            soft.append((name, lk.path))
        elif not isinstance(lk, h5py.HardLink):
            refused.append(f"{source}: {_name(name)} is a user-defined link; refused (not "
                           "a twrctl file)")
        return True if refused else None

    def storage(name: str, obj):
        if isinstance(obj, h5py.Dataset) and (obj.external or obj.is_virtual):
            how = "in external files" if obj.external else "in other files (virtual)"
            refused.append(f"{source}: the dataset {_name(name)} keeps its data {how}; "
                           "never read (not a twrctl file)")
            return True
        return None

    try:
        h5.visit_links(link)
        if refused:
            raise H5LinkError(refused[0])
        for name, target in soft:
            try:
                obj = h5.get(name)
            except (RuntimeError, KeyError, OSError, ValueError):
                raise H5LinkError(f"{source}: {_name(name)} is a soft link to "
                                  f"{clip(target, 120)} that loops (a link to itself or a "
                                  "cycle of links); refused") from None
            if obj is None:
                raise H5LinkError(f"{source}: {_name(name)} is a soft link to "
                                  f"{clip(target, 120)}, which does not exist (a dangling "
                                  "link); refused")
        h5.visititems(storage)
        if refused:
            raise H5LinkError(refused[0])
    except (RuntimeError, OSError) as exc:  # a damaged link table
        raise H5LinkError(f"{source}: its links cannot be read ({clip(exc, 160)}); "
                          "damaged, or not written by twrctl") from None


@contextlib.contextmanager
def open_h5(path, source: str | None = None):
    """``h5py.File(path, "r")`` with :func:`check_links` done; OSError (not HDF5, damaged)
    propagates as h5py raises it. ``path`` may be a file object (a table's bytes)."""
    import h5py

    src = source or (str(path) if isinstance(path, (str, Path)) else "<HDF5 data>")
    with h5py.File(path, "r") as h5:
        check_links(h5, src)
        yield h5
