"""The fast CARE tracker agrees with scipy and never returns an unverified gain."""
import numpy as np
import pytest

from twrctl.control import care as C, tracker as T
from twrctl.models import twr
from twrctl.models.params import MOTORS, TWRParams

C_EV3 = twr.constants(TWRParams(), MOTORS["ev3-large"])
Q = np.diag([20.0, 1, 1, 1, 5])
R = 10 * np.eye(2)
RINV = np.linalg.inv(R)


def _advance(trk, A, B):
    G = B @ RINV @ B.T
    st = T.track(A, G, Q, trk, 1e-10, 8)
    if st != T.OK:
        T.place(trk, C.care(A, B, Q, R))
        assert T.track(A, G, Q, trk, 1e-10, 8) == T.OK
    return st


@pytest.mark.parametrize("form", ["A", "B", "AB"])
def test_tracker_follows_scipy_along_a_path(form):
    trk = T.new_tracker(5, Q)
    path = [(np.radians(40 - 0.004 * i), np.radians(-300 + 0.5 * i)) for i in range(3000)]
    worst = 0.0
    for i, (x3, x4) in enumerate(path):
        A, B = twr.sdc_matrices([0, 0, x3, x4, 0], C_EV3, form)
        _advance(trk, A, B)
        if i % 97 == 0:
            P = C.care(A, B, Q, R)
            K_ref = RINV @ B.T @ P
            K = RINV @ B.T @ trk.P
            worst = max(worst, np.abs(K - K_ref).max() / np.abs(K_ref).max())
    assert worst < 1e-8
    st = T.stats(trk)
    assert st["robust_solves"] < 10  # the tracker, not scipy, did the work
    assert st["calls"] - st["robust_solves"] > 2900


def test_tracker_asks_for_the_robust_solver_without_history():
    trk = T.new_tracker(5, Q)
    A, B = twr.sdc_matrices([0, 0, 0.3, 0.1, 0], C_EV3, "A")
    assert T.track(A, B @ RINV @ B.T, Q, trk, 1e-10, 8) == T.NEED_ROBUST


def test_tracker_refuses_a_jump_it_cannot_certify():
    """From the solution at one state, a distant state with another structure must not
    silently return a gain: either it converges to the true stabilising solution or it
    asks for the robust solver."""
    trk = T.new_tracker(5, Q)
    A, B = twr.sdc_matrices([0, 0, 0.05, 0.0, 0], C_EV3, "A")
    _advance(trk, A, B)
    A2, B2 = twr.sdc_matrices([0, 0, 1.5, 60.0, 0], C_EV3, "B")
    st = T.track(A2, B2 @ RINV @ B2.T, Q, trk, 1e-10, 8)
    if st == T.OK:
        np.testing.assert_allclose(trk.P, C.care(A2, B2, Q, R), rtol=1e-7)
    else:
        assert st == T.NEED_ROBUST


def test_care_without_stabilising_solution_raises():
    A = np.diag([1.0, 2.0])
    B = np.array([[1.0], [0.0]])  # the second mode is unstable and uncontrollable
    with pytest.raises(C.CareError):
        C.care(A, B, np.eye(2), np.eye(1))


def _anti_stabilising(A, G, Q):
    """The CARE solution on the *unstable* invariant subspace of the Hamiltonian."""
    n = A.shape[0]
    H = np.block([[A, -G], [-Q, -A.T]])
    w, V = np.linalg.eig(H)
    U = V[:, w.real > 0]
    return np.real(U[n:] @ np.linalg.inv(U[:n]))


def test_a_numpy_candidate_is_refined_and_certified():
    A, B = twr.sdc_matrices([0, 0, 0.6, 2.0, 0], C_EV3, "A")
    G = B @ RINV @ B.T
    P = C.care_eig(A, G, Q)
    np.testing.assert_allclose(P, C.care(A, B, Q, R), rtol=1e-10)
    trk = T.new_tracker(5, Q)
    T.offer(trk, P)
    assert T.track(A, G, Q, trk, 1e-10, 8) == T.OK
    assert T.stats(trk)["candidate_solves"] == 1 and T.stats(trk)["robust_solves"] == 0
    np.testing.assert_allclose(trk.P, C.care(A, B, Q, R), rtol=1e-10)


def test_a_non_stabilising_candidate_is_refused():
    """A CARE solution that does not stabilise (P < 0 here) must not be accepted."""
    A, B = twr.sdc_matrices([0, 0, 0.6, 2.0, 0], C_EV3, "A")
    G = B @ RINV @ B.T
    bad = _anti_stabilising(A, G, Q)
    assert np.abs(A.T @ bad + bad @ A - bad @ G @ bad + Q).max() < 1e-6 * np.abs(bad).max()
    trk = T.new_tracker(5, Q, rescue=False)
    T.offer(trk, bad)
    st = T.track(A, G, Q, trk, 1e-10, 8)
    if st == T.OK:  # refined from there, it may only have reached the stabilising one
        np.testing.assert_allclose(trk.P, C.care(A, B, Q, R), rtol=1e-8)
    else:
        assert st == T.NEED_ROBUST


def test_rescue_recovers_a_jump_and_can_be_declined():
    """A jump one chord step cannot follow (but where the last solution still stabilises
    the new model): the Newton-Kleinman rescue gives scipy's answer; with
    rescue=False the robust solver is asked for."""
    A1, B1 = twr.sdc_matrices([0, 0, 0.02, 0.0, 0], C_EV3, "A")
    A2, B2 = twr.sdc_matrices([0, 0, 0.15, 1.0, 0], C_EV3, "A")
    for rescue in (True, False):
        trk = T.new_tracker(5, Q, rescue=rescue)
        for _ in range(3):
            _advance(trk, A1, B1)
        st = T.track(A2, B2 @ RINV @ B2.T, Q, trk, 1e-10, 1)  # one chord step only
        if rescue:
            assert st == T.OK and T.stats(trk)["rescues"] >= 1
            np.testing.assert_allclose(trk.P, C.care(A2, B2, Q, R), rtol=1e-9)
        else:
            assert st == T.NEED_ROBUST and T.stats(trk)["rescues"] == 0


def test_every_compiled_size_follows_scipy():
    rng = np.random.default_rng(3)
    for n in T.SIZES:
        A = rng.normal(size=(n, n))
        B = rng.normal(size=(n, 1))
        Qn, Rn = np.eye(n), np.eye(1)
        trk = T.new_tracker(n, Qn)
        T.place(trk, C.care(A, B, Qn, Rn))
        assert T.track(A, B @ B.T, Qn, trk, 1e-10, 8) == T.OK
        for k in range(1, 20):  # a slowly varying A
            Ak = A + 1e-3 * k * np.eye(n)
            assert T.track(Ak, B @ B.T, Qn, trk, 1e-10, 8) == T.OK
        np.testing.assert_allclose(trk.P, C.care(Ak, B, Qn, Rn), rtol=1e-9)


# ------------------------------------------------------------ true cond(P), extended precision

def test_the_tracker_reports_the_true_cond_of_its_solutions():
    """cond(P) in the statistics is lambda_max / lambda_min of the accepted solutions (the
    largest over them), not the Cholesky-diagonal lower bound."""
    trk = T.new_tracker(5, Q)
    conds = []
    for i in range(400):
        A, B = twr.sdc_matrices([0, 0, np.radians(60 - 0.1 * i), np.radians(-200 + i), 0],
                                C_EV3, "A")
        _advance(trk, A, B)
        ev = np.linalg.eigvalsh(trk.P)
        conds.append(ev[-1] / ev[0])
        assert T.cond_now(trk) == pytest.approx(conds[-1], rel=1e-8)
        assert T.last_cond(trk) == pytest.approx(conds[-1], rel=1e-8)
    assert T.max_cond(trk) == pytest.approx(max(conds), rel=1e-8)
    assert trk.stat[T.S_LB_MAX] < 0.5 * max(conds)  # the old figure was a bound below


def _soft_care(x6, pitch_deg=14.0, rate_deg_s=-200.0):
    from twrctl.models import soft
    A5, B5 = twr.sdc_matrices([0, 0, np.radians(pitch_deg), np.radians(rate_deg_s), 0],
                              C_EV3, "A")
    Aa, Ba = soft.augmented(A5, B5, x6, 8.3)
    Qa, Ra = soft.augmented_weights(Q, 10.0, x6, 8.3)
    return Aa, Ba, Qa, Ra


def test_extended_precision_agrees_with_scipy_where_double_resolves_the_care():
    from twrctl.control import care_ext
    A, B, Qa, Ra = _soft_care(50.0)
    P = C.care(A, B, Qa, Ra)
    sol = care_ext.solve(A, B, Qa, Ra, P * (1 + 1e-4))  # a perturbed start
    assert sol is not None
    np.testing.assert_allclose(sol.P, P, rtol=1e-9, atol=1e-9 * np.abs(P).max())
    ev = np.linalg.eigvalsh(P)
    assert sol.cond == pytest.approx(ev[-1] / ev[0], rel=1e-6)


def test_extended_precision_certifies_where_double_cannot():
    """At x6 = 1e8 V cond(P) is beyond 1e16: the double-precision Cholesky certificate of
    the rounded solution fails (or scipy fails), the extended one holds, and the gain from
    the rounded P equals the extended-precision gain to double precision."""
    from twrctl.control import care_ext
    sol = None
    x6s = np.geomspace(50.0, 1e8, 120)  # continuation from a solution double resolves
    A, B, Qa, Ra = _soft_care(x6s[0])
    start = C.care(A, B, Qa, Ra)
    for x6 in x6s:
        A, B, Qa, Ra = _soft_care(x6)
        sol = care_ext.solve(A, B, Qa, Ra, start, cond_hint=1e16 if sol is None else sol.cond)
        assert sol is not None, x6
        start = [sol.P_fx]
    assert sol.cond > 1e17
    rows, bits = sol.P_fx
    K_mp = [v / (1 << bits) / Ra[0, 0] for v in rows[5]]
    np.testing.assert_allclose(sol.P[5] / Ra[0, 0], K_mp, rtol=1e-15)
    try:
        P = C.care(A, B, Qa, Ra)
    except C.CareError:
        P = None
    if P is not None:  # scipy returns something: it is not certifiably the solution
        assert np.linalg.eigvalsh(P)[0] <= 0 or \
            np.abs(P - sol.P).max() > 1e-6 * np.abs(sol.P).max()


def test_extended_precision_refuses_an_unstabilisable_care():
    from twrctl.control import care_ext
    A = np.diag([1.0, 2.0])  # the second mode is unstable and B does not reach it
    B = np.array([[1.0], [0.0]])
    assert care_ext.solve(A, B, np.eye(2), np.eye(1), np.eye(2)) is None


def test_p_positive_by_weyl_rests_on_a_proven_anchor():
    """Near the upright (a settled run) most steps prove P > 0 without factorising P
    (Weyl): |P - P_a|_F < 0.8 s for an anchor P_a whose lambda_min > s was proven by a
    Cholesky factor of P_a - s I. Along such a path the anchor's bound holds, every
    accepted P is within the margin of its anchor (or is the anchor) and > 0, and new
    anchors are the exception."""
    trk = T.new_tracker(5, Q)
    anchors, last = 0, None
    for i in range(2000):
        A, B = twr.sdc_matrices([0, 0, np.radians(2 - 1e-5 * i), np.radians(-0.2 + 1e-4 * i), 0],
                                C_EV3, "A")
        _advance(trk, A, B)
        s = trk.stat[T.S_MU]
        if i < 2:
            continue
        assert 0 < s < np.linalg.eigvalsh(trk.anc)[0]
        assert np.linalg.norm(trk.P - trk.anc) < 0.8 * s or np.array_equal(trk.P, trk.anc)
        assert np.linalg.eigvalsh(trk.P)[0] > 0
        if last is None or not np.array_equal(trk.anc, last):
            anchors, last = anchors + 1, trk.anc.copy()
    assert anchors < 100
