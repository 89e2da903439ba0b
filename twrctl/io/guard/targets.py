"""Output targets, checked before any work: a file we may create or replace.

A command computes for seconds to hours; finding out afterwards that ``-o``
names a folder, a path under a file, an unwritable folder or a device would
waste that work (and a device must never be replaced by a regular file). The
commands call :func:`check_output` (and :func:`check_folder` for ``--cache``)
as their first step; :func:`twrctl.io.guard.atomic.atomic_path` checks again when it
writes.
"""
from __future__ import annotations

import contextlib
import os
import stat
from pathlib import Path
from typing import Iterable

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
            if os.path.islink(q):  # a dangling symlink: mkdir would say "File exists"
                raise TargetError(f"{q}: a symbolic link to {os.readlink(q)}, which does "
                                  "not exist; create its target or give another path"
                                  ) from None
            if q.parent == q:
                return q
            q = q.parent
        except NotADirectoryError:
            q = q.parent


def _folder_ok(folder: Path, shown: str, option: str) -> None:
    """``folder`` (maybe missing) can be created and written in."""
    try:
        base = _nearest_existing(folder)
    except TargetError as exc:
        raise TargetError(f"{option} {shown}: {exc}") from None
    try:
        st = os.stat(base)
    except OSError as exc:
        raise TargetError(f"{option} {shown}: cannot reach {base}: {exc.strerror}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise TargetError(f"{option} {shown}: {base} is a file, not a folder")
    if not os.access(base, os.W_OK | os.X_OK):
        raise TargetError(f"{option} {shown}: cannot write in the folder {base} "
                          "(permission denied or a read-only file system)")


def file_id(path: str | Path) -> tuple[int, int] | None:
    """(device, inode) of the file at ``path`` (links followed), None if there is none."""
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return None
    return st.st_dev, st.st_ino


def check_not_inputs(outputs: dict[str, Path | None],
                     inputs: Iterable[str | Path | None]) -> None:
    """Refuse an output that is the same file as an input: compared by device and
    inode, so another spelling, a symbolic or a hard link to the input is caught."""
    ids: dict[tuple[int, int], str | Path] = {}
    for src in inputs:
        fid = None if src is None else file_id(src)
        if fid is not None:
            ids.setdefault(fid, src)
    for option, p in outputs.items():
        fid = None if p is None else file_id(p)
        if fid in ids:
            raise TargetError(f"{option} {p}: the same file as the input {ids[fid]}; writing "
                              "it would destroy the input: give the output another name")


class _Reads:
    """The files a command has read (device, inode -> path), while a command runs."""

    active = 0
    seen: dict[tuple[int, int], str] = {}


@contextlib.contextmanager
def command_reads():
    """While a command runs: every input noted by :func:`note_input` is a file no
    output of the command may replace (:func:`check_not_read`, called by every
    atomic write). Outside (library use) nothing is noted."""
    _Reads.active += 1
    if _Reads.active == 1:
        _Reads.seen = {}
    try:
        yield
    finally:
        _Reads.active -= 1


def note_input(path: str | Path) -> None:
    """``path`` was read as an input of the running command (see :func:`command_reads`)."""
    if _Reads.active:
        fid = file_id(path)
        if fid is not None:
            _Reads.seen.setdefault(fid, os.fspath(path))


def check_not_read(target: str | Path, option: str = "output") -> None:
    """Refuse to replace ``target`` when the running command read it as an input."""
    if _Reads.active and _Reads.seen:
        src = _Reads.seen.get(file_id(target))
        if src is not None:
            raise TargetError(f"{option} {target}: the same file as the input {src}; writing "
                              "it would destroy the input: give the output another name")


def check_output(path: str | Path, option: str = "-o",
                 inputs: Iterable[str | Path | None] = ()) -> Path:
    """``path`` as a file this run may create or atomically replace, and none of
    ``inputs``; else :class:`TargetError` naming the option and what is wrong."""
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
    check_not_inputs({option: p}, inputs)
    check_not_read(p, option)
    return p


def check_outputs(paths: dict[str, Path | None],
                  inputs: Iterable[str | Path | None] = ()) -> None:
    """Several outputs of one command: each checked, none of ``inputs``, and no two
    the same file."""
    seen: dict[str, str] = {}
    inputs = list(inputs)
    for option, p in paths.items():
        if p is None:
            continue
        check_output(p, option, inputs)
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
    note_input(src)
    return st
