"""ev3dev sysfs devices for the balancing program (pure standard library, Python 3.5).

Devices are found under ``$TWRCTL_SYSFS_ROOT`` (default ``/sys/class``) by
their ``address`` and ``driver_name``, never by the ``motorN``/``sensorN``
index, which depends on plug-in order. Hot attributes stay open: sensors are
read with seek + read, duty cycles written with seek + truncate + write.
"""
import glob
import os
import sys

ROOT_ENV = "TWRCTL_SYSFS_ROOT"
DEFAULT_ROOT = "/sys/class"
LARGE_MOTOR = "lego-ev3-l-motor"
GYRO = "lego-ev3-gyro"
GYRO_RATE = "GYRO-RATE"


class DeviceError(Exception):
    """A device is missing or not usable; the message says what was found instead."""


def sysfs_root():
    return os.environ.get(ROOT_ENV, DEFAULT_ROOT)


def read_attr(path):
    with open(path, "r") as fh:
        return fh.read().strip()


def write_attr(path, value):
    with open(path, "w") as fh:
        fh.write(value)


class IntReader(object):
    """An attribute kept open and re-read from offset 0 (one read per call)."""

    def __init__(self, path):
        self.path = path
        self._fh = open(path, "rb", 0)

    def read(self):
        self._fh.seek(0)
        return int(self._fh.read(64))

    def close(self):
        self._fh.close()


class Writer(object):
    """An attribute kept open for writing; skips writes that repeat the last value."""

    def __init__(self, path):
        self.path = path
        self._fh = open(path, "wb", 0)
        self._last = None

    def write(self, text):
        if text == self._last:
            return
        data = text.encode("ascii")
        self._fh.seek(0)
        self._fh.truncate(0)
        self._fh.write(data)
        self._last = text

    def close(self):
        self._fh.close()


def _devices(kind):
    """[(path, address, driver_name)] of a sysfs class, sorted by address."""
    out = []
    for path in glob.glob(os.path.join(sysfs_root(), kind, "*")):
        try:
            out.append((path, read_attr(os.path.join(path, "address")),
                        read_attr(os.path.join(path, "driver_name"))))
        except (IOError, OSError):
            continue  # a device unplugged while we scan
    return sorted(out, key=lambda d: d[1])


def port_matches(address, port):
    """``outA`` matches ``ev3-ports:outA``; a full address must match exactly."""
    return address == port or (":" not in port and address.split(":")[-1] == port)


def _listing(devs):
    return ", ".join("%s on %s" % (d[2], d[1]) for d in devs) or "none"


def find(kind, driver, port, what):
    """The one device of ``driver`` at ``port`` (None = the only one of that driver)."""
    devs = _devices(kind)
    cands = [d for d in devs if d[2] == driver]
    if port is not None:
        at = [d for d in devs if port_matches(d[1], port)]
        if at and at[0][2] != driver:
            raise DeviceError("%s: expected %s on %s, found %s there (all: %s)"
                              % (what, driver, port, at[0][2], _listing(devs)))
        cands = [d for d in cands if port_matches(d[1], port)]
    if not cands:
        where = " on " + port if port else ""
        raise DeviceError("%s: no %s found%s in %s (found: %s)"
                          % (what, driver, where, os.path.join(sysfs_root(), kind),
                             _listing(devs)))
    if len(cands) > 1:
        raise DeviceError("%s: %d devices of %s (%s); say which port to use"
                          % (what, len(cands), driver, _listing(cands)))
    return cands[0][0]


class Motor(object):
    """A tacho motor driven with ``run-direct`` and a duty cycle in percent."""

    def __init__(self, path, name):
        self.path = path
        self.name = name
        self.address = read_attr(os.path.join(path, "address"))
        self.count_per_rot = int(read_attr(os.path.join(path, "count_per_rot")))
        self._cmd = os.path.join(path, "command")
        self._pos = self._speed = self._duty = None

    def setup(self, polarity, stop_action):
        """Reset (whatever a crashed run left: run-direct at its last duty), then set up."""
        write_attr(self._cmd, "reset")
        write_attr(os.path.join(self.path, "polarity"), polarity)
        write_attr(os.path.join(self.path, "stop_action"), stop_action)
        self._pos = IntReader(os.path.join(self.path, "position"))
        self._speed = IntReader(os.path.join(self.path, "speed"))
        self._duty = Writer(os.path.join(self.path, "duty_cycle_sp"))
        self._duty.write("0")
        write_attr(self._cmd, "stop")

    def position_deg(self):
        return self._pos.read() * 360.0 / self.count_per_rot

    def speed_deg_s(self):
        """Tacho speed relative to the body (the driver's estimate, counts/s)."""
        return self._speed.read() * 360.0 / self.count_per_rot

    def run_direct(self):
        self._duty.write("0")
        write_attr(self._cmd, "run-direct")

    def duty(self, percent, force=False):
        if force:
            self._duty._last = None
        self._duty.write(str(int(round(percent))))

    def stop(self):
        """Zero the duty cycle and send ``stop``; safe to call at any time."""
        errors = []
        if self._duty is not None:
            try:
                self._duty._last = None
                self._duty.write("0")
            except Exception as exc:  # keep going: the stop command matters most
                errors.append(exc)
        try:
            write_attr(self._cmd, "stop")
        except Exception as exc:
            errors.append(exc)
        return errors

    def close(self):
        for f in (self._pos, self._speed, self._duty):
            if f is not None:
                f.close()


class Gyro(object):
    """The EV3 gyro in rate mode; ``rate()`` in deg/s (raw, offset not removed)."""

    def __init__(self, path):
        self.path = path
        self.address = read_attr(os.path.join(path, "address"))
        modes = read_attr(os.path.join(path, "modes")).split()
        if GYRO_RATE not in modes:
            raise DeviceError("gyro on %s offers modes %s, not %s"
                              % (self.address, " ".join(modes), GYRO_RATE))
        mode_path = os.path.join(path, "mode")
        if read_attr(mode_path) != GYRO_RATE:
            write_attr(mode_path, GYRO_RATE)  # slow on UART sensors: once, before the loop
        self.scale = 10.0 ** -int(read_attr(os.path.join(path, "decimals")))
        self._value = IntReader(os.path.join(path, "value0"))

    def rate(self):
        return self._value.read() * self.scale

    def close(self):
        self._value.close()


class Battery(object):
    """The brick's battery; ``volts()`` from ``voltage_now`` (microvolts)."""

    def __init__(self):
        base = os.path.join(sysfs_root(), "power_supply")
        found = []
        for path in sorted(glob.glob(os.path.join(base, "*"))):
            try:
                kind = read_attr(os.path.join(path, "type"))
            except (IOError, OSError):
                kind = "?"
            found.append("%s (%s)" % (os.path.basename(path), kind))
            if kind == "Battery" and os.path.exists(os.path.join(path, "voltage_now")):
                self.path = path
                self._v = IntReader(os.path.join(path, "voltage_now"))
                return
        raise DeviceError("battery: no power supply of type Battery with voltage_now in %s "
                          "(found: %s)" % (base, ", ".join(found) or "none"))

    def volts(self):
        return self._v.read() * 1e-6

    def close(self):
        self._v.close()


class Stopper(object):
    """Its own handles on the motors' duty and command files, for a watchdog thread."""

    def __init__(self, motors):
        self._files = [(open(os.path.join(m.path, "duty_cycle_sp"), "wb", 0),
                        open(os.path.join(m.path, "command"), "wb", 0)) for m in motors]

    def stop(self):
        errors = []
        for duty, cmd in self._files:
            for fh, text in ((duty, b"0"), (cmd, b"stop")):
                try:
                    fh.seek(0)
                    fh.truncate(0)
                    fh.write(text)
                except Exception as exc:
                    errors.append(exc)
        return errors

    def close(self):
        for pair in self._files:
            for fh in pair:
                fh.close()


class Cue(object):
    """What the person holding the robot sees and hears: the brick's LEDs and ``beep``.

    LEDs are ``leds/*:green:*`` and ``leds/*:red:*`` (ev3dev stretch names
    ``led0:green:brick-status`` ...; the Linux LED class: ``brightness`` up to
    ``max_brightness``, ``trigger`` ``none`` or ``timer`` with ``delay_on`` /
    ``delay_off`` [ms] to blink); the tone is ev3dev's ``beep`` (on PATH). A
    program started with ``brickrun -r`` has no screen of its own (brickrun
    clears the console; its output goes to SSH), so the state is shown by the
    LEDs and said by tones (STATES). Every step is best effort: a missing LED
    or speaker never stops the program.
    """

    COLOURS = {"off": (0, 0), "green": (1, 0), "red": (0, 1), "amber": (1, 1)}
    # state: (LED colour, blink, tone Hz, tone ms); "fault" repeats its tone exit-code times
    STATES = {"calibrating": ("red", False, 440, 100), "waiting": ("amber", False, 660, 150),
              "countdown": ("amber", False, 880, 60), "balancing": ("green", False, 1320, 200),
              "ended": ("off", False, 660, 100), "fault": ("red", True, 220, 150)}
    BLINK_MS = 250

    def __init__(self, say):
        self.say = say
        self.leds = {"green": [], "red": []}
        for path in sorted(glob.glob(os.path.join(sysfs_root(), "leds", "*"))):
            name = os.path.basename(path)
            for colour in ("green", "red"):
                if ":%s:" % colour in name and os.path.exists(os.path.join(path, "brightness")):
                    self.leds[colour].append(path)
        self.beeper = _which("beep")

    def state(self, name, code=0):
        """Show a state of STATES (``code``: the exit code a fault's tones count)."""
        colour, blink, hz, ms = self.STATES[name]
        self.led(colour, blink)
        if name == "fault":
            self.tone(hz, ms, repeat=max(1, int(code)))
        else:
            self.tone(hz, ms)

    def led(self, colour, blink=False):
        g, r = self.COLOURS[colour]
        for paths, on in ((self.leds["green"], g), (self.leds["red"], r)):
            for p in paths:
                try:
                    _led(p, on, blink and on, self.BLINK_MS)
                except (IOError, OSError):
                    pass

    def tone(self, hz=880, ms=80, repeat=1):
        if self.beeper is None:
            return
        import subprocess
        argv = [self.beeper, "-f", str(int(hz)), "-l", str(int(ms))]
        if repeat > 1:
            argv += ["-r", str(int(repeat)), "-d", str(int(ms))]
        try:
            subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             stdin=subprocess.DEVNULL)
        except OSError:
            self.beeper = None

    def show(self, msg):
        """A line for the person at the computer (stdout: SSH with ``brickrun -r``)."""
        try:
            sys.stdout.write(msg + "\n")
            sys.stdout.flush()
        except (IOError, OSError):
            pass


def _led(path, on, blink, ms):
    """One LED on (its max_brightness) or off; blinking by the timer trigger."""
    mx_path = os.path.join(path, "max_brightness")
    mx = read_attr(mx_path) if os.path.exists(mx_path) else "255"
    trig = os.path.join(path, "trigger")
    if os.path.exists(trig):
        write_attr(trig, "timer" if blink else "none")
        if blink:
            for name in ("delay_on", "delay_off"):
                if os.path.exists(os.path.join(path, name)):
                    write_attr(os.path.join(path, name), str(int(ms)))
    write_attr(os.path.join(path, "brightness"), mx if on else "0")


def _which(name):
    for d in os.environ.get("PATH", "").split(os.pathsep) + ["/usr/bin", "/bin"]:
        p = os.path.join(d, name)
        if d and os.path.isfile(p) and os.access(p, os.X_OK):
            return p
    return None
