"""State estimate and control law of the balancing program (pure standard library).

State ``x = [theta, theta_dot, psi, psi_dot, x5]`` in SI as in the thesis
model: mean wheel angle, its rate, pitch, pitch rate and the integral of the
wheel angle. This is the estimate ``twrctl.sim.sampled`` simulates, step for
step: the gyro gives psi_dot, the pitch is its integral over the measured
tick interval; the encoders measure the wheel relative to the body, so
theta = encoder + psi; theta_dot = the motors' tacho ``speed`` (relative to
the body; ev3dev's driver averages it over the last 4 to 64 encoder edges that
span 20 ms: twrctl.sim.tacho) + psi_dot, or (``difference``) theta differenced
over a window of ticks; x5 is the trapezoid integral of theta. The wheels
(encoder zero, x5, the difference history) are zeroed when the motors start
(``restart_wheels``).

Neither estimator is as current as the thesis's gains need (the positive
feedback through K2 on the fast wheel mode, pole near -277 rad/s, must be
cancelled by K4 with a theta_dot as current as psi_dot): studies/wheel-rate.yaml
simulates each on the brick's timing.
"""
import collections
import math

WHEEL_RATES = ("speed", "difference")


def clamp(v, lim):
    return lim if v > lim else (-lim if v < -lim else v)


def voltage(k, x):
    """u = -(K1 x1 + K2 x2 + K3 x3 + K4 x4 + K5 x5) [V] on both motors (u = -K x)."""
    return -(k[0] * x[0] + k[1] * x[1] + k[2] * x[2] + k[3] * x[3] + k[4] * x[4])


def duty(u, vbat):
    """Motor duty cycle [%] for a voltage: PWM% = V * 100 / V_battery (thesis 6.6)."""
    return clamp(u * 100.0 / vbat, 100.0)


class Estimator(object):
    """x from gyro rate, mean encoder angle and tacho speed, with the measured dt.

    ``offset``: the gyro's still reading [deg/s]; ``sign`` maps the gyro axis
    onto the model's pitch; ``pitch0_deg``: the pitch at the first tick (the
    wheels turn with the body, x1 = x3, as the thesis starts its runs);
    ``drift_tau`` [s] (0 = off): while balancing, a second-order observer
    pulls the pitch estimate towards the upright and moves the gyro offset
    by the same evidence (gains 2/tau and 1/tau^2, critically damped), so a
    step d in the gyro's offset gives a pitch error of at most d*tau/e that
    decays; a balancing robot's mean pitch is its balance point (0 in the
    model). ``track`` switches it on (off while the robot is held).
    """

    def __init__(self, offset, pitch0_deg=0.0, sign=1.0, wheel_rate="speed", window=5,
                 drift_tau=0.0):
        if wheel_rate not in WHEEL_RATES:
            raise ValueError("wheel_rate must be one of %s" % ", ".join(WHEEL_RATES))
        self.offset = float(offset)
        self.sign = float(sign)
        self.by_speed = wheel_rate == "speed"
        self.drift_tau = float(drift_tau)
        self.track = False
        self.x = [0.0, 0.0, math.radians(pitch0_deg), 0.0, 0.0]
        self._hist = collections.deque(maxlen=int(window) + 1)
        self._t = None
        self._enc0 = 0.0
        self._zero = True  # the next update takes the encoder zero

    def update(self, t, rate_raw_deg_s, enc_deg, speed_deg_s=0.0):
        """Advance to time t [s]; returns (x, dt)."""
        x = self.x
        rate = math.radians(self.sign * (rate_raw_deg_s - self.offset))
        first = self._t is None
        zero = self._zero
        if zero:  # the wheels' zero (the first tick, and when the motors start)
            self._zero = False
            self._enc0 = enc_deg
            self._hist.clear()
            x[4] = 0.0
        if first:
            dt = 0.0
        else:
            dt = t - self._t
            x[2] += rate * dt  # the pitch, integrated as twrctl.sim.sampled does
            if self.track and self.drift_tau > 0.0:
                tau = self.drift_tau
                e = x[2]
                x[2] -= 2.0 / tau * e * dt
                self.offset += self.sign * math.degrees(e / (tau * tau)) * dt
        self._t = t
        x[3] = rate
        theta = math.radians(enc_deg - self._enc0) + x[2]
        if not zero:
            x[4] += 0.5 * dt * (theta + x[0])  # x5 = integral of theta (trapezoid)
        hist = self._hist
        hist.append((t, theta))
        if self.by_speed:
            x[1] = math.radians(speed_deg_s) + rate
        else:
            t_old, theta_old = hist[0]
            x[1] = (theta - theta_old) / (t - t_old) if t > t_old else 0.0
        x[0] = theta
        return x, dt

    def restart_wheels(self):
        """The motors start now: the next update zeroes the wheels (its encoder reading is
        the zero, so x1 = the pitch: the wheel relative to the body is 0), x5 and the
        difference history; the pitch, the gyro offset and the tick clock go on."""
        self._zero = True
