"""``twrctl deploy ev3 VERB``: the table-driven controller onto an ev3dev brick over SSH.

One verb per action (push, run, stop, probe, status, log, replay, rollback, brick), each
a small function over :mod:`twrctl.deploy.actions` and :mod:`twrctl.deploy.ev3`: it
parses, the library works, it prints. The connection options belong to the ``ev3``
group (:func:`ev3`) and may come before or after the verb (:mod:`.deploy_args`);
``twrctl deploy ev3 SOURCE [options]`` (the spelling from before the verbs) pushes.
"""
from __future__ import annotations

import contextlib
import functools
import getpass
import json
import os
import sys
from pathlib import Path
from typing import List, Optional

import typer
from typer.core import TyperGroup

from ..io.guard.messages import InputError
from .lut_cmd import axis_option  # --x3/--x4, shared with `twrctl lut`
from ..api.jsondoc import emit
from .app import SetOpt, UserError, app, console, err_console, fail, guarded
from .out import escape
from .options import GridOpt, check_figure, check_ssh_options

PASSWORD_ENV = "TWRCTL_SSH_PASSWORD"
CONNECTION = ("Connection: --brick NAME, or --host, --user, --port, --dir, -i ... "
              "(`twrctl deploy ev3 --help`), before or after the verb.")


class Ev3Group(TyperGroup):
    """The ``ev3`` verbs: connection options anywhere, the old spelling pushes."""

    def parse_args(self, ctx, args):
        from .deploy_args import verb_args

        if not ctx.resilient_parsing:
            names = {o: not p.is_flag for p in self.get_params(ctx)
                     if p.param_type_name == "option" and p.name != "help"
                     for o in p.opts + p.secondary_opts}
            try:
                args = verb_args(list(args), set(self.commands), names, ctx.help_option_names)
            except InputError as exc:  # one line, exit 2
                fail(str(exc))
        return super().parse_args(ctx, args)

    def list_commands(self, ctx):
        return list(self.commands)  # in the order registered, push first


deploy_app = typer.Typer(no_args_is_help=True, help="Deploy a controller to a robot.")
app.add_typer(deploy_app, name="deploy")
ev3_app = typer.Typer(cls=Ev3Group, no_args_is_help=True)  # help: ev3's docstring
deploy_app.add_typer(ev3_app, name="ev3")
brick_app = typer.Typer(no_args_is_help=True,
                        help="Keep connection options under a name (for --brick NAME).")
ev3_app.add_typer(brick_app, name="brick")

JsonOpt = typer.Option(False, "--json", help="Print a machine-readable summary.")
RuntimeOpt = typer.Option(
    "python", "--runtime", metavar="python|c",
    help="The program on the brick: python (twrbalance.py) or c (its port to C, a static "
         "ARM binary built here: holds the thesis's 4 ms).")
RealtimeOpt = typer.Option(False, "--realtime",
                           help="C runtime, where the brick allows it: the loop under "
                                "SCHED_FIFO, its memory locked.")


def _user_errors(fn):
    """DeployError -> UserError (one message, exit code 2)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from ..deploy import DeployError
        try:
            return fn(*args, **kwargs)
        except DeployError as exc:
            raise UserError(str(exc)) from None
    return wrapper


def verb(name: str, group=ev3_app):
    """Register a verb: its errors one line each, the connection options in its epilog."""
    def register(fn):
        return group.command(name, epilog=CONNECTION)(guarded(_user_errors(fn)))
    return register


def _key_values(items: list[str], option: str, expected: str = "KEY=VALUE"):
    """``KEY=VALUE`` option values -> (key, value) pairs; a malformed one is a UserError."""
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or not key.strip():
            raise UserError(f"{option} expects {expected}, got {item!r}")
        yield key.strip(), val


def _settings(raw: list[str]) -> dict:
    """``--setting KEY=VALUE`` (VALUE in JSON, else a string) -> settings."""
    out = {}
    for key, val in _key_values(raw, "--setting", "KEY=VALUE (VALUE in JSON)"):
        try:
            out[key] = json.loads(val)
        except ValueError:
            out[key] = val
    return out


def _password(ask: bool) -> str | None:
    if ask:
        return getpass.getpass("password for the brick: ")
    return os.environ.get(PASSWORD_ENV) or None


def _say(quiet: bool):
    return (lambda msg: None) if quiet else (lambda msg: err_console.print(msg,
                                                                           highlight=False))


def _positive(value: float | None, option: str) -> None:
    from ..io.guard.limits import finite

    if value is not None and not (finite(value, option) > 0):
        raise UserError(f"{option} must be > 0 seconds")


# ------------------------------------------------------------------ the connection

@ev3_app.callback()
def ev3(
    ctx: typer.Context,
    brick: Optional[str] = typer.Option(
        None, "--brick", envvar="TWRCTL_BRICK", metavar="NAME",
        help="A connection kept by `brick save NAME` (the options given win)."),
    host: Optional[str] = typer.Option(None, "--host",
                                       help="The brick's host name or IP (default: ev3dev.local)."),
    user: Optional[str] = typer.Option(None, "--user", help="Login on the brick (default: robot)."),
    port: Optional[int] = typer.Option(None, "--port", help="SSH port (default: 22)."),
    folder: Optional[str] = typer.Option(None, "--dir", help="Deploy folder on the brick, "
                                                             "under the home if relative "
                                                             "(default: twrctl)."),
    identity: Optional[List[Path]] = typer.Option(None, "--identity", "-i", metavar="KEY",
                                                  help="Private key file (repeatable)."),
    known_hosts: Optional[Path] = typer.Option(
        None, "--known-hosts", metavar="FILE", help="Where the host key is checked (default: "
                                    "~/.ssh/known_hosts)."),
    accept_new_host_key: bool = typer.Option(
        False, "--accept-new-host-key",
        help="Trust and record a host key not known yet (a changed key: never)."),
    ask_password: bool = typer.Option(
        False, "--ask-password",
        help=f"Prompt for the password (else ${PASSWORD_ENV}, keys, the agent)."),
    timeout: Optional[float] = typer.Option(
        None, "--timeout", help="Seconds for the connection and each remote step; for "
                                "`run`, the brick's longest silence (default: 15)."),
):
    """Push a controller to an ev3dev brick over SSH, run it, probe it, read logs.

    The connection options go before or after the verb; `brick save NAME` keeps them.
    `deploy ev3 SOURCE OPTIONS...` (the spelling before the verbs) is `push SOURCE ...`.
    """
    ctx.obj = {"brick": brick, "accept_new_host_key": accept_new_host_key,
               "ask_password": ask_password,
               "given": {"host": host, "user": user, "port": port, "dir": folder,
                         "identity": [str(p) for p in identity or []],
                         "known_hosts": None if known_hosts is None else str(known_hosts),
                         "timeout": timeout}}


def _connection(ctx: typer.Context):
    """The connection the options (and --brick) give, checked before anything connects."""
    from ..deploy.connection import resolve

    conn = resolve(ctx.obj["brick"], ctx.obj["given"])
    check_ssh_options(conn.host, conn.user, conn.port, conn.identity)
    _positive(conn.timeout, "--timeout")
    return conn


@contextlib.contextmanager
def _session(ctx: typer.Context, quiet: bool):
    """(session, layout, connection) of the brick, logged in (a password asked for when
    the keys are refused and a person is there)."""
    from ..deploy import ev3 as dep
    from ..deploy.connection import open_session

    conn = _connection(ctx)
    target = conn.target(_password(ctx.obj["ask_password"]), ctx.obj["accept_new_host_key"])
    _say(quiet)(escape(f"connecting to {target.where} ..."))

    def ask():
        err_console.print("[yellow]key authentication failed[/]")
        return _password(True)

    with open_session(target, ask if sys.stdin.isatty() and not quiet else None) as sess:
        yield sess, dep.Layout(dep.resolve_root(sess.sftp.normalize("."), conn.dir)), conn


def _emit(as_json: bool, result) -> None:
    """The result's own document on stdout (``--json``)."""
    if as_json:
        emit(result.command, result.document())


# ------------------------------------------------------------------ push

def _grid(x3: str | None, x4: str | None):
    """The --x3/--x4 axes (None: the scenario's), their cells checked."""
    if x3 is not None or x4 is not None:
        from ..tables.build import THESIS_X3, THESIS_X4
        from ..io.guard.limits import MAX_TABLE_CELLS, check_cells

        g3, g4 = axis_option(x3, "x3", THESIS_X3), axis_option(x4, "x4", THESIS_X4)
        check_cells([round((g[1] - g[0]) / g[2]) + 1 for g in (g3, g4)], "--x3 x --x4",
                    MAX_TABLE_CELLS, overridable=False)
    return axis_option(x3, "x3"), axis_option(x4, "x4")


@verb("push")
def push(
    ctx: typer.Context,
    source: Path = typer.Argument(..., help="Scenario YAML (its table is built) or a table "
                                            "written by `twrctl lut`."),
    runtime: str = RuntimeOpt,
    profile: Optional[str] = typer.Option(
        None, "--profile", metavar="PATH|none",
        help="Brick profile to use (default: the one `probe` kept for this host; none: "
             "no profile)."),
    keep: int = typer.Option(5, "--keep", help="Versions to keep on the brick."),
    dry_run: bool = typer.Option(False, "--dry-run",
                                 help="List what would be sent; connect to nothing."),
    x3: Optional[str] = GridOpt("--x3", "Pitch grid in deg (scenario source)."),
    x4: Optional[str] = GridOpt("--x4", "Pitch-rate grid in deg/s (scenario source)."),
    sets: Optional[List[str]] = SetOpt,
    setting: Optional[List[str]] = typer.Option(
        None, "--setting", metavar="KEY=VALUE",
        help="A robot setting, repeatable: left_motor, right_motor, gyro_port, gyro_sign, "
             "polarity, fall_limit_deg, initial_pitch_deg, ... (twrbalance.py)."),
    as_json: bool = JsonOpt,
):
    """Send a table and the program, check them on the brick, make them current.

    A new version folder, checked by sha256 and by the program's own self-check on the
    brick, becomes `current`; the version before stays `previous` (for `rollback`)."""
    from ..deploy import actions

    if keep < 1:
        raise UserError("--keep must be >= 1")
    conn, say = _connection(ctx), _say(as_json)
    p = actions.prepare_push(source, conn.host, _settings(setting or []), sets, *_grid(x3, x4),
                             profile=None if profile in (None, "none") else Path(profile),
                             use_profile=profile != "none", runtime=runtime)
    for note in p.notes:
        say(f"[yellow]note:[/] {escape(note)}")
    say(escape(actions.table_line(p.bundle.table)))
    if dry_run:
        return _dry_run(actions.dry_run(p, conn.host, conn.dir, conn.where), as_json)
    with _session(ctx, as_json) as (sess, layout, conn):
        done = actions.push(sess, p, layout, conn.host, keep=keep, progress=say)
    rep = done.report
    if not as_json:
        console.print("[green]deployed[/] " + escape(
            f"{rep.version} to {conn.where}:{layout.root}"
            + (" (unchanged)" if rep.unchanged else "")
            + (f"; previous: {rep.previous}" if rep.previous else "")), highlight=False)
    _emit(as_json, done)


def _dry_run(planned, as_json: bool) -> None:
    _emit(as_json, planned)
    if not as_json:
        console.print("[bold]dry run[/]: nothing is sent", highlight=False)
        for ln in planned.plan:
            console.print(ln, highlight=False, soft_wrap=True, markup=False)


# ------------------------------------------------------------------ run, stop

@verb("run")
def run(
    ctx: typer.Context,
    duration: Optional[float] = typer.Option(None, "--duration", metavar="S",
                                             help="Stop after S seconds."),
    link_timeout: float = typer.Option(1.0, "--link-timeout", metavar="S",
                                       help="The robot stops its motors when it has not "
                                            "heard from this computer for S seconds (at "
                                            "most 1 s is wise)."),
    detached: bool = typer.Option(False, "--detached",
                                  help="Start the program and return; it runs without this "
                                       "computer until the brick's stop button, its "
                                       "--duration or a fault."),
    realtime: bool = RealtimeOpt,
    as_json: bool = JsonOpt,
):
    """Start the current version and watch it until it stops.

    A live line shows the run; Ctrl-C stops the robot; exit 1 when it ended by a fault."""
    from ..deploy import actions

    _positive(duration, "--duration")
    _positive(link_timeout, "--link-timeout")
    if detached and realtime:
        raise UserError("--realtime is for a watched run: give --detached or --realtime")
    with _session(ctx, as_json) as (sess, layout, conn):
        if detached:
            ran = actions.run(sess, layout, conn.host, duration, detached=True)
            _say(as_json)("started detached: it runs until the brick's stop button"
                          + (f" or {duration:g} s" if duration else "")
                          + "; the log stays on the brick (`log` later)")
        else:
            ran = _watch(sess, layout, conn, duration, as_json, link_timeout, realtime)
    _emit(as_json, ran)
    if not detached and not ran.outcome.ok:
        raise typer.Exit(1)


def _live_printer(quiet: bool):
    """on_output for a run: live lines on one status line (a terminal), else every 10th."""
    buf, count, tty = [""], [0], err_console.is_terminal

    def out(stream, text):
        if quiet:
            return
        if stream == "err":
            err_console.print(text.rstrip("\n"), highlight=False, markup=False)
            return
        buf[0] += text
        *lines, buf[0] = buf[0].split("\n")
        for ln in lines:
            if ln.startswith("live "):
                count[0] += 1
                if tty:
                    err_console.file.write("\r" + ln[5:].ljust(78))
                    err_console.file.flush()
                elif count[0] % 10 == 1:
                    err_console.print(ln, highlight=False, markup=False)
            elif ln:
                err_console.print(("\n" if tty and count[0] else "") + ln, highlight=False,
                                  markup=False)
    return out


def _watch(sess, layout, conn, duration, quiet, link_timeout, realtime):
    """Run watched (the robot stops when this computer is silent for ``link_timeout``);
    Ctrl-C stops the robot."""
    from ..deploy import actions
    from ..deploy import ev3 as dep

    wait = duration + 120 if duration else float("inf")
    try:
        ran = actions.run(sess, layout, conn.host, duration, on_output=_live_printer(quiet),
                          timeout=wait, link_timeout=link_timeout, silence=conn.timeout,
                          realtime=realtime)
    except KeyboardInterrupt:
        err_console.print("\ninterrupted: stopping the robot", highlight=False)
        dep.stop(sess, layout)  # the program stops its motors on SIGINT
        raise
    if not quiet:
        o = ran.outcome
        colour = "green" if o.ok else "red"
        console.print(f"the program ended: [{colour}]{o.meaning}[/] (exit {o.rc})",
                      highlight=False)
    return ran


@verb("stop")
def stop(ctx: typer.Context, as_json: bool = JsonOpt):
    """Stop a running controller (SIGINT: it stops its motors)."""
    from ..deploy import actions

    with _session(ctx, as_json) as (sess, layout, conn):
        done = actions.stop(sess, layout, conn.host)
    _say(as_json)(actions.STOP_WORDS[done.state])
    _emit(as_json, done)


# ------------------------------------------------------------------ probe, status, rollback

@verb("probe")
def probe(
    ctx: typer.Context,
    option: Optional[List[str]] = typer.Option(
        None, "--option", metavar="KEY=VALUE",
        help="A probe.py option, e.g. tilt-wait=60 (repeatable)."),
    profile: Optional[Path] = typer.Option(
        None, "--profile", metavar="PATH",
        help="Where to keep the profile (default: the one for this host, which later "
             "pushes use)."),
    runtime: str = RuntimeOpt,
    realtime: bool = RealtimeOpt,
    as_json: bool = JsonOpt,
):
    """Measure the brick; keep its profile for later pushes.

    The loop period of the runtime it will run, the battery, the motors' polarity and the
    gyro's sign: follow the instructions."""
    from ..deploy import actions

    opts = list(_key_values(option or [], "--option"))
    out = None if as_json else (lambda stream, text: err_console.print(
        text.rstrip("\n"), highlight=False, markup=False))
    with _session(ctx, as_json) as (sess, layout, conn):
        got = actions.probe(sess, layout, conn.host, profile, opts, runtime, realtime,
                            on_output=out)
    if not as_json:
        console.print("[green]probed[/] " + escape(actions.probe_line(conn.host, got.path,
                                                                      got.profile)),
                      highlight=False)
    _emit(as_json, got)


@verb("status")
def status(ctx: typer.Context, as_json: bool = JsonOpt):
    """The versions on the brick, its latest log, a running controller."""
    from ..deploy import actions

    with _session(ctx, as_json) as (sess, layout, conn):
        got = actions.status(sess, layout, conn.host)
    _emit(as_json, got)
    if as_json:
        return
    st = got.status
    for k, v in st.items():
        console.print(escape(f"{k:>12}: {v}"), highlight=False)
    if st["stale_pid"]:
        console.print(f"no controller is running: pid {st['stale_pid']} in the pid file is "
                      "gone or not twrbalance (the last run was killed, e.g. by the brick's "
                      "stop button)", highlight=False)


@verb("rollback")
def rollback(ctx: typer.Context, as_json: bool = JsonOpt):
    """Make the previous version current again (checked first)."""
    from ..deploy import actions

    with _session(ctx, as_json) as (sess, layout, conn):
        done = actions.rollback(sess, layout, conn.host, progress=_say(as_json))
    if not as_json:
        console.print("[green]rolled back[/] " + escape(f"to {done.now} (was {done.was})"),
                      highlight=False)
    _emit(as_json, done)


# ------------------------------------------------------------------ logs, replay

LogDirOpt = typer.Option(Path("results/ev3"), "--log-dir", help="Where the log is put.")
FigureOpt = typer.Option(None, "--figure", metavar="PATH",
                         help="Also a picture of the log (.png, .pdf or .svg).")


def _fetch(ctx, log_dir: Path, figure: Path | None, replay: bool, as_json: bool) -> None:
    from ..deploy import actions
    from ..io.guard.targets import check_folder, check_output

    check_folder(log_dir, "--log-dir")
    if check_figure(figure) is not None:
        check_output(figure, "--figure")
    with _session(ctx, as_json) as (sess, layout, conn):
        got = actions.fetch(sess, layout, log_dir, figure, replay, host=conn.host)
    if not as_json:
        if got.replay is not None:
            console.print(got.replay.line(), highlight=False)
        console.print(escape(got.line()), highlight=False)
    _emit(as_json, got)


@verb("log")
def log(ctx: typer.Context, log_dir: Path = LogDirOpt, figure: Optional[Path] = FigureOpt,
        as_json: bool = JsonOpt):
    """Copy the latest run log here and summarise it."""
    _fetch(ctx, log_dir, figure, False, as_json)


@verb("replay")
def replay_latest(ctx: typer.Context, log_dir: Path = LogDirOpt,
                  figure: Optional[Path] = FigureOpt, as_json: bool = JsonOpt):
    """Fetch the latest run log and its table; replay the run and compare.

    As `twrctl replay LOG` does; the plot is <log>.replay.png."""
    _fetch(ctx, log_dir, figure, True, as_json)


# ------------------------------------------------------------------ kept connections

@verb("save", brick_app)
def brick_save(ctx: typer.Context, name: str = typer.Argument(..., help="e.g. lab")):
    """Keep the connection options given (over --brick's) as NAME."""
    from ..deploy import connection

    path = connection.save(name, _connection(ctx))
    console.print(escape(f"kept {name} in {path}: use --brick {name} (or "
                         f"${connection.BRICK_ENV}={name})"), highlight=False)


@verb("list", brick_app)
def brick_list(ctx: typer.Context):
    """List the kept connections."""
    from ..deploy import connection

    for name in connection.names():
        c = connection.load(name)
        console.print(escape(f"{name:>12}: {c.where} {c.dir}"
                             + "".join(f" -i {k}" for k in c.identity)), highlight=False)


@verb("forget", brick_app)
def brick_forget(ctx: typer.Context, name: str = typer.Argument(...)):
    """Remove the connection kept as NAME."""
    from ..deploy import connection

    if not connection.forget(name):
        raise UserError(f"no brick connection named {name} ({connection.path_of(name)})")
    console.print(escape(f"forgot {name}"), highlight=False)


# ------------------------------------------------------------------ twrctl replay LOG

@app.command("replay")
@guarded
@_user_errors
def replay_cmd(
    log: Path = typer.Argument(..., help="A run log fetched with `twrctl deploy ev3 log`."),
    table: Optional[Path] = typer.Option(None, "--table",
                                         help="The table the run used (default: "
                                              "<log>.table.json beside the log)."),
    output: Optional[Path] = typer.Option(None, "-o", "--output",
                                          help="Plot PNG (default: <log>.replay.png)."),
    as_json: bool = typer.Option(False, "--json", help="Print a machine-readable summary."),
):
    """Re-simulate a robot run with its logged dt, battery and start; compare measured
    and predicted pitch, wheel angle and duty (RMS difference) and plot them."""
    from ..deploy.replay import replay_log
    from ..deploy.runlog import read_log

    run_log = read_log(log)
    table = table or log.with_suffix(".table.json")
    if not table.exists():
        raise UserError(f"{table}: no such table (give the run's table with --table)")
    rep = replay_log(run_log, table, png=output or log.with_suffix(".replay.png"))
    if as_json:
        emit(rep.command, rep.document())
    else:
        console.print(rep.line(), highlight=False)
