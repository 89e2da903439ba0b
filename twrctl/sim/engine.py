"""Run a :class:`~twrctl.sim.problem.Problem`: drive the kernel, judge the run.

``simulate(problem)`` returns a :class:`SimResult` with the recorded trace
(plain NumPy arrays), summary metrics and a :class:`Verdict`. The robust
scipy CARE is called here whenever the compiled tracker asks for it (and at
every step with ``solver="scipy"``, the reference path).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..control import care as care_mod
from . import codes as C
from .kernel import run
from .problem import Problem

STABILISED = "stabilised"
NOT_SETTLED = "not settled"
DIVERGED = "diverged"
CONTROLLER_FAILURE = "controller failure"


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


def _metrics_dict(met: np.ndarray, dt: float) -> dict:
    last = int(met[C.MET_LAST_UNSETTLED])
    return {
        "peak_pitch_deg": math.degrees(met[C.MET_PEAK_PITCH]),
        "peak_pitch_rate_deg_s": math.degrees(met[C.MET_PEAK_RATE]),
        "peak_position": float(met[C.MET_PEAK_POS]),
        "peak_u_cmd": float(met[C.MET_PEAK_UCMD]),
        "peak_u": float(met[C.MET_PEAK_UAPP]),
        "settling_time_s": (last + 1) * dt if last >= 0 else 0.0,
        "final_window_peak_pitch_deg": math.degrees(met[C.MET_WIN_PITCH]),
        "final_window_peak_rate_deg_s": math.degrees(met[C.MET_WIN_RATE]),
        "steps_run": int(met[C.MET_LAST_STEP]),
    }


def simulate(problem: Problem, *, record: bool = True, stop_early: bool = False) -> SimResult:
    """Simulate one problem. ``stop_early`` ends the run as soon as the verdict
    can no longer be "stabilised" (used by sweeps; the trace is then partial)."""
    p = problem
    n, m = p.n_states, p.n_inputs
    n_steps = p.n_steps
    crit = p.criterion
    rec_every = max(1, int(p.record_every))
    n_rec = (n_steps // rec_every + 1) if record else 0
    t_rec = np.zeros(n_rec)
    X_rec = np.zeros((n_rec, n))
    Uc_rec = np.zeros((n_rec, m))
    Ua_rec = np.zeros((n_rec, m))
    K_rec = np.zeros((n_rec, m, n))
    rec_every_k = rec_every if record else n_steps + 1

    plant_code = C.PLANT_TWR if p.system == "twr" else C.PLANT_CARTPOLE
    ctrl_code = {"lqr": C.CTRL_LQR, "lqr-sdc-b": C.CTRL_LQR_SDC_B,
                 "freezing": C.CTRL_FREEZING}[p.controller]
    from ..models import twr
    form_code = twr.FORMS.get(p.form, 0) if p.system == "twr" else 0
    sat_code = C.SAT_HARD if p.saturation == "hard" else C.SAT_NONE
    integ = C.INTEG_EULER if p.integrator == "euler" else C.INTEG_RK4
    conv = p.conventions
    is_twr = p.system == "twr"
    x = p.x0.astype(float).copy()
    cstate = np.zeros(3)
    Klag = np.zeros((m, n))
    trk = care_mod.new_tracker(n, Q=np.asarray(p.Q, float))
    Abuf = np.zeros((n, n))
    Bbuf = np.zeros((n, m))
    met = np.zeros(C.N_METRICS)
    met[C.MET_LAST_UNSETTLED] = -1
    i_win = int(math.ceil((p.duration - crit.window) / p.dt - 1e-9))
    Rinv = np.linalg.inv(np.atleast_2d(p.R))
    Q = np.ascontiguousarray(p.Q, dtype=float)
    pitch_tol = math.radians(crit.pitch_tol_deg)
    rate_tol = math.radians(crit.rate_tol_deg_s)
    robust_only = p.solver == "scipy"

    i = 0
    verdict = None
    while True:
        i, status = run(plant_code, p.plant_const, p.design_const, form_code,
                        math.radians(p.switch_deg), ctrl_code, np.ascontiguousarray(p.K, float),
                        np.ascontiguousarray(p.P_lin, float), Q, Rinv, sat_code, float(p.vmax),
                        float(p.dt), n_steps, integ, bool(conv.gain_lag and is_twr),
                        bool(conv.thesis_integral and is_twr), bool(conv.clamp_pitch),
                        x, cstate, Klag, trk, float(p.care_tol), 8, robust_only, Abuf, Bbuf,
                        rec_every_k, t_rec, X_rec, Uc_rec, Ua_rec, K_rec,
                        met, i_win, pitch_tol, rate_tol, float(crit.bound), stop_early, i)
        if status == C.ST_NEED_CARE:
            try:
                P = care_mod.care(Abuf, Bbuf, Q, np.atleast_2d(p.R))
            except care_mod.CareError as exc:
                verdict = Verdict(CONTROLLER_FAILURE, i * p.dt,
                                  f"CARE has no stabilising solution: {exc}", x.tolist())
                break
            trk[0][0][:, :] = P
            trk[3][care_mod.M_READY] = 1
            continue
        if status == C.ST_DIVERGED:
            verdict = Verdict(DIVERGED, i * p.dt,
                              f"a state left the bound {crit.bound:g} or became non-finite",
                              x.tolist())
        elif status == C.ST_UNSETTLED:
            verdict = Verdict(NOT_SETTLED, i * p.dt, "left the settling band inside the "
                              "judged window (stopped early)")
        break

    metrics = _metrics_dict(met, p.dt)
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
    n_done = min(n_rec, i // rec_every_k + 1) if record else 0
    meta = trk[3]
    stats = {"care_calls": int(meta[care_mod.M_CALLS]),
             "care_factorisations": int(meta[care_mod.M_FACT]),
             "care_iterations": int(meta[care_mod.M_ITER]),
             "care_robust_solves": int(meta[care_mod.M_ROBUST])}
    return SimResult(p, t_rec[:n_done], X_rec[:n_done], Uc_rec[:n_done], Ua_rec[:n_done],
                     K_rec[:n_done], verdict, metrics, stats)
