"""The ``twrctl`` app: the typer app, the options every command shares, error printing.

Each command lives in its own module (``simulate_cmd``, ``sweep_cmd``, ...) that
imports this one and registers itself on :data:`app`. This module never imports
them at module level: :data:`COMMANDS` names each command's module, and the app's
group (:class:`LazyGroup`) imports a command's module only when that command is
looked up, so ``twrctl sweep-angle`` loads the sweep and nothing of the other
commands (``--help`` and shell completion look up, and so load, them all).

User mistakes (bad scenario, bad option) print one message and exit with code 2.
"""
from __future__ import annotations

import copy
import os
import sys
from pathlib import Path

import typer
from typer.core import TyperGroup

from .. import __version__
from ..io.guard import interrupts
from ..io.guard.atomic import WRITTEN, written_since
from ..io.guard.messages import InputError, one_line
from ..io.guard.targets import command_reads
from . import streams
from .coercion import defer_coercion
from .out import console, err_console, line  # noqa: F401 - the commands' consoles

#: command name -> module of twrctl.cli that registers it, in the order --help lists them
COMMANDS = {
    "simulate": "simulate_cmd",
    "sweep-angle": "sweep_cmd",
    "lut": "lut_cmd",
    "replay": "deploy_cmd",
    "design": "design_cmd",
    "export": "export_cmd",
    "controllability-map": "maps_cmd",
    "plot": "plot_cmd",
    "schema": "schema_cmd",
    "study": "study_cmd",
    "roa": "study_cmd",
    "deploy": "deploy_cmd",
    "reproduce": "reproduce_cmd",
    "examples": "examples_cmd",
}


def load_commands(*names: str) -> None:
    """Import the modules of these commands (all without names), which register them."""
    for name in names or COMMANDS:
        # __import__, not importlib.import_module: the import statement's path, which
        # `python -X importtime` reports
        __import__(f"{__package__}.{COMMANDS[name]}")


#: options whose value is an output file (a trailing slash there names a folder)
_FILE_OPTIONS = ("-o", "--output", "--figure", "--plot", "--png")


def trailing_slash(args: list[str]) -> str | None:
    """What is wrong with a path argument that ends in a slash: a file named as a folder
    (``good.yaml/``, which pathlib would read as ``good.yaml``), or an output file named
    as a folder (``-o out.h5/``); None when no argument does."""
    prev = ""
    for arg in args:
        opt, eq, value = arg.partition("=") if arg.startswith("--") else ("", "", arg)
        opt = opt if eq else prev
        prev = arg
        text = value if eq or not arg.startswith("-") or arg == "-" else ""
        if len(text) < 2 or not text.endswith("/"):
            continue
        base = text.rstrip("/")
        if base and os.path.exists(base) and not os.path.isdir(base):
            return f"{text}: ends in a slash, which names a folder, but {base} is a file " \
                   f"(write {base})"
        if opt in _FILE_OPTIONS:
            return f"{opt} {text}: names a folder; expected a file name"
    return None


#: the global options a user may also give after the subcommand (``twrctl simulate X -q``)
GLOBAL_FLAGS = ("-q", "--quiet")
#: a packaged example's name on the command line (twrctl.io.schema.examples.PREFIX)
PREFIX = "example:"


def command_line(args: list[str], completing: bool = False) -> list[str]:
    """The arguments as the commands read them: a global flag given after the subcommand
    moved before it, and each ``example:NAME`` (:mod:`twrctl.io.schema.examples`) replaced by
    the path of that packaged file (an unknown name: one line, exit 2; left as it is
    while ``completing`` a shell word)."""
    args = list(args)
    end = args.index("--") if "--" in args else len(args)
    flags = [a for a in args[:end] if a in GLOBAL_FLAGS]
    rest = [a for a in args[:end] if a not in GLOBAL_FLAGS]
    if not any(PREFIX in a for a in rest):
        return [*flags, *rest, *args[end:]]
    from ..io.schema.examples import resolve  # (only then: a command's start-up pays nothing)

    def named(arg: str) -> str:
        option, eq, value = arg.partition("=")  # --compare=example:roa/ev3-lqr
        if eq and option.startswith("--") and value.startswith(PREFIX):
            return f"{option}={resolve(value)}"
        return resolve(arg) if arg.startswith(PREFIX) else arg
    try:
        rest = [named(a) for a in rest]
    except InputError as exc:
        if completing:
            return args
        fail(str(exc))
    return [*flags, *rest, *args[end:]]


class LazyGroup(TyperGroup):
    """The top-level group: every command of :data:`COMMANDS` is listed, and its module
    is imported when the command is first looked up (to run it, or for its help)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # the typer CommandInfos / TyperInfos (sub-apps) whose click commands this group
        # has (typer builds the group of everything registered so far)
        self._built = set(map(id, app.registered_commands + app.registered_groups))

    def parse_args(self, ctx, args):
        why = trailing_slash(args)  # (the whole command line: before any command starts)
        if why:
            line(("error:", "bold red"), " ", one_line(why), err=True)
            raise typer.Exit(2)
        # typer appends --install-completion after __init__; click makes --help on demand
        defer_coercion(self.get_params(ctx))
        return super().parse_args(ctx, command_line(args, ctx.resilient_parsing))

    def list_commands(self, ctx) -> list[str]:
        return list(dict.fromkeys([*COMMANDS, *self.commands]))

    def get_command(self, ctx, cmd_name: str):
        if cmd_name not in self.commands and cmd_name in COMMANDS:
            load_commands(cmd_name)
            # build the click commands of what it registered on `app`, the way typer
            # does, and only those (not again every command loaded before)
            new = copy.copy(app)
            new.registered_commands, new.registered_groups = (
                [c for c in registered if id(c) not in self._built]
                for registered in (app.registered_commands, app.registered_groups))
            self._built.update(map(id, new.registered_commands + new.registered_groups))
            for name, command in typer.main.get_group(new).commands.items():
                self.commands.setdefault(name, command)
        command = self.commands.get(cmd_name)
        if command is not None:
            # with its --help option (click makes it for a context, then keeps it)
            defer_coercion(command.params if ctx is None else command.get_params(ctx))
        return command

    def resolve_command(self, ctx, args):
        if args and args[0] not in COMMANDS:  # a typo: load them all, for "Did you mean"
            for name in COMMANDS:
                self.get_command(ctx, name)
        return super().resolve_command(ctx, args)


app = typer.Typer(cls=LazyGroup, add_completion=True, no_args_is_help=True,
                  help="Design, simulate and deploy controllers for two-wheeled robots "
                       "and inverted pendulums (thesis reproduction and beyond).\n\n"
                       "Every command: -o/--output is its main product, --figure its "
                       "picture (.png, .pdf or .svg by the suffix), --json a document of "
                       "the versioned contract (twrctl schema COMMAND). Grids are "
                       "LO:HI:STEP (a step, e.g. -20:20:1) or LO:HI:Nn (N values, e.g. "
                       "-90:90:401n).")
#: what a force-able limit says (see twrctl.io.guard.limits)
ForceOpt = typer.Option(False, "--force", help="Run beyond the resource limits "
                                               "(steps, memory, grid cells, sweep runs).")
#: set by ``twrctl --quiet`` (the app callback)
state = {"quiet": False}

SetOpt = typer.Option(None, "--set", help="Override a scenario field: path=value "
                                          "(e.g. initial.pitch=87.2). Repeatable.")


class UserError(InputError):
    """Raised by commands for a mistake the user can fix; printed without traceback."""


def fail(message: str, code: int = 2) -> None:
    """One line on stderr (never read as markup), then exit with ``code`` (also when
    stderr is a pipe its reader closed: the status still says the input was refused)."""
    try:
        line(("error:", "bold red"), " ", one_line(message), err=True)
    except OSError as exc:
        if not streams.is_broken_pipe(exc):
            raise
        streams.discard_output()
    raise typer.Exit(code)


def report_interrupt(exc: KeyboardInterrupt, written: list[Path]) -> int:
    """Say what an interrupted command left behind (exactly); the exit code."""
    what = getattr(exc, "what", "interrupted")
    if written:
        files = ", ".join(str(p) for p in written)
        msg = f"{what}: these outputs were written completely: {files}; nothing else was written"
    else:
        msg = f"{what}: no output was written"
    line(one_line(msg), err=True)
    return interrupts.exit_code(getattr(exc, "signum", 2))  # 130, 143 or 129 (SIGHUP)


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
            with command_reads():  # no output may replace a file the command reads
                out = fn(*args, **kwargs)
            interrupts.check()  # interrupted, but a library swallowed it: still say so
            return out
        except InputError as exc:
            fail(str(exc))
        except KeyboardInterrupt as exc:
            raise typer.Exit(report_interrupt(exc, written_since(mark))) from None
        except MemoryError:
            fail("out of memory (a limit of twrctl.io.guard.limits was passed with --force?)", 1)
        except OSError as exc:  # disk full, file vanished, ...: not a traceback either
            if streams.is_broken_pipe(exc):  # the reader of our output went away: quiet
                streams.discard_output()
                raise typer.Exit(streams.BROKEN_PIPE) from None
            where = f"{exc.filename}: " if exc.filename else ""
            fail(f"{where}{exc.strerror or exc}", 1)
    return wrapper


def load_scenario(path: Path, sets: list[str] | None):
    """The scenario at ``path`` with the ``--set`` overrides."""
    from ..io.schema.scenario import load

    return load(path, sets or [])


def scenario_inputs(path: Path, sc) -> list[Path]:
    """The files a run of scenario ``sc`` (read from ``path``) reads: the scenario and the
    table its ``implementation.table`` names (an output may be neither)."""
    spec = sc.implementation.table.strip() if sc.implementation is not None else "build"
    if spec in ("build", "exact"):
        return [path]
    from ..tables.source import table_path

    return [path, table_path(spec, str(path))]


def note(message: str) -> None:
    """An informational line on stderr (silenced by ``twrctl --quiet``)."""
    if not state["quiet"]:
        line(message, err=True)


def warn(message: str) -> None:
    """A warning line on stderr (user text in it is not markup; --quiet silences it)."""
    if not state["quiet"]:
        line(("warning:", "yellow"), " ", message, err=True)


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
        line(f"twrctl {__version__}")
        raise typer.Exit()


@app.callback()
def root(version: bool = typer.Option(False, "--version", callback=_version_cb,
                                      is_eager=True, help="Print the version and exit."),
         quiet: bool = typer.Option(False, "--quiet", "-q",
                                    help="No progress bars or notes on stderr (errors and "
                                         "results still print).")):
    state["quiet"] = quiet


def run_app(args: list[str] | None = None) -> int:
    """The app, with a usage mistake (unknown option, a value of the wrong type, a
    missing argument, a file named with a trailing slash) reported like every other bad
    input: one line, exit code 2."""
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
        line(("error:", "bold red"), " ", one_line(f"{where}: {message}{hint}"), err=True)
        return int(getattr(exc, "exit_code", 2))
    return code if isinstance(code, int) else 0


def run() -> None:
    """The process (console entry point): run the app, then exit without the
    interpreter's teardown.

    Every result file is written and closed before a command returns; tearing down
    numba, scipy and the worker pool module by module only costs the user ~0.2 s.
    """
    import os

    streams.make_safe()
    try:
        try:
            code = run_app()
        except SystemExit as exc:
            code = exc.code
        finally:  # from here a signal just ends the process (the work is done or undone)
            interrupts.set_mode("exit", "interrupted while exiting (the command had ended)")
    except KeyboardInterrupt as exc:  # outside a command (option parsing): nothing written
        code = report_interrupt(exc, [])
    except OSError as exc:  # a closed pipe met outside a command's own handling
        if not streams.is_broken_pipe(exc):
            raise
        streams.discard_output()
        code = streams.BROKEN_PIPE
    if interrupts.STATE.received is not None and code in (0, 1, None):
        code = interrupts.exit_code(interrupts.STATE.received)  # click's "Aborted!" is 1
    if code is not None and not isinstance(code, int):
        print(code, file=sys.stderr)
        code = 1
    parallel = sys.modules.get("twrctl.analysis.parallel")  # a pool only if a command made one
    if parallel is not None:
        parallel.shutdown_pool(interrupted=interrupts.STATE.received is not None)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a pipe closed at the very end: nothing to say
            if code in (0, None):
                code = streams.BROKEN_PIPE
    os._exit(code or 0)

