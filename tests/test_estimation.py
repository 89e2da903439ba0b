"""LQG / EKF, sensor models and the thesis's Kalman Riccati convention."""
from pathlib import Path

import numpy as np
import pytest

from twrctl.io.schema.scenario import ScenarioError, load
from twrctl.models import twr
from twrctl.models.params import MOTORS, TWRParams
from twrctl.sim.engine import measurement_errors, simulate
from twrctl.sim.setup import kalman_gain, problem_from_scenario

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "scenarios" / "thesis"
SENSORS = ROOT / "scenarios" / "sensors"

# Pk printed in appendix A.5.7 (evalrhs_gyroboy5s_LQG.m)
PK_EV3 = [[0.4375, 0.0114, 0.0795, 0.0464], [0.0114, 0.0116, 0.1403, 0.0451],
          [0.0795, 0.1403, 4.1167, 0.6856], [0.0464, 0.0451, 0.6856, 0.2096]]
PK_EC60 = [[0.4396, 0.0196, 0.0463, 0.0650], [0.0196, 0.0209, 0.1031, 0.0607],
           [0.0463, 0.1031, 4.7106, 0.6864], [0.0650, 0.0607, 0.6864, 0.2747]]


@pytest.mark.parametrize("motor,pk", [("ev3-large", PK_EV3), ("maxon-ec60-48v", PK_EC60)])
def test_kalman_riccati_as_the_thesis_calls_it(motor, pk):
    A, _ = twr.linearised(twr.constants(TWRParams(), MOTORS[motor]))
    _, Pk = kalman_gain(A[:4, :4], np.eye(4), 0.2 * np.eye(4), "thesis")
    np.testing.assert_allclose(Pk, pk, atol=6e-5)
    _, Pd = kalman_gain(A[:4, :4], np.eye(4), 0.2 * np.eye(4), "dual")
    assert np.abs(Pd - np.array(pk)).max() > 0.5  # the textbook filter equation differs


def _pitch_estimate_error_deg(name):
    res = simulate(problem_from_scenario(load(SENSORS / name)))
    est = res.xhat if res.problem.estimator.kind != "none" else res.y
    assert res.verdict.stabilised
    return np.degrees(est[:, 2] - res.x[:, 2]), res


def test_drift_makes_the_lqr_pitch_diverge_but_not_the_filtered_one():
    """Fig. 5.31 vs 5.38: with a 0.25 deg/s gyro drift the pitch the LQR uses is off by
    the whole ramp (2.5 deg at 10 s); the LQG and EKF estimates stay within 0.3 deg."""
    err_lqr, r = _pitch_estimate_error_deg("twr-ev3-lqr-drift.yaml")
    assert err_lqr[-1] == pytest.approx(2.5, abs=0.01)
    assert abs(np.degrees(r.x[-1, 2])) < 0.05  # the body itself stays upright
    for name in ("twr-ev3-lqg-drift.yaml", "twr-ev3-freezing-ekf-A-drift.yaml"):
        err, _ = _pitch_estimate_error_deg(name)
        assert np.abs(err).max() < 0.3, name
        assert np.abs(err[-1]) < err_lqr[-1] / 8


def test_sensor_noise_is_seeded_and_combines_with_drift():
    sc = load(THESIS / "twr-ev3-lqg.yaml",
              ["sensors=[{state: pitch, drift: 0.25, noise: {kind: uniform, spread: 5, "
               "every: 2, seed: 7}}, {state: pitch_rate, bias: 1}]"])
    p = problem_from_scenario(sc)
    e1, e2 = measurement_errors(p), measurement_errors(p)
    np.testing.assert_array_equal(e1, e2)
    noise = np.degrees(e1[:, 2]) - 0.25 * np.arange(len(e1)) * p.dt
    assert np.allclose(noise[1::2], 0, atol=1e-9)
    assert 4.5 < np.abs(noise[::2]).max() <= 5 + 1e-9
    assert np.allclose(np.degrees(e1[:, 3]), 1.0)
    res = simulate(p)
    assert res.verdict.stabilised
    assert res.y is not None and res.xhat is not None


@pytest.mark.parametrize("override,field", [
    ("plant.system=cartpole", "controller.kind"),
    ("saturation.kind=soft", "saturation.kind"),
    ("sensors=[{state: pitch, noise: {spread: -1}}]", "sensors[0].noise.spread"),
])
def test_inconsistent_choices_are_rejected(override, field):
    base = "twr-ev3-lqg.yaml"
    extra = ["model=SDC", "controller.Q=[1,1,100,1]", "controller.R=[0.01]",
             "plant.params=thesis", "plant.motor=null"] if "cartpole" in override else []
    with pytest.raises(ScenarioError) as exc:
        load(THESIS / base, [override] + extra)
    assert field in str(exc.value)


def test_soft_constraint_trace_records_x6_and_the_applied_voltage():
    sc = load(THESIS / "twr-ev3-freezing-A-soft-8v3.yaml", ["initial.pitch=14.1"])
    res = simulate(problem_from_scenario(sc))
    assert res.verdict.stabilised
    assert res.x.shape[1] == 6
    assert 7.5e4 < res.metrics["peak_x6_V"] < 8.8e4  # Fig. 6.41: about 8.1e4
    ph = 8.3 * np.sin(np.pi * np.clip(res.x[:, 5], -8.3, 8.3) / (2 * 8.3))
    ph = np.where(np.abs(res.x[:, 5]) > 8.3, 8.3 * np.sign(res.x[:, 5]), ph)
    np.testing.assert_allclose(res.u[:, 0], ph, atol=1e-12)
    assert np.abs(res.u).max() <= 8.3


def test_soft_constraint_steps_beyond_double_precision_are_decided_in_extended():
    """At 15 deg the soft constraint's CARE passes cond(P) 1e19 (x6 ~ 5e6 V): in double
    precision (the default) with on_solver_failure: stop the run ends in a CARE failure
    within 0.1 s; with controller.precision: extended (opt-in) those steps are solved and
    certified in extended precision, the verdict says so, and the robot balances."""
    sc = THESIS / "twr-ev3-freezing-A-soft-8v3.yaml"
    dbl = simulate(problem_from_scenario(load(sc, ["initial.pitch=15"])), record=False)
    assert dbl.problem.precision == "double" and dbl.problem.on_solver_failure == "stop"
    assert dbl.verdict.outcome == "controller failure"
    assert dbl.verdict.time < 0.1
    assert abs(dbl.verdict.state[5]) > 1e6
    assert "x6" in dbl.verdict.reason
    assert "care_extended_solves" not in dbl.solver_stats
    ext = simulate(problem_from_scenario(load(sc, ["initial.pitch=15",
                                                   "controller.precision=extended"])),
                   record=False)
    assert ext.verdict.outcome == "stabilised"
    assert "extended precision" in ext.verdict.reason
    assert 10 < ext.solver_stats["care_extended_solves"] < 5000
    assert 1e16 < ext.solver_stats["care_extended_max_cond_P"] < 1e25
    assert ext.metrics["peak_x6_V"] > 1e6


def test_the_constraint_state_has_its_own_bound():
    """x6 is the controller's state, not the robot's: criterion.x6_bound judges it (off by
    default); the robot's states keep criterion.bound."""
    sc = THESIS / "twr-ev3-freezing-A-soft-8v3.yaml"
    ok = simulate(problem_from_scenario(load(sc, ["initial.pitch=14.0"])), record=False)
    assert ok.verdict.outcome == "stabilised" and ok.metrics["peak_x6_V"] > 4e4
    cut = simulate(problem_from_scenario(load(sc, ["initial.pitch=14.0",
                                                   "criterion.x6_bound=1e4"])), record=False)
    assert cut.verdict.outcome == "diverged"
    assert "x6" in cut.verdict.reason and "x6_bound" in cut.verdict.reason
    assert 1e4 < abs(cut.verdict.state[5]) < 1.01e4
    assert cut.verdict.time < 0.1
    with pytest.raises(ScenarioError, match="x6_bound"):
        load(sc, ["criterion.x6_bound=-1"])
