"""A rotating sample of committed cells, recomputed without any cache (CI, every run).

Every committed study cell and map cell is a candidate, with its cost: the compute
time its committed record says (a map cell: a fixed estimate); so is every bracket of
every committed soft-limits row (:mod:`.soft_check`: each stop probe's, the hold
limit's), its cost a multiple of its cell's committed table search. The candidates, in an
order fixed by a hash of their names, are packed into chunks of at most ``budget_s``
seconds; run ``k`` recomputes chunk ``k mod chunks``, where ``k`` is the rotation key
(the commit count of the checkout, so each commit takes the next chunk and every cell
is recomputed within ``chunks`` commits). A cell costlier than the budget alone is
never sampled and is reported (:func:`plan`'s ``too_slow``).

Each sampled cell is computed directly (:func:`~twrctl.analysis.study.compute_cell`,
:func:`~twrctl.analysis.roa.roa_block`), reading and writing no cell cache, and
compared with the committed cell by :mod:`.compare`'s rules.
"""
from __future__ import annotations

import hashlib
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from .compare import Cell, Difference, differences, study_records
from .manifest import Manifest

#: wall seconds of one region-of-attraction cell (a 10 s run to its verdict) here
ROA_CELL_S = 0.3
#: cost of a cell whose record has no compute time (an error, a skipped cell)
SMALL_S = 0.1


@dataclass(frozen=True)
class Candidate:
    item: str
    name: str  # "table-6-1: Freezing, soft, Model A | 8.3 V"
    cost_s: float
    kind: str  # study | roa | soft
    where: tuple  # study: the cell's labels; roa: (map index, rate index, pitch index);
    # soft: (table, cell, bracket) of a soft-limits row


@dataclass
class Plan:
    chunks: list[list[Candidate]]
    key: int
    budget_s: float
    too_slow: list[Candidate] = field(default_factory=list)

    @property
    def chosen(self) -> list[Candidate]:
        return self.chunks[self.key % len(self.chunks)] if self.chunks else []

    @property
    def index(self) -> int:
        return self.key % len(self.chunks) if self.chunks else 0


def rotation_key(root: Path, override: str | None = None) -> int:
    """``override`` (an integer), else the checkout's commit count, else days since
    1970 (no git)."""
    if override:
        return int(override)
    try:
        out = subprocess.run(["git", "rev-list", "--count", "HEAD"], cwd=root,
                             capture_output=True, text=True, timeout=30, check=True)
        return int(out.stdout.strip())
    except (OSError, ValueError, subprocess.SubprocessError):
        return int(time.time() // 86400)


def _text(v) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


def candidates(manifest: Manifest) -> list[Candidate]:
    """Every committed study and map cell and soft-limits row, with its cost."""
    import h5py

    out: list[Candidate] = []
    records: dict[tuple, dict] = {}  # (study item, labels) -> committed record
    for it in manifest.items:
        path = manifest.committed(it.outputs[0])
        if it.kind == "soft-limits":
            out += _soft_candidates(manifest, it, records)
            continue
        if it.kind not in ("study", "roa") or not path.exists():
            continue
        if it.kind == "study":
            for labs, rec in study_records(path).items():
                records[(it.name, labs)] = rec
                if rec.get("status") == "skipped":
                    continue
                out.append(Candidate(it.name, f"{it.name}: {' | '.join(labs)}",
                                     float(rec.get("elapsed_s") or SMALL_S), "study", labs))
            continue
        with h5py.File(path, "r") as f:  # a map's cells
            pitch, rate = f["pitch_deg"][()], f["rate_deg_s"][()]
            for k in sorted(f["maps"], key=int):
                name = _text(f["maps"][k].attrs["name"])
                for i, r in enumerate(rate):
                    for j, p in enumerate(pitch):
                        out.append(Candidate(it.name, f"{it.name}: {name} | rate {r:g} "
                                             f"deg/s | pitch {p:g} deg", ROA_CELL_S,
                                             "roa", (int(k), i, j)))
    return out


def _table_item(table: str) -> str:
    return "table-" + table.replace(".", "-")  # "6.1" -> "table-6-1"


def _ending(rec: dict | None) -> str | None:
    """A maximum-angle record's verdict at its first failing angle."""
    first = (rec or {}).get("first_unstable_deg")
    return next((o for a, o in (rec or {}).get("trials", []) if first is not None
                 and abs(a - first) < 1e-9), None)


def _soft_candidates(manifest: Manifest, item, records: dict) -> list[Candidate]:
    """Every bracket of every committed soft-limits row (:mod:`.soft_check`), its cost
    from the committed table search of its cell (the soft-limits item follows the
    tables in the manifest)."""
    from .soft_check import part_cost, parts, read_rows
    if item.check is None or not manifest.committed(item.check.file).exists():
        return []
    out = []
    for row in read_rows(manifest.committed(item.check.file)):
        # (the CSV names a cell by its labels joined, as soft_limits.rows writes it)
        rec = next((r for (name, labs), r in records.items() if name ==
                    _table_item(row.table) and ", ".join(labs) == row.cell), None)
        out += [Candidate(item.name, f"{item.name}: {row.table} | {row.cell} | {part}",
                          part_cost(part, rec), "soft", (row.table, row.cell, part))
                for part in parts()]
    return out


def plan(manifest: Manifest, budget_s: float, key: int) -> Plan:
    """The candidates packed into chunks of at most ``budget_s``; chunk ``key mod n``."""
    order = sorted(candidates(manifest),
                   key=lambda c: hashlib.sha256(c.name.encode()).hexdigest())
    chunks: list[list[Candidate]] = []
    room: list[float] = []
    slow = []
    for c in order:
        if c.cost_s > budget_s:
            slow.append(c)
            continue
        for k, left in enumerate(room):  # first fit: every chunk as full as it gets
            if c.cost_s <= left:
                chunks[k].append(c)
                room[k] -= c.cost_s
                break
        else:
            chunks.append([c])
            room.append(budget_s - c.cost_s)
    return Plan(chunks, key, budget_s, slow)


def _study_cell(manifest: Manifest, item: str, labels: tuple, cache: dict):
    from ..study import load_study

    if item not in cache:
        it = manifest.item(item)
        cache[item] = {c.labels: c for c in load_study(manifest.source(it.sources[0])).cells}
    return cache[item].get(labels)


def _roa_problem(manifest: Manifest, item: str, k: int, cache: dict):
    """The problem of map ``k`` of a recipe item, from the recipe and scenario files."""
    from ...io.schema.scenario import load
    from ...sim.setup import problem_from_scenario
    from ..roa import load_recipe

    if (item, k) not in cache:
        path = manifest.source(manifest.item(item).sources[0])
        rec = load_recipe(path)
        f = path.parent / ([rec.scenario] + ([rec.compare] if rec.compare else []))[k]
        cache[(item, k)] = problem_from_scenario(load(f, rec.set), source=str(f))
    return cache[(item, k)]


def recompute(manifest: Manifest, chosen: list[Candidate],
              log=lambda s: None) -> tuple[list[Difference], int]:
    """Recompute the chosen cells (no cell cache) and compare each with the committed
    file; (differences, compared cells)."""
    import h5py

    from .compare import record_cells, roa_cells, study_cells, study_layout
    from ..roa import NAMES, roa_block
    from ..study import compute_cell
    from ..study.run import error_record
    diffs: list[Difference] = []
    compared = 0
    studies: dict = {}
    committed: dict = {}
    for c in chosen:
        it = manifest.item(c.item)
        path = manifest.committed(it.outputs[0])
        t0 = time.perf_counter()
        if c.kind == "soft":
            found, n = _soft_row(manifest, c, studies)
            compared += n
            diffs += found
            log(f"{c.name}: {'differs' if found else 'same'} ({n} runs and checks, "
                f"{time.perf_counter() - t0:.1f} s, estimated {c.cost_s:.1f} s)")
            continue
        if c.item not in committed:
            committed[c.item] = (study_cells if c.kind == "study" else roa_cells)(path, c.item)
        if c.kind == "study":
            cell = _study_cell(manifest, c.item, c.where, studies)
            if cell is None:
                diffs.append(Difference(c.item, " | ".join(c.where), "", "cell",
                                        "committed", "not in the study file any more"))
                continue
            rec = (error_record(cell.error) if cell.error else
                   compute_cell(cell.resolved, cell.compute))
            with h5py.File(path, "r") as f:
                mine = record_cells(study_layout(f), c.item, c.where, rec)
        else:
            k, i, j = c.where
            with h5py.File(path, "r") as f:
                name = _text(f["maps"][str(k)].attrs["name"])
                p, r = float(f["pitch_deg"][j]), float(f["rate_deg_s"][i])
            prob = _roa_problem(manifest, c.item, k, studies)
            code = roa_block(prob, [(p, r)])["cells"][0][0]
            mine = [Cell(f"{c.item}: {name}", f"rate {r:g} deg/s", f"pitch {p:g} deg",
                         "verdict", NAMES.get(code, str(code)), "exact")]
        theirs = [x for x in committed[c.item] if (x.table, x.row, x.column) in
                  {(m.table, m.row, m.column) for m in mine}]
        compared += len(theirs)
        found = differences(theirs, mine)
        diffs += found
        log(f"{c.name}: {'differs' if found else 'same'} ({time.perf_counter() - t0:.1f} s, "
            f"committed {c.cost_s:.1f} s)")
    return diffs, compared



def _soft_row(manifest: Manifest, c: Candidate, memo: dict) -> tuple[list[Difference], int]:
    """A committed soft-limits row checked at its brackets (:func:`.soft_check.check_row`);
    (differences, runs and checks made). ``memo`` keeps the rows, the cells and the runs
    for the next rows."""
    from ..soft_limits import PROBES
    from .soft_check import Runs, check_row, read_rows, soft_row_cells
    it = manifest.item(c.item)
    if ("soft", it.name) not in memo:
        memo[("soft", it.name)] = (
            {(r.table, r.cell): r for r in read_rows(manifest.committed(it.check.file))},
            soft_row_cells([str(manifest.source(s)) for s in it.sources]), Runs())
    rows, cells, runs = memo[("soft", it.name)]
    row, cell = rows.get(c.where[:2]), cells.get(c.where[:2])
    if row is None or cell is None:
        return [Difference(it.name, ", ".join(c.where[:2]), "", "row", "committed" if row else
                           "no committed row", "not a soft cell of the studies any more"
                           if cell is None else "computed")], 0
    table = _table_item(row.table)
    ending = None
    if table in manifest.names():  # the committed table's verdict at its first failure
        if ("records", table) not in memo:
            memo[("records", table)] = study_records(
                manifest.committed(manifest.item(table).outputs[0]))
        ending = _ending(memo[("records", table)].get(tuple(cell.labels)))
    n0 = runs.count
    found = check_row(row, cell, runs, ending, PROBES, only=[c.where[2]])
    return found, runs.count - n0 + 1
