"""Design for the sampled system: zero-order hold, the discrete Riccati equation, dlqr.

A controller that samples every T seconds and holds its voltage in between
(zero-order hold) controls the discrete system ``x[k+1] = Ad x[k] + Bd u[k]``
with ``Ad = e^{AT}`` and ``Bd = int_0^T e^{As} ds B`` (:func:`zoh`, from the
exponential of the augmented matrix ``[[A, B], [0, 0]] T``). Its LQR is the
discrete one (:func:`dlqr`): the stabilising solution of the DARE
``P = Ad'P Ad - Ad'P Bd (R + Bd'P Bd)^-1 Bd'P Ad + Q`` (:func:`dare`) gives
``K = (R + Bd'P Bd)^-1 Bd'P Ad`` for ``u[k] = -K x[k]``, the control law
MATLAB's ``dlqr`` and python-control return. Q and R weigh one sample; scaling
both by T leaves K unchanged, so as T -> 0 the gain tends to the continuous
LQR gain of the same Q and R (tested).
"""
from __future__ import annotations

import numpy as np

from .care import CareError, scipy_linalg


class DareError(CareError):
    """The DARE has no stabilising solution (or the solver failed)."""


def zoh(A, B, T: float):
    """Zero-order-hold discretisation of ``x' = A x + B u`` at a period.

    Parameters
    ----------
    A : array_like, shape (..., n, n)
        State matrix; leading batch dimensions are a grid of models.
    B : array_like, shape (..., n, m)
        Input matrix, with the same batch dimensions.
    T : float
        The period [s], > 0.

    Returns
    -------
    Ad : ndarray, shape (..., n, n)
        ``expm(A T)``.
    Bd : ndarray, shape (..., n, m)
        ``integral_0^T expm(A s) ds B``.

    Raises
    ------
    ValueError
        If ``T`` is not positive.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if not T > 0:
        raise ValueError(f"the period must be > 0 s, got {T!r}")
    n, m = A.shape[-1], B.shape[-1]
    M = np.zeros(A.shape[:-2] + (n + m, n + m))
    M[..., :n, :n] = A * T
    M[..., :n, n:] = B * T
    E = scipy_linalg().expm(M)
    return E[..., :n, :n], E[..., :n, n:]


def dare(Ad, Bd, Q, R) -> np.ndarray:
    """Stabilising solution of the discrete algebraic Riccati equation, verified.

    Parameters
    ----------
    Ad, Bd : ndarray
        The sampled model ``x[k+1] = Ad x[k] + Bd u[k]`` (n x n, n x m).
    Q, R : ndarray
        State and input weights.

    Returns
    -------
    P : ndarray, shape (n, n)
        The solution: finite, with the closed loop ``Ad - Bd K`` inside the unit
        circle.

    Raises
    ------
    DareError
        If neither solver finds a stabilising solution.

    Notes
    -----
    The doubling algorithm (:func:`dare_doubling`) when it converges to a verified
    solution, else scipy's ``solve_discrete_are``.
    """
    Ad, Bd = np.asarray(Ad, dtype=float), np.asarray(Bd, dtype=float)
    with np.errstate(all="ignore"):
        P, conv = dare_doubling(Ad[None], Bd[None], Q, R)
    if conv[0] and verify(Ad[None], Bd[None], Q, R, P)[0][0]:
        return P[0]
    try:
        P = scipy_linalg().solve_discrete_are(Ad, Bd, Q, np.atleast_2d(R))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DareError(str(exc)) from exc
    if not np.all(np.isfinite(P)):
        raise DareError("non-finite Riccati solution")
    rho = spectral_radius(Ad - Bd @ dgain(Ad, Bd, R, P))
    if not rho < 1.0:
        raise DareError(f"the Riccati solution does not stabilise the sampled model "
                        f"(closed-loop spectral radius {rho:.6g})")
    return P


def dgain(Ad, Bd, R, P) -> np.ndarray:
    """``K = (R + Bd'P Bd)^-1 Bd'P Ad`` (u[k] = -K x[k])."""
    BtP = Bd.T @ P
    return np.linalg.solve(np.atleast_2d(R) + BtP @ Bd, BtP @ Ad)


def dlqr(Ad, Bd, Q, R):
    """Discrete LQR, as MATLAB's ``dlqr``.

    Parameters
    ----------
    Ad, Bd : ndarray
        The sampled model (n x n, n x m).
    Q, R : ndarray
        Weights of the cost ``sum x'Qx + u'Ru``.

    Returns
    -------
    K : ndarray, shape (m, n)
        The gain of ``u[k] = -K x[k]``.
    P : ndarray, shape (n, n)
        The DARE solution (:func:`dare`).

    Raises
    ------
    DareError
        If there is no stabilising solution.
    """
    P = dare(Ad, Bd, Q, R)
    return dgain(Ad, Bd, R, P), P


def lqr_sampled(A, B, Q, R, T: float):
    """dlqr on the zero-order hold of the continuous model at period T: ``(K, P)``."""
    Ad, Bd = zoh(A, B, T)
    return dlqr(Ad, Bd, Q, R)


def dare_doubling(Ad, Bd, Q, R, tol: float = 1e-14, maxit: int = 80):
    """DAREs of a batch of models at once by the structure-preserving doubling algorithm
    (Chu, Fan and Lin 2005): with ``A0 = Ad``, ``G0 = Bd R^-1 Bd'``, ``H0 = Q``,
    ``W = I + G H``: ``A <- A W^-1 A``, ``G <- G + A W^-1 G A'``, ``H <- H + A' H W^-1 A``;
    H converges quadratically to the stabilising solution.

    ``Ad (N, n, n)``, ``Bd (N, n, m)``. Returns ``(P, converged)``; P is NaN where the
    iteration broke down. Not verified: check the closed loop (:func:`verify`)."""
    Ad = np.asarray(Ad, dtype=float)
    Bd = np.asarray(Bd, dtype=float)
    N, n = Ad.shape[0], Ad.shape[-1]
    Rinv = np.linalg.inv(np.atleast_2d(R))
    A = Ad.copy()
    G = np.einsum("cia,ab,cjb->cij", Bd, Rinv, Bd)
    H = np.broadcast_to(np.asarray(Q, dtype=float), (N, n, n)).copy()
    eye = np.eye(n)
    done = np.zeros(N, dtype=bool)
    with np.errstate(all="ignore"):
        for _ in range(maxit):
            live = ~done
            if not live.any():
                break
            a, g, h = A[live], G[live], H[live]
            W = eye + g @ h
            try:
                WA = np.linalg.solve(W, a)  # W^-1 A
                WG = np.linalg.solve(W, g)  # W^-1 G
            except np.linalg.LinAlgError:  # a singular W somewhere: do the cells one by one
                WA, WG = np.full_like(a, np.nan), np.full_like(g, np.nan)
                for c in range(a.shape[0]):
                    try:
                        WA[c], WG[c] = np.linalg.solve(W[c], a[c]), np.linalg.solve(W[c], g[c])
                    except np.linalg.LinAlgError:
                        pass
            at = np.swapaxes(a, 1, 2)
            h_new = h + at @ h @ WA
            A[live] = a @ WA
            G[live] = g + a @ WG @ at
            step = np.abs(h_new - h).max(axis=(1, 2))
            scale = np.abs(h_new).max(axis=(1, 2))
            H[live] = h_new
            idx = np.flatnonzero(live)
            bad = ~np.isfinite(step)
            H[idx[bad]] = np.nan
            done[idx[(step <= tol * scale) | bad]] = True
    P = 0.5 * (H + np.swapaxes(H, 1, 2))
    ok = done & np.all(np.isfinite(P), axis=(1, 2))
    return P, ok


def verify(Ad, Bd, Q, R, P, rtol: float = 1e-8):
    """Per model of a batch: P solves the DARE (relative residual below rtol) and the
    closed loop ``Ad - Bd K`` is Schur stable. Returns ``(ok, K, spectral radius)``."""
    R = np.atleast_2d(R)
    BtP = np.swapaxes(Bd, 1, 2) @ P
    with np.errstate(all="ignore"):
        K = np.linalg.solve(R + BtP @ Bd, BtP @ Ad)
        Acl = Ad - Bd @ K
        AtP = np.swapaxes(Ad, 1, 2) @ P
        res = AtP @ Acl + Q - P
        scale = np.abs(AtP @ Ad).max(axis=(1, 2)) + np.abs(P).max(axis=(1, 2)) + np.abs(Q).max()
        fin = np.all(np.isfinite(Acl), axis=(1, 2))
        rho = np.full(Ad.shape[0], np.inf)
        if fin.any():
            rho[fin] = np.abs(np.linalg.eigvals(Acl[fin])).max(axis=1)
        ok = fin & (np.abs(res).max(axis=(1, 2)) <= rtol * scale) & (rho < 1.0)
    return ok, K, rho


def same_rows(K, rtol: float = 1e-9) -> np.ndarray:
    """K with rows that agree to rounding made exactly equal (identical motors get one
    gain row, as the continuous ``R^-1 B'P`` gives them); other K unchanged."""
    K = np.array(K, dtype=float)
    if np.allclose(K, K[0], rtol=rtol, atol=1e-12 * max(1.0, np.abs(K).max())):
        K[:] = K.mean(axis=0)
    return K


def spectral_radius(M) -> float:
    return float(np.abs(np.linalg.eigvals(M)).max())
