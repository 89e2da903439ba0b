"""``twrctl deploy ev3``: the table-driven controller onto an ev3dev brick over SSH."""
from __future__ import annotations

import dataclasses
import functools
import getpass
import json
import os
import sys
from pathlib import Path
from typing import List, Optional

import typer

from .lut_cmd import axis_option  # --x3/--x4, shared with `twrctl lut`
from .jsondoc import emit
from .main import SetOpt, UserError, app, console, err_console, guarded
from .options import GridOpt, alias, check_figure

deploy_app = typer.Typer(no_args_is_help=True, help="Deploy a controller to a robot.")
app.add_typer(deploy_app, name="deploy")

PASSWORD_ENV = "TWRCTL_SSH_PASSWORD"


def _settings(options: dict, raw: list[str]) -> dict:
    out = {k: v for k, v in options.items() if v is not None}
    for item in raw:
        key, sep, val = item.partition("=")
        if not sep or not key.strip():
            raise UserError(f"--setting expects KEY=VALUE (VALUE in JSON), got {item!r}")
        try:
            out[key.strip()] = json.loads(val)
        except ValueError:
            out[key.strip()] = val
    if out.get("gyro_port") == "auto":
        out["gyro_port"] = None
    return out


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


def _table_json(t: dict) -> dict:
    """The brick table's summary in the --json contract's terms (units in the keys, the
    grid as {lo, hi, step})."""
    (lo3, hi3, st3), (lo4, hi4, st4) = t["grid"]
    return {"sha256": t["sha256"], "period_s": t["period_s"], "vmax_V": t["vmax"],
            "lookup": t["lookup"], "gain_count": t["gains"], "K5_V_per_rad_s": t["K5"],
            "grid": {"x3_deg": {"lo": lo3, "hi": hi3, "step": st3},
                     "x4_deg_s": {"lo": lo4, "hi": hi4, "step": st4}},
            "controller": t["controller"], "model": t["model"], "scenario": t["scenario"]}


def _password(ask: bool) -> str | None:
    if ask:
        return getpass.getpass("password for the brick: ")
    return os.environ.get(PASSWORD_ENV) or None


@deploy_app.command("ev3")
@guarded
@_user_errors
def ev3(
    source: Optional[Path] = typer.Argument(
        None, help="Scenario YAML (its table is built) or a table written by `twrctl lut`. "
                   "Omit it to --run, --rollback, --fetch-log or --status what is deployed."),
    host: str = typer.Option("ev3dev.local", "--host", help="The brick's host name or IP."),
    user: str = typer.Option("robot", "--user", help="Login on the brick."),
    port: int = typer.Option(22, "--port", help="SSH port."),
    folder: str = typer.Option("twrctl", "--dir",
                               help="Deploy folder on the brick (relative: under the home)."),
    identity: Optional[List[Path]] = typer.Option(None, "--identity", "-i",
                                                  help="Private key file (repeatable)."),
    known_hosts: Path = typer.Option(Path("~/.ssh/known_hosts"), "--known-hosts",
                                     help="known_hosts file the host key is checked against."),
    accept_new_host_key: bool = typer.Option(
        False, "--accept-new-host-key",
        help="Trust and record a host key known_hosts does not hold yet (a changed key is "
             "always refused)."),
    ask_password: bool = typer.Option(
        False, "--ask-password",
        help=f"Prompt for the password (else ${PASSWORD_ENV}, else keys and the agent)."),
    timeout: float = typer.Option(15.0, "--timeout", help="Connect timeout (s)."),
    run: bool = typer.Option(False, "--run", help="Start the deployed program with brickrun "
                                                  "and wait for it to stop."),
    duration: Optional[float] = typer.Option(None, "--duration",
                                             help="With --run: stop after this many seconds."),
    fetch_log: bool = typer.Option(False, "--fetch-log", help="Copy the latest run log here."),
    log_dir: Path = typer.Option(Path("results/ev3"), "--log-dir",
                                 help="Where --fetch-log puts logs."),
    figure: Optional[Path] = typer.Option(None, "--figure", metavar="PATH",
                                          help="With --fetch-log: also a picture (.png, "
                                               ".pdf or .svg)."),
    plot: Optional[Path] = typer.Option(None, "--plot", hidden=True),
    rollback: bool = typer.Option(False, "--rollback",
                                  help="Switch back to the previous version."),
    show_status: bool = typer.Option(False, "--status", help="Show the versions on the brick."),
    stop_program: bool = typer.Option(False, "--stop", help="Stop a running controller."),
    dry_run: bool = typer.Option(False, "--dry-run",
                                 help="List what would be sent; connect to nothing."),
    keep: int = typer.Option(5, "--keep", help="Versions to keep on the brick."),
    x3: Optional[str] = GridOpt("--x3", "Pitch grid in deg (scenario source)."),
    x4: Optional[str] = GridOpt("--x4", "Pitch-rate grid in deg/s (scenario source)."),
    sets: Optional[List[str]] = SetOpt,
    left: Optional[str] = typer.Option(None, "--left-port", help="Left motor (default outD)."),
    right: Optional[str] = typer.Option(None, "--right-port",
                                        help="Right motor (default outA)."),
    gyro: Optional[str] = typer.Option(None, "--gyro-port",
                                       help="Gyro port, e.g. in2 (default: the only gyro)."),
    gyro_sign: Optional[int] = typer.Option(None, "--gyro-sign",
                                            help="+1 or -1: the gyro's axis vs the pitch."),
    polarity: Optional[str] = typer.Option(None, "--polarity",
                                           help="Motor polarity: normal | inversed."),
    fall_limit: Optional[float] = typer.Option(None, "--fall-limit",
                                               help="Stop the motors beyond this pitch in "
                                                    "deg (default 40)."),
    initial_pitch: Optional[float] = typer.Option(None, "--initial-pitch",
                                                  help="Pitch in deg the robot is held at "
                                                       "while calibrating (default 0)."),
    setting: Optional[List[str]] = typer.Option(None, "--setting",
                                                help="Any robot setting KEY=VALUE "
                                                     "(repeatable; see twrbalance.py)."),
    as_json: bool = typer.Option(False, "--json", help="Print a machine-readable summary."),
):
    """Deploy a controller to an ev3dev brick over SSH, verify it, and optionally run it.

    The program and table go to a new versioned folder, are checked by sha256 and by
    the program's own self-check on the brick, and only then become `current`; the
    version before stays as `previous` for --rollback.
    """
    from ..deploy import AuthError
    from ..deploy import ev3 as dep
    from ..deploy.ssh import Session, Target

    plot = check_figure(alias(figure, plot, "--plot", "--figure"))
    if source is not None and rollback:
        raise UserError("give either a table/scenario to deploy or --rollback, not both")
    if source is None and not (run or rollback or fetch_log or show_status or stop_program):
        raise UserError("nothing to do: give a scenario or table, or --run, --rollback, "
                        "--fetch-log, --status or --stop")
    if keep < 1:
        raise UserError("--keep must be >= 1")
    if duration is not None and not duration > 0:
        raise UserError("--duration must be > 0 seconds")
    if plot is not None and not fetch_log:
        raise UserError("--figure needs --fetch-log")
    quiet = as_json
    say = (lambda msg: None) if quiet else (lambda msg: err_console.print(msg, highlight=False))
    summary: dict = {"host": host, "dir": folder}
    bundle = None
    if source is not None:
        from ..deploy.tables import load_source

        src = load_source(source, sets, axis_option(x3, "x3"), axis_option(x4, "x4"))
        for note in src.notes:
            say(f"[yellow]note:[/] {note}")
        settings = dict(src.settings)
        settings.update(_settings({"left_motor": left, "right_motor": right, "gyro_port": gyro,
                                   "gyro_sign": gyro_sign, "polarity": polarity,
                                   "fall_limit_deg": fall_limit,
                                   "initial_pitch_deg": initial_pitch}, setting or []))
        settings.setdefault("log_dir", "../../logs")  # versions/<id>/ -> <dir>/logs
        bundle = dep.make_bundle(src.doc, settings, src.label)
        t = bundle.table
        summary.update(version=bundle.version, table=_table_json(t), size_bytes=bundle.size)
        say(f"table {t['sha256'][:12]}: {t['controller']} on model {t['model']}, period "
            f"{t['period_s'] * 1e3:g} ms, vmax {t['vmax']:g} V, {t['lookup']} lookup")
    if dry_run:
        where = f"{user}@{host}:{port}"
        shown = dep.Layout(folder if folder.startswith("/") else f"~/{folder}")
        lines = (dep.plan(bundle, shown, where) if bundle is not None else
                 [f"connect to {where}"])
        lines += (["switch current to previous"] if rollback else []) + \
                 ([f"stop the running controller"] if stop_program else []) + \
                 ([f"run: brickrun -r --directory={folder}/versions/<current> -- "
                   f"./{dep.PROGRAM}"] if run else []) + \
                 ([f"copy the latest log to {log_dir}"] if fetch_log else [])
        summary["plan"] = lines
        if as_json:
            emit("deploy ev3", summary)
        else:
            console.print("[bold]dry run[/]: nothing is sent", highlight=False)
            for ln in lines:
                console.print(ln, highlight=False, soft_wrap=True)
        return
    target = Target(host=host, port=port, user=user, known_hosts=known_hosts,
                    accept_new_host_key=accept_new_host_key, identities=tuple(identity or ()),
                    password=_password(ask_password), timeout=timeout)
    say(f"connecting to {target.where} ...")
    try:
        sess = Session.open(target)
    except AuthError:
        if target.password is None and sys.stdin.isatty() and not quiet:
            err_console.print("[yellow]key authentication failed[/]")
            target = dataclasses.replace(target, password=_password(True))
            sess = Session.open(target)
        else:
            raise
    rc = 0
    with sess:
        home = sess.sftp.normalize(".")
        layout = dep.Layout(dep.resolve_root(home, folder))
        summary["dir"] = layout.root
        if bundle is not None:
            rep = dep.deploy(sess, bundle, layout, keep=keep, progress=say)
            summary.update(version=rep.version, previous=rep.previous, unchanged=rep.unchanged,
                           removed=rep.removed)
            if not quiet:
                console.print(f"[green]deployed[/] {rep.version} to {target.where}:"
                              f"{layout.root}" + (" (unchanged)" if rep.unchanged else "")
                              + (f"; previous: {rep.previous}" if rep.previous else ""),
                              highlight=False)
        if rollback:
            was, now = dep.rollback(sess, layout, progress=say)
            summary.update(rolled_back_from=was, current=now)
            if not quiet:
                console.print(f"[green]rolled back[/] to {now} (was {was})", highlight=False)
        if stop_program:
            stopped = dep.stop(sess, layout)
            summary["stopped"] = stopped
            say("sent SIGINT to the controller" if stopped else "no controller was running")
        if run:
            rc = _run(sess, layout, duration, quiet, dep)
            summary.update(exit_code=rc, stop=dep.exit_meaning(rc))
        if fetch_log:
            from ..deploy.runlog import plot_log, read_log

            path = dep.fetch_log(sess, layout, log_dir)
            log = read_log(path)
            summary["log"] = log.summary()
            if plot is not None:
                summary["figure"] = str(plot_log(log, plot))
            if not quiet:
                s = log.summary()
                console.print(f"log {path}: {s['loops']} loops over {s['duration_s']:.2f} s, "
                              f"dt mean {s['dt_mean_ms'] or 0:.2f} ms (max "
                              f"{s['dt_max_ms'] or 0:.2f}), busy mean "
                              f"{s['busy_mean_ms'] or 0:.2f} ms; stop: {log.reason}",
                              highlight=False)
        if show_status:
            st = dep.status(sess, layout)
            summary["status"] = st
            if not quiet:
                for k, v in st.items():
                    console.print(f"{k:>12}: {v}", highlight=False)
    if as_json:
        emit("deploy ev3", summary)
    if rc != 0:
        raise typer.Exit(1)


def _run(sess, layout, duration, quiet, dep) -> int:
    args = ["--duration", f"{duration:g}"] if duration else []
    out = (lambda stream, text: None) if quiet else (
        lambda stream, text: err_console.print(text.rstrip("\n"), highlight=False,
                                               markup=False))
    timeout = duration + 60 if duration else float("inf")
    try:
        rc = dep.run(sess, layout, args, on_output=out, timeout=timeout)
    except KeyboardInterrupt:
        dep.stop(sess, layout)  # the program stops its motors on SIGINT
        raise
    if not quiet:
        meaning = dep.exit_meaning(rc)
        colour = "green" if rc == 0 else "red"
        console.print(f"the program ended: [{colour}]{meaning}[/] (exit {rc})", highlight=False)
    return rc
