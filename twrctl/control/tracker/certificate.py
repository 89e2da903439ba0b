"""The tracker's stabilising certificate, compiled for one size n: proofs that P > 0
(P's Cholesky factor, or Weyl's bound against an anchor proven > 0 with a margin) and
``Q + P G P > 0`` (its Cholesky factor; implied when Q > 0). Together they give
``Acl'P + P Acl = -(Q + PGP) < 0`` with ``P > 0``: the closed loop ``Acl = A - G P`` is
Hurwitz (Lyapunov), so P is the stabilising solution.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ...jit import njit
from ..dense import FM, chol_into, chol_solve
from .workspace import M_QPD, S_LB_LAST, S_LB_MAX, S_MU


class Certificate(NamedTuple):
    """The certificate's kernels for one size (closures with n fixed)."""
    is_pd: object
    cond_bound: object
    new_anchor: object
    positive: object
    qpgp_pd: object
    certified: object


def certificate_kernels(n: int, sparse_tprod) -> Certificate:
    """The certificate's kernels for CAREs of size n (``sparse_tprod``: the size's
    sparse product, :func:`twrctl.control.tracker.newton.sparse_tprod_kernel`)."""

    @njit(error_model="numpy", fastmath=FM, inline="always")
    def is_pd(X, Lc):
        """Cholesky factorisation of a symmetric X into Lc; False if X is not > 0."""
        return chol_into(X, Lc, n)  # (n a constant: the loops unroll)

    @njit(error_model="numpy", fastmath=FM)
    def cond_bound(P, Lc, fst):
        """cond(P) >= (max L_ii / min L_ii)^2 for the Cholesky factor L of P (inf when P
        is not positive definite); kept as the last and the largest seen in ``fst``."""
        cnd = np.inf
        if is_pd(P, Lc):
            lo = Lc[0, 0]
            hi = Lc[0, 0]
            for i in range(1, n):
                lo = min(lo, Lc[i, i])
                hi = max(hi, Lc[i, i])
            cnd = (hi / lo) ** 2
            if cnd > fst[S_LB_MAX]:
                fst[S_LB_MAX] = cnd
        fst[S_LB_LAST] = cnd
        return cnd

    @njit(error_model="numpy", fastmath=FM)
    def new_anchor(P, trk):
        """P > 0 by its Cholesky factor (recording the cond(P) lower bound), then P as the
        new anchor when a shift proves more: with s = 0.7 / |P^-1 v| from one inverse
        iteration step on the last estimate v of lambda_min's eigenvector (|v| = 1, so
        lambda_min <= 1 / |P^-1 v|: s is a guess), a Cholesky factor of P - s I proves
        lambda_min(P) > s (else no anchor, S_MU = 0). False if P is not > 0."""
        Lp, Lc, S, fst, wv, anc = trk.Lp, trk.Lc, trk.S, trk.stat, trk.wv, trk.anc
        fst[S_MU] = 0.0
        if not cond_bound(P, Lp, fst) < np.inf:
            return False
        v = wv[0]
        y = wv[1]
        chol_solve(Lp, v, y)  # y = P^-1 v
        nrm = 0.0
        for i in range(n):
            nrm += y[i] * y[i]
        nrm = np.sqrt(nrm)
        if not (nrm > 0.0 and nrm < np.inf):
            return True
        for i in range(n):
            v[i] = y[i] / nrm
        sh = 0.7 / nrm
        for i in range(n):
            for j in range(n):
                S[i, j] = P[i, j]
            S[i, i] -= sh
        if is_pd(S, Lc):
            for i in range(n):
                for j in range(n):
                    anc[i, j] = P[i, j]
            fst[S_MU] = sh
        return True

    @njit(error_model="numpy", fastmath=FM, inline="always")
    def positive(P, trk):
        """Proof that P > 0. Weyl: lambda_min(P) >= lambda_min(P_a) - |P - P_a|_2 and
        |.|_2 <= |.|_F, so |P - P_a|_F < 0.8 s with lambda_min(P_a) > s proven for the
        anchor P_a (:func:`new_anchor`) proves lambda_min(P) > 0.2 s without factorising
        P (a margin that dwarfs the roundings of the norm). Otherwise P's own Cholesky
        factor decides, and P may become the new anchor."""
        anc = trk.anc
        sh = trk.stat[S_MU]
        d2 = 0.0
        for i in range(n):
            d = P[i, i] - anc[i, i]
            d2 += d * d
            for j in range(i + 1, n):
                d = P[i, j] - anc[i, j]
                d2 += 2.0 * d * d
        if d2 < 0.64 * sh * sh:  # (False for NaN, and without an anchor, sh = 0)
            return True
        return new_anchor(P, trk)

    @njit(error_model="numpy", fastmath=FM, inline="always")
    def qpgp_pd(G, Q, trk):
        """Q + P G P > 0 at ``trk.P`` (implied when Q > 0, meta[M_QPD])."""
        P, GP, S, Lc = trk.P, trk.GP, trk.S, trk.Lc
        if trk.meta[M_QPD] == 1:
            return True
        rows = sparse_tprod(G, P, GP)  # G P = G'P (G symmetric)
        for i in range(n):
            for j in range(n):
                S[i, j] = Q[i, j]
        for k in range(n):
            if rows & (1 << k):
                for i in range(n):
                    pik = P[i, k]
                    for j in range(n):
                        S[i, j] += pik * GP[k, j]
        return is_pd(S, Lc)

    @njit(error_model="numpy", fastmath=FM, inline="always")
    def certified(G, Q, trk, fresh):
        """The stabilising certificate of ``trk.P``: P > 0 and Q + P G P > 0 imply
        ``Acl'P + P Acl < 0``, so Acl = A - G P is Hurwitz. P > 0 by :func:`positive`
        (the per-step path) or, ``fresh``, by P's own Cholesky factor, recording the
        cond(P) lower bound it sees (a rescue, a candidate)."""
        if fresh:
            if not cond_bound(trk.P, trk.Lp, trk.stat) < np.inf:
                return False
        elif not positive(trk.P, trk):
            return False
        return qpgp_pd(G, Q, trk)

    return Certificate(is_pd, cond_bound, new_anchor, positive, qpgp_pd, certified)
