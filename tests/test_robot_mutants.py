"""The hardware-in-the-loop tests can fail: each defect a brick would punish, applied to a
copy of the robot program, makes at least one of them fail (mutation test), for each
runtime: the Python program, and the C runtime (the defect applied to its source, the copy
cross-compiled and run under qemu-arm as the HIL tests run it).

The copy is patched in a temp folder; the HIL tests run against it (test_robot_hil's
``MUTANT``), as their own processes on the fake brick. Each mutation must match the
source exactly once, so a change to the program cannot silently void it.
"""
from __future__ import annotations

import shutil

import pytest

import test_robot_hil as hil
from ev3_fakebrick import ROBOT_DIR, mutated_c, need_c_runtime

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

#: the same defects in the C runtime's source (twrctl/deploy/robot/c)
C_MUTANTS = {
    "reversed gyro sign": ("twrbalance.c", "double rate = (e->sign * (rate_raw - e->offset))",
                           "double rate = (-e->sign * (rate_raw - e->offset))",
                           [hil.test_balances_from_10_degrees]),
    "wrong polarity": ("twrbalance.c",
                       'join(f, m->path, "polarity");\n    write_attr(f, polarity);',
                       'join(f, m->path, "polarity");\n    write_attr(f, strcmp(polarity, '
                       '"normal") ? "normal" : "inversed");',
                       [hil.test_balances_from_10_degrees]),
    "nominal instead of measured dt": (
        "twrbalance.c", "loop_io(dev, tb, est, vbat, vmax, t, &io);",
        "loop_io(dev, tb, est, vbat, vmax, t0 + k * period, &io);",
        [hil.test_a_mean_period_off_the_design_is_logged_then_stopped]),
    "battery in mV instead of uV": ("twrbalance.c", "return read_int(b->v, b->v_path) * 1e-6;",
                                    "return read_int(b->v, b->v_path) * 1e-3;",
                                    [hil.test_balances_from_10_degrees]),
    "tacho speed in deg/s used as rad/s": (
        "twrbalance.c", "x[1] = speed_deg_s * DEG2RAD + rate;", "x[1] = speed_deg_s + rate;",
        [hil.test_balances_from_10_degrees]),
    "no motor stop in finally": (
        "twrbalance.c", "if (g_have_dev)\n        devices_stop(&g_dev, probs, sizeof probs);",
        "", [hil.test_a_push_past_the_fall_limit_stops_the_motors]),
}


@pytest.mark.parametrize("runtime", ["python", "c"], indirect=True)
@pytest.mark.parametrize("name", list(MUTANTS))
def test_each_defect_fails_a_hil_test(tmp_path, name, runtime, monkeypatch):
    if runtime == "python":
        file, old, new, checks = MUTANTS[name]
        robot = tmp_path / "robot"
        shutil.copytree(ROBOT_DIR, robot, ignore=shutil.ignore_patterns("__pycache__", "c"))
        text = (robot / file).read_text()
        assert text.count(old) == 1, f"{name}: the mutation no longer matches {file}"
        (robot / file).write_text(text.replace(old, new))
    else:
        file, old, new, checks = C_MUTANTS[name]
        robot = mutated_c(tmp_path / "m", file, old, new)
    monkeypatch.setattr(hil, "MUTANT", robot)
    monkeypatch.setattr(hil, "RUNTIME", runtime)
    failed = []
    for check in checks:
        try:
            check(tmp_path / f"c{checks.index(check)}")  # short: unix socket paths
        except AssertionError as exc:
            failed.append(f"{check.__name__}: {str(exc).splitlines()[0][:120]}")
    assert failed, f"{name}: every HIL test still passes"
    print(f"{name} ({runtime}): fails {failed}")


@pytest.fixture
def runtime(request):
    if request.param == "c":
        need_c_runtime()
    return request.param
