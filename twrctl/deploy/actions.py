"""The actions of ``twrctl deploy ev3`` (push, probe, log, replay, ...) as functions that
return what they did; the command line (:mod:`twrctl.cli.deploy_cmd`) parses and prints.

The remote steps themselves are :mod:`twrctl.deploy.ev3`'s; these put them together
with the sources, brick profiles, logs and replays of the host side.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from . import ev3 as dep
from .results import (Fetched, Probed, Pushed, Ran, RolledBack, Status, Stopped,
                      table_summary)  # noqa: F401 - table_summary: its name here before

#: robot settings the deploy folder layout needs (versions/<id>/ -> <dir>/logs)
LOG_DIR_SETTING = "../../logs"
#: settings of the robot's wiring that an explicit polarity replaces
POLARITIES = ("left_polarity", "right_polarity")


# ------------------------------------------------------------------ push

@dataclass
class Push:
    """A bundle ready to send, and what the host has to say about it."""

    bundle: dep.Bundle
    notes: list[str] = field(default_factory=list)
    profile: Path | None = None  # the brick profile whose wiring it uses


def brick_profile(host: str, path: Path | None, use: bool = True):
    """(path, BrickProfile) of the brick profile to use (``path``, else the one kept for
    ``host`` by a probe, if any), or None (``use`` False: none)."""
    from .profile import default_path, read_profile

    if not use:
        return None
    if path is not None:
        return path, read_profile(path)
    p = default_path(host)
    return (p, read_profile(p)) if p.exists() else None


def timing_note(period_s: float) -> str | None:
    """No brick profile: what to say when the default timing profile does not hold the
    period."""
    from ..io.schema.timing import load_profile

    check = load_profile().period_check(period_s)
    if check.holds:
        return None
    return (f"{check.describe()}: on such a brick the program refuses to start it (it times "
            "its own loop first); `twrctl deploy ev3 probe` the brick to know")


def profile_note(path: Path, prof) -> str:
    b = prof.brick
    return (f"brick profile {path}: gyro sign {b.gyro_sign:+d}, polarity left "
            f"{b.left_polarity}, right {b.right_polarity}; holds {b.period_s * 1e3:g} ms")


def robot_settings(src_settings: dict, given: dict, brick=None) -> dict:
    """The robot's settings: the source's, the brick profile's wiring (its period
    checked against the table's first), then the ones ``given``."""
    settings = dict(src_settings)
    if brick is not None:
        settings.update(brick[1].settings())
        if "polarity" in given:  # an explicit polarity is for both motors
            for key in POLARITIES:
                settings.pop(key)
    settings.update(given)
    if settings.get("gyro_port") == "auto":
        settings["gyro_port"] = None
    settings.setdefault("log_dir", LOG_DIR_SETTING)
    return settings


def prepare_push(source: Path, host: str, given: dict, sets=None, x3=None, x4=None,
                 profile: Path | None = None, use_profile: bool = True,
                 runtime: str = "python") -> Push:
    """The bundle of a scenario or table for the brick at ``host`` with the robot
    settings ``given`` (over the brick profile's wiring, over the source's)."""
    from .source import load_source

    src = load_source(source, sets, x3, x4)
    notes = list(src.notes)
    brick = brick_profile(host, profile, use_profile)
    period = src.doc.get("period_s")
    if brick is None:
        if isinstance(period, (int, float)) and period > 0:
            notes += [n for n in [timing_note(float(period))] if n]
    else:
        from .profile import check_period

        check_period(brick[1], float(period or 0), str(brick[0]), src.label)
        if "gyro_sign" not in given and "polarity" not in given:
            notes.append(profile_note(*brick))
    settings = robot_settings(src.settings, given, brick)
    bundle = dep.make_bundle(src.doc, settings, src.label, runtime=runtime)
    return Push(bundle, notes, brick[0] if brick else None)


def table_line(t: dict) -> str:
    return (f"table {t['sha256'][:12]}: {t['controller']} on model {t['model']}, period "
            f"{t['period_s'] * 1e3:g} ms, vmax {t['vmax']:g} V, {t['lookup']} lookup")


def dry_run(push: Push, host: str, folder: str, where: str) -> Pushed:
    """What a push would do, line by line (its ``plan``); nothing connects."""
    shown = dep.Layout(folder if folder.startswith("/") else f"~/{folder}")
    return Pushed(host, folder, push.bundle, push.profile,
                  plan=dep.plan(push.bundle, shown, where))


def push(sess, ready: Push, layout: dep.Layout, host: str, keep: int = 5,
         progress=None) -> Pushed:
    """Send the bundle, check it on the brick, make it current."""
    rep = dep.deploy(sess, ready.bundle, layout, keep=keep, progress=progress)
    return Pushed(host, layout.root, ready.bundle, ready.profile, report=rep)


# ------------------------------------------------------------------ run

def run_args(duration: float | None) -> list[str]:
    return ["--duration", f"{duration:g}"] if duration else []


def run(sess, layout: dep.Layout, host: str, duration: float | None = None,
        detached: bool = False, **watch) -> Ran:
    """Start the current version: watched until it stops (``watch``: :func:`ev3.run`'s
    options), or ``detached``."""
    if detached:
        dep.run_detached(sess, layout, run_args(duration))
        return Ran(host, layout.root)
    return Ran(host, layout.root, dep.run(sess, layout, run_args(duration), **watch))


def stop(sess, layout: dep.Layout, host: str) -> Stopped:
    """SIGINT to a running controller (it stops its motors)."""
    return Stopped(host, layout.root, dep.stop(sess, layout))


def status(sess, layout: dep.Layout, host: str) -> Status:
    return Status(host, layout.root, dep.status(sess, layout))


def rollback(sess, layout: dep.Layout, host: str, progress=None) -> RolledBack:
    """Make the previous version current again (checked first)."""
    return RolledBack(host, layout.root, *dep.rollback(sess, layout, progress=progress))


# ------------------------------------------------------------------ probe

def probe(sess, layout: dep.Layout, host: str, dest: Path | None, options: list[tuple],
          runtime: str = "python", realtime: bool = False, on_output=None) -> Probed:
    """Run the probe on the brick and keep the profile it measured at ``dest`` (default:
    the one for ``host`` that later pushes use)."""
    from ..io.guard.atomic import write_bytes
    from .profile import default_path, parse

    args = [a for key, val in options for a in (f"--{key.lstrip('-')}", val)]
    data = dep.probe(sess, layout, args, on_output=on_output, runtime=runtime,
                     realtime=realtime)
    prof = parse(data.decode(), f"{host}:{layout.root}/{dep.PROFILE_NAME}")
    dest = Path(dest or default_path(host))
    write_bytes(dest, data)
    return Probed(host, layout.root, dest, prof)


def probe_line(host: str, dest: Path, prof) -> str:
    b = prof.brick
    return (f"{host}: loop {b.loop_period_s * 1e3:.2f} ms, holds {b.period_s * 1e3:g} ms; "
            f"battery {b.battery_v:.2f} V; gyro sign {b.gyro_sign:+d}; polarity left "
            f"{b.left_polarity}, right {b.right_polarity}; kept in {dest} (later pushes to "
            f"{host} use it)")


# ------------------------------------------------------------------ logs, replay

def fetch(sess, layout: dep.Layout, log_dir: Path, figure: Path | None = None,
          replay: bool = False, host: str = "") -> Fetched:
    """Copy the latest run log into ``log_dir``; with ``figure`` also its picture; with
    ``replay`` also the run's table, and the run re-simulated (``<log>.replay.png``)."""
    from .runlog import read_log

    path = dep.fetch_log(sess, layout, log_dir)
    got = Fetched(host, layout.root, path, read_log(path))
    if figure is not None:
        from ..report.runlog import plot_log

        got.figure = plot_log(got.log, figure)
    if replay:
        from .replay import replay_log

        table = dep.fetch_table(sess, layout, got.log, path)
        got.replay = replay_log(got.log, table, png=path.with_suffix(".replay.png"))
    return got


STOP_WORDS = {"stopped": "sent SIGINT to the controller (it stops its motors)",
              "stale": "no controller is running (a stale pid file: the last run was killed, "
                       "e.g. by the brick's stop button)",
              "none": "no controller was running"}
