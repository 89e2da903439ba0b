"""Inverted pendulum on a cart (thesis 4.2.1, appendix A.5.3 / A.6.7).

State ``x = [cart position, cart velocity, pendulum angle, angular rate]``
(angle from the upright), input: force on the cart [N]. Nonlinear model
eq. 4.9, SDC form eq. 4.10, linear model eq. 4.12.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .grid import evaluate_grid
from .params import CartPoleParams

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


@njit(cache=True, error_model="numpy")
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
