"""Exact against sampled: how much initial pitch the robot's implementation costs.

The exact side is the scenario with its ``implementation:`` section set aside
(the plant's step, exact gains); the sampled side runs the implementation (the
robot's period, table, sensors and timing). Both maximum angles are bisected by
:func:`twrctl.analysis.sweep.max_angle` with the scenario's ``sweep:`` settings.
"""
from __future__ import annotations

from pathlib import Path

from ..io.schema.scenario import ScenarioError, load
from ..sim.setup import problem_from_scenario
from .sweep import max_angle


def compare_exact_sampled(path: str | Path, *, overrides=(), jobs: int | None = None) -> dict:
    """Maximum initial pitch of a scenario's exact simulation (its ``implementation:``
    set aside: exact gains, the plant's step) and of its implementation."""
    sc = load(path, list(overrides))
    problem = problem_from_scenario(sc, source=str(path))
    if problem.implementation is None:
        raise ScenarioError("the scenario has no implementation: section", source=str(path),
                            field="implementation")
    sw = sc.sweep
    kw = dict(lo=sw.lo, hi=sw.hi, tol=sw.tol, coarse_step=sw.coarse_step, jobs=jobs)
    # the exact side: the scenario without its implementation (continuous design, exact gains)
    exact_problem = problem_from_scenario(sc.model_copy(update={"implementation": None}),
                                          source=str(path))
    exact = max_angle(exact_problem, **kw)
    sampled = max_angle(problem, **kw)  # the engine runs the problem's implementation
    return {"scenario": sc.name, "exact_max_angle_deg": exact.max_angle_deg,
            "sampled_max_angle_deg": sampled.max_angle_deg,
            "drop_deg": (None if None in (exact.max_angle_deg, sampled.max_angle_deg)
                         else round(exact.max_angle_deg - sampled.max_angle_deg, 10)),
            "reference_deg": sc.reference.max_angle_deg, "reference": sc.reference.source,
            "period_s": sc.implementation.period, "sampled_note": sampled.note}
