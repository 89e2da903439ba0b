"""Brick profiles: what ``twrctl deploy ev3 probe`` measured on one brick.

A brick profile is a timing profile (:class:`twrctl.io.schema.timing.TimingProfile`:
read, write and arithmetic costs, jitter, spikes, measured) plus a ``brick``
section: the period it holds, its wiring (each motor's polarity, the gyro's
sign) and the battery when probed. It is kept on the host per brick
(``$XDG_CONFIG_HOME/twrctl/bricks/<host>.json``) and later deploys of that
brick use it: its wiring becomes the robot's settings, and a table whose
period is shorter than the brick holds is refused before anything is sent.
"""
from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..io.guard.messages import field_path
from ..io.schema.timing import TimingProfile
from . import DeployError

Polarity = Literal["normal", "inversed"]


class BrickInfo(BaseModel):
    """The probed brick: wiring and the period it holds (seconds, volts, degrees)."""

    model_config = ConfigDict(extra="allow")

    loop_period_s: float = Field(gt=0, allow_inf_nan=False)
    period_s: float = Field(gt=0, allow_inf_nan=False)  # held with the profile's margin
    battery_v: float = Field(gt=0, allow_inf_nan=False)
    gyro_sign: Literal[1, -1]
    left_polarity: Polarity
    right_polarity: Polarity


class BrickProfile(TimingProfile):
    """A timing profile with a required, checked ``brick`` section."""

    brick: BrickInfo

    def timing(self) -> TimingProfile:
        """The timing part alone (what the simulations and the fake brick read)."""
        return TimingProfile.model_validate(self.model_dump(by_alias=True, exclude={"brick"}))

    def settings(self) -> dict:
        """The robot settings this brick's wiring needs."""
        b = self.brick
        return {"gyro_sign": b.gyro_sign, "left_polarity": b.left_polarity,
                "right_polarity": b.right_polarity}


def default_path(host: str) -> Path:
    base = Path(os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config")
    return base / "twrctl" / "bricks" / (re.sub(r"[^A-Za-z0-9._-]", "_", host) + ".json")


def parse(text: str, source: str) -> BrickProfile:
    try:
        return BrickProfile.model_validate(json.loads(text))
    except ValueError as exc:
        if isinstance(exc, ValidationError):
            err = exc.errors()[0]
            where = field_path(err["loc"])
            raise DeployError(f"{source}: {where}: {err['msg']} (a brick profile written by "
                              "`twrctl deploy ev3 probe`)") from None
        raise DeployError(f"{source}: not a brick profile (not valid JSON: {exc})") from None


def read_profile(path: Path) -> BrickProfile:
    """The brick profile in the JSON file at ``path``; DeployError naming the file."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise DeployError(f"{path}: cannot read the brick profile ({exc.strerror})") from None
    return parse(text, str(path))


def check_period(profile: BrickProfile, period_s: float, source: str, label: str) -> None:
    """Refuse a table faster than the brick holds, naming the period and the fix."""
    held = profile.brick.period_s
    if period_s < held - 1e-9:
        ms = round(held * 1e3)
        raise DeployError(
            f"{label}: period_s: the table runs every {period_s * 1e3:g} ms, but this brick "
            f"holds {ms} ms (loop {profile.brick.loop_period_s * 1e3:.2f} ms x margin "
            f"{profile.margin:g}, probed: {source}); rebuild the table for {ms} ms or more: "
            f"twrctl deploy ev3 push SCENARIO.yaml --set \"implementation.period={ms} ms\"")
