"""Inverted pendulum on a cart (thesis 4.2.1, appendix A.5.3 / A.6.7).

State ``x = [cart position, cart velocity, pendulum angle, angular rate]``
(angle from the upright), input: force on the cart [N]. Nonlinear model
eq. 4.9, SDC form eq. 4.10, linear model eq. 4.12.
"""
from __future__ import annotations

import math

import numpy as np
from ..jit import njit

from .grid import evaluate_grid
from .params import CARTPOLE_PRESETS, CartPoleParams
from .registry import ITERATION, SDC_GAIN, Input, Plant, State, register

N_STATES = 4
N_INPUTS = 1
FORMS = {"SDC": 0}
N_CONST = 4


def constants(p: CartPoleParams) -> np.ndarray:
    return np.array([p.m1, p.m2, p.r, p.g], dtype=float)


@njit(cache=True, error_model="numpy")
def _sinc(x):
    return math.sin(x) / x if x != 0.0 else 1.0


@njit(cache=True, error_model="numpy")
def accel(x3, x4, u, c):
    """(cart acceleration, angular acceleration), eq. 4.9."""
    m1, m2, r, g = c[0], c[1], c[2], c[3]
    s = math.sin(x3)
    co = math.cos(x3)
    den = m1 + m2 * s * s
    xdd = (-m2 * g * s * co + m2 * r * x4 * x4 * s + u) / den
    pdd = ((m1 + m2) * g * s - m2 * r * x4 * x4 * s * co - co * u) / (r * den)
    return xdd, pdd


@njit(cache=True, error_model="numpy")
def f(x, u, c, out):
    xdd, pdd = accel(x[2], x[3], u[0], c)
    out[0] = x[1]
    out[1] = xdd
    out[2] = x[3]
    out[3] = pdd


@njit(cache=True, error_model="numpy", _nrt=False)  # (fills arrays: no runtime)
def sdc(x3, x4, c, form, switch, A, B):
    """A(x), B(x) of eq. 4.10 (the form of Xu's book chapter used by the thesis)."""
    m1, m2, r, g = c[0], c[1], c[2], c[3]
    s = math.sin(x3)
    co = math.cos(x3)
    den = m1 + m2 * s * s
    sc = _sinc(x3)
    A[:, :] = 0.0
    B[:, :] = 0.0
    A[0, 1] = 1.0
    A[2, 3] = 1.0
    A[1, 2] = -m2 * g * co * sc / den
    A[1, 3] = m2 * r * x4 * s / den
    A[3, 2] = (m1 + m2) * g * sc / (r * den)
    A[3, 3] = -m2 * r * x4 * s * co / (r * den)
    B[1, 0] = 1.0 / den
    B[3, 0] = -co / (r * den)


def sdc_matrices(x, c, form: str = "SDC", switch_deg: float = 0.0):
    A = np.zeros((N_STATES, N_STATES))
    B = np.zeros((N_STATES, N_INPUTS))
    sdc(float(x[2]), float(x[3]), c, 0, 0.0, A, B)
    return A, B


@njit(cache=True, error_model="numpy")
def _sdc_grid(x3, x4, c, form, switch, A, B):
    for i in range(x3.shape[0]):
        sdc(x3[i], x4[i], c, form, switch, A[i], B[i])


def sdc_grid(x3, x4, c, form: str = "SDC", switch_deg: float = 0.0):
    """A(x), B(x) over arrays of pitch x3 and rate x4 [rad, rad/s] (compiled loop)."""
    return evaluate_grid(_sdc_grid, N_STATES, N_INPUTS, x3, x4, c, 0, 0.0)


def linearised(c):
    """eq. 4.12: A[1,2] = -m2 g/m1, A[3,2] = (m1+m2) g/(r m1), B = [0, 1/m1, 0, -1/(r m1)]."""
    return sdc_matrices(np.zeros(N_STATES), c)


def dynamics(x, u, c) -> np.ndarray:
    out = np.empty(N_STATES)
    f(np.asarray(x, dtype=float), np.atleast_1d(np.asarray(u, dtype=float)), c, out)
    return out


PLANT = register(Plant(
    name="cartpole", title="inverted pendulum on a cart", short="cart-pole",
    states=(State("cart_position", "m", "x1: cart position"),
            State("cart_velocity", "m/s", "x2: cart velocity"),
            State("pitch", "rad", "x3: pendulum angle from the upright", angle=True),
            State("pitch_rate", "rad/s", "x4: pendulum angular rate", angle=True)),
    inputs=(Input("cart_force", "N", "force on the cart"),),
    f=f, sdc=sdc, sdc_grid=sdc_grid, linearised=linearised,
    params=CartPoleParams, presets=CARTPOLE_PRESETS, default_preset="thesis",
    constants=lambda p, motor=None: constants(p), forms=FORMS, default_form="SDC",
    form_help="the cart-pole has one SDC form (eq. 4.10); use SDC",
    form_labels={"SDC": "SDC eq. 4.10"},
    pitch=2, rate=3, position=0, measured=4,
    capabilities=frozenset({ITERATION, SDC_GAIN}),
    map_defaults={(4, "ctrb"): ((-90, 90), (-3e7, 3e7), None),   # A.6.1
                  (4, "obsv"): ((-90, 90), (-3e8, 3e8), None)},  # A.6.4
    map_help={4: "the thesis's system"},
    panels=(("x1 cart position", "m", 0), ("x3 pendulum angle", "deg", 2),
            ("u commanded force", "N", "u_cmd"), ("x2 cart velocity", "m/s", 1),
            ("x4 angular rate", "deg/s", 3), ("u applied force", "N", "u")),
    input_noun="force", tag="1"))
