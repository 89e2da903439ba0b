"""Run a :class:`~twrctl.sim.problem.Problem`: drive the kernel, judge the run.

``simulate(problem)`` returns a :class:`~.result.SimResult` with the recorded trace
(plain NumPy arrays), summary metrics and a :class:`~.result.Judgement` (its
:class:`~.result.Verdict`, when and why). When the compiled tracker asks for a
solution, it is offered a numpy candidate (:func:`~twrctl.control.care.care_eig`)
to refine and certify; scipy's CARE (imported only then) is called when that
fails, and at every step with ``solver="scipy"``, the reference path.
"""
from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from ..control import acceptance, care as care_mod, tracker as tracking
from ..models import soft as _soft
from ..models import registry
from . import codes as C
from .kernel import (HOLD_CTRL, HOLD_K5, HOLD_KALMAN, Config, Model, Record, Request,
                     Requests, Spec, State, Trackers, Workspace, kernel, new_metrics,
                     workspace)
from .law import ITERATION, SAMPLED
from .problem import Problem
from .metrics import held_metrics, metrics_dict
from .result import Judgement, SimResult, Verdict, diverged_reason, judge, recorded


def measurement_errors(problem: Problem) -> np.ndarray:
    """Additive errors on the 4 measured states at every step (sensor models)."""
    n = problem.n_steps + 1
    err = np.zeros((n, problem.plant.measured))
    t = np.arange(n) * problem.dt
    for s in problem.sensors:
        col = err[:, s.state]
        col += s.bias + s.drift * t
        if s.noise != "none" and s.spread > 0:
            rng = np.random.default_rng(s.seed)
            draw = (rng.uniform(-s.spread, s.spread, n) if s.noise == "uniform"
                    else rng.normal(0.0, s.spread, n))
            mask = (np.arange(n) % max(1, s.every)) == 0
            col += np.where(mask, draw, 0.0)
    return err


def _request(n, m, R) -> Request:
    """(A, B, Q, R) of a CARE the kernel hands back to the robust solver."""
    return Request(np.zeros((n, n)), np.zeros((n, m)), np.zeros((n, n)),
                   np.array(np.atleast_2d(R), dtype=float).reshape(m, m))


class _Extended:
    """The steps solved in extended precision (:mod:`twrctl.control.care_ext`): warm
    starts from the previous steps' solutions, counts for the statistics."""

    def __init__(self):
        self.steps = 0
        self.first = None
        self.max_cond = 0.0
        self.digits = 0
        self.seconds = 0.0
        self.hist: dict[int, tuple[int, list]] = {}  # tracker -> (step, mp solutions)
        self.last_cond: dict[int, float] = {}  # tracker -> cond(P) of its last solve
        self.failed: dict[int, int] = {}  # tracker -> step of its last failed attempt

    def solve(self, trk, k: int, i: int, A, B, Q, R) -> bool:
        """Solve tracker ``k``'s CARE at step ``i`` and place it; False (at once, if this
        step already failed) when no extended-precision solution is certified."""
        if self.failed.get(k) == i:
            return False
        t0 = time.perf_counter()
        step, hist = self.hist.get(k, (-2, []))
        if step != i - 1:  # not consecutive: start from the tracker's last solution
            hist = []
        start = hist if hist else trk.H[trk.meta[tracking.M_HEAD]]
        hint = self.last_cond.get(k, 0.0) if hist else tracking.last_cond(trk)
        if not math.isfinite(hint):  # not resolved in double: the last extended solve's
            hint = self.last_cond.get(k, 0.0)
        hint = max(hint, acceptance.COND_DOUBLE)
        from ..control import care_ext  # (extended precision: the soft constraint's CAREs)
        sol = care_ext.solve(A, B, Q, R, start, cond_hint=hint)
        if sol is None and len(hist) > 1:  # the extrapolation misled: from the last one
            sol = care_ext.solve(A, B, Q, R, hist[-1:], cond_hint=hint)
        self.seconds += time.perf_counter() - t0
        if sol is None:
            self.hist.pop(k, None)
            self.failed[k] = i
            return False
        self.hist[k] = (i, (hist + [sol.P_fx])[-3:])
        self.last_cond[k] = sol.cond
        tracking.place(trk, sol.P, sol.cond)
        self.steps += 1
        self.first = i if self.first is None else self.first
        self.max_cond = max(self.max_cond, sol.cond)
        self.digits = max(self.digits, sol.digits)
        return True

    def stats(self) -> dict:
        if not self.steps:
            return {}
        return {"care_extended_solves": self.steps,
                "care_extended_seconds": round(self.seconds, 3),
                "care_extended_max_cond_P": self.max_cond}


#: on_solver_failure: hold: after a failed solve the gain is held for 1, 2, 4 ... steps
#: before the next attempt, at most HOLD_RETRY_MAX_S (a failing attempt costs a numpy
#: candidate, a Newton rescue and a scipy call, 2-6 ms: held steps must not each pay
#: one; an embedded controller re-solves at most once a period, the EV3's is 10 ms)
HOLD_RETRY_MAX_S = 0.01


class _Holds:
    """The held CAREs of a run (on_solver_failure: hold): how long to hold each before
    retrying (doubling while consecutive attempts fail), the attempts made."""

    def __init__(self, dt: float):
        self.most = max(1, int(round(HOLD_RETRY_MAX_S / dt)))
        self.span: dict[int, int] = {}  # hold slot -> steps of its current hold
        self.retry_at: dict[int, int] = {}  # hold slot -> step its hold ends
        self.attempts = 0

    def hold(self, held: np.ndarray, slot: int, i: int) -> None:
        """Hold slot's gain from step i (``held``: the kernel's State.held)."""
        n = self.span.get(slot, 0)
        n = min(2 * n, self.most) if self.retry_at.get(slot) == i and n else 1
        self.span[slot] = n
        self.retry_at[slot] = i + n
        held[slot] = n
        self.attempts += 1


def _accepted(A, B, R, P) -> bool:
    """The acceptance rule (:func:`twrctl.control.acceptance.accepts`) for a request's P."""
    return acceptance.accepts(A, care_mod.gram(B, R), P)


#: the driver's rescue (:func:`_rescue`): Newton-Kleinman steps, and the relative size of
#: the last correction at which it has converged
RESCUE_IT = 12
RESCUE_TOL = 1e-12


def _rescue(trk, r) -> bool:
    """Exact Newton-Kleinman from the tracker's last accepted solution, placed when it
    converges to a P the acceptance rule accepts (:func:`twrctl.control.acceptance.accepts`).
    For the trackers that do not rescue in compiled code (the soft constraint's CAREs):
    their certificate needs a Cholesky factor of P, which fails once cond(P) passes 1e16,
    where the closed loop can still be Hurwitz by a wide margin."""
    P0 = trk.H[trk.meta[tracking.M_HEAD]]
    if not P0.any():
        return False
    G = care_mod.gram(r.B, r.R)
    P = care_mod.newton(r.A, G, r.Q, P0, RESCUE_TOL, RESCUE_IT, give_up=True)
    if P is None or not acceptance.accepts(r.A, G, P):
        return False
    tracking.place(trk, P)
    return True


def config(p: Problem, *, record: bool = True, stop_early: bool = False) -> Config:
    """The kernel's :class:`~.kernel.Config` of a problem (SI units: angles in rad)."""
    pl = p.plant
    has_int = pl.integral is not None  # the thesis's integral conventions apply
    conv = p.conventions
    est = p.estimator
    crit = p.criterion
    n_steps = p.n_steps
    ctrl, soft, est_code = C.kernel_codes(p.law)  # (the law's codes: one place)
    return Config(
        plant=registry.code(p.system), ctrl=ctrl, soft=soft, est=est_code,
        form=int(pl.forms.get(p.form, 0)),
        sat=C.SAT_HARD if p.saturation == "hard" else C.SAT_NONE,
        integ=C.INTEG_EULER if p.integrator == "euler" else C.INTEG_RK4,
        gain_lag=bool(conv.gain_lag and has_int),
        thesis_int=bool(conv.thesis_integral and has_int),
        clamp=bool(conv.clamp_pitch), gain_at_true=bool(p.gain_at_true_state),
        robust_only=p.solver == "scipy", stop_early=bool(stop_early),
        phi_var=_soft.PHI_CLAMP if p.soft.phi == "clamp" else _soft.PHI_SINE,
        k5_thesis=p.soft.k5 == "thesis", est_at_true=est.linearise_at == "true",
        est_dual=est.riccati == "dual", est_plant_step=est.step == "plant",
        n_steps=int(n_steps),
        rec_every=int(max(1, int(p.record_every)) if record else n_steps + 1),
        i_win=p.window_start, maxit=8,
        dt=float(p.dt), switch=math.radians(p.switch_deg), vmax=float(p.vmax),
        tol=float(p.care_tol), pitch_tol=math.radians(crit.pitch_tol_deg),
        rate_tol=math.radians(crit.rate_tol_deg_s), bound=float(crit.bound),
        x6_bound=math.inf if crit.x6_bound is None else float(crit.x6_bound),
        R11=float(np.atleast_2d(p.R)[0, 0]))


def _bits_for(cond: float) -> int:
    from ..control import care_ext
    return care_ext.bits_for(cond)


class _Run(NamedTuple):
    """The kernel's arguments for one run (besides its Config and start step)."""
    mod: Model
    state: State
    trks: Trackers
    req: Requests
    rec: Record
    met: np.ndarray
    ws: Workspace


def _record(p: Problem, cfg: Config, record: bool) -> Record:
    """The trace buffers: one row every ``cfg.rec_every`` steps (none unrecorded)."""
    nx, mc, mp, nv = p.n_states, p.n_inputs, p.n_plant_inputs, p.plant.measured
    n_rec = (p.n_steps // cfg.rec_every + 1) if record else 0
    return Record(t=np.zeros(n_rec), X=np.zeros((n_rec, nx)), Uc=np.zeros((n_rec, mc)),
                  Ua=np.zeros((n_rec, mp)), K=np.zeros((n_rec, mc, nx)),
                  Xh=np.zeros((n_rec, nv)), Y=np.zeros((n_rec, nv)),
                  C=np.full(n_rec, np.nan), H=np.zeros(n_rec))


def _arguments(p: Problem, cfg: Config, record: bool) -> _Run:
    """The kernel's arguments of a problem: its numbers, initial state, trackers, the
    requests they hand back, the trace buffers, the metrics record, scratch arrays."""
    nx, mc, mp = p.n_states, p.n_inputs, p.n_plant_inputs
    pl = p.plant
    nv = pl.measured  # the states measured and fed back
    law = p.law
    est = p.estimator
    x = np.zeros(nx)
    x[:len(p.x0)] = np.asarray(p.x0) * (1.0 + p.x0_perturbation)
    merr = measurement_errors(p)
    v = x[:nv] + merr[0]
    ne = nv + 1 if p.filter_x6 else nv  # the filter's states (A.6.12's: and x6)
    xhat = np.append(x[:nv], x[pl.n_states:pl.n_states + ne - nv])
    fbmask = np.zeros(nv, dtype=np.int64)
    if law.filtered:
        fbmask[list(est.replace)] = 1
        v[fbmask == 1] = xhat[:nv][fbmask == 1]
    state = State(x=x, cs=np.zeros(2), Klag=np.zeros((mc, nx)), v=v, xhat=xhat, dxh=np.zeros(ne),
                  held=np.zeros(3, dtype=np.int64))
    Q = np.ascontiguousarray(p.Q, dtype=float)
    R = np.atleast_2d(p.R)
    # (the loop's filter weights are ne x ne)
    Qk, Rk = p.filter_weights() if law.filtered else (np.eye(ne), np.eye(ne))
    nk = 6 if law.soft else len(p.x0)
    # (the tracker keeps certifying in double wherever its Cholesky certificate holds;
    # cond_cap=True would send every step with cond(P) >= 1e13 to extended precision,
    # about 15x more extended steps near the soft limit: measured, not the default)
    trks = Trackers(ctrl=tracking.new_tracker(nk, Q=None if law.soft else Q,
                                              rescue=not law.soft),
                    k5=tracking.new_tracker(6, rescue=False),
                    kalman=tracking.new_tracker(ne, Q=Qk))
    mreq = 1 if law.soft else R.shape[0]
    Ra = [[float(p.soft.Ra)]]
    req = Requests(ctrl=_request(nk, mreq, Ra if law.soft else R), k5=_request(6, 1, Ra),
                   kalman=_request(ne, ne, Rk))
    Kf_fix = np.zeros((ne, ne)) if est.Kf is None else np.ascontiguousarray(est.Kf, float)
    mod = Model(cp=p.plant_const, cd=p.design_const,
                ce=p.plant_const if est.model_const is None else est.model_const,
                Kfix=(np.ascontiguousarray(p.K, float) if law.fixed else np.zeros((mc, nk))),
                Plin=np.ascontiguousarray(p.P_lin, float), Q=Q, Rinv=np.linalg.inv(R),
                Kf_fix=Kf_fix, Wk=np.ascontiguousarray(Qk, float),
                Vinv=np.linalg.inv(Rk), fbmask=fbmask, merr=merr)
    ws = workspace(nx, pl.n_states, mp, mc, Kf_fix, nv, ne, soft_Q=Q if law.soft else None,
                   Ra=float(p.soft.Ra))
    return _Run(mod, state, trks, req, _record(p, cfg, record), new_metrics(), ws)


def _drive(p: Problem, cfg: Config, a: _Run, ext: _Extended, holds: _Holds):
    """Run the kernel to its end, answering each CARE it hands back: (step, status,
    Judgement of a solver failure or None)."""
    state, trks, req, x = a.state, a.trks, a.req, a.state.x
    # the tracker and request each "needs the robust solver" status names, and what fails
    needs = {C.ST_NEED_CARE: (trks.ctrl, req.ctrl, "controller", Verdict.CONTROLLER_FAILURE),
             C.ST_NEED_K5: (trks.k5, req.k5, "K5-helper", Verdict.CONTROLLER_FAILURE),
             C.ST_NEED_KALMAN: (trks.kalman, req.kalman, "Kalman-filter",
                                Verdict.ESTIMATOR_FAILURE)}
    slots = {C.ST_NEED_CARE: HOLD_CTRL, C.ST_NEED_K5: HOLD_K5, C.ST_NEED_KALMAN: HOLD_KALMAN}
    hold = p.on_solver_failure == "hold"
    # steps the tracker cannot certify and double precision does not resolve are solved
    # in extended precision (the soft constraint's CARE: cond(P) far beyond 1e16)
    extended = p.precision == "extended"
    run = kernel(Spec.of(cfg))  # the loop compiled for this plant / controller / estimator
    robust_only = cfg.robust_only
    offered: dict[int, int] = {}  # status -> step of its tracker's last fast candidate
    i = 0
    verdict = None
    while True:
        i, status = run(cfg, a.mod, state, trks, req, a.rec, a.met, a.ws, i)
        if status in needs:
            t, r, what, failure = needs[status]
            k = status
            # where double precision does not resolve the last solution, extended
            # precision first; otherwise numpy's candidate for the tracker to refine and
            # certify, then the reference (scipy, imported only then)
            beyond = extended and tracking.last_cond(t) >= acceptance.COND_DOUBLE
            if beyond and ext.solve(t, k, i, r.A, r.B, r.Q, r.R):
                continue
            if offered.get(k) != i and not robust_only:
                offered[k] = i
                P = care_mod.care_eig(r.A, care_mod.gram(r.B, r.R), r.Q)
                if P is not None:
                    tracking.offer(t, P)
                    continue
            if not robust_only and t.meta[tracking.M_NO_RESCUE] and _rescue(t, r):  # (soft)
                continue
            try:
                P = care_mod.care(r.A, r.B, r.Q, r.R)
                if not _accepted(r.A, r.B, r.R, P):
                    ab, rnd = acceptance.hurwitz_margin(r.A, care_mod.gram(r.B, r.R), P)
                    raise care_mod.CareError(
                        f"its solution is not accepted: the closed loop's largest Re(eig) "
                        f"{ab:.3g} is not below -{acceptance.HURWITZ_MARGIN:g} x its rounding "
                        f"{rnd:.2g}")
            except care_mod.CareError as exc:
                if extended and ext.solve(t, k, i, r.A, r.B, r.Q, r.R):
                    continue
                if hold and t.H[t.meta[tracking.M_HEAD]].any():  # a gain to keep
                    holds.hold(state.held, slots[status], i)
                    continue
                extra = f"; x6 = {x[5]:.3g} V" if p.is_soft else ""
                cond = tracking.last_cond(t)
                how = (f"neither scipy's Schur solver ({exc}) nor extended precision "
                       f"(fixed point, {_bits_for(cond)} bits, "
                       f"with the Newton correction in double) found a certified "
                       f"stabilising solution"
                       if extended else f"scipy's Schur solver gave no accepted solution "
                       f"({exc})")
                verdict = Judgement(failure, i * p.dt,
                                    f"the {what} CARE: the tracker could not certify a "
                                    f"solution and {how}; cond(P) of the last accepted "
                                    f"solution {cond:.2g}{extra}", x.tolist())
                break
            if extended and acceptance.cond(0.5 * (P + P.T)) >= acceptance.COND_DOUBLE \
                    and ext.solve(t, k, i, r.A, r.B, r.Q, r.R):  # scipy's P is not resolved
                continue
            tracking.place(t, P)
            continue
        break
    return i, status, verdict


def simulate(problem: Problem, *, record: bool = True, stop_early: bool = False) -> SimResult:
    """Simulate one problem. ``stop_early`` ends the run as soon as the verdict
    can no longer be "stabilised" (used by sweeps; the trace is then partial)."""
    p = problem
    if p.law.loop == SAMPLED:  # sampled, table-driven: the robot's controller
        from .sampled import simulate_sampled
        impl, table = p.implementation
        if isinstance(table, Exception):
            raise table
        return simulate_sampled(p, impl, table, record=record, stop_early=stop_early)
    if p.law.loop == ITERATION:  # the iteration scheme runs its own loop
        from .iteration import simulate_iteration
        return simulate_iteration(p, record=record, stop_early=stop_early)
    cfg = config(p, record=record, stop_early=stop_early)
    a = _arguments(p, cfg, record)
    ext, holds = _Extended(), _Holds(p.dt)
    i, status, verdict = _drive(p, cfg, a, ext, holds)
    return _result(p, cfg, a, i, status, verdict, ext, holds)


def _result(p: Problem, cfg: Config, a: _Run, i: int, status: int, verdict, ext: _Extended,
            holds: _Holds) -> SimResult:
    """The run's result: its verdict (a solver failure's, else judged), metrics, solver
    statistics and the recorded trace."""
    x, met, rec, trks = a.state.x, a.met, a.rec, a.trks
    crit = p.criterion
    metrics = metrics_dict(met, p.dt, p)
    if verdict is None:
        why = ""
        if status == C.ST_DIVERGED:
            if p.is_soft and np.all(np.abs(x[:5]) <= crit.bound):
                why = (f"the constraint state x6 = {x[5]:.3g} V left its bound "
                       f"criterion.x6_bound = {crit.x6_bound:g} V" if np.isfinite(x[5])
                       else "the constraint state x6 became non-finite")
            else:
                why = diverged_reason(p.plant, x, crit.bound, p.conventions.clamp_pitch)
        verdict = judge(status, metrics, crit, time_s=i * p.dt, duration_s=p.duration,
                        window_rad=(met[0]["win_pitch"], met[0]["win_rate"]), reason=why,
                        state=x.tolist() if status == C.ST_DIVERGED else None)
    n_done = recorded(status, i, cfg.rec_every, rec.t.shape[0])
    stats = {}
    for name, t in (("care", trks.ctrl), ("k5_care", trks.k5), ("kalman_care", trks.kalman)):
        st = tracking.stats(t)
        if st["calls"]:
            stats.update({f"{name}_{k}": v for k, v in st.items()})
    stats.update(ext.stats())
    if ext.steps and verdict.outcome != Verdict.CONTROLLER_FAILURE:
        verdict.reason += (f"; {ext.steps} steps needed extended precision "
                           f"({ext.digits} digits, from t = {ext.first * p.dt:.4g} s), "
                           f"largest cond(P) {ext.max_cond:.2g}")
    if p.is_soft:
        metrics["peak_x6_V"] = float(max(met[0]["peak_x6"], abs(x[5])))
    metrics.update(held_metrics(met, p.dt))
    if holds.attempts:
        stats["care_hold_attempts"] = holds.attempts
    res = SimResult(p, rec.t[:n_done], rec.X[:n_done], rec.Uc[:n_done], rec.Ua[:n_done],
                    rec.K[:n_done], verdict, metrics, stats)
    if p.is_soft:
        res.cond_P = rec.C[:n_done]
    res.held = rec.H[:n_done].astype(bool)
    if p.law.filtered or p.sensors:
        res.xhat = rec.Xh[:n_done]
        res.y = rec.Y[:n_done]
    return res
