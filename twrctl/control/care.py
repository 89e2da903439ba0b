"""Continuous algebraic Riccati equation: the scipy reference and a fast tracker.

The CARE ``A'P + PA - P G P + Q = 0`` with ``G = B R^-1 B'`` (eq. 5.5) is
solved at every step of a freezing (SDRE) simulation. Two solvers:

* :func:`care` -- scipy's Schur-based ``solve_continuous_are``, the reference.
* :func:`track` -- compiled Newton-Kleinman continuation for a *sequence* of
  slowly varying CAREs. It starts from the previous steps' solutions
  (linear extrapolation), applies chord/Newton corrections
  ``P <- P + L^-1(-Res(P))`` where ``L(X) = Acl'X + X Acl`` is the Lyapunov
  operator of the closed loop ``Acl = A - G P`` (factorised once and reused
  while it still contracts), and stops when the correction is below ``tol``
  relative to P. Acceptance requires Cholesky factorisations of P and of
  ``Q + P G P``: then ``Acl'P + P Acl = -(Q + PGP) < 0`` with ``P > 0`` proves
  the closed loop Hurwitz, so the answer is the stabilising solution. Anything
  else returns a status asking the caller for the robust solver; it never
  returns an unverified gain.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg
from numba import njit


class CareError(RuntimeError):
    """The CARE has no stabilising solution (or the solver failed)."""


def care(A, B, Q, R) -> np.ndarray:
    """Stabilising solution P of the CARE (scipy reference, eq. 5.5)."""
    try:
        P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise CareError(str(exc)) from exc
    if not np.all(np.isfinite(P)):
        raise CareError("non-finite Riccati solution")
    return P


def lqr(A, B, Q, R):
    """Continuous LQR: ``K = R^-1 B' P`` with P the stabilising CARE solution.

    Returns ``(K, P)`` for the control law ``u = -K x`` (MATLAB/python-control
    convention).
    """
    P = care(A, B, Q, R)
    K = np.linalg.solve(np.atleast_2d(R), B.T @ P)
    return K, P


# ---------------------------------------------------------------- compiled core

OK = 0
NEED_ROBUST = 1

# meta fields of a tracker
M_NHIST, M_LU, M_FACT, M_ITER, M_ROBUST, M_READY, M_CALLS = range(7)
N_META = 7


def new_tracker(n: int):
    """Workspace of one tracked CARE of size n (plain arrays, compiled-code friendly)."""
    m = n * (n + 1) // 2
    return (
        np.zeros((3, n, n)),  # P history: [0] current, [1] previous, [2] before
        np.zeros((m, m)),  # LU factors of the Lyapunov operator
        np.zeros(m, dtype=np.int64),  # pivots
        np.zeros(N_META, dtype=np.int64),  # counters and flags
        np.zeros((5, n, n)),  # scratch matrices
        np.zeros(m),  # scratch vector
    )


@njit(cache=True)
def _pidx(i, j, n):
    if i > j:
        i, j = j, i
    return i * n - (i * (i - 1)) // 2 + (j - i)


@njit(cache=True)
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


@njit(cache=True)
def lu_factor(L, piv):
    """In-place LU with partial pivoting; returns False if singular."""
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
        for r in range(k + 1, m):
            L[r, k] *= inv
            lrk = L[r, k]
            if lrk != 0.0:
                for c in range(k + 1, m):
                    L[r, c] -= lrk * L[k, c]
    return True


@njit(cache=True)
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
        b[r] = s / L[r, r]


@njit(cache=True)
def _is_pd(S, Lc):
    """Cholesky test of a symmetric matrix; Lc is scratch of the same shape."""
    n = S.shape[0]
    for j in range(n):
        s = S[j, j]
        for k in range(j):
            s -= Lc[j, k] * Lc[j, k]
        if not (s > 0.0):
            return False
        Lc[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            t = S[i, j]
            for k in range(j):
                t -= Lc[i, k] * Lc[j, k]
            Lc[i, j] = t / Lc[j, j]
    return True


@njit(cache=True)
def residual(A, G, Q, P, GP, Res):
    """Res = A'P + PA - P G P + Q; also leaves GP = G P."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += G[i, k] * P[k, j]
            GP[i, j] = s
    for i in range(n):
        for j in range(i, n):
            s = Q[i, j]
            for k in range(n):
                s += A[k, i] * P[k, j] + P[i, k] * A[k, j] - P[i, k] * GP[k, j]
            Res[i, j] = s
            Res[j, i] = s


@njit(cache=True)
def track(A, G, Q, trk, tol, maxit):
    """Advance a tracked CARE to the new (A, G, Q); the result is ``trk[0][0]``.

    Returns OK, or NEED_ROBUST when there is no history to start from, the
    corrections do not converge, or the stabilising certificate fails. With
    ``trk[3][M_READY] == 1`` the caller has already placed a robust solution in
    ``trk[0][0]``: it is accepted as is and the history restarts from it.
    """
    Ph, LU, piv, meta, scr, rhs = trk
    n = A.shape[0]
    m = n * (n + 1) // 2
    meta[M_CALLS] += 1
    P = Ph[0]
    if meta[M_READY] == 1:
        meta[M_READY] = 0
        meta[M_ROBUST] += 1
        Ph[2, :, :] = P
        Ph[1, :, :] = P
        meta[M_NHIST] = 1
        meta[M_LU] = 0
        return OK
    nh = meta[M_NHIST]
    if nh == 0:
        return NEED_ROBUST
    if nh >= 2:
        for i in range(n):
            for j in range(n):
                P[i, j] = 2.0 * Ph[1, i, j] - Ph[2, i, j]
    else:
        P[:, :] = Ph[1]
    GP = scr[0]
    Res = scr[1]
    Acl = scr[2]
    last = np.inf
    converged = False
    for it in range(maxit):
        meta[M_ITER] += 1
        residual(A, G, Q, P, GP, Res)
        if meta[M_LU] == 0:
            for i in range(n):
                for j in range(n):
                    Acl[i, j] = A[i, j] - GP[i, j]
            lyap_operator(Acl, LU)
            if not lu_factor(LU, piv):
                meta[M_LU] = 0
                break
            meta[M_LU] = 1
            meta[M_FACT] += 1
        k = 0
        for i in range(n):
            for j in range(i, n):
                rhs[k] = -Res[i, j]
                k += 1
        lu_solve(LU, piv, rhs)
        dmax = 0.0
        pmax = 0.0
        k = 0
        for i in range(n):
            for j in range(i, n):
                P[i, j] += rhs[k]
                P[j, i] = P[i, j]
                a = abs(rhs[k])
                if a > dmax:
                    dmax = a
                b = abs(P[i, j])
                if b > pmax:
                    pmax = b
                k += 1
        if not np.isfinite(dmax):
            break
        if dmax <= tol * pmax:
            converged = True
            break
        # a stale factorisation that no longer contracts well is refreshed
        if dmax > 0.125 * last:
            meta[M_LU] = 0
        last = dmax
    if not converged:
        meta[M_LU] = 0
        meta[M_NHIST] = 0
        return NEED_ROBUST
    # stabilising certificate: P > 0 and Q + P G P > 0  =>  Acl Hurwitz
    S = scr[3]
    residual(A, G, Q, P, GP, Res)
    for i in range(n):
        for j in range(n):
            s = Q[i, j]
            for k in range(n):
                s += P[i, k] * GP[k, j]
            S[i, j] = s
    for i in range(n):
        for j in range(i + 1, n):
            v = 0.5 * (S[i, j] + S[j, i])
            S[i, j] = v
            S[j, i] = v
    if not (_is_pd(P, scr[4]) and _is_pd(S, scr[4])):
        meta[M_LU] = 0
        meta[M_NHIST] = 0
        return NEED_ROBUST
    Ph[2, :, :] = Ph[1]
    Ph[1, :, :] = P
    if nh < 2:
        meta[M_NHIST] = nh + 1
    return OK
