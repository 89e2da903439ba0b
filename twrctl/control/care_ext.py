"""The CARE in extended precision, for the steps double precision cannot decide.

Near the soft constraint's limit the stabilising solution of
``A'P + PA - P G P + Q = 0`` (eq. 5.5) has cond(P) beyond 1e16: in double
precision its smallest eigenvalues are below the rounding of its largest, so no
double certificate (a Cholesky factorisation of P) can succeed and scipy's
solver returns rounding noise or fails. The gain ``K = R^-1 B' P`` is still well
determined; what is missing is precision to *decide* and *certify* the solution.

:func:`solve` does that in mixed precision: Newton corrections
``P <- P + L^-1(-Res(P))`` with the residual ``Res(P)`` evaluated in mpmath at
``dps`` digits and the Lyapunov operator ``L(X) = Acl'X + X Acl`` of the closed
loop factorised in double (iterative refinement: each correction removes the
error up to cond(L) eps, so P converges to the working precision). The
solution is accepted only with a certificate computed in the same precision:
Cholesky factorisations of P and of ``-(Acl'P + P Acl)``, which prove the
closed loop Hurwitz (Lyapunov), so it is the stabilising solution. cond(P) is
then the true one, ``lambda_max / lambda_min`` of the certified P.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mpmath
import numpy as np
import scipy.linalg

from .care import lyap_operator

DPS = 60  # working digits: covers cond(P) up to ~1e40 with 20 digits to spare
MAXIT = 40
_CTX = mpmath.MPContext()  # its own context: the global mpmath.mp is left alone


@dataclass
class ExtendedSolution:
    """A certified stabilising solution found in extended precision."""

    P: np.ndarray  # rounded to double (what the gain is computed from)
    P_mp: object  # the solution at working precision (warm start of the next step)
    cond: float  # cond(P) = lambda_max / lambda_min of the certified solution
    iterations: int
    dps: int


def _mp(ctx, X) -> list:
    """A double matrix as rows of exact mpf values."""
    return [[ctx.mpf(float(v)) for v in row] for row in np.atleast_2d(X)]


def _sparse_cols(X, n) -> list:
    """Column j of X as its nonzero (row, value) pairs (A(x) and G are mostly zeros)."""
    return [[(k, X[k][j]) for k in range(n) if X[k][j] != 0] for j in range(n)]


def _residual(ctx, Acols, Gcols, Q, P, n):
    """Res(P) = A'P + PA - P G P + Q (eq. 5.5), its upper triangle, and G P."""
    GP = [[ctx.fsum(g * P[k][j] for k, g in Gcols[i]) if Gcols[i] else ctx.zero
           for j in range(n)] for i in range(n)]  # (G symmetric: column i = row i)
    AtP = [[ctx.fsum(a * P[k][j] for k, a in Acols[i]) if Acols[i] else ctx.zero
            for j in range(n)] for i in range(n)]
    res = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(i, n):
            v = Q[i][j] + AtP[i][j] + AtP[j][i] - ctx.fdot(P[i], [GP[k][j] for k in range(n)])
            res[i][j] = res[j][i] = v
    return res, GP


def _chol(ctx, X, n):
    """Cholesky factor (rows) of symmetric X, or None unless X > 0."""
    L = [[ctx.zero] * n for _ in range(n)]
    for j in range(n):
        s = X[j][j] - ctx.fdot(L[j][:j], L[j][:j])
        if not s > 0:
            return None
        d = ctx.sqrt(s)
        L[j][j] = d
        for i in range(j + 1, n):
            L[i][j] = (X[i][j] - ctx.fdot(L[i][:j], L[j][:j])) / d
    return L


def _lambda_min(ctx, L, n, v0) -> object:
    """Smallest eigenvalue of L L' by inverse iteration (Rayleigh quotient to 1e-10)."""
    v = [ctx.mpf(float(c)) for c in v0]
    old = None
    for _ in range(60):
        y = [ctx.zero] * n
        for i in range(n):  # L y = v
            y[i] = (v[i] - ctx.fdot(L[i][:i], y[:i])) / L[i][i]
        for i in range(n - 1, -1, -1):  # L' z = y
            y[i] = (y[i] - ctx.fdot([L[k][i] for k in range(i + 1, n)], y[i + 1:])) / L[i][i]
        rq = ctx.fdot(v, y)  # 1 / lambda_min
        nrm = ctx.sqrt(ctx.fdot(y, y))
        v = [c / nrm for c in y]
        if old is not None and abs(rq - old) <= 1e-10 * abs(rq):
            break
        old = rq
    return 1 / rq


def extrapolate(history):
    """Quadratic (linear, constant) extrapolation of the last three (two, one) mp
    solutions of consecutive steps, oldest first."""
    n = len(history[-1])
    if len(history) >= 3:
        a, b, c = history[-3:]
        return [[3 * (c[i][j] - b[i][j]) + a[i][j] for j in range(n)] for i in range(n)]
    if len(history) == 2:
        b, c = history[-2:]
        return [[2 * c[i][j] - b[i][j] for j in range(n)] for i in range(n)]
    return history[-1]


def solve(A, B, Q, R, P0, *, dps: int = DPS, maxit: int = MAXIT) -> ExtendedSolution | None:
    """Stabilising solution of the CARE (eq. 5.5) from the start ``P0`` (a double array,
    or the mp rows of a previous solve), certified at ``dps`` digits; None when the
    iteration does not converge or the certificate fails."""
    ctx = _CTX
    ctx.dps = dps
    n = A.shape[0]
    G = np.atleast_2d(B) @ np.linalg.solve(np.atleast_2d(R), np.atleast_2d(B).T)
    Am, Gm, Qm = _mp(ctx, A), _mp(ctx, 0.5 * (G + G.T)), _mp(ctx, Q)
    Acols, Gcols = _sparse_cols(Am, n), _sparse_cols(Gm, n)
    P = _mp(ctx, P0) if isinstance(P0, np.ndarray) else [list(r) for r in P0]
    L = np.zeros((n * (n + 1) // 2,) * 2)
    tol = 10.0 ** (-(dps - 12))
    last = math.inf
    for it in range(1, maxit + 1):
        res, GP = _residual(ctx, Acols, Gcols, Qm, P, n)
        Acl = np.array([[float(Am[i][j] - GP[i][j]) for j in range(n)] for i in range(n)])
        lyap_operator(Acl, L)
        try:
            d = scipy.linalg.lu_solve(scipy.linalg.lu_factor(L), np.array(
                [-float(res[i][j]) for i in range(n) for j in range(i, n)]))
        except (ValueError, np.linalg.LinAlgError):
            return None
        if not np.all(np.isfinite(d)):
            return None
        e = 0
        for i in range(n):
            for j in range(i, n):
                P[i][j] = P[j][i] = P[i][j] + ctx.mpf(float(d[e]))
                e += 1
        dmax = float(np.abs(d).max())
        if dmax <= tol * max(abs(float(v)) for row in P for v in row):
            break
        if it > 4 and dmax > 0.5 * last:  # no longer contracting
            return None
        last = dmax
    else:
        return None
    # the certificate: P > 0 and -(Acl'P + P Acl) > 0 prove Acl = A - G P Hurwitz
    res, GP = _residual(ctx, Acols, Gcols, Qm, P, n)
    # Acl'P + P Acl = A'P + PA - 2 PGP = Res(P) - Q - PGP
    S = [[Qm[i][j] + ctx.fdot(P[i], [GP[k][j] for k in range(n)]) - res[i][j]
          for j in range(n)] for i in range(n)]
    Lp = _chol(ctx, P, n)
    if Lp is None or _chol(ctx, S, n) is None:
        return None
    Pd = np.array([[float(v) for v in row] for row in P])
    w, V = np.linalg.eigh(Pd)  # lambda_max is resolved in double; lambda_min is not
    cond = float(w[-1] / _lambda_min(ctx, Lp, n, V[:, 0]))
    return ExtendedSolution(Pd, P, cond, it, dps)
