"""The CARE without scipy: numpy's candidate, refined and certified, equals scipy's
solution; an uncertified candidate falls back to scipy; the warm simulate / sweep path
runs with scipy unavailable."""
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from twrctl.control import acceptance, care as C, tracker as T
from twrctl.io.schema.scenario import load
from twrctl.sim.setup import problem_from_scenario

THESIS = Path(__file__).resolve().parents[1] / "scenarios" / "thesis"


def _anti_stabilising(A, G, Q):
    """The CARE solution on the *unstable* invariant subspace of the Hamiltonian: it
    solves the equation but destabilises (P < 0)."""
    n = A.shape[0]
    w, V = np.linalg.eig(np.block([[A, -G], [-Q, -A.T]]))
    U = V[:, w.real > 0]
    return np.real(U[n:] @ np.linalg.inv(U[:n]))


def _rel(P, ref):
    return np.abs(P - ref).max() / np.abs(ref).max()


@pytest.mark.parametrize("scenario, states", [
    ("twr-ev3-freezing-A.yaml", [(0, 0), (30, -100), (87.2, 0), (87.0, -400)]),
    ("twr-ev3-freezing-B.yaml", [(5, 10), (60, -250), (86.0, 0)]),
    ("cartpole-freezing.yaml", [(0, 0), (45, 50), (80.5, 0)]),
])
def test_the_numpy_candidate_certified_equals_scipy(scenario, states):
    """At SDC states of each plant (pitch, rate in deg, deg/s; up to the freezing
    limits), numpy's candidate refined and certified -- by the tracker (the engine's
    starting solution) and by care_certified (the designs) -- is scipy's P to 1e-10."""
    prob = problem_from_scenario(load(THESIS / scenario))
    pl = prob.plant
    for pitch, rate in states:
        x = np.zeros(pl.n_states)
        x[pl.pitch], x[pl.rate] = np.radians(pitch), np.radians(rate)
        A, B = prob.sdc(x)
        G = C.gram(B, prob.R)
        ref = C.care(A, B, prob.Q, prob.R)
        P0 = C.care_eig(A, G, prob.Q)
        assert P0 is not None and _rel(P0, ref) < 1e-6
        trk = T.new_tracker(len(A), prob.Q)
        T.offer(trk, P0)
        assert T.track(A, G, prob.Q, trk, 1e-10, 8) == T.OK
        assert T.stats(trk)["candidate_solves"] == 1
        assert _rel(trk.P, ref) < 1e-10, (pitch, rate)
        P, cnd = C.care_certified(A, G, prob.Q)
        assert _rel(P, ref) < 1e-10, (pitch, rate)
        assert cnd == pytest.approx(acceptance.cond(ref), rel=1e-6)
        assert _rel(C.care_fast(A, B, prob.Q, prob.R), ref) < 1e-10


def test_an_uncertified_candidate_gets_scipys_answer_or_its_error(monkeypatch):
    """A candidate that solves the CARE but destabilises is refused by the certificate:
    care_certified returns None and care_fast (what lqr and the designs use) returns
    scipy's solution; a CARE without a stabilising solution fails as scipy fails."""
    prob = problem_from_scenario(load(THESIS / "twr-ev3-freezing-A.yaml"))
    A, B = prob.sdc(np.radians([0, 0, 40, -50, 0]))
    Q, R = prob.Q, prob.R
    G = C.gram(B, R)
    bad = _anti_stabilising(A, G, Q)
    assert np.abs(A.T @ bad + bad @ A - bad @ G @ bad + Q).max() < 1e-6 * np.abs(bad).max()
    assert C.care_certified(A, G, Q, bad) is None
    monkeypatch.setattr(C, "care_eig", lambda A, G, Q: _anti_stabilising(A, G, Q))
    np.testing.assert_array_equal(C.care_fast(A, B, Q, R), C.care(A, B, Q, R))
    K, P = C.lqr(A, B, Q, R)
    np.testing.assert_array_equal(P, C.care(A, B, Q, R))
    monkeypatch.undo()
    A2 = np.diag([1.0, 2.0])
    B2 = np.array([[1.0], [0.0]])  # the second mode is unstable and uncontrollable
    assert C.care_certified(A2, C.gram(B2, np.eye(1)), np.eye(2)) is None
    with pytest.raises(C.CareError) as fast:
        C.care_fast(A2, B2, np.eye(2), np.eye(1))
    with pytest.raises(C.CareError) as ref:
        C.care(A2, B2, np.eye(2), np.eye(1))
    assert str(fast.value) == str(ref.value)


def test_the_engine_falls_back_to_scipy_when_the_candidate_is_refused(monkeypatch):
    """The engine's starting solution when numpy's candidate is refused (forced: the
    anti-stabilising one): the run still starts from the stabilising solution and
    follows the normal run."""
    from twrctl.sim import engine
    prob = problem_from_scenario(load(THESIS / "twr-ev3-freezing-A.yaml")).with_pitch(30.0)
    short = replace(prob, duration=0.2, criterion=replace(prob.criterion, window=0.1))
    good = engine.simulate(short)
    monkeypatch.setattr(C, "care_eig", lambda A, G, Q: _anti_stabilising(A, G, Q))
    bad = engine.simulate(short)
    assert bad.solver_stats["care_candidate_solves"] == 0
    assert bad.solver_stats["care_robust_solves"] >= 1
    assert bad.verdict.outcome == good.verdict.outcome
    assert _rel(bad.x, good.x) < 1e-8 and _rel(bad.K, good.K) < 1e-8


_NO_SCIPY = """
import json, sys
sys.modules["scipy"] = None  # any `import scipy...` raises ImportError
from twrctl.cli.app import run_app
codes = []
for args in json.loads(sys.argv[1]):
    try:
        codes.append(run_app(args))
    except SystemExit as exc:
        codes.append(exc.code)
print(json.dumps(codes))
"""


def _without_scipy(runs):
    """Exit codes and stdout lines of twrctl commands run in one process in which scipy
    cannot be imported (``sys.modules["scipy"] = None``: every import of it fails)."""
    proc = subprocess.run([sys.executable, "-c", _NO_SCIPY, json.dumps(runs)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.strip().splitlines()
    return json.loads(lines[-1]), lines[:-1], proc.stderr


def test_the_warm_simulate_path_needs_no_scipy(tmp_path):
    """With scipy unavailable, full runs of freezing (with and without the EKF, hard
    saturation), LQR and LQG on both plants, and the LQR scenario's sweep on a pool of
    two (this process and a worker started ahead), complete with
    their usual results: nothing on that path imports or calls scipy. (A freezing sweep
    still calls scipy in its runs past the limit, once the robot has fallen to 90 deg:
    there no certified solution exists in double precision and scipy's decides the
    divergence.)"""
    names = ["twr-ev3-freezing-A.yaml", "twr-ev3-freezing-ekf-A.yaml",
             "twr-ev3-freezing-A-hard-8v3.yaml", "twr-ev3-lqr.yaml", "twr-ev3-lqg-hard-8v3.yaml",
             "cartpole-freezing.yaml", "cartpole-lqr.yaml"]
    sweep = tmp_path / "sweep.json"
    runs = [["simulate", str(THESIS / n), "--no-trace", "--json"] for n in names]
    # (-j 2: with a worker started ahead, whose start-up would import scipy)
    runs.append(["sweep-angle", str(THESIS / "twr-ev3-lqr.yaml"), "-j", "2", "-o", str(sweep)])
    codes, lines, err = _without_scipy(runs)
    assert codes == [0] * len(runs), err[-3000:]
    docs = [json.loads(line) for line in lines if line.startswith("{")]
    assert [d["verdict"] for d in docs] == ["stabilised"] * len(names), docs
    thesis = load(THESIS / "twr-ev3-lqr.yaml").reference.max_angle_deg
    assert json.loads(sweep.read_text())["max_angle_deg"] == pytest.approx(thesis, abs=0.1)
