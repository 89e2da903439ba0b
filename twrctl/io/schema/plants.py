"""What files and figures know of a plant: its title, units and trace panels.

The plain facts the report room draws with (it imports ``io`` only), read from the
plant registry (:mod:`twrctl.models.registry`) and the table of controller kinds.
"""
from __future__ import annotations

from dataclasses import dataclass

from ...models import registry
from ...models.kinds import fixed_gain, names
from ...models.params import EV3_BATTERY_V  # noqa: F401 (for the report room: a vmax to draw)


@dataclass(frozen=True)
class FigureFacts:
    """A plant as a trace figure shows it."""

    title: str  # "two-wheeled robot"
    panels: list  # (title, unit, state index or "u" / "u_cmd", scale from SI)
    x6: int | None  # the column of the soft constraint's input state (None: no such state)
    input_unit: str


def figure_facts(system: str) -> FigureFacts:
    """The figure facts of a registered plant (KeyError naming the known ones)."""
    pl = registry.get(system)
    return FigureFacts(pl.title, pl.trace_panels(),
                       pl.n_states if pl.has(registry.SOFT) else None, pl.input_unit)


def input_unit(system: str | None, default: str = "") -> str:
    """The unit of a plant's inputs ("V", "N"), or ``default`` for an unknown plant."""
    try:
        return registry.get(system).input_unit
    except (KeyError, registry.PlantError):
        return default


def is_fixed_gain(kind: str) -> bool:
    """A scenario's controller kind with one fixed gain (lqr, lqg: drawn dashed)."""
    return kind in names() and fixed_gain(kind)
