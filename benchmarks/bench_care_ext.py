"""Extended-precision CARE steps: twrctl's fixed-point solver against mpmath.

The same algorithm (Newton corrections with the residual in extended precision and
the Lyapunov operator in double, then a Lyapunov certificate) with two arithmetics:
Python integers in fixed point (:mod:`twrctl.control.care_ext`, what the engine
uses) and mpmath (``MP_DIGITS`` digits), on the same continuation of the soft
constraint's 6-state CARE of Model A at 8.3 V from x6 = 50 V to 1e8 V (cond(P) from
4e9 to about 1e22), one warm-started solve per point, as the engine does step by step.
Double-double arithmetic (about 32 digits) is not an option for these steps: the
soft constraint's limits are decided at cond(P) of 1e30 to 1e60 (results/soft-limits/).

    python benchmarks/bench_care_ext.py      # needs mpmath (pip install mpmath)
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import scipy.linalg

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from twrctl.control import care_ext  # noqa: E402
from twrctl.control.care import care  # noqa: E402
from twrctl.control.dense import lyap_operator  # noqa: E402
from twrctl.models import soft, twr  # noqa: E402
from twrctl.models.params import MOTORS, TWRParams  # noqa: E402

MP_DIGITS = 80
Q = np.diag([20.0, 1, 1, 1, 5])


def soft_care(x6):
    c = twr.constants(TWRParams(), MOTORS["ev3-large"])
    A5, B5 = twr.sdc_matrices([0, 0, np.radians(14.0), np.radians(-200.0), 0], c, "A")
    Aa, Ba = soft.augmented(A5, B5, x6, 8.3)
    Qa, Ra = soft.augmented_weights(Q, 10.0, x6, 8.3)
    return Aa, Ba, Qa, Ra


def mp_solve(A, B, Q, R, P, maxit=40):
    """The same iteration and certificate in mpmath (P: mp matrix or array)."""
    import mpmath  # only this comparison needs it (pip install mpmath)
    mp = mpmath.mp
    mp.dps = MP_DIGITS
    n = A.shape[0]
    Am, Qm = mp.matrix(A.tolist()), mp.matrix(Q.tolist())
    Gm = mp.matrix((B @ np.linalg.solve(R, B.T)).tolist())
    P = mp.matrix(P.tolist()) if isinstance(P, np.ndarray) else P.copy()
    L = np.zeros((n * (n + 1) // 2,) * 2)
    for it in range(1, maxit + 1):
        GP = Gm * P
        res = Am.T * P + P * Am - P * GP + Qm
        lyap_operator(np.array((Am - GP).tolist(), dtype=float), L)
        d = scipy.linalg.lu_solve(scipy.linalg.lu_factor(L),
                                  [-float(res[i, j]) for i in range(n) for j in range(i, n)])
        e = 0
        big = 0.0
        for i in range(n):
            for j in range(i, n):
                P[i, j] = P[j, i] = P[i, j] + d[e]
                big = max(big, abs(d[e]) / abs(float(P[i, j])))
                e += 1
        if big < 2.0 ** -56:
            break
    Acl = Am - Gm * P
    mp.cholesky(P)
    mp.cholesky(-(Acl.T * P + P * Acl))
    return P


def main() -> None:
    x6s = np.geomspace(50.0, 1e8, 120)
    P0 = care(*soft_care(x6s[0]))
    t0 = time.perf_counter()
    start, sol = P0, None
    for x6 in x6s:
        sol = care_ext.solve(*soft_care(x6), start, cond_hint=1e16 if sol is None
                             else sol.cond)
        start = [sol.P_fx]
    t_fx = (time.perf_counter() - t0) / len(x6s)
    t0 = time.perf_counter()
    start = P0
    for x6 in x6s:
        start = mp_solve(*soft_care(x6), start)
    t_mp = (time.perf_counter() - t0) / len(x6s)
    gap = np.abs(np.array(start.tolist(), dtype=float) - sol.P).max() / np.abs(sol.P).max()
    print(f"{len(x6s)} warm-started solves, x6 = 50 .. 1e8 V, cond(P) up to {sol.cond:.2g}")
    print(f"fixed point ({care_ext.bits_for(sol.cond)} bits): {1e3 * t_fx:8.2f} ms a step")
    print(f"mpmath ({MP_DIGITS} digits):        {1e3 * t_mp:8.2f} ms a step "
          f"({t_mp / t_fx:.1f}x slower); solutions agree to {gap:.1e} relative")


if __name__ == "__main__":
    main()
