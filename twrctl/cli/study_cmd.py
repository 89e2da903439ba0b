"""``twrctl study`` (tables over axes of scenario fields) and ``twrctl roa``
(region of attraction over initial pitch and pitch rate)."""
from __future__ import annotations

import contextlib
from pathlib import Path
from typing import List, Optional

import typer

from ..api.jsondoc import emit
from .app import (ForceOpt, SetOpt, UserError, announce_compile, app, console, guarded, note,
                  warn)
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
    from ..io.guard.targets import check_folder

    env = os.environ.get("TWRCTL_CACHE")
    check_folder(cache_dir or env or DEFAULT_DIR,
                 "$TWRCTL_CACHE" if env and not cache_dir else "--cache")


@contextlib.contextmanager
def resources(executor, jobs, scheduler, scheduler_file, cache_dir, no_cache):
    """The executor and the cell cache of the options (twrctl.api.studies.study_resources)."""
    from ..analysis.executors import ExecutorError
    from ..api.studies import study_resources
    from ..io.guard.limits import check_jobs

    check_jobs(jobs)
    check_cache(cache_dir, no_cache)
    stack = contextlib.ExitStack()
    try:
        res = stack.enter_context(study_resources(
            Executor(executor).value, jobs=jobs, scheduler=scheduler,
            scheduler_file=scheduler_file, cache=False if no_cache else cache_dir,
            announce=note, report=warn))
    except ExecutorError as exc:
        raise UserError(str(exc)) from None
    with stack:
        yield res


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
    from ..analysis.study import output_paths, tally
    from ..api.studies import plan_study
    from ..io.guard.limits import check_jobs
    from ..io.guard.targets import check_outputs

    check_jobs(jobs)
    check_figure(figure)
    stem = _study_stem(output)
    check_cache(cache_dir, no_cache)
    setup = plan_study(study_file, set=sets, force=force)
    st = setup.study
    if not dry_run:
        check_outputs({(f"-o ({k})" if k != "figure" or figure is None else "--figure"): p
                       for k, p in output_paths(st, stem, figure).items()},
                      inputs=[study_file])
    bad = setup.invalid_cells()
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
        _dry_run(setup, cache_dir, no_cache, as_json)
        return
    with resources(executor, jobs, scheduler, scheduler_file, cache_dir, no_cache) as (ex, cache):
        # local: compiled here, the pool's workers fork with the kernels
        announce_compile(*(setup.problems_to_compute(cache) if executor == "local" else ()))
        with _progress("study", quiet(as_json)) as prog:
            task = prog.add_task("cells", total=n)

            def progress(done, total, cached):
                prog.update(task, completed=done + cached, total=n,
                            description=f"cells ({cached} cached)")
            res = setup.run(ex, cache, progress)
    out = res.write(stem, figure)
    if as_json:
        emit(res.command, res.document(out))
        return
    run, counts = res.run, tally(res.rows)
    n_err, n_cmp, n_ok = counts["errors"], counts["compared"], counts["matching"]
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


def _dry_run(setup, cache_dir, no_cache: bool, as_json: bool) -> None:
    """What a run would do with each cell."""
    with resources("local", 1, None, None, cache_dir, no_cache) as (_, cache):
        states = setup.states(cache)
    if as_json:
        emit(setup.command, setup.document(states))
        return
    for c, state in zip(setup.study.cells, states):
        console.print(escape(f"  {', '.join(c.labels)}: {state}"), highlight=False)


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
    from ..analysis.roa import command_line
    from ..api.roa import plan_roa
    from ..io.guard.limits import check_jobs

    check_jobs(jobs)
    figure = check_figure(alias(figure, plot, "--plot", "--figure"))
    check_cache(cache_dir, no_cache)
    setup = plan_roa(scenario, pitch=pitch, rate=rate, compare=compare, set=sets, force=force,
                     names={"pitch": "--pitch", "rate": "--rate"})
    from ..io.guard.targets import check_output, check_outputs

    inputs = [scenario, compare]
    out = check_output(output or Path("results") / f"{scenario.stem}.roa.h5", inputs=inputs)
    png = figure or out.with_suffix(".png")
    check_outputs({"-o": out, "--figure": png}, inputs)
    # local: compiled here, the pool's workers fork with the kernels
    announce_compile(*(setup.problems() if executor == "local" else ()))
    maps = []
    with resources(executor, jobs, scheduler, scheduler_file, cache_dir, no_cache) as (ex, cache):
        for k, (src, _) in enumerate(setup.scenarios):
            with _progress(f"roa {Path(src).stem}", quiet(as_json)) as prog:
                task = prog.add_task("cells", total=setup.cells)
                maps.append(setup.map_of(k, ex, cache, lambda d, t: prog.update(
                    task, completed=d, total=t)))
    res = setup.result(maps)
    res.save(out, png, command_line(str(scenario), compare and str(compare), sets, pitch, rate,
                                    str(out)), compare.stem if compare else "")
    for m in maps:
        if m.failed:
            warn(f"{m.failed} cells of {m.name} could not be computed (shown as 'error'): "
                 f"{m.failure}")
    if as_json:
        emit(res.command, res.document(out, png))
        return
    _print_roa(maps, out, png)


def _print_roa(maps, out: Path, png: Path) -> None:
    """Each map's stabilised share and band at the smallest rate."""
    import numpy as np

    for m in maps:
        lo, hi = m.boundary()
        i0 = int(np.argmin(np.abs(m.rate_deg_s)))
        at0 = "none" if np.isnan(hi[i0]) else f"{lo[i0]:g} .. {hi[i0]:g} deg"
        console.print(f"[bold]{escape(m.name)}[/]: {m.stabilised.mean() * 100:.1f}% of "
                      f"{m.verdict.size} cells stabilised; at rate {m.rate_deg_s[i0]:g} deg/s "
                      f"the stabilised pitches are {at0} ({m.computed} computed, "
                      f"{m.cached} cached, {m.wall_s:.1f} s)", highlight=False)
    console.print(escape(f"map: {out}  picture: {png}"), highlight=False)
