"""An independent implementation of the thesis's soft-constraint loop with its EKF, as the
listing Gyroboy_5s_FreezingAndEKF_SoftConsV_10_2021 (appendix A.6.12) runs it: plain
numpy and scipy's CARE at every step, the model written out from the thesis's equations
(eq. 4.30-4.61, 6.34; MODEL_NOTES.md), nothing of twrctl's. Slow (three scipy CAREs a
step): for short runs in the tests.

The listing, step i (MATLAB's i = 1, 2, ...; ``x = [x1..x4, x6]`` the true states, ``x5``
the integral of x1):

* ``K5`` from the helper CARE with phi = clamp(x6) (A.6.11), ``u_x1 = K5 int(-x1)``
  (trapezoid, one step late); ``u_new = u_x1 - u_fb`` (u_fb of the step before, 0 at
  the first);
* the 6-state augmented CARE (phi = the sine) at x(i): ``K14n`` = its gain without the
  x5 column; the filter's ``Ab = [[A4, B4 [phi phi]'/x6], [0 0 0 0 0]]``, ``Bb = e5``,
  ``Pk`` from ``lqr(Ab, Cb', W, V)`` (the control CARE ``Ab'P + P Ab - P V^-1 P + W``),
  ``Lk = Pk Cb' V^-1``, at x(i);
* the plant: ``x <- x + Ts (Ab x + Bb u_new)`` (Euler), pitch clamped to +-90 deg,
  x5 by the trapezoid;
* the filter: ``dXhat(i+1) = Bb u_new + Lk x(i+1) + (Ab - Lk) Xhat(i)``,
  ``Xhat(i+1) = Xhat(i) + Ts dXhat(i) + Ts/2 (dXhat(i+1) - dXhat(i))``, Xhat3 clamped;
* ``u_fb = K14n [x1 x2 Xhat3 x4 x6](i+1)``.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import solve_continuous_are

#: Table 4.1: the EV3 body and its large motor (MODEL_NOTES.md)
EV3 = dict(g=9.81, m=0.05, R=0.027, W=0.105, D=0.1, M=0.64, H=0.21, Jm=1e-5, Rm=6.69,
           Kb=0.468, Kt=0.317, n=1.0, fm=0.0022, fw=0.0)
TINY = 1.0e-20  # the listing's replacement for an exact zero


def sdc4(x3: float, x4: float, prm: dict, model: str, switch_deg: float = 10.0):
    """A4(x) (4 x 4) and B4(x) (4 x 2) of Model A, B or AB (eq. 4.61, 6.34)."""
    g, m, R, M, H = prm["g"], prm["m"], prm["R"], prm["M"], prm["H"]
    Jm, Rm, Kb, Kt, n, fm, fw = (prm[k] for k in ("Jm", "Rm", "Kb", "Kt", "n", "fm", "fw"))
    L = H / 2
    Jw = m * R**2 / 2
    Jpsi = M * L**2 / 3
    alpha = n * Kt / Rm
    beta = n * Kt * Kb / Rm + fm
    x3 = x3 if x3 != 0 else TINY
    s3, c3 = math.sin(x3), math.cos(x3)
    nJ = n * n * Jm
    a = (2 * Jw * Jpsi + 2 * m * R**2 * M * L**2 + 4 * m * R**2 * nJ + 2 * M * R**2 * nJ
         + 2 * nJ * M * L**2 + 2 * m * R**2 * Jpsi + M * R**2 * Jpsi + 2 * Jw * M * L**2
         + 4 * Jw * nJ + 2 * nJ * Jpsi)
    b = M**2 * R**2 * L**2 * s3**2 + 4 * M * L * R * c3 * nJ
    d = a + b
    e23 = 2 * nJ * M * g * L * s3 - M**2 * R * L**2 * g * c3 * s3
    e24 = x4 * s3 * (M**2 * R * L**3 + 2 * M * R * L * nJ + M * R * L * Jpsi)
    f21 = M * L**2 + 2 * nJ + Jpsi
    f22 = 2 * nJ - M * R * L * c3
    e43 = M * g * L * s3 * (2 * Jw + 2 * m * R**2 + M * R**2 + 2 * nJ)
    e44 = x4 * s3 * (-M**2 * R**2 * L**2 * c3 + 2 * M * R * L * nJ)
    f41 = 2 * nJ - M * R * L * c3
    f42 = 2 * nJ + 2 * Jw + 2 * m * R**2 + M * R**2
    em22 = 2 * beta * (f22 - f21) - 2 * fw * f21
    em24 = e24 + 2 * beta * (f21 - f22)
    em42 = 2 * beta * (f42 - f41) - 2 * fw * f41
    em44 = e44 + 2 * beta * (f41 - f42)
    A4 = np.zeros((4, 4))
    A4[0, 1] = A4[2, 3] = 1.0
    A4[1, 1], A4[3, 1] = em22 / d, em42 / d
    model_b = model == "B" or (model == "AB" and abs(x3) > math.radians(switch_deg))
    if model_b:  # eq. 6.34
        A4[1, 2] = (e23 + em24 * x4) / (d * x3)
        A4[3, 2] = (e43 + em44 * x4) / (d * x3)
    else:  # Model A, eq. 4.61
        A4[1, 2], A4[1, 3] = e23 / (d * x3), em24 / d
        A4[3, 2], A4[3, 3] = e43 / (d * x3), em44 / d
    B4 = np.zeros((4, 2))
    B4[1, :] = alpha * (f21 - f22) / d
    B4[3, :] = alpha * (f41 - f42) / d
    return A4, B4


def phi(x6: float, vmax: float, clamp: bool = False) -> float:
    """The applied voltage of x6 (eq. 6.7); the K5 helper's ``clamp(x6)``."""
    if abs(x6) > vmax:
        return math.copysign(vmax, x6)
    return x6 if clamp else vmax * math.sin(math.pi * x6 / (2 * vmax))


def soft_gain(x, prm, model, vmax, Q, R11, clamp, Ra=0.001):
    """Gain row of the 6-state augmented CARE (A.6.11/A.6.12) at x = [x1..x5, x6];
    None when scipy finds no solution."""
    x6 = x[5] if x[5] != 0 else TINY
    A4, B4 = sdc4(x[2], x[3], prm, model)
    A5 = np.zeros((5, 5))
    A5[:4, :4] = A4
    A5[4, 0] = 1.0
    B5 = np.vstack([B4, np.zeros((1, 2))])
    ph = phi(x6, vmax, clamp)
    Aa = np.zeros((6, 6))
    Aa[:5, :5] = A5
    Aa[:5, 5] = B5 @ np.array([ph, ph]) / x6
    Ba = np.zeros((6, 1))
    Ba[5, 0] = 1.0
    Qa = np.zeros((6, 6))
    Qa[:5, :5] = Q
    Qa[5, 5] = 2 * ph**2 * R11
    try:
        P = solve_continuous_are(Aa, Ba, Qa, np.array([[Ra]]))
    except (np.linalg.LinAlgError, ValueError):
        return None
    return (Ba.T @ P / Ra)[0]


def filter_model(x, prm, model, vmax):
    """A.6.12's Ab(x) (5 x 5) at x = [x1..x5, x6] (and Bb = e5)."""
    x6 = x[5] if x[5] != 0 else TINY
    A4, B4 = sdc4(x[2], x[3], prm, model)
    ph = phi(x6, vmax)
    Ab = np.zeros((5, 5))
    Ab[:4, :4] = A4
    Ab[:4, 4] = B4 @ np.array([ph, ph]) / x6
    return Ab


def kalman_gain(Ab, W, V):
    """Lk = Pk Cb' V^-1 with Pk from lqr(Ab, Cb', W, V), Cb = I5 (A.6.12)."""
    Pk = solve_continuous_are(Ab, np.eye(5), W, V)
    return Pk @ np.linalg.inv(V)


def run(pitch_deg: float, n_steps: int, *, model: str = "A", vmax: float = 8.3,
        plant: dict = EV3, design: dict = EV3, dt: float = 1e-4, hold: bool = False):
    """The listing's loop for ``n_steps`` steps from x1 = x3 = pitch.

    Returns a dict of arrays over the steps 0..n: ``x`` (n+1, 6) = [x1..x5, x6],
    ``xhat`` (n+1, 5) = [x1..x4, x6] estimates, ``u`` (n,) the controller's w, and
    ``end``: "done" or "controller failure" (no CARE solution: the run stops; with
    ``hold``, the last gain is kept instead and ``held`` counts those steps).
    """
    Q = np.diag([20.0, 1, 1, 1, 5])
    R11 = 10.0
    W, V = np.eye(5), 0.2 * np.eye(5)
    p0 = math.radians(pitch_deg)
    x = np.array([p0, 0, p0, 0, 0, 0.0])
    xhat = np.array([p0, 0, p0, 0, 0.0])
    dxhat = np.zeros(5)
    e_int, e_prev, u_fb = 0.0, 0.0, 0.0
    X, XH, U = [x.copy()], [xhat.copy()], []
    K = K5 = None
    held = 0
    end = "done"
    for _ in range(n_steps):
        e_new = -x[0]
        e_int += e_prev * dt + 0.5 * (e_new - e_prev) * dt
        e_prev = e_new
        K5_new = soft_gain(x, design, model, vmax, Q, R11, clamp=True)
        K_new = soft_gain(x, design, model, vmax, Q, R11, clamp=False)
        if K_new is None or K5_new is None:
            if not hold or K is None:
                end = "controller failure"
                break
            held += 1
        else:
            K, K5 = K_new, K5_new[4]
        u_new = K5 * e_int - u_fb
        K14n = np.delete(K, 4)
        Ab = filter_model(x, plant, model, vmax)
        Lk = kalman_gain(Ab, W, V)
        xs = x[[0, 1, 2, 3, 5]]
        xs = xs + dt * (Ab @ xs + np.array([0, 0, 0, 0, u_new]))  # Euler (the listing's fx)
        xs[2] = min(max(xs[2], -math.pi / 2), math.pi / 2)
        x5 = x[4] + x[0] * dt + 0.5 * (xs[0] - x[0]) * dt
        x = np.array([xs[0], xs[1], xs[2], xs[3], x5, xs[4]])
        dnew = np.array([0, 0, 0, 0, u_new]) + Lk @ xs + (Ab - Lk) @ xhat
        xhat = xhat + dxhat * dt + 0.5 * (dnew - dxhat) * dt
        dxhat = dnew
        xhat[2] = min(max(xhat[2], -math.pi / 2), math.pi / 2)
        u_fb = K14n @ np.array([x[0], x[1], xhat[2], x[3], x[5]])
        X.append(x.copy())
        XH.append(xhat.copy())
        U.append(u_new)
    return {"x": np.array(X), "xhat": np.array(XH), "u": np.array(U), "end": end,
            "held": held}
