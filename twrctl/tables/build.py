"""Build a gain table: the exact gains of every grid cell.

The EV3 cannot solve a Riccati equation, so the thesis tabulated the freezing
gains K1..K4 over pitch x3 = -20..20 deg (1 deg) by pitch rate x4 =
-130..130 deg/s (5 deg/s), read them by nearest neighbour and kept K5 fixed
(appendix A.6.14); for the EKF it tabulated the third row of P on the same
grid (A.6.15). :func:`build_table` does the same for any scenario: the CARE
of every cell is solved by the compiled tracker of :mod:`twrctl.control.tracker`
marching along the grid in a snake order, with scipy's solver where the
tracker asks for it; a cell without a stabilising solution is reported with
the reason (e.g. Model B at pitch 0, where eq. 6.34 divides by x3).

The EKF row follows the thesis code, ``[~,Pk,~] = lqr(A4, C', Qk, Rk)``: the
CARE ``A4'P + P A4 - P C' Rk^-1 C P + Qk = 0`` with C = I4, Qk = I4,
Rk = 0.2 I4 (A.6.10, A.6.15); this reproduces Tables B3.5-B3.6. (The textbook
filter Riccati equation would use A4' in place of A4.) A4 comes from the
scenario's model form; the thesis's Table B3.7 ("Model AB") prints Model A's
numbers, so its robot ran the Model A filter (use ``--set model=A`` for that).

Tables B3.1 (Model A), B3.2 (Model B, whose pitch-0 row the thesis zeroed by
hand) and B3.3 (Model AB) are reproduced to their printed two decimals.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from ..jit import njit, stable_name

from ..control import care as care_mod, tracker as tracking
from ..control import discrete
from .design import (Design, check_one_row, design_sha256, gain_kind, linear_gain,
                     plant_of)
from ..models import registry
from .table import (GAIN_UNITS, LookupTable, LutError, check_axis,
                    default_meta, grid_axis)

THESIS_X3, THESIS_X4 = registry.get("twr").table_grid  # deg, deg/s (appendix A.6.14)
EKF_QK = np.eye(4)  # Noise_W (A.6.15)
EKF_RK = 0.2 * np.eye(4)  # Noise_V
WHATS = ("gains", "ekf-row")
_HUGE = 1e12  # |A(x)| beyond this: the factorisation divides by ~0 here


@dataclass
class CellFailure:
    x3_deg: float
    x4_deg_s: float
    reason: str


class TableBuildError(LutError):
    """Some cells have no valid gain; ``failures`` lists them, ``table`` holds NaN there."""

    def __init__(self, message: str, failures: list[CellFailure], table: LookupTable):
        super().__init__(message)
        self.failures = failures
        self.table = table


# ------------------------------------------------------------------ exact gains on a grid

def _untracked(A, G, Q, trk, tol, maxit, *rest):
    """A size without a compiled tracker: every cell goes to scipy."""
    return rest[-1] if rest else tracking.NEED_ROBUST


@functools.lru_cache(maxsize=None)
def _marcher(n: int):
    """(march, track) for CAREs of size n: only that size's tracker is compiled
    (:func:`twrctl.control.tracker.tracker`); sizes without one go to scipy cell by cell."""
    if n not in tracking.SIZES:
        return _untracked, _untracked
    track_n = tracking.tracker(n)

    @njit(cache=True)
    def march(A, G, Q, order, trk, tol, maxit, P_out, start):
        """Track the CARE along ``order`` from position ``start``; stop where it needs
        scipy."""
        for s in range(start, order.shape[0]):
            c = order[s]
            if track_n(A[c], G[c], Q, trk, tol, maxit) != 0:
                return s
            P_out[c] = trk.P
        return order.shape[0]

    return stable_name(march, f"tables.march.{n}"), track_n


def _snake(n3: int, n4: int) -> np.ndarray:
    """Cell order along rows of constant pitch, every other row reversed (continuity)."""
    idx = np.arange(n3 * n4).reshape(n3, n4)
    idx[1::2] = idx[1::2, ::-1]
    return idx.ravel()


_UNBOUNDED = {"B": "Model B divides by the pitch x3 (eq. 6.34), which is 0 here",
              "C": "Model C divides by the pitch rate x4 (eq. 6.35), which is 0 here"}


def _unbounded(form: str) -> str:
    why = _UNBOUNDED.get("B" if form == "AB" else form, "a factor divides by a 0 state")
    return f"A(x) is unbounded: {why}"


def _robust(A, B, Q, R, form: str = "") -> tuple[np.ndarray | None, str]:
    """scipy's stabilising CARE solution, verified (residual, closed loop), or a reason."""
    if np.max(np.abs(A)) > _HUGE:
        return None, _unbounded(form)
    try:
        P = care_mod.care(A, B, Q, R)
    except care_mod.CareError as exc:
        return None, f"the CARE has no stabilising solution ({exc})"
    G = B @ np.linalg.solve(R, B.T)
    res = A.T @ P + P @ A - P @ G @ P + Q
    scale = np.abs(A.T @ P).max() + np.abs(P @ G @ P).max() + np.abs(Q).max()
    if not np.abs(res).max() <= 1e-8 * scale:
        return None, "the CARE solver returned an inaccurate solution (ill-conditioned)"
    if not np.linalg.eigvals(A - G @ P).real.max() < 0:
        return None, "the Riccati solution does not stabilise the frozen model"
    return P, ""


def solve_grid(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
               tol: float = 1e-11, maxit: int = 8, form: str = "") -> tuple[np.ndarray,
                                                                            dict[int, str]]:
    """Stabilising CARE solutions for A[c], B[c] on a (n3, n4) grid of models.

    Returns P (n3, n4, n, n) with NaN at failed cells and {flat index: reason}.
    """
    n3, n4, n = A.shape[0], A.shape[1], A.shape[2]
    Af = np.ascontiguousarray(A.reshape(-1, n, n))
    Bf = B.reshape(-1, n, B.shape[-1])
    Rinv = np.linalg.inv(R)
    G = np.ascontiguousarray(np.einsum("cia,ab,cjb->cij", Bf, Rinv, Bf))
    Q = np.ascontiguousarray(Q, dtype=float)
    P = np.full((n3 * n4, n, n), np.nan)
    order = _snake(n3, n4)
    trk = tracking.new_tracker(n, Q)
    march, track_n = _marcher(n)
    failed: dict[int, str] = {}
    s = 0
    while s < len(order):
        s = march(Af, G, Q, order, trk, tol, maxit, P, s)
        if s == len(order):
            break
        c = int(order[s])
        Pc, why = _robust(Af[c], Bf[c], Q, R, form)
        if Pc is None:
            failed[c] = why
            tracking.forget(trk)
        else:
            tracking.place(trk, Pc)
            track_n(Af[c], G[c], Q, trk, tol, maxit)  # accepts and restarts history
            P[c] = Pc
        s += 1
    return P.reshape(n3, n4, n, n), failed


def _robust_discrete(A, Ad, Bd, Q, R, form: str = "") -> tuple[np.ndarray | None, str]:
    """The stabilising DARE solution of one cell's sampled model, verified, or a reason."""
    if np.max(np.abs(A)) > _HUGE or not np.all(np.isfinite(Ad)):
        return None, _unbounded(form)
    try:
        P = discrete.dare(Ad, Bd, Q, R)  # closed loop checked Schur stable
    except discrete.DareError as exc:
        return None, f"the DARE has no stabilising solution ({exc})"
    if not discrete.verify(Ad[None], Bd[None], Q, R, P[None])[0][0]:
        return None, "the DARE solver returned an inaccurate solution (ill-conditioned)"
    return P, ""


def solve_grid_discrete(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
                        T: float, form: str = "") -> tuple[np.ndarray, dict[int, str]]:
    """Discrete gains of the zero-order holds at period T [s] of the models A[c], B[c] on a
    (n3, n4) grid: K (n3, n4, m, n) from each cell's DARE, NaN at failed cells, and
    {flat index: reason}."""
    n3, n4, n, m = A.shape[0], A.shape[1], A.shape[2], B.shape[-1]
    Af = A.reshape(-1, n, n)
    Bf = B.reshape(-1, n, m)
    bounded = np.all(np.abs(Af) <= _HUGE, axis=(1, 2))
    Ad = np.full_like(Af, np.nan)
    Bd = np.full_like(Bf, np.nan)
    K = np.full((n3 * n4, m, n), np.nan)
    if bounded.any():
        Ad[bounded], Bd[bounded] = discrete.zoh(Af[bounded], Bf[bounded], T)
        P, conv = discrete.dare_doubling(Ad[bounded], Bd[bounded], Q, R)
        ok, Kb, _ = discrete.verify(Ad[bounded], Bd[bounded], Q, R, P)
        ok &= conv
        K[np.flatnonzero(bounded)[ok]] = Kb[ok]
    failed: dict[int, str] = {}
    for c in np.flatnonzero(~np.all(np.isfinite(K), axis=(1, 2))):  # scipy decides these
        P, why = _robust_discrete(Af[c], Ad[c], Bd[c], Q, R, form)
        if P is None:
            failed[int(c)] = why
        else:
            K[c] = discrete.dgain(Ad[c], Bd[c], R, P)
    return K.reshape(n3, n4, m, n), failed


def _models(problem: Design, x3_deg: np.ndarray, x4_deg_s: np.ndarray):
    X3, X4 = np.meshgrid(np.radians(x3_deg), np.radians(x4_deg_s), indexing="ij")
    return plant_of(problem).sdc_grid(X3, X4, problem.design_const, problem.form,
                                      problem.switch_deg)


def exact_values(problem: Design, x3_deg: np.ndarray, x4_deg_s: np.ndarray,
                 what: str = "gains") -> tuple[np.ndarray, dict[tuple[int, int], str]]:
    """Exact table values on the grid x3 x x4: (n3, n4, g) with g = n states
    (gains: the full row K1..Kn of u = -K x) or 4 (ekf-row: P31..P34)."""
    if what not in WHATS:
        raise LutError(f"what must be one of {', '.join(WHATS)}, got {what!r}")
    A, B = _models(problem, np.asarray(x3_deg, float), np.asarray(x4_deg_s, float))
    n3, n4 = A.shape[:2]
    if what == "ekf-row":
        if not plant_of(problem).has(registry.ESTIMATOR):
            raise LutError("the EKF row (P31..P34) exists for the two-wheeled robot only")
        nv = plant_of(problem).measured
        A4 = A[..., :nv, :nv]
        C = np.broadcast_to(np.eye(nv), A4.shape)
        P, failed = solve_grid(A4, C, EKF_QK, EKF_RK, form=problem.form)
        vals = P[:, :, 2, :]  # third row of Pk (A.6.15)
    else:
        Rinv = np.linalg.inv(problem.R)
        kind = gain_kind(problem)
        if kind == "fixed":
            K = np.broadcast_to(linear_gain(problem)[0], (n3, n4, A.shape[-1])).copy()
            return K, {}
        if kind == "freezing" and problem.design == "discrete":  # the DARE of every cell
            K, failed = solve_grid_discrete(A, B, problem.Q, problem.R,
                                            problem.design_period_s, form=problem.form)
            return K[:, :, 0, :], {divmod(c, n4): why for c, why in failed.items()}
        if kind == "sdc-b":
            P, failed = np.broadcast_to(problem.P_lin, A.shape), {}
        else:
            P, failed = solve_grid(A, B, problem.Q, problem.R, form=problem.form)
        vals = np.einsum("ab,xyjb,xyjk->xyak", Rinv, B, P)[:, :, 0, :]  # K = R^-1 B' P
    return vals, {divmod(c, n4): why for c, why in failed.items()}


def table_from_problem(problem: Design, x3=None, x4=None, *,
                       include_k5: bool = False, what: str = "gains", name: str | None = None,
                       lookup: str = "nearest", period_s: float | None = None,
                       allow_failures: bool = False) -> LookupTable:
    """Tabulate K1..K4 (or K1..K5, or P31..P34) of a problem over the grid (default: the
    plant's :attr:`~twrctl.models.registry.Plant.table_grid`, the thesis's for the TWR)."""
    plant = plant_of(problem)
    x3 = plant.table_grid[0] if x3 is None else x3
    x4 = plant.table_grid[1] if x4 is None else x4
    for ax, nm in ((x3, "x3"), (x4, "x4")):
        try:
            check_axis(*map(float, ax), nm)
        except ValueError as exc:
            raise LutError(str(exc), field=nm) from None
    x3g, x4g = grid_axis(*x3), grid_axis(*x4)
    if what == "gains":
        check_one_row(problem)
    vals, failed = exact_values(problem, x3g, x4g, what)
    has_int = plant.integral is not None  # the integral's gain: fixed (K5) or tabulated
    if what == "ekf-row":
        names = ["P31", "P32", "P33", "P34"]
        k5 = None
        units = {n: GAIN_UNITS[n] for n in names}
    else:
        ng = plant.measured + (1 if (has_int and include_k5) else 0)
        names = [f"K{k + 1}" for k in range(ng)]
        vals = vals[:, :, :ng]
        k5 = float(linear_gain(problem)[0, plant.integral]) if has_int else None
        extra = [f"K{plant.integral + 1}"] if has_int and not include_k5 else []
        units = {n: plant.gain_unit(int(n[1:]) - 1) for n in names + extra}
    meta = default_meta(
        system=problem.system, controller=problem.controller, model=problem.form,
        switch_angle_deg=problem.switch_deg if problem.form == "AB" else None, scenario=name,
        scenario_sha256=design_sha256(problem, what), period_s=period_s,
        vmax=problem.vmax if math.isfinite(problem.vmax) else None, lookup=lookup,
        design=problem.design if what == "gains" else None,
        design_period_s=problem.design_period_s if problem.design == "discrete" else None,
        what=what, units=units)
    table = LookupTable(x3g, x4g, np.ascontiguousarray(vals), names, k5, meta)
    if failed and not allow_failures:
        fl = [CellFailure(float(x3g[i]), float(x4g[j]), why) for (i, j), why in
              sorted(failed.items())]
        raise TableBuildError(_failure_message(fl, len(x3g) * len(x4g)), fl, table)
    return table


def _failure_message(fl: list[CellFailure], total: int) -> str:
    by_reason: dict[str, list[CellFailure]] = {}
    for f in fl:
        by_reason.setdefault(f.reason, []).append(f)
    parts = []
    for why, cells in by_reason.items():
        pts = ", ".join(f"({c.x3_deg:g}, {c.x4_deg_s:g})" for c in cells[:6])
        more = f" and {len(cells) - 6} more" if len(cells) > 6 else ""
        parts.append(f"{len(cells)} cell(s) at (pitch deg, rate deg/s) {pts}{more}: {why}")
    return (f"{len(fl)} of {total} cells have no valid gain; nothing was written. "
            + "; ".join(parts))
