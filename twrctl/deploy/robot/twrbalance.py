#!/usr/bin/env python3
"""twrbalance: the table-driven balancing controller for an EV3 two-wheeled robot.

Pure standard library, Python 3.5 (ev3dev stretch). ``twrctl deploy ev3``
copies it to the brick with ``table.json`` and ``config.json``; start it
with ``brickrun -r -- ./twrbalance.py``. Sequence: load and verify the
table, find the motors, gyro and battery in sysfs, calibrate the gyro while
the robot is held still (refuse if it moves), then run ``u = -K(x) x`` at
the table's period with the measured dt, logging every loop to a CSV file.

The motors stop on a fall (pitch beyond ``fall_limit_deg``), on any error,
on SIGINT/SIGTERM, and when the loop has run late for ``overrun_limit_s``.

Exit codes: 0 stopped on request or after the duration; 1 unexpected error;
2 bad table or config; 3 device missing; 4 calibration refused; 5 fell;
6 loop overrun; 7 another instance is running.

Test mode only: with ``TWRCTL_LOCKSTEP=<unix socket>`` a simulator owns the
clock (every sleep is a request it answers with the new time); nothing else
changes.
"""
import argparse
import gc
import json
import math
import os
import signal
import socket
import sys
import time

if __package__:
    from . import controller, ev3io, lut
else:  # run as a script on the brick
    import controller
    import ev3io
    import lut

PROGRAM_VERSION = 1
HERE = os.path.dirname(os.path.realpath(__file__))
LOCKSTEP_ENV = "TWRCTL_LOCKSTEP"

DEFAULTS = {
    "left_motor": "outD",          # Gyro Boy: left motor on D, right on A
    "right_motor": "outA",
    "gyro_port": None,             # None: the only EV3 gyro
    "gyro_sign": 1,                # +1 or -1: maps the gyro axis onto the model's pitch
    "polarity": "normal",          # tacho-motor polarity: normal | inversed
    "stop_action": "coast",
    "fall_limit_deg": 40.0,
    "initial_pitch_deg": 0.0,      # the pitch the robot is held at while calibrating
    "calibration_s": 1.0,
    "calibration_dt_s": 0.005,
    "calibration_settle_s": 0.1,
    "calibration_spread_deg_s": 2.0,
    "calibration_attempts": 3,
    "max_gyro_offset_deg_s": 10.0,
    "gyro_drift_tau_s": 0.0,       # 0 = off; else the offset tracks the mean reading
    "wheel_rate": "speed",         # x2 from the tacho speed (or "difference": encoders)
    "wheel_rate_window": 5,        # ticks, for "difference"
    "battery_refresh_s": 0.5,
    "min_battery_v": 5.5,
    "overrun_limit_s": 0.25,
    "duration_s": None,            # None: until stopped
    "log_dir": "logs",             # relative to the program's folder
    "log_every": 1,
}

EXIT = {"stopped": 0, "duration": 0, "error": 1, "config": 2, "device": 3,
        "calibration": 4, "fell": 5, "overrun": 6, "busy": 7}
EXIT_MEANING = {0: "ended normally", 1: "unexpected error", 2: "bad table or settings",
                3: "device missing or unusable", 4: "gyro calibration refused",
                5: "the robot fell", 6: "loop overrun", 7: "another controller is running"}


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
                "overrun_limit_s", "log_every", "wheel_rate_window"):
        if not cfg[key] > 0:
            raise Stop("config", "%s: %s must be > 0, got %r" % (path, key, cfg[key]))
    for key in ("calibration_settle_s", "gyro_drift_tau_s", "min_battery_v"):
        if cfg[key] < 0:
            raise Stop("config", "%s: %s must be >= 0, got %r" % (path, key, cfg[key]))
    if not abs(cfg["initial_pitch_deg"]) < cfg["fall_limit_deg"]:
        raise Stop("config", "%s: initial_pitch_deg (%g) must lie inside the fall limit (%g)"
                   % (path, cfg["initial_pitch_deg"], cfg["fall_limit_deg"]))
    if cfg["gyro_port"] is not None and not isinstance(cfg["gyro_port"], str):
        raise Stop("config", "%s: gyro_port must be a port such as in2, or null" % path)
    if cfg["stop_action"] not in ("coast", "brake", "hold"):
        raise Stop("config", "%s: stop_action must be coast, brake or hold" % path)
    if cfg["gyro_sign"] not in (1, -1):
        raise Stop("config", "%s: gyro_sign must be 1 or -1" % path)
    if cfg["polarity"] not in ("normal", "inversed"):
        raise Stop("config", "%s: polarity must be normal or inversed" % path)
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
    """Test mode: a simulator at a unix socket answers ``S <t>`` with ``T <now>``."""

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
            for m in self.motors:
                m.setup(cfg["polarity"], cfg["stop_action"])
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
        for d in self.motors + [self.gyro, self.battery]:
            if d is not None:
                try:
                    d.close()
                except (IOError, OSError):
                    pass


# ------------------------------------------------------------------ log

COLUMNS = ("t", "dt", "late", "busy", "pitch_deg", "rate_deg_s", "wheel_deg",
           "wheel_rate_deg_s", "x5", "u_v", "duty", "battery_v", "gyro_raw")


class Log(object):
    """CSV of every loop: ``# {header json}``, column names, rows, ``# stop {json}``."""

    def __init__(self, folder, header):
        if not os.path.isdir(folder):
            os.makedirs(folder)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.path = os.path.join(folder, "run-%s-%d.csv" % (stamp, os.getpid()))
        self._fh = open(self.path, "w")
        self._fh.write("# twrctl-ev3-log 1 %s\n" % json.dumps(header, sort_keys=True))
        self._fh.write(",".join(COLUMNS) + "\n")
        tmp = os.path.join(folder, ".latest.%d" % os.getpid())
        os.symlink(os.path.basename(self.path), tmp)
        os.replace(tmp, os.path.join(folder, "latest"))
        self._fmt = ",".join(["%.6f"] * 4 + ["%.4f"] * 4 + ["%.6g", "%.4f", "%d", "%.3f",
                                                             "%.6g"]) + "\n"

    def row(self, values):
        self._fh.write(self._fmt % values)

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
        if pid and pid != os.getpid() and _alive(pid):
            raise Stop("busy", "another twrbalance is running (pid %d); stop it first" % pid)
        with open(self.path, "w") as fh:
            fh.write("%d\n" % os.getpid())

    def remove(self):
        try:
            os.remove(self.path)
        except OSError:
            pass


def _alive(pid):
    try:
        os.kill(pid, 0)
    except OSError as exc:
        return exc.errno == 1  # EPERM: it exists
    return True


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


def balance(table, dev, clock, cfg, log):
    """The control loop; returns only by raising Stop."""
    period = table.period
    vmax = table.vmax
    fall = cfg["fall_limit_deg"]
    refresh = cfg["battery_refresh_s"]
    every = max(1, int(cfg["log_every"]))
    duration = cfg["duration_s"]
    limit = cfg["overrun_limit_s"]
    tolerance = 0.5 * period  # later than this = an overrun tick
    est = controller.Estimator(dev.offset, cfg["initial_pitch_deg"], cfg["gyro_sign"],
                               cfg["wheel_rate"], cfg["wheel_rate_window"],
                               cfg["gyro_drift_tau_s"])
    speed = dev.speed_deg_s if cfg["wheel_rate"] == "speed" else lambda: 0.0
    gyro, battery = dev.gyro, dev.battery
    left, right = dev.motors
    perf = time.perf_counter
    deg = math.degrees
    vbat = battery.volts()
    for m in dev.motors:
        m.run_direct()
    t0 = clock.now()
    t_bat = t0
    deadline = t0
    late_since = None
    late = 0.0
    k = 0
    while True:
        t = clock.now()
        b0 = perf()
        raw = gyro.rate()
        x, dt = est.update(t, raw, dev.encoders_deg(), speed())
        pitch = deg(x[2])
        rate = deg(x[3])
        if t - t_bat >= refresh:
            vbat = 0.8 * vbat + 0.2 * battery.volts()  # sags under load: low-pass
            t_bat = t
        fell = abs(pitch) > fall
        if fell:  # no new duty: the motors are stopped below
            u, d = 0.0, 0
        else:
            gains = table.gains(pitch, rate)
            u = controller.clamp(controller.voltage(gains, x), vmax)
            d = int(round(controller.duty(u, vbat)))
            left.duty(d)
            right.duty(d)
        if k % every == 0 or fell:
            log.row((t - t0, dt, late, perf() - b0, pitch, rate, deg(x[0]), deg(x[1]), x[4],
                     u, d, vbat, raw))
        if fell:
            raise Stop("fell", "fell over: pitch %.1f deg beyond the limit %g deg at t = %.2f s"
                       % (pitch, fall, t - t0))
        k += 1
        if duration is not None and t - t0 >= duration:
            raise Stop("duration", "ran for the requested %g s" % duration)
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
    ap.add_argument("--check", action="store_true",
                    help="verify the table and config, print a JSON summary, touch nothing")
    return ap.parse_args(argv)


def _raise_stop(signum, frame):
    name = {signal.SIGINT: "SIGINT", signal.SIGTERM: "SIGTERM"}.get(signum, str(signum))
    raise Stop("stopped", "stopped by %s" % name)


def run(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else argv)
    overrides = {"duration_s": args.duration_s, "initial_pitch_deg": args.initial_pitch_deg,
                 "log_dir": args.log_dir}
    try:
        cfg = load_config(args.config, overrides)
        table = lut.load(args.table)
    except lut.TableError as exc:
        say(str(exc))
        return EXIT["config"]
    except Stop as exc:
        say(exc.message)
        return EXIT[exc.reason]
    if args.check:
        print(json.dumps({"ok": True, "program_version": PROGRAM_VERSION,
                          "python": "%d.%d.%d" % sys.version_info[:3],
                          "table": table.summary(), "config": cfg}, sort_keys=True))
        return 0
    return run_controller(table, cfg)


def run_controller(table, cfg):
    log_dir = os.path.normpath(os.path.join(HERE, cfg["log_dir"]))  # relative: to HERE
    signal.signal(signal.SIGINT, _raise_stop)
    signal.signal(signal.SIGTERM, _raise_stop)
    dev = clock = log = pid = None
    outcome = Stop("error", "not started")
    t_start = time.monotonic()
    try:
        pid = PidFile(log_dir)
        lockstep = os.environ.get(LOCKSTEP_ENV)
        clock = LockstepClock(lockstep) if lockstep else RealClock()
        dev = Devices(cfg)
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
        header = {"table_sha256": table.sha256, "period_s": table.period, "vmax": table.vmax,
                  "lookup": table.lookup, "controller": table.meta.get("controller"),
                  "scenario": table.meta.get("scenario"), "gyro_offset_deg_s": dev.offset,
                  "gyro_spread_deg_s": spread, "battery_v": v, "config": cfg,
                  "python": "%d.%d.%d" % sys.version_info[:3],
                  "program_version": PROGRAM_VERSION, "folder": HERE}
        log = Log(log_dir, header)
        say("gyro offset %.2f deg/s; balancing (log %s)" % (dev.offset, log.path))
        gc.collect()
        gc.disable()  # no collector pauses inside the loop
        balance(table, dev, clock, cfg, log)
    except Stop as exc:
        outcome = exc
    except Exception as exc:  # any error: the motors must stop
        outcome = Stop("error", "unexpected error: %s: %s" % (type(exc).__name__, exc))
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        gc.enable()
        problems = dev.stop() if dev is not None else []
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
    return EXIT[outcome.reason]


if __name__ == "__main__":
    sys.exit(run())
