"""The wheel rate: the robot program's estimate equals the sampled loop's on the same edges.

One recorded wheel motion (relative to the body, in encoder counts, every 0.1 ms: a
swing, a stop, a slow creep, a reversal) is fed to the fake brick's tacho
(tests/ev3_fakebrick.Tacho, written from the driver's description) and to the sampled
loop's (twrctl.sim.tacho); what sysfs would return at each 15 ms loop goes into the robot
program's estimator (controller.Estimator, as the brick runs it) and into the sampled
loop's measurement (sampled._measure): the same wheel rate, tick for tick, for each
estimator the robot offers.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from ev3_fakebrick import Tacho

from twrctl.deploy.robot import controller
from twrctl.sim import sampled as S
from twrctl.sim.tacho import new_tacho, tacho_move, tacho_read

DT = 1e-4
PERIOD_STEPS = 150  # 15 ms


def motion(seconds=2.0):
    """Counts against time: a 3 Hz swing of 40 counts, a stop at 0.8 s, a creep at 20
    counts/s from 1.1 s, a fast reversal from 1.6 s."""
    t = np.arange(int(seconds / DT) + 1) * DT
    a = np.where(t < 0.8, 40 * np.sin(2 * math.pi * 3 * t), 40 * math.sin(2 * math.pi * 2.4))
    a = a + np.where(t > 1.1, 20 * (t - 1.1), 0.0)
    a = a - np.where(t > 1.6, 2000 * (t - 1.6) ** 2, 0.0)  # to 1600 counts/s
    return t, a + 0.3


def reads(t, a, fake_cls=Tacho):
    """(position, speed) of both tachos at every loop."""
    fake = fake_cls(0.0, a[0])
    st, ring = new_tacho(0.0, a[0])
    out_f, out_s = [], []
    for i in range(len(t)):
        if i:
            fake.move(t[i], a[i])
            tacho_move(st, ring, t[i], a[i])
        if i % PERIOD_STEPS == 0:
            out_f.append(fake.read(t[i]))
            out_s.append(tacho_read(st, ring, t[i]))
    return np.array(out_f, float), np.array(out_s, float)


def test_the_fake_brick_and_the_sampled_loop_compute_the_drivers_speed_alike():
    t, a = motion()
    f, s = reads(t, a)
    assert np.array_equal(f, s)
    # the driver's speed, not the rate now: it lags and averages; after the stop it decays
    true = np.gradient(a, DT)[::PERIOD_STEPS]
    moving = (t[::PERIOD_STEPS] > 0.05) & (t[::PERIOD_STEPS] < 0.8)
    assert 0.05 < np.abs(f[moving, 1] - true[moving]).mean() / np.abs(true[moving]).mean()
    stop = (t[::PERIOD_STEPS] > 0.8) & (t[::PERIOD_STEPS] < 1.1)
    assert f[stop, 1][0] != 0 and f[stop, 1][-1] == 0  # decays to 0 within 300 ms
    # the position is the last 500 Hz copy: up to 2 ms old
    ticks = np.arange(0, len(t), PERIOD_STEPS)
    copy = (ticks // 20) * 20  # the 2 ms copy before each loop (20 steps of 0.1 ms)
    assert (f[:, 0] == np.floor(a[copy] + 0.5)).mean() > 0.95
    assert (f[:, 0] != np.floor(a[ticks] + 0.5)).sum() > 5  # and not the count now


def test_a_driver_that_always_walks_back_4_edges_is_caught():
    """A deliberately broken copy of the fake's driver (no walk to 20 ms): the comparison
    above fails on it."""
    class Broken(Tacho):
        def read(self, t):
            import ev3_fakebrick as fb
            saved = fb.WALK
            fb.WALK = (4,)
            try:
                return Tacho.read(self, t)
            finally:
                fb.WALK = saved

    t, a = motion()
    f, s = reads(t, a, Broken)
    assert not np.array_equal(f, s)


def _sampled_rates(t, a, mode, window):
    """The sampled loop's x2 at each loop: pitch 0, gyro 0, the tacho fed the motion."""
    q = math.radians(1.0)
    st, ring = new_tacho(0.0, a[0])
    x, xm = np.zeros(5), np.zeros(5)
    cst, hist = np.zeros(S.N_CST), np.zeros((2, window))
    out = []
    for i in range(len(t)):
        if i:
            tacho_move(st, ring, t[i], a[i])
        if i % PERIOD_STEPS == 0:
            S._measure(x, xm, cst, hist, i, DT, 0.0, q, 0.0, 0.0, True, mode, st, ring)
            cst[S.CS_LAST] = i
            cst[S.CS_NTICK] += 1
            out.append(xm[1])
    return np.array(out)


def _robot_rates(t, a, wheel_rate, window):
    """The robot program's x2 at each loop, from what the fake brick's sysfs returns."""
    fake = Tacho(0.0, a[0])
    est = controller.Estimator(0.0, 0.0, 1, wheel_rate, window, 0.0)
    out = []
    for i in range(len(t)):
        if i:
            fake.move(t[i], a[i])
        if i % PERIOD_STEPS == 0:
            pos, speed = fake.read(t[i])  # counts, counts/s: 360 a turn = degrees
            x, _ = est.update(t[i], 0.0, float(pos), float(speed))
            out.append(x[1])
    return np.array(out)


@pytest.mark.parametrize("wheel_rate,window", [("speed", 5), ("difference", 1),
                                               ("difference", 2), ("difference", 5)])
def test_the_robot_and_the_sampled_loop_estimate_the_same_wheel_rate(wheel_rate, window):
    t, a = motion()
    mode = S._RATE[wheel_rate]
    sim = _sampled_rates(t, a, mode, window)
    robot = _robot_rates(t, a, wheel_rate, window)
    assert np.abs(sim - robot).max() < 1e-9, np.abs(sim - robot).max()
    assert np.abs(robot).max() > 1.0  # it moved


def test_a_robot_estimator_that_differences_without_the_time_is_caught():
    """A broken copy of the robot's estimator (counts per tick, not per second)."""
    t, a = motion()
    est = controller.Estimator(0.0, 0.0, 1, "difference", 2, 0.0)
    fake = Tacho(0.0, a[0])
    sim = _sampled_rates(t, a, S._RATE["difference"], 2)
    got = []
    for i in range(len(t)):
        if i:
            fake.move(t[i], a[i])
        if i % PERIOD_STEPS == 0:
            pos, _ = fake.read(t[i])
            x, _ = est.update(t[i], 0.0, float(pos), 0.0)
            h = est._hist
            got.append((h[-1][1] - h[0][1]) / max(1, len(h) - 1))  # per tick: broken
    assert np.abs(sim - np.array(got)).max() > 1.0
