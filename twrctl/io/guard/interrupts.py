"""Ctrl-C (SIGINT) and SIGTERM: clean exits, and writes that are never cut in half.

The command line installs :func:`install` first thing. Until a command starts
(imports, option parsing) a signal ends the process at once: nothing is in
flight, so there is nothing to clean up. While a command runs, a signal raises
:class:`KeyboardInterrupt` (SIGINT) or :class:`Terminated` (SIGTERM, a subclass,
so every ``except KeyboardInterrupt`` cleanup runs for both) where the program
is, and the command unwinds. Inside :func:`deferred` (an output file being
written) the signal waits until the block ends: HDF5's C library would
otherwise swallow it, and a half-written file is the one thing never left.
"""
from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

#: the signals that end a command cleanly (SIGHUP: the terminal closed, ssh dropped)
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM (exit code 143)."""

    signum = signal.SIGTERM
    what = "terminated (SIGTERM)"


class HungUp(Terminated):
    """Raised in the main thread on SIGHUP (exit code 129)."""

    signum = signal.SIGHUP
    what = "hung up (SIGHUP)"


class _State:
    mode = "raise"  # "exit" (start-up: leave at once) | "raise"
    installed = False
    defer = 0  # depth of deferred() blocks
    pending: int | None = None  # a signal received inside deferred()
    received: int | None = None  # the last signal received (for the exit code)
    raised: int | None = None  # a signal raised as an exception and not yet acknowledged
    exit_message = "interrupted before any work started: no output was written"


STATE = _State()


def exit_code(signum: int) -> int:
    return 128 + int(signum)


def _exception(signum: int) -> KeyboardInterrupt:
    return {signal.SIGTERM: Terminated, signal.SIGHUP: HungUp}.get(signum,
                                                                   KeyboardInterrupt)()


def _handler(signum, frame):  # noqa: ARG001
    STATE.received = signum
    if STATE.defer:
        STATE.pending = signum
        return
    if STATE.mode == "exit":
        with contextlib.suppress(Exception):
            os.write(2, STATE.exit_message.encode() + b"\n")
        os._exit(exit_code(signum))
    STATE.raised = signum
    raise _exception(signum)


def install(mode: str = "exit") -> None:
    """Handle SIGINT and SIGTERM in this (main) thread; ``mode`` as :func:`set_mode`."""
    STATE.mode = mode
    if threading.current_thread() is threading.main_thread():
        for s in SIGNALS:
            if signal.getsignal(s) is not signal.SIG_IGN:  # nohup, a background job: keep
                signal.signal(s, _handler)
        STATE.installed = True
    previous_hook = sys.unraisablehook

    def quiet_interrupts(unraisable):
        # an interrupt raised inside a C callback (numba's cache loader) cannot propagate;
        # it is not lost: check() raises it again before any output is written
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            return
        previous_hook(unraisable)

    sys.unraisablehook = quiet_interrupts


def set_mode(mode: str, message: str | None = None) -> None:
    """``"exit"``: a signal ends the process at once (printing ``message``); ``"raise"``:
    it raises where the program is."""
    STATE.mode = mode
    if message is not None:
        STATE.exit_message = message


def reset_in_child() -> None:
    """In a pool worker: Ctrl-C is the parent's to handle (it stops the pool); SIGTERM
    ends the worker quietly."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    STATE.installed = False
    STATE.mode = "raise"


@contextlib.contextmanager
def deferred():
    """Hold SIGINT/SIGTERM until the block ends, then raise it (KeyboardInterrupt or
    :class:`Terminated`). ``pending()`` tells the block whether one is waiting.

    Works without :func:`install` too (library use): the previous handlers are
    restored and a held signal is delivered to them."""
    main = threading.current_thread() is threading.main_thread()
    if not main:
        yield
        return
    own = STATE.installed
    previous = {}
    if not own and STATE.defer == 0:
        for s in SIGNALS:
            previous[s] = signal.getsignal(s)
            signal.signal(s, _handler)
    STATE.defer += 1
    try:
        yield
    except BaseException:
        _leave(previous)
        raise
    signum = _leave(previous)
    if signum is not None:
        _deliver(signum, _handler if own else previous.get(signum))


def _leave(previous: dict) -> int | None:
    STATE.defer -= 1
    if STATE.defer:
        return None
    for s, h in previous.items():
        signal.signal(s, h)
    signum, STATE.pending = STATE.pending, None
    if signum is not None and STATE.installed:
        STATE.raised = signum
    return signum


def _deliver(signum: int, handler) -> None:
    if handler is _handler or handler is signal.default_int_handler or handler is None:
        raise _exception(signum)
    if callable(handler):
        handler(signum, None)
    elif handler == signal.SIG_DFL:
        os.kill(os.getpid(), signum)
    # SIG_IGN: the signal was to be ignored anyway


def acknowledge() -> None:
    """The interrupt raised last was caught on purpose (to save partial results)."""
    STATE.raised = None


def check() -> None:
    """Raise the interrupt again if one was raised and swallowed (some libraries wrap
    imports in a bare ``except:``): no output is written after a Ctrl-C."""
    if STATE.raised is not None:
        raise _exception(STATE.raised)


def pending() -> bool:
    """A signal arrived inside the current :func:`deferred` block."""
    return STATE.pending is not None
