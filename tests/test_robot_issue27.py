"""The brick as ev3dev's drivers make it (issue 27), on the fake brick, each with a broken copy.

The start check times the whole loop with the motors in run-direct at duty 0; the
wheels are zeroed when the motors start; a frozen host stops the robot within the link
timeout; the LEDs and tones say what the program is doing. Each behaviour has a
deliberately broken copy of the robot program (patched in a temp folder, as
tests/test_robot_mutants.py does) that its test catches.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import test_robot_hil as hil
from ev3_fakebrick import ROBOT_DIR, FakeBrick, LockstepSim, lqr_table, robot_cmd


def broken(tmp_path: Path, file: str, old: str, new: str) -> Path:
    """A copy of the robot program with ``old`` (found exactly once) replaced by ``new``."""
    robot = tmp_path / "broken"
    shutil.copytree(ROBOT_DIR, robot, ignore=shutil.ignore_patterns("__pycache__"))
    text = (robot / file).read_text()
    assert text.count(old) == 1, f"the broken copy no longer matches {file}: {old!r}"
    (robot / file).write_text(text.replace(old, new))
    return robot


# ------------------------------------------------------------------ 2. the start check

def refused_at_13_ms(tmp_path, robot=None):
    """A 13 ms table: the whole loop (5 reads, 2 running duty writes, the arithmetic:
    9.09 ms) x 1.5 needs 14 ms; timed with the motors stopped (cheaper writes) it would
    seem to fit (12 ms)."""
    return hil.run(tmp_path, {"pitch_deg": 0.0}, table=lqr_table(period=0.013), robot=robot,
                   duration_s=1)


def test_the_start_check_times_the_loop_as_it_runs(tmp_path):
    r = refused_at_13_ms(tmp_path / "ok")
    assert r.rc == 8, r.stderr
    assert "holds a period of 14 ms, not the table's 13 ms" in r.stderr
    assert "motors in run-direct at duty 0" in r.stderr
    assert not r.running.any() and hil.stopped(r.brick)  # refused before balancing
    assert (r.v == 0).all()  # the waiting loop wrote duty 0, never anything else


def test_a_start_check_with_the_motors_stopped_is_caught(tmp_path):
    robot = broken(tmp_path, "twrbalance.py", '''    for m in dev.motors:  # duty 0 first: run-direct acts on duty_cycle_sp at once
        m.run_direct()
    cue.state("waiting")''', '''    cue.state("waiting")''')
    r = refused_at_13_ms(tmp_path / "b", robot)
    assert r.rc != 8  # the broken copy starts a table its brick cannot hold


# ------------------------------------------------------------------ 4. wheels zeroed

def rolled(tmp_path, robot=None):
    """Held at 20 deg after the calibration, brought upright from 1 s to 1.5 s: meanwhile
    (0.5 to 1.5 s) the wheels are rolled 90 deg, before the motors start."""
    pose = lambda t: 20.0 if t < 1.0 else max(2.0, 20.0 - 36.0 * (t - 1.0))
    roll = lambda t: min(90.0, max(0.0, 90.0 * (t - 0.5)))
    return hil.run(tmp_path, {"pitch_deg": 20.0, "hold": pose, "roll": roll}, robot=robot,
                   initial_pitch_deg=20, start_within_deg=5, duration_s=2)


def test_the_wheels_are_zeroed_when_the_motors_start(tmp_path):
    r = rolled(tmp_path)
    assert r.rc == 0, r.stderr
    rows, _ = hil.log_rows(r.logs[0])
    assert abs(rows["wheel_deg"][0] - rows["pitch_deg"][0]) < 1e-6  # wheel relative: 0
    assert rows["x5"][0] == 0.0
    assert abs(rows["duty"][-20:]).max() < 20  # no steady push back to the roll's start


def test_wheels_zeroed_at_the_first_waiting_tick_are_caught(tmp_path):
    robot = broken(tmp_path, "controller.py", '''go on."""
        self._zero = True''', '''go on."""
        pass''')
    r = rolled(tmp_path / "b", robot)
    rows, _ = hil.log_rows(r.logs[0])
    assert abs(rows["wheel_deg"][0] - rows["pitch_deg"][0]) > 80  # the test above fails


# ------------------------------------------------------------------ 5. a frozen host

SENDER = ("import os, time\n"
          "while True:\n"
          "    os.write(1, b'\\n')\n"
          "    time.sleep(0.2)\n")


def frozen_host(tmp_path, robot=None, link=1.0):
    """The program watched by a host that sends a line every 0.2 s and is frozen (SIGSTOP)
    once the robot balances: its pipe stays open. Returns (rc, stderr, seconds from the
    freeze to the motors' stop or None)."""
    # no duration: a lock-step run on a quiet machine outpaces the wall clock, and a
    # broken copy must still be balancing 8 s (wall) after the freeze, not ended by its time
    prog = hil.install(tmp_path / "prog", robot=robot, initial_pitch_deg=2, duration_s=None)
    brick = FakeBrick(tmp_path / "sys")
    sim = LockstepSim(brick, pitch_deg=2.0, tacho="ideal")
    srv, sock = sim.listen()
    sender = subprocess.Popen([sys.executable, "-c", SENDER], stdout=subprocess.PIPE)
    env = dict(brick.env(dict(os.environ)), TWRCTL_LOCKSTEP=sock)
    proc = subprocess.Popen(robot_cmd(prog, "--link-timeout", f"{link:g}"), env=env,
                            stdin=sender.stdout, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    sender.stdout.close()
    th = threading.Thread(target=sim.serve_one,
                          args=(srv, lambda: proc.poll() is None, 60, proc))
    th.start()
    t_freeze = took = None
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if t_freeze is None and sim.t_start is not None and sim.t - sim.t_start > 1.0:
                sender.send_signal(signal.SIGSTOP)  # frozen: the pipe stays open
                t_freeze = time.monotonic()
            if t_freeze is not None and took is None and not brick.running():
                took = time.monotonic() - t_freeze
            if t_freeze is not None and time.monotonic() - t_freeze > 8:
                break
            time.sleep(0.005)
    finally:
        if proc.poll() is None:
            proc.kill()
        err = proc.communicate(timeout=30)[1]
        sender.send_signal(signal.SIGCONT)
        sender.kill()
        sender.wait()
        th.join(30)
        srv.close()
        sim.result(proc.returncode, err)
    return proc.returncode, err, took


def test_a_frozen_host_stops_the_robot_within_the_link_timeout(tmp_path):
    rc, err, took = frozen_host(tmp_path)
    assert rc == 9, err
    assert "lost the host: no word from it for" in err and "limit 1 s" in err
    assert took is not None and took < 1.0 + 0.5, took
    print(f"frozen host: motors stopped {took:.2f} s after the freeze (limit 1 s)")


def test_a_link_watch_left_off_is_caught(tmp_path):
    robot = broken(tmp_path, "twrbalance.py", '''        wd = state["wd"] = Watchdog(link_timeout)''',
                   '''        wd = state["wd"] = Watchdog(None)''')
    rc, err, took = frozen_host(tmp_path / "b", robot)
    assert rc != 9 and took is None  # still balancing 8 s after the freeze


def test_detached_and_a_link_timeout_exclude_each_other(tmp_path):
    prog = hil.install(tmp_path / "prog")
    r = subprocess.run(robot_cmd(prog, "--detached", "--link-timeout", "1"),
                       capture_output=True, text=True, timeout=60,
                       env=dict(os.environ, TWRCTL_SYSFS_ROOT=str(tmp_path / "none")))
    assert r.returncode == 2 and "exclude each other" in r.stderr


# ------------------------------------------------------------------ 7. what the person sees

def test_the_leds_and_tones_say_what_the_program_does(tmp_path):
    r = hil.run(tmp_path, {"pitch_deg": 0.0, "push": (1.0, 250.0)}, fall_limit_deg=35,
                duration_s=5)
    assert r.rc == 5, r.stderr
    tones = [(colour, args[1]) for colour, args in r.brick.beeps()]
    # calibrating first; waiting (660) and the countdown (880) follow within one loop, and
    # `beep` runs in the background, so the fake may record those two in either order, and
    # the LED colour it reads beside a tone may be the one just before or after it
    assert tones[0] == ("red", "440"), tones
    assert sorted(f for _, f in tones[1:3]) == ["660", "880"], tones
    assert ("green", "1320") in tones  # balancing: the hand let go on green
    colour, args = r.brick.beeps()[-1]
    assert colour == "red" and args[:4] == ["-f", "220", "-l", "150"]
    assert args[args.index("-r") + 1] == "5"  # five tones: exit code 5, it fell
    assert r.brick.colour() == "red blinking"
    ok = hil.run(tmp_path / "ok", {"pitch_deg": 0.0}, duration_s=1)
    assert ok.rc == 0 and ok.brick.colour() == "off"
    assert ok.brick.beeps()[-1] == ("off", ["-f", "660", "-l", "100"])


def test_a_balancing_state_shown_amber_is_caught(tmp_path):
    """The person lets go when the LEDs turn green: a copy that shows balancing in amber
    is never let go (and the test above fails on its tones)."""
    robot = broken(tmp_path, "ev3io.py", '''"balancing": ("green", False, 1320, 200)''',
                   '''"balancing": ("amber", False, 1320, 200)''')
    r = hil.run(tmp_path / "b", {"pitch_deg": 0.0}, robot=robot, duration_s=1)
    tones = [(colour, args[1]) for colour, args in r.brick.beeps()]
    assert ("green", "1320") not in tones and not r.running.any()
