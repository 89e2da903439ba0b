"""Compiled ``G = B R^-1 B'`` and ``K = R^-1 B' P`` (eq. 5.5, 5.6) of a tracked CARE, chosen
by the shape of B outside compiled code (:func:`gram_gain`): two inputs (the two-wheeled
robot's) with a row of ``B R^-1`` or a column of ``B'P`` in registers, any other shape
by loops over B's nonzero entries (an SDC input matrix is mostly zeros).
"""
from __future__ import annotations

from ..jit import njit, stable_names


@njit(cache=True, error_model="numpy", inline="always")
def _gain_any(Rinv, B, P, K):
    """K = R^-1 B' P, using only the nonzero entries of B (eq. 5.6)."""
    m = K.shape[0]
    n = K.shape[1]
    for a in range(m):
        for j in range(n):
            K[a, j] = 0.0
    for b in range(m):
        for k in range(n):
            bk = B[k, b]
            if bk != 0.0:
                for a in range(m):
                    w = Rinv[a, b] * bk
                    for j in range(n):
                        K[a, j] += w * P[k, j]



@njit(cache=True, error_model="numpy", inline="always")
def _gram_any(B, Rinv, G):
    """G = B R^-1 B' (symmetric), using only the nonzero entries of B."""
    n = B.shape[0]
    m = B.shape[1]
    for i in range(n):
        for j in range(n):
            G[i, j] = 0.0
    for i in range(n):
        for a in range(m):
            bia = B[i, a]
            if bia != 0.0:
                for b in range(m):
                    w = bia * Rinv[a, b]
                    for j in range(i, n):
                        G[i, j] += w * B[j, b]
    for i in range(n):
        for j in range(i + 1, n):
            G[j, i] = G[i, j]



@njit(cache=True, error_model="numpy", inline="always")
def _gram2(B, Rinv, G):
    """G = B R^-1 B' (symmetric) for two inputs: row i of B R^-1 in registers."""
    n = B.shape[0]
    for i in range(n):
        w0 = B[i, 0] * Rinv[0, 0] + B[i, 1] * Rinv[1, 0]
        w1 = B[i, 0] * Rinv[0, 1] + B[i, 1] * Rinv[1, 1]
        for j in range(i, n):
            s = w0 * B[j, 0] + w1 * B[j, 1]
            G[i, j] = s
            G[j, i] = s


@njit(cache=True, error_model="numpy", inline="always")
def _gain2(Rinv, B, P, K):
    """K = R^-1 B' P for two inputs: column j of B'P in registers."""
    n = B.shape[0]
    for j in range(n):
        t0 = 0.0
        t1 = 0.0
        for k in range(n):
            t0 += B[k, 0] * P[k, j]
            t1 += B[k, 1] * P[k, j]
        K[0, j] = Rinv[0, 0] * t0 + Rinv[0, 1] * t1
        K[1, j] = Rinv[1, 0] * t0 + Rinv[1, 1] * t1


def gram_gain(n: int, m: int):
    """(gram, gain) for B of n x m, chosen outside compiled code: two inputs in
    registers, any other shape the generic loops over B's nonzero entries."""
    return (_gram2, _gain2) if m == 2 else (_gram_any, _gain_any)


stable_names(globals(), "control.gain")
