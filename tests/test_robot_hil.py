"""Hardware in the loop, without the hardware: the deployed twrbalance against a fake brick.

The program runs as its own process (the files exactly as ``deploy`` ships
them) on a fake ev3dev sysfs tree whose gyro, encoders, tacho speed and
battery are written by twrctl's TWR model and whose duty cycles drive it, in
lock-step (the simulation owns the program's clock: deterministic and fast).
"""
from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ev3_fakebrick import FakeBrick, LockstepSim, lqr_table, robot_cmd

from twrctl.deploy import ev3 as dep

DEG = 180 / math.pi
FAST = {"calibration_s": 0.2, "calibration_settle_s": 0.02}


def install(folder: Path, table: dict | None = None, **settings) -> Path:
    """The bundle deploy would send, written to a folder (as on the brick)."""
    b = dep.make_bundle(table or lqr_table(), {**FAST, **settings}, "test")
    folder.mkdir(parents=True)
    for f in b.all_files:
        (folder / f.name).write_bytes(f.data)
        (folder / f.name).chmod(f.mode)
    return folder


def run(tmp_path, sim_kw=None, table=None, args=(), brick_kw=None, **settings):
    prog = install(tmp_path / "prog", table, **settings)
    brick = FakeBrick(tmp_path / "sys", **(brick_kw or {}))
    sim = LockstepSim(brick, **(sim_kw or {}))
    res = sim.serve(robot_cmd(prog, *args), dict(os.environ), timeout=60)
    res.brick = brick
    res.logs = sorted((prog / "logs").glob("run-*.csv")) if (prog / "logs").exists() else []
    return res


def stopped(brick: FakeBrick) -> bool:
    return all((brick.motors[p] / "command").read_text().strip() == "stop" and
               int((brick.motors[p] / "duty_cycle_sp").read_text()) == 0 for p in ("outA", "outD"))


def log_rows(path: Path):
    lines = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]
    cols = lines[0].split(",")
    a = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    return {c: a[:, k] for k, c in enumerate(cols)}, json.loads(
        path.read_text().splitlines()[-1][len("# stop "):])


def test_balances_from_10_degrees(tmp_path):
    r = run(tmp_path, {"pitch_deg": 10.0, "bias": 1.4}, initial_pitch_deg=10, duration_s=4)
    assert r.rc == 0, r.stderr
    x = r.x[r.running]
    pitch = x[:, 2] * DEG
    assert pitch[0] == pytest.approx(10.0) and abs(pitch).max() <= 10.0 + 1e-6
    last = r.t[r.running] > r.t[r.running][-1] - 1.0
    assert abs(pitch[last]).max() < 0.5 and abs(x[last, 3] * DEG).max() < 5.0
    assert abs(r.v[r.running][:20]).max() > 7.0  # it had to work for it
    assert stopped(r.brick)
    rows, stop = log_rows(r.logs[0])
    assert stop["reason"] == "duration"
    # the program's estimate followed the true pitch (gyro offset calibrated away)
    assert abs(rows["pitch_deg"][-1] - pitch[-1]) < 0.5
    assert np.allclose(rows["dt"][1:], 0.004)
    offset = float(re.search(r"gyro offset (\S+) deg/s", r.stderr).group(1))
    assert offset == pytest.approx(1.4, abs=0.1)


def test_same_trajectory_as_the_sampled_simulation(tmp_path):
    """The program on the brick is the one twrctl simulates (twrctl.sim.sampled)."""
    from twrctl.analysis.lut import build_table
    from twrctl.io.lut import to_json
    from twrctl.io.scenario import load
    from twrctl.sim.sampled import simulate_sampled
    from twrctl.sim.setup import problem_from_scenario

    path = "scenarios/robot/twr-ev3-freezing-A.yaml"
    sets = ["initial.pitch=12", "simulation.duration=2", "simulation.integrator=rk4",
            "implementation.timing=none"]  # the fake brick here keeps ideal time
    sc = load(path, sets)
    table = build_table(sc, *sc.implementation.grid.as_tuples())
    sim = simulate_sampled(problem_from_scenario(sc), sc.implementation, table)
    r = run(tmp_path, {"pitch_deg": 12.0, "bias": 0.0, "noise": 0.0, "delay": 0.0},
            table=json.loads(to_json(table)), brick_kw={"battery_v": 8.3},
            initial_pitch_deg=12, duration_s=2)
    assert r.rc == 0, r.stderr
    t_hil = r.t[r.running] - r.t[r.running][0]
    p_hil = r.x[r.running][:, 2] * DEG
    p_sim = np.interp(t_hil, sim.t, sim.x[:, 2] * DEG)
    assert abs(p_hil - p_sim).max() < 0.05, abs(p_hil - p_sim).max()  # measured: < 1e-4
    assert abs(p_sim[-1]) < 0.5


def test_a_push_past_the_fall_limit_stops_the_motors(tmp_path):
    r = run(tmp_path, {"pitch_deg": 0.0, "push": (1.0, 250.0)}, fall_limit_deg=35,
            duration_s=5)
    assert r.rc == 5, r.stderr
    assert "fell over" in r.stderr and "motors stopped" in r.stderr
    assert stopped(r.brick)
    rows, stop = log_rows(r.logs[0])
    assert stop["reason"] == "fell" and abs(rows["pitch_deg"][-1]) > 35.0
    assert rows["duty"][-1] == 0 and abs(rows["duty"][-40:-1]).max() == 100  # it fought
    pitch = abs(r.x[:, 2]) * DEG
    assert abs(pitch[-1] - 35.0) < 1.5  # where the robot really was when it stopped
    assert abs(r.v[-2]).max() > 7.0 and r.v[-1].tolist() == [0.0, 0.0]  # fought, then off


def test_no_gyro_a_clear_message_and_no_motor_motion(tmp_path):
    r = run(tmp_path, brick_kw={"gyro": False})
    assert r.rc == 3
    assert "no lego-ev3-gyro found" in r.stderr
    assert "lego-ev3-touch on ev3-ports:in1" in r.stderr and "motors untouched" in r.stderr
    for p in ("outA", "outD"):
        assert (r.brick.motors[p] / "command").read_text().strip() == ""
    assert not r.running.any() and not r.logs


def test_the_gyro_on_another_port_is_named(tmp_path):
    r = run(tmp_path, brick_kw={"gyro_port": "in4"}, gyro_port="in2")
    assert r.rc == 3 and "no lego-ev3-gyro found on in2" in r.stderr
    assert "lego-ev3-gyro on ev3-ports:in4" in r.stderr


def test_a_robot_moving_during_calibration_is_refused(tmp_path):
    r = run(tmp_path, {"shake": 20.0})
    assert r.rc == 4, r.stderr
    assert "not still" in r.stderr and "not starting" in r.stderr
    assert not r.running.any() and stopped(r.brick)


def test_loops_that_overrun_for_too_long_stop_the_motors(tmp_path):
    late = lambda t: 0.012 if t > 0.5 else 0.0  # the brick cannot keep up after 0.5 s
    r = run(tmp_path, {"pitch_deg": 2.0, "late": late}, initial_pitch_deg=2, duration_s=5)
    assert r.rc == 6, r.stderr
    assert "ran late" in r.stderr and stopped(r.brick)
    rows, stop = log_rows(r.logs[0])
    assert stop["reason"] == "overrun" and 0.7 < rows["t"][-1] < 0.9


def test_jitter_is_absorbed_by_the_measured_dt(tmp_path):
    rng = np.random.default_rng(3)
    late = lambda t: float(rng.uniform(0, 0.0015))
    r = run(tmp_path, {"pitch_deg": 8.0, "late": late}, initial_pitch_deg=8, duration_s=3)
    assert r.rc == 0, r.stderr
    rows, _ = log_rows(r.logs[0])
    assert rows["dt"][1:].std() > 2e-4  # the loop really jittered
    assert abs(r.x[-1, 2]) * DEG < 0.5
    assert abs(rows["pitch_deg"][-1] - r.x[-1, 2] * DEG) < 0.3


def test_any_exception_stops_the_motors(tmp_path):
    r = run(tmp_path, {"pitch_deg": 3.0, "corrupt_at": 0.5}, initial_pitch_deg=3,
            duration_s=5)
    assert r.rc == 1 and "unexpected error: ValueError" in r.stderr
    assert stopped(r.brick) and r.running[:-1].any()


@pytest.mark.parametrize("sig, name", [(signal.SIGTERM, "SIGTERM"), (signal.SIGINT, "SIGINT")])
def test_signals_stop_the_motors(tmp_path, sig, name):
    r = run(tmp_path, {"pitch_deg": 3.0, "signal_at": (0.5, sig)}, initial_pitch_deg=3)
    assert r.rc == 0 and f"stopped by {name}" in r.stderr
    assert stopped(r.brick)
    _, stop = log_rows(r.logs[0])
    assert stop["reason"] == "stopped"


def test_one_controller_at_a_time(tmp_path):
    prog = install(tmp_path / "prog")
    (prog / "logs").mkdir()
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        (prog / "logs" / "twrbalance.pid").write_text(f"{other.pid}\n")
        FakeBrick(tmp_path / "sys").close()
        env = dict(os.environ, TWRCTL_SYSFS_ROOT=str(tmp_path / "sys"))
        r = subprocess.run(robot_cmd(prog), env=env, capture_output=True, text=True, timeout=30)
    finally:
        other.kill()
        other.wait()
    assert r.returncode == 7 and f"pid {other.pid}" in r.stderr


def test_low_battery_refuses_to_start(tmp_path):
    r = run(tmp_path, brick_kw={"battery_v": 5.0})
    assert r.rc == 3 and "charge it" in r.stderr and not r.running.any()


def test_check_mode_verifies_the_table_and_touches_nothing(tmp_path):
    prog = install(tmp_path / "prog")
    r = subprocess.run(robot_cmd(prog, "--check"), capture_output=True, text=True,
                       env=dict(os.environ, TWRCTL_SYSFS_ROOT=str(tmp_path / "none")))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["table"]["sha256"] == lqr_table()["sha256"] and out["ok"]
    assert not (prog / "logs").exists()
    doc = json.loads((prog / "table.json").read_text())
    doc["table"][0][0][0] = 0.0
    (prog / "table.json").write_text(json.dumps(doc))
    r = subprocess.run(robot_cmd(prog, "--check"), capture_output=True, text=True)
    assert r.returncode == 2 and "checksum mismatch" in r.stderr and "sha256" in r.stderr
