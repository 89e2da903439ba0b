"""What each ``twrctl deploy ev3`` verb did, as results with their ``--json`` document.

Each verb's library function (:mod:`twrctl.deploy.actions`) returns one of these;
``document()`` is the dict the command prints (through :mod:`twrctl.api.jsondoc`) and
validates against the contract model ``Deploy`` (:mod:`twrctl.api.contract`): the
brick (``host``), its deploy folder (``dir``) and the verb's own keys.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from . import ev3 as dep

COMMAND = "deploy ev3"


@dataclass
class VerbResult:
    """The brick and its deploy folder; a verb adds its own keys (:meth:`keys`)."""

    host: str
    dir: str
    command: ClassVar[str] = COMMAND

    def keys(self) -> dict:
        return {}

    def document(self) -> dict:
        """The ``--json`` document's data (the contract's ``Deploy``)."""
        return {"host": self.host, "dir": self.dir, **self.keys()}


def table_summary(t: dict) -> dict:
    """The brick table's summary in the --json contract's terms (units in the keys, the
    grid as {lo, hi, step})."""
    (lo3, hi3, st3), (lo4, hi4, st4) = t["grid"]
    return {"sha256": t["sha256"], "period_s": t["period_s"], "vmax_V": t["vmax"],
            "lookup": t["lookup"], "gain_count": t["gains"], "K5_V_per_rad_s": t["K5"],
            "grid": {"x3_deg": {"lo": lo3, "hi": hi3, "step": st3},
                     "x4_deg_s": {"lo": lo4, "hi": hi4, "step": st4}},
            "controller": t["controller"], "model": t["model"], "scenario": t["scenario"]}


@dataclass
class Pushed(VerbResult):
    """``push``: the bundle sent (``report``), or with ``--dry-run`` the ``plan``."""

    bundle: dep.Bundle = None
    profile: Path | None = None  # the brick profile whose wiring it uses
    plan: list[str] | None = None
    report: dep.Report | None = None

    def keys(self) -> dict:
        out = {"profile": str(self.profile)} if self.profile else {}
        out.update(version=self.bundle.version, table=table_summary(self.bundle.table),
                   size_bytes=self.bundle.size)
        if self.plan is not None:
            out["plan"] = self.plan
        if self.report is not None:
            r = self.report
            out.update(version=r.version, previous=r.previous, unchanged=r.unchanged,
                       removed=r.removed)
        return out


@dataclass
class Ran(VerbResult):
    """``run``: how the program ended (None: started ``--detached``)."""

    outcome: dep.RunOutcome | None = None

    def keys(self) -> dict:
        o = self.outcome
        if o is None:
            return {}
        return {"exit_code": o.rc, "stop": o.meaning,
                "stop_button": o.stop_button or o.old_brickrun_signal}


@dataclass
class Stopped(VerbResult):
    """``stop``: "stopped", "stale" or "none" (the pid file's state)."""

    state: str = "none"

    def keys(self) -> dict:
        return {"stopped": self.state == "stopped", "pid_file": self.state}


@dataclass
class Probed(VerbResult):
    """``probe``: the profile measured and where it is kept."""

    path: Path = None
    profile: object = None  # twrctl.deploy.profile.BrickProfile

    def keys(self) -> dict:
        b = self.profile.brick
        return {"probe": {"profile": str(self.path), "period_s": b.period_s,
                          "loop_period_s": b.loop_period_s, "gyro_sign": b.gyro_sign,
                          "left_polarity": b.left_polarity,
                          "right_polarity": b.right_polarity, "battery_v": b.battery_v}}


@dataclass
class Status(VerbResult):
    """``status``: the versions, the latest log, a running controller."""

    status: dict = field(default_factory=dict)

    def keys(self) -> dict:
        return {"status": self.status}


@dataclass
class RolledBack(VerbResult):
    """``rollback``: the version left and the one current now."""

    was: str | None = None
    now: str | None = None

    def keys(self) -> dict:
        return {"rolled_back_from": self.was, "current": self.now}


@dataclass
class Fetched(VerbResult):
    """``log``, ``replay``: a run log copied from the brick, with its picture and its
    replay if asked for."""

    path: Path = None
    log: object = None  # twrctl.deploy.runlog.RunLog
    figure: Path | None = None
    replay: object | None = None  # twrctl.deploy.replay.Replay

    def summary(self) -> dict:
        out = {"log": self.log.summary()}
        if self.figure is not None:
            out["figure"] = str(self.figure)
        if self.replay is not None:
            out["replay"] = self.replay.summary()
        return out

    keys = summary

    def line(self) -> str:
        s = self.log.summary()
        return (f"log {self.path}: {s['loops']} loops over {s['duration_s']:.2f} s, dt mean "
                f"{s['dt_mean_ms'] or 0:.2f} ms (max {s['dt_max_ms'] or 0:.2f}), busy mean "
                f"{s['busy_mean_ms'] or 0:.2f} ms; stop: {self.log.reason}"
                + (f"; the mean period was off the design {s['period_warnings']} time(s)"
                   if s["period_warnings"] else ""))
