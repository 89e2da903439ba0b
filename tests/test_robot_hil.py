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

from ev3_fakebrick import PERIOD, FakeBrick, LockstepSim, lqr_table, need_c_runtime, robot_cmd

from twrctl.deploy import ev3 as dep
from twrctl.deploy.robot import twrbalance

DEG = 180 / math.pi
# quick calibration and start; the start window holds the test's initial poses; the
# watchdog (real time) is generous: the lock-step simulation may be slowed by the machine
FAST = {"calibration_s": 0.2, "calibration_settle_s": 0.02, "start_countdown_s": 0.1,
        "start_within_deg": 15.0, "timing_loops": 20, "watchdog_s": 5.0}


#: every test that runs the program as its own process runs each runtime: the Python
#: program, and the C runtime's binary under qemu-arm (the same checks); these two test the
#: Python program's own functions in this process
PYTHON_ONLY = {"test_every_catchable_terminating_signal_is_handled",
               "test_a_signal_inside_the_stop_cannot_skip_it"}
RUNTIME = "python"  # the runtime install() ships (set per test by the fixture below)


def pytest_generate_tests(metafunc):
    if metafunc.function.__name__ not in PYTHON_ONLY and "runtime" in metafunc.fixturenames:
        metafunc.parametrize("runtime", dep.RUNTIMES, indirect=True)


@pytest.fixture(autouse=True)
def runtime(request, monkeypatch):
    rt = getattr(request, "param", "python")
    if rt == "c":
        need_c_runtime()
    monkeypatch.setattr(sys.modules[__name__], "RUNTIME", rt)
    return rt


def install(folder: Path, table: dict | None = None, robot: Path | None = None,
            **settings) -> Path:
    """The bundle deploy would send, written to a folder (as on the brick); ``robot``: a
    folder whose program files replace the shipped ones (a mutated copy)."""
    b = dep.make_bundle(table or lqr_table(), {**FAST, **settings}, "test", runtime=RUNTIME)
    folder.mkdir(parents=True)
    for f in b.all_files:
        src = Path(robot) / f.name if robot and (Path(robot) / f.name).exists() else None
        (folder / f.name).write_bytes(src.read_bytes() if src else f.data)
        (folder / f.name).chmod(f.mode)
    return folder


MUTANT = None  # a folder of mutated program files every run() uses (tests/test_robot_mutants)
# the program's logic is tested on a robot that balances: the fake's ideal tacho (the true
# rate as `speed`), unless a test asks for the driver's (test_wheel_rate_prediction.py)
SIM = {"tacho": "ideal"}


def run(tmp_path, sim_kw=None, table=None, args=(), brick_kw=None, robot=None, **settings):
    prog = install(tmp_path / "prog", table, robot or MUTANT, **settings)
    brick = FakeBrick(tmp_path / "sys", **(brick_kw or {}))
    sim = LockstepSim(brick, **{**SIM, **(sim_kw or {})})
    res = sim.serve(robot_cmd(prog, *args), dict(os.environ), timeout=120)
    res.brick = brick
    res.led_at_start = sim.led_at_start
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
    assert pitch[0] == pytest.approx(10.0) and abs(pitch).max() <= 10.0 + 1e-3
    last = r.t[r.running] > r.t[r.running][-1] - 1.0
    assert abs(pitch[last]).max() < 0.5 and abs(x[last, 3] * DEG).max() < 5.0
    assert abs(r.v[r.running][:20]).max() > 7.0  # it had to work for it
    assert stopped(r.brick)
    rows, stop = log_rows(r.logs[0])
    assert stop["reason"] == "duration"
    # the program's estimate followed the true pitch (gyro offset calibrated away)
    assert abs(rows["pitch_deg"][-1] - pitch[-1]) < 0.5
    # the brick's timing: every loop costs the profile's ~9.1 ms, wake-ups jitter
    dt = rows["dt"][1:]
    assert abs(dt.mean() / PERIOD - 1) < 0.05 and dt.std() > 1e-4
    # 5 reads, the arithmetic and 2 duty writes: 9.09 ms; 6.85 ms when the duty is unchanged
    assert rows["busy"].max() == pytest.approx(0.00909, abs=2e-4)
    assert 0.0068 < rows["busy"].mean() < 0.0091
    # the whole body (the previous loop's, in the next row): the busy part and the rest
    assert (rows["body"][1:] >= rows["busy"][:-1] - 1e-9).all()
    offset = float(re.search(r"gyro offset (\S+) deg/s", r.stderr).group(1))
    assert offset == pytest.approx(1.4, abs=0.2)  # 40 integer readings, noise 0.3 deg/s
    # the start cue: said on the screen, green LEDs when the motors started
    assert "calibrated: hold the robot upright" in r.stdout and "starting in 1" in r.stdout
    assert "live t=" in r.stdout and "battery=8.00 V" in r.stdout
    assert r.led_at_start == "green"


def test_same_trajectory_as_the_sampled_simulation(tmp_path):
    """The program on the brick is the one twrctl simulates (twrctl.sim.sampled): with the
    driver's tacho speed, both fall the same way from 12 deg (the simulation predicts it)."""
    from twrctl.tables.formats import to_json
    from twrctl.io.schema.scenario import load
    from twrctl.sim.sampled import simulate_sampled
    from twrctl.sim.setup import build_table, problem_from_scenario

    path = "scenarios/robot/twr-ev3-freezing-A.yaml"
    sets = ["initial.pitch=12", "simulation.duration=2", "simulation.integrator=rk4",
            "implementation.timing=none"]  # the fake brick here keeps ideal time
    sc = load(path, sets)
    table = build_table(sc, *sc.implementation.grid.as_tuples())
    sim = simulate_sampled(problem_from_scenario(sc), sc.implementation, table)
    # free, instant I/O and no drift observer: what the sampled simulation models
    r = run(tmp_path, {"pitch_deg": 12.0, "bias": 0.0, "noise": 0.0, "delay": 0.0,
                       "profile": None, "tacho": "driver"},
            table=json.loads(to_json(table)), brick_kw={"battery_v": 8.3},
            initial_pitch_deg=12, duration_s=2, gyro_drift_tau_s=0)
    assert r.rc == 5 and "fell over" in r.stderr, r.stderr
    assert sim.verdict.outcome.name != "STABILISED" and abs(sim.x[:, 2]).max() > 1.0
    t_hil = r.t[r.running] - r.t[r.running][0]
    p_hil = r.x[r.running][:, 2] * DEG
    p_sim = np.interp(t_hil, sim.t, sim.x[:, 2] * DEG)
    upright = abs(p_hil) < 30
    err = abs(p_hil - p_sim)[upright]
    print(f"driver speed: HIL against the sampled loop, max {err.max():.3f} deg until 30 deg")
    assert err.max() < 1.0, err.max()


def test_a_table_faster_than_the_brick_is_refused_before_the_motors_start(tmp_path):
    r = run(tmp_path, {"pitch_deg": 0.0}, table=lqr_table(period=0.004))
    assert r.rc == 8, r.stderr
    assert "not the table's 4 ms" in r.stderr and "holds a period of 14 ms" in r.stderr
    assert 'twrctl deploy ev3 SCENARIO.yaml --set "implementation.period=14 ms"' in r.stderr
    assert not r.running.any() and stopped(r.brick)


def test_a_push_past_the_fall_limit_stops_the_motors(tmp_path):
    r = run(tmp_path, {"pitch_deg": 0.0, "push": (1.0, 250.0)}, fall_limit_deg=35,
            duration_s=5)
    assert r.rc == 5, r.stderr
    assert "fell over: pitch" in r.stderr and "motors stopped" in r.stderr
    assert stopped(r.brick)
    rows, stop = log_rows(r.logs[0])
    assert stop["reason"] == "fell" and abs(rows["pitch_deg"][-1]) > 35.0
    assert rows["duty"][-1] == 0 and abs(rows["duty"][-40:-1]).max() == 100  # it fought
    pitch = abs(r.x[:, 2]) * DEG
    assert abs(pitch[-1] - 35.0) < 3.0  # where the robot really was when it stopped
    assert abs(r.v[-2]).max() > 7.0 and r.v[-1].tolist() == [0.0, 0.0]  # fought, then off


def test_a_duty_saturated_for_over_a_second_is_a_fall(tmp_path):
    """Held in the hand at 12 deg after the start (pitch inside the limit), wheels free."""
    r = run(tmp_path, {"pitch_deg": 12.0, "hold": lambda t: 12.0, "lifted": lambda t: True,
                       "noise": 0.0, "bias": 0.0}, initial_pitch_deg=12, duration_s=5,
            gyro_drift_tau_s=0)
    assert r.rc == 5, r.stderr
    assert "saturated at" in r.stderr and stopped(r.brick)
    rows, stop = log_rows(r.logs[0])
    assert 1.0 < rows["t"][-1] < 1.2 and abs(rows["pitch_deg"]).max() < 13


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


def test_the_motors_start_only_once_held_upright_and_still(tmp_path):
    # tilted, then brought upright over a second (22 deg/s), upright at 2 s
    pose = lambda t: 25.0 if t < 1.0 else max(3.0, 25.0 - 22.0 * (t - 1.0))
    r = run(tmp_path, {"pitch_deg": 25.0, "hold": pose}, initial_pitch_deg=25,
            fall_limit_deg=40, start_within_deg=5, start_countdown_s=1.0, duration_s=1)
    assert r.rc == 0, r.stderr
    t_on = r.t[r.running][0]
    assert 3.0 <= t_on < 3.2  # upright at 2 s, then the 1 s countdown
    assert r.stdout.count("starting in 1") == 1
    never = run(tmp_path / "b", {"pitch_deg": 25.0}, initial_pitch_deg=25,
                start_within_deg=5, start_wait_s=1.0)
    assert never.rc == 4 and "not held upright" in never.stderr and not never.running.any()


def test_leftover_motor_state_is_reset_at_start(tmp_path):
    """A killed run left the motors in run-direct at 60 % and inversed."""
    prog = install(tmp_path / "prog")
    brick = FakeBrick(tmp_path / "sys")
    for p in ("outA", "outD"):
        for name, val in (("command", "run-direct"), ("duty_cycle_sp", "60"),
                          ("polarity", "inversed")):
            (brick.motors[p] / name).write_text(val + "\n")
    assert brick.running() and abs(brick.voltages()).min() > 4
    sim = LockstepSim(brick, pitch_deg=2.0)
    r = sim.serve(robot_cmd(prog, "--initial-pitch", "2", "--duration", "1"), dict(os.environ))
    assert r.rc == 0, r.stderr
    first = r.running.argmax()
    assert first > 10 and not r.running[:first].any()  # stopped through calibration
    assert (brick.motors["outA"] / "polarity").read_text().strip() == "normal"
    assert abs(r.x[-1, 2]) * DEG < 5.0  # balancing, not fallen


def test_loops_that_overrun_for_too_long_stop_the_motors(tmp_path):
    late = lambda t: 0.012 if t > 0.5 else 0.0  # the brick cannot keep up after 0.5 s
    r = run(tmp_path, {"pitch_deg": 2.0, "late": late}, initial_pitch_deg=2, duration_s=5)
    assert r.rc == 6, r.stderr
    assert "ran late" in r.stderr and stopped(r.brick)
    rows, stop = log_rows(r.logs[0])
    assert stop["reason"] == "overrun" and 0.7 < rows["t"][-1] < 0.9


def test_a_mean_period_off_the_design_is_logged_then_stopped(tmp_path):
    """Another process takes CPU time every loop after 0.5 s: no single loop is late by
    half a period, yet the mean period is off the design."""
    r = run(tmp_path, {"pitch_deg": 8.0, "load": (0.0, 0.0085)}, initial_pitch_deg=8,
            duration_s=3.5)
    assert r.rc == 0, r.stderr
    assert "off the table's 15 ms" in r.stderr
    notes = [json.loads(ln[7:]) for ln in r.logs[0].read_text().splitlines()
             if ln.startswith("# note ")]
    assert len(notes) >= 2 and all(0.1 < n["off"] < 0.25 for n in notes), notes
    # the pitch is integrated with the measured dt: the estimate follows the truth (within
    # the rectangle rule's error while recovering at ~150 deg/s: measured 0.66 deg; with
    # the nominal 10 ms instead of the real ~11.5 ms: 2.8 deg)
    rows, _ = log_rows(r.logs[0])
    true = np.interp(rows["t"], r.t[r.running] - r.t[r.running][0], r.x[r.running][:, 2] * DEG)
    assert abs(rows["pitch_deg"] - true).max() < 1.2
    r = run(tmp_path / "b", {"pitch_deg": 2.0, "load": (0.5, 0.0125)}, initial_pitch_deg=2,
            duration_s=5)
    assert r.rc == 6 and "limit 25 %" in r.stderr and stopped(r.brick)
    rows, _ = log_rows(r.logs[0])
    assert rows["t"][-1] < 0.5 + 2 * 1.3  # within two 1 s windows of the load


def test_jitter_is_absorbed_by_the_measured_dt(tmp_path):
    rng = np.random.default_rng(3)
    late = lambda t: float(rng.uniform(0, 0.003))
    r = run(tmp_path, {"pitch_deg": 8.0, "late": late}, initial_pitch_deg=8, duration_s=3,
            gyro_drift_tau_s=0)
    assert r.rc == 0, r.stderr
    rows, _ = log_rows(r.logs[0])
    assert rows["dt"][1:].std() > 5e-4  # the loop really jittered
    assert abs(r.x[-1, 2]) * DEG < 0.5
    assert abs(rows["pitch_deg"][-1] - r.x[-1, 2] * DEG) < 0.3


DRIFT_BOUND_DEG = 2.5  # asserted bound [deg] for a +0.5 deg/s offset step (measured: 2.14)


def test_gyro_drift_after_calibration_is_tracked(tmp_path):
    """+0.5 deg/s offset step 1 s after the start, 120 s of simulated time."""
    r = run(tmp_path, {"pitch_deg": 0.0, "drift": (1.0, 0.5)}, duration_s=120, log_every=10)
    assert r.rc == 0, r.stderr  # no false fall
    rows, stop = log_rows(r.logs[0])
    assert stop["reason"] == "duration"
    t_true = r.t[r.running] - r.t[r.running][0]
    true = np.interp(rows["t"], t_true, r.x[r.running][:, 2] * DEG)
    err = abs(rows["pitch_deg"] - true)
    print(f"drift +0.5 deg/s: max |pitch estimate - true| = {err.max():.2f} deg, "
          f"final offset {rows['gyro_offset'][-1]:.2f} deg/s")
    assert err.max() < DRIFT_BOUND_DEG
    assert rows["gyro_offset"][-1] == pytest.approx(1.5, abs=0.1)  # 1.0 + the 0.5 step
    assert abs(true[rows["t"] > 100]).max() < 2.0
    # without tracking the estimate ramps at 0.5 deg/s: past the bound within seconds
    off = run(tmp_path / "off", {"pitch_deg": 0.0, "drift": (1.0, 0.5)}, duration_s=15,
              log_every=10, gyro_drift_tau_s=0)
    rows, _ = log_rows(off.logs[0])
    true = np.interp(rows["t"], off.t[off.running] - off.t[off.running][0],
                     off.x[off.running][:, 2] * DEG)
    assert abs(rows["pitch_deg"] - true).max() > 3 * DRIFT_BOUND_DEG


def test_any_exception_stops_the_motors(tmp_path):
    r = run(tmp_path, {"pitch_deg": 3.0, "corrupt_at": 0.5}, initial_pitch_deg=3,
            duration_s=5)
    assert r.rc == 1 and "unexpected error: ValueError" in r.stderr
    assert stopped(r.brick) and r.running[:-1].any()


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT", "SIGUSR1",
                                 "SIGUSR2", "SIGPIPE", "SIGALRM"])
def test_signals_stop_the_motors(tmp_path, sig):
    r = run(tmp_path, {"pitch_deg": 3.0, "signal_at": (0.3, getattr(signal, sig))},
            initial_pitch_deg=3)
    assert r.rc == 0 and f"stopped by {sig}" in r.stderr, r.stderr
    assert stopped(r.brick) and r.running[:-1].any()
    _, stop = log_rows(r.logs[0])
    assert stop["reason"] == "stopped"


def test_a_burst_of_signals_cannot_skip_the_stop(tmp_path):
    burst = [int(s) for s in twrbalance.CATCH if s not in (signal.SIGTSTP, signal.SIGTTIN,
                                                             signal.SIGTTOU)] * 20
    r = run(tmp_path, {"pitch_deg": 3.0, "signal_at": (0.3, burst)}, initial_pitch_deg=3)
    assert r.rc == 0, r.stderr
    assert r.stderr.count("stopped by") == 1 and stopped(r.brick)


def test_every_catchable_terminating_signal_is_handled():
    names = {n for n in ("SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT", "SIGUSR1", "SIGUSR2",
                         "SIGPIPE", "SIGALRM", "SIGVTALRM", "SIGPROF", "SIGXCPU", "SIGXFSZ",
                         "SIGPWR", "SIGTSTP")}
    assert names <= {s.name for s in map(signal.Signals, twrbalance.CATCH)}
    # the handler: the first signal ends the run, any later one cannot interrupt the stop
    twrbalance._STATE.update(stopping=False, fired=None)
    with pytest.raises(twrbalance.Stop, match="stopped by SIGHUP"):
        twrbalance._on_signal(signal.SIGHUP, None)
    assert twrbalance._on_signal(signal.SIGTERM, None) is None


def test_a_blocked_loop_is_stopped_by_the_watchdog(tmp_path):
    """The simulator stops answering mid-run, as a stuck sysfs read blocks the loop."""
    limit = 0.25  # overrun_limit_s; the watchdog's default is 0.8 of it
    prog = install(tmp_path / "prog", watchdog_s=None, initial_pitch_deg=3)
    brick = FakeBrick(tmp_path / "sys")
    sim = LockstepSim(brick, pitch_deg=3.0, stall=(0.5, 10.0))
    r = sim.serve(robot_cmd(prog), dict(os.environ))
    assert r.rc == 6, r.stderr
    assert "the watchdog stopped the motors" in r.stderr and stopped(brick)
    print(f"watchdog: motors stopped {sim.stall_stopped_after:.3f} s into the stall")
    assert sim.stall_stopped_after is not None and sim.stall_stopped_after < limit


def test_one_controller_at_a_time(tmp_path):
    prog = install(tmp_path / "prog")
    (prog / "logs").mkdir()
    # a live process that is this program (its command line names twrbalance.py)
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)",
                              str(prog / "twrbalance.py")])
    sleeper = subprocess.Popen(["sleep", "30"])  # alive, but not a controller
    try:
        (prog / "logs" / "twrbalance.pid").write_text(f"{other.pid}\n")
        FakeBrick(tmp_path / "sys").close()
        env = dict(os.environ, TWRCTL_SYSFS_ROOT=str(tmp_path / "sys"))
        r = subprocess.run(robot_cmd(prog), env=env, capture_output=True, text=True, timeout=30)
        assert r.returncode == 7 and f"pid {other.pid}" in r.stderr
        (prog / "logs" / "twrbalance.pid").write_text(f"{sleeper.pid}\n")
        env["TWRCTL_SYSFS_ROOT"] = str(tmp_path / "none")
        r = subprocess.run(robot_cmd(prog), env=env, capture_output=True, text=True, timeout=30)
        assert r.returncode == 3 and "stale pid file" in r.stderr
    finally:
        for p in (other, sleeper):
            p.kill()
            p.wait()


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


REPLAY_RMS_PITCH_DEG = 0.06  # tolerance [deg]; measured 0.033-0.040 over seeds 1-3
REPLAY_TACHO = "driver"  # the replay simulates the driver's tacho


def _replayed(tmp_path, c=None, seed=1):
    """A run from 14 deg (the duty saturates: open loop, where a model error shows), 0.8 s,
    the drift observer off (the sampled simulation does not model it), replayed."""
    from ev3_fakebrick import ev3_constants
    from twrctl.deploy.replay import replay_log
    from twrctl.deploy.runlog import read_log

    table = lqr_table()
    r = run(tmp_path, {"pitch_deg": 14.0, "seed": seed, "tacho": REPLAY_TACHO,
                       "c": c if c is not None else ev3_constants(1.0)}, table=table,
            initial_pitch_deg=14, start_within_deg=16, duration_s=0.8, gyro_drift_tau_s=0,
            calibration_s=1.0)
    assert r.rc == 0, r.stderr
    (tmp_path / "t.json").write_text(json.dumps(table))
    return replay_log(read_log(r.logs[0]), tmp_path / "t.json", png=tmp_path / "replay.png")


@pytest.mark.xfail(reason="issue 27: with the driver's tacho the replay (0.27 deg RMS over 0.4 s) "
                   "does not yet match the run to 0.06 deg: the replay does not model the "
                   "500 Hz copy's phase nor the held robot's idle entries", strict=False)
def test_replay_matches_the_run_and_sees_a_heavier_body(tmp_path):
    from ev3_fakebrick import ev3_constants

    nominal = _replayed(tmp_path / "nominal")
    heavy = _replayed(tmp_path / "heavy", ev3_constants(1.2))  # +20 % body mass
    print("replay RMS nominal:", nominal.rms, "heavy:", heavy.rms)
    assert nominal.rms["pitch_deg"] < REPLAY_RMS_PITCH_DEG  # measured 0.033
    assert heavy.rms["pitch_deg"] > 2.5 * nominal.rms["pitch_deg"]  # measured 0.143
    assert heavy.rms["wheel_deg"] > 2 * nominal.rms["wheel_deg"]
    assert nominal.png.read_bytes()[:4] == b"\x89PNG"
    # the command: the same numbers; a missing or a foreign table is one clear line
    from typer.testing import CliRunner
    from twrctl.cli.main import app

    log = nominal.log.path
    r = CliRunner().invoke(app, ["replay", str(log), "--table", str(tmp_path / "nominal" /
                                                                     "t.json"), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["rms_pitch_deg"] == pytest.approx(nominal.rms["pitch_deg"])
    r = CliRunner().invoke(app, ["replay", str(log)])
    assert r.exit_code == 2 and "give the run's table with --table" in r.output
    other = tmp_path / "other.json"
    other.write_text(json.dumps(lqr_table(period=0.012)))
    r = CliRunner().invoke(app, ["replay", str(log), "--table", str(other)])
    assert r.exit_code == 2 and "not the table of the run" in r.output


def test_a_signal_inside_the_stop_cannot_skip_it(tmp_path, monkeypatch):
    """In-process: each motor's stop is hit by a SIGTERM as it starts; both motors must
    still end stopped (the first signal of a run ends it, no later one can interrupt)."""
    import threading
    import time

    from twrctl.deploy.robot import ev3io, lut as robot_lut

    brick = FakeBrick(tmp_path / "sys")
    sim = LockstepSim(brick, pitch_deg=2.0)
    srv, sock = sim.listen()
    th = threading.Thread(target=sim.serve_one, args=(srv,), kwargs={"timeout": 60})
    th.start()
    monkeypatch.setenv("TWRCTL_SYSFS_ROOT", str(brick.root))
    monkeypatch.setenv("TWRCTL_LOCKSTEP", sock)
    real_stop = ev3io.Motor.stop
    hits = []

    def stop_hit_by_a_signal(self):
        hits.append(self.name)
        os.kill(os.getpid(), signal.SIGTERM)  # delivered before the stop's first line
        time.sleep(0.005)
        return real_stop(self)

    monkeypatch.setattr(ev3io.Motor, "stop", stop_hit_by_a_signal)
    cfg = twrbalance.check_config({**FAST, "initial_pitch_deg": 2, "duration_s": 0.5,
                                   "log_dir": str(tmp_path / "logs")})
    table = robot_lut.Table(lqr_table())
    saved = {s: signal.getsignal(s) for s in twrbalance.CATCH}
    try:
        rc = twrbalance.run_controller(table, cfg)
    finally:
        for s, h in saved.items():
            signal.signal(s, h)
        th.join(30)
        srv.close()
    assert stopped(brick)
    sim.result(rc, "")  # closes the brick and its inotify watch
    assert rc == 0 and hits[:2] == ["left", "right"]


def test_without_the_start_check_a_4ms_table_overruns_on_the_fake_brick(tmp_path):
    """The fake brick's clock is the timing profile's: a 4 ms loop that costs 9.1 ms runs
    late, as on a brick (the start check, removed from a copy here, would refuse it)."""
    import shutil

    from ev3_fakebrick import ROBOT_DIR

    if RUNTIME == "c":
        from ev3_fakebrick import mutated_c

        robot = mutated_c(tmp_path / "m", "twrbalance.c",
                          "if (cost * c->period_margin > period) {", "if (0) {")
    else:
        robot = tmp_path / "robot"
        shutil.copytree(ROBOT_DIR, robot, ignore=shutil.ignore_patterns("__pycache__", "c"))
        src = (robot / "twrbalance.py").read_text()
        check = 'if cost * cfg["period_margin"] > period:'
        assert src.count(check) == 1
        (robot / "twrbalance.py").write_text(src.replace(check, "if False:"))
    r = run(tmp_path / "r", {"pitch_deg": 2.0}, table=lqr_table(period=0.004), robot=robot,
            initial_pitch_deg=2, duration_s=5)
    assert r.rc == 6 and ("off the table's 4 ms" in r.stderr or "ran late" in r.stderr), \
        r.stderr
    rows, _ = log_rows(r.logs[0])
    assert rows["dt"][1:].mean() > 0.0065  # the loop's cost (6.9-9.1 ms), not 4 ms
    assert stopped(r.brick)
