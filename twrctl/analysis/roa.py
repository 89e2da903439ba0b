"""Region of attraction: the verdict over a grid of initial pitch and pitch rate.

Each cell is one simulation from ``(pitch, pitch rate)`` with every other
initial state as the scenario sets it (TWR: wheel angle = pitch, the thesis's
convention, unless ``initial.wheel`` gives an angle). Cells go to the executor
in blocks (coarse tasks) and are cached one by one. The boundary is given two
ways: for every pitch rate, the stabilised run of pitches around zero
(``pitch_min``/``pitch_max``), and the 0.5 contour of the stabilised indicator.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from ..io.schema.fields import StrictModel
from ..io.schema.scenario import Scenario, resolved_dict
from ..sim.result import VERDICT_CODES, Verdict
from .cache import cell_key, code_version, share
from .executors import TaskFailure, blocks

#: verdict codes stored in the map, one per :class:`Verdict` (-1: the cell could not be
#: computed)
CODES = VERDICT_CODES
ERROR = -1
NAMES = {v: str(k) for k, v in CODES.items()} | {ERROR: "error"}
_COLOUR = {Verdict.STABILISED: "#4daf4a", Verdict.NOT_SETTLED: "#ffd92f",
           Verdict.DIVERGED: "#e41a1c", Verdict.CONTROLLER_FAILURE: "#984ea3",
           Verdict.ESTIMATOR_FAILURE: "#ff7f00"}
COLOURS = {CODES[v]: _COLOUR[v] for v in Verdict} | {ERROR: "#999999"}
#: largest grid without --force
MAX_CELLS = 40_000


@dataclass
class RoaMap:
    name: str
    source: str
    pitch_deg: np.ndarray  # (n_pitch,)
    rate_deg_s: np.ndarray  # (n_rate,)
    verdict: np.ndarray  # (n_rate, n_pitch) int8 codes
    time_s: np.ndarray  # (n_rate, n_pitch) when the verdict was decided
    scenario: dict = field(default_factory=dict)
    computed: int = 0
    cached: int = 0
    failed: int = 0  # cells whose task failed (left as ERROR, not cached)
    failure: str = ""  # the first failure's message
    wall_s: float = 0.0

    @property
    def stabilised(self) -> np.ndarray:
        return self.verdict == CODES[Verdict.STABILISED]

    def boundary(self) -> tuple[np.ndarray, np.ndarray]:
        return pitch_band(self.pitch_deg, self.stabilised)

    def contours(self) -> list[np.ndarray]:
        return contour_lines(self.pitch_deg, self.rate_deg_s, self.stabilised)


def roa_block(problem, cells: list[tuple[float, float]]) -> dict:
    """A coarse task: the verdict of each (pitch, rate) cell, early stop on."""
    from ..sim.engine import simulate

    out = []
    for pitch, rate in cells:
        r = simulate(replace(problem, pitch_deg=float(pitch), rate_deg_s=float(rate)),
                     record=False, stop_early=True)
        out.append((CODES[r.verdict.outcome], r.verdict.time))
    return {"twrctl_version": code_version(), "cells": out}


def record_problem(rec: dict) -> str | None:
    """What is wrong with a cached verdict record (None: it may be used)."""
    code, t = rec.get("code"), rec.get("time")
    if isinstance(code, bool) or not isinstance(code, int) or code not in NAMES or code == ERROR:
        return "code is not a verdict code"
    if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float))
                          or not math.isfinite(t)):
        return "time is not a number"
    return None


def _cell_keys(base: dict, pitches, rates) -> list[list[str]]:
    keys = []
    for r in rates:
        row = []
        for p in pitches:
            d = dict(base)
            d["initial"] = {**base["initial"], "pitch": float(p), "pitch_rate": float(r)}
            row.append(cell_key(d, {"kind": "verdict", "stop_early": True},
                                ignore=("simulation.record_every", "sweep")))
        keys.append(row)
    return keys


def roa_map(sc: Scenario, pitches, rates, executor, cache, *, source: str = "",
            progress: Callable[[int, int], None] | None = None) -> RoaMap:
    """Verdicts over ``rates x pitches`` (degrees, deg/s) for one scenario."""
    from ..sim.setup import problem_from_scenario

    t0 = time.perf_counter()
    pitches = np.asarray(pitches, float)
    rates = np.asarray(rates, float)
    problem = problem_from_scenario(sc, source=source)
    base = resolved_dict(sc)
    keys = _cell_keys(base, pitches, rates)
    flat = [(i, j) for i in range(len(rates)) for j in range(len(pitches))]
    verdict = np.full((len(rates), len(pitches)), ERROR, dtype=np.int8)
    tdec = np.full(verdict.shape, np.nan)
    check = record_problem
    hit = cache.get_many((k for row in keys for k in row), check)
    todo: dict[str, list[tuple[int, int]]] = {}  # key -> its cells
    for i, j in flat:
        rec = hit.get(keys[i][j])
        if rec is not None:
            verdict[i, j] = rec["code"]
            tdec[i, j] = np.nan if rec["time"] is None else rec["time"]
        else:
            todo.setdefault(keys[i][j], []).append((i, j))
    n_todo = sum(len(v) for v in todo.values())
    count = {"done": 0, "failed": 0, "failure": ""}
    if progress:
        progress(0, n_todo)

    def fill(key: str, code: int, t) -> None:
        for i, j in todo[key]:
            verdict[i, j] = code
            tdec[i, j] = np.nan if t is None else t
            count["done"] += 1

    def compute(ks: list[str]) -> None:
        cells = [todo[k][0] for k in ks]
        groups = [[cells[k] for k in r] for r in blocks(len(cells), executor.workers)]
        args = [(problem, [(pitches[j], rates[i]) for i, j in g]) for g in groups]
        for gi, res in executor.run(roa_block, args):
            g = groups[gi]
            bad = res.error if isinstance(res, TaskFailure) else (
                "" if res.get("twrctl_version") == code_version() else
                f"the worker runs twrctl {res.get('twrctl_version')}, this client "
                f"{code_version()}")
            if bad:  # left as ERROR, not cached
                count["failed"] += len(g)
                count["failure"] = count["failure"] or bad
                count["done"] += len(g)
            else:
                items = []
                for (i, j), (code, t) in zip(g, res["cells"]):
                    fill(keys[i][j], code, t)
                    items.append((keys[i][j], {"status": "ok", "code": int(code), "time": t}))
                cache.put_many(items)
            if progress:
                progress(count["done"], n_todo)

    def found(got: dict[str, dict]) -> None:
        for k, rec in got.items():
            fill(k, rec["code"], rec["time"])
        if progress:
            progress(count["done"], n_todo)

    shared = share(cache, list(todo), compute, found, check=check,
                   batch=max(2, 2 * executor.workers) * 64)
    failed, failure = count["failed"], count["failure"]
    return RoaMap(sc.name, source, pitches, rates, verdict, tdec, base,
                  computed=n_todo - shared, cached=len(flat) - n_todo + shared, failed=failed,
                  failure=failure, wall_s=time.perf_counter() - t0)


def pitch_band(pitches: np.ndarray, stab: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per rate row: the lowest and highest pitch of the stabilised run of grid
    pitches that contains the one nearest zero (NaN when that one fails)."""
    j0 = int(np.argmin(np.abs(pitches)))
    lo = np.full(stab.shape[0], np.nan)
    hi = np.full(stab.shape[0], np.nan)
    for i, row in enumerate(stab):
        if not row[j0]:
            continue
        a = j0
        while a > 0 and row[a - 1]:
            a -= 1
        b = j0
        while b < len(row) - 1 and row[b + 1]:
            b += 1
        lo[i], hi[i] = pitches[a], pitches[b]
    return lo, hi


def contour_lines(pitches, rates, stab) -> list[np.ndarray]:
    """Polylines (pitch deg, rate deg/s) of the 0.5 level of the stabilised indicator."""
    if stab.shape[0] < 2 or stab.shape[1] < 2 or stab.all() or not stab.any():
        return []
    import contourpy

    gen = contourpy.contour_generator(np.asarray(pitches, float), np.asarray(rates, float),
                                      stab.astype(float))
    return [np.asarray(line) for line in gen.lines(0.5)]


def write_roa(path: Path, maps: list[RoaMap], command: str = "") -> None:
    """HDF5 (:mod:`twrctl.io.hdf5.roa`): the grid (with units), one group per map: verdict
    codes, decision times, the boundary per rate and the contour polylines."""
    import datetime as _dt

    from ..io.hdf5.roa import RoaMapData, write_roa as write

    m0 = maps[0]
    data = []
    for m in maps:
        lo, hi = m.boundary()
        data.append(RoaMapData(m.name, m.source, m.verdict, m.time_s, lo, hi, m.contours(),
                               float(m.stabilised.mean()), m.scenario))
    write(path, m0.pitch_deg, m0.rate_deg_s, data,
          {"codes": json.dumps({str(k): v for k, v in NAMES.items()}),
           "twrctl_version": code_version(), "command": command,
           "created": _dt.datetime.now(_dt.timezone.utc).isoformat()})


def plot_roa(path: Path, maps: list[RoaMap], title: str | None = None) -> None:
    """The first map's verdicts as coloured cells; every map's boundary on top
    (:mod:`twrctl.report.roa`)."""
    from ..report.roa import plot_roa as draw

    draw(path, maps, NAMES, COLOURS, title)


def roa_figure(maps: list[RoaMap], title: str | None = None):
    """The figure of :func:`plot_roa` (legend below the map, title at most two lines)."""
    from ..report.roa import roa_figure as figure

    return figure(maps, NAMES, COLOURS, title)


def grid_cells_ok(pitches, rates, max_cells: int = MAX_CELLS, force: bool = False) -> str | None:
    """None if the grid may run, else why not."""
    if np.any(np.abs(pitches) > 90):
        return "pitch values must lie within [-90, 90] deg"
    n = len(pitches) * len(rates)
    if n > max_cells and not force:
        return f"{len(pitches)} x {len(rates)} = {n} cells is beyond the limit of " \
               f"{max_cells}; use a coarser grid or pass --force"
    if not all(math.isfinite(float(v)) for v in list(pitches) + list(rates)):
        return "grid values must be finite"
    return None


class RoaRecipe(StrictModel):
    """A region-of-attraction run as a file: what ``twrctl roa`` takes on its command line
    (scenario paths relative to the recipe's folder, ``output`` to the working folder)."""

    name: str
    description: str = ""
    scenario: str
    compare: str | None = None
    set: list[str] = []
    pitch: str  # LO:HI:STEP or LO:HI:Nn, deg
    rate: str  # deg/s
    output: str  # the .h5 map; its picture is the .png beside it


def load_recipe(path: str | Path) -> RoaRecipe:
    """Read and check a recipe file (one line naming the file and field when it is wrong)."""
    from pydantic import ValidationError

    from ..io.schema.scenario import ScenarioError, explain, read_raw

    raw = read_raw(path, what="region-of-attraction recipe")
    try:
        return RoaRecipe.model_validate(raw)
    except ValidationError as exc:
        loc, msg = explain(exc)
        raise ScenarioError(msg, source=str(path), field=loc) from None


def command_line(scenario: str, compare: str | None, sets, pitch: str, rate: str,
                 output: str) -> str:
    """The ``twrctl roa`` command that computes a map (stored in its ``command``)."""
    import shlex

    cmd = ["twrctl", "roa", scenario] + (["--compare", compare] if compare else [])
    cmd += [x for s in (sets or []) for x in ("--set", s)]
    return shlex.join(cmd + ["--pitch", pitch, "--rate", rate, "-o", output])


def save_maps(out: Path, png: Path, maps: list[RoaMap], command: str,
              compare_name: str = "") -> None:
    """The HDF5 map and its picture (two maps of one name: the second says which file)."""
    if len(maps) == 2 and maps[0].name == maps[1].name:
        maps[1].name += f" ({compare_name})"
    write_roa(out, maps, command=command)
    plot_roa(png, maps)


def run_recipe(path: str | Path, executor, cache, out: Path, *, root: Path | None = None,
               progress: Callable[[int, int], None] | None = None) -> list[RoaMap]:
    """Compute a recipe's maps and write them to ``out`` (.h5) and its .png; paths in the
    stored command are relative to ``root`` (the repository) when given."""
    from ..io.schema.ranges import parse_range
    from ..io.schema.scenario import ScenarioError, load

    path = Path(path)
    rec = load_recipe(path)
    shown = (lambda p: p.relative_to(root).as_posix()) if root else (lambda p: str(p))
    files = [path.parent / rec.scenario] + ([path.parent / rec.compare] if rec.compare
                                            else [])
    scs = [(shown(f), load(f, rec.set)) for f in files]
    try:
        pitches = parse_range(rec.pitch, "pitch").values()
        rates = parse_range(rec.rate, "rate").values()
    except ValueError as exc:
        raise ScenarioError(str(exc), source=str(path)) from None
    why = grid_cells_ok(np.array(pitches), np.array(rates))
    if why:
        raise ScenarioError(why, source=str(path), field="pitch, rate")
    n = len(pitches) * len(rates)
    maps = []
    for k, (src, sc) in enumerate(scs):
        each = None if progress is None else (
            lambda d, t, k=k: progress(k * n + d, len(scs) * n))
        maps.append(roa_map(sc, pitches, rates, executor, cache, source=src, progress=each))
    command = command_line(scs[0][0], scs[1][0] if rec.compare else None, rec.set,
                           rec.pitch, rec.rate, rec.output)
    out = Path(out)
    save_maps(out, out.with_suffix(".png"), maps, command,
              Path(files[-1]).stem if rec.compare else "")
    return maps
