"""A controller kind defined in one file under tests/ (controllers/pole_placement.py: a
fixed gain by ``scipy.signal.place_poles``) runs through the real CLI's simulate,
sweep-angle, the sampled loop (a scenario with an ``implementation:``) and lut: the
controller registry is the only place twrctl learns of a kind (no edit under twrctl/).

The CLI finds the kind through ``TWRCTL_CONTROLLERS`` (docs/guide/extending.md, "Adding a
controller kind"), the pendulum through ``TWRCTL_PLANTS`` (tests/plants). The numbers are
checked against the closed-loop poles asked for and the physics, not against twrctl's
own output.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.linalg
import yaml

import plugin_cli

HERE = Path(__file__).parent
KIND_FILE = HERE / "controllers" / "pole_placement.py"
PLANT_FILE = HERE / "plants" / "pivot_pendulum.py"
ROBOT = plugin_cli.ROOT / "scenarios" / "robot" / "twr-ev3-lqr.yaml"
M, L, B, G = 0.4, 0.35, 0.03, 9.81  # the pendulum's parameters (overriding the preset's)
TAU_MAX = 0.5  # N m
POLES = [-4.0, -6.0]  # 1/s
SCENARIO = f"""\
name: pivot, pole placement
plant:
  system: pivot
  params: {{preset: default, m: {M}, l: {L}, b: {B}}}
controller: {{kind: poles, Q: [10, 1], R: [2], options: {{poles: {POLES}}}}}
saturation: {{kind: hard, vmax: {TAU_MAX}}}
initial: {{pitch: 5}}
simulation: {{dt: 0.001, duration: 5}}
sweep: {{lo: 0, hi: 90, tol: 0.1, coarse_step: 10}}
"""


def _run(cwd: Path, *args: str, kinds: str | None = str(KIND_FILE)):
    return plugin_cli.run(cwd, *args, plants=str(PLANT_FILE), controllers=kinds)


def _json(cwd: Path, *args: str) -> dict:
    return plugin_cli.run_json(cwd, *args, plants=str(PLANT_FILE), controllers=str(KIND_FILE))


@pytest.fixture(scope="module")
def scenario(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("poles") / "pivot.yaml"
    p.write_text(SCENARIO)
    return p


def _placed_gain() -> np.ndarray:
    """K of m l^2 th'' = m g l th - b th' - K x with the poles asked for, by hand: the
    characteristic polynomial s^2 + (b + k2)/(m l^2) s + k1/(m l^2) - g/l = (s-p1)(s-p2)."""
    J = M * L * L
    p1, p2 = POLES
    return np.array([J * (p1 * p2 + G / L), -J * (p1 + p2) - B])


def test_simulate_runs_the_placed_gain_and_stabilises(scenario):
    out = _json(scenario.parent, "simulate", str(scenario), "-o", "small.h5")
    assert out["verdict"] == "stabilised", out["reason"]
    with h5py.File(scenario.parent / "small.h5") as h5:
        K = h5["gains/K"][()]
        th = h5["states/angle"][()]
    np.testing.assert_allclose(K[0, 0], _placed_gain(), rtol=1e-9)
    assert np.all(K == K[0])  # a fixed gain: the same at every step
    # the linear closed loop from 5 deg decays as the slower pole says
    t = 1.0
    assert abs(th[int(t / 0.001)]) < math.radians(5.0) * 3 * math.exp(POLES[0] * t)


def test_the_largest_angle_is_below_the_static_limit_and_one_degree_more_falls(scenario):
    sw = _json(scenario.parent, "sweep-angle", str(scenario), "-o", "sweep.json", "-j", "1")
    top = sw["max_angle_deg"]
    static = math.degrees(math.asin(TAU_MAX / (M * G * L)))  # gravity outweighs tau_max
    assert top is not None and 0.5 * static < top <= static
    more = _json(scenario.parent, "simulate", str(scenario), "--no-trace",
                 "--set", f"initial.pitch={top + 1}")
    assert more["verdict"] != "stabilised"


def test_the_table_of_a_fixed_gain_holds_the_placed_gain_everywhere(scenario):
    out = _json(scenario.parent, "lut", str(scenario), "-o", "table.json")
    assert out["gains"] == ["K1", "K2"]
    doc = json.loads((scenario.parent / "table.json").read_text())
    assert doc["controller"] == "poles"
    table = np.asarray(doc["table"])
    np.testing.assert_allclose(table, np.broadcast_to(_placed_gain(), table.shape), rtol=1e-9)


def _zoh(A, Bm, T):
    n, m = Bm.shape
    E = scipy.linalg.expm(np.block([[A, Bm], [np.zeros((m, n + m))]]) * T)
    return E[:n, :n], E[:n, n:]


def test_the_sampled_loop_places_the_discrete_poles_of_the_robot(tmp_path):
    """The robot's 15 ms sampled controller (EV3 sensors, duty, ticks) with the kind's gain:
    poles given as log(z) / T of dlqr's closed loop give back dlqr's gain, so the run is
    the LQR scenario's; poles 20 % faster than those are placed exactly."""
    from twrctl.models import registry
    from twrctl.sim.setup import plant_constants
    sc = yaml.safe_load(ROBOT.read_text())
    T = 0.015
    sc["implementation"].update(period=T, timing="none", wheel_rate="exact")  # it holds
    sc["simulation"]["duration"] = 3
    sc["initial"]["pitch"] = 8
    from twrctl.io.schema.scenario import load
    spec = load(ROBOT)
    c = plant_constants("twr", spec.plant.params, spec.plant.motor)
    A0, B0 = registry.get("twr").linearised(c)
    Ad, Bd = _zoh(A0, B0, T)
    Q, R = np.diag(sc["controller"]["Q"]), np.diag(sc["controller"]["R"])
    P = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
    Kd = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    z = np.linalg.eigvals(Ad - Bd @ Kd)
    s = np.log(z.astype(complex)) / T
    poles = [float(p.real) for p in s if abs(p.imag) < 1e-9] + [
        [float(p.real), float(p.imag)] for p in s if p.imag > 1e-9]
    (tmp_path / "lqr.yaml").write_text(yaml.safe_dump(sc))
    sc["controller"].update(kind="poles", options={"poles": poles})
    (tmp_path / "poles.yaml").write_text(yaml.safe_dump(sc))
    faster = [p * 1.2 if not isinstance(p, list) else [p[0] * 1.2, p[1]] for p in poles]
    sc["controller"]["options"] = {"poles": faster}
    (tmp_path / "faster.yaml").write_text(yaml.safe_dump(sc))
    runs = {}
    for name in ("lqr", "poles", "faster"):
        out = _json(tmp_path, "simulate", f"{name}.yaml", "-o", f"{name}.h5")
        assert out["controller_ticks"] in (200, 201), out  # the sampled loop: 3 s / 15 ms
        with h5py.File(tmp_path / f"{name}.h5") as h5:
            runs[name] = (out, h5["gains/K"][-1], h5["states/pitch"][()])
    np.testing.assert_allclose(runs["poles"][1], Kd, rtol=1e-6, atol=1e-9)
    assert runs["poles"][0]["verdict"] == runs["lqr"][0]["verdict"] == "stabilised"
    np.testing.assert_allclose(runs["poles"][2], runs["lqr"][2], atol=math.radians(0.05))
    Kf = runs["faster"][1]
    want = np.sort_complex(np.exp((1.2 * s.real + 1j * s.imag) * T))
    got = np.sort_complex(np.linalg.eigvals(Ad - Bd @ Kf))
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-9)
    assert not np.allclose(Kf, Kd)


def test_unknown_kind_bad_options_and_a_missing_module_are_one_line_and_exit_2(scenario):
    d = scenario.parent
    bad = d / "pid.yaml"
    bad.write_text(SCENARIO.replace("kind: poles", "kind: pid"))
    r = _run(d, "simulate", str(bad), "--no-trace")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "controller.kind" in r.stderr and "'pid'" in r.stderr and "'poles'" in r.stderr
    r = _run(d, "simulate", str(scenario), "--no-trace", kinds=None)  # not registered
    assert r.returncode == 2 and "controller.kind" in r.stderr and "got 'poles'" in r.stderr
    r = _run(d, "simulate", str(scenario), "--no-trace", kinds="no_such_controllers.module")
    assert r.returncode == 2 and "TWRCTL_CONTROLLERS" in r.stderr and "Traceback" not in r.stderr
    for options, words in (("{}", "poles: expected a list"), ("{poles: [-1, 2]}", "negative"),
                           ("{poles: [-1, -2], gain: 3}", "unknown option(s) gain"),
                           ("{poles: [-1, -2, -3]}", "2 states, 3 poles")):
        r = _run(d, "simulate", str(scenario), "--no-trace",
                 "--set", f"controller.options={options}")
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert "controller" in r.stderr and words in r.stderr, r.stderr
    r = _run(d, "simulate", str(scenario), "--no-trace", "--set", "controller.kind=lqr")
    assert r.returncode == 2 and "controller.options" in r.stderr  # lqr takes none
