"""A simulated EV3 brick for the deploy tests: a fake ev3dev sysfs tree driven by the plant.

``FakeBrick`` lays out ``tacho-motor/``, ``lego-sensor/``, ``power_supply/`` and
``leds/`` as ev3dev does (indices scrambled, distractor devices present, so that
the program must match by address and driver). ``LockstepSim`` owns the clock of
a ``twrbalance`` run in lock-step mode: on every sleep request it advances
twrctl's TWR model (``twrctl.sim.kernel.step_plant``, RK4, 1e-4 s sub-steps)
with the voltages the program's duty cycles command, writes the gyro rate,
encoder counts, tacho speed and battery microvolts, and answers with the new
time. It fails where a brick would:

* time costs what the timing profile says (``twrctl/data/timing``): the
  program's sysfs reads and writes are counted as they happen (inotify on
  the attribute files), each costs the profile's read or write time, each
  loop its arithmetic, and every wake-up is late by the profile's jitter and
  its rare spikes; the duty a loop writes acts when the loop's work is done;
* polarity as ev3dev applies it: ``inversed`` flips the duty and the tacho
  (position and speed) together; a motor can be mounted mirrored (a wiring
  or building mistake the program must be told about);
* the gyro: integer deg/s, clamped to +-440 deg/s, an offset (``bias``),
  noise, an offset step after calibration (``drift``), mounted reversed;
* the battery in microvolts; the person's hand (``hold``: the pitch while
  the robot is held) and lifted wheels (``lifted``: they spin free);
* the tacho as ev3dev's driver makes it (``Tacho``): every encoder edge
  timestamped at 24 MHz, ``position`` and ``speed`` copied to sysfs by a
  500 Hz timer (so up to 2 ms old), ``speed`` the counts over the last 4, 8,
  ... 64 edges, the first that span 20 ms, over their time; an idle entry
  every 50 ms without an edge (the speed decays after a stop); never the
  true rate;
* the person lets go of the robot when its LEDs turn green with the motors
  in run-direct (the balancing cue); ``beep`` is a program on the session's
  PATH that records each tone (``FakeBrick.beeps()``);
* a duty write costs the profile's write while its motor runs and
  ``stopped_write_s`` while it is stopped (the driver skips the output
  update: tacho_motor_class.c).
"""
from __future__ import annotations

import ctypes
import json
import math
import os
import socket
import struct
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from twrctl.models import twr
from twrctl.models.params import MOTORS, TWRParams
from twrctl.sim import codes as K_
from twrctl.sim.kernel import step_plant

ROBOT_DIR = Path(__file__).resolve().parents[1] / "twrctl" / "deploy" / "robot"
EV3 = twr.constants(TWRParams(), MOTORS["ev3-large"])
PERIOD = 0.015  # s: the default period (the default timing profile holds 14 ms with margin)


def ev3_constants(body_mass_scale: float = 1.0) -> np.ndarray:
    """The EV3 robot's model constants, the body mass (and so its inertia) scaled."""
    body = TWRParams()
    return twr.constants(replace(body, M=body.M * body_mass_scale), MOTORS["ev3-large"])


# ------------------------------------------------------------------ tables

def lqr_table(x3=(-20, 20, 1), x4=(-130, 130, 5), period=PERIOD, vmax=8.3, lookup="nearest",
              system="twr", c=EV3, Q=(20, 1, 1, 1, 5), R=(10, 10), design="dlqr"):
    """The LQR gain replicated over a grid, as a twrctl-lut JSON dict: ``dlqr`` on the
    zero-order-hold model at ``period`` (what a brick's period needs), or the thesis's
    continuous ``lqr``."""
    from scipy.linalg import solve_discrete_are
    from scipy.signal import cont2discrete

    from twrctl.control.care import lqr
    from twrctl.tables.formats import to_json
    from twrctl.tables.table import LookupTable, grid_axis

    A, B = twr.linearised(c)
    Qm, Rm = np.diag(Q).astype(float), np.diag(R).astype(float)
    if design == "dlqr":
        Ad, Bd, *_ = cont2discrete((A, B, np.eye(5), np.zeros((5, 2))), period, "zoh")
        P = solve_discrete_are(Ad, Bd, Qm, Rm)
        K = np.linalg.solve(Rm + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    else:
        K, _ = lqr(A, B, Qm, Rm)
    a3, a4 = grid_axis(*x3), grid_axis(*x4)
    gains = np.broadcast_to(K[0, :4], (len(a3), len(a4), 4)).copy()
    meta = {"system": system, "controller": "lqr", "model": "A", "period_s": period,
            "vmax": vmax, "lookup": lookup, "scenario": f"test {design}"}
    return json.loads(to_json(LookupTable(a3, a4, gains, ["K1", "K2", "K3", "K4"],
                                          float(K[0, 4]), meta)))


# ------------------------------------------------------------------ the tacho driver

PRU_HZ = 24e6  # the PRU's edge timestamps (ev3-pru0/main.c)
COPY_S = 0.002  # the 500 Hz timer that copies position and speed to sysfs
SPAN_S = 0.020  # speed: walk back until the edges span this long ...
WALK = (4, 8, 16, 32, 64)  # ... over this many edges
IDLE_S = 0.050  # no edge for this long: the firmware adds an entry


class Tacho:
    """One motor's encoder as ev3dev's driver reports it (written from ev3_pru.c,
    legoev3_motor.c and ev3-pru0/main.c as ev3dev-notes.md describes them, independently
    of twrctl.sim.tacho, which the tests compare it with).

    ``move(t, a)``: the wheel (relative to the body) is at ``a`` counts (a float) at time
    ``t``, linearly from the last call; ``read(t)``: (position, speed) as sysfs returns
    them at ``t``: the values of the last 500 Hz copy."""

    def __init__(self, t: float = 0.0, a: float = 0.0):
        self.t, self.a = t, a
        c = math.floor(a + 0.5)
        # (time, count): edges and idle entries; at rest long before t
        self.entries = [(t - (64 - k) * IDLE_S, c) for k in range(65)]

    def _add(self, t, c):
        while self.entries[-1][0] + IDLE_S <= t:  # idle: an entry every 50 ms
            self.entries.append((self.entries[-1][0] + IDLE_S, self.entries[-1][1]))
        self.entries.append((t, c))

    def move(self, t: float, a: float) -> None:
        t0, a0 = self.t, self.a
        c0, c1 = math.floor(a0 + 0.5), math.floor(a + 0.5)
        step = 1 if c1 > c0 else -1
        for c in range(c0 + step, c1 + step, step) if c1 != c0 else ():
            edge = c - 0.5 if step > 0 else c + 0.5  # where the count changes to c
            te = t0 + (edge - a0) / (a - a0) * (t - t0)
            self._add(math.floor(te * PRU_HZ + 0.5) / PRU_HZ, c)
        while self.entries[-1][0] + IDLE_S <= t:
            self.entries.append((self.entries[-1][0] + IDLE_S, self.entries[-1][1]))
        del self.entries[:-200]
        self.t, self.a = t, a

    def read(self, t: float) -> tuple[int, int]:
        ts = math.floor(t / COPY_S + 1e-9) * COPY_S  # the last copy
        past = [e for e in self.entries if e[0] <= ts] or self.entries[:1]
        th, ch = past[-1]
        for n in WALK:
            tt, ct = past[max(0, len(past) - 1 - n)]
            if th - tt >= SPAN_S or len(past) - 1 <= n:
                break
        speed = int((ch - ct) / (th - tt)) if th > tt else 0
        return ch, speed


class IdealTacho(Tacho):
    """NOT what a brick does: ``position`` the count now and ``speed`` the true rate (the
    last move's), rounded. Only for tests of the program's other logic (signals, the
    watchdog, drift, overruns), which need a robot that balances: with the driver's speed
    the scenarios' gains do not keep it up at 15 ms (studies/wheel-rate.yaml)."""

    def move(self, t: float, a: float) -> None:
        if t > self.t:
            self.rate = (a - self.a) / (t - self.t)
        self.t, self.a = t, a

    def read(self, t: float) -> tuple[int, int]:
        return math.floor(self.a + 0.5), int(round(getattr(self, "rate", 0.0)))


TACHOS = {"driver": Tacho, "ideal": IdealTacho}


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
    mirrored: tuple = ()  # ports whose motor is mounted the other way round
    gyro_reversed: bool = False  # the gyro mounted upside down: it reads -rate
    tacho_faulty: tuple = ()  # ports whose tacho counts against the drive (a fault)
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
        for k, colour in enumerate(("green", "red", "green", "red")):
            d = r / "leds" / f"led{k // 2}:{colour}:brick-status"
            _write(d / "brightness", "0")
            _write(d / "max_brightness", "255")
            _write(d / "trigger", "none")
            _write(d / "delay_on", "500")
            _write(d / "delay_off", "500")
        self.bin = r / "bin"  # ev3dev's beep, on the program's PATH: records each tone
        _write(self.bin / "beep", "#!/bin/sh\n" 'g=$(cat "%s"/leds/led0:green:*/brightness)\n'
               'r=$(cat "%s"/leds/led0:red:*/brightness)\n'
               'echo "${g:-0} ${r:-0} $*" >> "%s"' % (r, r, r / "beeps.log"))
        (self.bin / "beep").chmod(0o755)
        _write(r / "power_supply" / "usb0" / "type", "USB")
        bat = r / "power_supply" / "lego-ev3-battery"
        _write(bat / "type", "Battery")
        _write(bat / "voltage_now", str(int(self.battery_v * 1e6)))
        self.gyro_dir = next((d for d in (r / "lego-sensor").iterdir()
                              if (d / "driver_name").read_text().strip() == "lego-ev3-gyro"),
                             None)
        self._fds = {}
        self.poked = {}  # the sensor files' last text, by path under root (a run's tape)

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
        self.poked[os.path.relpath(path, self.root)] = text

    def close(self):
        for fd in self._fds.values():
            os.close(fd)
        self._fds = {}

    def attr(self, port: str, name: str) -> str:
        return self.read(self.motors[port] / name)

    def running(self, port: str | None = None) -> bool:
        return all(self.attr(p, "command") == "run-direct" for p in
                   ((port,) if port else ("outA", "outD")))

    def sign(self, port: str) -> int:
        """+1 if a positive duty drives this wheel forward (and its tacho counts forward):
        ``inversed`` polarity flips both, as ev3dev does; so does a mirrored mounting."""
        s = -1 if port in self.mirrored else 1
        return -s if self.attr(port, "polarity") == "inversed" else s

    def led(self, colour: str) -> bool:
        return all(int(self.read(p / "brightness") or 0) > 0 for p in
                   (Path(self.root) / "leds").glob(f"*:{colour}:*"))

    def blinking(self, colour: str) -> bool:
        return all(self.read(p / "trigger") == "timer" for p in
                   (Path(self.root) / "leds").glob(f"*:{colour}:*"))

    def colour(self) -> str:
        """What the person sees: off, green, red, amber (both), with ' blinking'."""
        g, r = self.led("green"), self.led("red")
        c = {(0, 0): "off", (1, 0): "green", (0, 1): "red", (1, 1): "amber"}[(g, r)]
        return c + (" blinking" if c != "off" and self.blinking(
            "red" if r else "green") else "")

    def beeps(self) -> list[tuple[str, list[str]]]:
        """Each tone: (the LED colour when it sounded, beep's arguments)."""
        log = Path(self.root) / "beeps.log"
        out = []
        for ln in (log.read_text().splitlines() if log.exists() else []):
            g, r, *args = ln.split()
            out.append(({(0, 0): "off", (1, 0): "green", (0, 1): "red",
                         (1, 1): "amber"}[(int(g) > 0, int(r) > 0)], args))
        return out

    def env(self, env: dict) -> dict:
        """A program's environment on this brick: its sysfs, ``beep`` on the PATH."""
        return dict(env, TWRCTL_SYSFS_ROOT=str(self.root),
                    PATH=os.pathsep.join([str(self.bin), env.get("PATH", os.defpath)]))

    def voltages(self) -> np.ndarray:
        """[v_left, v_right] on the wheels (model frame): outD, outA while in run-direct."""
        out = np.zeros(2)
        for k, port in enumerate(("outD", "outA")):
            if self.attr(port, "command") == "run-direct":
                txt = self.attr(port, "duty_cycle_sp")
                duty = max(-100, min(100, int(txt or 0)))
                out[k] = self.sign(port) * duty / 100.0 * self.battery_v
        return out

    def counts(self, port: str, rel_deg: float) -> float:
        """The raw encoder of ``port`` [counts, a float] for a wheel angle relative to the
        body [deg] (360 counts a turn), as the mounting and a fault make it count."""
        return ((-1 if port in self.mirrored else 1)
                * (-1 if port in self.tacho_faulty else 1) * rel_deg)

    def set_sensors(self, rate_reading: int, tachos: dict, t: float) -> None:
        """Gyro reading; per motor port position and speed as the driver reports them."""
        if self.gyro_dir is not None:
            self.poke(self.gyro_dir / "value0", str(rate_reading))
        for port in ("outA", "outD"):
            pos, speed = tachos[port].read(t)
            pol = -1 if self.attr(port, "polarity") == "inversed" else 1  # flips both
            self.poke(self.motors[port] / "position", str(pol * pos))
            self.poke(self.motors[port] / "speed", str(pol * speed))


# ------------------------------------------------------------------ counting sysfs access

IN_ACCESS, IN_MODIFY, IN_NONBLOCK, IN_CLOEXEC = 0x1, 0x2, os.O_NONBLOCK, os.O_CLOEXEC
_libc = ctypes.CDLL(None, use_errno=True)


class OpCounter:
    """The program's reads and writes of attribute files, counted by inotify as they happen
    (the simulator's own pokes of sensor files and peeks at duty files are not watched).
    inotify merges an event identical to the one before it: two accesses of the same file
    with nothing between them (within one request) count once, as a truncate + write does."""

    def __init__(self, reads: list[Path], writes: dict[Path, str]):
        """``writes``: each written file's label (``"write"``, or ``"duty outA"``...)."""
        self.fd = _libc.inotify_init1(IN_NONBLOCK | IN_CLOEXEC)
        if self.fd < 0:
            raise OSError(ctypes.get_errno(), "inotify_init1")
        self.kind = {}
        for labels, mask in (({p: "read" for p in reads}, IN_ACCESS), (writes, IN_MODIFY)):
            for p, label in labels.items():
                wd = _libc.inotify_add_watch(self.fd, str(p).encode(), mask)
                if wd < 0:
                    raise OSError(ctypes.get_errno(), f"inotify_add_watch {p}")
                self.kind[wd] = label

    def drain(self) -> dict[str, int]:
        n: dict[str, int] = {}
        while True:
            try:
                data = os.read(self.fd, 65536)
            except BlockingIOError:
                return n
            off = 0
            while off < len(data):
                wd, _mask, _cookie, ln = struct.unpack_from("iIII", data, off)
                off += 16 + ln
                if wd in self.kind:
                    n[self.kind[wd]] = n.get(self.kind[wd], 0) + 1

    def close(self):
        os.close(self.fd)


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

    ``pitch_deg``: the pose the robot is held in until the motors start (or
    ``hold(t)`` [deg], t from the start of the simulation); ``lifted(t)``:
    the wheels are off the ground (they spin free, the body stays in the
    hand); ``bias``: the gyro's still reading [deg/s]; ``drift``: (time after
    the motors start [s], offset step [deg/s]); ``noise``: std of the gyro
    noise [deg/s]; ``shake``: amplitude [deg/s] of a hand shaking the robot
    while it is held; ``push``: (time after start [s], pitch-rate kick
    [deg/s]); ``late``: f(t) -> extra wake-up delay [s]; ``corrupt_at``: time
    after start at which the encoder file gets garbage; ``stall``: (time after
    start, real seconds) the simulator stops answering, as a stuck read
    blocks the program; ``profile``: the timing profile (a TimingProfile,
    ``"default"`` or None for free, instant I/O); ``stopped_write_s``: a duty
    write while its motor is stopped (default: half the profile's write, an
    assumption: no EV3 figure); ``roll(t)`` [deg]: the wheels rolled (relative
    to the body) while the robot is held, t from the start of the simulation;
    ``tacho``: ``driver`` (ev3dev's, the default) or ``ideal`` (IdealTacho).
    """

    def __init__(self, brick: FakeBrick, pitch_deg=10.0, bias=1.0, noise=0.3, shake=0.0,
                 push=None, late=None, corrupt_at=None, delay=5e-4, seed=1, c=EV3,
                 signal_at=None, profile="default", drift=None, hold=None, lifted=None,
                 stall=None, load=None, stopped_write_s=None, roll=None, tacho="driver"):
        from twrctl.io.schema.timing import load_profile

        self.brick = brick
        self.c = c
        self.x = np.array([math.radians(pitch_deg), 0, math.radians(pitch_deg), 0, 0.0])
        self.bias, self.noise, self.shake = bias, noise, shake
        self.push, self.late, self.corrupt_at, self.delay = push, late, corrupt_at, delay
        self.signal_at, self.drift, self.hold, self.lifted = signal_at, drift, hold, lifted
        self.stall, self.stall_stopped_after = stall, None
        self.load = load
        self.roll, self.rolled = roll, 0.0
        self.profile = load_profile() if profile == "default" else profile
        self.stopped_write_s = (stopped_write_s if stopped_write_s is not None or
                                self.profile is None else 0.5 * self.profile.sysfs_write_s)
        self.rng = np.random.default_rng(seed)
        self.t = 0.0
        self.t_busy = 0.0  # when the program's current loop has done its work
        self._computed = False
        self.t_start = None  # when the motors went to run-direct
        self.t_release = None  # the program's first clock reading with the motors on
        self.led_at_start = None
        self.work = np.zeros((5, 5))
        self.xn = np.zeros(5)
        self.u_prev = np.zeros(2)
        self.free = {"outA": [0.0, 0.0], "outD": [0.0, 0.0]}  # lifted wheels: angle, rate
        self.tachos = {p: TACHOS[tacho](0.0, self._counts(p)) for p in self.free}
        self.rec_t, self.rec_x, self.rec_v, self.rec_run = [], [], [], []
        self.ops = None
        if self.profile is not None:
            m = brick.motors
            reads = [m[p] / a for p in ("outA", "outD") for a in ("position", "speed")]
            reads.append(Path(brick.root) / "power_supply" / "lego-ev3-battery" / "voltage_now")
            if brick.gyro_dir is not None:
                reads.append(brick.gyro_dir / "value0")
            writes = {m[p] / "command": "write" for p in ("outA", "outD")}
            writes.update({m[p] / "duty_cycle_sp": "duty " + p for p in ("outA", "outD")})
            self.ops = OpCounter(reads, writes)
        self._sensors()
        # the run's tape: each request, the time answered, the sensor files after a sleep
        # and the duties the program had written (TapeSim plays it back)
        self.tape0 = dict(brick.poked)
        self.tape = []

    # -- time
    def _charge(self):
        """Add the cost of what the program did since the last request to its busy time."""
        if self.ops is None:
            return
        p = self.profile
        ops = self.ops.drain()
        cost = ops.get("read", 0) * p.sysfs_read_s + ops.get("write", 0) * p.sysfs_write_s
        for port in ("outA", "outD"):  # the driver updates the output only while running
            cost += ops.get("duty " + port, 0) * (
                p.sysfs_write_s if self.brick.running(port) else self.stopped_write_s)
        if not self._computed:  # the loop's arithmetic, once per wake-up
            cost += p.compute_s
            if self.load and self.t_start is not None and self.t - self.t_start >= self.load[0]:
                cost += self.load[1]
            self._computed = True
        self.t_busy += cost

    def _overshoot(self, span):
        """How late a sleep wakes up: |normal(0, jitter)| plus, now and then, a spike."""
        p = self.profile
        if p is None:
            return 0.0
        e = abs(self.rng.normal(0.0, p.jitter_sd_s)) if p.jitter_sd_s else 0.0
        if p.spike_rate_hz and self.rng.random() < p.spike_rate_hz * max(span, 0.0):
            e += self.rng.uniform(0.0, p.spike_s)
        return e

    # -- plant
    def _integrate(self, span, u):
        if span <= 0:
            return
        n = max(1, math.ceil(span / 1e-4 - 1e-9))
        h = span / n
        for k in range(n):
            step_plant(K_.PLANT_TWR, self.x, u, self.c, h, K_.INTEG_RK4, False, True,
                       self.work, self.xn)
            self.x[:] = self.xn
            self._feed(self.t + (k + 1) * h)

    def _spin_free(self, span):
        """Lifted wheels: each motor's wheel, relative to the body, as a first-order motor
        (no-load speed 1/Kb rad/s per volt, 50 ms time constant); the body is in the hand."""
        m = MOTORS["ev3-large"]
        for k, port in enumerate(("outD", "outA")):
            ang, rate = self.free[port]
            v = 0.0
            if self.brick.running(port):
                duty = max(-100, min(100, int(self.brick.attr(port, "duty_cycle_sp") or 0)))
                v = self.brick.sign(port) * duty / 100.0 * self.brick.battery_v
            target = v / m.Kb
            a = math.exp(-span / 0.05)
            new = target + (rate - target) * a
            self.free[port] = [ang + 0.5 * (rate + new) * span, new]

    def _counts(self, port):
        rel = math.degrees(self.x[0] - self.x[2]) + math.degrees(self.free[port][0])
        return self.brick.counts(port, rel + self.rolled)

    def _feed(self, t):
        """The wheels' encoders at time t (linear since the last feed)."""
        for port, tacho in self.tachos.items():
            tacho.move(t, self._counts(port))

    def released(self) -> bool:
        """The person lets go: the motors in run-direct and the LEDs green (the cue)."""
        return (self.brick.running() and self.brick.led("green")
                and not self.brick.led("red"))

    def _advance(self, t_new):
        running = self.released()
        if running and self.t_start is None:
            # the hand lets go when the program, its motors on, starts its first loop
            self.t = max(self.t, self.t_release or self.t)
            self.t_start = self.t
            self.led_at_start = "green" if self.brick.led("green") and not self.brick.led(
                "red") else "other"
        u = self.brick.voltages()
        self.rec_t.append(self.t)
        self.rec_x.append(self.x.copy())
        self.rec_v.append(u)
        self.rec_run.append(running)
        lifted = self.lifted is not None and self.lifted(self.t)
        if lifted:
            self._spin_free(t_new - self.t)
        if running and not lifted:  # released: the plant moves; the new duty acts late
            d = min(max(self.delay, self.t_busy - self.t), t_new - self.t)
            t_was = self.t
            self._integrate(d, self.u_prev)
            self.t = t_was + d
            self._integrate(t_new - t_was - d, u)
            self.t = t_was
        elif self.hold is not None:  # in the hand: the pose it is given
            p0 = self.x[2]
            self.x[2] = math.radians(self.hold(t_new))
            self.x[3] = (self.x[2] - p0) / (t_new - self.t) if t_new > self.t else 0.0
        if self.roll is not None and self.t_start is None:  # rolled while held
            self.rolled = float(self.roll(t_new))
        self._feed(t_new)
        self.u_prev = u
        self.t = t_new
        if self.push and self.t_start is not None and self.t - self.t_start >= self.push[0]:
            self.x[3] += math.radians(self.push[1])
            self.push = None

    def _sensors(self):
        held = self.t_start is None
        bias = self.bias
        if self.drift and self.t_start is not None and self.t - self.t_start >= self.drift[0]:
            bias += self.drift[1]
        true_rate = math.degrees(self.x[3]) * (-1 if self.brick.gyro_reversed else 1)
        rate = true_rate + bias + self.noise * self.rng.standard_normal()
        if held and self.shake:
            rate += self.shake * math.sin(2 * math.pi * 3.0 * self.t)
        reading = int(round(max(-440.0, min(440.0, rate))))  # GYRO-RATE: integer, +-440
        # the motors measure the wheel relative to the body, as the driver reports it
        self.brick.set_sensors(reading, self.tachos, self.t)
        if (self.corrupt_at is not None and self.t_start is not None
                and self.t - self.t_start >= self.corrupt_at):
            self.brick.poke(self.brick.motors["outA"] / "position", "garbage")
        if self.ops is not None:
            self.ops.drain()  # our own writes are not the program's

    # -- protocol
    def serve(self, cmd, env, timeout=60.0, cwd=None) -> Run:
        """Start ``cmd`` (a twrbalance) in lock-step with this simulation; wait for it."""
        srv, sock_path = self.listen()
        env = dict(self.brick.env(env), TWRCTL_LOCKSTEP=sock_path)
        proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            self.serve_one(srv, lambda: proc.poll() is None, timeout, proc)
            out, err = proc.communicate(timeout=timeout)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            srv.close()
        res = self.result(proc.returncode, err)
        res.stdout = out
        return res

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
            now = self.t
            self._charge()
            if parts[0] == b"S":
                want = max(float(parts[1]), self.t, self.t_busy)
                want += self._overshoot(want - self.t)
                if self.late is not None and self.t_start is not None:
                    want += self.late(self.t - self.t_start)
                self._advance(want)
                self._sensors()
                self.t_busy, self._computed = self.t, False
                now = self.t
                if (self.signal_at is not None and self.t_start is not None
                        and self.t - self.t_start >= self.signal_at[0]):
                    for sig in np.atleast_1d(self.signal_at[1]):
                        proc.send_signal(int(sig))
                    self.signal_at = None
                if (self.stall is not None and self.t_start is not None
                        and self.t - self.t_start >= self.stall[0]):
                    self._stall(self.stall[1])
            elif parts[0] == b"N":
                now = max(self.t_busy, self.t)
                if self.t_release is None and self.released():
                    self.t_release = now
            self.tape.append((parts[0], now, dict(self.brick.poked) if parts[0] == b"S"
                              else None, self._duties() if parts[0] == b"S" else None))
            try:
                conn.sendall(b"T %.9f\n" % now)
            except (BrokenPipeError, ConnectionResetError):  # the program stopped meanwhile
                break
        rx.close()

    def _duties(self) -> tuple:
        """(duty, command) of outD and outA as the program left them."""
        return tuple(self.brick.attr(p, a) for p in ("outD", "outA")
                     for a in ("duty_cycle_sp", "command"))

    def _stall(self, seconds):
        """Answer nothing for ``seconds`` (real time); note when the motors were stopped."""
        self.stall = None
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            if not self.brick.running("outA") and not self.brick.running("outD"):
                self.stall_stopped_after = time.monotonic() - t0
                return
            time.sleep(0.002)

    def result(self, rc, err) -> Run:
        """What happened (call once the program has ended)."""
        self.rec_t.append(self.t)
        self.rec_x.append(self.x.copy())
        self.rec_v.append(self.brick.voltages())
        self.rec_run.append(self.released())
        self.brick.close()
        if self.ops is not None:
            self.ops.close()
        return Run(rc, err, np.array(self.rec_t), np.array(self.rec_x), np.array(self.rec_v),
                   np.array(self.rec_run))


class TapeSim(LockstepSim):
    """Play a recorded run (a LockstepSim's ``tape0`` and ``tape``) back to a program: the
    same clock answers and the same sensor readings at each request, whatever duties the
    program writes (open loop). Two programs fed one tape see the same inputs; ``tape``
    then holds what this one did (its duties at every sleep), ``diverged`` the first
    request that differs from the recording's (kind or count), if any."""

    def __init__(self, brick: FakeBrick, tape0: dict, tape: list):
        self.recorded = list(tape)
        self.diverged = None
        super().__init__(brick, pitch_deg=0.0, bias=0.0, noise=0.0, profile=None)
        for path, text in tape0.items():  # the recording's, not this constructor's
            brick.poke(Path(brick.root) / path, text)

    def _loop(self, conn, proc):
        rx = conn.makefile("rb")
        k = 0
        for line in _lines(rx):
            kind = line.split()[0]
            if k >= len(self.recorded) or self.recorded[k][0] != kind:
                self.diverged = (k, line)
                break
            _, now, sensors, _ = self.recorded[k]
            k += 1
            self.tape.append((kind, now, None, self._duties() if kind == b"S" else None))
            for path, text in (sensors or {}).items():
                self.brick.poke(Path(self.brick.root) / path, text)
            try:
                conn.sendall(b"T %.9f\n" % now)
            except (BrokenPipeError, ConnectionResetError):
                break
        rx.close()


def _lines(rx):
    try:
        yield from rx
    except ConnectionResetError:  # the program died mid-request
        return


def robot_cmd(folder: Path, *args: str) -> list[str]:
    """The command that runs the program installed in ``folder``: the Python program with
    this interpreter, or the C runtime's ARM binary under ``qemu-arm -cpu arm926``."""
    folder = Path(folder)
    if (folder / "twrbalance.py").exists():
        return [sys.executable, str(folder / "twrbalance.py"), *args]
    from twrctl.deploy.cruntime import qemu_cmd

    return qemu_cmd(folder / "twrbalance", *args)


C_TOOLS = ("arm-linux-gnueabi-gcc", "arm-linux-gnueabi-objdump", "qemu-arm")


def need_c_runtime():
    """Skip a C-runtime test where the cross compiler or qemu-user is missing, except in CI
    (CI=true), where that is a failure: CI installs them (.ci/run)."""
    import pytest

    from twrctl.deploy import cruntime

    miss = cruntime.missing_tools(C_TOOLS)
    if miss:
        msg = (f"the C runtime's tools are missing: {', '.join(miss)} (apt-get install "
               f"{cruntime.PACKAGES})")
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(msg + "; CI must install them (.ci/run)")
        pytest.skip(msg)


def mutated_c(folder: Path, file: str, old: str, new: str) -> Path:
    """A folder holding the C runtime built from a copy of its source with ``old`` (which
    must occur once) replaced by ``new``: a broken copy for a HIL test to catch."""
    from twrctl.deploy import cruntime

    src = Path(folder) / "src"
    src.mkdir(parents=True)
    for name, data in cruntime.sources().items():
        (src / name).write_bytes(data)
    text = (src / file).read_text()
    assert text.count(old) == 1, f"the mutation no longer matches {file}"
    (src / file).write_text(text.replace(old, new))
    robot = Path(folder) / "robot"
    cruntime.compile_to(robot / cruntime.BINARY, src=src)
    return robot
