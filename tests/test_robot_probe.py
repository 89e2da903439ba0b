"""The brick probe against the fake brick: timing, and wiring mistakes it must find.

The person at the table is simulated: the robot is held (wheels lifted while
the motors spin), put down, then tilted forward 20 deg at t = 10 s.
"""
from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import pytest

from ev3_fakebrick import FakeBrick, LockstepSim, lqr_table
from test_robot_hil import run

from twrctl.deploy import ev3 as dep
from twrctl.deploy.profile import BrickProfile, check_period
from twrctl.deploy import DeployError

QUICK = ["--calibration-s", "0.2", "--loops", "100", "--lift-wait", "3", "--put-down-wait",
         "3", "--tilt-wait", "10"]


def tilt(t):
    return 0.0 if t < 10.0 else min(20.0, 20.0 * (t - 10.0))  # forward, 20 deg/s


def probe(tmp_path: Path, **brick_kw):
    prog = tmp_path / "probe"
    prog.mkdir(parents=True)
    for f in dep.program_files(dep.MODULES + (dep.PROBE,)):
        (prog / f.name).write_bytes(f.data)
        (prog / f.name).chmod(f.mode)
    brick = FakeBrick(tmp_path / "sys", **brick_kw)
    sim = LockstepSim(brick, pitch_deg=0.0, hold=tilt, lifted=lambda t: t < 6.5)
    out = tmp_path / "brick-profile.json"
    r = sim.serve([sys.executable, str(prog / "probe.py"), "--out", str(out), *QUICK],
                  dict(os.environ), timeout=120)
    return r, (BrickProfile.model_validate_json(out.read_text()) if out.exists() else None)


def test_probe_measures_the_timing_profile_of_the_brick(tmp_path):
    r, prof = probe(tmp_path)
    assert r.rc == 0, r.stdout + r.stderr
    # the fake brick charges the default profile: the probe measures it back
    assert prof.sysfs_read_s == pytest.approx(0.87e-3, rel=0.05)
    # the motors in run-direct at duty 0: a write costs what it costs while running
    assert prof.sysfs_write_s == pytest.approx(1.12e-3, rel=0.05)
    assert prof.compute_s == pytest.approx(2.5e-3, rel=0.05)
    b = prof.brick
    # 9.09 ms of work plus the wake-ups' jitter (0.4 ms on average), x 1.5, whole ms
    assert b.loop_period_s == pytest.approx(9.5e-3, rel=0.05)
    assert b.period_s == pytest.approx(math.ceil(b.loop_period_s * 1.5e3) * 1e-3)
    assert (b.gyro_sign, b.left_polarity, b.right_polarity) == (1, "normal", "normal")
    assert b.battery_v == pytest.approx(8.0)
    assert "tilt it FORWARD" in r.stdout and "LIFT the robot" in r.stdout
    # the file is a timing profile: the sampled simulation can run on it (by path)
    from twrctl.io.schema.timing import load_profile

    assert load_profile(tmp_path / "brick-profile.json").loop_cost_s() == pytest.approx(
        prof.timing().loop_cost_s())


def test_probe_finds_a_mirrored_motor_and_a_reversed_gyro_and_the_deploy_uses_it(tmp_path):
    wiring = {"mirrored": ("outD",), "gyro_reversed": True}
    r, prof = probe(tmp_path / "p", **wiring)
    assert r.rc == 0, r.stdout + r.stderr
    b = prof.brick
    assert (b.gyro_sign, b.left_polarity, b.right_polarity) == (-1, "inversed", "normal")
    # a deploy with the profile's settings balances this robot; without them it falls
    good = run(tmp_path / "good", {"pitch_deg": 5.0}, brick_kw=wiring, initial_pitch_deg=5,
               duration_s=2, **prof.settings())
    assert good.rc == 0, good.stderr
    assert abs(good.x[-1, 2]) * 57.3 < 1.0
    bad = run(tmp_path / "bad", {"pitch_deg": 5.0}, brick_kw=wiring, initial_pitch_deg=5,
              duration_s=2)
    assert bad.rc == 5, bad.stderr


def test_probe_without_a_tilt_writes_no_profile_and_stops_the_motors(tmp_path):
    prog = tmp_path / "probe"
    prog.mkdir(parents=True)
    for f in dep.program_files(dep.MODULES + (dep.PROBE,)):
        (prog / f.name).write_bytes(f.data)
    brick = FakeBrick(tmp_path / "sys")
    sim = LockstepSim(brick, pitch_deg=0.0, hold=lambda t: 0.0, lifted=lambda t: True)
    out = tmp_path / "bp.json"
    r = sim.serve([sys.executable, str(prog / "probe.py"), "--out", str(out), *QUICK],
                  dict(os.environ), timeout=120)
    assert r.rc == 4 and "no tilt of 12 deg seen" in r.stdout and not out.exists()
    assert r.stdout.count("its tacho follows the duty") == 2  # the spins ran
    assert not brick.running("outA") and not brick.running("outD")


def test_probe_refuses_a_tacho_counting_against_its_drive(tmp_path):
    r, prof = probe(tmp_path, tacho_faulty=("outA",))
    assert r.rc == 4 and prof is None
    assert "right motor (ev3-ports:outA) turned" in r.stdout
    assert "no polarity setting can fix" in r.stdout


def test_a_table_faster_than_the_probed_brick_is_refused(tmp_path):
    doc = json.loads(json.dumps({
        "schema": "twrctl-timing-profile/1", "name": "b", "sysfs_read_s": 6e-5,
        "sysfs_write_s": 1.5e-3, "compute_s": 2.5e-3,
        "brick": {"loop_period_s": 0.0058, "period_s": 0.009, "battery_v": 8.0,
                  "gyro_sign": -1, "left_polarity": "inversed", "right_polarity": "normal"}}))
    prof = BrickProfile.model_validate(doc)
    check_period(prof, 0.010, "b.json", "s.yaml")  # held
    with pytest.raises(DeployError, match=r"holds 9 ms.*implementation.period=9 ms"):
        check_period(prof, 0.004, "b.json", "s.yaml")
    assert prof.settings() == {"gyro_sign": -1, "left_polarity": "inversed",
                               "right_polarity": "normal"}


def test_a_bad_brick_profile_is_one_clear_line(tmp_path):
    from typer.testing import CliRunner

    from twrctl.cli.main import app

    table = tmp_path / "t.json"
    table.write_text(json.dumps(lqr_table()))
    for text, words in (("{not json", "not a brick profile"),
                        (json.dumps({"schema": "twrctl-timing-profile/1", "name": "x",
                                     "sysfs_read_s": 6e-5, "sysfs_write_s": 1e-3,
                                     "compute_s": 2e-3}), "brick: Field required"),
                        (json.dumps({"schema": "twrctl-timing-profile/1", "name": "x",
                                     "sysfs_read_s": 6e-5, "sysfs_write_s": 1e-3,
                                     "compute_s": 2e-3, "brick": {
                                         "loop_period_s": 0.006, "period_s": 0.009,
                                         "battery_v": 8, "gyro_sign": 2,
                                         "left_polarity": "normal",
                                         "right_polarity": "normal"}}), "brick.gyro_sign")):
        bad = tmp_path / "bad.json"
        bad.write_text(text)
        r = CliRunner().invoke(app, ["deploy", "ev3", "push", str(table), "--profile", str(bad),
                                     "--dry-run"])
        assert r.exit_code == 2 and words in r.output and str(bad) in r.output, r.output
        assert "Traceback" not in r.output
