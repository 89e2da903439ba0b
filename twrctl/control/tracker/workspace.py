"""The tracker's workspace: the arrays one tracked CARE of size n lives in
(:class:`Tracker`), the meaning of its counters and flags, and what the host does with
it between compiled steps (:func:`place` a reference solution, :func:`offer` a
candidate, :func:`forget` the history, read its :func:`stats` and cond(P)).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ...jit import njit, stable_names
from ..acceptance import cond
from ..dense import chol, cond_spd

OK = 0
NEED_ROBUST = 1

# meta fields of a tracker
(M_NHIST, M_LU, M_FACT, M_ITER, M_ROBUST, M_READY, M_CALLS, M_QPD, M_HEAD, M_RESCUE,
 M_NO_RESCUE, M_OFFERED) = range(12)
N_META = 12
READY_TRUSTED, READY_OFFERED = 1, 2  # meta[M_READY]: a reference solution / a candidate
RESCUE_IT = 40  # exact Newton steps of a rescue
MODE_STEP, MODE_OFFERED, MODE_RESCUE = range(3)  # what a tracker call is refining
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


@njit(cache=True, error_model="numpy")
def cond_now(trk):
    """cond(P) = lambda_max / lambda_min of the current solution (NaN if it is not > 0
    in double precision); kept as the tracker's current and, if larger, largest."""
    P, fst, Lp, ev = trk.P, trk.stat, trk.Lp, trk.ev
    c = cond_spd(P, Lp, ev) if chol(P, Lp) else np.nan
    fst[S_COND] = c
    if c > fst[S_COND_MAX]:
        fst[S_COND_MAX] = c
    return c


stable_names(globals(), "control.tracker.workspace")
