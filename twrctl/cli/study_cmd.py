"""``twrctl study`` (tables over axes of scenario fields) and ``twrctl roa``
(region of attraction over initial pitch and pitch rate)."""
from __future__ import annotations

import contextlib
from pathlib import Path
from typing import List, Optional

import typer

from .jsondoc import emit
from .app import (ForceOpt, SetOpt, UserError, announce_compile, app, console, guarded,
                   load_scenario, note, warn)
from .out import escape
from .options import (Executor, FigureOpt, GridOpt, HiddenAlias, alias, check_figure,
                      progress, quiet)

ExecutorOpt = typer.Option(Executor.local, "--executor",
                           help="local: the process pool of -j workers; dask: the cluster "
                                "at --scheduler/--scheduler-file, or without either a local "
                                "Dask cluster of -j workers.")
SchedulerOpt = typer.Option(None, "--scheduler", help="Dask scheduler address, "
                                                      "e.g. tcp://HOST:8786.")
SchedulerFileOpt = typer.Option(None, "--scheduler-file", help="Dask scheduler file.")
JobsOpt = typer.Option(None, "--jobs", "-j", help="Worker processes of the local pool, "
                                                  "or of the local Dask cluster (default: "
                                                  "all cores).")
CacheOpt = typer.Option(None, "--cache", help="Cell cache directory "
                                              "(default $TWRCTL_CACHE or results/.cache).")
NoCacheOpt = typer.Option(False, "--no-cache", help="Neither read nor write the cell cache.")


def check_cache(cache_dir, no_cache: bool) -> None:
    """The cache folder (``--cache``, ``$TWRCTL_CACHE`` or the default) can be written."""
    if no_cache:
        return
    import os

    from ..analysis.cache import DEFAULT_DIR
    from ..io.targets import check_folder

    env = os.environ.get("TWRCTL_CACHE")
    check_folder(cache_dir or env or DEFAULT_DIR,
                 "$TWRCTL_CACHE" if env and not cache_dir else "--cache")


@contextlib.contextmanager
def resources(executor, jobs, scheduler, scheduler_file, cache_dir, no_cache):
    from ..analysis.cache import open_cache
    from ..analysis.executors import ExecutorError, make_executor
    from ..io.limits import check_jobs

    check_jobs(jobs)
    check_cache(cache_dir, no_cache)
    try:
        ex = make_executor(Executor(executor).value, jobs=jobs, scheduler=scheduler,
                           scheduler_file=str(scheduler_file) if scheduler_file else None,
                           announce=note)
    except ExecutorError as exc:
        raise UserError(str(exc)) from None
    try:
        cache = open_cache(cache_dir, enabled=not no_cache, report=warn)
    except BaseException:
        ex.close()
        raise
    try:
        yield ex, cache
    finally:
        cache.close()
        ex.close()


def _progress(label: str, disable: bool):
    return progress(label, disable, "{task.completed}/{task.total} {task.description}")


def _study_stem(output: Path | None) -> Path | None:
    """``-o X.h5`` -> stem X (the .md, .csv and picture go beside it); a path without a
    suffix is the older stem form, still accepted."""
    if output is None:
        return None
    if output.suffix.lower() == ".h5":
        return output.with_suffix("")
    if output.suffix.lower() in (".md", ".csv", ".png", ".pdf", ".svg", ".hdf5", ".json"):
        raise UserError(f"-o {output}: -o is the study's HDF5 file (X.h5; X.md and X.csv go "
                        "beside it, the picture is --figure)")
    return output  # a bare stem (the older form) still works


def _labels(st, labels) -> dict:
    return {a.name: lab for a, lab in zip(st.axes, labels)}


def _row_json(st, r) -> dict:
    return {"labels": _labels(st, r.labels),
            "status": r.status, "value": r.value, "reference": r.reference,
            "difference": r.difference, "matches": r.matches, "notes": list(r.notes)}


@app.command("study")
@guarded
def study(
    study_file: Path = typer.Argument(..., help="Study YAML file (base scenario + axes)."),
    output: Optional[Path] = typer.Option(None, "-o", "--output",
                                          help="HDF5 results STEM.h5; the Markdown and CSV "
                                               "tables STEM.md, STEM.csv go beside it "
                                               "(default: the study's output, or "
                                               "results/studies/<name>.h5)."),
    figure: Optional[Path] = FigureOpt("default STEM.png"),
    sets: Optional[List[str]] = SetOpt,
    executor: Executor = ExecutorOpt, scheduler: Optional[str] = SchedulerOpt,
    scheduler_file: Optional[Path] = SchedulerFileOpt, jobs: Optional[int] = JobsOpt,
    cache_dir: Optional[Path] = CacheOpt, no_cache: bool = NoCacheOpt,
    force: bool = ForceOpt,
    dry_run: bool = typer.Option(False, "--dry-run", help="Check the file and list the "
                                                          "cells; compute nothing."),
    as_json: bool = typer.Option(False, "--json", help="Print the JSON document (twrctl "
                                                       "schema study)."),
):
    """Run a study: every cell of the product of its axes, then a table and a picture."""
    from ..analysis.study import (cell_states, load_study, output_paths, render_rows,
                                  run_study, tally, value_units, write_outputs)
    from ..io.targets import check_outputs

    from ..io.limits import check_jobs

    check_jobs(jobs)
    check_figure(figure)
    stem = _study_stem(output)
    check_cache(cache_dir, no_cache)
    st = load_study(study_file, sets or [], force=force)
    if not dry_run:
        check_outputs({(f"-o ({k})" if k != "figure" or figure is None else "--figure"): p
                       for k, p in output_paths(st, stem, figure).items()},
                      inputs=[study_file])
    bad = [c for c in st.cells if c.error and not (c.reference and c.reference.skip)]
    n = len(st.cells)
    dims = " x ".join(str(len(a.labels)) for a in st.axes)
    if not as_json:
        console.print(f"[bold]{escape(st.spec.name)}[/]: " + (f"{dims} = " if len(st.axes) > 1
                                                              else "") + f"{n} cells",
                      highlight=False)
    if bad:
        warn(f"{len(bad)} of {n} cells do not validate and will be recorded as errors; "
             f"first: {bad[0].labels}: {bad[0].error}")
    if dry_run:
        with resources("local", 1, None, None, cache_dir, no_cache) as (_, cache):
            states = cell_states(st, cache)
        if as_json:
            emit("study --dry-run", {
                "study": st.spec.name, "cells": n,
                "rows": [{"labels": _labels(st, c.labels),
                          "status": state, "error": c.error or None}
                         for c, state in zip(st.cells, states)]})
            return
        for c, state in zip(st.cells, states):
            console.print(escape(f"  {', '.join(c.labels)}: {state}"), highlight=False)
        return
    with resources(executor, jobs, scheduler, scheduler_file, cache_dir, no_cache) as (ex, cache):
        if executor == "local":  # compiled here, the pool's workers fork with the kernels
            from ..sim.warmup import problems_of
            hit = cache.get_many(c.key for c in st.cells if c.key)
            announce_compile(*problems_of(c.resolved for c in st.cells
                                          if c.key and c.resolved and c.key not in hit))
        else:
            announce_compile()
        with _progress("study", quiet(as_json)) as prog:
            task = prog.add_task("cells", total=n)

            def progress(done, total, cached):
                prog.update(task, completed=done + cached, total=n,
                            description=f"cells ({cached} cached)")
            run = run_study(st, ex, cache, progress=progress)
    out = write_outputs(st, run, stem, figure)
    rows = render_rows(st, run)
    counts = tally(rows)
    n_err, n_cmp, n_ok = counts["errors"], counts["compared"], counts["matching"]
    if as_json:
        emit("study", {
            "study": st.spec.name, "quantity": st.spec.compute.kind if
            st.spec.compute.kind == "max_angle" else st.spec.compute.value,
            "value_units": value_units(st), "cells": n, "computed": run.computed,
            "cached": run.cached, "errors": n_err, "compared": n_cmp, "matching": n_ok,
            "tolerance": st.spec.reference.tolerance if n_cmp else None,
            "workers": run.workers, "executor": run.executor,
            "wall_time_s": round(run.wall_s, 3), "rows": [_row_json(st, r) for r in rows],
            "output": str(out["hdf5"]), "markdown": str(out["markdown"]),
            "csv": str(out["csv"]), "figure": str(out["figure"])})
        return
    shared = f", {run.shared} computed by another run on the same cache" if run.shared else ""
    if run.repaired:
        shared += f" ({run.repaired} damaged cache records recomputed)"
    console.print(f"{run.computed} cells computed in {run.wall_s:.1f} s on {run.workers} "
                  f"{run.executor} worker(s), {run.cached} from the cache{shared}, {n_err} "
                  "errors", highlight=False)
    if n_cmp:
        console.print(f"{n_ok} of {n_cmp} cells match the reference within "
                      f"{st.spec.reference.tolerance:g} {escape(st.spec.reference.unit)}",
                      highlight=False)
    console.print(escape(f"table: {out['markdown']}  csv: {out['csv']}  data: {out['hdf5']}  "
                         f"figure: {out['figure']}"), highlight=False)


def _grid(text: str, option: str):
    from ..io.ranges import parse_range

    try:
        return parse_range(text, option)
    except ValueError as exc:
        raise UserError(str(exc)) from None


@app.command("roa")
@guarded
def roa(
    scenario: Path = typer.Argument(..., help="Scenario YAML file."),
    pitch: str = GridOpt("--pitch", "Initial pitch grid in deg, e.g. -90:90:5 or -90:90:37n.",
                         ...),
    rate: str = GridOpt("--rate", "Initial pitch-rate grid in deg/s, e.g. -600:600:50.", ...),
    compare: Optional[Path] = typer.Option(None, "--compare", help="A second scenario "
                                           "(another controller) on the same grid and "
                                           "picture."),
    sets: Optional[List[str]] = SetOpt,
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="HDF5 map (default "
                                          "results/<scenario>.roa.h5)."),
    figure: Optional[Path] = FigureOpt("default: the output with .png"),
    plot: Optional[Path] = HiddenAlias("--plot"),
    as_json: bool = typer.Option(False, "--json", help="Print the JSON document (twrctl "
                                                       "schema roa)."),
    executor: Executor = ExecutorOpt, scheduler: Optional[str] = SchedulerOpt,
    scheduler_file: Optional[Path] = SchedulerFileOpt, jobs: Optional[int] = JobsOpt,
    cache_dir: Optional[Path] = CacheOpt, no_cache: bool = NoCacheOpt,
    force: bool = ForceOpt,
):
    """Region of attraction: the verdict over a grid of initial pitch and pitch rate."""
    import numpy as np

    from ..analysis.roa import command_line, grid_cells_ok, roa_map, save_maps

    from ..io.limits import check_jobs

    check_jobs(jobs)
    figure = check_figure(alias(figure, plot, "--plot", "--figure"))
    check_cache(cache_dir, no_cache)
    pitch_grid, rate_grid = _grid(pitch, "--pitch"), _grid(rate, "--rate")
    pitches, rates = pitch_grid.values(), rate_grid.values()
    why = grid_cells_ok(np.array(pitches), np.array(rates), force=force)
    if why:
        raise UserError(why)
    from ..io.limits import check_run
    from ..io.scenario import resolved_dict

    scs = [(scenario, load_scenario(scenario, sets))]
    if compare is not None:
        scs.append((compare, load_scenario(compare, sets)))
    for path, sc in scs:
        check_run(resolved_dict(sc), record=False, force=force, source=str(path))
    from ..io.targets import check_output, check_outputs

    inputs = [scenario, compare]
    out = check_output(output or Path("results") / f"{scenario.stem}.roa.h5", inputs=inputs)
    png = figure or out.with_suffix(".png")
    check_outputs({"-o": out, "--figure": png}, inputs)
    if executor == "local":  # compiled here, the pool's workers fork with the kernels
        from ..sim.setup import problem_from_scenario
        announce_compile(*(problem_from_scenario(sc, source=str(path)) for path, sc in scs))
    else:
        announce_compile()
    maps = []
    with resources(executor, jobs, scheduler, scheduler_file, cache_dir, no_cache) as (ex, cache):
        for path, sc in scs:
            with _progress(f"roa {path.stem}", quiet(as_json)) as prog:
                task = prog.add_task("cells", total=len(pitches) * len(rates))
                maps.append(roa_map(sc, pitches, rates, ex, cache, source=str(path),
                                    progress=lambda d, t: prog.update(task, completed=d,
                                                                      total=t)))
    save_maps(out, png, maps, command_line(str(scenario), compare and str(compare), sets,
                                           pitch, rate, str(out)),
              compare.stem if compare else "")
    for m in maps:
        if m.failed:
            warn(f"{m.failed} cells of {m.name} could not be computed (shown as 'error'): "
                 f"{m.failure}")
    if as_json:
        emit("roa", {"grid": {"pitch_deg": pitch_grid.as_dict(),
                              "rate_deg_s": rate_grid.as_dict()},
                     "maps": [_roa_json(m, p) for m, (p, _) in zip(maps, scs)],
                     "output": str(out), "figure": str(png)})
        return
    for m in maps:
        lo, hi = m.boundary()
        i0 = int(np.argmin(np.abs(m.rate_deg_s)))
        at0 = "none" if np.isnan(hi[i0]) else f"{lo[i0]:g} .. {hi[i0]:g} deg"
        console.print(f"[bold]{escape(m.name)}[/]: {m.stabilised.mean() * 100:.1f}% of "
                      f"{m.verdict.size} cells stabilised; at rate {m.rate_deg_s[i0]:g} deg/s "
                      f"the stabilised pitches are {at0} ({m.computed} computed, "
                      f"{m.cached} cached, {m.wall_s:.1f} s)", highlight=False)
    console.print(escape(f"map: {out}  picture: {png}"), highlight=False)


def _roa_json(m, path: Path) -> dict:
    import math

    lo, hi = m.boundary()
    none = [math.isnan(v) for v in hi]
    return {"name": m.name, "scenario_file": str(path), "cells": int(m.verdict.size),
            "stabilised": int(m.stabilised.sum()),
            "stabilised_fraction": float(m.stabilised.mean()), "computed": m.computed,
            "cached": m.cached, "failed": m.failed, "wall_time_s": round(m.wall_s, 3),
            "boundary": [{"rate_deg_s": float(r), "pitch_lo_deg": None if n else float(a),
                          "pitch_hi_deg": None if n else float(b)}
                         for r, a, b, n in zip(m.rate_deg_s, lo, hi, none)]}
