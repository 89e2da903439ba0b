"""`twrctl design`: the LQR design as control.lqr reports it (K, P, poles, A, B)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.io
from typer.testing import CliRunner

from twrctl import tables
from twrctl.cli.main import app
from twrctl.io.schema.scenario import load
from twrctl.sim.setup import problem_from_scenario

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "scenarios" / "thesis"
runner = CliRunner()


def design(*args) -> dict:
    r = runner.invoke(app, ["design", *map(str, args), "--json"])
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout)


def _care_residual(d) -> float:
    A, B, Q, R, P = (np.array(d[k]) for k in ("A_si", "B_si", "Q_si", "R_si", "P_si"))
    res = A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T @ P) + Q
    return float(np.abs(res).max() / np.abs(P).max())


def test_lqr_design_is_the_readme_gain_with_its_care_and_poles():
    d = design(THESIS / "twr-ev3-lqr.yaml")
    K = np.array(d["K_si"])
    np.testing.assert_allclose(K[0], [-1.3908, -1.4487, -59.8476, -7.1681, -0.5], atol=6e-5)
    np.testing.assert_array_equal(K[0], K[1])  # both motors, one voltage
    assert "linearised model at the upright (eq. 4.66)" in d["linearisation"]
    assert _care_residual(d) < 1e-10
    A, B = np.array(d["A_si"]), np.array(d["B_si"])
    np.testing.assert_allclose(K, np.linalg.solve(np.array(d["R_si"]),
                                                  B.T @ np.array(d["P_si"])), rtol=1e-9)
    poles = np.array([complex(p["real_per_s"], p["imag_rad_s"]) for p in
                      d["closed_loop_poles"]])
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(np.linalg.eigvals(A - B @ K)),
                               rtol=1e-9)
    assert (poles.real < 0).all() and d["states"][2] == "pitch" and d["input_units"] == "V"
    assert d["state_units"] == ["rad", "rad/s", "rad", "rad/s", "rad s"]


def test_freezing_design_at_a_state_equals_the_tabulated_gain():
    """K(x) of the SDC model at (30 deg, 100 deg/s) by scipy's CARE equals the gain the
    lookup-table builder's own tracked solver finds there."""
    d = design(THESIS / "twr-ev3-freezing-A.yaml", "--at", "pitch=30,rate=100")
    assert d["at"] == {"pitch_deg": 30.0, "pitch_rate_deg_s": 100.0}
    assert "SDC model A at pitch 30 deg" in d["linearisation"]
    problem = problem_from_scenario(load(THESIS / "twr-ev3-freezing-A.yaml"))
    vals, failed = tables.exact_values(problem, np.array([30.0]), np.array([100.0]))
    assert not failed
    np.testing.assert_allclose(np.array(d["K_si"])[0], vals[0, 0], rtol=1e-7)
    assert _care_residual(d) < 1e-9
    up = design(THESIS / "twr-ev3-freezing-A.yaml")
    assert not np.allclose(up["K_si"], d["K_si"], rtol=1e-3)  # the gain depends on the state


def test_soft_design_is_six_states_and_writes_mat(tmp_path):
    out = tmp_path / "d.mat"
    d = design(THESIS / "twr-ev3-freezing-A-soft-8v3.yaml", "--at", "pitch=10,x6=3", "-o", out)
    assert len(d["states"]) == 6 and d["states"][5] == "soft_input_state"
    assert np.array(d["K_si"]).shape == (1, 6) and d["at"]["x6_V"] == 3.0
    assert _care_residual(d) < 1e-9
    m = scipy.io.loadmat(out, simplify_cells=True)
    np.testing.assert_allclose(np.atleast_2d(m["K_si"]), d["K_si"])
    assert m["closed_loop_poles"].dtype.kind == "c" and len(m["closed_loop_poles"]) == 6


def test_lqg_design_prints_the_kalman_filter_with_the_thesis_pk():
    from test_estimation import PK_EV3

    d = design(THESIS / "twr-ev3-lqg.yaml")
    e = d["estimator"]
    np.testing.assert_allclose(e["Pk_si"], PK_EV3, atol=6e-5)  # appendix A.5.7
    np.testing.assert_allclose(e["L_si"], np.array(e["Pk_si"]) @ np.linalg.inv(e["Rk_si"]))
    assert all(p["real_per_s"] < 0 for p in e["poles"])
    assert design(THESIS / "twr-ev3-lqr.yaml")["estimator"] is None


def test_design_uses_the_design_parameters():
    d = design(THESIS / "twr-ev3-uncertain-lqg-hard-8v3.yaml")
    nominal = design(THESIS / "twr-ev3-lqg-hard-8v3.yaml")
    assert "on the design parameters (design:)" in d["linearisation"]
    assert d["K_si"] == nominal["K_si"]  # designed on the nominal robot, run on +10 %


def test_cartpole_and_json_file(tmp_path):
    out = tmp_path / "d.json"
    d = design(THESIS / "cartpole-lqr.yaml", "-o", out)
    assert d["input_units"] == "N" and d["inputs"] == ["cart_force"]
    assert json.loads(out.read_text())["K_si"] == d["K_si"]


def test_human_output_reads_like_python_control():
    r = runner.invoke(app, ["design", str(THESIS / "twr-ev3-lqr.yaml")], terminal_width=160)
    assert r.exit_code == 0
    for head in ("A =", "B =", "K =", "P =", "closed-loop poles"):
        assert head in r.stdout
    assert "-59.8476" in r.stdout


@pytest.mark.parametrize("args, words", [
    (["--at", "pitch=x"], "pitch must be a number"),
    (["--at", "yaw=3"], "expected pitch=DEG,rate=DEG_S"),
    (["--at", "x6=2"], "x6 applies to a freezing controller with the soft constraint"),
    (["-o", "d.txt"], "expected a .json or .mat file"),
])
def test_bad_input_is_one_line(tmp_path, args, words):
    args = [a.replace("d.txt", str(tmp_path / "d.txt")) for a in args]
    r = runner.invoke(app, ["design", str(THESIS / "twr-ev3-freezing-A.yaml"), *args])
    assert r.exit_code == 2 and words in r.output and "Traceback" not in r.output
    assert not list(tmp_path.iterdir())
