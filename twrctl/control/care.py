"""The continuous algebraic Riccati equation in double precision: the scipy reference and
a certified numpy solver.

The CARE ``A'P + PA - P G P + Q = 0`` with ``G = B R^-1 B'`` (eq. 5.5) is solved once
for each linear design and, by the compiled tracker (:mod:`twrctl.control.tracker`), at
every step of a freezing (SDRE) simulation. The solvers here:

* :func:`care_fast` -- numpy only: a candidate from the Hamiltonian's stable
  eigenvectors (:func:`care_eig`), refined by exact Newton-Kleinman (:func:`newton`) and
  accepted only with a Lyapunov certificate of the closed loop
  (:func:`twrctl.control.acceptance.certify`); else scipy's :func:`care` decides. What
  :func:`lqr` and the problem's designs use.
* :func:`care` -- scipy's Schur-based ``solve_continuous_are``, the reference
  (scipy is imported only when it is called).

When a step's solution counts as the stabilising one is :mod:`twrctl.control.acceptance`;
the steps double precision cannot decide are :mod:`twrctl.control.care_ext`'s.
"""
from __future__ import annotations

import numpy as np

from .acceptance import certify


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


def care_eig(A, G, Q):
    """A candidate for the stabilising CARE solution (eq. 5.5) from the eigenvectors of
    the Hamiltonian ``[[A, -G], [-Q, -A']]`` (numpy's ``eig``, no scipy): the n of its
    stable eigenvalues span ``[U1; U2]`` and ``P = Re(U2 U1^-1)``. Not verified: for a
    caller to refine and certify (:func:`~twrctl.control.acceptance.certify`, or the
    tracker's :func:`~twrctl.control.tracker.offer`); None when the Hamiltonian does not
    have exactly n eigenvalues in the open left half plane or U1 is singular."""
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


def care_certified(A, G, Q, P0=None, *, tol: float = FAST_TOL):
    """``(P, cond(P))``: the stabilising CARE solution (eq. 5.5) by numpy alone, from
    the candidate ``P0`` (default :func:`care_eig`) refined by :func:`newton` to ``tol``
    and accepted by :func:`~twrctl.control.acceptance.certify`; None when any of that
    fails (then the reference decides)."""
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
