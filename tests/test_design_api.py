"""The design API a python-control user recognises: ``twrctl.lqr`` returns what
``control.lqr`` returns, ``twrctl.design`` a scenario's controller at a state, and
``simulate(x0=, duration=, gain=)`` with (states x time) arrays."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import twrctl
from twrctl.io.guard.messages import InputError

ROOT = Path(__file__).resolve().parents[1]
LQR = ROOT / "scenarios" / "thesis" / "twr-ev3-lqr.yaml"
FREEZING = ROOT / "scenarios" / "thesis" / "twr-ev3-freezing-A.yaml"


def close(a, b, rtol=1e-10):
    """Equal to ``rtol`` of the largest entry (the thesis case's entries span 0.5-4800)."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    scale = max(float(np.abs(b).max()), 1.0)
    assert float(np.abs(a - b).max()) <= rtol * scale, (a, b)


def test_lqr_is_control_lqr_on_the_thesis_case():
    ct = pytest.importorskip("control")
    d = twrctl.design(LQR)
    K, S, E = twrctl.lqr(d.A, d.B, d.Q, d.R)
    K2, S2, E2 = ct.lqr(d.A, d.B, d.Q, d.R)
    close(K, K2)
    close(S, S2)
    close(np.sort_complex(E), np.sort_complex(E2))
    # the scenario's own design is that gain (the thesis's K1..K5)
    close(d.K, K2)
    close(d.S, S2)
    assert d.K[0].round(4).tolist() == [-1.3908, -1.4487, -59.8476, -7.1681, -0.5]
    # control.lqr(sys, Q, R) and a cross term N, the same
    sys_ = d.to_statespace()
    close(twrctl.lqr(sys_, d.Q, d.R)[0], K2)
    N = np.full((5, 2), 0.1)
    close(twrctl.lqr(d.A, d.B, d.Q, d.R, N)[0], ct.lqr(d.A, d.B, d.Q, d.R, N)[0])


def test_lqr_without_python_control():
    """Textbook double integrator: K = [1, sqrt(3)], poles -sqrt(3)/2 +- j/2."""
    K, S, E = twrctl.lqr([[0, 1], [0, 0]], [[0], [1]], np.eye(2), [[1]])
    assert np.allclose(K, [[1, 3 ** 0.5]], atol=1e-12)
    assert np.allclose(S, [[3 ** 0.5, 1], [1, 3 ** 0.5]], atol=1e-12)
    assert np.allclose(np.sort_complex(E), [-(3 ** 0.5) / 2 - 0.5j, -(3 ** 0.5) / 2 + 0.5j])
    with pytest.raises(ValueError, match="shapes"):
        twrctl.lqr(np.eye(2), [[0], [1]], np.eye(3), [[1]])
    with pytest.raises(ValueError, match="no stabilising"):  # (A, B) not stabilisable
        twrctl.lqr([[1, 0], [0, 1]], [[1], [0]], np.eye(2), [[1]])


def test_design_at_a_state_is_the_sdc_model_there():
    d = twrctl.design(FREEZING, state={"pitch": 30, "pitch_rate": 100})
    K, S, E = d  # unpacks as control.lqr's triple
    # K and S solve the CARE of the SDC matrices at that state (eq. 5.5)
    res = d.A.T @ S + S @ d.A - S @ d.B @ np.linalg.solve(d.R, d.B.T @ S) + d.Q
    assert np.abs(res).max() < 1e-8 * np.abs(S).max()
    close(K, np.linalg.solve(d.R, d.B.T @ S))
    assert np.all(E.real < 0) and d.at == {"pitch_deg": 30.0, "pitch_rate_deg_s": 100.0}
    up = twrctl.design(FREEZING)
    assert not np.allclose(up.A, d.A)  # the model depends on the state
    with pytest.raises(InputError, match="state: 'tilt'"):
        twrctl.design(FREEZING, state={"tilt": 3})


def test_to_statespace_round_trip():
    ct = pytest.importorskip("control")
    d = twrctl.design(LQR)
    cl = d.to_statespace(closed_loop=True)
    close(np.sort_complex(ct.poles(cl)), np.sort_complex(d.E), rtol=1e-9)
    assert cl.state_labels[2] == "pitch"


def test_simulate_from_a_state_with_a_gain_of_ones_own():
    d = twrctl.design(LQR)
    x0 = [0.0, 0.0, 0.2, 0.1, 0.0]
    sim = twrctl.simulate(LQR, x0=x0, duration=2, gain=d.K)
    assert sim.x.shape == (5, len(sim.t)) and sim.u.shape == (2, len(sim.t))
    assert sim.t[-1] == pytest.approx(2.0) and np.allclose(sim.x[:, 0], x0)
    assert sim.stabilised
    # the gain is used: a gain of half the pitch feedback gives another run
    weak = d.K.copy()
    weak[:, 2] *= 0.5
    other = twrctl.simulate(LQR, x0=x0, duration=2, gain=weak)
    assert not np.allclose(other.x[2], sim.x[2])
    assert np.allclose(other.gains.K[0], weak)
    # the same run as the scenario's own start when x0 is what it would be
    same = twrctl.simulate(LQR, set={"initial.pitch": 20, "simulation.duration": 2})
    again = twrctl.simulate(LQR, duration=2, x0=same.x[:, 0])
    assert np.array_equal(same.x, again.x)
    with pytest.raises(InputError, match="duration: expected seconds longer than"):
        twrctl.simulate(LQR, duration=0.5)
    with pytest.raises(InputError, match="x0: only the position"):
        twrctl.simulate(LQR, x0=[0, 1, 0, 0, 0])
    with pytest.raises(InputError, match="gain: expected a finite 2 x 5"):
        twrctl.simulate(LQR, gain=np.ones((3, 3)))
    with pytest.raises(InputError, match="computes its own gain"):
        twrctl.simulate(FREEZING, gain=d.K)
