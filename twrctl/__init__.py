"""twrctl: design, simulate and deploy controllers for two-wheeled robots and cart-poles.

The public API (see README, "From Python")::

    import twrctl
    sim = twrctl.simulate("scenarios/thesis/twr-ev3-freezing-A.yaml",
                          set={"initial.pitch": 30})
    sim.to_pandas()

``import twrctl`` is cheap: the functions and result types below live in
:mod:`twrctl.api`, imported on first use (PEP 562), so the command line, which
imports this package on every command, pays nothing for them.
"""
__version__ = "0.1.0"

#: the public names, all from :mod:`twrctl.api`
__all__ = [
    "load_scenario", "simulate", "max_angle", "controllability_map", "build_table",
    "run_study",
    "Simulation", "AngleSearch", "ControllabilityMap", "GainTable", "StudyResults",
    "Signals", "GainTrace",
]


def __getattr__(name: str):
    if name in __all__:
        from . import api

        value = getattr(api, name)
        globals()[name] = value  # later lookups skip this function
        return value
    raise AttributeError(f"module 'twrctl' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
