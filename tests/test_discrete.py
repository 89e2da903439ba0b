"""Design for the period: zero-order hold, DARE, dlqr, and the discrete freezing tables."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from twrctl import tables
from twrctl.control import care, discrete
from twrctl.io.schema.scenario import ScenarioError, load
from twrctl.models import twr
from twrctl.sim.engine import simulate
from twrctl.sim.sampled import simulate_implementation
from twrctl.sim.setup import build_table, problem_from_scenario

ROBOT = Path(__file__).resolve().parents[1] / "scenarios" / "robot"
LQR, FRZ_A = ROBOT / "twr-ev3-lqr.yaml", ROBOT / "twr-ev3-freezing-A.yaml"


@pytest.fixture(scope="module")
def ev3():
    pr = problem_from_scenario(load(LQR, ["implementation.design=continuous"]))
    A, B = twr.linearised(pr.design_const)
    return A, B, pr.Q, pr.R


def test_zoh_is_scipy_cont2discrete(ev3):
    A, B, _, _ = ev3
    Ad, Bd = discrete.zoh(A, B, 0.015)
    ref = scipy.signal.cont2discrete((A, B, np.eye(5), np.zeros((5, 2))), 0.015, "zoh")
    np.testing.assert_allclose(Ad, ref[0], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Bd, ref[1], rtol=1e-12, atol=1e-14)
    # batched over a grid of models, as the tables use it
    Ab, Bb = discrete.zoh(np.stack([A, 2 * A]), np.stack([B, B]), 0.015)
    np.testing.assert_array_equal(Ab[0], Ad)
    np.testing.assert_allclose(Ab[1], scipy.linalg.expm(2 * A * 0.015), rtol=1e-12)


def test_dlqr_is_the_gain_of_scipys_dare(ev3):
    A, B, Q, R = ev3
    for T in (0.004, 0.015, 0.03):
        Ad, Bd = discrete.zoh(A, B, T)
        K, P = discrete.dlqr(Ad, Bd, Q, R)
        Ps = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
        Ks = np.linalg.solve(R + Bd.T @ Ps @ Bd, Bd.T @ Ps @ Ad)
        np.testing.assert_allclose(K, Ks, rtol=1e-9)
        assert discrete.spectral_radius(Ad - Bd @ K) < 1
        # the batched doubling solver gives the same P
        Pb, ok = discrete.dare_doubling(Ad[None], Bd[None], Q, R)
        assert ok[0]
        np.testing.assert_allclose(Pb[0], Ps, rtol=1e-9)


def test_discrete_gains_tend_to_the_continuous_ones(ev3):
    A, B, Q, R = ev3
    Kc = care.lqr(A, B, Q, R)[0]
    errs = [np.abs(discrete.lqr_sampled(A, B, Q, R, T)[0] - Kc).max() / np.abs(Kc).max()
            for T in (0.03, 0.01, 0.001, 1e-4)]
    assert all(a > b for a, b in zip(errs, errs[1:]))  # monotone in the period
    assert errs[-1] < 2e-3 and errs[0] > 0.1  # first order in T; 30 ms is 18 % off
    assert errs[2] / errs[3] == pytest.approx(10, rel=0.1)


def test_a_dare_without_stabilising_solution_is_refused():
    Ad, Bd = np.diag([2.0, 0.5]), np.array([[0.0], [1.0]])  # unstable mode not reachable
    with pytest.raises(discrete.DareError):
        discrete.dlqr(Ad, Bd, np.eye(2), np.eye(1))
    P, ok = discrete.dare_doubling(Ad[None], Bd[None], np.eye(2), np.eye(1))
    assert not (ok[0] and discrete.verify(Ad[None], Bd[None], np.eye(2), np.eye(1), P)[0][0])


def test_discrete_table_is_each_cells_dlqr():
    """Each cell of a discrete table is dlqr of the zero-order hold of that cell's SDC
    model at the period; K5 is the linear design's dlqr K5; Model B still fails at 0."""
    sc = load(FRZ_A, ["implementation.period=30 ms"])
    pr = problem_from_scenario(sc)
    t = build_table(sc, (-20, 20, 5), (-130, 130, 65))
    assert t.meta["design"] == "discrete" and t.meta["design_period_s"] == 0.03
    for i, j in [(0, 0), (4, 2), (8, 4), (2, 3)]:
        A, B = twr.sdc_matrices(np.radians([0, 0, t.x3_deg[i], t.x4_deg_s[j], 0]),
                                pr.design_const, "A", pr.switch_deg)
        K = discrete.lqr_sampled(A, B, pr.Q, pr.R, 0.03)[0]
        np.testing.assert_allclose(t.gains[i, j], K[0, :4], rtol=1e-8)
    assert t.K5 == pytest.approx(tables.linear_gain(pr)[0, 4], rel=1e-12)
    c = build_table(load(FRZ_A, ["implementation.design=continuous"]),
                         (-20, 20, 5), (-130, 130, 65))
    assert np.abs(t.gains[4, 2] - c.gains[4, 2]).max() > 1  # 30 ms: K3 differs by > 1 V/rad
    with pytest.raises(tables.TableBuildError, match="Model B divides by the pitch") as ei:
        build_table(load(FRZ_A, ["model=B"]), (-20, 20, 5), (-130, 130, 65))
    assert {f.x3_deg for f in ei.value.failures} == {0.0}


def test_a_table_of_another_period_is_refused(tmp_path):
    path = tables.write(tmp_path / "t.json", build_table(load(FRZ_A)))  # 15 ms
    sc = load(FRZ_A, ["implementation.period=20 ms", f"implementation.table={path}"])
    with pytest.raises(ScenarioError, match="design_period_s 0.015"):
        simulate(problem_from_scenario(sc))
    sc = load(FRZ_A, ["implementation.design=continuous", f"implementation.table={path}"])
    with pytest.raises(ScenarioError, match="design 'discrete'"):
        simulate(problem_from_scenario(sc))


def test_exact_discrete_gains_are_each_ticks_dlqr():
    """table: exact with the discrete design solves the DARE of the measured state's frozen
    model at every tick: its gains are that model's dlqr, and the run follows the table's."""
    sets = ["simulation.duration=2", "initial.pitch=12", "implementation.timing=none",
            "implementation.wheel_rate=exact"]  # the driver's speed falls (issue 27)
    sc = load(FRZ_A, sets + ["implementation.table=exact"])
    pr = problem_from_scenario(sc)
    r = simulate_implementation(sc, pr)
    assert r.verdict.outcome != "controller failure", r.verdict
    k = 150 * 5  # the 6th tick
    A, B = twr.sdc_matrices(np.r_[0, 0, r.y[k, 2], r.y[k, 3], 0], pr.design_const, "A")
    np.testing.assert_allclose(r.K[k], discrete.lqr_sampled(A, B, pr.Q, pr.R, 0.015)[0],
                               rtol=1e-9)
    tab = simulate_implementation(load(FRZ_A, sets), problem_from_scenario(load(FRZ_A, sets)))
    assert np.abs(np.degrees(r.x[:, 2] - tab.x[:, 2])).max() < 0.5  # table error only


def test_past_60_ms_only_the_discrete_design_settles():
    """The design's period alone (no brick timing, the true wheel rate: with the driver's
    speed no estimator settles at these gains, studies/wheel-rate.yaml): at 60 ms both
    designs settle from 1.7 deg, the discrete one with half the continuous one's wobble; at
    80 ms the continuous design leaves a wobble above the settling band where the discrete
    one settles."""
    def run(period, design):
        sc = load(LQR, ["implementation.timing=none", f"implementation.period={period}",
                        "initial.pitch=1.7", "implementation.wheel_rate=exact",
                        f"implementation.design={design}"])
        return simulate_implementation(sc, problem_from_scenario(sc))
    wobble = {d: run("60 ms", d).metrics["final_window_peak_rate_deg_s"]
              for d in ("continuous", "discrete")}
    assert wobble["discrete"] < 0.7 * wobble["continuous"]
    cont, disc = run("80 ms", "continuous"), run("80 ms", "discrete")
    assert cont.verdict.outcome == "not settled"
    assert cont.metrics["final_window_peak_rate_deg_s"] > 5
    assert disc.verdict.stabilised and disc.metrics["final_window_peak_rate_deg_s"] < 4


def test_at_30_ms_on_the_brick_the_8_3_V_limit_sets_the_angle():
    """LQR at 30 ms on the ev3dev profile (seed 0, the true wheel rate): both designs hold
    20.0 deg and lose 20.2 deg; the 8.3 V limit, not the design, sets the angle."""
    for design in ("continuous", "discrete"):
        verdicts = {}
        for pitch in (20.0, 20.2):
            sc = load(LQR, ["implementation.period=30 ms", f"implementation.design={design}",
                            f"initial.pitch={pitch}", "implementation.wheel_rate=exact"])
            verdicts[pitch] = simulate_implementation(sc, problem_from_scenario(sc)).verdict
        assert verdicts[20.0].stabilised and verdicts[20.2].outcome == "diverged", design


def test_an_older_continuous_table_is_named_as_such(tmp_path):
    t = build_table(load(FRZ_A, ["implementation.design=continuous"]))
    for k in ("design", "design_period_s"):
        t.meta.pop(k)  # as a table written before the discrete design
    path = tables.write(tmp_path / "old.json", t)
    sc = load(FRZ_A, [f"implementation.table={path}"])
    with pytest.raises(ScenarioError, match="design 'continuous' \\(scenario: 'discrete'\\)"):
        simulate(problem_from_scenario(sc))
    sc = load(FRZ_A, [f"implementation.table={path}", "implementation.design=continuous",
                      "simulation.duration=1.5"])
    assert simulate(problem_from_scenario(sc)).verdict.outcome != "controller failure"


def test_doubling_agrees_with_scipy_on_random_systems():
    """The batched doubling DARE (the tables' solver) against scipy on random sampled
    systems (some open-loop unstable), 40 at once: same P where scipy finds one."""
    rng = np.random.default_rng(7)
    n, m, N = 5, 2, 40
    A = rng.normal(0, 1.0, (N, n, n))
    B = rng.normal(0, 1.0, (N, n, m))
    Ad, Bd = discrete.zoh(A, B, 0.05)
    Q, R = np.diag([20.0, 1, 1, 1, 5]), 10 * np.eye(m)
    P, conv = discrete.dare_doubling(Ad, Bd, Q, R)
    ok, _, rho = discrete.verify(Ad, Bd, Q, R, P)
    assert (conv & ok).sum() >= 35 and np.all(rho[ok] < 1)
    assert any(discrete.spectral_radius(a) > 1 for a in Ad[ok])  # unstable ones included
    for c in np.flatnonzero(conv & ok):
        Ps = scipy.linalg.solve_discrete_are(Ad[c], Bd[c], Q, R)
        np.testing.assert_allclose(P[c], Ps, rtol=1e-7, atol=1e-9 * np.abs(Ps).max())
