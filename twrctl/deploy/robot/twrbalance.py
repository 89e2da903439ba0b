#!/usr/bin/env python3
"""twrbalance: the table-driven balancing controller for an EV3 two-wheeled robot.

Pure standard library, Python 3.5 (ev3dev stretch). ``twrctl deploy ev3``
copies it to the brick with ``table.json`` and ``config.json``; start it
with ``brickrun -r -- ./twrbalance.py``. Sequence: load and verify the
table, find the motors (reset and stopped), gyro and battery in sysfs,
calibrate the gyro while the robot is held still (refuse if it moves), then
put the motors in run-direct at duty 0 and run the whole loop (duty 0) until
the robot is held upright and still for a countdown, timing the loop body as
it will run (refuse, naming the period it can hold, if the table's is
shorter); then zero the wheels and run ``u = -K(x) x`` at the table's period
with the measured dt, tracking the gyro's drift, logging every loop to a CSV
file. The LEDs and tones say each state (ev3io.Cue.STATES).

The motors stop on a fall (pitch beyond ``fall_limit_deg``, or the duty
saturated for ``saturation_fall_s``), on any error, on every catchable
terminating signal (a second signal cannot interrupt the stop), when the
loop has run late for ``overrun_limit_s`` or its mean period is more than
``period_stop`` off the table's, when a watchdog thread sees the loop
blocked (a stuck sysfs read) for ``watchdog_s``, and (``--link-timeout S``)
when the host has not been heard from for S seconds (``--detached``: no
host to watch). brickrun's stop (back) button sends SIGKILL, which no
program can catch: brickrun (1.0.0 and later) resets every tacho motor after
every program end.

Exit codes: 0 stopped on request or after the duration; 1 unexpected error;
2 bad table or config; 3 device missing; 4 calibration or start refused;
5 fell; 6 loop overrun or stalled; 7 another instance is running; 8 the
brick cannot hold the table's period; 9 the host's connection was lost.

Test mode only: with ``TWRCTL_LOCKSTEP=<unix socket>`` a simulator owns the
clock (every sleep and every reading of the clock is a request it answers
with the time); nothing else changes.
"""
import argparse
import gc
import json
import math
import os
import signal
import socket
import sys
import threading
import time

if __package__:
    from . import controller, ev3io, lut
else:  # run as a script on the brick
    import controller
    import ev3io
    import lut

PROGRAM_VERSION = 3  # 3: whole-body start timing, wheels zeroed at the start,
#                       --link-timeout / --detached, LED + tone states, log format 2
RUNTIME = "python"  # the C runtime (deploy --runtime c) writes "c" where this writes this
PROGRAM_NAMES = (b"twrbalance.py", b"twrbalance")  # this program, the C runtime's binary
HERE = os.path.dirname(os.path.realpath(__file__))
LOCKSTEP_ENV = "TWRCTL_LOCKSTEP"

DEFAULTS = {
    "left_motor": "outD",          # Gyro Boy: left motor on D, right on A
    "right_motor": "outA",
    "gyro_port": None,             # None: the only EV3 gyro
    "gyro_sign": 1,                # +1 or -1: maps the gyro axis onto the model's pitch
    "polarity": "normal",          # tacho-motor polarity: normal | inversed
    "left_polarity": None,         # per motor (a brick profile's); None: polarity
    "right_polarity": None,
    "stop_action": "coast",
    "fall_limit_deg": 40.0,        # 0 < limit <= MAX_FALL_LIMIT_DEG
    "saturation_fall_s": 1.0,      # duty at +-100 % this long = fallen (as Gyro Boy)
    "initial_pitch_deg": 0.0,      # the pitch the robot is held at while calibrating
    "calibration_s": 1.0,
    "calibration_dt_s": 0.005,
    "calibration_settle_s": 0.1,
    "calibration_spread_deg_s": 2.0,
    "calibration_attempts": 3,
    "max_gyro_offset_deg_s": 10.0,
    "gyro_drift_tau_s": 10.0,      # drift observer time constant; 0 = off
    "wheel_rate": "speed",         # x2 from the tacho speed (or "difference": encoders)
    "wheel_rate_window": 5,        # ticks, for "difference"
    "battery_refresh_s": 0.5,
    "min_battery_v": 5.5,
    "overrun_limit_s": 0.25,
    "watchdog_s": None,            # loop blocked this long: motors off; None: 0.8 x overrun
    "period_margin": 1.5,          # loop cost x margin must fit in the period
    "period_warn": 0.10,           # mean period this far off the table's: say so
    "period_stop": 0.25,           # ... this far off: stop
    "period_window_s": 1.0,        # the mean period is judged over this window
    "timing_loops": 50,            # loops timed before the motors start
    "start_within_deg": 5.0,       # the start: held this close to upright ...
    "start_still_deg_s": 15.0,     # ... this still ...
    "start_countdown_s": 3.0,      # ... for this countdown
    "start_wait_s": 60.0,          # give up waiting for that after this
    "live_every_s": 0.5,           # a status line on stdout this often (0 = never)
    "duration_s": None,            # None: until stopped
    "log_dir": "logs",             # relative to the program's folder
    "log_every": 1,
}

EXIT = {"stopped": 0, "duration": 0, "error": 1, "config": 2, "device": 3,
        "calibration": 4, "fell": 5, "overrun": 6, "busy": 7, "period": 8, "lost": 9}
EXIT_MEANING = {0: "ended normally", 1: "unexpected error", 2: "bad table or settings",
                3: "device missing or unusable", 4: "gyro calibration or start refused",
                5: "the robot fell", 6: "loop overrun or stalled",
                7: "another controller is running",
                8: "the brick cannot hold the table's period",
                9: "the host's connection was lost"}
MAX_FALL_LIMIT_DEG = 60.0  # beyond this the robot lies on the floor with the motors on
CATCH = tuple(getattr(signal, n) for n in (
    "SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT", "SIGUSR1", "SIGUSR2", "SIGPIPE", "SIGALRM",
    "SIGVTALRM", "SIGPROF", "SIGXCPU", "SIGXFSZ", "SIGPWR", "SIGTSTP", "SIGTTIN", "SIGTTOU")
    if hasattr(signal, n))


class Stop(Exception):
    """End of a run: ``reason`` is a key of EXIT, ``message`` says why."""

    def __init__(self, reason, message):
        Exception.__init__(self, message)
        self.reason = reason
        self.message = message


def say(msg):
    sys.stderr.write("twrbalance: %s\n" % msg)
    sys.stderr.flush()


# ------------------------------------------------------------------ config

def load_config(path, overrides):
    """DEFAULTS, then the JSON file at ``path`` (if it exists), then ``overrides``."""
    cfg = {}
    if path and os.path.exists(path):
        try:
            with open(path, "r", encoding="utf-8") as fh:
                cfg = json.loads(fh.read())
        except ValueError as exc:
            raise Stop("config", "%s: not valid JSON (%s)" % (path, exc))
        if not isinstance(cfg, dict):
            raise Stop("config", "%s: expected a JSON object" % path)
    cfg.update(dict((k, v) for k, v in overrides.items() if v is not None))
    return check_config(cfg, path)


def check_config(settings, path="config"):
    """The settings merged over DEFAULTS, or Stop("config") naming the bad one."""
    cfg = dict(DEFAULTS)
    cfg.update(settings)
    unknown = sorted(set(cfg) - set(DEFAULTS))
    if unknown:
        raise Stop("config", "%s: unknown setting(s) %s (known: %s)"
                   % (path, ", ".join(unknown), ", ".join(sorted(DEFAULTS))))
    for key, default in DEFAULTS.items():
        v = cfg[key]
        if isinstance(default, str) and not isinstance(v, str):
            raise Stop("config", "%s: %s must be a string, got %r" % (path, key, v))
        if _num(default) and not _num(v):
            raise Stop("config", "%s: %s must be a number, got %r" % (path, key, v))
    for key in ("fall_limit_deg", "calibration_s", "calibration_dt_s", "calibration_attempts",
                "calibration_spread_deg_s", "max_gyro_offset_deg_s", "battery_refresh_s",
                "overrun_limit_s", "log_every", "wheel_rate_window", "saturation_fall_s",
                "period_warn", "period_stop", "period_window_s", "timing_loops",
                "start_within_deg", "start_still_deg_s", "start_wait_s"):
        if not cfg[key] > 0:
            raise Stop("config", "%s: %s must be > 0, got %r" % (path, key, cfg[key]))
    for key in ("calibration_settle_s", "gyro_drift_tau_s", "min_battery_v",
                "start_countdown_s", "live_every_s"):
        if cfg[key] < 0:
            raise Stop("config", "%s: %s must be >= 0, got %r" % (path, key, cfg[key]))
    if not cfg["fall_limit_deg"] <= MAX_FALL_LIMIT_DEG:
        raise Stop("config", "%s: fall_limit_deg must be in (0, %g] deg, got %r: beyond it "
                   "the robot lies on the floor with its motors driving"
                   % (path, MAX_FALL_LIMIT_DEG, cfg["fall_limit_deg"]))
    if not cfg["period_margin"] >= 1:
        raise Stop("config", "%s: period_margin must be >= 1, got %r" % (path,
                                                                        cfg["period_margin"]))
    if not cfg["period_warn"] < cfg["period_stop"]:
        raise Stop("config", "%s: period_warn (%g) must be below period_stop (%g)"
                   % (path, cfg["period_warn"], cfg["period_stop"]))
    w = cfg["watchdog_s"]
    if w is not None and not (_num(w) and w > 0):
        raise Stop("config", "%s: watchdog_s must be > 0 s or null, got %r" % (path, w))
    if not abs(cfg["initial_pitch_deg"]) < cfg["fall_limit_deg"]:
        raise Stop("config", "%s: initial_pitch_deg (%g) must lie inside the fall limit (%g)"
                   % (path, cfg["initial_pitch_deg"], cfg["fall_limit_deg"]))
    if cfg["gyro_port"] is not None and not isinstance(cfg["gyro_port"], str):
        raise Stop("config", "%s: gyro_port must be a port such as in2, or null" % path)
    if cfg["stop_action"] not in ("coast", "brake", "hold"):
        raise Stop("config", "%s: stop_action must be coast, brake or hold" % path)
    if cfg["gyro_sign"] not in (1, -1):
        raise Stop("config", "%s: gyro_sign must be 1 or -1" % path)
    for key in ("polarity", "left_polarity", "right_polarity"):
        if cfg[key] not in ("normal", "inversed") and not (key != "polarity"
                                                           and cfg[key] is None):
            raise Stop("config", "%s: %s must be normal or inversed" % (path, key))
    if cfg["wheel_rate"] not in controller.WHEEL_RATES:
        raise Stop("config", "%s: wheel_rate must be one of %s"
                   % (path, ", ".join(controller.WHEEL_RATES)))
    if cfg["duration_s"] is not None and not (_num(cfg["duration_s"]) and cfg["duration_s"] > 0):
        raise Stop("config", "%s: duration_s must be > 0 or null" % path)
    return cfg


def _num(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


# ------------------------------------------------------------------ clocks

class RealClock(object):
    """The wall clock (monotonic; never process time)."""

    def now(self):
        return time.monotonic()

    def sleep_until(self, t):
        d = t - time.monotonic()
        if d > 0:
            time.sleep(d)
        return time.monotonic()

    def close(self):
        pass


class LockstepClock(object):
    """Test mode: a simulator at a unix socket answers ``S <t>`` (sleep until t) and ``N``
    (the time now) with ``T <now>``."""

    def __init__(self, path):
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock.connect(path)
        self._rx = self._sock.makefile("rb")
        self.t = self._ask("H")

    def _ask(self, msg):
        self._sock.sendall((msg + "\n").encode("ascii"))
        line = self._rx.readline().split()
        if len(line) != 2 or line[0] != b"T":
            raise Stop("error", "lock-step simulator went away")
        return float(line[1])

    def now(self):
        self.t = self._ask("N")
        return self.t

    def sleep_until(self, t):
        self.t = self._ask("S %.9f" % t)
        return self.t

    def close(self):
        self._rx.close()
        self._sock.close()


# ------------------------------------------------------------------ devices

class Devices(object):
    """Motors, gyro and battery; ``stop()`` halts both motors whatever happened."""

    def __init__(self, cfg):
        self.motors = []
        self.gyro = self.battery = None
        self.offset = 0.0  # gyro still reading [deg/s], set by calibrate()
        try:
            left = ev3io.find("tacho-motor", ev3io.LARGE_MOTOR, cfg["left_motor"], "left motor")
            right = ev3io.find("tacho-motor", ev3io.LARGE_MOTOR, cfg["right_motor"],
                               "right motor")
            gyro = ev3io.find("lego-sensor", ev3io.GYRO, cfg["gyro_port"], "gyro")
            self.battery = ev3io.Battery()
            self.gyro = ev3io.Gyro(gyro)
            self.motors = [ev3io.Motor(left, "left"), ev3io.Motor(right, "right")]
            for m in self.motors:  # reset first: a killed run may have left them driving
                m.setup(cfg[m.name + "_polarity"] or cfg["polarity"], cfg["stop_action"])
            self.stopper = ev3io.Stopper(self.motors)
        except (IOError, OSError) as exc:
            raise Stop("device", "cannot use a device: %s" % exc)
        except ev3io.DeviceError as exc:
            raise Stop("device", str(exc))

    def encoders_deg(self):
        m = self.motors
        return 0.5 * (m[0].position_deg() + m[1].position_deg())

    def speed_deg_s(self):
        m = self.motors
        return 0.5 * (m[0].speed_deg_s() + m[1].speed_deg_s())

    def stop(self):
        problems = []
        for m in self.motors:
            problems += ["%s motor: %s" % (m.name, e) for e in m.stop()]
        return problems

    def close(self):
        for d in self.motors + [self.gyro, self.battery, getattr(self, "stopper", None)]:
            if d is not None:
                try:
                    d.close()
                except (IOError, OSError):
                    pass


# ------------------------------------------------------------------ log

COLUMNS = ("t", "dt", "late", "busy", "pitch_deg", "rate_deg_s", "wheel_deg",
           "wheel_rate_deg_s", "x5", "u_v", "duty", "battery_v", "gyro_raw", "gyro_offset",
           "body")
LOG_FORMAT = 2  # 2: the body column (the previous loop's whole body [s])
ROW_FORMAT = ",".join(["%.6f"] * 4 + ["%.4f"] * 4 + ["%.6g", "%.4f", "%d", "%.3f", "%.6g",
                                                     "%.4f", "%.6f"]) + "\n"


class NullLog(object):
    """Where the waiting loop writes its rows: formatted as the log's, then dropped (the
    loop is timed as it will run)."""

    def __init__(self):
        self.last = ""

    def row(self, values):
        self.last = ROW_FORMAT % values


class Log(object):
    """CSV of every loop: ``# {header json}``, column names, rows, ``# stop {json}``."""

    def __init__(self, folder, header):
        if not os.path.isdir(folder):
            os.makedirs(folder)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.path = os.path.join(folder, "run-%s-%d.csv" % (stamp, os.getpid()))
        self._fh = open(self.path, "w")
        self._fh.write("# twrctl-ev3-log %d %s\n" % (LOG_FORMAT,
                                                     json.dumps(header, sort_keys=True)))
        self._fh.write(",".join(COLUMNS) + "\n")
        tmp = os.path.join(folder, ".latest.%d" % os.getpid())
        os.symlink(os.path.basename(self.path), tmp)
        os.replace(tmp, os.path.join(folder, "latest"))

    def row(self, values):
        self._fh.write(ROW_FORMAT % values)

    def note(self, doc):
        self._fh.write("# note %s\n" % json.dumps(doc, sort_keys=True))

    def close(self, stop):
        self._fh.write("# stop %s\n" % json.dumps(stop, sort_keys=True))
        self._fh.close()


class PidFile(object):
    """One controller at a time: two would fight over the motors."""

    def __init__(self, folder):
        if not os.path.isdir(folder):
            os.makedirs(folder)
        self.path = os.path.join(folder, "twrbalance.pid")
        try:
            with open(self.path) as fh:
                pid = int(fh.read().strip() or 0)
        except (IOError, OSError, ValueError):
            pid = 0
        if pid and pid != os.getpid() and is_controller(pid):
            raise Stop("busy", "another twrbalance is running (pid %d); stop it first" % pid)
        if pid and pid != os.getpid():
            say("a stale pid file (pid %d is not a twrbalance): the last run was killed, e.g. "
                "by the brick's stop button" % pid)
        with open(self.path, "w") as fh:
            fh.write("%d\n" % os.getpid())

    def remove(self):
        try:
            os.remove(self.path)
        except OSError:
            pass


def is_controller(pid):
    """Whether ``pid`` is alive and is this program, in either runtime (its
    /proc/PID/cmdline names twrbalance.py or the C runtime's twrbalance)."""
    try:
        with open("/proc/%d/cmdline" % pid, "rb") as fh:
            argv = fh.read().split(b"\0")
    except (IOError, OSError):
        return False
    return any(os.path.basename(a) in PROGRAM_NAMES for a in argv)


# ------------------------------------------------------------------ phases

def calibrate(gyro, clock, cfg):
    """Mean still reading of the gyro [deg/s]; refuse if the robot moves."""
    dt = cfg["calibration_dt_s"]
    t = clock.now()
    end = t + cfg["calibration_settle_s"]
    while t < end:  # the sensor settles after the mode change
        gyro.rate()
        t = clock.sleep_until(t + dt)
    n = max(10, int(round(cfg["calibration_s"] / dt)))
    spread = 0.0
    for attempt in range(int(cfg["calibration_attempts"])):
        samples = []
        for _ in range(n):
            samples.append(gyro.rate())
            t = clock.sleep_until(t + dt)
        spread = max(samples) - min(samples)
        mean = sum(samples) / len(samples)
        if spread <= cfg["calibration_spread_deg_s"]:
            if abs(mean) > cfg["max_gyro_offset_deg_s"]:
                raise Stop("calibration", "gyro reads %.1f deg/s at rest (limit %g): it was "
                           "moved at power-up; unplug and replug it while still"
                           % (mean, cfg["max_gyro_offset_deg_s"]))
            return mean, spread
        say("gyro calibration %d: the robot moved (rate varied by %.1f deg/s, limit %g); "
            "hold it still" % (attempt + 1, spread, cfg["calibration_spread_deg_s"]))
    raise Stop("calibration", "the robot was not still while calibrating the gyro (rate "
               "varied by %.1f deg/s, limit %g deg/s): not starting; hold it still at %g deg "
               "and try again" % (spread, cfg["calibration_spread_deg_s"],
                                  cfg["initial_pitch_deg"]))


class Watchdog(object):
    """A thread that stops the motors when the loop stops beating or the host goes quiet.

    ``beat()`` is called every loop. Armed (the motors running), no beat for
    ``limit`` s means the loop is blocked (a stuck sysfs read): the thread
    writes duty 0 and ``stop`` through its own file handles, then interrupts
    the main thread (SIGALRM, which breaks a blocking call) with the reason;
    if the main thread still does not return it ends the process. With a
    ``link_timeout`` (a host is watching), every byte the host sends on stdin
    counts as a sign of life; silence for ``link_timeout`` s, or end of input,
    is a lost link, from the start of the run on (wall clock).
    """

    def __init__(self, link_timeout=None):
        self.limit = None
        self.stopper = None
        self.heartbeat = link_timeout
        self.beat_t = self.host_t = time.monotonic()
        self.fired = None
        self.done = False
        self._main = threading.current_thread().ident
        self._thread = threading.Thread(target=self._run, name="watchdog")
        self._thread.daemon = True
        self._thread.start()
        if link_timeout is not None:
            reader = threading.Thread(target=self._listen, name="link")
            reader.daemon = True
            reader.start()

    def arm(self, stopper, limit):
        self.stopper, self.limit = stopper, limit
        self.beat_t = time.monotonic()

    def beat(self):
        self.beat_t = time.monotonic()

    def close(self):
        self.done = True

    def _listen(self):
        # the raw descriptor, not sys.stdin: a daemon thread blocked in a buffered read
        # would abort the interpreter's shutdown (it holds the buffer's lock)
        try:
            fd = sys.stdin.fileno()
            while os.read(fd, 4096):
                self.host_t = time.monotonic()
        except (IOError, OSError, ValueError, AttributeError):
            pass
        self.host_t = float("-inf")  # end of input: the host is gone

    def _run(self):
        while not self.done:
            time.sleep(0.05 if self.limit is None else min(0.01, self.limit / 10.0))
            now = time.monotonic()
            reason = None
            if self.heartbeat is not None and now - self.host_t > self.heartbeat:
                gap = now - self.host_t
                reason = Stop("lost", "lost the host: %s; motors stopped" % (
                    "its connection closed" if gap == float("inf") else
                    "no word from it for %.1f s (limit %g s)" % (gap, self.heartbeat)))
            elif self.limit is not None and now - self.beat_t > self.limit:
                reason = Stop("overrun", "the control loop was blocked for %.2f s (a stuck "
                              "read?): the watchdog stopped the motors (limit %g s)"
                              % (now - self.beat_t, self.limit))
            if reason is None or self.done:
                continue
            self.fired = reason
            if self.stopper is not None:
                self.stopper.stop()
            _STATE["fired"] = reason
            try:
                signal.pthread_kill(self._main, signal.SIGALRM)
            except (OSError, ValueError):
                pass
            grace = time.monotonic() + 2.0 + 2 * (self.limit or 0.0)
            while not self.done and time.monotonic() < grace:
                time.sleep(0.01)
            if not self.done:  # the main thread is stuck for good: the motors are off
                if self.stopper is not None:
                    self.stopper.stop()
                say(reason.message + "; the main loop did not return, exiting")
                os._exit(EXIT[reason.reason])
            return


def _loop_io(dev, table, est, vbat, vmax, t):
    """One loop's reads and arithmetic: (x, dt, pitch, rate, u, duty, raw)."""
    raw = dev.gyro.rate()
    x, dt = est.update(t, raw, dev.encoders_deg(), dev.speed())
    pitch = math.degrees(x[2])
    rate = math.degrees(x[3])
    gains = table.gains(pitch, rate)
    u = controller.clamp(controller.voltage(gains, x), vmax)
    return x, dt, pitch, rate, u, int(round(controller.duty(u, vbat))), raw


def holdable_ms(cost, margin):
    """The shortest period (whole ms) a loop of mean ``cost`` [s] holds with ``margin``."""
    return int(math.ceil(cost * margin * 1e3 - 1e-9))


def rebuild_hint(table, ms):
    scen = table.meta.get("scenario") or "your scenario"
    return ("rebuild the table for %d ms or more: twrctl deploy ev3 SCENARIO.yaml --set "
            "\"implementation.period=%d ms\" (scenario: %s)" % (ms, ms, scen))


def wait_for_start(table, dev, clock, cfg, est, cue, wd):
    """The loop while the robot is held, until it is upright and still for the countdown.

    The motors are in run-direct at duty 0 (so a duty write costs what it costs while
    running: the driver updates the output), and every loop does the balancing loop's
    whole body: the reads, the arithmetic, both duty writes (of 0), the log row (formatted,
    dropped), the battery refresh and the status check. Its cost, wake-up to the end of the
    body, is what the period is checked against. Returns (mean cost [s], mean period [s])
    or raises Stop("period"/"calibration")."""
    period = table.period
    vbat = dev.battery.volts()
    refresh = cfg["battery_refresh_s"]
    left, right = dev.motors
    within, still = cfg["start_within_deg"], cfg["start_still_deg_s"]
    countdown = cfg["start_countdown_s"]
    need = int(cfg["timing_loops"])
    for m in dev.motors:  # duty 0 first: run-direct acts on duty_cycle_sp at once
        m.run_direct()
    cue.state("waiting")
    cue.show("calibrated: hold the robot upright (within %g deg) and still; the motors start "
             "after a %g s countdown" % (within, countdown))
    sink = NullLog()
    t = clock.now()
    t_end = t + cfg["start_wait_s"]
    deadline = t
    costs = []
    since = None
    shown = None
    t_first = t_live = t_bat = t0 = t
    body = late = 0.0
    while True:
        wd.beat()
        x, dt, pitch, rate, u, d, raw = _loop_io(dev, table, est, vbat, table.vmax, t)
        left.duty(0, force=True)  # as the running loop writes a new duty
        right.duty(0, force=True)
        busy = clock.now() - t
        sink.row((t - t0, dt, late, busy, pitch, rate, math.degrees(x[0]), math.degrees(x[1]),
                  x[4], u, 0, vbat, raw, est.offset, body))
        if t - t_bat >= refresh:
            vbat = 0.8 * vbat + 0.2 * dev.battery.volts()
            t_bat = t
        if abs(pitch) <= within and abs(rate) <= still:
            if since is None:
                since = t
            left_s = countdown - (t - since)
            n = int(math.ceil(left_s)) if left_s > 0 else 0
            if n != shown and n > 0:
                cue.state("countdown")
                cue.show("starting in %d" % n)
                shown = n
            if left_s <= 0 and len(costs) >= need:
                break
        elif since is not None:
            cue.state("waiting")
            cue.show("moved (pitch %.1f deg, rate %.0f deg/s): hold it upright and still"
                     % (pitch, rate))
            since = shown = None
        if cfg["live_every_s"] and t - t_live >= cfg["live_every_s"]:
            t_live = t
            cue.show("live waiting for the start: pitch=%+.1f deg rate=%+.0f deg/s battery="
                     "%.2f V" % (pitch, rate, vbat))
        if t > t_end:
            raise Stop("calibration", "the robot was not held upright (within %g deg) and "
                       "still (%g deg/s) for %g s within %g s: not starting"
                       % (within, still, countdown, cfg["start_wait_s"]))
        body = clock.now() - t  # the whole body, as the balancing loop's
        costs.append(body)
        deadline += period
        woke = clock.sleep_until(deadline)
        late = woke - deadline
        if late > period:
            deadline = woke
        t = woke
    n = min(len(costs), max(need, 10))
    cost = sum(costs[-n:]) / n
    mean_period = (t - t_first) / max(1, len(costs))
    if cost * cfg["period_margin"] > period:
        ms = holdable_ms(cost, cfg["period_margin"])
        raise Stop("period", "the loop takes %.2f ms on this brick (mean of %d loops: the "
                   "whole loop body, motors in run-direct at duty 0), so with a margin of %g "
                   "it holds a period of %d ms, not the table's %g ms: not starting; %s"
                   % (cost * 1e3, n, cfg["period_margin"], ms, period * 1e3,
                      rebuild_hint(table, ms)))
    return cost, mean_period


def balance(table, dev, clock, cfg, log, est, wd):
    """The control loop; returns only by raising Stop."""
    period = table.period
    vmax = table.vmax
    fall = cfg["fall_limit_deg"]
    sat_limit = cfg["saturation_fall_s"]
    refresh = cfg["battery_refresh_s"]
    every = max(1, int(cfg["log_every"]))
    duration = cfg["duration_s"]
    limit = cfg["overrun_limit_s"]
    live = cfg["live_every_s"]
    tolerance = 0.5 * period  # later than this = an overrun tick
    window = max(10, int(round(cfg["period_window_s"] / period)))
    warn, stop_off = cfg["period_warn"], cfg["period_stop"]
    battery = dev.battery
    left, right = dev.motors
    vbat = battery.volts()
    est.restart_wheels()  # the wheels' zero: this first balancing tick
    est.track = cfg["gyro_drift_tau_s"] > 0
    for m in dev.motors:
        m.run_direct()  # already in run-direct at duty 0 (wait_for_start): a no-op
    wd.arm(dev.stopper, cfg["watchdog_s"] or 0.8 * limit)  # stopped within the limit
    t = t0 = clock.sleep_until(clock.now())  # loop 0 starts like every other loop
    t_bat = t_live = t_win = t0
    deadline = t0
    late_since = sat_since = None
    late = body = 0.0
    k = 0
    while True:
        wd.beat()
        x, dt, pitch, rate, u, d, raw = _loop_io(dev, table, est, vbat, vmax, t)
        fell = None
        if abs(pitch) > fall:
            fell = "pitch %.1f deg beyond the limit %g deg" % (pitch, fall)
        elif abs(d) >= 100:
            if sat_since is None:
                sat_since = t
            if t - sat_since > sat_limit:
                fell = "the duty was saturated at %d %% for %.2f s (limit %g s)" % (
                    d, t - sat_since, sat_limit)
        else:
            sat_since = None
        if fell:  # no new duty: the motors are stopped below
            u, d = 0.0, 0
        else:
            left.duty(d)
            right.duty(d)
        busy = clock.now() - t
        if k % every == 0 or fell:
            log.row((t - t0, dt, late, busy, pitch, rate, math.degrees(x[0]),
                     math.degrees(x[1]), x[4], u, d, vbat, raw, est.offset, body))
        if fell:
            raise Stop("fell", "fell over: %s at t = %.2f s" % (fell, t - t0))
        if t - t_bat >= refresh:
            vbat = 0.8 * vbat + 0.2 * battery.volts()  # sags under load: low-pass
            t_bat = t
        k += 1
        if k % window == 0:
            mean = (t - t_win) / window
            off = mean / period - 1.0
            t_win = t
            if abs(off) > warn:
                msg = ("the loop period averaged %.2f ms over the last %d loops, %+.0f %% off "
                       "the table's %g ms" % (mean * 1e3, window, off * 100, period * 1e3))
                log.note({"t": t - t0, "mean_period_s": mean, "off": off, "warn": msg})
                if abs(off) > stop_off:
                    raise Stop("overrun", "%s (limit %.0f %%): the brick cannot keep up; %s"
                               % (msg, stop_off * 100, rebuild_hint(
                                   table, int(math.ceil(mean * 1e3)))))
                say(msg)
        if live and t - t_live >= live:
            t_live = t
            try:
                sys.stdout.write("live t=%.1f s period=%.2f ms pitch=%+.1f deg battery=%.2f V\n"
                                 % (t - t0, (t - t0) / k * 1e3, pitch, vbat))
                sys.stdout.flush()
            except (IOError, OSError) as exc:
                raise Stop("lost", "cannot write to the host (%s)" % exc)
        if duration is not None and t - t0 >= duration:
            raise Stop("duration", "ran for the requested %g s" % duration)
        body = clock.now() - t  # wake-up to here: the whole body (logged in the next row)
        deadline += period
        woke = clock.sleep_until(deadline)
        late = woke - deadline
        if late > tolerance:  # overran: start again from now, do not catch up
            if late_since is None:
                late_since = deadline
            if woke - late_since >= limit:
                raise Stop("overrun", "the loop ran late for %.3f s (period %g s, limit %g s):"
                           " the brick cannot keep up; use a table with a longer period"
                           % (woke - late_since, period, limit))
            deadline = woke
        else:
            late_since = None
        t = woke


# ------------------------------------------------------------------ main

def parse_args(argv):
    ap = argparse.ArgumentParser(prog="twrbalance", description=__doc__.split("\n")[0])
    ap.add_argument("--table", default=os.path.join(HERE, "table.json"))
    ap.add_argument("--config", default=os.path.join(HERE, "config.json"))
    ap.add_argument("--duration", type=float, dest="duration_s",
                    help="stop after this many seconds")
    ap.add_argument("--initial-pitch", type=float, dest="initial_pitch_deg",
                    help="pitch [deg] the robot is held at while calibrating")
    ap.add_argument("--log-dir", dest="log_dir")
    ap.add_argument("--link-timeout", type=float, metavar="S", dest="link_timeout",
                    help="a host is watching: stop the motors when stdin has been silent for "
                         "S seconds or closes (the host sends a line every S/4 s at most)")
    ap.add_argument("--detached", action="store_true",
                    help="no host: the run ends by the stop button, a signal, --duration or "
                         "a fault (the default without --link-timeout)")
    ap.add_argument("--check", action="store_true",
                    help="verify the table and config, print a JSON summary, touch nothing")
    return ap.parse_args(argv)


_STATE = {"stopping": False, "fired": None}


def _signame(signum):
    for n in dir(signal):
        if n.startswith("SIG") and not n.startswith("SIG_") and getattr(signal, n) == signum:
            return n
    return "signal %d" % signum


def _on_signal(signum, frame):
    """The first signal ends the run (Stop); any later one is ignored, so it cannot
    interrupt the motor stop."""
    if _STATE["stopping"]:
        return
    _STATE["stopping"] = True
    if _STATE["fired"] is not None:  # the watchdog's: it has stopped the motors
        raise _STATE["fired"]
    raise Stop("stopped", "stopped by %s" % _signame(signum))


def run(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else argv)
    overrides = {"duration_s": args.duration_s, "initial_pitch_deg": args.initial_pitch_deg,
                 "log_dir": args.log_dir}
    try:
        cfg = load_config(args.config, overrides)
        table = lut.load(args.table)
        if args.link_timeout is not None and not (args.link_timeout > 0
                                                  and math.isfinite(args.link_timeout)):
            raise Stop("config", "--link-timeout must be > 0 seconds")
        if args.detached and args.link_timeout is not None:
            raise Stop("config", "--detached and --link-timeout exclude each other: a "
                       "detached run has no host to watch")
    except lut.TableError as exc:
        say(str(exc))
        return EXIT["config"]
    except Stop as exc:
        say(exc.message)
        return EXIT[exc.reason]
    if args.check:
        print(json.dumps({"ok": True, "program_version": PROGRAM_VERSION, "runtime": RUNTIME,
                          "python": "%d.%d.%d" % sys.version_info[:3],
                          "table": table.summary(), "config": cfg}, sort_keys=True))
        return 0
    return run_controller(table, cfg, args.link_timeout)


def run_controller(table, cfg, link_timeout=None):
    """The run; a signal landing in the stop itself is caught here and the stop redone."""
    state = {}
    _STATE["stopping"] = False
    _STATE["fired"] = None
    for sig in CATCH:
        signal.signal(sig, _on_signal)
    try:
        return _run_controller(table, cfg, link_timeout, state)
    except Stop as exc:
        _STATE["stopping"] = True
        if state.get("wd") is not None:
            state["wd"].close()
        dev = state.get("dev")
        problems = dev.stop() if dev is not None else []
        for p in problems:
            say("problem while stopping: %s" % p)
        say(exc.message + " (interrupted while stopping; motors stopped again)")
        return EXIT[exc.reason]
    finally:
        # ignored, not our handler: the interpreter's shutdown restores the default
        # action of Python handlers, and a late signal would then kill the process and
        # replace its exit code
        for sig in CATCH:
            signal.signal(sig, signal.SIG_IGN)


def _run_controller(table, cfg, link_timeout, state):
    log_dir = os.path.normpath(os.path.join(HERE, cfg["log_dir"]))  # relative: to HERE
    dev = clock = log = pid = wd = None
    outcome = Stop("error", "not started")
    t_start = time.monotonic()
    try:
        wd = state["wd"] = Watchdog(link_timeout)
        pid = PidFile(log_dir)
        lockstep = os.environ.get(LOCKSTEP_ENV)
        clock = LockstepClock(lockstep) if lockstep else RealClock()
        dev = state["dev"] = Devices(cfg)
        cue = ev3io.Cue(say)
        cue.state("calibrating")
        say("table %s: %s, period %g s, vmax %g V, %s lookup"
            % (table.sha256[:12], table.meta.get("controller"), table.period, table.vmax,
               table.lookup))
        v = dev.battery.volts()
        if v < cfg["min_battery_v"]:
            raise Stop("device", "battery at %.2f V (minimum %g V): charge it" %
                       (v, cfg["min_battery_v"]))
        say("battery %.2f V; calibrating the gyro: hold the robot still at %g deg"
            % (v, cfg["initial_pitch_deg"]))
        dev.offset, spread = calibrate(dev.gyro, clock, cfg)
        say("gyro offset %.2f deg/s" % dev.offset)
        est = controller.Estimator(dev.offset, cfg["initial_pitch_deg"], cfg["gyro_sign"],
                                   cfg["wheel_rate"], cfg["wheel_rate_window"],
                                   cfg["gyro_drift_tau_s"])
        dev.speed = dev.speed_deg_s if cfg["wheel_rate"] == "speed" else lambda: 0.0
        gc.collect()
        gc.disable()  # no collector pauses inside the loops
        cost, achieved = wait_for_start(table, dev, clock, cfg, est, cue, wd)
        header = {"table_sha256": table.sha256, "period_s": table.period, "vmax": table.vmax,
                  "lookup": table.lookup, "controller": table.meta.get("controller"),
                  "scenario": table.meta.get("scenario"), "gyro_offset_deg_s": dev.offset,
                  "gyro_spread_deg_s": spread, "battery_v": v, "config": cfg,
                  "loop_cost_s": cost, "start_period_s": achieved,
                  "start_pitch_deg": math.degrees(est.x[2]),
                  "start_rate_deg_s": math.degrees(est.x[3]),
                  "link_timeout_s": link_timeout, "wheel_rate": cfg["wheel_rate"],
                  "python": "%d.%d.%d" % sys.version_info[:3], "runtime": RUNTIME,
                  "program_version": PROGRAM_VERSION, "folder": HERE}
        log = Log(log_dir, header)
        cue.state("balancing")
        cue.show("balancing (loop %.1f ms of the %g ms period; log %s)"
                 % (cost * 1e3, table.period * 1e3, log.path))
        say("loop cost %.2f ms; balancing (log %s)" % (cost * 1e3, log.path))
        balance(table, dev, clock, cfg, log, est, wd)
    except Stop as exc:
        outcome = exc
    except Exception as exc:  # any error: the motors must stop
        outcome = Stop("error", "unexpected error: %s: %s" % (type(exc).__name__, exc))
    finally:
        _STATE["stopping"] = True  # from here on a signal is ignored
        if wd is not None and wd.fired is not None and outcome.reason not in ("lost",
                                                                              "overrun"):
            outcome = wd.fired
        problems = dev.stop() if dev is not None else []
        if wd is not None:
            wd.close()
        gc.enable()
        if dev is not None:
            dev.close()
        try:
            if log is not None:
                log.close({"reason": outcome.reason, "message": outcome.message,
                           "motor_stop_problems": problems,
                           "elapsed_s": time.monotonic() - t_start})
            if clock is not None:
                clock.close()
        except (IOError, OSError) as exc:
            problems.append("log: %s" % exc)
        if pid is not None:
            pid.remove()
    for p in problems:
        say("problem while stopping: %s" % p)
    say(outcome.message + (" (motors stopped)" if dev is not None else " (motors untouched)"))
    try:
        code = EXIT[outcome.reason]
        ev3io.Cue(say).state("ended" if code == 0 else "fault", code)
    except Exception:
        pass
    return EXIT[outcome.reason]


if __name__ == "__main__":
    sys.exit(run())
