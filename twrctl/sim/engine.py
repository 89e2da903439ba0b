"""Run a :class:`~twrctl.sim.problem.Problem`: drive the kernel, judge the run.

``simulate(problem)`` returns a :class:`SimResult` with the recorded trace
(plain NumPy arrays), summary metrics and a :class:`Verdict`. The robust
scipy CARE is called here whenever the compiled tracker asks for it (and at
every step with ``solver="scipy"``, the reference path).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..control import care as care_mod
from ..control import care_ext
from ..models import kinds, registry
from . import codes as C
from .kernel import Spec, kernel, workspace
from .problem import Problem

STABILISED = "stabilised"
NOT_SETTLED = "not settled"
DIVERGED = "diverged"
CONTROLLER_FAILURE = "controller failure"
ESTIMATOR_FAILURE = "estimator failure"


@dataclass
class Verdict:
    outcome: str  # one of the four constants above
    time: float | None  # when it was decided (divergence / failure / last unsettled)
    reason: str = ""
    state: list[float] | None = None  # the state at a failure

    @property
    def stabilised(self) -> bool:
        return self.outcome == STABILISED


@dataclass
class SimResult:
    problem: Problem
    t: np.ndarray
    x: np.ndarray  # (samples, states), SI (rad, rad/s, m)
    u_cmd: np.ndarray  # commanded input before saturation
    u: np.ndarray  # applied input
    K: np.ndarray  # (samples, inputs, states) gain used at each sample
    verdict: Verdict
    metrics: dict = field(default_factory=dict)
    solver_stats: dict = field(default_factory=dict)
    xhat: np.ndarray | None = None  # estimated physical states (when there is a filter)
    y: np.ndarray | None = None  # the 4 states as the controller saw them
    iterates: np.ndarray | None = None  # iteration scheme: (iteration, sample, state)
    cond_P: np.ndarray | None = None  # soft constraint: cond(P) of its CARE per sample


def metric_keys(system: str = "twr", soft: bool = False) -> dict[str, str]:
    """The unit-suffixed names of the peaks whose unit depends on the plant:
    ``position`` (wheel angle in rad, or cart position in m; None for a plant without
    one), ``u`` (applied input, V or N) and ``u_cmd`` (commanded input; with the soft
    constraint the command is w = dx6/dt in V/s)."""
    pl = registry.get(system)
    u = _suffix(pl.input_unit)
    pos = None if pl.position is None else "peak_position_" + _suffix(pl.states[pl.position].unit)
    return {"position": pos, "u": f"peak_u_{u}",
            "u_cmd": "peak_u_cmd_" + (f"{u}_s" if soft else u)}


def _suffix(unit: str) -> str:
    return unit.replace("/", "_").replace(" ", "_")


def metric_names() -> list[str]:
    """Every key a simulation's ``metrics`` can have, over all plants."""
    keys = ["peak_pitch_deg", "peak_pitch_rate_deg_s", "settling_time_s",
            "final_window_peak_pitch_deg", "final_window_peak_rate_deg_s", "steps_run",
            "peak_x6_V", "controller_ticks", "iterations", "convergence"]
    for system in registry.names():
        for soft in ((False, True) if registry.get(system).has(registry.SOFT) else (False,)):
            keys += [k for k in metric_keys(system, soft).values() if k and k not in keys]
    return keys


def metric_units(name: str) -> str:
    """The unit a metric's name ends with (``peak_u_cmd_V_s`` -> ``V/s``)."""
    for suffix, unit in (("_deg_s", "deg/s"), ("_V_s", "V/s"), ("_deg", "deg"),
                         ("_rad", "rad"), ("_V", "V"), ("_N", "N"), ("_m", "m"),
                         ("_s", "s")):
        if name.endswith(suffix):
            return unit
    return "1"


def _metrics_dict(met: np.ndarray, dt: float, p: Problem | None = None) -> dict:
    last = int(met[C.MET_LAST_UNSETTLED])
    names = metric_keys(p.system if p else "twr", bool(p and p.is_soft))
    out = {
        "peak_pitch_deg": math.degrees(met[C.MET_PEAK_PITCH]),
        "peak_pitch_rate_deg_s": math.degrees(met[C.MET_PEAK_RATE]),
        names["position"]: float(met[C.MET_PEAK_POS]),
        names["u_cmd"]: float(met[C.MET_PEAK_UCMD]),
        names["u"]: float(met[C.MET_PEAK_UAPP]),
        "settling_time_s": (last + 1) * dt if last >= 0 else 0.0,
        "final_window_peak_pitch_deg": math.degrees(met[C.MET_WIN_PITCH]),
        "final_window_peak_rate_deg_s": math.degrees(met[C.MET_WIN_RATE]),
        "steps_run": int(met[C.MET_LAST_STEP]),
    }
    out.pop(None, None)  # a plant without a position
    return out


def _metrics_from_trace(p: Problem, t, x, u_cmd, u):
    """Metrics and verdict of a full-rate trajectory computed outside the kernel."""
    crit = p.criterion
    fin = np.all(np.isfinite(x), axis=1)
    xs = x[fin]
    pt, rt = math.radians(crit.pitch_tol_deg), math.radians(crit.rate_tol_deg_s)
    pl = p.plant
    pi, ri = pl.pitch, pl.rate
    unsettled = np.nonzero((np.abs(xs[:, pi]) >= pt) | (np.abs(xs[:, ri]) >= rt))[0]
    win = t[fin] >= p.duration - crit.window - 1e-12
    names = metric_keys(p.system, p.is_soft)
    metrics = {
        "peak_pitch_deg": math.degrees(np.abs(xs[:, pi]).max()),
        "peak_pitch_rate_deg_s": math.degrees(np.abs(xs[:, ri]).max()),
        names["position"]: float(np.abs(xs[:, pl.position or 0]).max()),
        names["u_cmd"]: float(np.nanmax(np.abs(u_cmd))),
        names["u"]: float(np.nanmax(np.abs(u))),
        "settling_time_s": float((unsettled[-1] + 1) * p.dt) if len(unsettled) else 0.0,
        "final_window_peak_pitch_deg": math.degrees(np.abs(xs[win, pi]).max()) if win.any()
        else float("nan"),
        "final_window_peak_rate_deg_s": math.degrees(np.abs(xs[win, ri]).max()) if win.any()
        else float("nan"),
        "steps_run": int(fin.sum()) - 1,
    }
    metrics.pop(None, None)
    ok = fin.all() and metrics["final_window_peak_pitch_deg"] < crit.pitch_tol_deg and \
        metrics["final_window_peak_rate_deg_s"] < crit.rate_tol_deg_s
    verdict = (Verdict(STABILISED, metrics["settling_time_s"], "inside the settling band "
                       "over the judged window") if ok else
               Verdict(NOT_SETTLED, p.duration, "outside the settling band in the judged "
                       "window"))
    return metrics, verdict


def measurement_errors(problem: Problem) -> np.ndarray:
    """Additive errors on the measured states at every step (sensor models)."""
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


def _request(n, m, R):
    """(A, B, Q, R) of a CARE the kernel hands back to the robust solver."""
    return (np.zeros((n, n)), np.zeros((n, m)), np.zeros((n, n)),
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
        start = hist if hist else trk[care_mod.T_H][trk[care_mod.T_META][care_mod.M_HEAD]]
        hint = self.last_cond.get(k, 0.0) if hist else care_mod.last_cond(trk)
        if not math.isfinite(hint):  # not resolved in double: the last extended solve's
            hint = self.last_cond.get(k, 0.0)
        hint = max(hint, care_mod.COND_DOUBLE)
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
        care_mod.place(trk, sol.P, sol.cond)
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


def simulate(problem: Problem, *, record: bool = True, stop_early: bool = False) -> SimResult:
    """Simulate one problem. ``stop_early`` ends the run as soon as the verdict
    can no longer be "stabilised" (used by sweeps; the trace is then partial)."""
    p = problem
    if p.implementation is not None:  # sampled, table-driven: the robot's controller
        from .sampled import simulate_sampled
        impl, table = p.implementation
        if isinstance(table, Exception):
            raise table
        return simulate_sampled(p, impl, table, record=record, stop_early=stop_early)
    if not kinds.LAWS[p.controller].engine:  # the iteration scheme runs its own loop
        from .iteration import simulate_iteration
        return simulate_iteration(p, record=record, stop_early=stop_early)
    nx, mc, mp = p.n_states, p.n_inputs, p.n_plant_inputs
    pl = p.plant
    nv = pl.measured
    n_steps = p.n_steps
    crit = p.criterion
    rec_every = max(1, int(p.record_every))
    n_rec = (n_steps // rec_every + 1) if record else 0
    t_rec = np.zeros(n_rec)
    X_rec = np.zeros((n_rec, nx))
    Uc_rec = np.zeros((n_rec, mc))
    Ua_rec = np.zeros((n_rec, mp))
    K_rec = np.zeros((n_rec, mc, nx))
    Xh_rec = np.zeros((n_rec, nv))
    Y_rec = np.zeros((n_rec, nv))
    C_rec = np.full(n_rec, np.nan)

    has_int = pl.integral is not None  # the thesis's integral conventions apply
    conv = p.conventions
    est = p.estimator
    ci = np.zeros(C.N_CI, dtype=np.int64)
    ci[C.CI_PLANT] = registry.code(p.system)
    ci[C.CI_CTRL] = C.CTRL[p.controller]
    ci[C.CI_FORM] = pl.forms.get(p.form, 0)
    ci[C.CI_SAT] = C.SAT_HARD if p.saturation == "hard" else C.SAT_NONE
    ci[C.CI_INTEG] = C.INTEG_EULER if p.integrator == "euler" else C.INTEG_RK4
    ci[C.CI_GAIN_LAG] = int(conv.gain_lag and has_int)
    ci[C.CI_THESIS_INT] = int(conv.thesis_integral and has_int)
    ci[C.CI_CLAMP] = int(conv.clamp_pitch)
    ci[C.CI_ROBUST_ONLY] = int(p.solver == "scipy")
    ci[C.CI_STOP_EARLY] = int(stop_early)
    ci[C.CI_SOFT] = int(p.is_soft)
    ci[C.CI_PHI_VAR] = 1 if p.soft.phi == "clamp" else 0
    ci[C.CI_K5_MODE] = 1 if p.soft.k5 == "thesis" else 0
    ci[C.CI_EST] = C.EST[est.kind]
    ci[C.CI_EST_AT_TRUE] = int(est.linearise_at == "true")
    ci[C.CI_REC_EVERY] = rec_every if record else n_steps + 1
    ci[C.CI_N_STEPS] = n_steps
    ci[C.CI_I_WIN] = int(math.ceil((p.duration - crit.window) / p.dt - 1e-9))
    ci[C.CI_MAXIT] = 8
    ci[C.CI_GAIN_AT_TRUE] = int(p.gain_at_true_state)
    ci[C.CI_EST_DUAL] = int(est.riccati == "dual")
    cf = np.zeros(C.N_CF)
    cf[C.CF_SWITCH] = math.radians(p.switch_deg)
    cf[C.CF_VMAX] = float(p.vmax)
    cf[C.CF_DT] = float(p.dt)
    cf[C.CF_TOL] = float(p.care_tol)
    cf[C.CF_PITCH_TOL] = math.radians(crit.pitch_tol_deg)
    cf[C.CF_RATE_TOL] = math.radians(crit.rate_tol_deg_s)
    cf[C.CF_BOUND] = float(crit.bound)
    cf[C.CF_X6_BOUND] = math.inf if crit.x6_bound is None else float(crit.x6_bound)
    cf[C.CF_RA] = float(p.soft.Ra)
    cf[C.CF_R11] = float(np.atleast_2d(p.R)[0, 0])

    x = np.zeros(nx)
    x[:len(p.x0)] = p.x0
    cs = np.zeros(4)
    Klag = np.zeros((mc, nx))
    merr = measurement_errors(p)
    v = x[:nv] + merr[0]
    xhat = x[:nv].copy()
    fbmask = np.zeros(nv, dtype=np.int64)
    if est.kind != "none":
        fbmask[list(est.replace)] = 1
        v[fbmask == 1] = xhat[fbmask == 1]
    dxh = np.zeros(nv)
    Q = np.ascontiguousarray(p.Q, dtype=float)
    R = np.atleast_2d(p.R)
    Rinv = np.linalg.inv(R)
    nk = 6 if p.is_soft else len(p.x0)
    # steps the tracker cannot certify and double precision does not resolve are solved
    # in extended precision (the soft constraint's CARE: cond(P) far beyond 1e16)
    extended = p.precision == "extended"
    # (the tracker keeps certifying in double wherever its Cholesky certificate holds;
    # cond_cap=True would send every step with cond(P) >= 1e13 to extended precision,
    # about 15x more extended steps near the soft limit: measured, not the default)
    trk = care_mod.new_tracker(nk, Q=None if p.is_soft else Q, rescue=not p.is_soft)
    trk5 = care_mod.new_tracker(6, rescue=False)
    Vinv = np.linalg.inv(est.Rk if est.kind != "none" else np.eye(nv))
    trkf = care_mod.new_tracker(nv, Q=est.Qk if est.kind != "none" else np.eye(nv))
    mreq = 1 if p.is_soft else R.shape[0]
    Ra = [[float(p.soft.Ra)]]
    req = (_request(nk, mreq, Ra if p.is_soft else R), _request(6, 1, Ra),
           _request(nv, nv, est.Rk if est.kind != "none" else np.eye(nv)))
    Kfix = np.zeros((mc, nk))
    if kinds.LAWS[p.controller].fixed_gain:
        Kfix = np.ascontiguousarray(p.K, float)
    Kf_fix = np.zeros((nv, nv)) if est.Kf is None else np.ascontiguousarray(est.Kf, float)
    ce = p.plant_const if est.model_const is None else est.model_const
    Plin = np.ascontiguousarray(p.P_lin, float)
    Qk = np.ascontiguousarray(est.Qk if est.kind != "none" else np.eye(nv), float)
    met = np.zeros(C.N_METRICS)
    met[C.MET_LAST_UNSETTLED] = -1
    trackers = {C.ST_NEED_CARE: (trk, 0), C.ST_NEED_K5: (trk5, 1),
                C.ST_NEED_KALMAN: (trkf, 2)}

    ws = workspace(nx, pl.n_states, mp, mc, Kf_fix, nv)
    run = kernel(Spec.of(ci))  # the loop compiled for this plant / controller / estimator
    robust_only = p.solver == "scipy"
    ext = _Extended()
    offered: dict[int, int] = {}  # tracker -> step of its last fast candidate
    i = 0
    verdict = None
    while True:
        i, status = run(ci, cf, p.plant_const, p.design_const, ce, Kfix, Plin, Q, Rinv,
                        Kf_fix, Qk, Vinv, fbmask, merr,
                        x, cs, Klag, v, xhat, dxh, trk, trk5, trkf, req,
                        t_rec, X_rec, Uc_rec, Ua_rec, K_rec, Xh_rec, Y_rec, C_rec, met, ws, i)
        if status in trackers:
            t, k = trackers[status]
            rA, rB, rQ, rR = req[k]
            # where double precision does not resolve the last solution, extended
            # precision first; otherwise a fast double candidate, then the reference
            beyond = extended and care_mod.last_cond(t) >= care_mod.COND_DOUBLE
            if beyond and ext.solve(t, k, i, rA, rB, rQ, rR):
                continue
            if offered.get(k) != i and not robust_only:
                offered[k] = i
                P = care_mod.care_schur(rA, rB @ np.linalg.solve(rR, rB.T), rQ)
                if P is not None:
                    care_mod.offer(t, P)
                    continue
            try:
                P = care_mod.care(rA, rB, rQ, rR)
            except care_mod.CareError as exc:
                if extended and ext.solve(t, k, i, rA, rB, rQ, rR):
                    continue
                what = {0: "controller", 1: "K5-helper", 2: "Kalman-filter"}[k]
                outcome = ESTIMATOR_FAILURE if k == 2 else CONTROLLER_FAILURE
                extra = f"; x6 = {x[5]:.3g} V" if p.is_soft else ""
                cond = care_mod.last_cond(t)
                how = (f"neither scipy's Schur solver ({exc}) nor extended precision "
                       f"(fixed point, {care_ext.bits_for(cond)} bits, "
                       f"with the Newton correction in double) found a certified "
                       f"stabilising solution"
                       if extended else f"scipy's Schur solver failed ({exc})")
                verdict = Verdict(outcome, i * p.dt,
                                  f"the {what} CARE: the tracker could not certify a "
                                  f"solution and {how}; cond(P) of the last accepted "
                                  f"solution {cond:.2g}{extra}", x.tolist())
                break
            if extended and care_mod.cond(0.5 * (P + P.T)) >= care_mod.COND_DOUBLE \
                    and ext.solve(t, k, i, rA, rB, rQ, rR):  # scipy's P is not resolved
                continue
            care_mod.place(t, P)
            continue
        if status == C.ST_DIVERGED:
            if p.is_soft and np.all(np.abs(x[:5]) <= crit.bound):
                why = (f"the constraint state x6 = {x[5]:.3g} V left its bound "
                       f"criterion.x6_bound = {crit.x6_bound:g} V" if np.isfinite(x[5])
                       else "the constraint state x6 became non-finite")
            else:
                why = f"a state of the robot left the bound {crit.bound:g} or became non-finite"
            verdict = Verdict(DIVERGED, i * p.dt, why, x.tolist())
        elif status == C.ST_UNSETTLED:
            verdict = Verdict(NOT_SETTLED, i * p.dt, "left the settling band inside the "
                              "judged window (stopped early)")
        break

    metrics = _metrics_dict(met, p.dt, p)
    pitch_tol, rate_tol = cf[C.CF_PITCH_TOL], cf[C.CF_RATE_TOL]
    if verdict is None:
        ok = (met[C.MET_WIN_PITCH] < pitch_tol) and (met[C.MET_WIN_RATE] < rate_tol)
        if ok:
            verdict = Verdict(STABILISED, metrics["settling_time_s"],
                              "inside the settling band over the judged window")
        else:
            verdict = Verdict(NOT_SETTLED, p.duration,
                              f"over the last {crit.window:g} s |pitch| reached "
                              f"{metrics['final_window_peak_pitch_deg']:.3g} deg and |rate| "
                              f"{metrics['final_window_peak_rate_deg_s']:.3g} deg/s")
    rec_k = ci[C.CI_REC_EVERY]
    n_done = min(n_rec, i // rec_k + 1) if record else 0
    stats = {}
    for name, t in (("care", trk), ("k5_care", trk5), ("kalman_care", trkf)):
        st = care_mod.stats(t)
        if st["calls"]:
            stats.update({f"{name}_{k}": v for k, v in st.items()})
    stats.update(ext.stats())
    if ext.steps and verdict.outcome != CONTROLLER_FAILURE:
        verdict.reason += (f"; {ext.steps} steps needed extended precision "
                           f"({ext.digits} digits, from t = {ext.first * p.dt:.4g} s), "
                           f"largest cond(P) {ext.max_cond:.2g}")
    if p.is_soft:
        metrics["peak_x6_V"] = float(max(met[C.MET_PEAK_X6], abs(x[5])))
    res = SimResult(p, t_rec[:n_done], X_rec[:n_done], Uc_rec[:n_done], Ua_rec[:n_done],
                    K_rec[:n_done], verdict, metrics, stats)
    if p.is_soft:
        res.cond_P = C_rec[:n_done]
    if est.kind != "none" or p.sensors:
        res.xhat = Xh_rec[:n_done]
        res.y = Y_rec[:n_done]
    return res
