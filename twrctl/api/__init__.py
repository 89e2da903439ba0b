"""The public Python API of twrctl: what the commands do, from a notebook.

Every function here is a thin layer over the library calls the command line
makes, so the same scenario gives the same numbers from Python as from
``twrctl``; what it adds is results whose signals carry their names and units,
with ``to_xarray()`` and ``to_pandas()`` where those packages are installed.

>>> import twrctl
>>> sim = twrctl.simulate("scenarios/thesis/twr-ev3-freezing-A.yaml",
...                       set={"initial.pitch": 30, "simulation.duration": 3})
>>> print(sim.verdict.outcome, sim.states.units["pitch"])
stabilised rad

The functions take a scenario as a path, as a loaded :class:`Scenario`
(:func:`load_scenario`) or, where only the numbers matter (:func:`simulate`,
:func:`max_angle`), as a :class:`~twrctl.sim.problem.Problem`. ``set``
overrides scenario fields by their dotted path, as ``--set`` does: a list of
``"path=value"`` strings (values read as YAML) or a mapping ``{path: value}``.

A mistake in the input (a misspelt field, a value out of range, a grid too
large) raises :class:`twrctl.io.messages.InputError` (a ``ValueError``) whose
message is the line the command prints.
"""
from .design import Design, design, lqr
from .inputs import load_scenario
from .maps import ControllabilityMap, controllability_map
from .simulation import GainTrace, Signals, Simulation, simulate
from .studies import StudyResults, run_study
from .sweep import AngleSearch, max_angle
from .tables import GainTable, build_table

__all__ = [
    "load_scenario", "simulate", "max_angle", "controllability_map", "build_table",
    "run_study", "lqr", "design",
    "Signals", "Design", "GainTrace", "Simulation", "AngleSearch", "ControllabilityMap", "GainTable",
    "StudyResults",
]
