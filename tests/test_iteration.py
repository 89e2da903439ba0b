"""The iteration scheme (thesis 6.3): both variants converge to a fixed point."""
from pathlib import Path

import numpy as np
import pytest

from twrctl.io.schema.scenario import load
from twrctl.sim.engine import simulate
from twrctl.sim.setup import problem_from_scenario

SC = Path(__file__).resolve().parents[1] / "scenarios" / "thesis" / "cartpole-iteration.yaml"


@pytest.mark.parametrize("variant", ["forward", "backward"])
def test_iterates_converge_and_are_recorded(variant):
    sc = load(SC, ["initial.pitch=40", "simulation.dt=1e-4", "simulation.record_every=100",
                   "controller.iteration.iterations=12",
                   f"controller.iteration.variant={variant}"])
    res = simulate(problem_from_scenario(sc))
    assert res.verdict.stabilised
    conv = res.metrics["convergence"]
    assert conv[0] is None and len(conv) == 12
    assert conv[1] > 1e-3  # the first LTV iterate (frozen at x0) differs
    assert conv[-1] < 1e-9 * conv[1]  # a fixed point
    assert res.iterates.shape == (12, 1001, 4)
    np.testing.assert_allclose(res.iterates[-1], res.x, atol=1e-12)


def test_variants_differ_and_frozen_first_iterate():
    base = ["initial.pitch=40", "simulation.dt=1e-4", "controller.iteration.iterations=1"]
    fwd = simulate(problem_from_scenario(load(SC, base)))
    bwd = simulate(problem_from_scenario(load(SC, base + ["controller.iteration.variant="
                                                           "backward"])))
    assert np.abs(fwd.x - bwd.x).max() > 1e-3
    # iteration 1 is the LTV problem frozen at x0: the trajectory is that of a linear system
    assert fwd.metrics["iterations"] == 1


def test_the_thesis_angle_is_an_island_above_the_first_boundary():
    """61.3 deg (the thesis's maximum) is stabilised, 61.2 and 61.4 are not: the stable
    set is not an interval, and twrctl's 60.9 is the largest angle below its first gap."""
    from twrctl.analysis.parallel import map_jobs
    from twrctl.analysis.sweep import judge
    prob = problem_from_scenario(load(SC))
    got = {a: o for a, o, _ in map_jobs(judge, [(prob, a) for a in (60.9, 61.0, 61.3, 61.4)])}
    assert got == {60.9: "stabilised", 61.0: "diverged", 61.3: "stabilised",
                   61.4: "diverged"}


def _sum(terms):
    s = 0.0
    for t in terms:
        s += t
    return s


def _dense_forward_march(c, x0, Q, Rinv, F, dt, n_steps, prev):
    """One forward-marching iteration (A.6.8) in plain Python, with the dense sums."""
    from twrctl.models import cartpole
    n = 4
    P = [[float(F[i, j]) for j in range(n)] for i in range(n)]
    x = [float(v) for v in x0]
    out = []
    for i in range(n_steps + 1):
        A, B = cartpole.sdc_matrices(prev[i], c)
        pb = [_sum(P[a][k] * B[k, 0] for k in range(n)) for a in range(n)]
        rhs = [[0.0] * n for _ in range(n)]
        for a in range(n):
            for b in range(n):
                s = Q[a, b]
                for k in range(n):
                    s += P[a][k] * A[k, b] + A[k, a] * P[k][b]
                rhs[a][b] = s - pb[a] * pb[b] * Rinv
        P = [[P[a][b] + dt * rhs[a][b] for b in range(n)] for a in range(n)]
        u = 0.0
        for j in range(n):
            s = 0.0
            for m in range(n):
                s += B[m, 0] * P[m][j]
            u -= Rinv * s * x[j]
        out.append(list(x))
        if i == n_steps:
            break
        xn = []
        for a in range(n):
            s = B[a, 0] * u
            for b in range(n):
                s += A[a, b] * x[b]
            xn.append(x[a] + dt * s)
        xn[2] = min(max(xn[2], -0.5 * np.pi), 0.5 * np.pi)
        x = xn
    return np.array(out)


def test_the_compiled_riccati_march_is_the_dense_loop_to_the_last_bit():
    """The kernel's right-hand side skips A's zeros and computes half of the symmetric
    matrix; it keeps the dense sum's order, so the second iterate (along the first) is
    the plain loop's exactly."""
    from dataclasses import replace
    prob = problem_from_scenario(load(SC, ["initial.pitch=61.3"]))
    prob = replace(prob, duration=300 * prob.dt,
                   iteration=replace(prob.iteration, n_iter=1))
    first = simulate(prob).x  # iterate 1: frozen at x0
    two = simulate(replace(prob, iteration=replace(prob.iteration, n_iter=2))).x
    Rinv = 1.0 / float(np.atleast_2d(prob.R)[0, 0])
    ref = _dense_forward_march(prob.design_const, prob.x0, prob.Q, Rinv, prob.iteration.F,
                               prob.dt, prob.n_steps, first)
    assert np.array_equal(two, ref)
