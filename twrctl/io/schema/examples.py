"""The packaged examples: the repository's ``scenarios/`` and ``studies/``, shipped
in the wheel as ``twrctl/examples/``, and the ``example:NAME`` names that reach them.

A name is the file's path under ``scenarios/`` or ``studies/`` without ``.yaml``
(``thesis/twr-ev3-freezing-A``, ``table-6-1``, ``roa/ev3-lqr``), or a file name alone
when only one example has it (``twr-ev3-lqr-hard-8v3``); ``scenarios/...`` or
``studies/...`` in front picks one of two examples with the same name. Every command
and :func:`twrctl.load_scenario` take ``example:NAME`` wherever they take a file.

In a source checkout (or an editable install) the examples are the checkout's own
folders; in an installed wheel, the copy in the package.
"""
from __future__ import annotations

import difflib
from dataclasses import dataclass
from pathlib import Path

from ..guard.atomic import write_bytes
from ..guard.messages import InputError

#: what marks a packaged example's name on the command line or in the API
PREFIX = "example:"
#: the example folders, in the order names are looked up
FOLDERS = ("scenarios", "studies")


@dataclass(frozen=True)
class Example:
    """One packaged example file."""

    folder: str  # "scenarios" or "studies"
    name: str  # path under the folder, without .yaml ("thesis/twr-ev3-freezing-A")
    path: Path

    @property
    def kind(self) -> str:
        """``scenario``, ``study`` (a file with ``axes:``) or ``base`` (a study's base)."""
        if self.folder == "scenarios":
            return "scenario"
        head = self.path.read_text(encoding="utf-8")
        if "\naxes:" in head:
            return "study"
        return "base" if self.name.startswith("bases/") else "scenario"

    @property
    def title(self) -> str:
        """The file's ``name:`` field (one line), or '' without one."""
        for raw in self.path.read_text(encoding="utf-8").splitlines():
            if raw.startswith("name:"):
                return raw[5:].split(" #")[0].strip().strip("'\"")
        return ""


def root() -> Path:
    """The folder holding ``scenarios/`` and ``studies/``: the package's copy when it has
    one (an installed wheel), else the source checkout's."""
    package = Path(__file__).resolve().parents[2]
    packaged = package / "examples"
    if (packaged / "scenarios").is_dir():
        return packaged
    return package.parent


def catalogue() -> list[Example]:
    """Every packaged example, scenarios first, each folder sorted by name."""
    base = root()
    out = []
    for folder in FOLDERS:
        top = base / folder
        for path in sorted(top.rglob("*.yaml")) if top.is_dir() else []:
            out.append(Example(folder, path.relative_to(top).with_suffix("").as_posix(), path))
    return out


def find(name: str) -> Example:
    """The example ``name`` names (with or without ``example:`` and ``.yaml``).

    Raises
    ------
    InputError
        No example or more than one has that name (the message names the closest
        ones, or the ways to tell them apart).
    """
    given = name
    name = name.removeprefix(PREFIX).strip().removesuffix(".yaml").removeprefix("./")
    known = catalogue()
    folder = None
    for f in FOLDERS:
        if name.startswith(f + "/"):
            folder, name = f, name[len(f) + 1:]
    pool = [e for e in known if folder in (None, e.folder)]
    hits = [e for e in pool if e.name == name] or [
        e for e in pool if e.name.rsplit("/", 1)[-1] == name]
    if len(hits) == 1:
        return hits[0]
    if hits:
        names = [e.name for e in known]
        options = ", ".join(PREFIX + (e.name if names.count(e.name) == 1
                                      else f"{e.folder}/{e.name}") for e in hits)
        raise InputError(f"{given}: more than one packaged example has that name: give "
                         f"one of {options}")
    close = difflib.get_close_matches(name, [e.name for e in pool], n=3, cutoff=0.5)
    hint = f" (did you mean {', '.join(PREFIX + c for c in close)}?)" if close else ""
    raise InputError(f"{given}: no packaged example of that name{hint}; "
                     "`twrctl examples` lists them")


def resolve(value: str) -> str:
    """``value`` itself, or the path of the packaged example an ``example:NAME`` names."""
    if isinstance(value, str) and value.startswith(PREFIX):
        return str(find(value).path)
    return value


def copy_to(target: Path) -> list[Path]:
    """Copy ``scenarios/`` and ``studies/`` into ``target`` (made if missing), keeping
    their folders (a study's ``base:`` is relative to it); the files written.

    Nothing is copied when any file would be replaced (the message names the first).
    """
    target = Path(target)
    if target.exists() and not target.is_dir():
        raise InputError(f"{target}: not a folder")
    base = root()
    files = [p for f in FOLDERS for p in sorted((base / f).rglob("*.yaml"))]
    clash = next((p for p in files if (target / p.relative_to(base)).exists()), None)
    if clash is not None:
        raise InputError(f"{target / clash.relative_to(base)}: already exists (nothing "
                         "copied; copy into an empty folder)")
    written = []
    for src in files:
        dst = target / src.relative_to(base)
        dst.parent.mkdir(parents=True, exist_ok=True)
        write_bytes(dst, src.read_bytes())  # each file whole or absent
        written.append(dst)
    return written
