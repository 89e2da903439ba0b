"""A third plant, defined in this one file: a pendulum on a fixed pivot, torque input.

    m l^2 th'' = m g l sin(th) - b th' + tau        (th from the upright, tau in N m)

State ``x = [th, th']`` (rad, rad/s; shown in degrees), input ``u = [tau]``. The SDC
form is A(x) = [[0, 1], [g sinc(th) / l, -b / (m l^2)]], B = [0, 1 / (m l^2)]' with
sinc(th) = sin(th)/th -> 1 at 0, so A(0) is the linearisation. Registered with the
plant registry on import: ``TWRCTL_PLANTS=plants.pivot_pendulum`` (with ``tests/`` on
the Python path) or ``TWRCTL_PLANTS=tests/plants/pivot_pendulum.py``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from twrctl.models.grid import evaluate_grid
from twrctl.models.registry import Input, Plant, State, register


@dataclass(frozen=True)
class PivotParams:
    m: float = 0.5  # bob mass [kg]
    l: float = 0.3  # rod length [m]
    b: float = 0.02  # pivot friction [N m s/rad]
    g: float = 9.81  # gravity [m/s^2]


def constants(p: PivotParams, motor=None) -> np.ndarray:
    return np.array([p.m, p.l, p.b, p.g], dtype=float)


@njit(cache=True, error_model="numpy")
def f(x, u, c, out):
    m, l, b, g = c[0], c[1], c[2], c[3]
    out[0] = x[1]
    out[1] = (m * g * l * math.sin(x[0]) - b * x[1] + u[0]) / (m * l * l)


@njit(cache=True, error_model="numpy")
def sdc(th, thd, c, form, switch, A, B):
    m, l, b, g = c[0], c[1], c[2], c[3]
    sinc = math.sin(th) / th if th != 0.0 else 1.0
    A[0, 0] = 0.0
    A[0, 1] = 1.0
    A[1, 0] = g * sinc / l
    A[1, 1] = -b / (m * l * l)
    B[0, 0] = 0.0
    B[1, 0] = 1.0 / (m * l * l)


@njit(cache=True, error_model="numpy")
def _sdc_grid(th, thd, c, form, switch, A, B):
    for i in range(th.shape[0]):
        sdc(th[i], thd[i], c, form, switch, A[i], B[i])


def sdc_grid(th, thd, c, form="SDC", switch_deg=0.0):
    return evaluate_grid(_sdc_grid, 2, 1, th, thd, c, 0, 0.0)


def linearised(c):
    m, l, b, g = c
    return (np.array([[0.0, 1.0], [g / l, -b / (m * l * l)]]),
            np.array([[0.0], [1.0 / (m * l * l)]]))


PLANT = register(Plant(
    name="pivot", title="pendulum on a fixed pivot", short="pivot pendulum",
    states=(State("angle", "rad", "x1: pendulum angle from the upright", angle=True),
            State("rate", "rad/s", "x2: pendulum angular rate", angle=True)),
    inputs=(Input("torque", "N m", "torque at the pivot"),),
    f=f, sdc=sdc, sdc_grid=sdc_grid, linearised=linearised,
    params=PivotParams, presets={"default": PivotParams()}, default_preset="default",
    constants=constants, pitch=0, rate=1, position=None, measured=2,
    may_be_zero=frozenset({"b"}),
    map_defaults={(2, "ctrb"): ((-90, 90), (-500, 500), None),
                  (2, "obsv"): ((-90, 90), (-500, 500), None)},
    table_grid=((-30.0, 30.0, 2.0), (-100.0, 100.0, 10.0)),
    input_noun="torque"))
