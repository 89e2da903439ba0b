#!/usr/bin/env python3
"""probe: measure this brick for twrctl (``twrctl deploy ev3 --probe`` runs it).

Pure standard library, Python 3.5. It writes a brick profile (JSON): the
timing profile's fields (the cost of a sysfs read, of a duty write, of the
controller's arithmetic, the loop-time jitter and spikes, measured here with
the same devices and code as twrbalance.py) plus what the wiring needs: each
motor's polarity, the gyro's sign, the battery, and the period the brick
holds. Steps, with the person at the table:

1. the motors are reset and stopped; the battery is read; the gyro is
   calibrated (hold the robot still);
2. the loop is timed as twrbalance.py's start check times it: the motors in
   run-direct at duty 0 (a duty write then costs what it costs while running),
   reads, duty writes of 0, the arithmetic, and the whole loop body (with its
   log row and battery refresh) run flat out;
3. wheels lifted: each motor in turn runs at a low duty for a moment; its
   tacho must follow the duty (a motor that does not turn, or whose tacho
   counts against its drive, is reported: no polarity setting fixes that);
4. wheels on the table: the person tilts the robot forward (the way it
   should drive); the gyro's sign and, from the encoders (the body turns
   over the standing wheels), each motor's polarity follow.

Exit codes: 0 profile written; 2 bad arguments; 3 device missing; 4 a step
failed (the message says what to do); 1 unexpected error.
"""
import argparse
import json
import math
import os
import signal
import sys
import time

if __package__:
    from . import controller, lut, twrbalance
else:  # run as a script on the brick
    import controller
    import lut
    import twrbalance

PROBE_VERSION = 2  # 2: the loop timed as it runs (run-direct at duty 0, the whole body)
Stop = twrbalance.Stop


def say(msg):
    sys.stdout.write(msg + "\n")
    sys.stdout.flush()


def parse_args(argv):
    ap = argparse.ArgumentParser(prog="probe", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="brick-profile.json")
    ap.add_argument("--left-motor", default="outD")
    ap.add_argument("--right-motor", default="outA")
    ap.add_argument("--gyro-port", default=None)
    ap.add_argument("--calibration-s", type=float, default=1.0)
    ap.add_argument("--loops", type=int, default=300, help="loops timed flat out")
    ap.add_argument("--spin-duty", type=int, default=25, help="duty [%%] with wheels lifted")
    ap.add_argument("--spin-s", type=float, default=0.5)
    ap.add_argument("--lift-wait", type=float, default=5.0,
                    help="seconds to lift the wheels before they spin")
    ap.add_argument("--put-down-wait", type=float, default=5.0,
                    help="seconds to put the robot on its wheels before the tilt")
    ap.add_argument("--tilt-wait", type=float, default=30.0,
                    help="seconds to tilt the robot forward")
    ap.add_argument("--tilt-deg", type=float, default=12.0, help="tilt that counts")
    ap.add_argument("--margin", type=float, default=1.5,
                    help="the period held: mean loop cost times this")
    ap.add_argument("--runtime-binary", default=None, metavar="PATH",
                    help="time the loop of this program instead (the C runtime's "
                         "twrbalance, its --time-loop): the runtime the deploy will run")
    ap.add_argument("--realtime", action="store_true",
                    help="with --runtime-binary: time it under SCHED_FIFO with locked memory, "
                         "as deploy --run --realtime runs it")
    args = ap.parse_args(argv)
    if args.realtime and not args.runtime_binary:
        ap.error("--realtime times the C runtime: give --runtime-binary")
    if not (0 < args.spin_duty <= 50 and args.loops >= 20 and args.tilt_deg > 0
            and args.margin >= 1):
        ap.error("need 0 < --spin-duty <= 50, --loops >= 20, --tilt-deg > 0, --margin >= 1")
    return args


def synthetic_table():
    """A table of the thesis grid's size (41 x 53), for timing the lookup."""
    rows = [[[-1.4, -1.5, -60.0 + 0.1 * i, -7.2 + 0.01 * j] for j in range(53)]
            for i in range(41)]
    return lut.Table({"format": lut.FORMAT, "version": lut.VERSION, "system": "twr",
                      "gains": lut.GAINS4, "K5": -0.5, "period_s": 0.01, "vmax": 8.3,
                      "grid": {"x3_deg": {"lo": -20, "hi": 20, "step": 1},
                               "x4_deg_s": {"lo": -130, "hi": 130, "step": 5}},
                      "table": rows, "sha256": lut.table_sha256(rows)})


def _mean_sd(v):
    m = sum(v) / len(v)
    return m, math.sqrt(sum((x - m) ** 2 for x in v) / max(1, len(v) - 1))


def time_loop(dev, clock, est, args):
    """Costs [s] of one read, one write, the arithmetic; the flat-out loop's periods (the
    motors in run-direct at duty 0, the whole loop body as twrbalance.py runs it)."""
    left, right = dev.motors[0], dev.motors[1]
    for m in dev.motors:
        m.run_direct()
    n = 100
    readers = [dev.gyro.rate, left.position_deg, right.position_deg, left.speed_deg_s,
               right.speed_deg_s]  # the loop's five reads, in turn
    t0 = clock.now()
    for k in range(n):
        readers[k % 5]()
    read_s = (clock.now() - t0) / n
    t0 = clock.now()
    for k in range(n):
        (left, right)[k % 2].duty(0, force=True)  # running at duty 0: the output updated
    write_s = (clock.now() - t0) / n
    left.duty(0, force=True)
    right.duty(0, force=True)
    table = synthetic_table()
    costs = []
    for k in range(n):
        t0 = clock.sleep_until(0.0)  # a new loop (returns at once)
        x, _ = est.update(t0, 0.0, 0.0, 0.0)
        u = controller.clamp(controller.voltage(table.gains(0.1 * (k % 7), 2.0 * (k % 5)),
                                                x), 8.3)
        controller.duty(u, 8.0)
        costs.append(clock.now() - t0)
    compute_s = sum(costs) / n
    periods = []
    sink = twrbalance.NullLog()
    t_prev = t_bat = clock.sleep_until(0.0)
    vbat = 8.0
    for k in range(args.loops):
        x, dt, pitch, rate, u, d, raw = twrbalance._loop_io(dev, table, est, vbat, 8.3, t_prev)
        left.duty(0, force=True)
        right.duty(0, force=True)
        busy = clock.now() - t_prev
        sink.row((0.0, dt, 0.0, busy, pitch, rate, x[0], x[1], x[4], u, 0, vbat, raw,
                  est.offset, 0.0))
        if t_prev - t_bat >= 0.5:  # the battery refresh, as twrbalance.py's
            vbat = 0.8 * vbat + 0.2 * dev.battery.volts()
            t_bat = t_prev
        t = clock.sleep_until(0.0)
        periods.append(t - t_prev)
        t_prev = t
    return read_s, write_s, compute_s, periods


def time_binary(dev, args):
    """time_loop's numbers measured by the C runtime's binary (``--time-loop``): its own
    reads, writes and arithmetic, on this brick's devices (the motors stay stopped)."""
    import subprocess

    cfg = os.path.join(os.path.dirname(os.path.abspath(args.out)) or ".", "probe-c.json")
    with open(cfg, "w") as fh:
        fh.write(json.dumps({"left_motor": args.left_motor, "right_motor": args.right_motor,
                             "gyro_port": args.gyro_port}))
    emu = os.environ.get("TWRCTL_BRICK_EXEC", "").split()  # a stand-in brick's CPU only
    res = subprocess.run(emu + [args.runtime_binary, "--config", cfg, "--time-loop",
                          str(args.loops)] + (["--realtime"] if args.realtime else []),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         universal_newlines=True, timeout=600)
    os.remove(cfg)
    for m in dev.motors:  # it reset them: set them up as this probe had them
        m.stop()
    if res.returncode != 0:
        raise Stop("device" if res.returncode == 3 else "error", "the C runtime could not "
                   "time its loop (exit %d): %s" % (res.returncode, res.stderr.strip()[-300:]))
    got = json.loads(res.stdout.strip().splitlines()[-1])
    if args.realtime:
        say("the C runtime's loop timed under %s" % got.get("realtime"))
    return got["read_s"], got["write_s"], got["compute_s"], got["periods"]


def countdown(clock, seconds, what):
    t = clock.now()
    end = t + seconds
    shown = None
    while t < end:
        n = int(math.ceil(end - t))
        if n != shown:
            say("%s in %d" % (what, n))
            shown = n
        t = clock.sleep_until(t + 0.05)
    return t


def spin_motors(dev, clock, args):
    """Wheels lifted: each motor at +duty; its tacho must follow [counts per duty sign]."""
    out = {}
    for m in dev.motors:
        p0 = m.position_deg()
        m.run_direct()
        m.duty(args.spin_duty)
        t = clock.now()
        end = t + args.spin_s
        speeds = []
        while t < end:
            t = clock.sleep_until(t + 0.02)
            speeds.append(m.speed_deg_s())
        moved = m.position_deg() - p0
        m.stop()
        clock.sleep_until(clock.now() + 0.3)  # let it coast down
        if abs(moved) < 20.0:
            raise Stop("calibration", "the %s motor (%s) turned only %.0f deg at %d %% duty: "
                       "is it plugged in, are the wheels lifted and free?"
                       % (m.name, m.address, moved, args.spin_duty))
        sign = 1 if moved > 0 else -1
        if sign * sum(speeds) <= 0:
            raise Stop("calibration", "the %s motor's speed and position disagree" % m.name)
        if sign < 0:  # ev3dev's polarity flips duty and tacho together: it cannot fix this
            raise Stop("calibration", "the %s motor (%s) turned %.0f deg against its +%d %% "
                       "duty: its tacho counts against its drive, which no polarity setting "
                       "can fix (a faulty motor, encoder or cable?)"
                       % (m.name, m.address, moved, args.spin_duty))
        out[m.name] = {"turned_deg": moved, "encoder_sign": sign}
        say("%s motor (%s): +%d %% duty turned it %+.0f deg: its tacho follows the duty"
            % (m.name, m.address, args.spin_duty, moved))
    return out


def watch_tilt(dev, clock, offset, args):
    """The person tilts the robot forward: (gyro sign, {motor: encoder change [deg]}, tilt)."""
    say("put the robot on its wheels on the table and hold it upright; then tilt it "
        "FORWARD (the way it should drive) by about 20 deg, within %g s" % args.tilt_wait)
    t = clock.now()
    end = t + args.tilt_wait
    start = dict((m.name, m.position_deg()) for m in dev.motors)
    angle = 0.0
    while abs(angle) < args.tilt_deg:
        if t > end:
            raise Stop("calibration", "no tilt of %g deg seen within %g s (gyro angle %.1f "
                       "deg): run the probe again and tilt the robot forward"
                       % (args.tilt_deg, args.tilt_wait, angle))
        t1 = clock.sleep_until(t + 0.01)
        angle += (dev.gyro.rate() - offset) * (t1 - t)
        t = t1
    moved = dict((m.name, m.position_deg() - start[m.name]) for m in dev.motors)
    return (1 if angle > 0 else -1), moved, angle


def run(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else argv)
    cfg = twrbalance.check_config({"left_motor": args.left_motor,
                                   "right_motor": args.right_motor,
                                   "gyro_port": args.gyro_port,
                                   "calibration_s": args.calibration_s,
                                   "gyro_drift_tau_s": 0.0})
    for sig in twrbalance.CATCH:
        signal.signal(sig, twrbalance._on_signal)
    lockstep = os.environ.get(twrbalance.LOCKSTEP_ENV)
    dev = clock = None
    rc = 0
    try:
        clock = twrbalance.LockstepClock(lockstep) if lockstep else twrbalance.RealClock()
        dev = twrbalance.Devices(cfg)  # the motors are reset and stopped here
        dev.speed = dev.speed_deg_s
        volts = [dev.battery.volts() for _ in range(10)]
        battery = sum(volts) / len(volts)
        say("battery %.2f V; calibrating the gyro: hold the robot still" % battery)
        offset, spread = twrbalance.calibrate(dev.gyro, clock, cfg)
        est = controller.Estimator(offset)
        runtime = "c" if args.runtime_binary else "python"
        say("timing the loop of the %s runtime (the motors stay off)" % runtime)
        if args.runtime_binary:
            read_s, write_s, compute_s, periods = time_binary(dev, args)
        else:
            read_s, write_s, compute_s, periods = time_loop(dev, clock, est, args)
        period, sd = _mean_sd(periods)
        cut = period + max(5 * sd, 0.005)
        spikes = [p - period for p in periods if p > cut]
        quiet = [p for p in periods if p <= cut]
        period_q, sd_q = _mean_sd(quiet)
        span = sum(periods)
        held_ms = twrbalance.holdable_ms(period_q, args.margin)
        say("loop: %.2f ms (sd %.2f ms, %d spikes); read %.3f ms, write %.3f ms, arithmetic "
            "%.2f ms: the brick holds a %d ms period" % (period_q * 1e3, sd_q * 1e3,
                                                        len(spikes), read_s * 1e3,
                                                        write_s * 1e3, compute_s * 1e3,
                                                        held_ms))
        say("LIFT the robot so that both wheels spin freely")
        countdown(clock, args.lift_wait, "the wheels spin")
        spins = spin_motors(dev, clock, args)
        countdown(clock, args.put_down_wait, "watching for the tilt")
        gyro_sign, moved, angle = watch_tilt(dev, clock, offset, args)
        pol = {}
        for m in dev.motors:
            d = moved[m.name]
            if abs(d) < 0.3 * abs(angle):
                raise Stop("calibration", "the %s wheel turned only %.1f deg against the "
                           "body's %.1f deg tilt: keep the wheels on the table while tilting"
                           % (m.name, d, angle))
            # forward is +pitch; the body turns over the standing wheel, so the wheel
            # relative to the body (what the tacho counts) turns by -pitch when right
            pol[m.name] = "normal" if d < 0 else "inversed"
        say("gyro sign %+d; polarity: left %s, right %s" % (gyro_sign, pol["left"],
                                                              pol["right"]))
        doc = {"schema": "twrctl-timing-profile/1",
               "name": "brick probed %s" % time.strftime("%Y-%m-%d %H:%M:%S"),
               "description": "measured on this brick by probe.py %d (%s runtime; Python %s)"
                              % (PROBE_VERSION, runtime, "%d.%d.%d" % sys.version_info[:3]),
               "sysfs_read_s": read_s, "sysfs_write_s": write_s, "compute_s": compute_s,
               "jitter_sd_s": sd_q,
               "spike_rate_hz": len(spikes) / span if span > 0 else 0.0,
               "spike_s": max(spikes) if spikes else 0.0,
               "reads_per_loop": 5, "writes_per_loop": 2, "speed_reads": 2,
               "margin": args.margin,
               "sources": {"all": "measured by probe.py: %d reads, %d writes, %d loops of "
                                  "arithmetic, %d loops flat out" % (100, 100, 100,
                                                                     args.loops)},
               "brick": {"loop_period_s": period_q, "period_s": held_ms * 1e-3,
                         "battery_v": battery, "gyro_offset_deg_s": offset,
                         "gyro_spread_deg_s": spread, "gyro_sign": gyro_sign,
                         "tilt_deg": angle, "wheel_deg": moved,
                         "left_polarity": pol["left"], "right_polarity": pol["right"],
                         "left_motor": dev.motors[0].address,
                         "right_motor": dev.motors[1].address,
                         "gyro": dev.gyro.address, "spin": spins,
                         "python": "%d.%d.%d" % sys.version_info[:3], "runtime": runtime,
                         "probe_version": PROBE_VERSION}}
        tmp = args.out + ".tmp"
        with open(tmp, "w") as fh:
            fh.write(json.dumps(doc, indent=1, sort_keys=True) + "\n")
        os.replace(tmp, args.out)
        say("brick profile written to %s" % args.out)
    except Stop as exc:
        say("probe: " + exc.message)
        rc = twrbalance.EXIT[exc.reason] if exc.reason in ("device", "config") else 4
        if exc.reason in ("stopped", "error"):
            rc = 1 if exc.reason == "error" else 4
    except Exception as exc:
        say("probe: unexpected error: %s: %s" % (type(exc).__name__, exc))
        rc = 1
    finally:
        twrbalance._STATE["stopping"] = True
        if dev is not None:
            dev.stop()
            dev.close()
        if clock is not None:
            clock.close()
        for sig in twrbalance.CATCH:  # late signals: ignored through the shutdown
            signal.signal(sig, signal.SIG_IGN)
    return rc


if __name__ == "__main__":
    sys.exit(run())
