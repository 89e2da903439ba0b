"""Soft input constraint: the 6-state augmented TWR (thesis eq. 6.7-6.18, A.6.11).

An extra state x6 with ``x6_dot = w`` (the new control); the voltage applied to
both motors is ``phi(x6) = Vmax sin(pi x6 / (2 Vmax))`` inside +-Vmax and
+-Vmax outside (the thesis's K5 helper uses ``clamp(x6)`` instead: variant
"clamp"). The augmented SDC pair is

    A_a = [[A5, B5 [phi, phi]' / x6], [0 ... 0]],   B_a = e6,
    Q_a = diag(Q, 2 phi^2 R11),                      R_a = 0.001 (default).
"""
from __future__ import annotations

import math

import numpy as np
from ..jit import njit

TINY = 1.0e-20
PHI_SINE = 0
PHI_CLAMP = 1


@njit(cache=True, error_model="numpy")
def phi(x6, vmax, variant):
    """Applied voltage for the artificial input state x6 (eq. 6.7)."""
    if x6 > vmax:
        return vmax
    if x6 < -vmax:
        return -vmax
    if variant == PHI_CLAMP:
        return x6
    return vmax * math.sin(math.pi * x6 / (2.0 * vmax))


@njit(cache=True, error_model="numpy")
def phi_over_x6(x6, vmax, variant):
    """phi(x6)/x6 with the thesis's 1e-20 for an exact zero (-> pi/2 or 1)."""
    z = x6 if x6 != 0.0 else TINY
    return phi(z, vmax, variant) / z


@njit(cache=True, error_model="numpy")
def augment(A5, B5, x6, vmax, variant, Aa, Ba):
    """Fill the 6x6 A_a and 6x1 B_a from the 5-state A5(x), B5(x) (A.6.11)."""
    Aa[:, :] = 0.0
    Ba[:, :] = 0.0
    r = phi_over_x6(x6, vmax, variant)
    for i in range(5):
        for j in range(5):
            Aa[i, j] = A5[i, j]
        s = 0.0
        for k in range(B5.shape[1]):
            s += B5[i, k]
        Aa[i, 5] = s * r
    Ba[5, 0] = 1.0


def augmented(A5, B5, x6, vmax, variant: str = "sine"):
    """NumPy convenience: (A_a, B_a) for one state."""
    Aa = np.zeros((6, 6))
    Ba = np.zeros((6, 1))
    augment(np.asarray(A5, float), np.asarray(B5, float), float(x6), float(vmax),
            PHI_CLAMP if variant == "clamp" else PHI_SINE, Aa, Ba)
    return Aa, Ba


def augmented_weights(Q5, R11, x6, vmax, variant: str = "sine", Ra: float = 0.001):
    """Q_a = diag(Q, 2 phi^2 R11), R_a (eq. 6.18, A.6.11)."""
    p = phi(float(x6) if x6 != 0 else TINY, float(vmax),
            PHI_CLAMP if variant == "clamp" else PHI_SINE)
    Qa = np.zeros((6, 6))
    Qa[:5, :5] = Q5
    Qa[5, 5] = 2.0 * p * p * R11
    return Qa, np.array([[Ra]])
