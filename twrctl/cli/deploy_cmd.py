"""``twrctl deploy ev3``: the table-driven controller onto an ev3dev brick over SSH."""
from __future__ import annotations

import dataclasses
import functools
import getpass
import json
import math
import os
import sys
from pathlib import Path
from typing import List, Optional

import typer

from .lut_cmd import axis_option  # --x3/--x4, shared with `twrctl lut`
from .jsondoc import emit
from .app import SetOpt, UserError, app, console, err_console, guarded
from .out import escape
from .options import GridOpt, alias, check_figure, check_ssh_options

deploy_app = typer.Typer(no_args_is_help=True, help="Deploy a controller to a robot.")
app.add_typer(deploy_app, name="deploy")

PASSWORD_ENV = "TWRCTL_SSH_PASSWORD"


def _key_values(items: list[str], option: str, expected: str = "KEY=VALUE"):
    """``KEY=VALUE`` option values -> (key, value) pairs; a malformed one is a UserError."""
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or not key.strip():
            raise UserError(f"{option} expects {expected}, got {item!r}")
        yield key.strip(), val


def _settings(options: dict, raw: list[str]) -> dict:
    out = {k: v for k, v in options.items() if v is not None}
    for key, val in _key_values(raw, "--setting", "KEY=VALUE (VALUE in JSON)"):
        try:
            out[key] = json.loads(val)
        except ValueError:
            out[key] = val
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
    timeout: float = typer.Option(15.0, "--timeout",
                                  help="Timeout (s) of the connection and of every remote "
                                       "operation; with --run, how long the brick may be "
                                       "silent before this computer gives up."),
    run: bool = typer.Option(False, "--run", help="Start the deployed program with brickrun "
                                                  "and wait for it to stop."),
    # issue 27: the link-loss stop, separate from --timeout; a detached run is explicit
    link_timeout: float = typer.Option(1.0, "--link-timeout", metavar="S",
                                       help="With --run: the robot stops its motors when it "
                                            "has not heard from this computer for S seconds "
                                            "(at most 1 s is wise)."),
    detached: bool = typer.Option(False, "--detached",
                                  help="With --run: start the program and return; it runs "
                                       "without this computer until the brick's stop "
                                       "button, its --duration or a fault."),
    probe: bool = typer.Option(False, "--probe",
                               help="Measure the brick (loop period, battery, motor "
                                    "polarity, gyro sign: follow the instructions) and keep "
                                    "its profile for later deploys."),
    probe_option: Optional[List[str]] = typer.Option(
        None, "--probe-option", help="A probe.py option KEY=VALUE, e.g. tilt-wait=60 "
                                     "(repeatable)."),
    profile: Optional[Path] = typer.Option(
        None, "--profile", help="Brick profile to use (default: the one --probe kept for "
                                "this host, if any)."),
    no_profile: bool = typer.Option(False, "--no-profile",
                                    help="Ignore the brick profile kept for this host."),
    duration: Optional[float] = typer.Option(None, "--duration",
                                             help="With --run: stop after this many seconds."),
    fetch_log: bool = typer.Option(False, "--fetch-log", help="Copy the latest run log here."),
    replay: bool = typer.Option(False, "--replay",
                                help="With --fetch-log: re-simulate the run and compare "
                                     "(see `twrctl replay`)."),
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
    runtime: str = typer.Option(
        "python", "--runtime", metavar="python|c",
        help="The program on the brick: python (twrbalance.py, the default) or c (its C "
             "port, one static binary built here with arm-linux-gnueabi-gcc: holds the "
             "thesis's 4 ms); --probe measures the runtime it will run."),
    realtime: bool = typer.Option(
        False, "--realtime",
        help="C runtime only, when the brick allows it (root, or an rtprio limit): run "
             "(or --probe) the loop under SCHED_FIFO with its memory locked."),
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
    if source is None and not (run or rollback or fetch_log or show_status or stop_program
                               or probe):
        raise UserError("nothing to do: give a scenario or table, or --probe, --run, "
                        "--rollback, --fetch-log, --status or --stop")
    if replay and not fetch_log:
        raise UserError("--replay needs --fetch-log")
    if not timeout > 0:
        raise UserError("--timeout must be > 0 seconds")
    if not (link_timeout > 0 and math.isfinite(link_timeout)):
        raise UserError("--link-timeout must be > 0 seconds")
    if detached and not run:
        raise UserError("--detached needs --run (it says how the run is started)")
    if probe and source is not None:
        raise UserError("--probe measures the brick; deploy a table in a second command")
    if keep < 1:
        raise UserError("--keep must be >= 1")
    check_ssh_options(host, user, port, identity)  # before anything connects
    from ..io.limits import finite

    for name, v in (("--timeout", timeout), ("--duration", duration),
                    ("--fall-limit", fall_limit), ("--initial-pitch", initial_pitch)):
        if v is not None:
            finite(v, name)
    if duration is not None and not duration > 0:
        raise UserError("--duration must be > 0 seconds")
    if plot is not None and not fetch_log:
        raise UserError("--figure needs --fetch-log")
    if fetch_log:
        from ..io.targets import check_folder, check_output

        check_folder(log_dir, "--log-dir")
        if plot is not None:
            check_output(plot, "--figure")
    if x3 is not None or x4 is not None:
        from ..tables.build import THESIS_X3, THESIS_X4
        from ..io.limits import MAX_TABLE_CELLS, check_cells

        g3, g4 = axis_option(x3, "x3", THESIS_X3), axis_option(x4, "x4", THESIS_X4)
        check_cells([round((g[1] - g[0]) / g[2]) + 1 for g in (g3, g4)], "--x3 x --x4",
                    MAX_TABLE_CELLS, overridable=False)
    quiet = as_json
    say = (lambda msg: None) if quiet else (lambda msg: err_console.print(msg, highlight=False))
    summary: dict = {"host": host, "dir": folder}
    bundle = None
    brick = _brick_profile(host, profile, no_profile, probe)
    if brick is not None:
        summary["profile"] = str(brick[0])
    if source is not None:
        from ..deploy.source import load_source

        src = load_source(source, sets, axis_option(x3, "x3"), axis_option(x4, "x4"))
        for note in src.notes:
            say(f"[yellow]note:[/] {escape(note)}")
        settings = dict(src.settings)
        period = src.doc.get("period_s")
        if brick is None:
            if isinstance(period, (int, float)) and period > 0:
                _note_default_timing(float(period), say)
        else:
            from ..deploy.profile import check_period

            check_period(brick[1], float(period or 0), str(brick[0]), src.label)
            settings.update(brick[1].settings())
            if gyro_sign is None and polarity is None:
                say(f"brick profile {brick[0]}: gyro sign {brick[1].brick.gyro_sign:+d}, "
                    f"polarity left {brick[1].brick.left_polarity}, right "
                    f"{brick[1].brick.right_polarity}; holds {brick[1].brick.period_s * 1e3:g}"
                    " ms")
            if polarity is not None:  # an explicit --polarity is for both motors
                settings.pop("left_polarity")
                settings.pop("right_polarity")
        settings.update(_settings({"left_motor": left, "right_motor": right, "gyro_port": gyro,
                                   "gyro_sign": gyro_sign, "polarity": polarity,
                                   "fall_limit_deg": fall_limit,
                                   "initial_pitch_deg": initial_pitch}, setting or []))
        settings.setdefault("log_dir", "../../logs")  # versions/<id>/ -> <dir>/logs
        bundle = dep.make_bundle(src.doc, settings, src.label, runtime=runtime)
        t = bundle.table
        summary.update(version=bundle.version, table=_table_json(t), size_bytes=bundle.size)
        say(f"table {t['sha256'][:12]}: {t['controller']} on model {t['model']}, period "
            f"{t['period_s'] * 1e3:g} ms, vmax {t['vmax']:g} V, {t['lookup']} lookup")
    if dry_run:
        where = f"{user}@{host}:{port}"
        shown = dep.Layout(folder if folder.startswith("/") else f"~/{folder}")
        lines = (dep.plan(bundle, shown, where) if bundle is not None else
                 [f"connect to {where}"])
        lines += ([f"upload probe.py (with the program) to {folder}/probe and run it: "
                   "follow its instructions"] if probe else []) + \
                 (["switch current to previous"] if rollback else []) + \
                 ([f"stop the running controller"] if stop_program else []) + \
                 ([f"run: brickrun -r --directory={folder}/versions/<current> -- "
                   f"./{dep.PROGRAMS.get(runtime, dep.PROGRAM)}"] if run else []) + \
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
    say(escape(f"connecting to {target.where} ..."))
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
                console.print("[green]deployed[/] " + escape(
                    f"{rep.version} to {target.where}:{layout.root}"
                    + (" (unchanged)" if rep.unchanged else "")
                    + (f"; previous: {rep.previous}" if rep.previous else "")), highlight=False)
        if rollback:
            was, now = dep.rollback(sess, layout, progress=say)
            summary.update(rolled_back_from=was, current=now)
            if not quiet:
                console.print("[green]rolled back[/] " + escape(f"to {now} (was {was})"),
                              highlight=False)
        if probe:
            _probe(sess, layout, host, profile, probe_option or [], quiet, summary, dep,
                   runtime, realtime)
        if stop_program:
            state = dep.stop(sess, layout)
            summary.update(stopped=state == "stopped", pid_file=state)
            say({"stopped": "sent SIGINT to the controller (it stops its motors)",
                 "stale": "no controller is running (a stale pid file: the last run was "
                          "killed, e.g. by the brick's stop button)",
                 "none": "no controller was running"}[state])
        if run:
            if detached:
                dep.run_detached(sess, layout, ["--duration", f"{duration:g}"]
                                 if duration else [])
                say("started detached: it runs until the brick's stop button"
                    + (f" or {duration:g} s" if duration else "") + "; the log stays on the "
                    "brick (--fetch-log later)")
            else:
                outcome = _run(sess, layout, duration, quiet, dep, timeout, link_timeout,
                               realtime)
                rc = 0 if outcome.ok else (outcome.rc or 1)
                summary.update(exit_code=outcome.rc, stop=outcome.meaning,
                               stop_button=outcome.stop_button or outcome.old_brickrun_signal)
        if fetch_log:
            from ..deploy.runlog import read_log
            from ..report.runlog import plot_log

            path = dep.fetch_log(sess, layout, log_dir)
            log = read_log(path)
            summary["log"] = log.summary()
            if plot is not None:
                summary["figure"] = str(plot_log(log, plot))
            if replay:
                from ..deploy.replay import replay_log

                table_path = dep.fetch_table(sess, layout, log, path)
                rep = replay_log(log, table_path, png=path.with_suffix(".replay.png"))
                summary["replay"] = rep.summary()
                if not quiet:
                    console.print(rep.line(), highlight=False)
            if not quiet:
                s = log.summary()
                console.print(escape(f"log {path}: {s['loops']} loops over "
                                     f"{s['duration_s']:.2f} s, "
                              f"dt mean {s['dt_mean_ms'] or 0:.2f} ms (max "
                              f"{s['dt_max_ms'] or 0:.2f}), busy mean "
                              f"{s['busy_mean_ms'] or 0:.2f} ms; stop: {log.reason}"
                              + (f"; the mean period was off the design "
                                 f"{s['period_warnings']} time(s)" if s["period_warnings"]
                                 else "")), highlight=False)
        if show_status:
            st = dep.status(sess, layout)
            summary["status"] = st
            if not quiet:
                for k, v in st.items():
                    console.print(escape(f"{k:>12}: {v}"), highlight=False)
                if st["stale_pid"]:
                    console.print(f"no controller is running: pid {st['stale_pid']} in the pid "
                                  "file is gone or not twrbalance (the last run was killed, "
                                  "e.g. by the brick's stop button)", highlight=False)
    if as_json:
        emit("deploy ev3", summary)
    if rc != 0:
        raise typer.Exit(1)


def _note_default_timing(period_s: float, say) -> None:
    """No brick profile: say when the default timing profile does not hold the period."""
    from ..io.timing import load_profile

    prof = load_profile()
    check = prof.period_check(period_s)
    if not check.holds:
        say(f"[yellow]note:[/] {check.describe()}: on such a brick the program refuses to "
            "start it (it times its own loop first); `--probe` the brick to know")


def _brick_profile(host: str, path: Path | None, ignore: bool, probing: bool):
    """(path, BrickProfile) to use, or None."""
    from ..deploy.profile import default_path, read_profile

    if probing or ignore:
        return None
    if path is not None:
        return path, read_profile(path)
    p = default_path(host)
    return (p, read_profile(p)) if p.exists() else None


def _probe(sess, layout, host, path, options, quiet, summary, dep, runtime="python",
           realtime=False) -> None:
    from ..deploy.profile import default_path, parse
    from ..io.atomic import write_bytes

    args = []
    for key, val in _key_values(options, "--probe-option"):
        args += [f"--{key.lstrip('-')}", val]
    out = (lambda stream, text: None) if quiet else (
        lambda stream, text: err_console.print(text.rstrip("\n"), highlight=False,
                                               markup=False))
    data = dep.probe(sess, layout, args, on_output=out, runtime=runtime, realtime=realtime)
    prof = parse(data.decode(), f"{host}:{layout.root}/{dep.PROFILE_NAME}")
    dest = path or default_path(host)
    write_bytes(Path(dest), data)
    b = prof.brick
    summary["probe"] = {"profile": str(dest), "period_s": b.period_s,
                        "loop_period_s": b.loop_period_s, "gyro_sign": b.gyro_sign,
                        "left_polarity": b.left_polarity, "right_polarity": b.right_polarity,
                        "battery_v": b.battery_v}
    if not quiet:
        console.print(f"[green]probed[/] {host}: loop {b.loop_period_s * 1e3:.2f} ms, holds "
                      f"{b.period_s * 1e3:g} ms; battery {b.battery_v:.2f} V; gyro sign "
                      f"{b.gyro_sign:+d}; polarity left {b.left_polarity}, right "
                      f"{b.right_polarity}; kept in {dest} (later deploys to {host} use it)",
                      highlight=False)


def _run(sess, layout, duration, quiet, dep, timeout, link_timeout=1.0, realtime=False):
    """Run watched (the robot stops when this computer is silent for ``link_timeout``);
    live lines on one status line; Ctrl-C stops the robot."""
    args = ["--duration", f"{duration:g}"] if duration else []
    buf = [""]
    tty = err_console.is_terminal
    count = [0]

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

    wait = duration + 120 if duration else float("inf")
    try:
        outcome = dep.run(sess, layout, args, on_output=out, timeout=wait,
                          link_timeout=link_timeout, silence=timeout, realtime=realtime)
    except KeyboardInterrupt:
        err_console.print("\ninterrupted: stopping the robot", highlight=False)
        dep.stop(sess, layout)  # the program stops its motors on SIGINT
        raise
    if not quiet:
        colour = "green" if outcome.ok else "red"
        console.print(f"the program ended: [{colour}]{outcome.meaning}[/] (exit {outcome.rc})",
                      highlight=False)
    return outcome


@app.command("replay")
@guarded
@_user_errors
def replay_cmd(
    log: Path = typer.Argument(..., help="A run log fetched with `twrctl deploy ev3 "
                                          "--fetch-log`."),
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
        print(json.dumps(rep.summary()))
    else:
        console.print(rep.line(), highlight=False)
