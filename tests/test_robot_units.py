"""The on-robot package piece by piece: Python 3.5, the table reader, device discovery,
settings; and the host side that bundles it (files, modes, checks of the table)."""
from __future__ import annotations

import ast
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ev3_fakebrick import FakeBrick, lqr_table

from twrctl.deploy import DeployError
from twrctl.deploy import ev3 as dep
from twrctl.deploy.robot import controller, ev3io, lut, twrbalance

ROBOT = Path(dep.__file__).parent / "robot"


# ------------------------------------------------------------------ Python 3.5

def test_robot_package_parses_as_python_3_5():
    for f in sorted(ROBOT.glob("*.py")):
        ast.parse(f.read_text(), str(f), feature_version=(3, 5))  # no f-strings, annotations


def _vermin(path) -> subprocess.CompletedProcess:
    code = ("import sys; from vermin.main import main; sys.argv[0] = 'vermin'; "
            "sys.exit(main())")
    return subprocess.run([sys.executable, "-c", code, "-t=3.5-", "--no-tips", "--violations",
                           "--eval-annotations", str(path)], capture_output=True, text=True)


def test_vermin_finds_nothing_newer_than_3_5(tmp_path):
    pytest.importorskip("vermin")
    r = _vermin(ROBOT)
    assert r.returncode == 0, r.stdout + r.stderr
    bad = tmp_path / "new.py"
    bad.write_text("v: int = 1\nprint(f'{v}')\n")
    assert _vermin(bad).returncode != 0  # the check can fail


def test_robot_package_imports_only_the_standard_library():
    stdlib = set(sys.stdlib_module_names)
    own = {p.stem for p in ROBOT.glob("*.py")}
    for f in ROBOT.glob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module.split(".")[0]]
            else:
                continue
            assert set(names) <= stdlib | own, (f.name, names)


# ------------------------------------------------------------------ the table reader

def _random_table(lookup="nearest"):
    from twrctl.tables.formats import to_json
    from twrctl.tables.table import LookupTable, grid_axis

    rng = np.random.default_rng(0)
    a3, a4 = grid_axis(-20, 20, 1), grid_axis(-130, 130, 5)
    gains = rng.normal(size=(len(a3), len(a4), 4))
    t = LookupTable(a3, a4, gains, ["K1", "K2", "K3", "K4"], -0.5,
                    {"system": "twr", "period_s": 0.004, "vmax": 8.3, "lookup": lookup})
    return t, json.loads(to_json(t))


@pytest.mark.parametrize("method", ["nearest", "bilinear"])
def test_lookup_matches_twrctl_and_clamps(method):
    from twrctl.tables.lookups import lookup

    table, doc = _random_table(method)
    robot = lut.Table(doc)
    assert robot.sha256 == table.sha256()  # pure-Python checksum == numpy's
    rng = np.random.default_rng(1)
    x3 = np.concatenate([rng.uniform(-30, 30, 300), [-20, 20, 0.5, -0.5, 19.99, 250]])
    x4 = np.concatenate([rng.uniform(-200, 200, 300), [-130, 130, 2.5, -2.5, 0.0, -999]])
    want = lookup(table, x3, x4, method)
    got = np.array([robot.gains(a, b) for a, b in zip(x3, x4)])
    assert np.allclose(got[:, :4], want, rtol=0, atol=1e-12)
    assert np.all(got[:, 4] == -0.5)
    assert robot.gains(1e6, -1e6)[:4] == tuple(table.gains[-1, 0])


@pytest.mark.parametrize("edit, field, words", [
    (lambda d: d.update(system="cartpole"), "system", "two-wheeled"),
    (lambda d: d.update(gains=["P31", "P32", "P33", "P34"]), "gains", "K1"),
    (lambda d: d.update(period_s=0), "period_s", "> 0"),
    (lambda d: d.update(K5=None), "K5", "finite number"),
    (lambda d: d.update(lookup="cubic"), "lookup", "nearest, bilinear"),
    (lambda d: d["grid"]["x3_deg"].update(lo=1.0), "grid.x3_deg", "upright"),
    (lambda d: d["grid"]["x4_deg_s"].update(step=7.0), "grid.x4_deg_s", "does not divide"),
    (lambda d: d["table"].pop(), "table", "41 x 53 x 4"),
    (lambda d: d["table"][2][3].__setitem__(1, float("nan")), "table", "cell [2][3]"),
    (lambda d: d["table"][2][3].__setitem__(1, 1.5), "sha256", "checksum mismatch"),
    (lambda d: d.update(version=2), "version", "not supported"),
])
def test_bad_tables_name_the_field(edit, field, words):
    doc = lqr_table()
    edit(doc)
    with pytest.raises(lut.TableError) as exc:
        lut.Table(doc, "t.json")
    assert exc.value.field == field and words in str(exc.value)
    assert str(exc.value).startswith("t.json: " + field)


def test_a_k5_table_is_used_per_cell():
    doc = lqr_table()
    doc["gains"] = lut.GAINS5
    doc["table"] = [[cell + [-0.25 - i * 0.01] for cell in row] for i, row in
                    enumerate(doc["table"])]
    doc["sha256"] = lut.table_sha256(doc["table"])
    t = lut.Table(doc)
    assert t.gains(-20, 0)[4] == -0.25 and t.gains(20, 0)[4] == pytest.approx(-0.65)


# ------------------------------------------------------------------ sysfs discovery

def test_devices_are_found_by_address_and_driver(tmp_path, monkeypatch):
    FakeBrick(tmp_path).close()
    monkeypatch.setenv(ev3io.ROOT_ENV, str(tmp_path))
    # motor4 is outA, motor7 is outD: the index says nothing
    assert ev3io.find("tacho-motor", ev3io.LARGE_MOTOR, "outD", "left").endswith("motor7")
    assert ev3io.find("tacho-motor", ev3io.LARGE_MOTOR, "ev3-ports:outA", "r").endswith(
        "motor4")
    assert ev3io.find("lego-sensor", ev3io.GYRO, None, "gyro").endswith("sensor5")
    with pytest.raises(ev3io.DeviceError, match="expected lego-ev3-l-motor on outB, found "
                                                 "lego-ev3-m-motor"):
        ev3io.find("tacho-motor", ev3io.LARGE_MOTOR, "outB", "left motor")
    with pytest.raises(ev3io.DeviceError, match="2 devices of lego-ev3-l-motor"):
        ev3io.find("tacho-motor", ev3io.LARGE_MOTOR, None, "a motor")
    assert ev3io.Battery().path.endswith("lego-ev3-battery")  # not the USB supply
    g = ev3io.Gyro(ev3io.find("lego-sensor", ev3io.GYRO, "in2", "gyro"))
    assert (tmp_path / "lego-sensor" / "sensor5" / "mode").read_text() == "GYRO-RATE"
    (tmp_path / "lego-sensor" / "sensor5" / "value0").write_text("-17\n")
    assert g.rate() == -17.0
    g.close()


def test_duty_writer_keeps_the_file_open_and_rewrites_it(tmp_path, monkeypatch):
    FakeBrick(tmp_path).close()
    monkeypatch.setenv(ev3io.ROOT_ENV, str(tmp_path))
    m = ev3io.Motor(str(tmp_path / "tacho-motor" / "motor4"), "right")
    m.setup("normal", "coast")
    duty = tmp_path / "tacho-motor" / "motor4" / "duty_cycle_sp"
    for v in (100, -7, 42.6, -100):
        m.duty(v)
        assert duty.read_text() == str(int(round(v)))
    m.run_direct()
    assert (tmp_path / "tacho-motor" / "motor4" / "command").read_text() == "run-direct"
    assert m.stop() == [] and duty.read_text() == "0"
    m.close()


# ------------------------------------------------------------------ settings and control law

@pytest.mark.parametrize("settings, words", [
    ({"fall_limt_deg": 30}, "unknown setting(s) fall_limt_deg"),
    ({"polarity": "reversed"}, "polarity must be normal or inversed"),
    ({"gyro_sign": 2}, "gyro_sign must be 1 or -1"),
    ({"fall_limit_deg": "40"}, "fall_limit_deg must be a number"),
    ({"initial_pitch_deg": 50}, "inside the fall limit"),
    ({"wheel_rate": "exact"}, "wheel_rate must be one of speed, difference"),
    ({"overrun_limit_s": 0}, "overrun_limit_s must be > 0"),
    ({"fall_limit_deg": 1e9}, "fall_limit_deg must be in (0, 60] deg"),
    ({"fall_limit_deg": -5}, "fall_limit_deg must be > 0"),
    ({"left_polarity": "backwards"}, "left_polarity must be normal or inversed"),
    ({"period_warn": 0.3}, "period_warn (0.3) must be below period_stop (0.25)"),
    ({"watchdog_s": 0}, "watchdog_s must be > 0 s or null"),
    ({"period_margin": 0.5}, "period_margin must be >= 1"),
])
def test_bad_settings_are_refused_before_anything_is_sent(settings, words):
    with pytest.raises(DeployError, match=re_escape(words)):
        dep.make_bundle(lqr_table(), settings, "t.json")


def re_escape(s):
    import re
    return re.escape(s)


def test_control_law_and_duty():
    k = (-1.39, -1.45, -59.85, -7.17, -0.5)
    x = [0.1, 0.2, 0.05, -0.3, 0.01]
    assert controller.voltage(k, x) == pytest.approx(-float(np.dot(k, x)))
    assert controller.duty(4.0, 8.0) == 50.0 and controller.duty(-20.0, 8.0) == -100.0


def test_drift_observer_bounds_the_pitch_error_of_an_offset_step():
    """A still robot (true rate 0), offset +0.5 deg/s after calibration: the error peaks
    near step * tau / e and decays; without the observer it ramps."""
    tau = 10.0
    for drift_tau, check in ((tau, lambda e: 0.5 * tau / math.e * 0.9 < max(e) <
                              0.5 * tau / math.e * 1.1 and abs(e[-1]) < 0.1),
                             (0.0, lambda e: e[-1] == pytest.approx(0.5 * 59.99, rel=1e-3))):
        est = controller.Estimator(offset=1.0, drift_tau=drift_tau)
        est.track = True
        err = [math.degrees(est.update(k * 0.01, 1.5, 0.0)[0][2]) for k in range(12000)]
        assert check(err[:6000] if drift_tau == 0 else err), max(err)
    assert est.offset == 1.0  # off: the offset never moves


def test_estimator_integrates_with_the_measured_dt():
    est = controller.Estimator(offset=2.0, pitch0_deg=5.0)
    x, dt = est.update(0.0, 2.0, 100.0, 0.0)
    assert dt == 0.0 and x[2] == pytest.approx(math.radians(5)) and x[0] == x[2]
    x, dt = est.update(0.010, 12.0, 103.0, 30.0)  # 10 deg/s for 10 ms, wheel +3 deg
    assert dt == pytest.approx(0.010)
    assert x[2] == pytest.approx(math.radians(5.1))
    assert x[3] == pytest.approx(math.radians(10.0))
    assert x[0] == pytest.approx(math.radians(3.0 + 5.1))
    assert x[1] == pytest.approx(math.radians(30.0 + 10.0))
    assert x[4] == pytest.approx(0.005 * (math.radians(5) + math.radians(8.1)))


# ------------------------------------------------------------------ the host side

def test_bundle_files_modes_line_endings_and_version():
    b = dep.make_bundle(lqr_table(), {}, "t.json", now=0.25)
    by = {f.name: f for f in b.all_files}
    assert by["twrbalance.py"].mode == 0o755 and by["lut.py"].mode == 0o644
    assert all(b"\r\n" not in f.data for f in b.all_files)
    assert b.version.startswith("19700101T000000.250Z-")
    # two deploys within one second still sort in the order they were made
    later = dep.make_bundle(lqr_table(period=0.005), {}, "t.json", now=0.75)
    assert sorted([later.version, b.version]) == [b.version, later.version]
    sums = dict(reversed(ln.split("  ")) for ln in by["SHA256SUMS"].data.decode().splitlines())
    assert sums == {f.name: f.sha256 for f in b.files}
    assert dep.as_file("x.py", b"#!/bin/sh\r\necho\r\n") == dep.File("x.py",
                                                                     b"#!/bin/sh\necho\n",
                                                                     0o755)
    b2 = dep.make_bundle(lqr_table(), {"fall_limit_deg": 30}, "t.json", now=0)
    assert b2.version != b.version and b2.table["sha256"] == b.table["sha256"]


def test_robot_scenario_sets_the_robot_like_its_simulation(tmp_path):
    from twrctl.deploy.source import load_source

    src = load_source(Path("scenarios/robot/twr-ev3-lqr.yaml"))
    assert src.settings == {"wheel_rate": "speed", "wheel_rate_window": 5}
    t = lut.Table(src.doc)
    assert (t.period, t.vmax, t.lookup) == (0.015, 8.3, "nearest")
    scen = tmp_path / "s.yaml"
    text = Path("scenarios/robot/twr-ev3-lqr.yaml").read_text()
    scen.write_text(text.replace("wheel_rate: speed", "wheel_rate: exact"))
    with pytest.raises(DeployError, match="implementation.wheel_rate"):
        load_source(scen)
    with pytest.raises(DeployError, match="no such file"):
        load_source(tmp_path / "missing.yaml")


def test_run_log_reads_back(tmp_path):
    from twrctl.deploy.runlog import read_log

    p = tmp_path / "run.csv"
    p.write_text("# twrctl-ev3-log 1 {\"period_s\": 0.004, \"table_sha256\": \"ab\"}\n"
                 + ",".join(twrbalance.COLUMNS) + "\n"
                 + "0.0,0,0,0.001,1,2,3,4,0,0.5,6,8.1,3,1,0\n"
                 + "0.004,0.004,0,0.002,1,2,3,4,0,0.5,6,8.1,3,1,0.003\n"
                 + "# note {\"off\": 0.15}\n# stop {\"reason\": \"fell\"}\n")
    log = read_log(p)
    s = log.summary()
    assert s["loops"] == 2 and s["dt_mean_ms"] == pytest.approx(4.0) and log.reason == "fell"
    assert s["busy_max_ms"] == pytest.approx(2.0) and s["period_warnings"] == 1
    with pytest.raises(DeployError, match="not a twrbalance run log"):
        read_log(Path(__file__))


def test_the_package_ships_the_robot_files():
    names = {f.name for f in dep.program_files()}
    assert names == set(dep.MODULES) and dep.MODULES[0] == dep.PROGRAM
    assert shutil.which("sha256sum")  # what the brick runs to verify (coreutils)
