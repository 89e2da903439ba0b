"""Annotated field types shared by the scenario schemas (range checks with clear messages)."""
from __future__ import annotations

import functools
import math
import sys
import typing
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, model_validator


def _leaves(annotation) -> set:
    """The plain types a field's annotation is made of (through Annotated, unions, lists)."""
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is Annotated:
        return _leaves(args[0])
    if args:
        return set().union(*(_leaves(a) for a in args if a is not Ellipsis))
    return {annotation}


@functools.cache
def numeric_fields(model: type[BaseModel]) -> dict[str, str]:
    """{input key: field name} of the fields of ``model`` that hold numbers only (a float
    or int, or lists of them; never a bool, a text or anything else)."""
    out = {}
    for name, info in model.model_fields.items():
        leaves = _leaves(info.annotation)
        if leaves & {float, int} and not leaves & {bool, str, Any, object}:
            out[info.alias or name] = name
    return out


def not_a_number(value: Any, path: str = "") -> str | None:
    """What makes ``value`` (a number or nested lists of them) not one: a bool (YAML's
    true/false, which Python counts as 1/0) or an integer beyond a double's range."""
    if isinstance(value, bool):
        return f"{path}: expected a number, got the boolean {str(value).lower()}"
    if isinstance(value, int) and abs(value) > sys.float_info.max:
        return (f"{path}: expected a number, got an integer of {len(str(abs(value)))} digits "
                "(beyond the range of a number)")
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            why = not_a_number(v, f"{path}[{i}]")
            if why:
                return why
    return None


class StrictModel(BaseModel):
    """Base of every schema section: unknown fields refused, defaults validated, no
    infinite or NaN number wherever a float is meant (YAML's ``.inf`` and ``.nan``), and
    no bool where a number is meant (pydantic would read true as 1)."""

    model_config = ConfigDict(extra="forbid", validate_default=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _numbers_are_numbers(cls, data: Any) -> Any:
        if isinstance(data, dict):
            for key in numeric_fields(cls).keys() & data.keys():
                why = not_a_number(data[key], key)
                if why:
                    raise ValueError(why)
        return data


def _positive(v: float) -> float:
    if not (v > 0 and math.isfinite(v)):
        raise ValueError("must be > 0")
    return v


def _at_least_one(v: int) -> int:
    if v < 1:
        raise ValueError("must be >= 1")
    return v


def non_negative(note: str = ""):
    """A validator for finite values >= 0; ``note`` is appended to the message."""
    def check(v: float) -> float:
        if not (v >= 0 and math.isfinite(v)):
            raise ValueError("must be >= 0" + (f" {note}" if note else ""))
        return v
    return AfterValidator(check)


Positive = Annotated[float, AfterValidator(_positive)]
Count = Annotated[int, AfterValidator(_at_least_one)]
POSITIVE = AfterValidator(_positive)
