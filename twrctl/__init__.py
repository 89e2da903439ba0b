"""twrctl: design, simulate and deploy controllers for two-wheeled robots and cart-poles.

The public API (docs/guide/python.md, "From Python"; every function has a numpydoc
docstring, rendered in docs/api.md)::

    import twrctl
    sim = twrctl.simulate("scenarios/thesis/twr-ev3-freezing-A.yaml",
                          set={"initial.pitch": 30})
    sim.to_pandas()

``import twrctl`` is cheap: each public name is imported from its home on first
use (PEP 562), so the command line, which imports this package on every
command, pays nothing for them.
"""
__version__ = "0.3.0"

_API = ("load_scenario", "simulate", "max_angle", "controllability_map", "build_table",
        "run_study", "Simulation", "AngleSearch", "ControllabilityMap", "GainTable",
        "StudyResults", "Signals", "GainTrace", "lqr", "design", "Design",
        "region_of_attraction", "RegionOfAttraction", "export_mat", "Export", "plot_files")
#: where each public name lives
_HOMES = {**dict.fromkeys(_API, "twrctl.api"),
          "Scenario": "twrctl.io.schema.scenario", "Problem": "twrctl.sim.problem",
          "Verdict": "twrctl.sim.result", "Judgement": "twrctl.sim.result",
          "InputError": "twrctl.io.guard.messages"}
__all__ = list(_HOMES)


def __getattr__(name: str):
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'twrctl' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(home), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
