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
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from .. import __version__
from ..io import interrupts
from ..io.atomic import WRITTEN, written_since
from ..io.limits import check_run
from ..io.messages import InputError, one_line
from ..io.scenario import load, resolved_dict
from ..sim.result import Verdict
from ..io.targets import check_output, check_outputs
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
# user text (names, paths, labels) is escaped where it meets markup; never emoji codes
console = Console(emoji=False)
err_console = Console(stderr=True, emoji=False)

#: what a force-able limit says (see twrctl.io.limits)
ForceOpt = typer.Option(False, "--force", help="Run beyond the resource limits "
                                               "(steps, memory, grid cells, sweep runs).")


class UserError(InputError):
    """Raised by commands for a mistake the user can fix; printed without traceback."""


def fail(message: str, code: int = 2) -> None:
    """One line on stderr (never read as markup), then exit with ``code``."""
    err_console.print(Text.assemble(("error:", "bold red"), " ", one_line(message)),
                      highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def report_interrupt(exc: KeyboardInterrupt, written: list[Path]) -> int:
    """Say what an interrupted command left behind (exactly); the exit code."""
    term = isinstance(exc, interrupts.Terminated)
    what = "terminated (SIGTERM)" if term else "interrupted"
    if written:
        files = ", ".join(str(p) for p in written)
        msg = f"{what}: these outputs were written completely: {files}; nothing else was written"
    else:
        msg = f"{what}: no output was written"
    err_console.print(Text(one_line(msg)), highlight=False, soft_wrap=True)
    return 143 if term else 130


def guarded(fn):
    """Turn user errors into one clear message and exit code 2; Ctrl-C into 130,
    SIGTERM into 143, each saying exactly which outputs were written."""
    import functools

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        mark = len(WRITTEN)
        interrupts.acknowledge()
        interrupts.set_mode("raise")
        try:
            out = fn(*args, **kwargs)
            interrupts.check()  # interrupted, but a library swallowed it: still say so
            return out
        except InputError as exc:
            fail(str(exc))
        except KeyboardInterrupt as exc:
            raise typer.Exit(report_interrupt(exc, written_since(mark))) from None
        except MemoryError:
            fail("out of memory (a limit of twrctl.io.limits was passed with --force?)", 1)
        except OSError as exc:  # disk full, file vanished, ...: not a traceback either
            where = f"{exc.filename}: " if exc.filename else ""
            fail(f"{where}{exc.strerror or exc}", 1)
    return wrapper


def load_scenario(path: Path, sets: list[str] | None):
    return load(path, sets or [])


def note(message: str) -> None:
    """An informational line on stderr (silenced by ``twrctl --quiet``)."""
    from .options import state

    if not state["quiet"]:
        err_console.print(message, markup=False, highlight=False, soft_wrap=True)


def warn(message: str) -> None:
    """A warning line on stderr (user text in it is not markup; --quiet silences it)."""
    from .options import state

    if not state["quiet"]:
        err_console.print(Text.assemble(("warning:", "yellow"), " ", message),
                          highlight=False, soft_wrap=True)


def announce_compile(*problems) -> None:
    """Compile the kernels these problems need before the work starts (a sweep's workers
    then fork with them compiled), saying how long it will take on this machine and
    showing each kernel; silent when numba's cache holds them. Without problems, only
    says so when the default kernel is missing (the work compiles what it needs)."""
    from ..sim import warmup
    if not problems:
        if warmup.default_missing():
            note("compiling the simulation kernels for this CPU (the first run after an "
                 "install or upgrade; cached afterwards)")
        return
    jobs = warmup.plan(list(problems))
    if not jobs:
        return
    total = sum(j.estimate_s for j in jobs)
    note(f"compiling {len(jobs)} simulation kernel{'s' * (len(jobs) > 1)} for this CPU (the "
         f"first run after an install or upgrade; about {total:.0f} s on this machine, cached "
         "afterwards)")

    def progress(i, n, job, seconds):
        if seconds is None:
            note(f"  [{i}/{n}] {job.label}: compiling (about {job.estimate_s:.0f} s)")
        else:
            note(f"  [{i}/{n}] {job.label}: compiled in {seconds:.1f} s")
    warmup.compile_all(jobs, progress)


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
    force: bool = ForceOpt,
):
    """Simulate one scenario, print a summary and write an HDF5 trace."""
    from ..io.trace import write_trace
    from ..sim.engine import metric_keys
    from ..sim.engine import simulate as run_sim
    from ..sim.setup import problem_from_scenario

    if record_every is not None:
        sets = list(sets or []) + [f"simulation.record_every={record_every}"]
    out = None if no_trace else check_output(output or Path("results") / f"{scenario.stem}.h5")
    sc = load_scenario(scenario, sets)
    check_run(resolved_dict(sc), record=not no_trace, force=force, source=str(scenario))
    problem = problem_from_scenario(sc, source=str(scenario))
    announce_compile(problem)
    result = run_sim(problem, record=not no_trace)
    if out is not None:
        write_trace(out, result, resolved_dict(sc))
    summary = {"scenario": sc.name, "verdict": result.verdict.outcome,
               "verdict_time_s": result.verdict.time, "reason": result.verdict.reason,
               **result.metrics, "solver": result.solver_stats,
               "trace": str(out) if out else None}
    if as_json:
        emit("simulate", summary)
        return
    plant = problem.plant
    unit = plant.input_unit
    t = Table(title=escape(sc.name), show_header=False)
    colour = "green" if result.verdict.stabilised else "red"
    t.add_row("verdict", f"[{colour}]{result.verdict.outcome}[/] "
              f"(t = {result.verdict.time:.4g} s)" if result.verdict.time is not None
              else result.verdict.outcome)
    t.add_row("", escape(result.verdict.reason))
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
        t.add_row("largest cond(P)", f"{cond:.3g}")
    t.add_row("settling time", f"{result.metrics['settling_time_s']:.3f} s")
    if keys["position"] is not None:  # the wheel's or the cart's excursion
        import math
        ps = plant.states[plant.position]
        pos = result.metrics[keys["position"]]
        pos = math.degrees(pos) if ps.angle else pos
        t.add_row(f"{ps.name.split('_')[0]} excursion", f"{pos:.3f} {plant.position_unit()}")
    if out:
        t.add_row("trace", escape(str(out)))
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
    force: bool = ForceOpt,
):
    """Find the maximum stabilisable initial pitch (coarse scan, then bisection)."""
    from ..analysis.sweep import max_angle
    from ..io.atomic import write_text
    from ..sim.setup import problem_from_scenario

    from ..io.limits import check_sweep

    figure = check_figure(alias(figure, plot, "--plot", "--figure"))
    out = output or Path("results") / f"{scenario.stem}.sweep.json"
    check_outputs({"-o": out, "--figure": figure})
    sc = load_scenario(scenario, sets)
    sw = sc.sweep
    lo, hi, tol, coarse_step = check_sweep(
        sw.lo if lo is None else lo, sw.hi if hi is None else hi,
        sw.tol if tol is None else tol, sw.coarse_step if coarse_step is None else coarse_step,
        force=force)
    check_run(resolved_dict(sc), record=False, force=force, source=str(scenario))
    from ..io.limits import check_jobs

    check_jobs(jobs)
    problem = problem_from_scenario(sc, source=str(scenario))
    announce_compile(problem)
    with progress("sweep", quiet(as_json), "{task.completed} runs") as prog:
        task = prog.add_task("sweep", total=None)
        tried: list = []
        try:
            res = max_angle(problem, lo=lo, hi=hi, tol=tol, coarse_step=coarse_step,
                            jobs=jobs, trials=tried,
                            progress=lambda d, tot: prog.update(task, completed=d, total=tot))
        except KeyboardInterrupt:  # keep the verdicts already paid for
            interrupts.acknowledge()
            partial = {"scenario": sc.name, "interrupted": True, "max_angle_deg": None,
                       "first_unstable_deg": None, "lo_deg": lo, "hi_deg": hi, "tol_deg": tol,
                       "monotone": True, "note": "interrupted before the search ended",
                       "trials": [t.as_dict() for t in sorted(tried,
                                                             key=lambda t: t.angle_deg)],
                       "output": str(out)}
            write_text(out, dumps("sweep-angle", partial, indent=2))
            err_console.print(f"the {len(tried)} verdicts so far are in {escape(str(out))}",
                              highlight=False)
            raise
    data = {"scenario": sc.name, **res.as_dict()}
    if sc.reference.max_angle_deg is not None:
        data["thesis_max_angle_deg"] = sc.reference.max_angle_deg
    data["output"] = str(out)
    if figure is not None:
        from ..report.sweep import plot_sweep
        plot_sweep(res, figure, title=sc.name)
        data["figure"] = str(figure)
    write_text(out, dumps("sweep-angle", data, indent=2))
    if as_json:
        emit("sweep-angle", data)
        return
    for tr in sorted(res.trials, key=lambda t: t.angle_deg):
        mark = "[green]ok[/]" if tr.outcome == Verdict.STABILISED else f"[red]{tr.outcome}[/]"
        console.print(f"  {tr.angle_deg:7.2f} deg  {mark}", highlight=False)
    if res.note:
        console.print(f"[yellow]note:[/] {escape(res.note)}")
    console.print(f"tried angles saved to {escape(str(out))}"
                  + (f", picture {escape(str(figure))}" if figure else ""), highlight=False)
    ans = "none (the lowest angle fails)" if res.max_angle_deg is None else \
        f"{res.max_angle_deg:g} deg"
    ref = (f"  (thesis: {sc.reference.max_angle_deg:g} deg)"
           if sc.reference.max_angle_deg is not None else "")
    console.print(f"[bold]maximum stabilisable initial pitch: {ans}[/]{ref}")


# commands defined in their own modules register themselves on `app`
from . import (deploy_cmd, design_cmd, export_cmd, lut_cmd, maps_cmd,  # noqa: E402,F401
               plot_cmd, schema_cmd, study_cmd)


def run_app(args: list[str] | None = None) -> int:
    """The app, with a usage mistake (unknown option, a value of the wrong type, a
    missing argument) reported like every other bad input: one line, exit code 2."""
    try:
        code = app(args=args, standalone_mode=False)
    except typer.Abort:
        return 1
    except typer.TyperException as exc:  # click's exceptions (typer vendors click)
        if type(exc).__name__ == "NoArgsIsHelpError":  # a bare ``twrctl``: the help
            exc.show()
            return int(exc.exit_code)
        ctx = getattr(exc, "ctx", None)
        where = ctx.command_path if ctx is not None else "twrctl"
        usage = any(c.__name__ == "UsageError" for c in type(exc).__mro__)
        hint = f" (see {where} --help)" if usage else ""
        message = exc.format_message() if hasattr(exc, "format_message") else str(exc)
        err_console.print(Text.assemble(("error:", "bold red"), " ",
                                        one_line(f"{where}: {message}{hint}")),
                          highlight=False, soft_wrap=True)
        return int(getattr(exc, "exit_code", 2))
    return code if isinstance(code, int) else 0


def main() -> None:
    """Console entry point: run the app, then exit without the interpreter's teardown.

    Every result file is written and closed before a command returns; tearing down
    numba, scipy and the worker pool module by module only costs the user ~0.2 s.
    """
    import os

    try:
        try:
            code = run_app()
        except SystemExit as exc:
            code = exc.code
        finally:  # from here a signal just ends the process (the work is done or undone)
            interrupts.set_mode("exit", "interrupted while exiting (the command had ended)")
    except KeyboardInterrupt as exc:  # outside a command (option parsing): nothing written
        code = report_interrupt(exc, [])
    if interrupts.STATE.received is not None and code in (0, 1, None):
        code = interrupts.exit_code(interrupts.STATE.received)  # click's "Aborted!" is 1
    if code is not None and not isinstance(code, int):
        print(code, file=sys.stderr)
        code = 1
    from ..analysis.parallel import shutdown_pool

    shutdown_pool(interrupted=interrupts.STATE.received is not None)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code or 0)


if __name__ == "__main__":  # pragma: no cover
    # run the package's entry (the app the command modules registered on), not this copy
    from twrctl.cli.entry import main as _main
    _main()
