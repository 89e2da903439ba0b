"""numba as twrctl uses it: compiled kernels loaded from the on-disk cache quickly.

Every module with compiled code imports numba's decorators from here, so that what
this module installs is in place before the first kernel is loaded.

**The fast load.** Before it loads anything from its cache, numba runs
``target_context.refresh()``: it imports and registers every typing and lowering
registry it has (its NumPy, random, cffi, typed-container ... implementations), which
a *compile* needs and a cached load does not. On this machine that is 0.44 s of a warm
command's 1.5 s, more than importing numba itself. :func:`install` makes a cache
*hit* start only numba's runtime (the NRT functions compiled code calls), and leaves
the rest to the first compile, which refreshes by itself (``compile_extra``); a cache
miss therefore compiles exactly as before. Proof that nothing else is needed: the
whole suite runs on it, and ``tests/test_jit.py`` shows runs of every engine path give
bit-identical states and gains with the standard load (``TWRCTL_NUMBA_FAST_LOAD=0``).

It relies on numba's internals, so it is on only for the numba versions it was tested
with (:data:`TESTED`); ``TWRCTL_NUMBA_FAST_LOAD=1`` forces it on for another version,
``=0`` off.

**The index key.** numba identifies a cached closure by pickling its cell contents
(for our kernels: the compiled functions they call, serialised by value, ~20 ms a
kernel); :func:`in_cache` (the first-run announcement) and the load itself then each
pay it. The key of a closure whose cells hold only compiled functions and immutable
scalars is kept for the life of the process, so it is computed once.
"""
from __future__ import annotations

import os

import numba
from numba import njit, typeof  # noqa: F401  (re-exported: the package's one numba entry)

#: numba versions (major, minor) the fast load was tested with
TESTED = {(0, 68)}
ENV = "TWRCTL_NUMBA_FAST_LOAD"


def version() -> tuple[int, int]:
    major, minor = numba.__version__.split(".")[:2]
    return int(major), int(minor)


def wanted() -> bool:
    """Whether the fast load applies: the environment's choice, else a tested numba."""
    choice = os.environ.get(ENV, "").strip()
    if choice in ("0", "1"):
        return choice == "1"
    return version() in TESTED


def _immutable(v) -> bool:
    from numba.core.dispatcher import Dispatcher

    if isinstance(v, (Dispatcher, bool, int, float, complex, str, bytes, type(None))):
        return True
    return isinstance(v, tuple) and all(_immutable(x) for x in v)


def install() -> bool:
    """Put the fast load in place (once); False when it does not apply here."""
    from numba.core import caching

    cache = caching.Cache
    if getattr(cache.load_overload, "twrctl_fast", False):
        return True
    if not wanted():
        return False
    from numba.core.runtime import rtsys

    def load_overload(self, sig, target_context):
        # numba's own first line is target_context.refresh(); a load needs only the
        # runtime (compiled code calls its NRT functions)
        rtsys.initialize(target_context)
        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)

    index_key = cache._index_key

    def _index_key(self, sig, codegen):
        closure = self._py_func.__closure__
        if not closure:
            return index_key(self, sig, codegen)
        cells = tuple(c.cell_contents for c in closure)
        memo = self.__dict__.setdefault("_twrctl_keys", {})
        ids = tuple(id(c) for c in cells)
        if ids in memo:
            return (sig,) + memo[ids][0]
        key = index_key(self, sig, codegen)  # (sig, the CPU's tuple, hashes of code, cells)
        if isinstance(key, tuple) and len(key) == 3 and all(_immutable(c) for c in cells):
            memo[ids] = (key[1:], cells)  # (the cells kept alive: their ids stay theirs)
        return key

    load_overload.twrctl_fast = True
    cache.load_overload = load_overload
    cache._index_key = _index_key
    return True


def in_cache(disp) -> bool:
    """Whether numba's on-disk cache holds ``disp`` (this code, these closure constants)
    for this CPU. True when the index cannot be read (nothing to announce then)."""
    try:
        cache = disp._cache
        want = cache._index_key(None, disp.targetctx.codegen())[1:]
        return any(key[1:] == want for key in cache._cache_file._load_index())
    except Exception:  # numba internals moved: no announcement rather than a crash
        return True


FAST = install()
