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
miss therefore compiles exactly as before. The runtime itself (35 ms of LLVM work) is
started only for cached code that calls it (:func:`calls_runtime`): the simulation
kernels, compiled without it, never do. Proof that nothing else is needed: the
whole suite runs on it, and ``tests/test_jit.py`` shows runs of every engine path give
bit-identical states and gains with the standard load (``TWRCTL_NUMBA_FAST_LOAD=0``).

It relies on numba's internals, so it is on only for the numba versions it was tested
with (:data:`TESTED`); ``TWRCTL_NUMBA_FAST_LOAD=1`` forces it on for another version,
``=0`` off.

**The index key** of a compiled closure is numba's own (it pickles the closure's cells,
~35 ms a kernel), computed once in a process: the first-run announcement's
:func:`in_cache` and the load share it.

**Unique symbols** (:func:`unique_symbols`, always on: a correctness fix, not a speed
one). numba names a compiled function by its module, qualified name, argument types
and a per-process counter, and marks the functions a library links in as weak
(``linkonce_odr``). Every variant of a closure made by a factory (``tracker(4)`` and
``tracker(5)``, one ``run`` per kernel spec) has the same qualified name, so two
processes that compile different variants in the same order give them the same
symbols, and their cached objects say so. A third process that loads both binds the
second one's calls to the first one's code: the 5x5 tracker's ``cond_bound`` running
over 4x4 arrays (a heap overwrite, then "Fatal Python error: Aborted" later and
elsewhere). ``tests/test_jit.py`` shows it. The counter becomes a random 63-bit number
per compiled function, so no two processes' symbols coincide (numba#10486), and cache
entries compiled with the old counter are never loaded (:data:`SALT` in the key).
"""
from __future__ import annotations

import errno
import os

import numba
from numba import njit, typeof  # noqa: F401  (re-exported: the package's one numba entry)


#: numba versions (major, minor) the fast load was tested with
TESTED = {(0, 68)}
ENV = "TWRCTL_NUMBA_FAST_LOAD"
#: in every cache key: entries compiled before :func:`unique_symbols` are not loaded
SALT = "twrctl-unique-symbols-1"


def version() -> tuple[int, int]:
    major, minor = numba.__version__.split(".")[:2]
    return int(major), int(minor)


def wanted() -> bool:
    """Whether the fast load applies: the environment's choice, else a tested numba."""
    choice = os.environ.get(ENV, "").strip()
    if choice in ("0", "1"):
        return choice == "1"
    return version() in TESTED


def calls_runtime(data) -> bool:
    """Whether a cached compile result calls numba's runtime (NRT): its object code or
    its bitcode names an ``NRT_`` function (reference counts, allocation, boxing an
    array). A result of unknown shape counts as calling it. The runtime's start is
    35 ms of LLVM work a process; kernels compiled with ``_nrt=False`` never need it."""
    try:
        name, kind, (obj, bitcode) = data[0]
    except (TypeError, ValueError, IndexError):
        return True
    if kind != "object" or not isinstance(obj, bytes) or not isinstance(bitcode, bytes):
        return True
    return b"NRT_" in obj or b"NRT_" in bitcode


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
        # numba's own first line is target_context.refresh(); a load needs at most the
        # runtime, and only when the cached code calls it (numba's _load_overload,
        # with that one check before the rebuild)
        if not self._enabled:
            return None
        with self._guard_against_spurious_io_errors():
            data = self._cache_file.load(self._index_key(sig, target_context.codegen()))
            if data is None:
                return None
            if calls_runtime(data):
                rtsys.initialize(target_context)
            return self._impl.rebuild(target_context, data)

    index_key = cache._index_key

    def _index_key(self, sig, codegen):
        closure = self._py_func.__closure__
        if closure is None:
            return index_key(self, sig, codegen)
        cells = tuple(c.cell_contents for c in closure)
        ids = tuple(id(c) for c in cells)
        memo = self.__dict__.get("_twrctl_cells")
        if memo is None or memo[0] != ids:  # (the cells kept alive: their ids stay theirs)
            memo = self.__dict__["_twrctl_cells"] = (ids, index_key(self, sig, codegen)[1:],
                                                     cells)
        return (sig,) + memo[1]  # numba's own key, computed once a process

    load_overload.twrctl_fast = True
    cache.load_overload = load_overload
    cache._index_key = _index_key
    caching.IndexDataCacheFile.save = _locked(caching.IndexDataCacheFile.save)
    return True


def _locked(save):
    """numba's cache save under a lock on the cache folder. numba reads the index, takes
    the first free data-file number and writes both: two processes compiling different
    variants of one function at once (a pool, parallel tests) could take the same number,
    and one index then named the other's code (a crash when it was loaded)."""
    import fcntl

    def locked_save(self, key, data):
        try:
            os.makedirs(self._cache_path, exist_ok=True)
            with open(os.path.join(self._cache_path, "twrctl-numba-cache.lock"), "a") as fh:
                fcntl.flock(fh, fcntl.LOCK_EX)  # (released when the file closes)
                return save(self, key, data)
        except OSError as exc:  # a full disk, ulimit -f, a read-only cache: the kernel
            if exc.errno not in _UNSAVED:  # is compiled in memory; the next run compiles
                raise  # it again (numba removes its own temporary file)
            return None
    return locked_save


#: why a kernel may stay out of numba's cache without failing the run
_UNSAVED = (errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EROFS)


def in_cache(disp) -> bool:
    """Whether numba's on-disk cache holds ``disp`` (this code, these closure constants)
    for this CPU. True when the index cannot be read (nothing to announce then)."""
    try:
        cache = disp._cache
        want = cache._index_key(None, disp.targetctx.codegen())[1:]
        return any(key[1:] == want for key in cache._cache_file._load_index())
    except Exception:  # numba internals moved: no announcement rather than a crash
        return True


class _RandomIds:
    """numba's per-process function counter replaced by random 63-bit numbers: two
    functions of one name and argument types share a symbol only if they draw the same
    one, in one process or in two (forked ones too, which copy a counter's state)."""

    def __iter__(self):
        return self

    def __next__(self) -> int:
        return int.from_bytes(os.urandom(8), "little") | 1


def unique_symbols() -> bool:
    """Random numbers in numba's symbol names, and :data:`SALT` in its cache keys (see
    the module's docstring); False when numba's internals moved (nothing patched)."""
    from numba.core import bytecode, caching

    ident = getattr(bytecode, "FunctionIdentity", None)
    cache = caching.Cache
    if ident is None or not hasattr(ident, "_unique_ids") or not hasattr(cache, "_index_key"):
        return False
    if isinstance(ident._unique_ids, _RandomIds):
        return True
    ident._unique_ids = _RandomIds()
    index_key = cache._index_key

    def salted(self, sig, codegen):
        return index_key(self, sig, codegen) + (SALT,)

    cache._index_key = salted
    return True


UNIQUE = unique_symbols()
FAST = install()


# ---------------------------------------------------------------- cache identity

def stable_name(disp, name: str):
    """Give a dispatcher made in a factory a fixed identity. numba's on-disk cache keys a
    closure by its cell contents, and a dispatcher pickles with a random per-process id:
    without this, every new process misses the cache of a closure that calls another
    one (and writes one more entry). ``name`` must be unique to the dispatcher."""
    disp._set_uuid(f"twrctl:{name}")
    return disp


def stable_names(namespace: dict, prefix: str) -> None:
    """:func:`stable_name` for every dispatcher of a module not named yet (a closure
    that calls a module-level dispatcher pickles it too)."""
    from numba.core.dispatcher import Dispatcher
    for name, obj in list(namespace.items()):
        if isinstance(obj, Dispatcher) and getattr(obj, "_MemoMixin__uuid", None) is None:
            stable_name(obj, f"{prefix}.{name}")
