"""Reading YAML that a user wrote: bounded, strict, and one clear line when wrong.

One loader for scenarios, studies, ``--set`` values and the scenario stored in
a trace. Before any value is built it refuses

- a file that is not UTF-8 text (Latin-1, UTF-16/32, binary) or larger than
  :data:`MAX_FILE_BYTES`, a directory or anything that is not a regular file;
- nesting deeper than :data:`MAX_DEPTH` levels (no ``RecursionError``);
- aliases that expand the document beyond :data:`MAX_NODES` nodes (the
  "billion laughs" bomb is refused after reading its few hundred bytes), and
  recursive aliases;
- a key given twice in one mapping (YAML would silently keep the last one);
- a plain scalar that YAML 1.1 (PyYAML) reads as something other than what it looks
  like: ``on``/``off``/``yes``/``no`` (booleans there, texts in YAML 1.2), a
  sexagesimal ``1:30`` (90) and a leading-zero ``030`` (the octal 24); and an integer
  beyond the range of a double (a 400-digit one). Each is refused with what it would
  have been read as; quoted, it is a text.
"""
from __future__ import annotations

import math
import re
import sys
from pathlib import Path
from typing import Any

import yaml

from ..guard.messages import InputError, brief, clip
from ..guard.targets import TargetError, check_input

#: largest YAML file read (a scenario is ~2 kB, the largest study ~20 kB)
MAX_FILE_BYTES = 4 * 1024 * 1024
#: deepest nesting of mappings and lists (a scenario uses 4)
MAX_DEPTH = 64
#: nodes of the document with every alias expanded (a scenario has ~150)
MAX_NODES = 200_000


class YamlError(InputError):
    """The text is not acceptable YAML; ``str()`` says where and why (one line)."""


class _Refused(yaml.YAMLError):
    """A limit of this loader (depth, aliases, duplicate key): never read as plain text."""

    def __init__(self, problem: str, mark=None):
        super().__init__(problem)
        self.problem = problem
        self.problem_mark = mark


_SEXAGESIMAL = re.compile(r"^[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+(?:\.[0-9_]*)?$")
_LEADING_ZERO = re.compile(r"^[-+]?0[0-9_]+$")
_TAG = "tag:yaml.org,2002:"
_CHECKED = {_TAG + t for t in ("bool", "int", "float", "str")}


def ambiguous(node: yaml.ScalarNode, value: Any) -> str | None:
    """Why a plain scalar is refused (what YAML 1.1 read it as), or None when it is fine."""
    text = node.value
    tag = node.tag.removeprefix(_TAG)
    if tag == "bool" and text.lower() not in ("true", "false"):
        return (f"{text} is read as the boolean {str(value).lower()} (YAML 1.1; a text in "
                f"YAML 1.2): write true or false for a switch, a number as digits, or "
                f"quote a text ('{text}')")
    if tag in ("int", "float") and _SEXAGESIMAL.match(text):
        return (f"{text} is read as the number {value:g} (YAML 1.1 reads a:b as base 60): "
                f"write the number itself, or quote a text ('{text}')")
    if tag in ("int", "str") and _LEADING_ZERO.match(text):
        plain = text.replace("_", "").lstrip("+-").lstrip("0") or "0"
        read = f"the octal number {value}" if tag == "int" else "a text"
        return (f"{text} is read as {read} (YAML 1.1; {plain} in YAML 1.2): write it "
                f"without the leading zero, or quote a text ('{text}')")
    if tag == "int" and isinstance(value, int) and abs(value) > sys.float_info.max:
        return (f"an integer of {len(str(abs(value)))} digits is beyond the range of a "
                f"number (about {sys.float_info.max:.3g})")
    return None


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader with depth, alias-expansion and duplicate-key checks."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0
        self._size: dict[int, int] = {}  # id(node) -> nodes with aliases expanded
        self._aliases = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            node = self.anchors.get(event.anchor)
            self._aliases += 1
            if node is not None and id(node) not in self._size:
                raise _Refused(f"the alias *{clip(event.anchor, 40)} refers to the node that "
                               "contains it (a recursive alias)", event.start_mark)
            return super().compose_node(parent, index)
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise _Refused(f"nesting deeper than {MAX_DEPTH} levels",
                           self.peek_event().start_mark)
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        if isinstance(node, yaml.ScalarNode) and node.style is None and node.tag in _CHECKED:
            why = ambiguous(node, self.construct_object(node))
            if why:
                raise _Refused(why, node.start_mark)
        if isinstance(node, yaml.SequenceNode):
            size = 1 + sum(self._size.get(id(c), 1) for c in node.value)
        elif isinstance(node, yaml.MappingNode):
            size = 1 + sum(self._size.get(id(k), 1) + self._size.get(id(v), 1)
                           for k, v in node.value)
        else:
            size = 1
        if size > MAX_NODES:
            raise _Refused(f"aliases expand this document beyond {MAX_NODES:,} values "
                           "(an alias bomb?); write the values out" if self._aliases else
                           f"more than {MAX_NODES:,} values in one document",
                           node.start_mark)
        self._size[id(node)] = size
        return node

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge" or not isinstance(
                        key_node, yaml.ScalarNode):
                    continue
                key = self.construct_object(key_node)
                try:
                    first = seen.setdefault(key, key_node)
                except TypeError:
                    continue
                if first is not key_node:
                    raise _Refused(f"duplicate key {brief(key, 60)} (first at line "
                                   f"{first.start_mark.line + 1}); give each key once",
                                   key_node.start_mark)
        return super().construct_mapping(node, deep=deep)


def first_non_finite(value: Any, path: str = "") -> tuple[str, float] | None:
    """(dotted path, value) of the first infinite or NaN number in a parsed document."""
    if isinstance(value, float) and not math.isfinite(value):
        return path, value
    items = (value.items() if isinstance(value, dict) else
             enumerate(value) if isinstance(value, list) else ())
    for k, v in items:
        sub = f"{path}[{k}]" if isinstance(k, int) else (f"{path}.{k}" if path else str(k))
        hit = first_non_finite(v, sub)
        if hit:
            return hit
    return None


def _where(exc: yaml.YAMLError) -> str:
    mark = getattr(exc, "problem_mark", None)
    return f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""


def parse(text: str, source: str | None = None) -> Any:
    """YAML text -> Python value, with this module's limits; :class:`YamlError` if wrong."""
    pre = f"{source}: " if source else ""
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except _Refused as exc:
        raise YamlError(f"{pre}refused{_where(exc)}: {exc.problem}") from None
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or str(exc)
        raise YamlError(f"{pre}not valid YAML{_where(exc)}: {clip(problem, 200)}") from None
    except RecursionError:
        raise YamlError(f"{pre}refused: nested too deeply") from None
    except (ValueError, TypeError, OverflowError) as exc:  # e.g. an int of 5000 digits
        raise YamlError(f"{pre}not valid YAML: {clip(exc, 200)}") from None


def parse_value(text: str) -> Any:
    """A ``--set`` value: YAML if it parses, else the text itself; limits still refuse."""
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506
    except _Refused as exc:  # (where in a one-line value: only when it is not the start)
        mark = getattr(exc, "problem_mark", None)
        where = _where(exc) if mark is not None and (mark.line or mark.column) else ""
        raise YamlError(f"refused{where}: {exc.problem}") from None
    except yaml.YAMLError:
        return text
    except (RecursionError, ValueError, TypeError, OverflowError):
        raise YamlError(f"cannot read the value {brief(text)}") from None


_BOMS = ((b"\xff\xfe\x00\x00", "UTF-32"), (b"\x00\x00\xfe\xff", "UTF-32"),
         (b"\xff\xfe", "UTF-16"), (b"\xfe\xff", "UTF-16"))


def decode(data: bytes, source: str) -> str:
    """Bytes of a text file -> str; refuses anything but UTF-8 text (a UTF-8 BOM is fine)."""
    for bom, name in _BOMS:
        if data.startswith(bom):
            raise YamlError(f"{source}: the file is {name} text; save it as UTF-8")
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    if b"\x00" in data[:65536]:
        raise YamlError(f"{source}: a binary file (or UTF-16 without a byte-order mark), "
                        "not YAML text; expected a UTF-8 text file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        col = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise YamlError(f"{source}: not UTF-8 text (byte 0x{data[exc.start]:02X} at line "
                        f"{line}, column {col}); save the file as UTF-8") from None


def read_text(path: str | Path, what: str = "file") -> str:
    """A user's text file, refused unless it is a regular, readable, UTF-8 file of at most
    :data:`MAX_FILE_BYTES`."""
    p = Path(path)
    src = str(p)
    if "\x00" in src:  # the OS refuses such a name (ValueError, not OSError)
        raise YamlError(f"{src!r}: not a usable path for a {what} (it contains a NUL byte)")
    try:
        st = check_input(p, what)
    except TargetError as exc:
        raise YamlError(str(exc)) from None
    if st.st_size > MAX_FILE_BYTES:
        raise YamlError(f"{src}: {st.st_size:,} bytes is too large for a {what} (at most "
                        f"{MAX_FILE_BYTES:,})")
    try:
        with open(p, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise YamlError(f"{src}: cannot read: {exc.strerror}") from None
    if len(data) > MAX_FILE_BYTES:
        raise YamlError(f"{src}: too large for a {what} (more than {MAX_FILE_BYTES:,} bytes)")
    return decode(data, src)


def load_file(path: str | Path, what: str = "file") -> Any:
    """Read and parse a user's YAML file with every check of this module."""
    return parse(read_text(path, what), source=str(path))
