"""The iteration scheme (Banks & McCaffrey; thesis 6.3, appendix A.6.8), cart-pole.

Each iteration k solves a linear time-varying LQ problem along the previous
iterate's trajectory x^{k-1}(t): the closed loop
``x_dot = (A(x^{k-1}(t)) - B R^-1 B' P(t)) x`` with A, B frozen on the previous
iterate (iteration 1: frozen at x0). Two ways to get P(t):

* ``"backward"`` (textbook): the Riccati ODE
  ``-P_dot = Q + PA + A'P - P B R^-1 B' P`` integrated backward from
  ``P(tf) = F`` along x^{k-1}, then the state forward with that P(t);
* ``"forward"`` (the thesis script): the same right-hand side marched
  *forward* from ``P(0) = F`` together with the state,
  ``P <- P + (Q + PA + A'P - PBR^-1B'P) Ts``.

The last iterate is judged like any run; ``convergence[k]`` is
``max_t |x^k(t) - x^{k-1}(t)|`` (inf-norm over the 4 states).
"""
from __future__ import annotations

import math

import numpy as np
from ..jit import njit

from ..models import cartpole


@njit(cache=True, error_model="numpy")
def _riccati_rhs(P, A, B, Q, Rinv, out):
    """out = Q + PA + A'P - P B R^-1 B' P (single input, P symmetric; thesis 6.3, A.6.8).

    Only the upper triangle is computed, and A's zeros are skipped: the cart-pole's
    A(x) has 6 nonzeros of 16. The sums keep the dense loop's order, so the result is
    the same to the last bit (P stays exactly symmetric), at a quarter of the cost.
    """
    n = P.shape[0]
    pb = out[n]  # scratch row (out has n + 1 rows): P B
    for i in range(n):
        s = 0.0
        for k in range(n):
            s += P[i, k] * B[k, 0]
        pb[i] = s
    for i in range(n):
        for j in range(i, n):
            s = Q[i, j]
            for k in range(n):
                akj = A[k, j]
                aki = A[k, i]
                if akj != 0.0:
                    if aki != 0.0:
                        s += P[i, k] * akj + aki * P[k, j]
                    else:
                        s += P[i, k] * akj
                elif aki != 0.0:
                    s += aki * P[k, j]
            v = s - pb[i] * pb[j] * Rinv
            out[i, j] = v
            out[j, i] = v


@njit(cache=True, error_model="numpy", _nrt=False)
def _frozen(c, k, traj, i, x0, A, B):
    if k == 0:
        cartpole.sdc(x0[2], x0[3], c, 0, 0.0, A, B)
    else:
        cartpole.sdc(traj[i, 2], traj[i, 3], c, 0, 0.0, A, B)


@njit(cache=True, error_model="numpy", inline="always")
def _copy(src, dst):
    """dst[:] = src for 1-D arrays (a loop: no temporary, so no NRT)."""
    for i in range(src.shape[0]):
        dst[i] = src[i]


@njit(cache=True, error_model="numpy", inline="always")
def _copy2(src, dst):
    """dst[:, :] = src for 2-D arrays."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


def workspace(n_steps: int, backward: bool) -> tuple:
    """Scratch arrays of :func:`iterate` (allocated here: the kernel allocates nothing)."""
    n = 4
    return (np.zeros((n_steps + 1, n)), np.zeros((n_steps + 1, n)), np.zeros(n_steps + 1),
            np.zeros((n_steps + 1, n)), np.zeros((n, n)), np.zeros((n, 1)), np.zeros((n, n)),
            np.zeros((n + 1, n)),  # the Riccati right-hand side plus a scratch row
            np.zeros((n_steps + 1 if backward else 1, n, n)), np.zeros(n), np.zeros(n))


@njit(cache=True, error_model="numpy", _nrt=False, nogil=True)
def iterate(c, x0, Q, Rinv, F, dt, n_steps, n_iter, backward, clamp, bound, traj_out,
            u_out, k_out, conv, hist, hist_every, ws):
    """Run ``n_iter`` iterations; ``traj_out``/``u_out`` hold the last iterate.

    ``ws`` is :func:`workspace`. Returns the number of iterations done (fewer if an
    iterate diverged).
    """
    n = 4
    prev, cur, ucur, kcur, A, B, P, dP, Ps, x, xn = ws
    done = 0
    for k in range(n_iter):
        if backward:  # -P_dot = Q + PA + A'P - PBR^-1B'P from P(tf) = F, along x^{k-1}
            _copy2(F, P)
            _copy2(P, Ps[n_steps])
            for i in range(n_steps, 0, -1):
                _frozen(c, k, prev, i, x0, A, B)
                _riccati_rhs(P, A, B, Q, Rinv, dP)
                for a in range(n):
                    for b in range(n):
                        P[a, b] += dt * dP[a, b]
                _copy2(P, Ps[i - 1])
        else:
            _copy2(F, P)
        _copy(x0, x)
        ok = True
        for i in range(n_steps + 1):
            _frozen(c, k, prev, i, x0, A, B)
            if backward:
                _copy2(Ps[i], P)
            else:  # the thesis's forward march of the same right-hand side
                _riccati_rhs(P, A, B, Q, Rinv, dP)
                for a in range(n):
                    for b in range(n):
                        P[a, b] += dt * dP[a, b]
            u = 0.0
            for j in range(n):
                s = 0.0
                for m in range(n):
                    s += B[m, 0] * P[m, j]
                kcur[i, j] = Rinv * s  # K(t) = R^-1 B' P(t)
                u -= Rinv * s * x[j]
            for j in range(n):
                cur[i, j] = x[j]
            ucur[i] = u
            if i == n_steps:
                break
            for a in range(n):  # x_dot = A x + B u with A, B frozen on x^{k-1}
                s = B[a, 0] * u
                for b in range(n):
                    s += A[a, b] * x[b]
                xn[a] = x[a] + dt * s
            if clamp:
                lim = 0.5 * math.pi
                xn[2] = min(max(xn[2], -lim), lim)
            for a in range(n):  # intermediate iterates may grow large: only inf/nan stop
                if not np.isfinite(xn[a]):
                    ok = False
                x[a] = xn[a]
            if not ok:
                for r in range(i + 1, n_steps + 1):
                    for a in range(n):
                        cur[r, a] = math.nan
                    ucur[r] = math.nan
                break
        d = 0.0
        if k > 0:
            for i in range(n_steps + 1):
                for a in range(n):
                    e = abs(cur[i, a] - prev[i, a])
                    if e > d or e != e:
                        d = e
        conv[k] = d if k > 0 else math.nan
        if hist.shape[0] > k:  # every iterate's trajectory, decimated
            for r in range(hist.shape[1]):
                for a in range(n):
                    hist[k, r, a] = cur[r * hist_every, a]
        _copy2(cur, prev)
        done = k + 1
        if not ok:
            break
        if k > 0 and d == 0.0:  # a fixed point to the last bit: later iterates are identical
            for r in range(k + 1, n_iter):
                conv[r] = 0.0
                if hist.shape[0] > r:
                    _copy2(hist[k], hist[r])
            done = n_iter
            break
    _copy2(prev, traj_out)
    _copy(ucur, u_out)
    _copy2(kcur, k_out)
    return done


def simulate_iteration(problem, *, record: bool = True, stop_early: bool = False):
    """Run the iteration scheme for a cart-pole problem; the last iterate is judged."""
    from .metrics import metrics_from_trace
    from .result import Judgement, SimResult, Verdict
    p = problem
    it = p.iteration
    n = p.n_steps
    traj = np.zeros((n + 1, 4))
    u = np.zeros(n + 1)
    K = np.zeros((n + 1, 4))
    conv = np.full(it.n_iter, np.nan)
    Rinv = float(1.0 / np.atleast_2d(p.R)[0, 0])
    step = p.record_every if record else n + 1
    n_hist = n // step + 1
    hist = np.full((it.n_iter if record else 0, n_hist, 4), np.nan)
    done = iterate(p.design_const, p.x0.astype(float), np.ascontiguousarray(p.Q, float), Rinv,
                   np.ascontiguousarray(it.F, float), float(p.dt), n, int(it.n_iter),
                   it.variant == "backward", bool(p.conventions.clamp_pitch),
                   float(p.criterion.bound), traj, u, K, conv, hist, step,
                   workspace(n, it.variant == "backward"))
    t = np.arange(n + 1) * p.dt
    bad = ~np.all(np.isfinite(traj) & (np.abs(traj) <= p.criterion.bound), axis=1)
    metrics, verdict = metrics_from_trace(p, t, traj, u[:, None], u[:, None])
    if bad.any():
        k = int(np.argmax(bad))
        verdict = Judgement(Verdict.DIVERGED, float(t[k]), f"iterate {done} left the bound "
                            f"{p.criterion.bound:g} or became non-finite",
                            traj[max(k - 1, 0)].tolist())
    metrics["iterations"] = done
    metrics["convergence"] = [None if not np.isfinite(c) else float(c) for c in conv[:done]]
    sel = slice(0, n + 1, step)
    res = SimResult(p, t[sel], traj[sel], u[sel, None], u[sel, None], K[sel, None, :],
                    verdict, metrics, {"iterations": done})
    res.iterates = hist[:done] if record else None
    return res
