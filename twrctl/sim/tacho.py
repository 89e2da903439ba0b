"""The EV3 tacho as ev3dev's driver reports it: ``position`` and ``speed`` from encoder edges.

ev3dev-notes.md, "What ``speed`` is" (lego-linux-drivers ``ev3/ev3_pru.c``,
``ev3/legoev3_motor.c``; ev3dev-pru-firmware ``ev3-pru0/main.c``): the PRU
timestamps every encoder edge with a 24 MHz timer; with no edge for 50 ms
the firmware adds an entry with the unchanged count; a 500 Hz timer copies
``position`` and ``speed`` to what sysfs returns, so both are up to 2 ms old;
``speed`` walks back 4, 8, ... 64 entries from the newest until they span at
least 20 ms and divides their counts by their time (counts/s, a whole number),
so it is a 20 ms-or-longer average that decays over about 250 ms after the
wheel stops. Used by the sampled loop (:mod:`twrctl.sim.sampled`) for every
wheel-rate estimator; the robot program reads what this computes.

State: ``st = [entries so far, time of the last move, counts then]`` and a
ring ``ring[0] = times``, ``ring[1] = counts`` of the last :data:`RING` entries.
Counts are the wheel angle relative to the body in encoder counts (a float);
the count is ``floor(a + 0.5)``, an edge where it changes.
"""
from __future__ import annotations

import math

import numpy as np

from ..jit import njit

PRU_HZ = 24e6  # edge timestamps
COPY_S = 0.002  # the 500 Hz copy to sysfs
SPAN_S = 0.020  # speed: the entries walked back must span this long
IDLE_S = 0.050  # no edge for this long: an entry with the unchanged count
RING = 128  # entries kept (the walk needs 65)
REST = 64  # idle entries before the start (the robot was held still)


def new_tacho(t: float = 0.0, a: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A tacho at ``a`` counts, at rest long before ``t`` (the robot was held): idle
    entries every 50 ms up to ``t``."""
    st, ring = np.zeros(3), np.zeros((2, RING))
    tacho_reset(st, ring, t, a)
    return st, ring


@njit(cache=True)
def tacho_reset(st, ring, t, a):
    c = math.floor(a + 0.5)
    for k in range(REST + 1):  # idle entries at t - REST * IDLE_S ... t
        ring[0, k] = t - (REST - k) * IDLE_S
        ring[1, k] = c
    st[0] = REST + 1.0
    st[1] = t
    st[2] = a


@njit(cache=True)
def _push(st, ring, t, c):
    n = int(st[0])
    ring[0, n % RING] = t
    ring[1, n % RING] = c
    st[0] = n + 1


@njit(cache=True)
def _idle_until(st, ring, t):
    last = (int(st[0]) - 1) % RING
    while ring[0, last] + IDLE_S <= t:
        _push(st, ring, ring[0, last] + IDLE_S, ring[1, last])
        last = (int(st[0]) - 1) % RING


@njit(cache=True)
def tacho_move(st, ring, t, a):
    """The wheel moved linearly from the last move to ``a`` counts at time ``t``."""
    t0 = st[1]
    a0 = st[2]
    c0 = math.floor(a0 + 0.5)
    c1 = math.floor(a + 0.5)
    if c1 != c0:
        step = 1.0 if c1 > c0 else -1.0
        c = c0
        while c != c1:
            c += step
            edge = c - 0.5 if step > 0 else c + 0.5  # where the count becomes c
            te = t0 + (edge - a0) / (a - a0) * (t - t0)
            te = math.floor(te * PRU_HZ + 0.5) / PRU_HZ
            _idle_until(st, ring, te)
            _push(st, ring, te, c)
    _idle_until(st, ring, t)
    st[1] = t
    st[2] = a


@njit(cache=True)
def tacho_read(st, ring, t):
    """(position [counts], speed [counts/s]) as sysfs returns them at time ``t``."""
    ts = math.floor(t / COPY_S + 1e-9) * COPY_S  # the last 500 Hz copy
    n = int(st[0])
    oldest = n - RING if n > RING else 0
    j = n - 1
    while j > oldest and ring[0, j % RING] > ts:
        j -= 1
    th = ring[0, j % RING]
    ch = ring[1, j % RING]
    tt, ct = th, ch
    w = 4
    while w <= 64:
        k = j - w if j - w > oldest else oldest
        tt = ring[0, k % RING]
        ct = ring[1, k % RING]
        if th - tt >= SPAN_S or j - oldest <= w:
            break
        w *= 2
    speed = float(int((ch - ct) / (th - tt))) if th > tt else 0.0
    return ch, speed
