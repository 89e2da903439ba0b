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

from ..io.scenario import Scenario, resolved_dict
from .cache import cell_key, code_version, share
from .executors import TaskFailure, blocks

#: verdict codes stored in the map (-1: the cell could not be computed)
CODES = {"stabilised": 0, "not settled": 1, "diverged": 2, "controller failure": 3}
ERROR = -1
NAMES = {v: k for k, v in CODES.items()} | {ERROR: "error"}
COLOURS = {0: "#4daf4a", 1: "#ffd92f", 2: "#e41a1c", 3: "#984ea3", ERROR: "#999999"}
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
        return self.verdict == CODES["stabilised"]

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
    """HDF5: the grid (with units), one group per map: verdict codes, decision times,
    the boundary per rate and the contour polylines."""
    import datetime as _dt

    import h5py
    import yaml

    from ..io.atomic import atomic_path

    m0 = maps[0]
    with atomic_path(path, suffix=".h5.tmp") as tmp, h5py.File(tmp, "w") as f:
        pitch = f.create_dataset("pitch_deg", data=m0.pitch_deg)
        pitch.attrs.update(units="deg", description="initial body pitch x3(0), columns")
        rate = f.create_dataset("rate_deg_s", data=m0.rate_deg_s)
        rate.attrs.update(units="deg/s", description="initial pitch rate x4(0), rows")
        pitch.make_scale("pitch_deg")  # xarray (h5netcdf): the maps' coordinates
        rate.make_scale("rate_deg_s")
        f.attrs.update(codes=json.dumps({str(k): v for k, v in NAMES.items()}),
                       twrctl_version=code_version(), command=command,
                       created=_dt.datetime.now(_dt.timezone.utc).isoformat())
        for k, m in enumerate(maps):
            g = f.create_group(f"maps/{k}")
            g["pitch_deg"], g["rate_deg_s"] = pitch, rate  # hard links, no copies
            g.attrs.update(name=m.name, source=m.source,
                           scenario=yaml.safe_dump(m.scenario, sort_keys=False),
                           scenario_json=json.dumps(m.scenario, default=str),
                           stabilised_fraction=float(m.stabilised.mean()))
            d = g.create_dataset("verdict", data=m.verdict, compression="gzip")
            d.attrs.update(units="1", description="verdict code per (rate, pitch); codes "
                                                  "in the file attribute 'codes'")
            d.dims[0].attach_scale(rate)
            d.dims[1].attach_scale(pitch)
            d = g.create_dataset("verdict_time", data=m.time_s, compression="gzip")
            d.attrs.update(units="s", description="when the verdict was decided")
            d.dims[0].attach_scale(rate)
            d.dims[1].attach_scale(pitch)
            g["boundary/rate_deg_s"] = rate
            lo, hi = m.boundary()
            for name, v in (("pitch_min_deg", lo), ("pitch_max_deg", hi)):
                d = g.create_dataset(f"boundary/{name}", data=v)
                d.attrs.update(units="deg", description="per rate: the edge of the "
                               "stabilised run of pitches around 0 (NaN: none)")
                d.dims[0].attach_scale(rate)
            for c, line in enumerate(m.contours()):
                d = g.create_dataset(f"boundary/contour/{c}", data=line)
                d.attrs.update(units="deg, deg/s", description="0.5 contour of the "
                               "stabilised set: columns pitch, rate")


def saturation_text(scenario: dict) -> str:
    """"hard 8.3 V", "no input constraint" ... from a resolved scenario."""
    sat = scenario.get("saturation") or {}
    if sat.get("kind", "none") == "none":
        return "no input constraint"
    from ..models import registry
    try:
        unit = registry.get(scenario.get("plant", {}).get("system")).input_unit
    except (KeyError, registry.PlantError):
        unit = ""
    vmax = sat.get("vmax")
    return f"{sat['kind']} {vmax:g} {unit}" if vmax is not None else f"{sat['kind']} (motor's limit)"


def plot_roa(path: Path, maps: list[RoaMap], title: str | None = None) -> None:
    """The first map's verdicts as coloured cells; every map's boundary on top."""
    from .plots import save_figure

    save_figure(roa_figure(maps, title), path)


def roa_figure(maps: list[RoaMap], title: str | None = None):
    """The figure of :func:`plot_roa` (legend below the map, title at most two lines)."""
    import matplotlib

    matplotlib.rcParams["text.parse_math"] = False  # names and labels are user text
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    from .plots import fit_text, legend_below, new_figure

    m0 = maps[0]
    order = [ERROR, 0, 1, 2, 3]
    cmap = ListedColormap([COLOURS[c] for c in order])
    norm = BoundaryNorm([c - 0.5 for c in order] + [order[-1] + 0.5], cmap.N)
    fig = new_figure(7.5, 6.6)
    ax = fig.subplots()
    ax.pcolormesh(m0.pitch_deg, m0.rate_deg_s, m0.verdict, cmap=cmap, norm=norm,
                  shading="nearest", alpha=0.85)
    handles = [Patch(color=COLOURS[c], label=f"{NAMES[c]} ({m0.name})" if c == 0
                     else NAMES[c]) for c in order if (m0.verdict == c).any()]
    styles = ["k-", "b--", "m-.", "c:"]
    for k, m in enumerate(maps):
        lines = m.contours()
        for c, line in enumerate(lines):
            ax.plot(line[:, 0], line[:, 1], styles[k % len(styles)], lw=2,
                    label=f"boundary: {m.name}, {saturation_text(m.scenario)}"
                    if c == 0 else None)
        if not lines:
            ax.plot([], [], styles[k % len(styles)], lw=2,
                    label=f"boundary: {m.name} (none inside the grid)")
    ax.set_xlabel("initial pitch x3(0) [deg]")
    ax.set_ylabel("initial pitch rate x4(0) [deg/s]")
    ax.set_title(fit_text(title or f"Region of attraction: {m0.name}, "
                          f"{saturation_text(m0.scenario)}", fig.get_figwidth() * 0.85, 10),
                 fontsize=10)
    line_handles, _ = ax.get_legend_handles_labels()
    legend_below(ax, handles=handles + line_handles, fontsize=7, ncol=2)
    return fig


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
