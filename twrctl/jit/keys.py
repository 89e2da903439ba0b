"""The cache key of a compiled closure, without pickling its callees in every process.

numba files a cached closure under a hash of its pickled cell contents. For our kernels
those are compiled functions made by other closures (the CARE trackers of each size,
the metrics updater ...), which cloudpickle serialises *by value*, walking the bytecode
of some fifty functions: about 35 ms in every process that loads a kernel, more than
loading it. The bytes also depend on how the process was started (numba's own comment:
"cloudpickle serializes a function differently depending on how the process is
launched"), so a notebook and the command line could each compile their own copy; and
a compiled function the cells name by its module (a plant's ``f``) is pickled by name,
so editing it did not change the key: a kernel compiled from the old code was loaded.

:func:`fingerprint` describes the same cells, cheaply and completely: every code object
(its bytecode, constants, names, file and first line), every closure cell, every global
each function names, recursively through every compiled function it calls (by value,
also those of a module), the dispatchers' options and names. It is the key (:func:`cells_hash`):
an edit of any function a kernel calls gives a new key, and so a compile. What it cannot
describe (a mutable global, an object of unknown type) makes it refuse, and then numba's
own key is used.
"""
from __future__ import annotations

import hashlib
import sys
import types

import numba
import numpy as np



class Unknown(Exception):
    """A value the fingerprint cannot describe: use numba's own key."""


def _code(code: types.CodeType, out: list, seen: set) -> None:
    out.append(("code", code.co_filename, code.co_name, code.co_firstlineno, code.co_flags,
                code.co_argcount, code.co_kwonlyargcount, code.co_code, code.co_names,
                code.co_varnames, code.co_freevars, code.co_cellvars))
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            _code(c, out, seen)
        else:
            _value(c, out, seen)


def _names(code: types.CodeType) -> list[str]:
    names = list(code.co_names)
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            names += _names(c)
    return names


def _function(fn: types.FunctionType, out: list, seen: set) -> None:
    if id(fn) in seen:  # a function met before (recursion): named, not walked again
        out.append(("again", fn.__module__, fn.__qualname__))
        return
    seen.add(id(fn))
    out.append(("function", fn.__module__, fn.__qualname__))
    _code(fn.__code__, out, seen)
    _value(fn.__defaults__, out, seen)
    for k in sorted(fn.__kwdefaults__ or {}):
        out.append(("kwdefault", k))
        _value(fn.__kwdefaults__[k], out, seen)
    for k in sorted(fn.__dict__):
        out.append(("attribute", k))
        _value(fn.__dict__[k], out, seen)
    for cell in fn.__closure__ or ():
        _value(cell.cell_contents, out, seen)
    g = fn.__globals__
    for name in sorted(set(_names(fn.__code__))):
        if name in g:
            out.append(("global", name))
            _value(g[name], out, seen)


def _value(v, out: list, seen: set) -> None:
    from numba.core.dispatcher import Dispatcher

    if v is None or isinstance(v, (bool, int, float, complex, str, bytes)):
        out.append((type(v).__name__, v))
    elif isinstance(v, np.generic):
        out.append(("np", v.dtype.str, v.tobytes()))
    elif isinstance(v, tuple):
        out.append(("tuple", len(v)))
        for x in v:
            _value(x, out, seen)
    elif isinstance(v, np.ndarray):
        out.append(("array", v.dtype.str, v.shape,
                    hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest()))
    elif isinstance(v, (set, frozenset)):  # (fastmath flags): in a fixed order
        out.append(("set", sorted(repr(x) for x in v)))
    elif isinstance(v, dict) and all(isinstance(k, str) for k in v):  # (options)
        out.append(("dict", len(v)))
        for k in sorted(v):
            out.append(("key", k))
            _value(v[k], out, seen)
    elif isinstance(v, Dispatcher):
        out.append(("dispatcher", str(v._uuid), v._can_compile))
        for options in (v.targetoptions, v.locals or {}):
            for k in sorted(options):
                out.append(("option", k))
                _value(options[k], out, seen)
        _function(v.py_func, out, seen)
    elif isinstance(v, types.FunctionType):
        _function(v, out, seen)
    elif isinstance(v, types.ModuleType):
        out.append(("module", v.__name__))
    elif isinstance(v, type):
        mod = sys.modules.get(v.__module__)
        if mod is None or getattr(mod, v.__qualname__, None) is not v:
            raise Unknown(f"class {v.__qualname__} is not importable by name")
        out.append(("class", v.__module__, v.__qualname__))
    elif isinstance(v, types.BuiltinFunctionType):
        out.append(("builtin", getattr(v, "__module__", None), v.__qualname__))
    else:
        raise Unknown(f"a {type(v).__name__} in a closure or a global")


def fingerprint(fn: types.FunctionType) -> str | None:
    """A digest of everything numba's pickle of ``fn``'s cells depends on (and more);
    None when something in them cannot be described."""
    out: list = [("numba", numba.__version__), ("python", sys.version)]
    seen: set = set()
    try:
        for cell in fn.__closure__ or ():
            _value(cell.cell_contents, out, seen)
    except Unknown:
        return None
    return hashlib.sha256(repr(out).encode()).hexdigest()


def cells_hash(cache, compute) -> str:
    """The hash of ``cache``'s closure cells in its index key: their fingerprint, or
    ``compute()`` (numba's own) when there is none."""
    fp = fingerprint(cache._py_func)
    return compute() if fp is None else fp
