"""The compiled tracker of one size n: one call advances a tracked CARE to the new
(A, G, Q) (:func:`track`), from the certificate's and the Newton corrections' kernels
of that size (:mod:`.certificate`, :mod:`.newton`).
"""
from __future__ import annotations

import functools

import numpy as np

from ...jit import njit, stable_name, stable_names
from ..acceptance import RESCUE_MAX_COND
from ..dense import FM
from .certificate import certificate_kernels
from .newton import newton_kernels, sparse_tprod_kernel
from .workspace import (M_CALLS, M_HEAD, M_LU, M_NHIST, M_NO_RESCUE, M_OFFERED, M_READY,
                        M_RESCUE, M_ROBUST, MODE_OFFERED, MODE_RESCUE, MODE_STEP,
                        NEED_ROBUST, OK, READY_OFFERED, READY_TRUSTED, RESCUE_IT, S_COND,
                        S_LB_LAST)

SIZES = (4, 5, 6)  # the CARE sizes the tracker is compiled for (cart-pole/Kalman, TWR, soft)


@functools.lru_cache(maxsize=None)
def tracker(n: int):
    """The compiled tracker for CAREs of size n (made, and compiled, only when a run
    needs that size): ``tracker(n)(A, G, Q, trk, tol, maxit)`` as :func:`track`."""
    return _specialise(n)


def _specialise(n: int):
    """The tracker for CAREs of size n, compiled with n fixed (its small loops unroll).

    Everything on the per-step path is here; factorising the Lyapunov operator (the
    rare path) is size-generic (:mod:`twrctl.control.dense`).
    """
    sparse_tprod = sparse_tprod_kernel(n)
    cert = certificate_kernels(n, sparse_tprod)
    neg_residual, iterate = newton_kernels(n, sparse_tprod)
    cond_bound, certified = cert.cond_bound, cert.certified

    @njit(cache=True, error_model="numpy", fastmath=FM, _nrt=False)
    def track_n(A, G, Q, trk, tol, maxit):
        P, H, meta, fst, Lp = trk.P, trk.H, trk.meta, trk.stat, trk.Lp
        meta[M_CALLS] += 1
        h0 = meta[M_HEAD]
        nh = meta[M_NHIST]
        if meta[M_READY] == READY_TRUSTED:
            meta[M_READY] = 0
            meta[M_ROBUST] += 1
            meta[M_LU] = 0
            nh = 0
            cond_bound(P, Lp, fst)  # (a cond given with the solution is kept in S_COND)
        else:
            if meta[M_READY] == READY_OFFERED:  # a candidate: refined and certified
                meta[M_READY] = 0
                meta[M_LU] = 0
                nh = 0
                mode = MODE_OFFERED
            elif nh == 0:
                return NEED_ROBUST
            else:
                mode = MODE_STEP
                h1 = (h0 + 2) % 3
                h2 = (h0 + 1) % 3
                for i in range(n):  # (the upper triangle, mirrored: P and H are symmetric)
                    for j in range(i, n):
                        if nh >= 3:  # quadratic extrapolation of the last three solutions
                            v = 3.0 * (H[h0, i, j] - H[h1, i, j]) + H[h2, i, j]
                        elif nh == 2:  # linear
                            v = 2.0 * H[h0, i, j] - H[h1, i, j]
                        else:
                            v = H[h0, i, j]
                        P[i, j] = v
                        P[j, i] = v
            # one copy of the iteration and the certificate serves the step (chord
            # steps) and the rare paths (exact Newton-Kleinman, RESCUE_IT steps, the
            # result certified by P's Cholesky factor and well-conditioned, else scipy
            # decides): a candidate, or a rescue from the last accepted solution
            while True:
                exact = mode != MODE_STEP
                if (iterate(A, G, Q, trk, tol, RESCUE_IT if exact else maxit, exact)
                        and certified(G, Q, trk, exact)
                        and (not exact or fst[S_LB_LAST] < RESCUE_MAX_COND)):
                    break
                if mode == MODE_OFFERED:
                    meta[M_NHIST] = 0
                    return NEED_ROBUST
                if mode == MODE_RESCUE or meta[M_NO_RESCUE] == 1:
                    meta[M_LU] = 0
                    meta[M_NHIST] = 0
                    return NEED_ROBUST
                mode = MODE_RESCUE  # from the last accepted solution
                meta[M_RESCUE] += 1
                for i in range(n):
                    for j in range(n):
                        P[i, j] = H[h0, i, j]
                meta[M_LU] = 0
            if mode == MODE_OFFERED:
                meta[M_OFFERED] += 1
            fst[S_COND] = np.nan  # a new solution: its cond(P) is not known yet
        h0 = (h0 + 1) % 3  # the accepted solution becomes the newest of the history
        for i in range(n):
            for j in range(n):
                H[h0, i, j] = P[i, j]
        meta[M_HEAD] = h0
        meta[M_NHIST] = min(nh + 1, 3)
        return OK

    for name, f in (*cert._asdict().items(), ("sparse_tprod", sparse_tprod),
                    ("neg_residual", neg_residual), ("iterate", iterate),
                    ("track_n", track_n)):
        stable_name(f, f"control.tracker.{name}.{n}")
    return track_n


_track4, _track5, _track6 = (tracker(n) for n in SIZES)  # made here, compiled when called


@njit(cache=True, error_model="numpy", inline="always")
def track(A, G, Q, trk, tol, maxit):
    """Advance a tracked CARE to the new (A, G, Q); the result is ``trk.P``.

    Predicts P from the last three solutions (quadratic extrapolation), corrects it
    by chord/Newton steps and certifies it. When that fails, an exact
    Newton-Kleinman rescue from the last accepted solution is tried, certified the
    same way. Returns OK, or NEED_ROBUST when there is no history, or neither
    converges to a certified stabilising solution: it never returns an unverified
    gain. With ``meta[M_READY] == 1`` the caller has placed a robust solution in
    ``trk.P`` (:func:`~twrctl.control.tracker.place`): it is accepted and the history restarts from it.
    Sizes other than :data:`SIZES` always ask for the robust solver.
    """
    n = A.shape[0]
    if n == 5:
        return _track5(A, G, Q, trk, tol, maxit)
    if n == 4:
        return _track4(A, G, Q, trk, tol, maxit)
    if n == 6:
        return _track6(A, G, Q, trk, tol, maxit)
    return NEED_ROBUST


stable_names(globals(), "control.tracker")
