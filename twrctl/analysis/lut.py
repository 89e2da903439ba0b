"""Gain lookup tables: build them from a scenario, look gains up, measure the lookup error.

The EV3 cannot solve a Riccati equation, so the thesis tabulated the freezing
gains K1..K4 over pitch x3 = -20..20 deg (1 deg) by pitch rate x4 =
-130..130 deg/s (5 deg/s), read them by nearest neighbour and kept K5 fixed
(appendix A.6.14); for the EKF it tabulated the third row of P on the same
grid (A.6.15). :func:`build_table` does the same for any scenario: the CARE
of every cell is solved by the compiled tracker of :mod:`twrctl.control.care`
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

import hashlib
import json
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..control import care as care_mod
from ..control import discrete
from ..control.care import track as _care_track
from ..io.lut import GAIN_UNITS, LookupTable, LutError, check_axis, default_meta, grid_axis
from ..models import registry
from ..models.kinds import LAWS
from ..sim.problem import Problem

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


# ------------------------------------------------------------------ lookups (compiled)

@njit(cache=True)
def _nearest_index(x, lo, step, n):
    k = int(math.floor((x - lo) / step + 0.5))  # ties up, as the thesis's [v-s/2, v+s/2)
    if k < 0:
        return 0
    if k > n - 1:
        return n - 1
    return k


@njit(cache=True)
def lookup_nearest(gains, lo3, st3, lo4, st4, x3, x4, out):
    """Nearest cell's gains at pitch x3 [deg], rate x4 [deg/s]; clamps to the range."""
    i = _nearest_index(x3, lo3, st3, gains.shape[0])
    j = _nearest_index(x4, lo4, st4, gains.shape[1])
    for k in range(gains.shape[2]):
        out[k] = gains[i, j, k]


@njit(cache=True)
def _cell(x, lo, step, n):
    s = (x - lo) / step
    if s < 0.0:
        s = 0.0
    if s > n - 1:
        s = n - 1.0
    i = int(math.floor(s))
    if i > n - 2:
        i = n - 2
    if i < 0:
        i = 0
    return i, s - i


@njit(cache=True)
def lookup_bilinear(gains, lo3, st3, lo4, st4, x3, x4, out):
    """Bilinear interpolation at (x3 [deg], x4 [deg/s]) clamped to the table's range."""
    n3 = gains.shape[0]
    n4 = gains.shape[1]
    i, a = _cell(x3, lo3, st3, n3)
    j, b = _cell(x4, lo4, st4, n4)
    i1 = i + 1 if n3 > 1 else i
    j1 = j + 1 if n4 > 1 else j
    for k in range(gains.shape[2]):
        out[k] = ((1.0 - a) * ((1.0 - b) * gains[i, j, k] + b * gains[i, j1, k])
                  + a * ((1.0 - b) * gains[i1, j, k] + b * gains[i1, j1, k]))


@njit(cache=True)
def _lookup_many(gains, lo3, st3, lo4, st4, x3, x4, bilinear, out):
    for p in range(x3.shape[0]):
        if bilinear:
            lookup_bilinear(gains, lo3, st3, lo4, st4, x3[p], x4[p], out[p])
        else:
            lookup_nearest(gains, lo3, st3, lo4, st4, x3[p], x4[p], out[p])


def lookup(table: LookupTable, x3_deg, x4_deg_s, method: str = "nearest") -> np.ndarray:
    """Gains at arrays of points (degrees, deg/s); shape ``broadcast + (g,)``."""
    x3, x4 = np.broadcast_arrays(np.asarray(x3_deg, float), np.asarray(x4_deg_s, float))
    out = np.empty((x3.size, table.gains.shape[2]))
    lo3, _, st3 = table.axis("x3")
    lo4, _, st4 = table.axis("x4")
    _lookup_many(np.ascontiguousarray(table.gains, float), lo3, st3 or 1.0, lo4, st4 or 1.0,
                 np.ascontiguousarray(x3).ravel(), np.ascontiguousarray(x4).ravel(),
                 method == "bilinear", out)
    return out.reshape(x3.shape + (table.gains.shape[2],))


# ------------------------------------------------------------------ exact gains on a grid

@njit(cache=True)
def _march(A, G, Q, order, trk, tol, maxit, P_out, start):
    """Track the CARE along ``order`` from position ``start``; stop where it needs scipy."""
    for s in range(start, order.shape[0]):
        c = order[s]
        if _care_track(A[c], G[c], Q, trk, tol, maxit) != 0:
            return s
        P_out[c] = trk[care_mod.T_P]
    return order.shape[0]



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
    trk = care_mod.new_tracker(n, Q)
    failed: dict[int, str] = {}
    s = 0
    while s < len(order):
        s = _march(Af, G, Q, order, trk, tol, maxit, P, s)
        if s == len(order):
            break
        c = int(order[s])
        Pc, why = _robust(Af[c], Bf[c], Q, R, form)
        if Pc is None:
            failed[c] = why
            care_mod.forget(trk)
        else:
            care_mod.place(trk, Pc)
            care_mod.track(Af[c], G[c], Q, trk, tol, maxit)  # accepts and restarts history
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


def _models(problem: Problem, x3_deg: np.ndarray, x4_deg_s: np.ndarray):
    X3, X4 = np.meshgrid(np.radians(x3_deg), np.radians(x4_deg_s), indexing="ij")
    return problem.plant.sdc_grid(X3, X4, problem.design_const, problem.form,
                                  problem.switch_deg)


def linear_gain(problem: Problem) -> np.ndarray:
    """K of the linearised design model (the fixed LQR gain; its K5 is the table's K5)."""
    A0, B0 = problem.plant.linearised(problem.design_const)
    if problem.design == "discrete":  # dlqr on the zero-order hold at the period
        return discrete.same_rows(
            discrete.lqr_sampled(A0, B0, problem.Q, problem.R, problem.design_period_s)[0])
    return care_mod.lqr(A0, B0, problem.Q, problem.R)[0]


def _kind(problem: Problem) -> str:
    """What a table of the problem's control law holds: fixed | sdc-b | freezing."""
    k = problem.controller
    law = LAWS.get(k)
    if law is None or law.table is None:
        raise LutError(f"controller kind {k!r} has no state-dependent gain to tabulate "
                       "(lqr, lqg and freezing kinds do)")
    return law.table


def exact_values(problem: Problem, x3_deg: np.ndarray, x4_deg_s: np.ndarray,
                 what: str = "gains") -> tuple[np.ndarray, dict[tuple[int, int], str]]:
    """Exact table values on the grid x3 x x4: (n3, n4, g) with g = n states
    (gains: the full row K1..Kn of u = -K x) or 4 (ekf-row: P31..P34)."""
    if what not in WHATS:
        raise LutError(f"what must be one of {', '.join(WHATS)}, got {what!r}")
    A, B = _models(problem, np.asarray(x3_deg, float), np.asarray(x4_deg_s, float))
    n3, n4 = A.shape[:2]
    if what == "ekf-row":
        if not problem.plant.has(registry.ESTIMATOR):
            raise LutError("the EKF row (P31..P34) exists for the two-wheeled robot only")
        nv = problem.plant.measured
        A4 = A[..., :nv, :nv]
        C = np.broadcast_to(np.eye(nv), A4.shape)
        P, failed = solve_grid(A4, C, EKF_QK, EKF_RK, form=problem.form)
        vals = P[:, :, 2, :]  # third row of Pk (A.6.15)
    else:
        Rinv = np.linalg.inv(problem.R)
        kind = _kind(problem)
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


def _check_one_row(problem: Problem) -> None:
    K = linear_gain(problem)
    if K.shape[0] > 1 and not np.allclose(K, K[0], rtol=1e-9, atol=1e-12):
        raise LutError("the table stores one gain row (both motors get the same voltage), "
                       "but this R gives the two motors different gains; use R = r I")


def design_sha256(problem: Problem, what: str = "gains") -> str:
    """sha256 of what determines the tabulated numbers: design constants, form, Q, R."""
    doc = {"system": problem.system, "what": what,
           "design_const": [float(f"{v:.12g}") for v in np.ravel(problem.design_const)],
           "form": problem.form, "controller": _kind(problem) if what == "gains" else "ekf",
           "switch_deg": problem.switch_deg if problem.form == "AB" else None}
    if what == "gains":
        doc["Q"] = np.asarray(problem.Q, float).round(12).tolist()
        doc["R"] = np.asarray(problem.R, float).round(12).tolist()
        if problem.design == "discrete":  # (continuous tables keep their old checksum)
            doc["design"] = {"discrete_period_s": float(f"{problem.design_period_s:.12g}")}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def table_from_problem(problem: Problem, x3=None, x4=None, *,
                       include_k5: bool = False, what: str = "gains", name: str | None = None,
                       lookup: str = "nearest", period_s: float | None = None,
                       allow_failures: bool = False) -> LookupTable:
    """Tabulate K1..K4 (or K1..K5, or P31..P34) of a problem over the grid (default: the
    plant's :attr:`~twrctl.models.registry.Plant.table_grid`, the thesis's for the TWR)."""
    plant = problem.plant
    x3 = plant.table_grid[0] if x3 is None else x3
    x4 = plant.table_grid[1] if x4 is None else x4
    for ax, nm in ((x3, "x3"), (x4, "x4")):
        try:
            check_axis(*map(float, ax), nm)
        except ValueError as exc:
            raise LutError(str(exc), field=nm) from None
    x3g, x4g = grid_axis(*x3), grid_axis(*x4)
    if what == "gains":
        _check_one_row(problem)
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


def build_table(scenario, x3=None, x4=None, include_k5: bool = False,
                what: str = "gains", *, source: str | None = None,
                allow_failures: bool = False) -> LookupTable:
    """Tabulate a scenario's controller over the grid (see :func:`table_from_problem`)."""
    from ..sim.setup import problem_from_scenario

    problem = problem_from_scenario(scenario, source=source)
    impl = getattr(scenario, "implementation", None)
    return table_from_problem(
        problem, x3, x4, include_k5=include_k5, what=what, name=scenario.name,
        lookup=impl.lookup if impl is not None else "nearest",
        period_s=impl.period if impl is not None else None, allow_failures=allow_failures)


# ------------------------------------------------------------------ interpolation error

def interpolation_error(table: LookupTable, problem: Problem, what: str | None = None) -> dict:
    """Worst lookup error against exact values at the midpoints of the grid.

    The midpoints are every point of the half-step grid that is not a node (cell
    centres and edge midpoints). Per gain: the largest absolute error, the same
    as a percentage of the gain's largest magnitude in the table, and where.
    """
    what = what or table.meta.get("what", "gains")
    lo3, hi3, st3 = table.axis("x3")
    lo4, hi4, st4 = table.axis("x4")
    f3 = grid_axis(lo3, hi3, st3 / 2)
    f4 = grid_axis(lo4, hi4, st4 / 2)
    exact, failed = exact_values(problem, f3, f4, what)
    g = table.gains.shape[2]
    exact = exact[:, :, :g]
    mid = np.ones(exact.shape[:2], bool)
    mid[::2, ::2] = False
    for (i, j) in failed:
        mid[i, j] = False
    X3, X4 = np.meshgrid(f3, f4, indexing="ij")
    scale = np.nanmax(np.abs(table.gains), axis=(0, 1))
    units = table.meta.get("units") or {}
    out = {"points": int(mid.sum()), "skipped_points": len(failed), "gains": table.gain_names}
    for method in ("nearest", "bilinear"):
        approx = lookup(table, X3[mid], X4[mid], method)
        err = np.abs(approx - exact[mid])
        worst = np.nanargmax(np.where(np.isfinite(err), err, -1), axis=0)
        out[method] = [
            {"gain": table.gain_names[k], "units": units.get(table.gain_names[k], ""),
             "max_abs_si": float(err[worst[k], k]),
             "max_rel_pct": float(100 * err[worst[k], k] / scale[k]) if scale[k] else 0.0,
             "x3_deg": float(X3[mid][worst[k]]), "x4_deg_s": float(X4[mid][worst[k]])}
            for k in range(g)]
    return out


# ------------------------------------------------------------------ a table for a scenario

def check_table(table: LookupTable, problem: Problem, *, grid=None, what: str = "gains",
                source: str | None = None) -> None:
    """Refuse a table that was not made for this design (or this grid)."""
    def bad(msg: str, fld: str | None = None):
        raise LutError(msg, source=source, field=fld)

    sysname = table.meta.get("system")
    if sysname not in (None, problem.system):
        bad(f"the table is for system {sysname!r}, the scenario simulates {problem.system!r}",
            "system")
    ng = table.gains.shape[2]
    nv = problem.plant.measured
    want = (nv, nv + 1) if what == "gains" and problem.plant.integral is not None else (nv,)
    if ng not in want:
        bad(f"the table has {ng} gains per cell ({', '.join(table.gain_names)}); this "
            f"controller needs {' or '.join(map(str, want))}", "gains")
    if what == "gains" and not all(n.startswith("K") for n in table.gain_names):
        bad(f"the table holds {', '.join(table.gain_names)}, not feedback gains K", "gains")
    if grid is not None:
        for name, (lo, hi, step) in zip(("x3", "x4"), grid):
            tlo, thi, tst = table.axis(name)
            if not np.allclose([tlo, thi, tst], [lo, hi, step], rtol=0, atol=1e-9):
                bad(f"the table's {name} grid is {tlo:g}:{thi:g}:{tst:g}, the scenario's "
                    f"implementation.grid.{name} is {lo:g}:{hi:g}:{step:g}", "grid")
    h = table.meta.get("scenario_sha256")
    if h:
        if h != design_sha256(problem, what):
            dT = problem.design_period_s if problem.design == "discrete" else None
            have = {"design": "continuous", "design_period_s": None,  # older tables
                    **{k: v for k, v in table.meta.items() if v is not None}}
            want = {"model": problem.form, "controller": problem.controller}
            if what == "gains":
                want.update(design=problem.design, design_period_s=dT)
            diffs = [f"{k} {have[k]!r} (scenario: {v!r})" for k, v in want.items()
                     if k in have and have[k] != v]
            why = "; ".join(diffs) if diffs else "the design parameters, Q or R differ"
            bad(f"the table was built for another design ({why}); rebuild it with "
                "`twrctl lut` for this scenario", "scenario_sha256")
        return
    # no design checksum (thesis CSV layout): check the upright cell against the design
    i = int(np.argmin(np.abs(table.x3_deg)))
    j = int(np.argmin(np.abs(table.x4_deg_s)))
    exact, _ = exact_values(problem, table.x3_deg[i:i + 1], table.x4_deg_s[j:j + 1], what)
    got, ref = table.gains[i, j, :4], exact[0, 0, :4]
    if not np.allclose(got, ref, rtol=0.01, atol=0.01 * np.abs(ref).max()):
        bad(f"the table carries no design checksum and its upright cell {np.round(got, 4)} "
            f"differs from this design's gains {np.round(ref, 4)} by more than 1%", "table")
