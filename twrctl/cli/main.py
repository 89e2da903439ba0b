"""``twrctl`` command line: a thin layer over the library.

Each command parses its options, calls library functions and prints. User
mistakes (bad scenario, bad option) print one message and exit with code 2.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer
from rich.console import Console
from rich.table import Table

from .. import __version__
from ..io.scenario import ScenarioError, load, resolved_dict
from .jsondoc import dumps, emit
from .options import FigureOpt, HiddenAlias, alias, check_figure, progress, quiet

app = typer.Typer(add_completion=True, no_args_is_help=True,
                  help="Design, simulate and deploy controllers for two-wheeled robots "
                       "and inverted pendulums (thesis reproduction and beyond).\n\n"
                       "Every command: -o/--output is its main product, --figure its "
                       "picture (.png, .pdf or .svg by the suffix), --json a document of "
                       "the versioned contract (twrctl schema COMMAND). Grids are "
                       "LO:HI:STEP (a step, e.g. -20:20:1) or LO:HI:Nn (N values, e.g. "
                       "-90:90:401n).")
console = Console()
err_console = Console(stderr=True)


class UserError(Exception):
    """Raised by commands for a mistake the user can fix; printed without traceback."""


def fail(message: str, code: int = 2) -> None:
    err_console.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def guarded(fn):
    """Turn user errors into one clear message and exit code 2; Ctrl-C into 130."""
    import functools

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except (ScenarioError, UserError) as exc:
            fail(str(exc))
        except KeyboardInterrupt:
            err_console.print("interrupted: no partial output was written")
            raise typer.Exit(130)
    return wrapper


def load_scenario(path: Path, sets: list[str] | None):
    return load(path, sets or [])


def note(message: str) -> None:
    """An informational line on stderr (silenced by ``twrctl --quiet``)."""
    from .options import state

    if not state["quiet"]:
        err_console.print(message, highlight=False, soft_wrap=True)


def warn(message: str) -> None:
    note(f"[yellow]warning:[/] {message}")


def announce_compile() -> None:
    """Say so when this run has to compile the kernels first (a silent minute looks
    like a hang)."""
    from ..sim.kernel import is_cached
    if not is_cached():
        note("compiling the simulation kernels for this CPU (the first run after an install "
             "or upgrade; about a minute, cached afterwards)")


def _version_cb(value: bool):
    if value:
        console.print(f"twrctl {__version__}")
        raise typer.Exit()


@app.callback()
def main(version: bool = typer.Option(False, "--version", callback=_version_cb,
                                      is_eager=True, help="Print the version and exit."),
         quiet: bool = typer.Option(False, "--quiet", "-q",
                                    help="No progress bars or notes on stderr (errors and "
                                         "results still print).")):
    from .options import state

    state["quiet"] = quiet


SetOpt = typer.Option(None, "--set", help="Override a scenario field: path=value "
                                          "(e.g. initial.pitch=87.2). Repeatable.")


@app.command()
@guarded
def simulate(
    scenario: Path = typer.Argument(..., help="Scenario YAML file."),
    output: Optional[Path] = typer.Option(None, "-o", "--output",
                                          help="HDF5 trace (default results/<scenario>.h5)."),
    sets: Optional[List[str]] = SetOpt,
    as_json: bool = typer.Option(False, "--json", help="Print a JSON document (twrctl "
                                                       "schema simulate)."),
    no_trace: bool = typer.Option(False, "--no-trace", help="Do not write a trace file."),
    record_every: Optional[int] = typer.Option(None, help="Record every N-th step."),
):
    """Simulate one scenario, print a summary and write an HDF5 trace."""
    from ..io.trace import write_trace
    from ..sim.engine import metric_keys
    from ..sim.engine import simulate as run_sim
    from ..sim.setup import problem_from_scenario

    if record_every is not None:
        sets = list(sets or []) + [f"simulation.record_every={record_every}"]
    sc = load_scenario(scenario, sets)
    problem = problem_from_scenario(sc, source=str(scenario))
    announce_compile()
    result = run_sim(problem)
    out = None
    if not no_trace:
        out = output or Path("results") / f"{scenario.stem}.h5"
        write_trace(out, result, resolved_dict(sc))
    summary = {"scenario": sc.name, "verdict": result.verdict.outcome,
               "verdict_time_s": result.verdict.time, "reason": result.verdict.reason,
               **result.metrics, "solver": result.solver_stats,
               "trace": str(out) if out else None}
    if as_json:
        emit("simulate", summary)
        return
    unit = "V" if problem.system == "twr" else "N"
    t = Table(title=sc.name, show_header=False)
    colour = "green" if result.verdict.stabilised else "red"
    t.add_row("verdict", f"[{colour}]{result.verdict.outcome}[/] "
              f"(t = {result.verdict.time:.4g} s)" if result.verdict.time is not None
              else result.verdict.outcome)
    t.add_row("", result.verdict.reason)
    t.add_row("peak pitch", f"{result.metrics['peak_pitch_deg']:.3f} deg")
    t.add_row("peak pitch rate", f"{result.metrics['peak_pitch_rate_deg_s']:.1f} deg/s")
    keys = metric_keys(problem.system, problem.is_soft)
    if problem.is_soft:  # the controller commands w = dx6/dt; the motors get phi(x6)
        t.add_row("peak applied voltage", f"{result.metrics[keys['u']]:.3f} V")
        t.add_row("peak x6 / peak w", f"{result.metrics['peak_x6_V']:.4g} V / "
                  f"{result.metrics[keys['u_cmd']]:.4g} V/s")
    else:
        t.add_row("peak input (commanded / applied)",
                  f"{result.metrics[keys['u_cmd']]:.3f} / {result.metrics[keys['u']]:.3f} "
                  f"{unit}")
    cond = result.solver_stats.get("care_max_cond_P")
    if cond is not None:
        t.add_row("largest cond(P) (lower bound)", f"{cond:.3g}")
    t.add_row("settling time", f"{result.metrics['settling_time_s']:.3f} s")
    pos_unit = "deg" if problem.system == "twr" else "m"
    pos = result.metrics[keys["position"]]
    if problem.system == "twr":
        import math
        pos = math.degrees(pos)
    t.add_row("wheel excursion" if problem.system == "twr" else "cart excursion",
              f"{pos:.3f} {pos_unit}")
    if out:
        t.add_row("trace", str(out))
    console.print(t)


@app.command("sweep-angle")
@guarded
def sweep_angle(
    scenario: Path = typer.Argument(..., help="Scenario YAML file."),
    lo: Optional[float] = typer.Option(None, help="Lowest pitch in deg (default sweep.lo)."),
    hi: Optional[float] = typer.Option(None, help="Highest pitch in deg (default sweep.hi)."),
    tol: Optional[float] = typer.Option(None, help="Resolution in deg (default sweep.tol)."),
    coarse_step: Optional[float] = typer.Option(None, help="Coarse scan step in deg."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j",
                                       help="Worker processes (default: all cores)."),
    sets: Optional[List[str]] = SetOpt,
    as_json: bool = typer.Option(False, "--json", help="Print the JSON document "
                                                       "(twrctl schema sweep-angle)."),
    output: Optional[Path] = typer.Option(None, "-o", "--output",
                                          help="JSON file of every tried angle "
                                               "(default results/<scenario>.sweep.json)."),
    figure: Optional[Path] = FigureOpt("none unless given"),
    plot: Optional[Path] = HiddenAlias("--plot"),
):
    """Find the maximum stabilisable initial pitch (coarse scan, then bisection)."""
    from ..analysis.sweep import max_angle
    from ..io.atomic import write_text
    from ..sim.setup import problem_from_scenario

    figure = check_figure(alias(figure, plot, "--plot", "--figure"))
    sc = load_scenario(scenario, sets)
    sw = sc.sweep
    lo = sw.lo if lo is None else lo
    hi = sw.hi if hi is None else hi
    tol = sw.tol if tol is None else tol
    coarse_step = sw.coarse_step if coarse_step is None else coarse_step
    if not lo < hi:
        raise UserError(f"--lo ({lo:g}) must be below --hi ({hi:g})")
    if not 0 < tol < hi - lo:
        raise UserError(f"--tol must be > 0 and below hi - lo, got {tol:g}")
    if jobs is not None and jobs < 1:
        raise UserError("--jobs must be >= 1")
    problem = problem_from_scenario(sc, source=str(scenario))
    announce_compile()
    with progress("sweep", quiet(as_json), "{task.completed} runs") as prog:
        task = prog.add_task("sweep", total=None)
        tried: list = []
        out = output or Path("results") / f"{scenario.stem}.sweep.json"
        try:
            res = max_angle(problem, lo=lo, hi=hi, tol=tol, coarse_step=coarse_step,
                            jobs=jobs, trials=tried,
                            progress=lambda d, tot: prog.update(task, completed=d, total=tot))
        except KeyboardInterrupt:  # keep the verdicts already paid for
            partial = {"scenario": sc.name, "interrupted": True, "max_angle_deg": None,
                       "first_unstable_deg": None, "lo_deg": lo, "hi_deg": hi, "tol_deg": tol,
                       "monotone": True, "note": "interrupted before the search ended",
                       "trials": [t.as_dict() for t in sorted(tried,
                                                             key=lambda t: t.angle_deg)],
                       "output": str(out)}
            write_text(out, dumps("sweep-angle", partial, indent=2))
            err_console.print(f"interrupted: the {len(tried)} verdicts so far are in {out}")
            raise typer.Exit(130)
    data = {"scenario": sc.name, **res.as_dict()}
    if sc.reference.max_angle_deg is not None:
        data["thesis_max_angle_deg"] = sc.reference.max_angle_deg
    data["output"] = str(out)
    if figure is not None:
        from ..analysis.plots import plot_sweep
        plot_sweep(res, figure, title=sc.name)
        data["figure"] = str(figure)
    write_text(out, dumps("sweep-angle", data, indent=2))
    if as_json:
        emit("sweep-angle", data)
        return
    for tr in sorted(res.trials, key=lambda t: t.angle_deg):
        mark = "[green]ok[/]" if tr.outcome == "stabilised" else f"[red]{tr.outcome}[/]"
        console.print(f"  {tr.angle_deg:7.2f} deg  {mark}", highlight=False)
    if res.note:
        console.print(f"[yellow]note:[/] {res.note}")
    console.print(f"tried angles saved to {out}" + (f", picture {figure}" if figure else ""))
    ans = "none (the lowest angle fails)" if res.max_angle_deg is None else \
        f"{res.max_angle_deg:g} deg"
    ref = (f"  (thesis: {sc.reference.max_angle_deg:g} deg)"
           if sc.reference.max_angle_deg is not None else "")
    console.print(f"[bold]maximum stabilisable initial pitch: {ans}[/]{ref}")


# commands defined in their own modules register themselves on `app`
from . import (deploy_cmd, design_cmd, export_cmd, lut_cmd, maps_cmd,  # noqa: E402,F401
               plot_cmd, schema_cmd, study_cmd)


def main() -> None:
    """Console entry point: run the app, then exit without the interpreter's teardown.

    Every result file is written and closed before a command returns; tearing down
    numba, scipy and the worker pool module by module only costs the user ~0.2 s.
    """
    import os

    try:
        app()
        code = 0
    except SystemExit as exc:
        code = exc.code
    if code is not None and not isinstance(code, int):
        print(code, file=sys.stderr)
        code = 1
    from ..analysis.parallel import shutdown_pool

    shutdown_pool()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code or 0)


if __name__ == "__main__":  # pragma: no cover
    # run the package's entry (the app the command modules registered on), not this copy
    from twrctl.cli.main import main as _main
    _main()
