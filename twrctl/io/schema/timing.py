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
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Optional

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..guard.messages import field_path
from .paths import beside

DEFAULT_PROFILE = "ev3dev-stretch-py35"
# the one default controller period [s]: `implementation.period`'s, and the robot's for a
# table or scenario that names none. The default profile holds 14 ms with margin
# (`twrctl lut --timing ev3dev-stretch-py35` says so); Pybricks' Gyro Boy runs at 15 ms on
# ev3dev (the thesis's 4 ms ran on LEGO's firmware); results/period/ compares periods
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
    speed_reads: int = Field(0, ge=0)  # the tacho speed reads among reads_per_loop
    margin: float = Field(1.5, ge=1, allow_inf_nan=False)
    sources: dict[str, str] = {}
    # a brick profile's wiring and measured period (`deploy ev3 --probe`; checked by
    # twrctl.deploy.profile.BrickProfile); the timing above is all a simulation reads
    brick: Optional[dict] = None

    def loop_cost_s(self, reads: int | None = None, writes: int | None = None) -> float:
        """Mean cost of one loop: its reads, its writes and the arithmetic [s]."""
        r = self.reads_per_loop if reads is None else reads
        w = self.writes_per_loop if writes is None else writes
        return r * self.sysfs_read_s + w * self.sysfs_write_s + self.compute_s

    def for_estimator(self, wheel_rate: str) -> "TimingProfile":
        """The profile of a program whose wheel-rate estimator is ``wheel_rate``: only
        ``speed`` reads the tacho speed."""
        if wheel_rate == "speed" or not self.speed_reads:
            return self
        return self.model_copy(update={"reads_per_loop": max(0, self.reads_per_loop
                                                             - self.speed_reads),
                                       "speed_reads": 0})

    def holds(self, period_s: float) -> bool:
        """Whether a loop of this cost fits in ``period_s`` with the profile's margin."""
        return self.loop_cost_s() * self.margin <= period_s

    def min_period_s(self) -> float:
        """The shortest period held with margin, rounded up to whole milliseconds [s]."""
        return round(math.ceil(self.loop_cost_s() * self.margin * 1e3 - 1e-9) * 1e-3, 9)

    def actuation_delay_s(self) -> float:
        """Computation delay of one loop [s]: from the mean sampling instant (the middle of
        the reads) to the mean instant the duty writes land (the program reads every
        sensor, computes, then writes the motors one after the other)."""
        w = self.writes_per_loop
        return (0.5 * self.reads_per_loop * self.sysfs_read_s + self.compute_s
                + (0.5 * (w + 1) * self.sysfs_write_s if w else 0.0))

    def period_check(self, period_s: float) -> "PeriodCheck":
        """Whether this brick runs a loop at ``period_s``, with or without margin."""
        return PeriodCheck(self.name, float(period_s), self.loop_cost_s(), self.min_period_s(),
                           self.margin)


@dataclass(frozen=True)
class PeriodCheck:
    """A controller period against a timing profile (all times in seconds)."""

    profile: str
    period_s: float
    loop_cost_s: float
    min_period_s: float
    margin: float

    @property
    def runs(self) -> bool:
        """The loop fits in the period at all (below it, every tick overruns)."""
        return self.loop_cost_s <= self.period_s

    @property
    def holds(self) -> bool:
        """The loop fits with the profile's margin (jitter, spikes, a busy brick)."""
        return self.min_period_s <= self.period_s + 1e-12

    def describe(self) -> str:
        p, c, mn = self.period_s * 1e3, self.loop_cost_s * 1e3, self.min_period_s * 1e3
        head = f"period {p:g} ms against timing profile {self.profile} (loop cost {c:.2g} ms"
        if self.holds:
            return f"{head}, {self.period_s / self.loop_cost_s:.2g}x): held with margin"
        if self.runs:
            return (f"{head}): runs without the {self.margin:g}x margin; the shortest period "
                    f"it holds with margin is {mn:g} ms")
        return (f"{head}): the brick cannot hold it, every tick would overrun; the shortest "
                f"period it holds is {mn:g} ms")

    def as_dict(self) -> dict:
        return {"profile": self.profile, "period_s": self.period_s,
                "loop_cost_s": self.loop_cost_s, "min_period_s": self.min_period_s,
                "runs": self.runs, "holds": self.holds}


# The brick's memory (ev3dev-notes, "Hardware": TI Sitara AM1808, 64 MB RAM, 16 MB flash,
# microSD; zram swap because 64 MB "can run out of RAM rather quickly"). ev3dev boots and
# runs from the microSD card, so a table's file size is not the constraint (the 5 MB of
# free flash is the stock LEGO firmware's); the program's RAM is.
BRICK_RAM_BYTES = 64 * 1024 * 1024
STORAGE_NOTE = "ev3dev runs from the SD card: storage is not the constraint"


class TimingProfileError(ValueError):
    """A profile that cannot be found or read, in one line."""


def packaged_profiles() -> list[str]:
    """Names of the profiles shipped in twrctl/data/timing/."""
    d = resources.files("twrctl") / "data" / "timing"
    return sorted(f.name[:-5] for f in d.iterdir() if f.name.endswith(".json"))


def load_profile(name_or_path: str | Path = DEFAULT_PROFILE) -> TimingProfile:
    """A packaged profile by name, or a profile JSON file by path.

    Raises :class:`TimingProfileError` (a ValueError) with one line saying what is wrong.
    """
    p = Path(name_or_path)
    where = str(p)
    try:
        if p.suffix == ".json" or p.exists():
            text = p.read_text(encoding="utf-8")
        else:
            f = resources.files("twrctl") / "data" / "timing" / f"{name_or_path}.json"
            if not f.is_file():
                raise TimingProfileError(
                    f"no timing profile {str(name_or_path)!r}: give a profile JSON file or one "
                    f"of {', '.join(packaged_profiles())}")
            where = f"profile {name_or_path}"
            text = f.read_text(encoding="utf-8")
        return TimingProfile.model_validate(json.loads(text))
    except TimingProfileError:
        raise
    except OSError as exc:
        raise TimingProfileError(f"{where}: cannot read the timing profile "
                                 f"({exc.strerror or exc})") from None
    except json.JSONDecodeError as exc:
        raise TimingProfileError(f"{where}: not JSON ({exc.msg}, line {exc.lineno})") from None
    except UnicodeDecodeError:
        raise TimingProfileError(f"{where}: not a text (UTF-8 JSON) file") from None
    except ValidationError as exc:
        e = exc.errors()[0]
        loc = field_path(e["loc"]) or "(top level)"
        raise TimingProfileError(f"{where}: {loc}: {e['msg']}") from None


def period_report(period_s: float | None, timing: str = "none",
                  source: str | Path | None = None) -> PeriodCheck:
    """A table's period against a timing profile: the named or given one (a path relative
    to ``source``'s folder is found there), else the default profile; a table without a
    period is taken at :data:`DEFAULT_PERIOD_S`. Raises :class:`TimingProfileError`."""
    spec: str | Path = DEFAULT_PROFILE if timing.strip().lower() == "none" else timing
    path = beside(spec, source)  # a profile's path (the one rule for paths) or a name
    spec = path if path.exists() else spec
    return load_profile(spec).period_check(DEFAULT_PERIOD_S if period_s is None else period_s)
