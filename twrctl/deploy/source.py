"""The table to deploy: a table file, or the table of a scenario (as its simulation uses it).

Whatever the source, the result is the twrctl-lut JSON document the robot
reads, checked against the EV3 robot: a two-wheeled robot with ev3-large
motors, K1..K4 (+K5), a grid holding the upright, a period. A scenario's
``implementation`` section decides the grid, lookup and period and the
robot's wheel-rate estimate, so the program runs what ``twrctl simulate``
simulates for that scenario.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from ..io.schema.timing import DEFAULT_PERIOD_S
from ..models.params import EV3_BATTERY_V
from . import DeployError

SCENARIO_SUFFIXES = (".yaml", ".yml")


@dataclass
class Source:
    doc: dict  # twrctl-lut JSON
    label: str  # for messages and VERSION.json
    settings: dict = field(default_factory=dict)  # robot settings implied by the source
    notes: list[str] = field(default_factory=list)


def is_scenario(path: Path) -> bool:
    return path.suffix.lower() in SCENARIO_SUFFIXES


def _doc(table) -> dict:
    from ..tables.formats import to_json
    return json.loads(to_json(table))


def from_table_file(path: Path) -> Source:
    """A table written by ``twrctl lut`` (any format it reads; JSON is what the robot gets)."""
    from ..tables.formats import read
    from ..tables.table import LutError

    try:
        table = read(path)
    except LutError as exc:
        raise DeployError(str(exc)) from None
    if table.meta.get("_read_as") == "csv":
        raise DeployError(f"{path}: a CSV table (the thesis layout) carries no system, period, "
                          "vmax or K5; write the table as JSON with `twrctl lut` or deploy the "
                          "scenario itself")
    return Source(_doc(table), str(path))


def from_scenario(path: Path, sets: list[str], x3=None, x4=None) -> Source:
    """The table of a scenario: the one its simulation uses (built, or read from the file
    ``implementation.table`` names, beside the scenario), on the ``--x3``/``--x4`` grid."""
    from ..io.schema.scenario import load
    from ..models.registry import EV3
    from ..sim.setup import problem_from_scenario
    from ..tables.build import THESIS_X3, THESIS_X4, table_from_problem
    from ..tables.source import TableHandle
    from ..tables.table import LutError

    sc = load(path, sets)
    src = str(path)
    if not sc.plant.registered.has(EV3):
        raise DeployError(f"{src}: plant.system: the scenario is a {sc.plant.system}; the EV3 "
                          "robot is a two-wheeled robot (twr)")
    motor = sc.plant.motor.preset if sc.plant.motor is not None else None
    if motor != "ev3-large":
        raise DeployError(f"{src}: plant.motor: the scenario is for {motor!r} motors; the EV3 "
                          "robot has ev3-large motors")
    impl = sc.implementation
    notes, settings = [], {}
    if impl is None:
        notes.append(f"the scenario has no implementation section: period "
                     f"{DEFAULT_PERIOD_S * 1e3:g} ms, thesis grid, nearest lookup, wheel rate "
                     "from the tacho speed")
        grid = (THESIS_X3, THESIS_X4)
    else:
        if impl.table == "exact":
            raise DeployError(f"{src}: implementation.table: 'exact' solves the Riccati "
                              "equation at every tick, which the brick cannot do; use 'build'")
        if impl.pitch != "gyro":
            raise DeployError(f"{src}: implementation.pitch: the robot can only integrate its "
                              f"gyro, not use the '{impl.pitch}' pitch")
        if impl.wheel_rate not in ("speed", "difference"):
            raise DeployError(f"{src}: implementation.wheel_rate: '{impl.wheel_rate}' cannot be "
                              "measured on the robot (speed or difference)")
        settings = {"wheel_rate": impl.wheel_rate, "wheel_rate_window": impl.wheel_rate_window}
        grid = impl.grid.as_tuples()
    grid = (x3 or grid[0], x4 or grid[1])
    problem = problem_from_scenario(sc, source=src)
    if problem.implementation is not None:  # the simulation's own table (built once)
        handle = problem.implementation[1].with_grid(grid)
    else:
        handle = TableHandle(problem, "build", grid, name=sc.name, source=src)
    try:
        table = handle.get(None)
        if table is None:  # the LQR's fixed gain, as a table (the robot reads a table)
            table = table_from_problem(problem, *grid, name=sc.name, lookup=handle.lookup,
                                       period_s=handle.period_s)
    except LutError as exc:
        raise DeployError(str(exc) if exc.source else f"{src}: {exc}") from None
    if table.meta.get("period_s") is None:
        table.meta["period_s"] = DEFAULT_PERIOD_S
    if table.meta.get("vmax") is None:
        table.meta["vmax"] = problem.vmax if sc.saturation.kind == "hard" else EV3_BATTERY_V
        if sc.saturation.kind != "hard":
            notes.append("the scenario has no hard saturation: the robot clamps at "
                         f"{EV3_BATTERY_V:g} V (and at its battery voltage)")
    return Source(_doc(table), src, settings, notes)


def load_source(path: Path, sets: list[str] | None = None, x3=None, x4=None) -> Source:
    if not path.exists():
        raise DeployError(f"{path}: no such file (give a scenario YAML or a table)")
    if is_scenario(path):
        return from_scenario(path, list(sets or []), x3, x4)
    if sets or x3 or x4:
        raise DeployError("--set, --x3 and --x4 apply to a scenario, not to a table file")
    return from_table_file(path)
