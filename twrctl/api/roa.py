"""``region_of_attraction``: the verdict over a grid of initial pitch and pitch rate."""
from __future__ import annotations

import math
from pathlib import Path

from .inputs import Overrides, PathLike, grid_text, input_errors, resolve_scenario

#: the words a message uses for each parameter (the command line passes its flags)
NAMES = {"pitch": "pitch", "rate": "rate"}


class RegionOfAttraction:
    """The verdict of every initial (pitch, pitch rate) of a grid, per scenario.

    Attributes
    ----------
    maps : list of RoaMap
        One per scenario (the second from ``compare``): ``name``,
        ``pitch_deg``, ``rate_deg_s``, ``verdict`` codes (rate x pitch),
        ``stabilised``, ``boundary()``.
    sources : list of str
        The scenario file of each map.
    pitch, rate : Range
        The grids [deg], [deg/s].
    """

    #: the command whose ``--json`` is :meth:`document`
    command = "roa"

    def __init__(self, maps: list, sources: list[str], pitch, rate):
        self.maps, self.sources, self.pitch, self.rate = list(maps), list(sources), pitch, rate

    def __repr__(self) -> str:
        return (f"<RegionOfAttraction {', '.join(m.name for m in self.maps)}: "
                f"{len(self.pitch.values())} pitches x {len(self.rate.values())} rates>")

    def save(self, output: PathLike, figure: PathLike, command: str = "",
             compare_name: str = "") -> None:
        """Write the HDF5 map and its picture as ``twrctl roa -o`` does (``command``: the
        command line stored in the file)."""
        from ..analysis.roa import save_maps

        save_maps(Path(output), Path(figure), self.maps, command, compare_name)

    def document(self, output: PathLike, figure: PathLike) -> dict:
        """``twrctl roa --json`` (schema ``roa``): the grid, each map's counts and
        stabilised band per rate, the files written."""
        return {"grid": {"pitch_deg": self.pitch.as_dict(), "rate_deg_s": self.rate.as_dict()},
                "maps": [map_document(m, p) for m, p in zip(self.maps, self.sources)],
                "output": str(output), "figure": str(figure)}


def map_document(m, source: str) -> dict:
    """One map of the ``roa`` document."""
    lo, hi = m.boundary()
    none = [math.isnan(v) for v in hi]
    return {"name": m.name, "scenario_file": str(source), "cells": int(m.verdict.size),
            "stabilised": int(m.stabilised.sum()),
            "stabilised_fraction": float(m.stabilised.mean()), "computed": m.computed,
            "cached": m.cached, "failed": m.failed, "wall_time_s": round(m.wall_s, 3),
            "boundary": [{"rate_deg_s": float(r), "pitch_lo_deg": None if n else float(a),
                          "pitch_hi_deg": None if n else float(b)}
                         for r, a, b, n in zip(m.rate_deg_s, lo, hi, none)]}


class RoaSetup:
    """A region of attraction checked, not yet computed (:func:`plan_roa`): the
    ``scenarios`` as (source, Scenario) and the grids ``pitch``, ``rate``."""

    def __init__(self, scenarios: list[tuple[str, object]], pitch, rate):
        self.scenarios, self.pitch, self.rate = scenarios, pitch, rate

    @property
    def cells(self) -> int:
        """Cells of one map."""
        return len(self.pitch.values()) * len(self.rate.values())

    def problems(self) -> list:
        """The problems of the scenarios (to compile their kernels beforehand)."""
        from ..sim.setup import problem_from_scenario

        return [problem_from_scenario(sc, source=src) for src, sc in self.scenarios]

    def map_of(self, k: int, executor, cache, progress=None):
        """The map of the ``k``-th scenario (``progress(done, total)`` cells)."""
        from ..analysis.roa import roa_map

        src, sc = self.scenarios[k]
        return roa_map(sc, self.pitch.values(), self.rate.values(), executor, cache,
                       source=src, progress=progress)

    def result(self, maps: list) -> RegionOfAttraction:
        """The result of these maps (one per scenario, from :meth:`map_of`)."""
        return RegionOfAttraction(maps, [src for src, _ in self.scenarios], self.pitch,
                                  self.rate)

    def run(self, executor, cache, progress=None) -> RegionOfAttraction:
        """Every scenario's map (``progress(done, total)`` cells, per map)."""
        return self.result([self.map_of(k, executor, cache, progress)
                            for k in range(len(self.scenarios))])


def plan_roa(scenario, *, pitch, rate, compare=None, set: Overrides = None,
             force: bool = False, names=None) -> RoaSetup:
    """Check the grids and the scenarios of :func:`region_of_attraction` without
    computing (same parameters); ``names`` are the words its messages use for
    ``pitch`` and ``rate`` (``twrctl roa`` passes its flags)."""
    import numpy as np

    from ..analysis.roa import grid_cells_ok
    from ..io.guard.limits import check_run
    from ..io.guard.messages import InputError
    from ..io.schema.ranges import parse_range
    from ..io.schema.scenario import resolved_dict

    words = {**NAMES, **(names or {})}
    with input_errors():
        pitch_grid = parse_range(grid_text(pitch), words["pitch"])
        rate_grid = parse_range(grid_text(rate), words["rate"])
    why = grid_cells_ok(np.array(pitch_grid.values()), np.array(rate_grid.values()),
                        force=force)
    if why:
        raise InputError(why)
    scs = [resolve_scenario(s, set)[::-1] for s in [scenario, compare] if s is not None]
    for source, sc in scs:
        check_run(resolved_dict(sc), record=False, force=force, source=source)
    return RoaSetup(scs, pitch_grid, rate_grid)


def region_of_attraction(scenario, *, pitch, rate, compare=None, set: Overrides = None,
                         jobs: int | None = None, executor: str = "local",
                         scheduler: str | None = None, scheduler_file: str | None = None,
                         cache: PathLike | bool | None = None, force: bool = False,
                         progress=None) -> RegionOfAttraction:
    """Region of attraction: the verdict over a grid of initial pitch and pitch rate.

    The map of ``twrctl roa``, with the same cell cache.

    Parameters
    ----------
    scenario : str, Path or Scenario
        The controller to map.
    pitch, rate : str or (lo, hi, step)
        Initial pitch [deg] and pitch-rate [deg/s] grids, ``"LO:HI:STEP"`` or
        ``"LO:HI:Nn"``.
    compare : str, Path or Scenario, optional
        A second scenario (another controller) on the same grid.
    set : list of str or dict, optional
        Scenario field overrides (both scenarios), as ``--set``.
    jobs, executor, scheduler, scheduler_file, cache
        Where the cells run and the cell cache, as :func:`run_study` takes them.
    force : bool, default False
        Run beyond the resource limits.
    progress : callable, optional
        ``progress(done, total)`` cells, per map.

    Returns
    -------
    RegionOfAttraction

    Raises
    ------
    InputError
        If a grid is invalid or beyond the cell limit (``force``), or a scenario
        is invalid or its run beyond the limits.
    """
    from ..io.guard.limits import check_jobs
    from .studies import study_resources

    check_jobs(jobs, "jobs")
    setup = plan_roa(scenario, pitch=pitch, rate=rate, compare=compare, set=set, force=force)
    with study_resources(executor, jobs=jobs, scheduler=scheduler,
                         scheduler_file=scheduler_file, cache=cache) as (ex, store):
        return setup.run(ex, store, progress)
