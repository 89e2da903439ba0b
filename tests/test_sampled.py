"""The sampled, table-driven controller: what the robot will do (issue 6)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from twrctl import tables
from twrctl.tables.design import linear_gain
from twrctl.io.schema.scenario import ScenarioError, load
from twrctl.io.schema.timing import DEFAULT_PERIOD_S, load_profile
from twrctl.io.hdf5.trace import read_trace, write_trace
from twrctl.sim.engine import simulate
from twrctl.sim.sampled import simulate_implementation, tick_steps
from twrctl.sim.setup import build_table, problem_from_scenario

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "scenarios" / "robot"
LQR = ROBOT / "twr-ev3-lqr.yaml"
FRZ_A = ROBOT / "twr-ev3-freezing-A.yaml"
IDEAL = ["implementation.quantisation={gyro: 0, encoder: 0, duty: 0, speed: 0}",
         "implementation.timing=none", "implementation.design=continuous",
         "implementation.pitch=exact", "implementation.wheel_rate=exact",
         "implementation.battery=null"]
# ideal ticks: no jitter, no computation delay; and the true wheel rate: with the driver's
# tacho speed (the robot's estimator) the scenarios' gains do not keep the robot up
# (studies/wheel-rate.yaml), and these tests are of the loop's other mechanics
NO_TIMING = ["implementation.timing=none", "implementation.wheel_rate=exact"]
# the thesis's period on ideal timing (the robot scenarios: 15 ms on the brick's profile)
AT_4MS = ["implementation.period=4 ms", *NO_TIMING]
TRUE_RATE = ["implementation.wheel_rate=exact"]


def run(path, sets=(), **kw):
    sc = load(path, list(sets))
    return simulate_implementation(sc, problem_from_scenario(sc, str(path)), str(path), **kw)


def test_lqr_at_the_robot_period_stabilises_15_deg(tmp_path):
    r = run(LQR, NO_TIMING)
    assert r.verdict.outcome == "stabilised", r.verdict
    assert r.metrics["controller_ticks"] == 667  # ticks at 0, 15 ms, ..., 9.990 s
    steps = np.flatnonzero(np.any(np.diff(r.u, axis=0) != 0, axis=1)) + 1
    assert len(steps) > 100 and np.all(steps % 150 == 0)  # voltage changes only at ticks
    duty = r.u[:, 0] / 8.3 * 100  # duty cycle in whole percent of the battery
    np.testing.assert_allclose(duty, np.round(duty), atol=1e-9)
    assert np.abs(r.u).max() <= 8.3 + 1e-12 and r.metrics["peak_u_cmd_V"] > 8.3
    assert np.all(r.K[:, 0, :] == r.K[:, 1, :])  # both motors, one gain
    out = write_trace(tmp_path / "t.h5", r)  # the engine's trace writer takes it
    assert read_trace(out)["x"].shape == r.x.shape
    # what the robot reads, the driver's tacho speed: the simulation predicts a fall
    fell = run(LQR, ["implementation.timing=none"])
    assert fell.verdict.outcome == "diverged", fell.verdict


def test_sampled_ideal_matches_exact_engine():
    """At period = dt with ideal sensors the sampled loop is the exact simulation (clean
    conventions; x5 is integrated by the trapezoid rule here, Euler in the engine)."""
    sets = IDEAL + ["implementation.period=1e-4", "implementation.table=exact",
                    "simulation.conventions=clean", "simulation.duration=3"]
    for path in (LQR, FRZ_A):
        sc = load(path, sets)
        pr = problem_from_scenario(sc, str(path))
        a, b = simulate_implementation(sc, pr), simulate(pr)
        assert np.abs(np.degrees(a.x - b.x)).max() < 0.01
        assert np.abs(a.u - b.u).max() < 1e-3


def test_table_file_equals_build(tmp_path):
    sc = load(FRZ_A)
    path = tables.write(tmp_path / "a.lut.bin", build_table(sc))
    a = run(FRZ_A, ["initial.pitch=18", *TRUE_RATE])
    b = run(FRZ_A, ["initial.pitch=18", f"implementation.table={path}", *TRUE_RATE])
    np.testing.assert_array_equal(a.x, b.x)
    c = run(FRZ_A, ["initial.pitch=18", "implementation.lookup=bilinear", *TRUE_RATE])
    assert not np.array_equal(a.u_cmd, c.u_cmd) and c.verdict.stabilised


def test_table_gains_are_used():
    """The table drives the run: doubling K3 in the file changes the trajectory."""
    r = run(FRZ_A, ["initial.pitch=15"])
    K = r.K[:, 0, :]
    k5 = linear_gain(problem_from_scenario(load(FRZ_A)))[0, 4]  # dlqr's at 15 ms
    assert np.allclose(K[:, 4], k5) and np.ptp(K[:, 2]) > 0.5  # K3 varies, K5 fixed
    # nearest lookup: every K3 used is a table entry
    t = build_table(load(FRZ_A))
    assert np.all(np.isin(np.round(K[:, 2], 12), np.round(t.gains[..., 2], 12)))


@pytest.mark.parametrize("sets,field,msg", [
    (["model=AB"], "implementation.table", "another design"),
    (["implementation.grid.x3=[-10, 10, 1]"], "implementation.table", "grid"),
    (["controller.Q=[10, 1, 1, 1, 5]"], "implementation.table", "another design"),
])
def test_table_mismatch_is_refused(tmp_path, sets, field, msg):
    path = tables.write(tmp_path / "a.json", build_table(load(FRZ_A)))
    with pytest.raises(ScenarioError, match=msg) as ei:
        run(FRZ_A, sets + [f"implementation.table={path}"])
    assert ei.value.field == field


def test_wrong_gain_count_and_csv_without_checksum(tmp_path):
    sc = load(FRZ_A)
    ekf = tables.write(tmp_path / "p.json", build_table(sc, what="ekf-row"))
    with pytest.raises(ScenarioError, match="not feedback gains"):
        run(FRZ_A, [f"implementation.table={ekf}"])
    # the thesis layout carries no checksum: its upright cell is checked instead
    t = build_table(sc)
    t2 = tables.LookupTable(t.x3_deg, t.x4_deg_s, np.round(t.gains, 2), t.gain_names)
    csv = tables.write(tmp_path / "thesis.csv", t2)  # two decimals, as the thesis printed it
    assert run(FRZ_A, [f"implementation.table={csv}", *TRUE_RATE]).verdict.stabilised
    other = tables.write(tmp_path / "other.csv",
                     build_table(load(FRZ_A, ["controller.R=[1, 1]"])))
    with pytest.raises(ScenarioError, match="upright cell"):
        run(FRZ_A, [f"implementation.table={other}"])
    with pytest.raises(ScenarioError, match="not found"):
        run(FRZ_A, [f"implementation.table={tmp_path / 'none.json'}"])


def test_period_must_fit_the_plant_step():
    with pytest.raises(ScenarioError, match="multiple of simulation.dt") as ei:
        run(LQR, NO_TIMING + ["implementation.period=0.00425"])
    assert ei.value.field == "implementation.period"


def test_jitter_is_seeded():
    sc = load(LQR, AT_4MS + ["implementation.jitter={kind: uniform, amplitude: 1 ms, seed: 3}"])
    t1 = tick_steps(sc.implementation, 1e-4, 100000)
    assert t1.min() >= 30 and t1.max() <= 50 and len(set(t1)) > 10
    np.testing.assert_array_equal(t1, tick_steps(sc.implementation, 1e-4, 100000))
    late = load(LQR, AT_4MS + ["implementation.jitter={kind: late, amplitude: 2 ms}"])
    late = late.implementation
    assert tick_steps(late, 1e-4, 1000).min() >= 40
    a = run(LQR, AT_4MS + ["implementation.jitter={kind: normal, amplitude: 0.5 ms, seed: 1}"])
    b = run(LQR, AT_4MS + ["implementation.jitter={kind: normal, amplitude: 0.5 ms, seed: 2}"])
    assert a.verdict.stabilised and not np.array_equal(a.x, b.x)
    assert a.metrics["controller_ticks"] != 2501  # 10 s / 4 ms + the tick at t = 0


def test_delay_holds_the_old_voltage():
    a = run(LQR, AT_4MS + ["simulation.duration=2"])
    b = run(LQR, AT_4MS + ["simulation.duration=2", "implementation.delay=2 ms"])
    ua, ub = a.u[:, 0], b.u[:, 0]
    # the new voltage of the tick at step 40 arrives 20 steps late
    assert ub[40] == ub[59] == ua[0] and ub[60] == pytest.approx(ua[40])


def test_sensors_the_controller_sees():
    """y holds the measured states. The pitch is the integral of the gyro rate: a gyro
    offset (0.25 deg/s, the thesis's drift, A.6.10) becomes a 2.5 deg error in 10 s, and
    rounding the rate to 1 deg/s alone loses about a degree of slow motion."""
    r = run(LQR, AT_4MS + ["initial.pitch=5"])
    y = np.degrees(r.y)
    assert r.y.shape == (len(r.t), 4)
    np.testing.assert_allclose(y[:, 3], np.round(y[:, 3]), atol=1e-9)  # gyro: 1 deg/s
    err = y[:, 2] - np.degrees(r.x[:, 2])
    assert 0.3 < np.abs(err).max() < 2.0
    exact = AT_4MS + ["initial.pitch=5", "implementation.quantisation.gyro=0"]
    r = run(LQR, exact)
    assert np.abs(np.degrees(r.y[-1, 2] - r.x[-1, 2])) < 0.01
    d = run(LQR, exact + ["implementation.gyro_bias=0.25"])
    assert np.degrees(d.y[-1, 2] - d.x[-1, 2]) == pytest.approx(2.5, abs=0.05)


def test_encoder_difference_at_4ms_destabilises():
    """x2 from differencing the encoders over one 4 ms tick does not settle (the motor
    pole is at -277 rad/s; the linearised sampled loop has spectral radius 1.02); nor does
    the driver's tacho speed at 4 ms (a 20 ms-or-longer average); the true rate does."""
    diff = ["implementation.wheel_rate=difference", "implementation.wheel_rate_window=1"]
    assert not run(LQR, AT_4MS + diff).verdict.stabilised
    assert not run(LQR, AT_4MS + ["implementation.wheel_rate=speed"]).verdict.stabilised
    assert run(LQR, AT_4MS).verdict.stabilised


def test_unsupported_setups_are_refused():
    with pytest.raises(ScenarioError, match="plant.system twr"):
        sc = load(ROOT / "scenarios" / "thesis" / "twr-ev3-freezing-A.yaml")
        pr = problem_from_scenario(sc)
        from dataclasses import replace
        from twrctl.sim.sampled import simulate_sampled
        simulate_sampled(replace(pr, system="cartpole"), load(LQR).implementation, None)
    with pytest.raises(ScenarioError, match="no implementation"):
        sc = load(ROOT / "scenarios" / "thesis" / "twr-ev3-freezing-A.yaml")
        simulate_implementation(sc, problem_from_scenario(sc))


def test_robot_scenarios_load():
    for path in sorted(ROBOT.glob("*.yaml")):
        sc = load(path)
        impl = sc.implementation
        assert impl.period == pytest.approx(DEFAULT_PERIOD_S) and sc.saturation.kind == "hard"
        assert load_profile().holds(impl.period)
        assert sc.saturation.vmax == impl.battery == 8.3
        assert impl.grid.as_tuples() == ((-20, 20, 1), (-130, 130, 5))
        assert sc.reference.max_angle_deg in (16, 18, 20)
        assert math.isclose(sc.simulation.dt, 1e-4)
