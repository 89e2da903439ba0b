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
large) raises :class:`twrctl.io.guard.messages.InputError` (a ``ValueError``) whose
message is the line the command prints.
"""
#: public name -> the module of this package that defines it; each is imported on first
#: use (PEP 562), so a command that needs one result (``twrctl sweep-angle``) or only the
#: JSON contract (``--help``) loads nothing of the others
_HOMES = {"Design": "designs", "design": "designs", "lqr": "designs",
          "load_scenario": "inputs",
          "ControllabilityMap": "maps", "controllability_map": "maps",
          "GainTrace": "simulation", "Signals": "simulation", "Simulation": "simulation",
          "simulate": "simulation",
          "StudyResults": "studies", "run_study": "studies",
          "AngleSearch": "sweep", "max_angle": "sweep",
          "GainTable": "tables", "build_table": "tables",
          "RegionOfAttraction": "roa", "region_of_attraction": "roa",
          "Export": "exports", "export_mat": "exports", "plot_files": "plots"}

__all__ = [
    "load_scenario", "simulate", "max_angle", "controllability_map", "build_table",
    "run_study", "lqr", "design", "region_of_attraction", "export_mat",
    "plot_files",
    "Signals", "Design", "GainTrace", "Simulation", "AngleSearch", "ControllabilityMap", "GainTable",
    "StudyResults", "RegionOfAttraction", "Export",
]


def __getattr__(name: str):
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'twrctl.api' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f"{__name__}.{home}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
