"""What ``twrctl reproduce`` regenerates, and from what: ``results/manifest.yaml``.

The manifest lists items, each one kind of computation over its source files with the
outputs it writes (paths from the repository root, all under ``results/``). Every file
git tracks under ``results/`` is an output of exactly one item, and every study file
is an item's source (``tests/test_reproduce.py``), so nothing published is left to a
command typed by hand. This module only reads and checks the file; it runs nothing.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Literal

from pydantic import Field, ValidationError, model_validator

from ...io.schema.fields import StrictModel
from ...io.guard.messages import InputError, brief
from ...io.schema.scenario import ScenarioError, explain, read_raw

#: the manifest's place in a repository
MANIFEST = PurePosixPath("results/manifest.yaml")
RESULTS = "results"
KINDS = ("study", "roa", "soft-limits", "provenance")


class CsvCheck(StrictModel):
    """How ``--check`` compares an item's CSV: rows by ``key``, ``angles`` within the
    angle tolerance (a cell ``a .. b`` is a range), ``exact`` as text; other columns are
    not compared (text that explains the compared ones)."""

    file: str
    key: list[str]
    angles: list[str] = Field(default_factory=list)
    exact: list[str] = Field(default_factory=list)


class Item(StrictModel):
    name: str
    kind: Literal["study", "roa", "soft-limits", "provenance"]
    sources: list[str] = Field(default_factory=list)
    outputs: list[str]
    check: CsvCheck | None = None

    @model_validator(mode="after")
    def _shape(self) -> "Item":
        if not self.outputs:
            raise ValueError("an item writes at least one output")
        for p in self.outputs:
            parts = PurePosixPath(p).parts
            if len(parts) < 2 or parts[0] != RESULTS or ".." in parts:
                raise ValueError(f"output {brief(p)}: expected a path under {RESULTS}/")
        if self.kind in ("study", "roa") and len(self.sources) != 1:
            raise ValueError(f"a {self.kind} item has exactly one source file")
        if self.kind == "soft-limits" and not self.sources:
            raise ValueError("a soft-limits item names the table studies it reads")
        return self


class ManifestFile(StrictModel):
    items: list[Item]

    @model_validator(mode="after")
    def _unique(self) -> "ManifestFile":
        names = [i.name for i in self.items]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"two items are named {dup[0]!r}")
        outs = [o for i in self.items for o in i.outputs]
        dup = sorted({o for o in outs if outs.count(o) > 1})
        if dup:
            raise ValueError(f"two items write {dup[0]}")
        return self


@dataclass(frozen=True)
class Manifest:
    """The manifest of the repository at ``root``."""

    root: Path
    path: Path
    items: tuple[Item, ...]

    def names(self) -> list[str]:
        return [i.name for i in self.items]

    def select(self, only: list[str] | None) -> list[Item]:
        """The items named in ``only`` (all without), in the manifest's order."""
        if not only:
            return list(self.items)
        names = [n.strip() for o in only for n in o.split(",") if n.strip()]
        unknown = [n for n in names if n not in self.names()]
        if unknown:
            raise InputError(f"--only {brief(unknown[0])}: no such item in {_shown(self.path)} "
                             f"(items: {', '.join(self.names())})")
        return [i for i in self.items if i.name in names]

    def item(self, name: str) -> Item:
        return next(i for i in self.items if i.name == name)

    def source(self, rel: str) -> Path:
        return self.root / rel

    def committed(self, rel: str) -> Path:
        """Where an output is committed (in the repository)."""
        return self.root / rel


def _shown(path: Path) -> str:
    """``path`` relative to the working folder when it is under it."""
    try:
        return Path(path).resolve().relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(path)


def output_path(rel: str, out_dir: Path) -> Path:
    """Where an output ``results/X`` goes when the results folder is ``out_dir``."""
    return Path(out_dir).joinpath(*PurePosixPath(rel).parts[1:])


def find_manifest(path: str | Path | None = None, cwd: Path | None = None) -> Path:
    """The manifest file: ``path``, else ``results/manifest.yaml`` in ``cwd``."""
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise InputError(f"--manifest {p}: no such file")
        return p
    p = Path(cwd or Path.cwd()) / MANIFEST
    if not p.is_file():
        raise InputError(f"no {MANIFEST} in {Path(cwd or Path.cwd())}: run twrctl reproduce "
                         "from the repository's root folder (or give --manifest)")
    return p


def load_manifest(path: str | Path | None = None, cwd: Path | None = None) -> Manifest:
    """Read and check the manifest (one line naming the file and field when it is wrong);
    its repository root is the folder above its ``results/``."""
    p = find_manifest(path, cwd).resolve()
    raw = read_raw(p, what="reproduce manifest")
    try:
        spec = ManifestFile.model_validate(raw)
    except ValidationError as exc:
        loc, msg = explain(exc)
        raise ScenarioError(msg, source=str(p), field=loc) from None
    root = p.parent.parent
    for it in spec.items:
        for s in it.sources:
            if not (root / s).is_file():
                raise ScenarioError(f"source {brief(s)} of item {it.name!r} does not exist",
                                    source=str(p), field="items")
    return Manifest(root, p, tuple(spec.items))
