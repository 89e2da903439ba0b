"""Atomic output files: write to a temporary sibling, then rename over the target.

A reader never sees a half-written file. The write is a deferred-signal block
(:func:`twrctl.io.guard.interrupts.deferred`): Ctrl-C or SIGTERM during it discards
the temporary file, leaves the target as it was (absent or whole) and is raised
once the block ends. Temporary files are named
``.<target>.<host>-<pid>.<random><suffix>``; a later write next to the same
target removes those whose process is gone (a SIGKILL leaves them behind; the
host tag keeps a shared file system's other hosts' files). Every target written
by this process is listed in :data:`WRITTEN`, so an interrupted command can say
exactly what it wrote.
"""
from __future__ import annotations

import contextlib
import errno
import functools
import os
import re
import stat
from pathlib import Path

from .interrupts import check, deferred, pending
from .targets import TargetError, check_not_read

#: targets completed by this process, in order (see :func:`written_since`)
WRITTEN: list[Path] = []

#: what the machine said, in words, when an output could not be written
_CAUSES = {errno.ENOSPC: "no space left on the device (the file system is full)",
           errno.EFBIG: "the file would pass the file-size limit (ulimit -f)",
           errno.EDQUOT: "the disk quota is exceeded",
           errno.EROFS: "the file system is read-only",
           errno.EIO: "an input/output error of the device"}


class WriteError(OSError):
    """An output that could not be written (a full disk, a file-size limit, an I/O error
    of the device); no part of it was left behind. ``strerror`` is the message."""


def write_failure(exc: OSError, target: Path) -> WriteError:
    """``exc`` (raised while writing ``target``) as the one line a user reads."""
    cause = _CAUSES.get(exc.errno, exc.strerror or str(exc))
    return WriteError(exc.errno, f"{target}: cannot write: {cause}; nothing was written "
                                 "(a previous file of that name is unchanged)")


@functools.cache
def host_tag() -> str:
    """This host in temporary names: 8 hex digits of its name's SHA-256."""
    import hashlib
    import socket

    return hashlib.sha256(socket.gethostname().encode()).hexdigest()[:8]


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists on this host (another user's counts; a pid too
    large for the kernel is taken as alive, so nothing of it is removed)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def stale_temporaries(target: Path) -> list[Path]:
    """Temporary siblings of ``target`` left by a process that no longer runs."""
    pat = re.compile(r"^\." + re.escape(target.name) + r"\." + host_tag()
                     + r"-(\d+)\.[A-Za-z0-9_]{6,}\S*$")
    out = []
    try:
        names = os.listdir(target.parent)
    except OSError:
        return out
    for name in names:
        mt = pat.match(name)
        if mt and not pid_alive(int(mt.group(1))):
            out.append(target.parent / name)
    return out


def remove_stale(target: Path) -> int:
    n = 0
    for p in stale_temporaries(target):
        with contextlib.suppress(OSError):
            if stat.S_ISREG(os.lstat(p).st_mode):
                p.unlink()
                n += 1
    return n


@contextlib.contextmanager
def atomic_path(target: str | Path, suffix: str | None = None):
    """Yield a temporary path next to ``target``; on success it replaces ``target``."""
    target = Path(target)
    check()  # an interrupt that some library swallowed still stops the write
    try:
        st = os.stat(target)
    except OSError:
        st = None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise TargetError(f"{target}: is not a regular file (a folder, device, pipe or "
                          "socket); it is never replaced")
    check_not_read(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(target)
    import tempfile

    with deferred():
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.{host_tag()}-{os.getpid()}.",
                                       suffix=suffix or ".tmp", dir=target.parent)
        except OSError as exc:
            raise (write_failure(exc, target) if exc.errno in _CAUSES else exc) from None
        os.close(fd)
        tmp_path = Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; give a normal file's mode
        try:
            yield tmp_path
            if pending():  # interrupted while writing: keep the old target, raise below
                tmp_path.unlink()
                return
            with open(tmp_path, "rb") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp_path, target)
            WRITTEN.append(target)
        except BaseException as exc:
            with contextlib.suppress(FileNotFoundError):
                tmp_path.unlink()
            if isinstance(exc, OSError) and not isinstance(exc, WriteError) and (
                    exc.errno in _CAUSES):
                raise write_failure(exc, target) from None
            raise


def written_since(mark: int) -> list[Path]:
    """Targets completed since ``mark = len(WRITTEN)`` (each listed once)."""
    return list(dict.fromkeys(WRITTEN[mark:]))


def write_text(target: str | Path, text: str) -> None:
    with atomic_path(target) as tmp:
        tmp.write_text(text)


def write_bytes(target: str | Path, data: bytes) -> None:
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)
