"""Continuous algebraic Riccati equation: the scipy reference and a fast tracker.

The CARE ``A'P + PA - P G P + Q = 0`` with ``G = B R^-1 B'`` (eq. 5.5) is
solved at every step of a freezing (SDRE) simulation. Two solvers:

* :func:`care` -- scipy's Schur-based ``solve_continuous_are``, the reference.
* :func:`track` -- compiled Newton-Kleinman continuation for a *sequence* of
  slowly varying CAREs. It starts from the previous steps' solutions
  (quadratic extrapolation), applies chord/Newton corrections
  ``P <- P + L^-1(-Res(P))`` where ``L(X) = Acl'X + X Acl`` is the Lyapunov
  operator of the closed loop ``Acl = A - G P`` (factorised once and reused
  while it still contracts), and stops when the correction is below ``tol``
  relative to P. Acceptance requires Cholesky factorisations of P and of
  ``Q + P G P`` (the latter is implied when Q > 0): then ``Acl'P + P Acl = -(Q + PGP) < 0`` with ``P > 0`` proves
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
M_NHIST, M_LU, M_FACT, M_ITER, M_ROBUST, M_READY, M_CALLS, M_QPD = range(8)
N_META = 8


def new_tracker(n: int, Q=None):
    """Workspace of one tracked CARE of size n (plain arrays, compiled-code friendly).

    Give the weight Q if it is fixed: when it is positive definite the
    stabilising certificate needs one Cholesky test instead of two.
    """
    m = n * (n + 1) // 2
    meta = np.zeros(N_META, dtype=np.int64)
    if Q is not None:
        meta[M_QPD] = int(np.linalg.eigvalsh(0.5 * (Q + Q.T)).min() > 0)
    return (
        np.zeros((4, n, n)),  # P history: [0] current, [1..3] previous steps, newest first
        np.zeros((2, m, m)),  # [0] LU factors of the Lyapunov operator, [1] its inverse^T
        np.zeros(m, dtype=np.int64),  # pivots
        meta,  # counters and flags
        np.zeros((5, n, n)),  # scratch matrices
        np.zeros((2, m)),  # scratch vectors
        np.zeros(2),  # [0]: largest lower bound of cond(P) seen (Cholesky diagonal ratio^2)
    )


@njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract", "arcp"})
def _copy(dst, src):
    n = src.shape[0]
    for i in range(n):
        for j in range(n):
            dst[i, j] = src[i, j]


@njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract", "arcp"})
def _pidx(i, j, n):
    if i > j:
        i, j = j, i
    return i * n - (i * (i - 1)) // 2 + (j - i)


@njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract", "arcp"})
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


@njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract", "arcp"})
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


@njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract", "arcp"})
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


@njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract", "arcp"})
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


@njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract", "arcp"})
def residual(A, G, Q, P, GP, Res, M):
    """Res = A'P + PA - P G P + Q (eq. 5.5); also GP = G P. M is scratch.

    Loops run with the contiguous index innermost and skip the zeros of A and
    G, so the small products vectorise and exploit the plants' sparsity.
    """
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            M[i, j] = 0.0
    for k in range(n):  # M = A'P
        for i in range(n):
            a = A[k, i]
            if a != 0.0:
                for j in range(n):
                    M[i, j] += a * P[k, j]
    _gp(G, P, GP)
    for i in range(n):
        for j in range(n):
            Res[i, j] = Q[i, j] + M[i, j] + M[j, i]
    for k in range(n):  # Res -= P G P, using only the nonzero rows of GP
        nz = False
        for j in range(n):
            if GP[k, j] != 0.0:
                nz = True
                break
        if nz:
            for i in range(n):
                p = P[i, k]
                for j in range(n):
                    Res[i, j] -= p * GP[k, j]


@njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract", "arcp"})
def _gp(G, P, GP):
    """GP = G P, skipping the zeros of G."""
    n = G.shape[0]
    for i in range(n):
        for j in range(n):
            GP[i, j] = 0.0
        for k in range(n):
            g = G[i, k]
            if g != 0.0:
                for j in range(n):
                    GP[i, j] += g * P[k, j]


@njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract", "arcp"})
def _invert(LU, piv, Linv, col):
    """Linv^T (row f = column f of L^-1) from the LU factors."""
    m = LU.shape[0]
    for f in range(m):
        for e in range(m):
            col[e] = 0.0
        col[f] = 1.0
        lu_solve(LU, piv, col)
        for e in range(m):
            Linv[f, e] = col[e]


@njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract", "arcp"}, inline="always")
def track(A, G, Q, trk, tol, maxit):
    """Advance a tracked CARE to the new (A, G, Q); the result is ``trk[0][0]``.

    Returns OK, or NEED_ROBUST when there is no history to start from, the
    corrections do not converge, or the stabilising certificate fails. With
    ``trk[3][M_READY] == 1`` the caller has already placed a robust solution in
    ``trk[0][0]``: it is accepted as is and the history restarts from it.
    """
    Ph, LUs, piv, meta, scr, vec, fst = trk
    LU = LUs[0]
    Linv = LUs[1]
    rhs = vec[0]
    dlt = vec[1]
    n = A.shape[0]
    m = n * (n + 1) // 2
    meta[M_CALLS] += 1
    P = Ph[0]
    if meta[M_READY] == 1:
        meta[M_READY] = 0
        meta[M_ROBUST] += 1
        _copy(Ph[1], P)
        meta[M_NHIST] = 1
        meta[M_LU] = 0
        return OK
    nh = meta[M_NHIST]
    if nh == 0:
        return NEED_ROBUST
    if nh >= 3:  # quadratic extrapolation of the last three solutions
        for i in range(n):
            for j in range(n):
                P[i, j] = 3.0 * (Ph[1, i, j] - Ph[2, i, j]) + Ph[3, i, j]
    elif nh == 2:  # linear
        for i in range(n):
            for j in range(n):
                P[i, j] = 2.0 * Ph[1, i, j] - Ph[2, i, j]
    else:
        _copy(P, Ph[1])
    GP = scr[0]
    Res = scr[1]
    Acl = scr[2]
    last = np.inf
    converged = False
    for it in range(maxit):
        meta[M_ITER] += 1
        residual(A, G, Q, P, GP, Res, scr[4])
        if meta[M_LU] == 0:
            for i in range(n):
                for j in range(n):
                    Acl[i, j] = A[i, j] - GP[i, j]
            lyap_operator(Acl, LU)
            if not lu_factor(LU, piv):
                meta[M_LU] = 0
                break
            _invert(LU, piv, Linv, dlt)
            meta[M_LU] = 1
            meta[M_FACT] += 1
        k = 0
        for i in range(n):
            for j in range(i, n):
                rhs[k] = -Res[i, j]
                k += 1
        for e in range(m):
            dlt[e] = 0.0
        for f in range(m):  # correction = L^-1 (-Res), as a dense mat-vec
            r = rhs[f]
            for e in range(m):
                dlt[e] += Linv[f, e] * r
        dmax = 0.0
        pmax = 0.0
        k = 0
        for i in range(n):
            for j in range(i, n):
                P[i, j] += dlt[k]
                P[j, i] = P[i, j]
                a = abs(dlt[k])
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
    # stabilising certificate. With Q > 0 (meta[M_QPD], checked by the caller)
    # Q + P G P > 0 holds for any P, so only P > 0 needs checking.
    ok = _is_pd(P, scr[4])
    if ok:  # cond(P) >= (max L_ii / min L_ii)^2 for the Cholesky factor L
        Lc = scr[4]
        lo = Lc[0, 0]
        hi = Lc[0, 0]
        for i in range(1, n):
            lo = min(lo, Lc[i, i])
            hi = max(hi, Lc[i, i])
        cnd = (hi / lo) ** 2
        if cnd > fst[0]:
            fst[0] = cnd
    if ok and meta[M_QPD] == 0:
        S = scr[3]
        _gp(G, P, GP)  # at the accepted P
        for i in range(n):  # S = Q + P G P
            for j in range(n):
                S[i, j] = Q[i, j]
        for k in range(n):
            for i in range(n):
                p = P[i, k]
                if p != 0.0:
                    for j in range(n):
                        S[i, j] += p * GP[k, j]
        ok = _is_pd(S, scr[4])
    if not ok:
        meta[M_LU] = 0
        meta[M_NHIST] = 0
        return NEED_ROBUST
    _copy(Ph[3], Ph[2])
    _copy(Ph[2], Ph[1])
    _copy(Ph[1], P)
    if nh < 3:
        meta[M_NHIST] = nh + 1
    return OK
