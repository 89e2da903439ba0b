"""A simulated EV3 brick for the deploy tests: a fake ev3dev sysfs tree driven by the plant.

``FakeBrick`` lays out ``tacho-motor/``, ``lego-sensor/`` and ``power_supply/``
as ev3dev does (indices scrambled, distractor devices present, so that the
program must match by address and driver). ``LockstepSim`` owns the clock of
a ``twrbalance`` run in lock-step mode: on every sleep request it advances
twrctl's TWR model (``twrctl.sim.kernel.step_plant``, RK4, 1e-4 s sub-steps)
with the voltages the program's duty cycles command, writes the gyro rate
(integer deg/s), encoder counts and battery microvolts, and answers with the
new time. ``table_json`` makes a twrctl-lut JSON table for the tests.
"""
from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twrctl.models import twr
from twrctl.models.params import MOTORS, TWRParams
from twrctl.sim import codes as K_
from twrctl.sim.kernel import step_plant

ROBOT_DIR = Path(__file__).resolve().parents[1] / "twrctl" / "deploy" / "robot"
EV3 = twr.constants(TWRParams(), MOTORS["ev3-large"])


# ------------------------------------------------------------------ tables

def lqr_table(x3=(-20, 20, 1), x4=(-130, 130, 5), period=0.004, vmax=8.3, lookup="nearest",
              system="twr", c=EV3, Q=(20, 1, 1, 1, 5), R=(10, 10)):
    """The thesis LQR gain replicated over a grid, as a twrctl-lut JSON dict."""
    from twrctl.control.care import lqr
    from twrctl.io.lut import LookupTable, grid_axis, to_json

    A, B = twr.linearised(c)
    K, _ = lqr(A, B, np.diag(Q), np.diag(R))
    a3, a4 = grid_axis(*x3), grid_axis(*x4)
    gains = np.broadcast_to(K[0, :4], (len(a3), len(a4), 4)).copy()
    meta = {"system": system, "controller": "lqr", "model": "A", "period_s": period,
            "vmax": vmax, "lookup": lookup, "scenario": "test LQR"}
    return json.loads(to_json(LookupTable(a3, a4, gains, ["K1", "K2", "K3", "K4"],
                                          float(K[0, 4]), meta)))


# ------------------------------------------------------------------ sysfs

def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text + "\n")


@dataclass
class FakeBrick:
    """ev3dev's /sys/class under ``root``; ``gyro=False`` leaves the gyro out."""

    root: Path
    gyro: bool = True
    gyro_port: str = "in2"
    battery_v: float = 8.0
    motors: dict = field(default_factory=dict)

    def __post_init__(self):
        r = Path(self.root)
        # indices deliberately out of port order, plus devices that must be ignored
        for idx, port, drv in ((4, "outA", "lego-ev3-l-motor"), (1, "outB", "lego-ev3-m-motor"),
                               (7, "outD", "lego-ev3-l-motor")):
            d = r / "tacho-motor" / f"motor{idx}"
            for name, val in (("address", f"ev3-ports:{port}"), ("driver_name", drv),
                              ("command", ""), ("commands", "run-forever run-to-abs-pos "
                               "run-to-rel-pos run-timed run-direct stop reset"),
                              ("duty_cycle_sp", "0"), ("position", "0"),
                              ("count_per_rot", "360"), ("polarity", "normal"),
                              ("stop_action", "coast"), ("speed", "0"),
                              ("state", "")):
                _write(d / name, val)
            self.motors[port] = d
        sensors = [(3, "in1", "lego-ev3-touch", "TOUCH"), (0, "in3", "lego-ev3-color",
                                                          "COL-REFLECT")]
        if self.gyro:
            sensors.append((5, self.gyro_port, "lego-ev3-gyro", "GYRO-ANG"))
        for idx, port, drv, mode in sensors:
            d = r / "lego-sensor" / f"sensor{idx}"
            modes = ("GYRO-ANG GYRO-RATE GYRO-FAS GYRO-G&A GYRO-CAL TILT-RATE TILT-ANG"
                     if drv == "lego-ev3-gyro" else mode)
            for name, val in (("address", f"ev3-ports:{port}"), ("driver_name", drv),
                              ("mode", mode), ("modes", modes), ("value0", "0"),
                              ("decimals", "0"), ("num_values", "1"), ("units", "d/s")):
                _write(d / name, val)
        _write(r / "power_supply" / "usb0" / "type", "USB")
        bat = r / "power_supply" / "lego-ev3-battery"
        _write(bat / "type", "Battery")
        _write(bat / "voltage_now", str(int(self.battery_v * 1e6)))
        self.gyro_dir = next((d for d in (r / "lego-sensor").iterdir()
                              if (d / "driver_name").read_text().strip() == "lego-ev3-gyro"),
                             None)
        self._fds = {}

    def _fd(self, path: Path) -> int:
        # kept open: on ext4 every truncating open costs milliseconds
        fd = self._fds.get(path)
        if fd is None:
            fd = self._fds[path] = os.open(path, os.O_RDWR)
        return fd

    def read(self, path: Path) -> str:
        return os.pread(self._fd(path), 64, 0).decode().strip()

    def poke(self, path: Path, text: str) -> None:
        """Rewrite a sensor file in place, fixed width (int() ignores the padding)."""
        os.pwrite(self._fd(path), text.rjust(11).encode() + b"\n", 0)

    def close(self):
        for fd in self._fds.values():
            os.close(fd)
        self._fds = {}

    def attr(self, port: str, name: str) -> str:
        return self.read(self.motors[port] / name)

    def running(self) -> bool:
        return all(self.attr(p, "command") == "run-direct" for p in ("outA", "outD"))

    def voltages(self) -> np.ndarray:
        """[v_left, v_right]: the duty cycles of outD, outA while in run-direct."""
        out = np.zeros(2)
        for k, port in enumerate(("outD", "outA")):
            if self.attr(port, "command") == "run-direct":
                txt = self.attr(port, "duty_cycle_sp")
                duty = max(-100, min(100, int(txt or 0)))
                out[k] = duty / 100.0 * self.battery_v
        return out

    def set_sensors(self, rate_reading: int, counts: int, speed: int) -> None:
        if self.gyro_dir is not None:
            self.poke(self.gyro_dir / "value0", str(rate_reading))
        for port in ("outA", "outD"):
            self.poke(self.motors[port] / "position", str(counts))
            self.poke(self.motors[port] / "speed", str(speed))


# ------------------------------------------------------------------ lock-step simulation

@dataclass
class Run:
    rc: int
    stderr: str
    t: np.ndarray  # virtual times of the controller's wake-ups [s]
    x: np.ndarray  # true plant state at those times (SI)
    v: np.ndarray  # voltages applied after each wake-up [V]
    running: np.ndarray  # motors in run-direct


class LockstepSim:
    """Serve one twrbalance run: its clock, its sensors, its plant.

    ``pitch_deg``: the pose the robot is held in until the motors start;
    ``bias``: the gyro's still reading [deg/s]; ``noise``: std of the gyro
    noise [deg/s]; ``shake``: amplitude [deg/s] of a hand shaking the robot
    while it is held; ``push``: (time after start [s], pitch-rate kick
    [deg/s]); ``late``: f(t) -> extra wake-up delay [s]; ``corrupt_at``: time
    after start at which the encoder file gets garbage.
    """

    def __init__(self, brick: FakeBrick, pitch_deg=10.0, bias=1.0, noise=0.3, shake=0.0,
                 push=None, late=None, corrupt_at=None, delay=5e-4, seed=1, c=EV3,
                 signal_at=None):
        self.brick = brick
        self.c = c
        self.x = np.array([math.radians(pitch_deg), 0, math.radians(pitch_deg), 0, 0.0])
        self.bias, self.noise, self.shake = bias, noise, shake
        self.push, self.late, self.corrupt_at, self.delay = push, late, corrupt_at, delay
        self.signal_at = signal_at
        self.rng = np.random.default_rng(seed)
        self.t = 0.0
        self.t_start = None  # when the motors went to run-direct
        self.work = np.zeros((5, 5))
        self.xn = np.zeros(5)
        self.u_prev = np.zeros(2)
        self.rec_t, self.rec_x, self.rec_v, self.rec_run = [], [], [], []
        self._sensors()

    # -- plant
    def _integrate(self, span, u):
        if span <= 0:
            return
        n = max(1, math.ceil(span / 1e-4 - 1e-9))
        h = span / n
        for _ in range(n):
            step_plant(K_.PLANT_TWR, self.x, u, self.c, h, K_.INTEG_RK4, False, True,
                       self.work, self.xn)
            self.x[:] = self.xn

    def _advance(self, t_new):
        running = self.brick.running()
        if running and self.t_start is None:
            self.t_start = self.t
        u = self.brick.voltages()
        self.rec_t.append(self.t)
        self.rec_x.append(self.x.copy())
        self.rec_v.append(u)
        self.rec_run.append(running)
        if running:  # released: the plant moves; the new duty acts after a short delay
            d = min(self.delay, t_new - self.t)
            self._integrate(d, self.u_prev)
            self._integrate(t_new - self.t - d, u)
            self.u_prev = u
        self.t = t_new
        if self.push and self.t_start is not None and self.t - self.t_start >= self.push[0]:
            self.x[3] += math.radians(self.push[1])
            self.push = None

    def _sensors(self):
        held = self.t_start is None
        rate = math.degrees(self.x[3]) + self.bias + self.noise * self.rng.standard_normal()
        if held and self.shake:
            rate += self.shake * math.sin(2 * math.pi * 3.0 * self.t)
        reading = int(round(max(-440.0, min(440.0, rate))))
        # the motors measure the wheel relative to the body (360 counts per turn)
        counts = int(round(math.degrees(self.x[0] - self.x[2])))
        speed = int(round(math.degrees(self.x[1] - self.x[3])))
        self.brick.set_sensors(reading, counts, speed)
        if (self.corrupt_at is not None and self.t_start is not None
                and self.t - self.t_start >= self.corrupt_at):
            self.brick.poke(self.brick.motors["outA"] / "position", "garbage")

    # -- protocol
    def serve(self, cmd, env, timeout=60.0, cwd=None) -> Run:
        """Start ``cmd`` (a twrbalance) in lock-step with this simulation; wait for it."""
        srv, sock_path = self.listen()
        env = dict(env, TWRCTL_SYSFS_ROOT=str(self.brick.root), TWRCTL_LOCKSTEP=sock_path)
        proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            self.serve_one(srv, lambda: proc.poll() is None, timeout, proc)
            _, err = proc.communicate(timeout=timeout)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            srv.close()
        return self.result(proc.returncode, err)

    def listen(self, sock_path: str | None = None):
        sock_path = sock_path or str(Path(self.brick.root) / "lockstep.sock")
        if os.path.exists(sock_path):
            os.unlink(sock_path)
        srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        srv.bind(sock_path)
        srv.listen(1)
        srv.settimeout(0.1)
        return srv, sock_path

    def serve_one(self, srv, alive=lambda: True, timeout=60.0, proc=None) -> bool:
        """Accept one program (while ``alive()``) and run it to its end; False if none came."""
        conn = None
        deadline = time.monotonic() + timeout
        while conn is None and alive() and time.monotonic() < deadline:
            try:
                conn, _ = srv.accept()
            except socket.timeout:
                pass
        if conn is None:
            return False
        with conn:
            conn.settimeout(timeout)
            self._loop(conn, proc)
        return True

    def _loop(self, conn, proc):
        rx = conn.makefile("rb")
        for line in _lines(rx):
            parts = line.split()
            if parts[0] == b"S":
                want = max(float(parts[1]), self.t)
                if self.late is not None and self.t_start is not None:
                    want += self.late(self.t - self.t_start)
                self._advance(want)
                self._sensors()
                if (self.signal_at is not None and self.t_start is not None
                        and self.t - self.t_start >= self.signal_at[0]):
                    proc.send_signal(self.signal_at[1])
                    self.signal_at = None
            try:
                conn.sendall(b"T %.9f\n" % self.t)
            except BrokenPipeError:  # the program stopped (signal, fall) meanwhile
                break
        rx.close()

    def result(self, rc, err) -> Run:
        """What happened (call once the program has ended)."""
        self.rec_t.append(self.t)
        self.rec_x.append(self.x.copy())
        self.rec_v.append(self.brick.voltages())
        self.rec_run.append(self.brick.running())
        self.brick.close()
        return Run(rc, err, np.array(self.rec_t), np.array(self.rec_x), np.array(self.rec_v),
                   np.array(self.rec_run))


def _lines(rx):
    try:
        yield from rx
    except ConnectionResetError:  # the program died mid-request
        return


def robot_cmd(folder: Path, *args: str) -> list[str]:
    return [sys.executable, str(Path(folder) / "twrbalance.py"), *args]
