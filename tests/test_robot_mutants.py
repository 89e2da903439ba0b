"""The hardware-in-the-loop tests can fail: each defect a brick would punish, applied to a
copy of the robot program, makes at least one of them fail (mutation test).

The copy is patched in a temp folder; the HIL tests run against it (test_robot_hil's
``MUTANT``), as their own processes on the fake brick. Each mutation must match the
source exactly once, so a change to the program cannot silently void it.
"""
from __future__ import annotations

import shutil

import pytest

import test_robot_hil as hil
from ev3_fakebrick import ROBOT_DIR

MUTANTS = {
    "reversed gyro sign": ("controller.py", "math.radians(self.sign * (rate_raw_deg_s",
                           "math.radians(-self.sign * (rate_raw_deg_s",
                           [hil.test_balances_from_10_degrees]),
    "wrong polarity": ("ev3io.py", 'write_attr(os.path.join(self.path, "polarity"), polarity)',
                       'write_attr(os.path.join(self.path, "polarity"), "inversed" if '
                       'polarity == "normal" else "normal")',
                       [hil.test_balances_from_10_degrees]),
    "nominal instead of measured dt": (
        "twrbalance.py", "x, dt, pitch, rate, u, d, raw = _loop_io(dev, table, est, vbat, "
                         "vmax, t)",
        "x, dt, pitch, rate, u, d, raw = _loop_io(dev, table, est, vbat, vmax, "
        "t0 + k * period)",
        [hil.test_a_mean_period_off_the_design_is_logged_then_stopped]),
    "battery in mV instead of uV": ("ev3io.py", "return self._v.read() * 1e-6",
                                    "return self._v.read() * 1e-3",
                                    [hil.test_balances_from_10_degrees]),
    "tacho speed in deg/s used as rad/s": (
        "controller.py", "x[1] = math.radians(speed_deg_s) + rate", "x[1] = speed_deg_s + rate",
        [hil.test_balances_from_10_degrees]),
    "no motor stop in finally": (
        "twrbalance.py", "problems = dev.stop() if dev is not None else []\n        if wd",
        "problems = []\n        if wd", [hil.test_a_push_past_the_fall_limit_stops_the_motors]),
}


@pytest.mark.parametrize("name", list(MUTANTS))
def test_each_defect_fails_a_hil_test(tmp_path, name, monkeypatch):
    file, old, new, checks = MUTANTS[name]
    robot = tmp_path / "robot"
    shutil.copytree(ROBOT_DIR, robot, ignore=shutil.ignore_patterns("__pycache__"))
    text = (robot / file).read_text()
    assert text.count(old) == 1, f"{name}: the mutation no longer matches {file}"
    (robot / file).write_text(text.replace(old, new))
    monkeypatch.setattr(hil, "MUTANT", robot)
    failed = []
    for check in checks:
        try:
            check(tmp_path / f"c{checks.index(check)}")  # short: unix socket paths
        except AssertionError as exc:
            failed.append(f"{check.__name__}: {str(exc).splitlines()[0][:120]}")
    assert failed, f"{name}: every HIL test still passes"
    print(f"{name}: fails {failed}")
