"""The compiled fixed-step simulation loop.

One function, :func:`run`, advances plant + controller from step ``i0`` until
the end, a divergence, or a point where it needs the robust Riccati solver
(then it returns, the driver in :mod:`twrctl.sim.engine` solves with scipy,
places the solution in the tracker and calls again: the loop resumes exactly
where it stopped). Everything is plain arrays and integer codes so that it
compiles with numba; the meaning of each code lives in :mod:`.codes`.
"""
from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..control import care as _care
from ..models import registry as _registry
from ..models import soft as _soft
from . import codes as K_


def _plant_functions(plant):
    """``plant_f``, ``plant_sdc`` and ``step_plant`` of one registered plant
    (:class:`twrctl.models.registry.Plant`): its compiled ``f`` and ``sdc`` and its
    facts (integral state, pitch index) are constants of the closures, so that numba
    compiles only this plant's code. The ``plant`` argument of the three is unused
    (kept for the callers' signatures)."""
    F = plant.f
    SDC = plant.sdc
    _stable_tree(F)
    _stable_tree(SDC)
    INTEG = -1 if plant.integral is None else plant.integral  # x5 = integral of x1 (TWR)
    INTEGRAND = plant.integrand
    PITCH = plant.pitch
    tag = plant.kernel_tag

    @njit(cache=True, error_model="numpy", inline="always")
    def plant_f(plant, x, u, c, out):
        F(x, u, c, out)

    @njit(cache=True, error_model="numpy", inline="always")
    def plant_sdc(plant, x3, x4, c, form, switch, A, B):
        SDC(x3, x4, c, form, switch, A, B)

    @njit(cache=True, error_model="numpy", inline="always")
    def step_plant(plant, x, u, c, dt, integ, trap_x5, clamp, work, xn):
        """One fixed step of the plant with the input held (ZOH); result in xn.

        ``trap_x5``: the integral state (TWR x5) is the trapezoid integral of its
        integrand as in the thesis code; ``clamp``: pitch limited to +-90 deg after the
        step (thesis code).
        """
        n = x.shape[0]
        k1 = work[0]
        plant_f(plant, x, u, c, k1)
        if integ == K_.INTEG_EULER:
            for j in range(n):
                xn[j] = x[j] + dt * k1[j]
        else:  # classical RK4
            k2 = work[1]
            k3 = work[2]
            k4 = work[3]
            xt = work[4]
            for j in range(n):
                xt[j] = x[j] + 0.5 * dt * k1[j]
            plant_f(plant, xt, u, c, k2)
            for j in range(n):
                xt[j] = x[j] + 0.5 * dt * k2[j]
            plant_f(plant, xt, u, c, k3)
            for j in range(n):
                xt[j] = x[j] + dt * k3[j]
            plant_f(plant, xt, u, c, k4)
            for j in range(n):
                xn[j] = x[j] + dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        if trap_x5 and INTEG >= 0:  # the integral state by the trapezoid rule
            xn[INTEG] = x[INTEG] + 0.5 * dt * (x[INTEGRAND] + xn[INTEGRAND])
        if clamp:
            xn[PITCH] = clamp_pitch(xn[PITCH])

    for fn in (plant_f, plant_sdc, step_plant):
        _care.stable_name(fn, f"kernel.{fn.py_func.__name__}.{tag}")
    return plant_f, plant_sdc, step_plant


def _stable_tree(disp) -> None:
    """A fixed identity (its module and name) for a plant's compiled function and every
    compiled function it calls: the closures below hold it as a constant, and numba's
    cache key pickles a constant dispatcher with its globals (see care.stable_name)."""
    from numba.core.dispatcher import Dispatcher
    if not isinstance(disp, Dispatcher) or getattr(disp, "_MemoMixin__uuid", None) is not None:
        return
    fn = disp.py_func
    _care.stable_name(disp, f"{fn.__module__}.{fn.__qualname__}")
    for name in fn.__code__.co_names:
        _stable_tree(fn.__globals__.get(name))


@functools.lru_cache(maxsize=None)
def plant_functions(code: int):
    """:func:`_plant_functions` of the plant with this registry code, made once."""
    return _plant_functions(_registry.by_code(code))


@njit(cache=True, error_model="numpy", inline="always")
def clamp_pitch(v):
    """The thesis code limits the pitch to +-90 deg after every step."""
    lim = 0.5 * math.pi
    return lim if v > lim else (-lim if v < -lim else v)


# the two-wheeled robot's (the sampled EV3 loop in sampled.py, the fake brick of the tests)
plant_f, plant_sdc, step_plant = plant_functions(_registry.code("twr"))


@njit(cache=True, error_model="numpy", _nrt=False)
def _fill_req(r, A, B, Q):
    """Copy the CARE the tracker could not certify to the robust-solver request
    (its R is constant and filled once by the driver)."""
    rA, rB, rQ, rR = r
    n = A.shape[0]
    m = B.shape[1]
    for i in range(n):
        for j in range(n):
            rA[i, j] = A[i, j]
            rQ[i, j] = Q[i, j]
        for j in range(m):
            rB[i, j] = B[i, j]


def workspace(nx: int, npl: int, mp: int, mc: int, Kf_fix: np.ndarray, nv: int = 4) -> tuple:
    """The loop's scratch arrays, allocated once per run outside compiled code (the loop
    is compiled without reference counting, which costs more than an LQR step); ``npl``
    the plant's states, ``nv`` its measured ones."""
    z = np.zeros
    return (z((npl, npl)), z((npl, mp)), z((6, 6)), z((6, 1)), z((6, 6)), z((npl, npl)),
            z((6, 6)), z((mc, nx)), z(mc), z(mc), z(mp), z(nx), z(nv), z((5, npl)),
            z((nv, nv)), z((npl, npl)), z((npl, mp)),
            Kf_fix.copy(),  # the fixed filter gain (LQG); the EKF overwrites it every step
            np.eye(nv), z(nv), z((1, 1)))


class Spec(NamedTuple):
    """What selects the compiled code of a run: plant, controller, soft constraint,
    estimator (codes of :mod:`.codes`). One kernel per spec, compiled when first needed:
    freezing Model A never compiles the soft constraint's, the EKF's or the cart-pole's
    code (each kernel also names only the tracker sizes it calls)."""
    plant: int
    ctrl: int
    soft: bool
    est: int

    @classmethod
    def of(cls, ci: np.ndarray) -> "Spec":
        return cls(int(ci[K_.CI_PLANT]), int(ci[K_.CI_CTRL]), bool(ci[K_.CI_SOFT]),
                   int(ci[K_.CI_EST]))

    @property
    def tag(self) -> str:
        return f"{_registry.by_code(self.plant).kernel_tag}{self.ctrl}{int(self.soft)}{self.est}"

    @property
    def n_care(self) -> int:
        """Size of the control CARE (its tracker): the plant's states (+ x6 if soft)."""
        return _registry.by_code(self.plant).n_states + (1 if self.soft else 0)


@functools.lru_cache(maxsize=None)
def kernel(spec: Spec):
    """The compiled loop for one :class:`Spec` (see :func:`_build`)."""
    return _build(*spec)


def _build(plant: int, ctrl: int, soft: bool, est: int):
    """``run`` with the spec as compile-time constants: numba prunes the branches of
    the other controllers, estimators and plants before typing, so their code (and the
    trackers they call) is never compiled."""
    PLANT = plant
    pl = _registry.by_code(plant)  # the plant's facts are compile-time constants
    NP = pl.n_states  # its states (x6, the soft constraint's, is state NP)
    NV = pl.measured  # measured and fed back: x[0 .. NV-1]
    MP = pl.n_inputs
    PI, RI = pl.pitch, pl.rate  # the gain-scheduling (and judged) pitch and rate
    HAS_INT = pl.integral is not None
    INTEG = pl.integral if HAS_INT else 0  # the integral state (TWR x5), gain K[:, INTEG]
    LQR = ctrl == K_.CTRL_LQR
    SDC_B = ctrl == K_.CTRL_LQR_SDC_B
    SOFT = bool(soft) and pl.has(_registry.SOFT)
    EST = est != K_.EST_NONE
    EKF = est == K_.EST_EKF
    plant_f, plant_sdc, step_plant = plant_functions(plant)
    update_metrics = _metrics_updater(PI, RI, -1 if pl.position is None else pl.position, NP)
    track_c = _care.tracker(NP + 1 if SOFT else NP)
    gram_c, gain_c = _care.gram_gain(NP, MP)
    gram_s, gain_s = _care.gram_gain(6, 1)
    track4 = _care.tracker(NV)
    track6 = _care.tracker(6)

    @njit(cache=True, error_model="numpy", _nrt=False)
    def soft_gain(ci, cf, x3, x4, x6, cd, Q, trk, trk5, req, A, B, Aa, Ba, Qa, Ga, K, K5, rinv):
        """Gain of the soft-constrained 6-state augmented CARE (eq. 6.7-6.18); with the
        thesis's K5 helper, K5 from a second CARE with phi = clamp(x6) (A.6.11).

        Returns 0, or 1 / 2 when the main / K5-helper CARE needs the robust solver (its
        A, B, Q, R are left in ``req``).
        """
        plant_sdc(PLANT, x3, x4, cd, ci[K_.CI_FORM], cf[K_.CF_SWITCH], A, B)
        vmax = cf[K_.CF_VMAX]
        robust_only = ci[K_.CI_ROBUST_ONLY] == 1
        rinv[0, 0] = 1.0 / cf[K_.CF_RA]
        for variant in range(2):
            if variant == 1 and ci[K_.CI_K5_MODE] == 0:
                break
            pv = ci[K_.CI_PHI_VAR] if variant == 0 else _soft.PHI_CLAMP
            _soft.augment(A, B, x6, vmax, pv, Aa, Ba)
            ph = _soft.phi(x6 if x6 != 0.0 else _soft.TINY, vmax, pv)
            for i in range(6):
                for j in range(6):
                    Qa[i, j] = Q[i, j] if (i < 5 and j < 5) else 0.0
            Qa[5, 5] = 2.0 * ph * ph * cf[K_.CF_R11]  # Q_a = diag(Q, 2 phi^2 R11)
            gram_s(Ba, rinv, Ga)
            t = trk if variant == 0 else trk5
            if robust_only and t[_care.T_META][_care.M_READY] == 0:
                st = _care.NEED_ROBUST
            else:
                st = track6(Aa, Ga, Qa, t, cf[K_.CF_TOL], ci[K_.CI_MAXIT])
            if st != _care.OK:
                _fill_req(req[variant], Aa, Ba, Qa)
                return 1 + variant
            if variant == 0:
                gain_s(rinv, Ba, t[_care.T_P], K)
            else:
                K5[0] = t[_care.T_P][5, 4] * rinv[0, 0]  # column 5 of R_a^-1 B_a' P (K5 helper)
        return 0



    @njit(cache=True, error_model="numpy", _nrt=False)
    def run(ci, cf, cp, cd, ce, Kfix, Plin, Q, Rinv, Kf_fix, Wk, Vinv, fbmask, merr,
            x, cs, Klag, v, xhat, dxh, trk, trk5, trkf, req,
            t_rec, X_rec, Uc_rec, Ua_rec, K_rec, Xh_rec, Y_rec, C_rec, metrics, ws, i0):
        """Advance the closed loop from step i0; returns (step, status code).

        ``ci``/``cf``: integer / float configuration (indices in :mod:`.codes`).
        ``x``: true state (5 for the TWR, 6 with the soft constraint's x6, 4 cart-pole).
        ``v``: the 4 physical states as the controller sees them (measured, or estimated
        where ``fbmask`` says so); ``xhat``/``dxh``: estimator state and its last
        derivative; ``merr[i]``: additive measurement error at step i (sensor models).
        ``cs`` = [integral of -x1 (thesis), previous -x1, steps done]; ``ws``: scratch
        arrays from :func:`workspace`. ``C_rec``: cond(P) of the soft constraint's CARE
        solution at each recorded sample (NaN where it is not resolved in double and was
        not solved in extended precision, and without the soft constraint).
        """
        plant = PLANT
        form = ci[K_.CI_FORM]
        switch = cf[K_.CF_SWITCH]
        robust_only = ci[K_.CI_ROBUST_ONLY] == 1
        tol = cf[K_.CF_TOL]
        maxit = ci[K_.CI_MAXIT]
        sat = ci[K_.CI_SAT]
        gain_lag = ci[K_.CI_GAIN_LAG] == 1
        thesis_int = ci[K_.CI_THESIS_INT] == 1
        clamp = ci[K_.CI_CLAMP] == 1
        at_true = ci[K_.CI_GAIN_AT_TRUE] == 1
        est_at_true = ci[K_.CI_EST_AT_TRUE] == 1
        n_steps = ci[K_.CI_N_STEPS]
        rec_every = ci[K_.CI_REC_EVERY]
        i_win = ci[K_.CI_I_WIN]
        stop_early = ci[K_.CI_STOP_EARLY] == 1
        dt = cf[K_.CF_DT]
        vmax = cf[K_.CF_VMAX]
        bound = cf[K_.CF_BOUND]
        x6_bound = cf[K_.CF_X6_BOUND]  # x6 is the controller's state: its own bound
        pitch_tol = cf[K_.CF_PITCH_TOL]
        rate_tol = cf[K_.CF_RATE_TOL]
        nx = x.shape[0]
        n_phys = NP if SOFT else nx
        mc = Kfix.shape[0]  # controller outputs
        mp = MP  # plant inputs
        A, B, Aa, Ba, Qa, G, Ga, K, K5, u, ua, xn, y, work, A4t, Ae, Be, Kf, I4, dxn, rinv = ws
        for i in range(i0, n_steps + 1):
            # ---- gain at x_i (true state, as the thesis code does, or the controller's view)
            x3g = x[PI] if at_true else v[PI]
            x4g = x[RI] if at_true else v[RI]
            x6 = x[NP] if SOFT else 0.0
            # (kept inline: a call passing the trackers' arrays costs more than the LQR step)
            st = 0
            if LQR:
                if i == i0:
                    for a in range(mc):
                        for j in range(nx):
                            K[a, j] = Kfix[a, j]
            elif SDC_B:  # K(x) = R^-1 B(x)' P_lin (A.5.3)
                plant_sdc(plant, x3g, x4g, cd, form, switch, A, B)
                gain_c(Rinv, B, Plin, K)
            elif not SOFT:  # freezing: CARE for the frozen A(x), B(x) (eq. 6.4)
                plant_sdc(plant, x3g, x4g, cd, form, switch, A, B)
                gram_c(B, Rinv, G)
                if robust_only and trk[_care.T_META][_care.M_READY] == 0:
                    stc = _care.NEED_ROBUST
                else:
                    stc = track_c(A, G, Q, trk, tol, maxit)
                if stc != _care.OK:
                    _fill_req(req[0], A, B, Q)
                    st = 1
                else:
                    gain_c(Rinv, B, trk[_care.T_P], K)
            else:
                st = soft_gain(ci, cf, x3g, x4g, x6, cd, Q, trk, trk5, req, A, B, Aa, Ba, Qa, Ga,
                               K, K5, rinv)
                if st == 0 and np.isnan(trk[_care.T_STAT][_care.S_COND]):
                    _care.cond_now(trk)  # the true cond(P) of every accepted soft solution
            if HAS_INT and not (SOFT and ci[K_.CI_K5_MODE] == 1):
                for a in range(mc):
                    K5[a] = K[a, INTEG]
            if st != 0:
                return i, K_.ST_NEED_CARE + 10 * (st - 1)
            # ---- estimator model at x_i (before the step: A.6.10 evaluates it with x_4s)
            if EST and i < n_steps:
                x3e = x[PI] if est_at_true else xhat[PI]
                x4e = x[RI] if est_at_true else xhat[RI]
                plant_sdc(plant, x3e, x4e, ce, form, switch, Ae, Be)
                if EKF:  # Kalman CARE for A4(x) (eq. 6.19-6.24)
                    # the filter CARE is A P + P A' - P V^-1 P + W = 0 (dual); the thesis code
                    # calls lqr(A4, C', W, V), i.e. A' P + P A - ...: both are offered
                    dual = ci[K_.CI_EST_DUAL] == 1
                    for r_ in range(NV):
                        for c_ in range(NV):
                            A4t[r_, c_] = Ae[c_, r_] if dual else Ae[r_, c_]
                    if ci[K_.CI_ROBUST_ONLY] == 1 and trkf[_care.T_META][_care.M_READY] == 0:
                        stf = _care.NEED_ROBUST
                    else:
                        stf = track4(A4t, Vinv, Wk, trkf, cf[K_.CF_TOL], ci[K_.CI_MAXIT])
                    if stf != _care.OK:
                        _fill_req(req[2], A4t, I4, Wk)  # B = C' = I, R = V
                        return i, K_.ST_NEED_KALMAN
                    Pk = trkf[_care.T_P]
                    for r_ in range(NV):  # Kf = Pk C' V^-1 (C = I)
                        for c_ in range(NV):
                            s = 0.0
                            for k in range(NV):
                                s += Pk[r_, k] * Vinv[k, c_]
                            Kf[r_, c_] = s
            # ---- control law
            if HAS_INT:
                if thesis_int:
                    e_new = -x[0]
                    cs[0] += 0.5 * dt * (cs[1] + e_new)  # x1_err_int by trapezoid (A.6.9)
                    cs[1] = e_new
                    z = -cs[0]
                else:
                    z = x[INTEG]
                for a in range(mc):
                    s = K5[a] * z
                    if gain_lag:  # K1..K4 (and K6) of the previous step (A.6.9)
                        if cs[2] > 0:
                            for j in range(NV):
                                s += Klag[a, j] * v[j]
                            if SOFT:
                                s += Klag[a, NP] * x[NP]
                    else:
                        for j in range(NV):
                            s += K[a, j] * v[j]
                        if SOFT:
                            s += K[a, NP] * x[NP]
                    u[a] = -s
                if gain_lag:
                    for a in range(mc):
                        for j in range(nx):
                            Klag[a, j] = K[a, j]
            else:
                for a in range(mc):
                    s = 0.0
                    for j in range(NV):
                        s += K[a, j] * v[j]
                    u[a] = -s
            cs[2] += 1
            # ---- the input applied to the plant
            if SOFT:  # phi(x6) on both motors (eq. 6.7)
                ph = _soft.phi(x[NP], vmax, ci[K_.CI_PHI_VAR])
                for a in range(mp):
                    ua[a] = ph
            else:
                for a in range(mp):
                    val = u[a]
                    if sat == K_.SAT_HARD:  # eq. 5.10
                        if val > vmax:
                            val = vmax
                        elif val < -vmax:
                            val = -vmax
                    ua[a] = val
            # ---- record and judge x_i
            if i % rec_every == 0:
                r = i // rec_every
                if r < t_rec.shape[0]:
                    t_rec[r] = i * dt
                    for j in range(nx):
                        X_rec[r, j] = x[j]
                    for a in range(mc):
                        Uc_rec[r, a] = u[a]
                        for j in range(nx):
                            K_rec[r, a, j] = K[a, j]
                    for a in range(mp):
                        Ua_rec[r, a] = ua[a]
                    for j in range(NV):
                        Xh_rec[r, j] = xhat[j]
                        Y_rec[r, j] = v[j]
                    C_rec[r] = trk[_care.T_STAT][_care.S_COND] if SOFT else np.nan
            update_metrics(metrics, i, x, u, ua, i_win, pitch_tol, rate_tol)
            if stop_early and i >= i_win and (abs(x[PI]) >= pitch_tol or abs(x[RI]) >= rate_tol):
                return i, K_.ST_UNSETTLED
            if i == n_steps:
                break
            # ---- plant step
            if SOFT:
                step_plant(plant, x[:NP], ua, cp, dt, ci[K_.CI_INTEG], thesis_int, clamp, work,
                           xn[:NP])
                xn[NP] = x[NP] + dt * u[0]  # x6_dot = w
            else:
                step_plant(plant, x, ua, cp, dt, ci[K_.CI_INTEG], thesis_int, clamp, work, xn)
            ok = True
            for j in range(n_phys):
                val = xn[j]
                if not (abs(val) <= bound):  # also catches NaN
                    ok = False
                x[j] = val
            if SOFT:
                x[NP] = xn[NP]
                if not (abs(xn[NP]) <= x6_bound):
                    ok = False
            if not ok:
                metrics[K_.MET_DIVERGED_STEP] = i + 1
                return i + 1, K_.ST_DIVERGED
            # ---- measurement of x_{i+1}, estimator update, the controller's view
            for j in range(NV):
                y[j] = x[j] + merr[i + 1, j]
            if EST:
                for r_ in range(NV):  # xhat_dot = A xhat + B u + Kf (y - C xhat) (eq. 5.11)
                    s = 0.0
                    for c_ in range(NV):
                        s += Ae[r_, c_] * xhat[c_] + Kf[r_, c_] * (y[c_] - xhat[c_])
                    for a in range(mp):
                        s += Be[r_, a] * ua[a]
                    dxn[r_] = s
                for r_ in range(NV):
                    if thesis_int:  # trapezoid on xhat_dot as the thesis code integrates it
                        xhat[r_] += 0.5 * dt * (dxh[r_] + dxn[r_])
                    else:
                        xhat[r_] += dt * dxn[r_]
                    dxh[r_] = dxn[r_]
                if clamp:
                    xhat[PI] = clamp_pitch(xhat[PI])
                for j in range(NV):
                    v[j] = xhat[j] if fbmask[j] == 1 else y[j]
            else:
                for j in range(NV):
                    v[j] = y[j]
        return n_steps, K_.ST_DONE



    tag = Spec(plant, ctrl, SOFT, est).tag
    _care.stable_name(soft_gain, f"kernel.soft_gain.{tag}")
    return _care.stable_name(run, f"kernel.run.{tag}")


@functools.lru_cache(maxsize=None)
def _metrics_updater(PI: int, RI: int, POS: int, X6: int):
    """The per-step metrics update of a plant: pitch and rate at ``PI``/``RI``, the
    excursion at ``POS`` (-1: none), the soft constraint's x6 at ``X6``."""
    @njit(cache=True, error_model="numpy", inline="always")
    def update_metrics(metrics, i, x, u, ua, i_win, pitch_tol, rate_tol):
        p = abs(x[PI])
        r = abs(x[RI])
        if p > metrics[K_.MET_PEAK_PITCH]:
            metrics[K_.MET_PEAK_PITCH] = p
        if r > metrics[K_.MET_PEAK_RATE]:
            metrics[K_.MET_PEAK_RATE] = r
        if POS >= 0:
            w = abs(x[POS])
            if w > metrics[K_.MET_PEAK_POS]:
                metrics[K_.MET_PEAK_POS] = w
        for a in range(u.shape[0]):
            if abs(u[a]) > metrics[K_.MET_PEAK_UCMD]:
                metrics[K_.MET_PEAK_UCMD] = abs(u[a])
            if abs(ua[a]) > metrics[K_.MET_PEAK_UAPP]:
                metrics[K_.MET_PEAK_UAPP] = abs(ua[a])
        if p >= pitch_tol or r >= rate_tol:
            metrics[K_.MET_LAST_UNSETTLED] = i
        if i >= i_win:
            if p > metrics[K_.MET_WIN_PITCH]:
                metrics[K_.MET_WIN_PITCH] = p
            if r > metrics[K_.MET_WIN_RATE]:
                metrics[K_.MET_WIN_RATE] = r
        metrics[K_.MET_LAST_STEP] = i
        if x.shape[0] > X6 and abs(x[X6]) > metrics[K_.MET_PEAK_X6]:
            metrics[K_.MET_PEAK_X6] = abs(x[X6])

    return _care.stable_name(update_metrics, f"kernel.update_metrics.{PI}{RI}{POS}{X6}")


_update_metrics = _metrics_updater(2, 3, 0, 5)  # the two-wheeled robot's (sampled.py)


_care.stable_names(globals(), "kernel")
