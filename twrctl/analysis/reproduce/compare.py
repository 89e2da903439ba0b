"""``twrctl reproduce --check``: the recomputed outputs against the committed ones, cell by
cell.

Each item's main output is read into :class:`Cell` values (one per table cell and
quantity) by its kind's reader; two such sets are compared cell by cell:

* angles (a study's maximum angle, its first failing angle, the soft limits' degree
  columns) within :data:`ANGLE_TOL_DEG`; a committed cell that is a range ``a .. b``
  (rounding-decided) holds every computed value, or range, inside ``[a - tol, b + tol]``;
* verdicts, statuses and other text exactly;
* other numbers (a metric of one simulation) as printed, at the table's digits.

The Markdown pages, pictures and the provenance page are rendered from the same data
and are not compared. Plain data in, plain data out: nothing here computes a cell.
"""
from __future__ import annotations

import csv
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Union

#: how far a recomputed angle may lie from the committed one [deg]
ANGLE_TOL_DEG = 0.05

Value = Union[None, float, tuple, str]  # tuple: a range (lo, hi)
_RANGE = re.compile(r"^\s*\[?\s*([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)\s*(?:\.\.|–|,|to)\s*"
                    r"([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)\s*\]?\s*$")
_NONE = ("", "-", "—", "none", "None", "nan", "NaN")


@dataclass(frozen=True)
class Cell:
    """One compared quantity of one table cell."""

    table: str
    row: str
    column: str
    what: str  # value, status, first failing angle, verdict, ...
    value: Value
    kind: str = "angle"  # angle | exact | printed:<digits>


@dataclass(frozen=True)
class Difference:
    table: str
    row: str
    column: str
    what: str
    committed: str
    computed: str

    def line(self) -> str:
        where = "".join(f", {k} {v!r}" for k, v in (("row", self.row),
                                                     ("column", self.column)) if v)
        return (f"{self.table}{where}, {self.what}: committed {self.committed}, "
                f"computed {self.computed}")


def parse_value(text) -> Value:
    """A cell as written: None (empty, '-', NaN), a number, a range ``a .. b`` (also
    ``a–b``, ``[a, b]``) or other text."""
    if text is None:
        return None
    if isinstance(text, (list, tuple)) and len(text) == 2:
        return (float(text[0]), float(text[1]))
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        return None if math.isnan(text) else float(text)
    s = str(text).strip()
    if s in _NONE:
        return None
    try:
        return float(s)
    except ValueError:
        pass
    m = _RANGE.match(s)
    if m:
        lo, hi = sorted((float(m.group(1)), float(m.group(2))))
        return (lo, hi)
    return s


def shown(v: Value) -> str:
    if v is None:
        return "none"
    if isinstance(v, tuple):
        return f"{v[0]:g} .. {v[1]:g}"
    if isinstance(v, float):
        return f"{v:g}"
    return repr(v)


def _interval(v: Value) -> tuple[float, float] | None:
    if isinstance(v, tuple):
        return v
    if isinstance(v, float):
        return (v, v)
    return None


def same(committed: Value, computed: Value, kind: str, tol: float = ANGLE_TOL_DEG) -> bool:
    """Whether a recomputed cell agrees with the committed one (see the module's rules)."""
    if committed is None or computed is None:
        return committed is None and computed is None
    if kind == "angle":
        c, d = _interval(committed), _interval(computed)
        if c is None or d is None:
            return committed == computed  # text on either side: as text
        eps = 1e-9
        return c[0] - tol - eps <= d[0] and d[1] <= c[1] + tol + eps
    if kind.startswith("printed:"):
        digits = int(kind.split(":")[1])
        if isinstance(committed, float) and isinstance(computed, float):
            return f"{committed:.{digits}f}" == f"{computed:.{digits}f}"
    return committed == computed


def differences(committed: list[Cell], computed: list[Cell],
                tol: float = ANGLE_TOL_DEG) -> list[Difference]:
    """Every cell that differs, or is on one side only, in the committed order."""
    key = lambda c: (c.table, c.row, c.column, c.what)  # noqa: E731
    new = {key(c): c for c in computed}
    out = []
    for c in committed:
        d = new.pop(key(c), None)
        if d is None:
            out.append(Difference(c.table, c.row, c.column, c.what, shown(c.value),
                                  "no such cell"))
        elif not same(c.value, d.value, c.kind, tol):
            out.append(Difference(c.table, c.row, c.column, c.what, shown(c.value),
                                  shown(d.value)))
    for d in new.values():
        out.append(Difference(d.table, d.row, d.column, d.what, "no such cell",
                              shown(d.value)))
    return out


# ------------------------------------------------------------------ readers

def _text(v) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


@dataclass(frozen=True)
class StudyLayout:
    """How a study file's cells are named: its axes, which one is the column, what the
    values are."""

    labels: list[list[str]]
    units: list[str]
    column: int | None
    kind: str  # max_angle | simulate
    value_kind: str  # angle | printed:<digits>

    def where(self, labels) -> tuple[str, str]:
        """(row, column) of the cell with these labels."""
        row = ", ".join(f"{lab} {self.units[a]}".strip() for a, lab in enumerate(labels)
                        if a != self.column) or "-"
        col = "" if self.column is None else \
            f"{labels[self.column]} {self.units[self.column]}".strip()
        return row, col


def study_layout(f) -> StudyLayout:
    """The layout of an open study file (:mod:`twrctl.io.hdf5.study`)."""
    import yaml

    axes = [f["axes"][str(i)] for i in range(len(f["axes"]))]
    names = [_text(a.attrs["name"]) for a in axes]
    spec = yaml.safe_load(_text(f.attrs["study"]))
    table = spec.get("table") or {}
    col_name = table.get("columns") or (names[-1] if len(names) > 1 else None)
    value_units = _text(f["value"].attrs.get("units", ""))
    return StudyLayout([[_text(x) for x in a["labels"][()]] for a in axes],
                       [_text(a.attrs["units"]) for a in axes],
                       names.index(col_name) if col_name in names else None,
                       (spec.get("compute") or {}).get("kind", "max_angle"),
                       "angle" if value_units == "deg" else
                       f"printed:{int(table.get('digits', 1))}")


def record_cells(layout: StudyLayout, table: str, labels, rec: dict,
                 value: float | None = None) -> list[Cell]:
    """One study cell's record as the compared cells: status, value (``value``: the
    file's value dataset, else the record's; a record with ``value_range: [lo, hi]``
    is a range), and for a maximum-angle search the first failing angle and its
    verdict; for one simulation its verdict."""
    row, column = layout.where(labels)
    if value is None or (isinstance(value, float) and math.isnan(value)):
        value = rec.get("value") if rec.get("status") == "ok" else None
    val = rec.get("value_range") or value
    cells = [("status", rec.get("status"), "exact"), ("value", parse_value(val),
                                                      layout.value_kind)]
    if layout.kind == "max_angle":
        first = rec.get("first_unstable_deg")
        how = next((o for a, o in rec.get("trials", []) if first is not None
                    and abs(a - first) < 1e-9), None)
        cells += [("first failing angle", parse_value(first), "angle"),
                  ("verdict at the first failing angle", how, "exact")]
    else:
        cells.append(("verdict", rec.get("verdict"), "exact"))
    return [Cell(table, row, column, what, v, k) for what, v, k in cells]


def study_records(path: Path) -> dict[tuple, dict]:
    """A committed study file's records by their cells' labels."""
    import h5py
    import numpy as np

    with h5py.File(path, "r") as f:
        axes = [f["axes"][str(i)] for i in range(len(f["axes"]))]
        labels = [[_text(x) for x in a["labels"][()]] for a in axes]
        recs = [json.loads(_text(r)) or {} for r in np.asarray(f["record"][()]).ravel()]
    return {tuple(labels[a][i] for a, i in enumerate(idx)): rec
            for rec, idx in zip(recs, np.ndindex(*[len(x) for x in labels]))}


def study_cells(path: Path, table: str) -> list[Cell]:
    """A study's HDF5 file as cells (:func:`record_cells` of each cell's record)."""
    import h5py
    import numpy as np

    with h5py.File(path, "r") as f:
        layout = study_layout(f)
        records = [json.loads(_text(x)) or {} for x in np.asarray(f["record"][()]).ravel()]
        values = np.asarray(f["value"][()], float).ravel()
    out: list[Cell] = []
    for rec, v, idx in zip(records, values, np.ndindex(*[len(x) for x in layout.labels])):
        labs = [layout.labels[a][i] for a, i in enumerate(idx)]
        out += record_cells(layout, table, labs, rec, float(v))
    return out


def roa_cells(path: Path, table: str) -> list[Cell]:
    """A region-of-attraction file (:mod:`twrctl.io.hdf5.roa`) as cells: every map's
    verdict per (pitch rate, pitch), and the grid."""
    import h5py
    import numpy as np

    with h5py.File(path, "r") as f:
        codes = {int(k): v for k, v in json.loads(_text(f.attrs["codes"])).items()}
        pitch = np.asarray(f["pitch_deg"][()], float)
        rate = np.asarray(f["rate_deg_s"][()], float)
        out = [Cell(table, "grid", "pitch", "values", " ".join(f"{p:g}" for p in pitch),
                    "exact"),
               Cell(table, "grid", "rate", "values", " ".join(f"{r:g}" for r in rate),
                    "exact")]
        for k in sorted(f["maps"], key=int):
            g = f["maps"][k]
            name = _text(g.attrs["name"])
            v = np.asarray(g["verdict"][()])
            for i, r in enumerate(rate):
                for j, p in enumerate(pitch):
                    out.append(Cell(f"{table}: {name}", f"rate {r:g} deg/s",
                                    f"pitch {p:g} deg", "verdict",
                                    codes.get(int(v[i, j]), str(v[i, j])), "exact"))
    return out


def csv_cells(path: Path, table: str, key: list[str], angles: list[str],
              exact: list[str]) -> list[Cell]:
    """A CSV's rows as cells: rows named by their ``key`` columns; ``angles`` and
    ``exact`` columns compared (see the module), the others not."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    out = []
    for r in rows:
        row = ", ".join(r.get(k, "") for k in key)
        for c in angles:
            out.append(Cell(table, row, c, "value", parse_value(r.get(c)), "angle"))
        for c in exact:
            out.append(Cell(table, row, c, "value", (r.get(c) or "").strip() or None,
                            "exact"))
    return out
