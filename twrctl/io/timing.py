"""Brick timing profiles: what one control loop costs on the robot's computer.

A profile is data (``twrctl/data/timing/*.json``, or a brick profile written by
``twrctl deploy ev3 --probe``): the cost of a sysfs read and of a write, the
controller's arithmetic per loop, the loop-time jitter and its rare spikes.
The sampled simulation, the fake brick of the tests and ``lut``/``deploy`` read
it to say which controller period the brick can hold. Units: seconds.
"""
from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

DEFAULT_PROFILE = "ev3dev-stretch-py35"
# the robot's default controller period [s]: the default profile holds 9 ms with margin;
# 15 ms leaves 2.6x the loop cost (Pybricks' Gyro Boy runs at 15 ms on ev3dev), and the
# period study (results/period/) loses no stabilisable angle against 10 ms
DEFAULT_PERIOD_S = 0.015


class TimingProfile(BaseModel):
    """Per-loop costs of the robot program on one kind of brick [s]."""

    model_config = ConfigDict(extra="forbid")

    schema_: str = Field("twrctl-timing-profile/1", alias="schema")
    name: str
    description: str = ""
    sysfs_read_s: float = Field(ge=0, allow_inf_nan=False)
    sysfs_write_s: float = Field(ge=0, allow_inf_nan=False)
    compute_s: float = Field(ge=0, allow_inf_nan=False)
    jitter_sd_s: float = Field(0.0, ge=0, allow_inf_nan=False)
    spike_rate_hz: float = Field(0.0, ge=0, allow_inf_nan=False)
    spike_s: float = Field(0.0, ge=0, allow_inf_nan=False)
    reads_per_loop: int = Field(5, ge=0)
    writes_per_loop: int = Field(2, ge=0)
    margin: float = Field(1.5, ge=1, allow_inf_nan=False)
    sources: dict[str, str] = {}

    def loop_cost_s(self, reads: int | None = None, writes: int | None = None) -> float:
        """Mean cost of one loop: its reads, its writes and the arithmetic [s]."""
        r = self.reads_per_loop if reads is None else reads
        w = self.writes_per_loop if writes is None else writes
        return r * self.sysfs_read_s + w * self.sysfs_write_s + self.compute_s

    def holds(self, period_s: float) -> bool:
        """Whether a loop of this cost fits in ``period_s`` with the profile's margin."""
        return self.loop_cost_s() * self.margin <= period_s

    def min_period_s(self) -> float:
        """The shortest period held with margin, rounded up to whole milliseconds [s]."""
        return math.ceil(self.loop_cost_s() * self.margin * 1e3 - 1e-9) * 1e-3


def load_profile(name_or_path: str | Path = DEFAULT_PROFILE) -> TimingProfile:
    """A packaged profile by name, or a profile JSON file by path."""
    p = Path(name_or_path)
    if p.suffix == ".json" or p.exists():
        text = p.read_text(encoding="utf-8")
    else:
        text = (resources.files("twrctl") / "data" / "timing" / f"{name_or_path}.json").read_text(
            encoding="utf-8")
    return TimingProfile.model_validate(json.loads(text))
