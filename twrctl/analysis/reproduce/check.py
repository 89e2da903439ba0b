"""The items of a run compared with the committed files (:mod:`.compare`'s rules)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .compare import (ANGLE_TOL_DEG, Cell, Difference, csv_cells, differences, roa_cells,
                      study_cells)
from .manifest import Item, Manifest, output_path


@dataclass
class CheckResult:
    differences: list[Difference] = field(default_factory=list)
    compared: int = 0  # cells compared
    items: list[str] = field(default_factory=list)  # the items compared
    not_compared: list[str] = field(default_factory=list)  # rendered from the others

    @property
    def ok(self) -> bool:
        return not self.differences


def compared_file(item: Item) -> str | None:
    """The output ``--check`` compares (None: the item is rendered from the others)."""
    if item.kind in ("study", "roa"):
        return item.outputs[0]
    if item.kind == "soft-limits" and item.check is not None:
        return item.check.file
    return None


def item_cells(item: Item, path: Path) -> list[Cell]:
    """An item's compared file as cells."""
    if item.kind == "study":
        return study_cells(path, item.name)
    if item.kind == "roa":
        return roa_cells(path, item.name)
    c = item.check
    return csv_cells(path, item.name, c.key, c.angles, c.exact)


def check(manifest: Manifest, items: list[Item], computed_dir: Path,
          tol: float = ANGLE_TOL_DEG) -> CheckResult:
    """Compare each item's outputs in ``computed_dir`` with the committed ones."""
    res = CheckResult()
    for it in items:
        rel = compared_file(it)
        if rel is None:
            res.not_compared.append(it.name)
            continue
        res.items.append(it.name)
        committed = manifest.committed(rel)
        computed = output_path(rel, computed_dir)
        if not committed.exists():
            res.differences.append(Difference(it.name, "", "", rel, "no committed file",
                                              "written"))
            continue
        old = item_cells(it, committed)
        res.compared += len(old)
        res.differences += differences(old, item_cells(it, computed), tol)
    return res

