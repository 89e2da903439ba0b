"""Continuous algebraic Riccati equation: a certified numpy solver, the scipy
reference and a fast tracker.

The CARE ``A'P + PA - P G P + Q = 0`` with ``G = B R^-1 B'`` (eq. 5.5) is
solved once for each linear design and at every step of a freezing (SDRE)
simulation. The solvers:

* :func:`care_fast` -- numpy only: a candidate from the Hamiltonian's stable
  eigenvectors (:func:`care_eig`), refined by exact Newton-Kleinman and accepted
  only with a Lyapunov certificate of the closed loop (:func:`certify`); else
  scipy's :func:`care` decides. What :func:`lqr` and the problem's designs use.
* :func:`care` -- scipy's Schur-based ``solve_continuous_are``, the reference
  (scipy is imported only when it is called).
* :func:`track` -- compiled Newton-Kleinman continuation for a *sequence* of
  slowly varying CAREs. It starts from the previous steps' solutions
  (quadratic extrapolation), applies chord/Newton corrections
  ``P <- P + L^-1(-Res(P))`` where ``L(X) = Acl'X + X Acl`` is the Lyapunov
  operator of the closed loop ``Acl = A - G P`` (factorised once and reused
  while it still contracts), and stops when the correction is below ``tol``
  relative to P. Acceptance requires proofs that P > 0 (a Cholesky factor of P, or
  Weyl's bound against an anchor proven > 0 with a margin) and ``Q + P G P`` > 0 (its
  Cholesky factor; implied when Q > 0): then ``Acl'P + P Acl = -(Q + PGP) < 0`` with ``P > 0`` proves
  the closed loop Hurwitz, so the answer is the stabilising solution. When the
  continuation stalls, a *rescue* runs exact Newton-Kleinman from the last
  accepted P (accepted only if certified and cond(P) < 1e10). Anything else
  returns a status asking the caller for a solution: the caller first
  offers (:func:`offer`) a :func:`care_eig` candidate, which the tracker refines and
  certifies the same way, then scipy's. It never returns an unverified gain.
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from ..jit import njit


class CareError(RuntimeError):
    """The CARE has no stabilising solution (or the solver failed)."""


def scipy_linalg():
    """scipy.linalg, imported when first needed: the reference and the fallback (about
    0.14 s to import, which a run whose CAREs the numpy path certifies never pays)."""
    import scipy.linalg
    return scipy.linalg


def care(A, B, Q, R) -> np.ndarray:
    """Stabilising solution P of the CARE (scipy reference, eq. 5.5)."""
    try:
        P = scipy_linalg().solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise CareError(str(exc)) from exc
    if not np.all(np.isfinite(P)):
        raise CareError("non-finite Riccati solution")
    return P


def gram(B, R) -> np.ndarray:
    """``G = B R^-1 B'`` (eq. 5.5), symmetric."""
    B = np.atleast_2d(np.asarray(B, dtype=float))
    G = B @ np.linalg.solve(np.atleast_2d(np.asarray(R, dtype=float)), B.T)
    return 0.5 * (G + G.T)


def _from_subspace(U, n):
    """``P = U2 U1^-1`` of an invariant subspace ``[U1; U2]`` of the Hamiltonian,
    symmetrised; None when U1 is singular or P not finite."""
    try:
        P = np.linalg.solve(U[:n].T, U[n:].T).T
    except np.linalg.LinAlgError:
        return None
    P = 0.5 * (P + P.T)
    return P if np.all(np.isfinite(P)) else None


#: The acceptance rule's margin (:func:`accepts`), in units of the rounding of the closed
#: loop's eigenvalues
HURWITZ_MARGIN = 10.0


def hurwitz_margin(A, G, P) -> tuple[float, float]:
    """``(abscissa, rounding)`` of the closed loop ``Acl = A - G P`` (eq. 5.6): its largest
    eigenvalue real part, and the size of the rounding in its computed eigenvalues,
    ``u ||Acl||_1`` (u the unit roundoff: the backward error of a computed eigenvalue,
    before any conditioning; NaN/inf when P is not finite)."""
    with np.errstate(all="ignore"):
        Acl = np.asarray(A, float) - np.asarray(G, float) @ np.asarray(P, float)
        if not np.all(np.isfinite(Acl)):
            return np.inf, np.inf
        ev = np.linalg.eigvals(Acl)
    return float(ev.real.max()), float(np.finfo(float).eps * np.abs(Acl).sum(axis=0).max())


def accepts(A, G, P) -> bool:
    """THE ACCEPTANCE RULE of a step's CARE solution (docs/notes/issue-24a.md): P is the
    stabilising solution when it is finite and the closed loop ``A - G P`` is Hurwitz by a
    margin of :data:`HURWITZ_MARGIN` roundings of its eigenvalues (:func:`hurwitz_margin`).
    "max Re(eig) < 0" alone would let the sign of rounding decide: near the soft limit the
    slowest closed-loop mode sits at |Re| ~ 1e-7 while ``u ||Acl||`` is ~ 1e-5."""
    if not np.all(np.isfinite(P)):
        return False
    abscissa, rounding = hurwitz_margin(A, G, P)
    return bool(abscissa < -HURWITZ_MARGIN * rounding)


def care_eig(A, G, Q):
    """A candidate for the stabilising CARE solution (eq. 5.5) from the eigenvectors of
    the Hamiltonian ``[[A, -G], [-Q, -A']]`` (numpy's ``eig``, no scipy): the n of its
    stable eigenvalues span ``[U1; U2]`` and ``P = Re(U2 U1^-1)``. Not verified: for a
    caller to refine and certify (:func:`certify`, or the tracker's :func:`offer`);
    None when the Hamiltonian does not have exactly n eigenvalues in the open left
    half plane or U1 is singular."""
    n = A.shape[0]
    H = np.block([[A, -G], [-Q, -A.T]])
    try:
        w, V = np.linalg.eig(H)
    except np.linalg.LinAlgError:
        return None
    stable = w.real < 0.0
    if int(stable.sum()) != n:
        return None
    with np.errstate(all="ignore"):
        P = _from_subspace(V[:, stable], n)
    return None if P is None else np.ascontiguousarray(P.real)


def _lyapunov(Acl, C):
    """X with ``Acl'X + X Acl = C`` (symmetric C), from the Kronecker form
    ``(I (x) Acl' + Acl' (x) I) vec X = vec C``; None if that operator is singular."""
    n = Acl.shape[0]
    eye = np.eye(n)
    At = Acl.T
    # kron(I, At) + kron(At, I), built by broadcasting (np.kron's generic path is ~20x slower)
    L = (eye[:, None, :, None] * At[None, :, None, :]
         + At[:, None, :, None] * eye[None, :, None, :]).reshape(n * n, n * n)
    try:
        X = np.linalg.solve(L, C.reshape(-1, order="F")).reshape((n, n), order="F")
    except np.linalg.LinAlgError:
        return None
    return 0.5 * (X + X.T)


#: the largest CARE the numpy path solves (its Lyapunov operator is n^2 x n^2 dense);
#: larger ones go to scipy
NEWTON_MAX_N = 12
#: relative size of the last Newton correction at which :func:`care_fast` stops
FAST_TOL = 1e-13


def newton(A, G, Q, P, tol: float = FAST_TOL, maxit: int = 40, give_up: bool = False):
    """Exact Newton-Kleinman from P: ``P <- P + D`` with ``Acl'D + D Acl = -Res(P)``,
    ``Acl = A - G P`` (eq. 5.5), until ``max|D| <= tol max|P|``; None when it does
    not get there in ``maxit`` steps (or a Lyapunov operator is singular). ``give_up``:
    None as soon as a correction (after the second) is not below half the one before
    (near a solution they shrink quadratically)."""
    P = np.array(P, dtype=float)
    last = np.inf
    with np.errstate(all="ignore"):
        for it in range(maxit):
            GP = G @ P
            AtP = A.T @ P
            res = AtP + AtP.T - P @ GP + Q
            D = _lyapunov(A - GP, -0.5 * (res + res.T))
            if D is None or not np.all(np.isfinite(D)):
                return None
            P = P + D
            d = np.abs(D).max()
            if d <= tol * np.abs(P).max():
                return P
            if give_up and it >= 2 and not d < 0.5 * last:
                return None
            last = d
    return None


def certify(A, G, Q, P) -> float | None:
    """cond(P) if P is certified as the stabilising CARE solution, else None: P > 0 and
    ``-(Acl'P + P Acl) > 0`` (Cholesky factorisations) for ``Acl = A - G P``, which
    proves Acl Hurwitz (Lyapunov) whatever the residual; and cond(P) below
    :data:`RESCUE_MAX_COND`, the tracker's bar for a solution it found itself (beyond it
    the reference solver decides)."""
    Acl = A - G @ P
    S = Acl.T @ P
    S = -(S + S.T)
    try:
        np.linalg.cholesky(P)
        np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        return None
    c = cond(P)
    return c if c < RESCUE_MAX_COND else None


def care_certified(A, G, Q, P0=None, *, tol: float = FAST_TOL):
    """``(P, cond(P))``: the stabilising CARE solution (eq. 5.5) by numpy alone, from
    the candidate ``P0`` (default :func:`care_eig`) refined by :func:`newton` to ``tol``
    and accepted by :func:`certify`; None when any of that fails (then the reference
    decides)."""
    A, G, Q = (np.asarray(X, dtype=float) for X in (A, G, Q))
    if not (A.ndim == 2 and A.shape[0] <= NEWTON_MAX_N and np.all(np.isfinite(A))
            and np.all(np.isfinite(G)) and np.all(np.isfinite(Q))):
        return None
    if P0 is None:
        P0 = care_eig(A, G, Q)
    P = None if P0 is None else newton(A, G, Q, P0, tol)
    c = None if P is None else certify(A, G, Q, P)
    return None if c is None else (P, c)


def care_fast(A, B, Q, R) -> np.ndarray:
    """Stabilising solution of the continuous algebraic Riccati equation (eq. 5.5).

    Solves ``A'P + PA - P B R^-1 B' P + Q = 0`` without scipy when NumPy certifies the
    answer (:func:`care_certified`), otherwise with scipy's :func:`care`, the reference.
    The same answer whether or not scipy is loaded.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        State matrix.
    B : ndarray, shape (n, m)
        Input matrix.
    Q : ndarray, shape (n, n)
        State weight, positive semi-definite.
    R : ndarray, shape (m, m)
        Input weight, positive definite.

    Returns
    -------
    P : ndarray, shape (n, n)
        The stabilising solution (A - B R^-1 B' P is Hurwitz).

    Raises
    ------
    CareError
        If the reference finds no stabilising solution.

    Notes
    -----
    A design is solved before any kernel runs, not by the compiled tracker, so a run
    that tracks no CARE (the fixed-gain LQR's) compiles none.
    """
    try:
        G = gram(B, R)
    except (np.linalg.LinAlgError, ValueError):
        G = None
    sol = None if G is None else care_certified(A, G, Q)
    return sol[0] if sol is not None else care(A, B, Q, R)


def lqr(A, B, Q, R):
    """Continuous LQR gain and Riccati solution.

    Parameters
    ----------
    A, B : ndarray
        The model ``x' = A x + B u`` (n x n, n x m).
    Q, R : ndarray
        State and input weights (n x n, m x m).

    Returns
    -------
    K : ndarray, shape (m, n)
        ``K = R^-1 B' P``, for the law ``u = -K x`` (MATLAB / python-control
        convention).
    P : ndarray, shape (n, n)
        The stabilising CARE solution (:func:`care_fast`).

    Raises
    ------
    CareError
        If there is no stabilising solution.

    See Also
    --------
    twrctl.lqr : the public ``(K, S, E)`` triple, as ``control.lqr``.
    """
    P = care_fast(A, B, Q, R)
    K = np.linalg.solve(np.atleast_2d(R), B.T @ P)
    return K, P


def stable_name(disp, name: str):
    """Give a dispatcher made in a factory a fixed identity. numba's on-disk cache keys a
    closure by its cell contents, and a dispatcher pickles with a random per-process id:
    without this, every new process misses the cache of a closure that calls another
    one (and writes one more entry)."""
    disp._set_uuid(f"twrctl:{name}")
    return disp


def stable_names(namespace: dict, prefix: str) -> None:
    """:func:`stable_name` for every dispatcher of a module not named yet (a closure
    that calls a module-level dispatcher pickles it too)."""
    from numba.core.dispatcher import Dispatcher
    for name, obj in list(namespace.items()):
        if isinstance(obj, Dispatcher) and getattr(obj, "_MemoMixin__uuid", None) is None:
            stable_name(obj, f"{prefix}.{name}")


# ---------------------------------------------------------------- compiled core

# fast-math flags as a dict, not a set: a set pickles in per-process hash order, and a
# closure's cache key pickles the options of every dispatcher it calls
_FM = {"reassoc": True, "contract": True, "arcp": True}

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


def _specialise_gain(n: int, m: int):
    """G and K for n states and m inputs, compiled with the sizes fixed (unrolled)."""

    @njit(error_model="numpy", inline="always")
    def gram_nm(B, Rinv, G):
        for i in range(n):
            if m == 2:  # row i of B R^-1 in registers (m is a constant: one branch stays)
                w0 = B[i, 0] * Rinv[0, 0] + B[i, 1] * Rinv[1, 0]
                w1 = B[i, 0] * Rinv[0, 1] + B[i, 1] * Rinv[1, 1]
                for j in range(i, n):
                    s = w0 * B[j, 0] + w1 * B[j, 1]
                    G[i, j] = s
                    G[j, i] = s
            else:
                for j in range(i, n):
                    s = 0.0
                    for a in range(m):
                        for b in range(m):
                            s += B[i, a] * Rinv[a, b] * B[j, b]
                    G[i, j] = s
                    G[j, i] = s

    @njit(error_model="numpy", inline="always")
    def gain_nm(Rinv, B, P, K):
        for j in range(n):
            if m == 2:  # column j of B'P in registers
                t0 = 0.0
                t1 = 0.0
                for k in range(n):
                    t0 += B[k, 0] * P[k, j]
                    t1 += B[k, 1] * P[k, j]
                K[0, j] = Rinv[0, 0] * t0 + Rinv[0, 1] * t1
                K[1, j] = Rinv[1, 0] * t0 + Rinv[1, 1] * t1
            else:
                for a in range(m):
                    s = 0.0
                    for b in range(m):
                        t = 0.0
                        for k in range(n):
                            t += B[k, b] * P[k, j]
                        s += Rinv[a, b] * t
                    K[a, j] = s

    return gram_nm, gain_nm


_gram52, _gain52 = _specialise_gain(5, 2)  # the two-wheeled robot
for _f, _name in ((_gram52, "gram52"), (_gain52, "gain52"), (_gram_any, "gram_any"),
                  (_gain_any, "gain_any")):
    stable_name(_f, f"care.{_name}")


def gram_gain(n: int, m: int):
    """(gram, gain) for B of n x m, chosen outside compiled code: the
    robot's 5 x 2 unrolled, any other size the generic loops over B's nonzero entries."""
    return (_gram52, _gain52) if (n, m) == (5, 2) else (_gram_any, _gain_any)


OK = 0
NEED_ROBUST = 1

# meta fields of a tracker
(M_NHIST, M_LU, M_FACT, M_ITER, M_ROBUST, M_READY, M_CALLS, M_QPD, M_HEAD, M_RESCUE,
 M_NO_RESCUE, M_OFFERED) = range(12)
N_META = 12
READY_TRUSTED, READY_OFFERED = 1, 2  # meta[M_READY]: a reference solution / a candidate
RESCUE_IT = 40  # exact Newton steps of a rescue
MODE_STEP, MODE_OFFERED, MODE_RESCUE = range(3)  # what a tracker call is refining
# a rescued solution must be well-conditioned, otherwise the reference solver decides
RESCUE_MAX_COND = 1e10
# a double-precision solution is trusted to be resolved only below this cond(P): beyond
# it the smallest eigenvalues of P are within 1e3 roundings of the largest
COND_DOUBLE = 1e13
# Tracker.stat fields: cond(P) lower bounds (Cholesky diagonal ratio^2), largest and last,
# over the solutions whose P was factorised (a new anchor, a rescue, a placed solution);
# the true cond(P) = lambda_max / lambda_min, largest over the accepted solutions and of
# the current P (NaN until computed); S_MU: s > 0 with lambda_min(anchor) > s proven
# (0: no anchor)
S_LB_MAX, S_LB_LAST, S_COND_MAX, S_COND, S_MU = range(5)


class Tracker(NamedTuple):
    """Workspace of one tracked CARE of size n (m = n(n+1)/2 packed entries): plain
    arrays, so compiled code takes it as it is (:func:`new_tracker` makes one)."""
    P: np.ndarray  # (n, n) the current solution
    H: np.ndarray  # (3, n, n) the last three accepted solutions (ring, newest at M_HEAD)
    LU: np.ndarray  # (m, m) LU factors of the Lyapunov operator
    Linv: np.ndarray  # (m, m) its inverse, transposed
    piv: np.ndarray  # (m,) int pivots
    meta: np.ndarray  # (N_META,) int counters and flags (M_*)
    GP: np.ndarray  # (n, n) scratch: G P
    M: np.ndarray  # (n, n) scratch: A' P
    Acl: np.ndarray  # (n, n) scratch: closed loop A - G P
    S: np.ndarray  # (n, n) scratch: Q + P G P
    Lc: np.ndarray  # (n, n) scratch: Cholesky factor
    rhs: np.ndarray  # (m,) scratch: -Res(P), packed
    dlt: np.ndarray  # (m,) scratch: the correction, packed
    stat: np.ndarray  # (5,) cond(P): S_LB_MAX, S_LB_LAST, S_COND_MAX, S_COND; S_MU
    Lp: np.ndarray  # (n, n) scratch: Cholesky factor of P
    ev: np.ndarray  # (3, n) eigenvectors of lambda_max, lambda_min; scratch
    anc: np.ndarray  # (n, n) the anchor: a P with lambda_min(P) > stat[S_MU] proven
    wv: np.ndarray  # (2, n) the anchor's lambda_min eigenvector estimate; scratch


def new_tracker(n: int, Q=None, rescue: bool = True) -> Tracker:
    """Workspace of one tracked CARE of size n (plain arrays, compiled-code friendly).

    ``trk.P`` is the current solution P. Give the weight Q if it is fixed: when it
    is positive definite the stabilising certificate needs only the proof that P > 0.
    ``rescue=False``: every step the tracker cannot certify goes to the robust solver
    (for CAREs that become ill-conditioned, where the reference solver should decide).
    """
    m = n * (n + 1) // 2
    meta = np.zeros(N_META, dtype=np.int64)
    meta[M_NO_RESCUE] = int(not rescue)
    if Q is not None:
        meta[M_QPD] = int(np.linalg.eigvalsh(0.5 * (Q + Q.T)).min() > 0)
    z = np.zeros
    return Tracker(P=z((n, n)), H=z((3, n, n)), LU=z((m, m)), Linv=z((m, m)),
                   piv=z(m, dtype=np.int64), meta=meta, GP=z((n, n)), M=z((n, n)),
                   Acl=z((n, n)), S=z((n, n)), Lc=z((n, n)), rhs=z(m), dlt=z(m),
                   stat=np.array([0.0, 0.0, 0.0, np.nan, 0.0]), Lp=z((n, n)),
                   ev=np.ones((3, n)) / np.sqrt(n), anc=z((n, n)),
                   wv=np.ones((2, n)) / np.sqrt(n))


def place(trk, P, cond: float = np.nan) -> None:
    """Hand the tracker a reference solution; its next call accepts it and restarts.
    ``cond``: its cond(P) when the caller computed it (e.g. in extended precision)."""
    trk.P[:, :] = P
    trk.meta[M_READY] = READY_TRUSTED
    trk.stat[S_COND] = cond
    if cond > trk.stat[S_COND_MAX]:
        trk.stat[S_COND_MAX] = cond


def offer(trk, P) -> None:
    """Hand the tracker a candidate (e.g. from :func:`care_eig`); its next call
    refines and certifies it like a rescue, or asks for the reference solver."""
    trk.P[:, :] = P
    trk.meta[M_READY] = READY_OFFERED


def forget(trk) -> None:
    """Drop the history (the next call asks for the robust solver)."""
    trk.meta[M_NHIST] = 0


def max_cond(trk) -> float:
    """The largest cond(P) = lambda_max / lambda_min computed so far (:func:`cond_now`,
    or given with a placed solution); 0 when none was computed."""
    return float(trk.stat[S_COND_MAX])


def cond(P) -> float:
    """cond(P) = lambda_max / lambda_min of a symmetric P in double precision (inf unless
    P > 0 there)."""
    ev = np.linalg.eigvalsh(P)
    return float(ev[-1] / ev[0]) if ev[0] > 0 else np.inf


def last_cond(trk) -> float:
    """cond(P) of the last accepted solution (:func:`cond`; 0 before any): the same
    whether or not the run records (a decision rests on it)."""
    P = trk.H[trk.meta[M_HEAD]]
    return cond(P) if P.any() else 0.0


def stats(trk) -> dict:
    """Counters of one tracker: calls, factorisations, iterations, robust solves."""
    meta = trk.meta
    return {"calls": int(meta[M_CALLS]), "factorisations": int(meta[M_FACT]),
            "iterations": int(meta[M_ITER]), "rescues": int(meta[M_RESCUE]),
            "candidate_solves": int(meta[M_OFFERED]), "robust_solves": int(meta[M_ROBUST]),
            **({"max_cond_P": max_cond(trk)} if max_cond(trk) > 0 else {}),
            "max_cond_P_lower_bound": float(trk.stat[S_LB_MAX])}


@njit(cache=True, error_model="numpy", fastmath=_FM)
def _chol(X, Lc):
    """Cholesky factorisation of a symmetric X into Lc; False if X is not > 0."""
    n = X.shape[0]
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


@njit(cache=True, error_model="numpy", inline="always")
def _chol_solve(Lp, v, y):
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
def _cond_spd(P, Lp, ev):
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
                _chol_solve(Lp, v, y)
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


@njit(cache=True, error_model="numpy")
def cond_now(trk):
    """cond(P) = lambda_max / lambda_min of the current solution (NaN if it is not > 0
    in double precision); kept as the tracker's current and, if larger, largest."""
    P, fst, Lp, ev = trk.P, trk.stat, trk.Lp, trk.ev
    c = _cond_spd(P, Lp, ev) if _chol(P, Lp) else np.nan
    fst[S_COND] = c
    if c > fst[S_COND_MAX]:
        fst[S_COND_MAX] = c
    return c


@njit(cache=True, error_model="numpy", fastmath=_FM)
def _pidx(i, j, n):
    if i > j:
        i, j = j, i
    return i * n - (i * (i - 1)) // 2 + (j - i)


@njit(cache=True, error_model="numpy", fastmath=_FM)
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


@njit(cache=True, error_model="numpy", fastmath=_FM)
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


@njit(cache=True, error_model="numpy", fastmath=_FM)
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


@njit(cache=True, error_model="numpy", fastmath=_FM)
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


SIZES = (4, 5, 6)  # the CARE sizes the tracker is compiled for (cart-pole/Kalman, TWR, soft)


@functools.lru_cache(maxsize=None)
def tracker(n: int):
    """The compiled tracker for CAREs of size n (made, and compiled, only when a run
    needs that size): ``tracker(n)(A, G, Q, trk, tol, maxit)`` as :func:`track`."""
    return _specialise(n)


def _specialise(n: int):
    """The tracker for CAREs of size n, compiled with n fixed (its small loops unroll).

    Everything on the per-step path is here; factorising the Lyapunov operator (the
    rare path) is size-generic.
    """
    m = n * (n + 1) // 2

    @njit(error_model="numpy", fastmath=_FM, inline="always")
    def is_pd(X, Lc):
        """Cholesky factorisation of a symmetric X into Lc; False if X is not > 0."""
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

    @njit(error_model="numpy", fastmath=_FM)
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

    @njit(error_model="numpy", fastmath=_FM)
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
        _chol_solve(Lp, v, y)  # y = P^-1 v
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

    @njit(error_model="numpy", fastmath=_FM, inline="always")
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

    @njit(error_model="numpy", fastmath=_FM, inline="always")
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

    @njit(error_model="numpy", fastmath=_FM, inline="always")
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
                _invert(LU, piv, Linv, dlt)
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

    @njit(error_model="numpy", fastmath=_FM, inline="always")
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

    @njit(error_model="numpy", fastmath=_FM, inline="always")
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

    iterate = njit(error_model="numpy", fastmath=_FM, inline="always")(iterate)

    @njit(cache=True, error_model="numpy", fastmath=_FM, _nrt=False)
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

    for name, f in (("is_pd", is_pd), ("cond_bound", cond_bound), ("new_anchor", new_anchor),
                    ("positive", positive), ("sparse_tprod", sparse_tprod),
                    ("qpgp_pd", qpgp_pd),
                    ("neg_residual", neg_residual), ("iterate", iterate),
                    ("certified", certified), ("track_n", track_n)):
        stable_name(f, f"care.{name}.{n}")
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
    ``trk.P`` (:func:`place`): it is accepted and the history restarts from it.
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


stable_names(globals(), "care")
