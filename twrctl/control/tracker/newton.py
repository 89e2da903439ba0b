"""The tracker's Newton corrections, compiled for one size n: the residual of the CARE
(eq. 5.5) on the packed upper triangle, and chord/Newton steps
``P <- P + L^-1(-Res(P))`` with ``L(X) = Acl'X + X Acl`` the Lyapunov operator of the
closed loop ``Acl = A - G P``, factorised once and reused while it still contracts.
"""
from __future__ import annotations

import numpy as np

from ...jit import njit
from ..dense import FM, invert, lu_factor, lyap_operator
from .workspace import M_FACT, M_ITER, M_LU


def sparse_tprod_kernel(n: int):
    """``sparse_tprod(X, P, out)`` for n x n matrices (n fixed: the loops unroll)."""

    @njit(error_model="numpy", fastmath=FM, inline="always")
    def sparse_tprod(X, P, out):
        """out = X'P skipping the zero entries of X (an SDC A(x) and G = B R^-1 B' are
        mostly zeros, in the same places at every step: the branches predict). Returns
        the bit mask of X's nonzero columns (out's nonzero rows)."""
        cols = 0
        for i in range(n):
            for j in range(n):
                out[i, j] = 0.0
        for k in range(n):
            for i in range(n):
                x = X[k, i]
                if x != 0.0:
                    cols |= 1 << i
                    for j in range(n):
                        out[i, j] += x * P[k, j]
        return cols

    return sparse_tprod


def newton_kernels(n: int, sparse_tprod):
    """``(neg_residual, iterate)`` for CAREs of size n (m = n(n+1)/2 packed entries)."""
    m = n * (n + 1) // 2

    @njit(error_model="numpy", fastmath=FM, inline="always")
    def neg_residual(A, G, Q, P, GP, M, rhs):
        """rhs = -Res(P) = -(A'P + PA - P G P + Q) packed (eq. 5.5); GP = G P, M = A'P."""
        sparse_tprod(A, P, M)
        rows = sparse_tprod(G, P, GP)  # G P = G'P (G symmetric)
        e = 0
        for i in range(n):
            for j in range(i, n):
                rhs[e] = -(Q[i, j] + M[i, j] + M[j, i])
                e += 1
        for k in range(n):  # + P G P = sum over G's nonzero rows k of P[:, k] GP[k, :]
            if rows & (1 << k):
                e = 0
                for i in range(n):
                    pik = P[i, k]
                    for j in range(i, n):
                        rhs[e] += pik * GP[k, j]
                        e += 1

    def iterate(A, G, Q, trk, tol, maxit, exact):
        """Newton corrections ``P <- P + L^-1(-Res(P))`` from the P in ``trk.P``.

        The Lyapunov operator of ``A - G P`` is factorised when there is none, when a
        correction contracts by less than 8x (chord steps reuse it), or every step
        (``exact``: Newton-Kleinman). True when the last correction is below ``tol``
        relative to P.
        """
        P, LU, Linv, piv, meta = trk.P, trk.LU, trk.Linv, trk.piv, trk.meta
        GP, M, Acl, rhs, dlt = trk.GP, trk.M, trk.Acl, trk.rhs, trk.dlt
        last = np.inf
        for it in range(maxit):
            meta[M_ITER] += 1
            neg_residual(A, G, Q, P, GP, M, rhs)
            if meta[M_LU] == 0 or exact:
                for i in range(n):
                    for j in range(n):
                        Acl[i, j] = A[i, j] - GP[i, j]
                lyap_operator(Acl, LU)
                if not lu_factor(LU, piv):
                    meta[M_LU] = 0
                    return False
                invert(LU, piv, Linv, dlt)
                meta[M_LU] = 1
                meta[M_FACT] += 1
            for e in range(m):  # correction = L^-1 (-Res), as a dense mat-vec
                dlt[e] = 0.0
            for f in range(m):
                r = rhs[f]
                for e in range(m):
                    dlt[e] += Linv[f, e] * r
            dmax = 0.0
            pmax = 0.0
            e = 0
            for i in range(n):
                for j in range(i, n):
                    v = P[i, j] + dlt[e]
                    P[i, j] = v
                    P[j, i] = v
                    dmax = max(dmax, abs(dlt[e]))
                    pmax = max(pmax, abs(v))
                    e += 1
            if not np.isfinite(dmax):
                return False
            if dmax <= tol * pmax:
                return True
            if dmax > 0.125 * last:  # a stale factorisation that no longer contracts well
                meta[M_LU] = 0
            last = dmax
        return False


    iterate = njit(error_model="numpy", fastmath=FM, inline="always")(iterate)
    return neg_residual, iterate
