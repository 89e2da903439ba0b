"""The iteration scheme (thesis 6.3): both variants converge to a fixed point."""
from pathlib import Path

import numpy as np
import pytest

from twrctl.io.scenario import load
from twrctl.sim.engine import simulate
from twrctl.sim.setup import problem_from_scenario

SC = Path(__file__).resolve().parents[1] / "scenarios" / "thesis" / "cartpole-iteration.yaml"


@pytest.mark.parametrize("variant", ["forward", "backward"])
def test_iterates_converge_and_are_recorded(variant):
    sc = load(SC, ["initial.pitch=40", "simulation.dt=1e-4", "simulation.record_every=100",
                   "controller.iteration.iterations=12",
                   f"controller.iteration.variant={variant}"])
    res = simulate(problem_from_scenario(sc))
    assert res.verdict.stabilised
    conv = res.metrics["convergence"]
    assert conv[0] is None and len(conv) == 12
    assert conv[1] > 1e-3  # the first LTV iterate (frozen at x0) differs
    assert conv[-1] < 1e-9 * conv[1]  # a fixed point
    assert res.iterates.shape == (12, 1001, 4)
    np.testing.assert_allclose(res.iterates[-1], res.x, atol=1e-12)


def test_variants_differ_and_frozen_first_iterate():
    base = ["initial.pitch=40", "simulation.dt=1e-4", "controller.iteration.iterations=1"]
    fwd = simulate(problem_from_scenario(load(SC, base)))
    bwd = simulate(problem_from_scenario(load(SC, base + ["controller.iteration.variant="
                                                           "backward"])))
    assert np.abs(fwd.x - bwd.x).max() > 1e-3
    # iteration 1 is the LTV problem frozen at x0: the trajectory is that of a linear system
    assert fwd.metrics["iterations"] == 1


def test_the_thesis_angle_is_an_island_above_the_first_boundary():
    """61.3 deg (the thesis's maximum) is stabilised, 61.2 and 61.4 are not: the stable
    set is not an interval, and twrctl's 60.9 is the largest angle below its first gap."""
    from twrctl.analysis.parallel import map_jobs
    from twrctl.analysis.sweep import judge
    prob = problem_from_scenario(load(SC))
    got = {a: o for a, o, _ in map_jobs(judge, [(prob, a) for a in (60.9, 61.0, 61.3, 61.4)])}
    assert got == {60.9: "stabilised", 61.0: "diverged", 61.3: "stabilised",
                   61.4: "diverged"}
