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
