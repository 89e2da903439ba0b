"""The CARE in extended precision, for the steps double precision cannot decide.

Near the soft constraint's limit the stabilising solution of
``A'P + PA - P G P + Q = 0`` (eq. 5.5) has cond(P) beyond 1e16: in double
precision its smallest eigenvalues are below the rounding of its largest, so no
double certificate (a Cholesky factorisation of P) can succeed and scipy's
solver returns rounding noise or fails. The gain ``K = R^-1 B' P`` is still well
determined; what is missing is precision to *decide* and *certify* the solution.

:func:`solve` does that in mixed precision: Newton corrections
``P <- P + L^-1(-Res(P))`` with the residual ``Res(P)`` evaluated exactly in
fixed-point integer arithmetic (Python integers: no bound on the integer part;
at least ``FRAC_BITS`` = 256 fractional bits, about 77 decimal digits, and 150
bits more than cond(P) needs, so the precision grows with the conditioning) and the Lyapunov
operator ``L(X) = Acl'X + X Acl`` of the closed loop factorised in double
(iterative refinement: each correction removes the error up to cond(L) eps, so P
converges to the working precision). Every double input is exact in this format.
The solution is accepted only with a certificate computed in the same arithmetic:
LDL' factorisations of P and of ``-(Acl'P + P Acl) = Q + PGP - Res(P)`` with
positive pivots, which prove the closed loop ``Acl = A - G P`` Hurwitz
(Lyapunov), so it is the stabilising solution. cond(P) is then the true one:
``lambda_max(P) lambda_max(P^-1)``, both resolved in double once P^-1 is formed
in the fixed-point arithmetic.

Measured against mpmath (60 digits) on the same steps: the integer version takes
about 1 ms a step, mpmath 10-20 ms (see results/soft-limits/README.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .care import scipy_linalg
from .dense import lyap_operator

FRAC_BITS = 256  # fractional bits of the fixed-point arithmetic, at least (~77 digits)
MAXIT = 40


@dataclass
class ExtendedSolution:
    """A certified stabilising solution found in extended precision."""

    P: np.ndarray  # rounded to double (what the gain is computed from)
    P_fx: tuple  # (rows, bits): the solution in fixed point (warm start of the next step)
    cond: float  # cond(P) = lambda_max / lambda_min of the certified solution
    iterations: int
    digits: int  # decimal digits of the arithmetic


def _fx(x: float, F: int) -> int:
    """A double in fixed point with F fractional bits, exactly (a power-of-two scaling)."""
    m, e = math.frexp(float(x))
    return int(math.ldexp(m, 53)) << (e - 53 + F) if e - 53 + F >= 0 else \
        int(math.ldexp(m, 53)) >> (53 - e - F)


def _fl(a: int, F: int) -> float:
    return a / (1 << F)  # int / int: correctly rounded


def _fxm(X, F) -> list:
    return [[_fx(v, F) for v in row] for row in np.atleast_2d(X)]


def _flm(X, F) -> np.ndarray:
    return np.array([[_fl(v, F) for v in row] for row in X])


def bits_for(cond: float) -> int:
    """Fractional bits for a CARE whose solution has cond(P) about ``cond``."""
    c = cond if math.isfinite(cond) and cond > 1.0 else 1.0  # NaN / inf: not known
    return max(FRAC_BITS, int(math.log2(c)) + 150)


def _sparse_cols(X, n) -> list:
    """Column j of X as its nonzero (row, value) pairs (A(x) and G are mostly zeros)."""
    return [[(k, X[k][j]) for k in range(n) if X[k][j] != 0] for j in range(n)]


def _residual(Acols, Gcols, Q, P, n, F):
    """Res(P) = A'P + PA - P G P + Q (eq. 5.5, symmetric) and G P, in fixed point (each
    sum of products exact, one rounding)."""
    GP = [[sum(g * P[k][j] for k, g in Gcols[i]) >> F for j in range(n)] for i in range(n)]
    AtP = [[sum(a * P[k][j] for k, a in Acols[i]) for j in range(n)] for i in range(n)]
    res = [[0] * n for _ in range(n)]
    for i in range(n):
        Pi = P[i]
        for j in range(i, n):
            v = (AtP[i][j] + AtP[j][i] - sum(Pi[k] * GP[k][j] for k in range(n))) >> F
            res[i][j] = res[j][i] = Q[i][j] + v
    return res, GP


def _ldl(X, n, F):
    """Unit lower L and pivots D of X = L D L' in fixed point; None unless every pivot
    is positive (X > 0)."""
    L = [[0] * n for _ in range(n)]
    D = [0] * n
    for j in range(n):
        d = X[j][j] - (sum(L[j][k] * L[j][k] * D[k] for k in range(j)) >> (2 * F))
        if d <= 0:
            return None
        D[j] = d
        L[j][j] = 1 << F
        for i in range(j + 1, n):
            num = X[i][j] - (sum(L[i][k] * L[j][k] * D[k] for k in range(j)) >> (2 * F))
            L[i][j] = (num << F) // d
    return L, D


def _inverse(L, D, n, F) -> np.ndarray:
    """P^-1 = L^-T D^-1 L^-1 from the fixed-point LDL' factors, rounded to double."""
    cols = []
    for c in range(n):  # column c of P^-1: solve L y = e_c, y /= D, L' z = y
        y = [0] * n
        for i in range(n):
            y[i] = ((1 << F) if i == c else 0) - (sum(L[i][k] * y[k] for k in range(i)) >> F)
        y = [(y[i] << F) // D[i] for i in range(n)]
        for i in range(n - 1, -1, -1):
            y[i] = y[i] - (sum(L[k][i] * y[k] for k in range(i + 1, n)) >> F)
        cols.append([_fl(v, F) for v in y])
    Pinv = np.array(cols).T
    return 0.5 * (Pinv + Pinv.T)


def _rescale(rows, F0: int, F: int) -> list:
    sh = F - F0
    return [[v << sh if sh >= 0 else v >> -sh for v in r] for r in rows]


def extrapolate(history, F: int) -> list:
    """Quadratic (linear, constant) extrapolation of the last three (two, one)
    fixed-point solutions ``(rows, bits)`` of consecutive steps, oldest first, with F
    fractional bits."""
    hs = [_rescale(rows, F0, F) for rows, F0 in history[-3:]]
    n = len(hs[-1])
    if len(hs) >= 3:
        a, b, c = hs
        return [[3 * (c[i][j] - b[i][j]) + a[i][j] for j in range(n)] for i in range(n)]
    if len(hs) == 2:
        b, c = hs
        return [[2 * c[i][j] - b[i][j] for j in range(n)] for i in range(n)]
    return hs[-1]


def solve(A, B, Q, R, P0, *, cond_hint: float = 1e16, maxit: int = MAXIT
          ) -> ExtendedSolution | None:
    """Stabilising solution of the CARE (eq. 5.5) from the start ``P0`` (a double array,
    or a list of previous fixed-point solutions ``(rows, bits)`` of consecutive steps to
    extrapolate), certified in extended precision; None when the iteration does not
    converge or the certificate fails.

    ``cond_hint`` (e.g. the previous step's cond(P)) sets the precision
    (:func:`bits_for`). The iteration stops when every entry's correction is below
    2^-56 of the entry (the rounded P, and its gain, are then the double rounding of the
    iterate) and the certificate holds; while it does not, it converges further (by 1e-8
    at a time) down to what the arithmetic resolves. The Lyapunov operator is factorised
    at the start and again only when a correction contracts by less than 1e-3."""
    n = A.shape[0]
    linalg = scipy_linalg()  # (imported here: only steps double precision cannot decide)
    F = bits_for(cond_hint)
    G = np.atleast_2d(B) @ np.linalg.solve(np.atleast_2d(R), np.atleast_2d(B).T)
    Am, Qm = _fxm(A, F), _fxm(Q, F)
    Acols, Gcols = _sparse_cols(Am, n), _sparse_cols(_fxm(0.5 * (G + G.T), F), n)
    P = _fxm(P0, F) if isinstance(P0, np.ndarray) else extrapolate(P0, F)
    L = np.zeros((n * (n + 1) // 2,) * 2)
    floor = 2.0 ** -(F - 40)  # what the arithmetic resolves (relative)
    tol = 2.0 ** -56
    last = math.inf
    lu = None
    it = 0
    while it < maxit:
        it += 1
        res, GP = _residual(Acols, Gcols, Qm, P, n, F)
        if lu is None:
            Acl = np.array([[_fl(Am[i][j] - GP[i][j], F) for j in range(n)]
                            for i in range(n)])
            lyap_operator(Acl, L)
            try:
                lu = linalg.lu_factor(L)
            except (ValueError, np.linalg.LinAlgError):
                return None
        d = linalg.lu_solve(lu, np.array(
            [-_fl(res[i][j], F) for i in range(n) for j in range(i, n)]), check_finite=False)
        if not np.all(np.isfinite(d)):
            return None
        e = 0
        big = 0.0  # the largest correction relative to its entry
        pmax = 0.0
        for i in range(n):
            for j in range(i, n):
                v = P[i][j] + _fx(d[e], F)
                P[i][j] = P[j][i] = v
                fv = abs(_fl(v, F))
                pmax = max(pmax, fv)
                big = max(big, abs(d[e]) / fv if fv > 0 else math.inf)
                e += 1
        dmax = float(np.abs(d).max())
        if it > 4 and dmax > 0.5 * last:  # no longer contracting
            return None
        if dmax > 1e-3 * last:
            lu = None  # a stale factorisation: refactorise at the new P
        last = dmax
        if big > tol and dmax > floor * pmax:
            continue
        cert = _certify(Acols, Gcols, Qm, P, n, F)
        if cert is not None:
            return ExtendedSolution(_flm(P, F), (P, F), cert, it, int(F * math.log10(2)))
        if tol <= floor or dmax <= floor * pmax:
            return None
        tol = max(tol * 1e-8, floor)  # not yet: converge further and try again
    return None


def _certify(Acols, Gcols, Qm, P, n, F) -> float | None:
    """cond(P) if P > 0 and -(Acl'P + P Acl) = Q + PGP - Res(P) > 0 (Acl = A - G P is
    then Hurwitz: P is the stabilising solution), else None."""
    res, GP = _residual(Acols, Gcols, Qm, P, n, F)
    S = [[Qm[i][j] + (sum(P[i][k] * GP[k][j] for k in range(n)) >> F) - res[i][j]
          for j in range(n)] for i in range(n)]
    fac = _ldl(P, n, F)
    if fac is None or _ldl(S, n, F) is None:
        return None
    lam_max = np.linalg.eigvalsh(_flm(P, F))[-1]  # the largest eigenvalues are resolved
    inv_max = np.linalg.eigvalsh(_inverse(*fac, n, F))[-1]  # in double, of P and P^-1
    return float(lam_max * inv_max)
