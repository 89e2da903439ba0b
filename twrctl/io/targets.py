"""Output targets, checked before any work: a file we may create or replace.

A command computes for seconds to hours; finding out afterwards that ``-o``
names a folder, a path under a file, an unwritable folder or a device would
waste that work (and a device must never be replaced by a regular file). The
commands call :func:`check_output` (and :func:`check_folder` for ``--cache``)
as their first step; :func:`twrctl.io.atomic.atomic_path` checks again when it
writes.
"""
from __future__ import annotations

import os
import stat
from pathlib import Path

from .messages import InputError

NAME_MAX = 255


class TargetError(InputError):
    """An output path that cannot be written as a regular file."""


def _nearest_existing(p: Path) -> Path:
    q = p
    while True:
        try:
            os.stat(q)
            return q
        except FileNotFoundError:
            if q.parent == q:
                return q
            q = q.parent
        except NotADirectoryError:
            q = q.parent


def _folder_ok(folder: Path, shown: str, option: str) -> None:
    """``folder`` (maybe missing) can be created and written in."""
    base = _nearest_existing(folder)
    try:
        st = os.stat(base)
    except OSError as exc:
        raise TargetError(f"{option} {shown}: cannot reach {base}: {exc.strerror}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise TargetError(f"{option} {shown}: {base} is a file, not a folder")
    if not os.access(base, os.W_OK | os.X_OK):
        raise TargetError(f"{option} {shown}: cannot write in the folder {base} "
                          "(permission denied or a read-only file system)")


def check_output(path: str | Path, option: str = "-o") -> Path:
    """``path`` as a file this run may create or atomically replace; else
    :class:`TargetError` naming the option and what is wrong."""
    text = os.fspath(path)
    shown = text if len(text) <= 200 else text[:199] + "…"
    if not text.strip():
        raise TargetError(f"{option}: expected a file name, got an empty path")
    if text.endswith(("/", os.sep)):
        raise TargetError(f"{option} {shown}: names a folder; expected a file name")
    p = Path(text)
    if len(os.fsencode(p.name)) > NAME_MAX:
        raise TargetError(f"{option} {shown}: the file name is longer than {NAME_MAX} bytes")
    try:
        st = os.stat(p)
    except FileNotFoundError:
        st = None
    except NotADirectoryError:
        st = None  # a parent is a file: reported below
    except OSError as exc:
        raise TargetError(f"{option} {shown}: {exc.strerror}") from None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise TargetError(f"{option} {shown}: is a folder; expected a file name "
                              f"(e.g. {Path(shown) / ('out' + (p.suffix or '.h5'))})")
        if not stat.S_ISREG(st.st_mode):
            raise TargetError(f"{option} {shown}: is not a regular file (a device, pipe or "
                              "socket); it is never replaced: choose a file name")
    _folder_ok(p.parent, shown, option)
    return p


def check_outputs(paths: dict[str, Path | None]) -> None:
    """Several outputs of one command: each checked, and no two the same file."""
    seen: dict[str, str] = {}
    for option, p in paths.items():
        if p is None:
            continue
        check_output(p, option)
        key = os.path.abspath(p)
        if key in seen:
            raise TargetError(f"{option} {p}: the same file as {seen[key]}; give each "
                              "output its own name")
        seen[key] = option


def check_folder(path: str | Path, option: str) -> Path:
    """``path`` as a folder this run may create or write in (``--cache``)."""
    text = os.fspath(path)
    shown = text if len(text) <= 200 else text[:199] + "…"
    if not text.strip():
        raise TargetError(f"{option}: expected a folder, got an empty path")
    p = Path(text)
    try:
        st = os.stat(p)
    except (FileNotFoundError, NotADirectoryError):
        st = None
    except OSError as exc:
        raise TargetError(f"{option} {shown}: {exc.strerror}") from None
    if st is not None and not stat.S_ISDIR(st.st_mode):
        raise TargetError(f"{option} {shown}: is a file; expected a folder")
    _folder_ok(p, shown, option)
    return p


def check_input(path: str | Path, what: str = "file") -> os.stat_result:
    """``path`` as an existing regular file to read (never a folder, device or pipe, which
    could block or never end); its ``stat``. :class:`TargetError` otherwise."""
    src = os.fspath(path)
    try:
        st = os.stat(src)
    except FileNotFoundError:
        raise TargetError(f"{src}: file not found") from None
    except NotADirectoryError:
        raise TargetError(f"{src}: file not found (a parent is not a folder)") from None
    except OSError as exc:
        raise TargetError(f"{src}: cannot read: {exc.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise TargetError(f"{src}: is a folder; expected a {what}")
    if not stat.S_ISREG(st.st_mode):
        raise TargetError(f"{src}: not a regular file (a device, pipe or socket); expected "
                          f"a {what}")
    return st
