"""The fast CARE tracker agrees with scipy and never returns an unverified gain."""
import numpy as np
import pytest

from twrctl.control import care as C
from twrctl.models import twr
from twrctl.models.params import MOTORS, TWRParams

C_EV3 = twr.constants(TWRParams(), MOTORS["ev3-large"])
Q = np.diag([20.0, 1, 1, 1, 5])
R = 10 * np.eye(2)
RINV = np.linalg.inv(R)


def _advance(trk, A, B):
    G = B @ RINV @ B.T
    st = C.track(A, G, Q, trk, 1e-10, 8)
    if st != C.OK:
        C.place(trk, C.care(A, B, Q, R))
        assert C.track(A, G, Q, trk, 1e-10, 8) == C.OK
    return st


@pytest.mark.parametrize("form", ["A", "B", "AB"])
def test_tracker_follows_scipy_along_a_path(form):
    trk = C.new_tracker(5, Q)
    path = [(np.radians(40 - 0.004 * i), np.radians(-300 + 0.5 * i)) for i in range(3000)]
    worst = 0.0
    for i, (x3, x4) in enumerate(path):
        A, B = twr.sdc_matrices([0, 0, x3, x4, 0], C_EV3, form)
        _advance(trk, A, B)
        if i % 97 == 0:
            P = C.care(A, B, Q, R)
            K_ref = RINV @ B.T @ P
            K = RINV @ B.T @ trk[C.T_P]
            worst = max(worst, np.abs(K - K_ref).max() / np.abs(K_ref).max())
    assert worst < 1e-8
    st = C.stats(trk)
    assert st["robust_solves"] < 10  # the tracker, not scipy, did the work
    assert st["calls"] - st["robust_solves"] > 2900


def test_tracker_asks_for_the_robust_solver_without_history():
    trk = C.new_tracker(5, Q)
    A, B = twr.sdc_matrices([0, 0, 0.3, 0.1, 0], C_EV3, "A")
    assert C.track(A, B @ RINV @ B.T, Q, trk, 1e-10, 8) == C.NEED_ROBUST


def test_tracker_refuses_a_jump_it_cannot_certify():
    """From the solution at one state, a distant state with another structure must not
    silently return a gain: either it converges to the true stabilising solution or it
    asks for the robust solver."""
    trk = C.new_tracker(5, Q)
    A, B = twr.sdc_matrices([0, 0, 0.05, 0.0, 0], C_EV3, "A")
    _advance(trk, A, B)
    A2, B2 = twr.sdc_matrices([0, 0, 1.5, 60.0, 0], C_EV3, "B")
    st = C.track(A2, B2 @ RINV @ B2.T, Q, trk, 1e-10, 8)
    if st == C.OK:
        np.testing.assert_allclose(trk[C.T_P], C.care(A2, B2, Q, R), rtol=1e-7)
    else:
        assert st == C.NEED_ROBUST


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


def test_a_schur_candidate_is_refined_and_certified():
    A, B = twr.sdc_matrices([0, 0, 0.6, 2.0, 0], C_EV3, "A")
    G = B @ RINV @ B.T
    P = C.care_schur(A, G, Q)
    np.testing.assert_allclose(P, C.care(A, B, Q, R), rtol=1e-10)
    trk = C.new_tracker(5, Q)
    C.offer(trk, P)
    assert C.track(A, G, Q, trk, 1e-10, 8) == C.OK
    assert C.stats(trk)["schur_solves"] == 1 and C.stats(trk)["robust_solves"] == 0
    np.testing.assert_allclose(trk[C.T_P], C.care(A, B, Q, R), rtol=1e-10)


def test_a_non_stabilising_candidate_is_refused():
    """A CARE solution that does not stabilise (P < 0 here) must not be accepted."""
    A, B = twr.sdc_matrices([0, 0, 0.6, 2.0, 0], C_EV3, "A")
    G = B @ RINV @ B.T
    bad = _anti_stabilising(A, G, Q)
    assert np.abs(A.T @ bad + bad @ A - bad @ G @ bad + Q).max() < 1e-6 * np.abs(bad).max()
    trk = C.new_tracker(5, Q, rescue=False)
    C.offer(trk, bad)
    st = C.track(A, G, Q, trk, 1e-10, 8)
    if st == C.OK:  # refined from there, it may only have reached the stabilising one
        np.testing.assert_allclose(trk[C.T_P], C.care(A, B, Q, R), rtol=1e-8)
    else:
        assert st == C.NEED_ROBUST


def test_rescue_recovers_a_jump_and_can_be_declined():
    """A jump one chord step cannot follow (but where the last solution still stabilises
    the new model): the Newton-Kleinman rescue gives scipy's answer; with
    rescue=False the robust solver is asked for."""
    A1, B1 = twr.sdc_matrices([0, 0, 0.02, 0.0, 0], C_EV3, "A")
    A2, B2 = twr.sdc_matrices([0, 0, 0.15, 1.0, 0], C_EV3, "A")
    for rescue in (True, False):
        trk = C.new_tracker(5, Q, rescue=rescue)
        for _ in range(3):
            _advance(trk, A1, B1)
        st = C.track(A2, B2 @ RINV @ B2.T, Q, trk, 1e-10, 1)  # one chord step only
        if rescue:
            assert st == C.OK and C.stats(trk)["rescues"] >= 1
            np.testing.assert_allclose(trk[C.T_P], C.care(A2, B2, Q, R), rtol=1e-9)
        else:
            assert st == C.NEED_ROBUST and C.stats(trk)["rescues"] == 0


def test_every_compiled_size_follows_scipy():
    rng = np.random.default_rng(3)
    for n in C.SIZES:
        A = rng.normal(size=(n, n))
        B = rng.normal(size=(n, 1))
        Qn, Rn = np.eye(n), np.eye(1)
        trk = C.new_tracker(n, Qn)
        C.place(trk, C.care(A, B, Qn, Rn))
        assert C.track(A, B @ B.T, Qn, trk, 1e-10, 8) == C.OK
        for k in range(1, 20):  # a slowly varying A
            Ak = A + 1e-3 * k * np.eye(n)
            assert C.track(Ak, B @ B.T, Qn, trk, 1e-10, 8) == C.OK
        np.testing.assert_allclose(trk[C.T_P], C.care(Ak, B, Qn, Rn), rtol=1e-9)
