"""The process's standard streams, made safe before a command runs.

A command's work (its output files) does not depend on its streams, and no
stream can end it with a traceback:

- a closed stdin, stdout or stderr (``>&-``, ``2>&-``): the descriptor is opened
  on ``/dev/null`` first thing, so what would be printed there is discarded and
  no file the command opens later takes descriptor 1 or 2 (a C library writing to
  "stderr" would write into it). The exit status is the command's own;
- a stream whose encoding cannot show a character (``PYTHONIOENCODING=ascii``
  and a scenario named in Greek): the character is written as an escape
  (``\\u03b8``) instead of failing;
- a closed pipe (``twrctl ... | head -1``): the command ends quietly with
  :data:`BROKEN_PIPE` (141, as a shell reports a command-line tool that SIGPIPE
  ended), what is left to print is discarded.
"""
from __future__ import annotations

import os
import sys

#: the exit status of a command whose stdout (or stderr) pipe was closed by its reader
BROKEN_PIPE = 128 + 13


def _open_null(fd: int) -> bool:
    """Open /dev/null on ``fd`` when it is closed; whether it was."""
    try:
        os.fstat(fd)
        return False
    except OSError:
        null = os.open(os.devnull, os.O_RDWR)
        if null != fd:
            os.dup2(null, fd)
            os.close(null)
        return True


def _text(fd: int):
    return open(fd, "w" if fd else "r", buffering=1 if fd == 2 else -1, closefd=False,
                encoding="utf-8", errors="backslashreplace")


def make_safe() -> None:
    """Standard descriptors open (closed ones on /dev/null) and text streams that never
    fail to encode; call before anything else opens a file."""
    for fd, name in ((0, "stdin"), (1, "stdout"), (2, "stderr")):
        if _open_null(fd) or getattr(sys, name) is None:
            setattr(sys, name, _text(fd))
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is not None:
            try:
                reconfigure(errors="backslashreplace")
            except (ValueError, OSError):  # a detached or closed stream: left as it is
                pass


def discard_output() -> None:
    """After a broken pipe: what stdout and stderr still hold goes to /dev/null (the
    final flush then succeeds silently)."""
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in (1, 2):
            os.dup2(null, fd)
    finally:
        os.close(null)


def is_broken_pipe(exc: BaseException) -> bool:
    import errno

    return isinstance(exc, BrokenPipeError) or (isinstance(exc, OSError)
                                                 and exc.errno == errno.EPIPE)
