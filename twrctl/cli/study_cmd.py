"""``twrctl study`` (tables over axes of scenario fields) and ``twrctl roa``
(region of attraction over initial pitch and pitch rate)."""
from __future__ import annotations

import contextlib
import shlex
import sys
from pathlib import Path
from typing import List, Optional

import typer
from rich.markup import escape

from .main import (ForceOpt, SetOpt, UserError, announce_compile, app, console, err_console,
                   guarded, load_scenario)

ExecutorOpt = typer.Option("local", "--executor", help="local (process pool) or dask "
                                                       "(a distributed cluster).")
SchedulerOpt = typer.Option(None, "--scheduler", help="Dask scheduler address, "
                                                      "e.g. tcp://HOST:8786.")
SchedulerFileOpt = typer.Option(None, "--scheduler-file", help="Dask scheduler file.")
JobsOpt = typer.Option(None, "--jobs", "-j", help="Local worker processes "
                                                  "(default: all cores).")
CacheOpt = typer.Option(None, "--cache", help="Cell cache directory "
                                              "(default $TWRCTL_CACHE or results/.cache).")
NoCacheOpt = typer.Option(False, "--no-cache", help="Neither read nor write the cell cache.")


def _warn(message: str) -> None:
    err_console.print(f"[yellow]warning:[/] {escape(message)}", highlight=False, soft_wrap=True)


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
def _resources(executor: str, jobs, scheduler, scheduler_file, cache_dir, no_cache):
    from ..analysis.cache import open_cache
    from ..analysis.executors import ExecutorError, make_executor
    from ..io.limits import check_jobs

    check_jobs(jobs)
    check_cache(cache_dir, no_cache)
    try:
        ex = make_executor(executor, jobs=jobs, scheduler=scheduler,
                           scheduler_file=str(scheduler_file) if scheduler_file else None)
    except ExecutorError as exc:
        raise UserError(str(exc)) from None
    try:
        cache = open_cache(cache_dir, enabled=not no_cache, report=_warn)
    except BaseException:
        ex.close()
        raise
    try:
        yield ex, cache
    finally:
        cache.close()
        ex.close()


def _progress(label: str, quiet: bool):
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn(f"[bold]{escape(label)}"), BarColumn(),
                    TextColumn("{task.completed}/{task.total} {task.description}"),
                    TimeElapsedColumn(), console=err_console, disable=quiet, transient=True)


@app.command("study")
@guarded
def study(
    study_file: Path = typer.Argument(..., help="Study YAML file (base scenario + axes)."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="Output path stem: "
                                          "writes STEM.h5, .md, .csv, .png (default: the "
                                          "study's output, or results/studies/<name>)."),
    sets: Optional[List[str]] = SetOpt,
    executor: str = ExecutorOpt, scheduler: Optional[str] = SchedulerOpt,
    scheduler_file: Optional[Path] = SchedulerFileOpt, jobs: Optional[int] = JobsOpt,
    cache_dir: Optional[Path] = CacheOpt, no_cache: bool = NoCacheOpt,
    force: bool = ForceOpt,
    dry_run: bool = typer.Option(False, "--dry-run", help="Check the file and list the "
                                                          "cells; compute nothing."),
):
    """Run a study: every cell of the product of its axes, then a table and a plot."""
    from ..analysis.study import (load_study, output_paths, record_problem, render_rows,
                                  run_study, write_outputs)
    from ..io.targets import check_outputs

    from ..io.limits import check_jobs

    check_jobs(jobs)
    check_cache(cache_dir, no_cache)
    st = load_study(study_file, sets or [], force=force)
    if not dry_run:
        check_outputs({f"-o ({k})": p for k, p in output_paths(st, output).items()})
    bad = [c for c in st.cells if c.error and not (c.reference and c.reference.skip)]
    n = len(st.cells)
    dims = " x ".join(str(len(a.labels)) for a in st.axes)
    console.print(f"[bold]{escape(st.spec.name)}[/]: " + (f"{dims} = " if len(st.axes) > 1
                                                          else "") + f"{n} cells",
                  highlight=False)
    if bad:
        _warn(f"{len(bad)} of {n} cells do not validate and will be recorded as errors; "
              f"first: {bad[0].labels}: {bad[0].error}")
    if dry_run:
        with _resources("local", 1, None, None, cache_dir, no_cache) as (_, cache):
            hit = cache.get_many((c.key for c in st.cells if c.key),
                                 record_problem(st.spec.compute.kind))
        for c in st.cells:
            state = "error" if c.error else ("cached" if c.key in hit else "to compute")
            console.print(escape(f"  {', '.join(c.labels)}: {state}"), highlight=False)
        return
    quiet = not sys.stderr.isatty()
    with _resources(executor, jobs, scheduler, scheduler_file, cache_dir, no_cache) as (ex, cache):
        if executor == "local":  # compiled here, the pool's workers fork with the kernels
            from ..sim.warmup import problems_of
            hit = cache.get_many(c.key for c in st.cells if c.key)
            announce_compile(*problems_of(c.resolved for c in st.cells
                                          if c.key and c.resolved and c.key not in hit))
        else:
            announce_compile()
        with _progress("study", quiet) as prog:
            task = prog.add_task("cells", total=n)

            def progress(done, total, cached):
                prog.update(task, completed=done + cached, total=n,
                            description=f"cells ({cached} cached)")
            run = run_study(st, ex, cache, progress=progress)
    out = write_outputs(st, run, output)
    rows = render_rows(st, run)
    n_err = sum(r.status == "error" for r in rows)
    n_cmp = sum(r.matches is not None for r in rows)
    n_ok = sum(r.matches is True for r in rows)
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
                         f"plot: {out['plot']}"), highlight=False)


def _grid(text: str, option: str):
    from ..analysis.study import linspace_spec

    try:
        values = linspace_spec(text, option)
    except ValueError as exc:
        raise UserError(f"{option}: {exc}") from None
    if len(values) > 1 and not values[0] < values[-1]:
        raise UserError(f"{option}: lo must be below hi in lo:hi:n, got {text!r} (write "
                        "the grid from low to high)")
    return values


@app.command("roa")
@guarded
def roa(
    scenario: Path = typer.Argument(..., help="Scenario YAML file."),
    pitch: str = typer.Option(..., "--pitch", help="Initial pitch grid lo:hi:n [deg]."),
    rate: str = typer.Option(..., "--rate", help="Initial pitch-rate grid lo:hi:n [deg/s]."),
    compare: Optional[Path] = typer.Option(None, "--compare", help="A second scenario "
                                           "(another controller) on the same grid and "
                                           "picture."),
    sets: Optional[List[str]] = SetOpt,
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="HDF5 map (default "
                                          "results/<scenario>.roa.h5)."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="PNG picture (default: the "
                                        "output with .png)."),
    executor: str = ExecutorOpt, scheduler: Optional[str] = SchedulerOpt,
    scheduler_file: Optional[Path] = SchedulerFileOpt, jobs: Optional[int] = JobsOpt,
    cache_dir: Optional[Path] = CacheOpt, no_cache: bool = NoCacheOpt,
    force: bool = ForceOpt,
):
    """Region of attraction: the verdict over a grid of initial pitch and pitch rate."""
    import numpy as np

    from ..analysis.roa import grid_cells_ok, plot_roa, roa_map, write_roa

    from ..io.limits import check_jobs

    check_jobs(jobs)
    check_cache(cache_dir, no_cache)
    pitches = _grid(pitch, "--pitch")
    rates = _grid(rate, "--rate")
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

    out = check_output(output or Path("results") / f"{scenario.stem}.roa.h5")
    png = plot or out.with_suffix(".png")
    check_outputs({"-o": out, "--plot": png})
    quiet = not sys.stderr.isatty()
    if executor == "local":  # compiled here, the pool's workers fork with the kernels
        from ..sim.setup import problem_from_scenario
        announce_compile(*(problem_from_scenario(sc, source=str(path)) for path, sc in scs))
    else:
        announce_compile()
    maps = []
    with _resources(executor, jobs, scheduler, scheduler_file, cache_dir, no_cache) as (ex, cache):
        for path, sc in scs:
            with _progress(f"roa {path.stem}", quiet) as prog:
                task = prog.add_task("cells", total=len(pitches) * len(rates))
                maps.append(roa_map(sc, pitches, rates, ex, cache, source=str(path),
                                    progress=lambda d, t: prog.update(task, completed=d,
                                                                      total=t)))
    if len(maps) == 2 and maps[0].name == maps[1].name:
        maps[1].name += f" ({compare.stem})"
    cmd = ["twrctl", "roa", str(scenario)] + (["--compare", str(compare)] if compare else [])
    cmd += [x for s in (sets or []) for x in ("--set", s)]
    cmd += ["--pitch", pitch, "--rate", rate, "-o", str(out)]
    write_roa(out, maps, command=shlex.join(cmd))
    plot_roa(png, maps)
    for m in maps:
        if m.failed:
            _warn(f"{m.failed} cells of {m.name} could not be computed (shown as 'error'): "
                  f"{m.failure}")
        lo, hi = m.boundary()
        i0 = int(np.argmin(np.abs(m.rate_deg_s)))
        at0 = "none" if np.isnan(hi[i0]) else f"{lo[i0]:g} .. {hi[i0]:g} deg"
        console.print(f"[bold]{escape(m.name)}[/]: {m.stabilised.mean() * 100:.1f}% of "
                      f"{m.verdict.size} cells stabilised; at rate {m.rate_deg_s[i0]:g} deg/s "
                      f"the stabilised pitches are {at0} ({m.computed} computed, "
                      f"{m.cached} cached, {m.wall_s:.1f} s)", highlight=False)
    console.print(escape(f"map: {out}  picture: {png}"), highlight=False)
