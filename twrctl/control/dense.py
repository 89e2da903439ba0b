"""Compiled dense linear algebra of the CARE tracker (small n, no allocation): Cholesky,
LU with partial pivoting, the Lyapunov operator on packed symmetric matrices, cond(P)
of a positive definite P.

Size-generic: the tracker's per-step path uses the same Cholesky body with the size
fixed (:func:`chol_into`, inlined into :mod:`twrctl.control.tracker`'s kernels), the
rare paths (factorising the Lyapunov operator) these functions as they are.
"""
from __future__ import annotations

import numpy as np

from ..jit import njit, stable_names

# fast-math flags as a dict, not a set: a set pickles in per-process hash order, and a
# closure's cache key pickles the options of every dispatcher it calls
FM = {"reassoc": True, "contract": True, "arcp": True}


@njit(error_model="numpy", fastmath=FM, inline="always")
def chol_into(X, Lc, n):
    """Cholesky factorisation of the leading n x n of a symmetric X into Lc; False if X
    is not > 0 (inlined: a caller that passes a constant n gets its loops unrolled)."""
    for j in range(n):
        s = X[j, j]
        for k in range(j):
            s -= Lc[j, k] * Lc[j, k]
        if not (s > 0.0):
            return False
        d = np.sqrt(s)
        Lc[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, n):
            t = X[i, j]
            for k in range(j):
                t -= Lc[i, k] * Lc[j, k]
            Lc[i, j] = t * inv
    return True


@njit(cache=True, error_model="numpy", fastmath=FM)
def chol(X, Lc):
    """Cholesky factorisation of a symmetric X into Lc; False if X is not > 0."""
    return chol_into(X, Lc, X.shape[0])


@njit(cache=True, error_model="numpy", inline="always")
def chol_solve(Lp, v, y):
    """y = P^-1 v = Lp^-T Lp^-1 v for the Cholesky factor Lp of P."""
    n = Lp.shape[0]
    for i in range(n):
        s = v[i]
        for k in range(i):
            s -= Lp[i, k] * y[k]
        y[i] = s / Lp[i, i]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= Lp[k, i] * y[k]
        y[i] = s / Lp[i, i]


@njit(cache=True, error_model="numpy")
def cond_spd(P, Lp, ev):
    """lambda_max / lambda_min of P > 0 (Lp: its Cholesky factor): power iteration on P
    and inverse iteration through Lp, warm-started from the eigenvectors in ``ev[0]``,
    ``ev[1]`` (the last call's), to 1e-13 relative in the Rayleigh quotients."""
    n = P.shape[0]
    y = ev[2]
    res = 1.0
    for which in range(2):
        v = ev[which]
        old = 0.0
        rq = 0.0
        for it in range(500):
            if which == 0:
                for i in range(n):
                    s = 0.0
                    for j in range(n):
                        s += P[i, j] * v[j]
                    y[i] = s
            else:  # y = P^-1 v
                chol_solve(Lp, v, y)
            rq = 0.0
            nrm = 0.0
            for i in range(n):
                rq += v[i] * y[i]
                nrm += y[i] * y[i]
            nrm = np.sqrt(nrm)
            if not (nrm > 0.0 and nrm < np.inf):
                return np.nan
            for i in range(n):
                v[i] = y[i] / nrm
            if abs(rq - old) <= 1e-13 * abs(rq):
                break
            old = rq
        res *= rq  # lambda_max, then 1 / lambda_min
    return res


@njit(cache=True, error_model="numpy", fastmath=FM)
def _pidx(i, j, n):
    if i > j:
        i, j = j, i
    return i * n - (i * (i - 1)) // 2 + (j - i)


@njit(cache=True, error_model="numpy", fastmath=FM)
def lyap_operator(Acl, L):
    """Matrix of X -> Acl'X + X Acl on the packed upper triangle of symmetric X."""
    n = Acl.shape[0]
    L[:, :] = 0.0
    for i in range(n):
        for j in range(i, n):
            e = _pidx(i, j, n)
            for k in range(n):
                L[e, _pidx(k, j, n)] += Acl[k, i]
                L[e, _pidx(i, k, n)] += Acl[k, j]


@njit(cache=True, error_model="numpy", fastmath=FM)
def lu_factor(L, piv):
    """In-place LU with partial pivoting (diagonal stored inverted); False if singular."""
    m = L.shape[0]
    for k in range(m):
        p = k
        big = abs(L[k, k])
        for r in range(k + 1, m):
            v = abs(L[r, k])
            if v > big:
                big = v
                p = r
        if big == 0.0 or not np.isfinite(big):
            return False
        piv[k] = p
        if p != k:
            for c in range(m):
                t = L[k, c]
                L[k, c] = L[p, c]
                L[p, c] = t
        inv = 1.0 / L[k, k]
        L[k, k] = inv  # the diagonal holds 1/U[k, k] for lu_solve
        for r in range(k + 1, m):
            L[r, k] *= inv
            lrk = L[r, k]
            if lrk != 0.0:
                for c in range(k + 1, m):
                    L[r, c] -= lrk * L[k, c]
    return True


@njit(cache=True, error_model="numpy", fastmath=FM)
def lu_solve(L, piv, b):
    m = L.shape[0]
    for k in range(m):
        p = piv[k]
        if p != k:
            t = b[k]
            b[k] = b[p]
            b[p] = t
    for r in range(1, m):
        s = b[r]
        for c in range(r):
            s -= L[r, c] * b[c]
        b[r] = s
    for r in range(m - 1, -1, -1):
        s = b[r]
        for c in range(r + 1, m):
            s -= L[r, c] * b[c]
        b[r] = s * L[r, r]


@njit(cache=True, error_model="numpy", fastmath=FM)
def invert(LU, piv, Linv, col):
    """Linv^T (row f = column f of L^-1) from the LU factors."""
    m = LU.shape[0]
    for f in range(m):
        for e in range(m):
            col[e] = 0.0
        col[f] = 1.0
        lu_solve(LU, piv, col)
        for e in range(m):
            Linv[f, e] = col[e]



stable_names(globals(), "control.dense")
