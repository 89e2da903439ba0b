"""Replay a robot run: re-simulate it as logged and compare with what the robot measured.

The run log of ``twrbalance.py`` holds every loop's time, the estimates the
program acted on (pitch, wheel angle, their rates), the duty it wrote and the
battery. The replay runs twrctl's sampled simulation
(:func:`twrctl.sim.sampled.simulate_sampled`) of the EV3 robot with the
logged controller ticks (the real dt sequence), the mean logged battery, the
logged initial pitch (at rest: the robot is held still until the start), a new duty acting after the logged busy
time of the loops that wrote one (median), and the table the robot ran. Measured and predicted pitch,
wheel angle and duty are compared as the controller saw them, at its ticks,
by their RMS difference: a model that matches the robot replays its run
closely; a model error (a heavier body, other motors, friction) shows as a
larger difference.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from ..models.params import EV3_BATTERY_V
from . import DeployError
from .runlog import RunLog

DT = 1e-4  # plant step [s]
COMPARED = (("pitch_deg", "pitch [deg]"), ("wheel_deg", "wheel angle [deg]"),
            ("duty", "duty [%]"))


@dataclass
class Replay:
    log: RunLog
    t: np.ndarray  # the logged loop times [s]
    measured: dict[str, np.ndarray]
    predicted: dict[str, np.ndarray]
    rms: dict[str, float]  # RMS(measured - predicted), keyed as COMPARED, with units
    verdict: str  # the simulation's own verdict on the replayed run
    png: Path | None = None
    command: ClassVar[str] = "replay"

    def summary(self) -> dict:
        return {"log": str(self.log.path), "loops": int(self.t.size),
                "rms_pitch_deg": self.rms["pitch_deg"], "rms_wheel_deg": self.rms["wheel_deg"],
                "rms_duty_pct": self.rms["duty"], "simulated": self.verdict,
                "plot": str(self.png) if self.png else None}

    def document(self) -> dict:
        """The ``twrctl replay LOG --json`` document's data (the contract's ``Replay``)."""
        return self.summary()

    def line(self) -> str:
        return (f"replay of {self.log.path.name} ({self.t.size} loops): RMS measured - "
                f"predicted: pitch {self.rms['pitch_deg']:.3g} deg, wheel "
                f"{self.rms['wheel_deg']:.3g} deg, duty {self.rms['duty']:.3g} %"
                + (f"; plot {self.png}" if self.png else ""))


def robot_scenario(log: RunLog, table_meta: dict) -> dict:
    """The scenario of the logged run (the EV3 robot, as twrctl's robot scenarios)."""
    h = log.header
    cfg = h.get("config") or {}
    d = log.data
    # a new duty acts once the loop has written it: the busy time of loops that changed it
    changed = np.flatnonzero(np.diff(d["duty"]) != 0) + 1
    busy = float(np.median(d["busy"][changed])) if changed.size else 0.0
    period = float(h["period_s"])
    delay = min(round(busy / DT) * DT, period - DT)
    duration = float(d["t"][-1]) + period
    return {
        "name": f"replay of {log.path.name}",
        "plant": {"system": "twr", "params": "ev3", "motor": "ev3-large"},
        "model": table_meta.get("model") or "A",
        "controller": {"kind": "lqr", "Q": [20, 1, 1, 1, 5], "R": [10, 10]},
        "saturation": {"kind": "hard", "vmax": float(h.get("vmax") or EV3_BATTERY_V)},
        # held still until the start (the start cue makes sure): at rest, at the pitch the
        # program estimated (its gyro noise at the first tick is not a motion)
        "initial": {"pitch": float(d["pitch_deg"][0]), "pitch_rate": 0.0},
        "simulation": {"dt": DT, "duration": round(duration / DT) * DT, "integrator": "rk4"},
        "criterion": {"window": min(1.0, 0.5 * duration)},
        "implementation": {
            "period": period, "table": "build", "lookup": h.get("lookup", "nearest"),
            "quantisation": {"gyro": 1, "encoder": 1, "duty": 1, "speed": 1},
            "battery": float(np.mean(d["battery_v"])), "pitch": "gyro",
            "wheel_rate": cfg.get("wheel_rate", "speed"),
            "wheel_rate_window": int(cfg.get("wheel_rate_window", 5)), "delay": delay},
    }


def log_ticks(t: np.ndarray) -> np.ndarray:
    """Plant steps between the logged loops (the real dt sequence on the DT grid)."""
    steps = np.round((np.asarray(t) - t[0]) / DT).astype(np.int64)  # no rounding drift
    return np.maximum(1, np.diff(steps))


def replay_log(log: RunLog, table_path: str | Path, png: str | Path | None = None) -> Replay:
    from ..io.schema.scenario import ScenarioError, validate
    from ..sim.sampled import simulate_sampled
    from ..sim.setup import problem_from_scenario
    from ..tables.formats import read as read_table
    from ..tables.table import LutError

    d = log.data
    if d["t"].size < 3:
        raise DeployError(f"{log.path}: {d['t'].size} loops logged: nothing to replay")
    every = int((log.header.get("config") or {}).get("log_every", 1))
    if every != 1:
        raise DeployError(f"{log.path}: the run logged every {every}th loop; a replay needs "
                          "every loop's dt (log_every 1)")
    try:
        table = read_table(table_path)
    except LutError as exc:
        raise DeployError(str(exc)) from None
    if table.sha256() != log.header.get("table_sha256"):
        raise DeployError(f"{table_path}: not the table of the run (sha256 "
                          f"{table.sha256()[:12]}, the log says "
                          f"{str(log.header.get('table_sha256'))[:12]})")
    try:
        sc = validate(robot_scenario(log, table.meta), source=str(log.path))
        problem = problem_from_scenario(sc, source=str(log.path))
        ticks = log_ticks(d["t"])
        res = simulate_sampled(problem, sc.implementation, table, ticks=ticks)
    except ScenarioError as exc:
        raise DeployError(f"{log.path}: cannot replay this run: {exc}") from None
    # the controller's view at each of its ticks: the step of tick k is sum(ticks[:k])
    steps = np.concatenate([[0], np.cumsum(ticks)])
    steps = steps[steps < res.y.shape[0]]
    n = steps.size
    vb = float(sc.implementation.battery)
    acts = np.minimum(steps + int(round(sc.implementation.delay / DT)), res.u.shape[0] - 1)
    predicted = {"pitch_deg": np.degrees(res.y[steps, 2]),
                 "wheel_deg": np.degrees(res.y[steps, 0]),
                 "duty": res.u[acts, 0] * 100.0 / vb}  # the duty of tick k, once it acts
    measured = {k: d[k][:n] for k, _ in COMPARED}
    rms = {k: float(np.sqrt(np.mean((measured[k] - predicted[k]) ** 2))) for k, _ in COMPARED}
    rep = Replay(log, d["t"][:n], measured, predicted, rms, res.verdict.outcome)
    if png is not None:
        rep.png = plot_replay(rep, png)
    return rep


def plot_replay(rep: Replay, png: str | Path) -> Path:
    """Measured against predicted pitch, wheel angle and duty, with their RMS difference."""
    from ..report.runlog import plot_replay as draw

    return draw(rep, png, COMPARED)
