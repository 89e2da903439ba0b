"""Scenario section ``implementation:``: the controller as it will run on the robot.

Present, it turns a scenario into the "what will the robot do" mode
(:mod:`twrctl.sim.sampled`): the controller runs at its own ``period`` with a
zero-order hold while the plant is integrated at ``simulation.dt``; its gains
come from a lookup table (``table: build`` makes one on the fly over ``grid``,
a path reads one written by ``twrctl lut``, ``exact`` solves the Riccati
equation, continuous or discrete, at every tick); it sees quantised sensors
(gyro rate, encoders), a pitch integrated from the gyro, a wheel rate
differenced from the encoders, and drives the motors with a duty cycle
quantised in steps of the battery voltage; its ticks can jitter. ``timing`` names the brick's timing profile
(:mod:`twrctl.io.schema.timing`): it then gives the jitter (its deadline scheduler,
normal jitter, Poisson spikes) and the delay from sampling to the new duty (the
loop's reads, arithmetic and writes), and a period the brick cannot hold is
refused. ``design`` chooses gains for the continuous plant or for its
zero-order hold at the period (:mod:`twrctl.control.discrete`). Units: seconds
(``"4 ms"`` accepted), degrees, deg/s, volts, percent.
"""
from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal

from ...models.params import EV3_BATTERY_V
from .fields import StrictModel, non_negative
from ..guard.messages import brief
from .timing import DEFAULT_PERIOD_S
from pydantic import BeforeValidator, field_validator, model_validator


def check_axis(lo: float, hi: float, step: float, name: str | None = None) -> None:
    """A grid axis must be finite, increasing, evenly divided and contain 0 (the upright)."""
    pre = f"{name}: " if name else ""
    if not all(math.isfinite(v) for v in (lo, hi, step)):
        raise ValueError(f"{pre}lo, hi and step must be finite numbers")
    if not step > 0:
        raise ValueError(f"{pre}step must be > 0, got {step:g}")
    if not lo < hi:
        raise ValueError(f"{pre}lo ({lo:g}) must be below hi ({hi:g})")
    n = (hi - lo) / step
    if abs(n - round(n)) > 1e-9 * max(1.0, abs(n)):
        raise ValueError(f"{pre}step {step:g} does not divide the range {lo:g}..{hi:g} "
                         f"({n:.6g} steps)")
    k0 = -lo / step
    if not (lo <= 0 <= hi) or abs(k0 - round(k0)) > 1e-9 * max(1.0, abs(k0)):
        raise ValueError(f"{pre}the grid {lo:g}:{hi:g}:{step:g} does not include 0 (the "
                         "upright); the table must hold the gains at the upright")


_TIME = re.compile(r"^\s*([-+]?[0-9.]+(?:[eE][-+]?[0-9]+)?)\s*(s|ms|us|µs)?\s*$")
_SCALE = {None: 1.0, "s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6}


def _seconds(v: Any) -> float:
    if isinstance(v, bool):
        raise ValueError("expected a time in seconds, got a boolean")
    if isinstance(v, (int, float)):
        return float(v)
    if isinstance(v, str):
        mt = _TIME.match(v)
        if mt:
            return float(mt.group(1)) * _SCALE[mt.group(2)]
    raise ValueError(f"expected a time such as 0.004 or '4 ms', got {brief(v)}")


Seconds = Annotated[float, BeforeValidator(_seconds)]
Resolution = Annotated[float, non_negative("(0 = no quantisation)")]




def _axis_in(v: Any) -> Any:
    if isinstance(v, str):
        parts = v.split(":")
        if len(parts) != 3:
            raise ValueError(f"expected lo:hi:step such as -20:20:1, got {brief(v)}")
        return dict(zip(("lo", "hi", "step"), parts))
    if isinstance(v, (list, tuple)):
        if len(v) != 3:
            raise ValueError(f"expected [lo, hi, step], got {len(v)} numbers")
        return dict(zip(("lo", "hi", "step"), v))
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        raise ValueError(f"expected [lo, hi, step], a mapping or a quoted 'lo:hi:step', got "
                         f"the number {brief(v)} (YAML reads an unquoted -20:20:1 as a base-60 "
                         "number: quote it)")
    return v


class TableAxisSpec(StrictModel):
    """One table axis in degrees (pitch) or deg/s (pitch rate); must contain 0."""

    lo: float
    hi: float
    step: float

    @model_validator(mode="after")
    def _check(self) -> "TableAxisSpec":
        check_axis(self.lo, self.hi, self.step)
        return self

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.lo, self.hi, self.step)


TableAxis = Annotated[TableAxisSpec, BeforeValidator(_axis_in)]


class GridSpec(StrictModel):
    """The lookup-table grid; defaults to the thesis's (appendix A.6.14)."""

    x3: TableAxis = TableAxisSpec(lo=-20, hi=20, step=1)  # pitch [deg]
    x4: TableAxis = TableAxisSpec(lo=-130, hi=130, step=5)  # pitch rate [deg/s]

    def as_tuples(self):
        return self.x3.as_tuple(), self.x4.as_tuple()


class QuantisationSpec(StrictModel):
    """Resolution of what the controller reads and writes; 0 switches one off."""

    gyro: Resolution = 1.0  # gyro rate [deg/s] (EV3 gyro: integer deg/s)
    encoder: Resolution = 1.0  # motor encoders [deg] (EV3 large motor: 360 counts/rev)
    duty: Resolution = 1.0  # motor duty cycle [% of the battery voltage]
    speed: Resolution = 1.0  # motor tacho speed [deg/s] (ev3dev `speed`: counts/s)


class JitterSpec(StrictModel):
    """Loop-time jitter: each tick's period is ``period + e``, e drawn per tick; or
    (``profile``, the default) the timing profile's: the program's deadline scheduler
    with normal jitter and Poisson spikes (none without ``implementation.timing``)."""

    kind: Literal["profile", "none", "uniform", "normal", "late"] = "profile"
    # uniform: e in [-a, a]; normal: standard deviation a (clipped at 4a); late: e in [0, a]
    amplitude: Annotated[Seconds, non_negative("seconds")] = 0.0
    seed: int = 0


class ImplementationSpec(StrictModel):
    # controller period [s]: the robot's (io/schema/timing.py: what the default brick profile holds;
    # the thesis's LEGO firmware ran 4 ms: `period: 4 ms`)
    period: Seconds = DEFAULT_PERIOD_S
    table: str = "build"  # "build" | "exact" | path of a table written by `twrctl lut`
    grid: GridSpec = GridSpec()
    lookup: Literal["nearest", "bilinear"] = "nearest"
    quantisation: QuantisationSpec = QuantisationSpec()
    battery: float | None = EV3_BATTERY_V  # V: duty % = 100 V / battery; null = ideal voltage source
    jitter: JitterSpec = JitterSpec()
    # from sampling the sensors to the new duty cycle [s]; null: the timing profile's
    # (its reads, arithmetic and writes; 0 without a profile)
    delay: Seconds | None = None
    # the brick's timing profile: a packaged name (twrctl/data/timing/), the path of a
    # profile JSON (e.g. written by `twrctl deploy ev3 --probe`), or none (ideal timing)
    timing: str = "none"
    # gains designed for the continuous plant (the thesis) or for its zero-order hold at
    # `period` (dlqr; tables from the DARE of each cell's sampled model)
    design: Literal["continuous", "discrete"] = "continuous"
    pitch: Literal["gyro", "exact"] = "gyro"  # pitch integrated from the gyro rate, or exact
    # the robot's wheel-rate estimator (its config key wheel_rate): ev3dev's tacho `speed`
    # as the driver computes it (sim/tacho.py; relative to the body, plus the gyro rate),
    # the encoder position differenced over `wheel_rate_window` ticks, or the true rate
    # (no robot reads it); studies/wheel-rate.yaml compares them (the default: speed)
    wheel_rate: Literal["speed", "difference", "exact"] = "speed"
    wheel_rate_window: int = 5
    gyro_bias: float = 0.0  # constant gyro offset [deg/s] (drift of the integrated pitch)

    @field_validator("period")
    @classmethod
    def _period(cls, v: float) -> float:
        if not (v > 0 and math.isfinite(v)):
            raise ValueError("must be > 0 seconds")
        return v

    @field_validator("wheel_rate_window")
    @classmethod
    def _window(cls, v: int) -> int:
        if not 1 <= v <= 1000:
            raise ValueError("must be between 1 and 1000 ticks")
        return v

    @field_validator("battery")
    @classmethod
    def _battery(cls, v):
        if v is not None and not (v > 0 and math.isfinite(v)):
            raise ValueError("must be > 0 volts (or null for an ideal voltage source)")
        return v

    @field_validator("table")
    @classmethod
    def _table(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("expected 'build', 'exact' or the path of a table file")
        return v

    @field_validator("timing")
    @classmethod
    def _timing_name(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("expected none, a timing profile's name or the path of one")
        return v.strip()

    @property
    def has_timing(self) -> bool:
        return self.timing.lower() != "none"

    @model_validator(mode="after")
    def _timing(self) -> "ImplementationSpec":
        if self.delay is not None and not 0 <= self.delay < self.period:
            raise ValueError(f"delay: must be >= 0 and below the period ({self.period:g} s)")
        j = self.jitter
        if j.kind == "profile" and j.amplitude:
            raise ValueError("jitter.amplitude: the profile's jitter has no amplitude (it "
                             "comes from implementation.timing); use kind uniform, normal "
                             "or late for an amplitude of your own")
        reach = {"none": 0.0, "profile": 0.0, "uniform": j.amplitude,
                 "normal": 4 * j.amplitude, "late": 0.0}[j.kind]
        if reach >= self.period:
            raise ValueError(f"jitter.amplitude: {j.amplitude:g} s lets a period reach 0 "
                             f"(period {self.period:g} s)")
        return self
