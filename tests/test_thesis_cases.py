"""The thesis's tables: each shipped scenario gives the thesis's maximum angle to 0.1 deg."""
from pathlib import Path

import numpy as np
import pytest

from twrctl.analysis.sweep import max_angle
from twrctl.control.care import care
from twrctl.io.scenario import load
from twrctl.sim.engine import simulate
from twrctl.sim.setup import problem_from_scenario

THESIS = Path(__file__).resolve().parents[1] / "scenarios" / "thesis"
CASES = sorted(p.name for p in THESIS.glob("*.yaml"))


def test_every_case_of_the_issue_has_a_scenario():
    wanted = {"twr-ev3-lqr.yaml", "twr-ev3-lqr-hard-8v3.yaml", "twr-ev3-freezing-A.yaml",
              "twr-ev3-freezing-B.yaml", "twr-ev3-freezing-AB.yaml",
              "twr-ev3-freezing-A-hard-8v3.yaml", "twr-ec60-lqr-hard-48v.yaml",
              "twr-ec60-freezing-hard-48v.yaml", "cartpole-lqr.yaml", "cartpole-freezing.yaml"}
    assert wanted <= set(CASES)


@pytest.mark.parametrize("name", CASES)
def test_thesis_maximum_angle(name):
    sc = load(THESIS / name)
    ref = sc.reference.max_angle_deg
    if ref is None:
        pytest.skip("no thesis value recorded")
    if sc.reference.twrctl_deg is not None:  # differs from the thesis, with a reason
        ref = sc.reference.twrctl_deg
    res = max_angle(problem_from_scenario(sc), lo=sc.sweep.lo, hi=sc.sweep.hi,
                    tol=sc.sweep.tol, coarse_step=sc.sweep.coarse_step, jobs=1)
    assert res.max_angle_deg == pytest.approx(ref, abs=1e-9), res.as_dict()
    assert res.monotone


FREEZING = [n for n in CASES if "freezing" in n and "soft" not in n]


@pytest.mark.parametrize("name", FREEZING)
def test_fast_gains_equal_scipy_along_the_boundary_trajectories(name):
    """No loss of exactness: along the trajectories that decide the thesis's angle
    (the maximum and 0.1 deg above it), every 200th gain of the fast path equals
    scipy's CARE gain to 1e-8 relative."""
    sc = load(THESIS / name)
    prob = problem_from_scenario(sc)
    ref = sc.reference.twrctl_deg or sc.reference.max_angle_deg
    angles = [ref] + ([ref + 0.1] if ref < 90 else [])
    Rinv = np.linalg.inv(prob.R)
    for a in angles:
        res = simulate(prob.with_pitch(a))
        worst = 0.0
        for k in range(0, len(res.t) - 1, 200):
            x = res.x[k]
            A, B = prob.sdc(x)
            P = care(A, B, prob.Q, prob.R)
            K_ref = Rinv @ B.T @ P
            worst = max(worst, np.abs(res.K[k] - K_ref).max() / np.abs(K_ref).max())
        assert worst < 1e-8, (a, worst)
