"""The compiled fixed-step simulation loop.

One function, :func:`run`, advances plant + controller from step ``i0`` until
the end, a divergence, or a point where it needs the robust Riccati solver
(then it returns, the driver in :mod:`twrctl.sim.engine` solves with scipy,
places the solution in the tracker and calls again: the loop resumes exactly
where it stopped). Everything is plain arrays and integer codes so that it
compiles with numba; the meaning of each code lives in :mod:`.codes`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..control import care as _care
from ..models import cartpole as _cp
from ..models import twr as _twr
from . import codes as K_


@njit(cache=True)
def plant_f(plant, x, u, c, out):
    if plant == K_.PLANT_TWR:
        _twr.f(x, u, c, out)
    else:
        _cp.f(x, u, c, out)


@njit(cache=True)
def plant_sdc(plant, x3, x4, c, form, switch, A, B):
    if plant == K_.PLANT_TWR:
        _twr.sdc(x3, x4, c, form, switch, A, B)
    else:
        _cp.sdc(x3, x4, c, form, switch, A, B)


@njit(cache=True)
def step_plant(plant, x, u, c, dt, integ, trap_x5, clamp, work, xn):
    """One fixed step of the plant with the input held (ZOH); result in xn.

    ``trap_x5``: x5 (TWR) is the trapezoid integral of x1 as in the thesis code;
    ``clamp``: pitch limited to +-90 deg after the step (thesis code).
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
    if trap_x5 and plant == K_.PLANT_TWR:
        xn[4] = x[4] + 0.5 * dt * (x[0] + xn[0])  # x5 by the trapezoid rule
    if clamp:
        lim = 0.5 * math.pi
        if xn[2] > lim:
            xn[2] = lim
        elif xn[2] < -lim:
            xn[2] = -lim


@njit(cache=True)
def _gain_from_P(Rinv, B, P, K):
    """K = R^-1 B' P."""
    m = K.shape[0]
    n = K.shape[1]
    for a in range(m):
        for j in range(n):
            s = 0.0
            for b in range(m):
                bp = 0.0
                for k in range(n):
                    bp += B[k, b] * P[k, j]
                s += Rinv[a, b] * bp
            K[a, j] = s


@njit(cache=True)
def _G(B, Rinv, G):
    """G = B R^-1 B'."""
    n = B.shape[0]
    m = B.shape[1]
    for i in range(n):
        for j in range(n):
            s = 0.0
            for a in range(m):
                if B[i, a] == 0.0:
                    continue
                for b in range(m):
                    s += B[i, a] * Rinv[a, b] * B[j, b]
            G[i, j] = s


@njit(cache=True)
def run(plant, cp, cd, form, switch, ctrl, Kfix, Plin, Q, Rinv,
        sat, vmax, dt, n_steps, integ, gain_lag, thesis_int, clamp,
        x, cstate, Klag, trk, tol, maxit, robust_only, Abuf, Bbuf,
        rec_every, t_rec, X_rec, Uc_rec, Ua_rec, K_rec,
        metrics, i_win, pitch_tol, rate_tol, bound, stop_early, i0):
    """Advance the closed loop from step i0; returns (step, status code).

    ``cstate`` = [integral of -x1 (thesis), previous -x1, steps done];
    ``metrics`` see :data:`codes.METRICS`.
    """
    n = x.shape[0]
    m = Kfix.shape[0]
    A = np.zeros((n, n))
    B = np.zeros((n, m))
    G = np.zeros((n, n))
    K = np.zeros((m, n))
    u = np.zeros(m)
    ua = np.zeros(m)
    xn = np.zeros(n)
    work = np.zeros((5, n))
    for i in range(i0, n_steps + 1):
        # ---- gain at x_i
        if ctrl == K_.CTRL_LQR:
            K[:, :] = Kfix
        elif ctrl == K_.CTRL_LQR_SDC_B:
            plant_sdc(plant, x[2], x[3], cd, form, switch, A, B)
            _gain_from_P(Rinv, B, Plin, K)
        else:  # freezing: CARE for the frozen A(x), B(x)
            plant_sdc(plant, x[2], x[3], cd, form, switch, A, B)
            _G(B, Rinv, G)
            if robust_only and trk[3][_care.M_READY] == 0:
                st = _care.NEED_ROBUST
            else:
                st = _care.track(A, G, Q, trk, tol, maxit)
            if st != _care.OK:
                Abuf[:, :] = A
                Bbuf[:, :] = B
                return i, K_.ST_NEED_CARE
            _gain_from_P(Rinv, B, trk[0][0], K)
        # ---- control law
        if plant == K_.PLANT_TWR:
            if thesis_int:
                e_new = -x[0]
                cstate[0] += 0.5 * dt * (cstate[1] + e_new)  # x1_err_int (A.6.9)
                cstate[1] = e_new
                z = -cstate[0]
            else:
                z = x[4]
            for a in range(m):
                s = K[a, 4] * z
                if gain_lag:
                    if cstate[2] > 0:
                        for j in range(4):
                            s += Klag[a, j] * x[j]
                else:
                    for j in range(4):
                        s += K[a, j] * x[j]
                u[a] = -s
            if gain_lag:
                Klag[:, :] = K
        else:
            for a in range(m):
                s = 0.0
                for j in range(n):
                    s += K[a, j] * x[j]
                u[a] = -s
        cstate[2] += 1
        # ---- input saturation (eq. 5.10)
        for a in range(m):
            v = u[a]
            if sat == K_.SAT_HARD:
                if v > vmax:
                    v = vmax
                elif v < -vmax:
                    v = -vmax
            ua[a] = v
        # ---- record and judge x_i
        if i % rec_every == 0:
            r = i // rec_every
            if r < t_rec.shape[0]:
                t_rec[r] = i * dt
                X_rec[r, :] = x
                Uc_rec[r, :] = u
                Ua_rec[r, :] = ua
                K_rec[r, :, :] = K
        _update_metrics(metrics, i, x, u, ua, i_win, pitch_tol, rate_tol)
        if stop_early and i >= i_win and (abs(x[2]) >= pitch_tol or abs(x[3]) >= rate_tol):
            return i, K_.ST_UNSETTLED
        if i == n_steps:
            break
        # ---- plant step
        step_plant(plant, x, ua, cp, dt, integ, thesis_int, clamp, work, xn)
        ok = True
        for j in range(n):
            v = xn[j]
            if not (abs(v) <= bound):  # also catches NaN
                ok = False
            x[j] = v
        if not ok:
            metrics[K_.MET_DIVERGED_STEP] = i + 1
            return i + 1, K_.ST_DIVERGED
    return n_steps, K_.ST_DONE


@njit(cache=True)
def _update_metrics(metrics, i, x, u, ua, i_win, pitch_tol, rate_tol):
    p = abs(x[2])
    r = abs(x[3])
    if p > metrics[K_.MET_PEAK_PITCH]:
        metrics[K_.MET_PEAK_PITCH] = p
    if r > metrics[K_.MET_PEAK_RATE]:
        metrics[K_.MET_PEAK_RATE] = r
    w = abs(x[0])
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
