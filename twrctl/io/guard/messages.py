"""User-facing error messages: one line, bounded, never markup.

Every mistake a user can fix is an :class:`InputError` (or a subclass such as
:class:`twrctl.io.schema.scenario.ScenarioError`); the command line prints ``str()`` of
it on one line and exits with code 2. Values quoted back to the user go
through :func:`brief`, so a huge value (an alias bomb, a megabyte string) is
shown as its first ~200 characters, never whole.
"""
from __future__ import annotations

import reprlib
from typing import Any

#: characters of an offending value quoted back to the user
VALUE_CHARS = 200
#: characters of a whole message line
LINE_CHARS = 600


class InputError(ValueError):
    """A mistake the user can fix (bad file, field, option or target); printed without
    a traceback, exit code 2."""


def clip(text: str, limit: int = VALUE_CHARS) -> str:
    """``text`` on one line, at most ``limit`` characters (an ellipsis says it was cut)."""
    text = " ".join(str(text).split("\n"))
    text = text.replace("\r", " ").replace("\x00", "\\x00")
    if len(text) > limit:
        return text[:limit - 1] + "…"
    return text


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxtuple, _REPR.maxdict = 3, 12, 12, 12
_REPR.maxset = _REPR.maxfrozenset = 12
_REPR.maxstring = _REPR.maxother = _REPR.maxlong = VALUE_CHARS


def brief(value: Any, limit: int = VALUE_CHARS) -> str:
    """``repr(value)`` cut to ``limit`` characters, built without ever forming the whole
    repr of a huge or deeply nested value."""
    try:
        text = _REPR.repr(value)
    except (RecursionError, ValueError):
        text = f"<a {type(value).__name__}>"
    return clip(text, limit)


def one_line(message: str) -> str:
    """The message as printed: one line of at most :data:`LINE_CHARS` characters."""
    return clip(message, LINE_CHARS)


#: how pydantic names a union member or a validator in an error's ``loc`` (not a field)
_LOC_TAGS = {"float", "int", "str", "bool", "none", "list", "dict", "tuple"}


def field_path(loc: tuple) -> str:
    """A pydantic error's ``loc`` as the dotted field path a user writes
    (``controller.Q[2]``), without pydantic's validator and union tags."""
    out = []
    for part in loc:
        if isinstance(part, int):
            out.append(f"[{part}]")
        elif part in _LOC_TAGS or "[" in str(part) or str(part).startswith("function-"):
            continue  # e.g. 'float', 'list[float]', "literal['a','b']", 'function-after[..]'
        else:
            out.append(("." if out else "") + str(part))
    return "".join(out)
