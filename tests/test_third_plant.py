"""A third plant, defined in one file under tests/ (plants/pivot_pendulum.py), runs through
the real CLI's simulate, sweep-angle, controllability-map and lut: the plant registry is
the only place twrctl learns of a plant (no edit anywhere else).

The CLI finds the plant through ``TWRCTL_PLANTS`` (docs/guide/extending.md, "Adding a plant"). The
numbers are checked against physics and scipy, not against twrctl's own output.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.linalg

import plugin_cli

PLANT_FILE = Path(__file__).parent / "plants" / "pivot_pendulum.py"
M, L, B, G = 0.4, 0.35, 0.03, 9.81  # the scenario's parameters (overriding the preset's)
TAU_MAX = 0.5  # N m
Q, R = [10.0, 1.0], 2.0
SCENARIO = f"""\
name: pivot
plant:
  system: pivot
  params: {{preset: default, m: {M}, l: {L}, b: {B}}}
controller: {{kind: freezing, Q: {Q}, R: [{R}]}}
saturation: {{kind: hard, vmax: {TAU_MAX}}}
initial: {{pitch: 5}}
simulation: {{dt: 0.001, duration: 5}}
sweep: {{lo: 0, hi: 90, tol: 0.1, coarse_step: 10}}
"""


def _run(cwd: Path, *args: str, plants: str | None = str(PLANT_FILE)):
    return plugin_cli.run(cwd, *args, plants=plants)


def _json(cwd: Path, *args: str) -> dict:
    return plugin_cli.run_json(cwd, *args, plants=str(PLANT_FILE))


@pytest.fixture(scope="module")
def scenario(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("pivot") / "pivot.yaml"
    p.write_text(SCENARIO)
    return p


def _sdc(th: float):
    """A(x), B of m l^2 th'' = m g l sin th - b th' + tau, written here from the physics."""
    sinc = math.sin(th) / th if th else 1.0
    return (np.array([[0.0, 1.0], [G * sinc / L, -B / (M * L * L)]]),
            np.array([[0.0], [1.0 / (M * L * L)]]))


def test_simulate_stabilises_a_small_angle_and_writes_a_labelled_trace(scenario):
    out = _json(scenario.parent, "simulate", str(scenario), "-o", "small.h5")
    assert out["verdict"] == "stabilised", out["reason"]
    assert out["peak_pitch_deg"] == pytest.approx(5.0)
    assert out["final_window_peak_pitch_deg"] < 0.5
    assert 0 < out["peak_u_N_m"] <= TAU_MAX  # the input's unit is the plant's (N m)
    with h5py.File(scenario.parent / "small.h5") as h5:
        assert h5.attrs["system"] == "pivot"
        assert sorted(h5["states"]) == ["angle", "rate", "time"]
        assert h5["states/angle"].attrs["units"] == "rad"
        assert h5["states/angle"][0] == pytest.approx(math.radians(5.0))
        assert [s.decode() for s in h5["inputs/input"][()]] == ["torque"]
        assert h5["gains/K"].shape[1:] == (1, 2)


def test_the_largest_angle_is_below_the_static_limit_and_one_degree_more_falls(scenario):
    sw = _json(scenario.parent, "sweep-angle", str(scenario), "-o", "sweep.json", "-j", "1")
    top = sw["max_angle_deg"]
    # beyond asin(tau_max / (m g l)) gravity outweighs the largest torque: it must fall
    static = math.degrees(math.asin(TAU_MAX / (M * G * L)))
    assert top is not None and 0 < top <= static < 180
    assert top > 0.8 * static  # a freezing controller holds most of what physics allows
    more = _json(scenario.parent, "simulate", str(scenario), "--no-trace",
                 "--set", f"initial.pitch={top + 1}")
    assert more["verdict"] != "stabilised"
    at = _json(scenario.parent, "simulate", str(scenario), "--no-trace",
               "--set", f"initial.pitch={top}")
    assert at["verdict"] == "stabilised"


def test_the_controllability_map_has_full_rank_everywhere(scenario):
    # B = [0, 1/(m l^2)]', AB = [1/(m l^2), -b/(m l^2)^2]': full rank at every state
    out = _json(scenario.parent, "controllability-map", str(scenario), "-o", "ctrb.h5",
                "--x3", "-90:90:37n", "--x4", "-500:500:21n", "--no-figure")
    assert out["full_rank"] == 2 and out["shape"] == [37, 21]
    assert out["classes"]["full"] == 37 * 21
    with h5py.File(scenario.parent / "ctrb.h5") as h5:
        assert h5.attrs["system"] == "pivot" and h5.attrs["n_states"] == 2
    # observing the rate alone loses the angle where A21 = g sinc(th)/l vanishes: nowhere
    # inside +-90 deg, so the map is full there too; observing nothing is refused
    obs = _json(scenario.parent, "controllability-map", str(scenario), "-o", "obsv.h5",
                "--observability", "--outputs", "2", "--x3", "-90:90:19n",
                "--x4", "-100:100:5n", "--no-figure")
    assert obs["classes"]["full"] == 19 * 5
    r = _run(scenario.parent, "controllability-map", str(scenario), "--states", "5",
             "--no-figure", "-o", "x.h5")  # the plant offers 2 states only
    assert r.returncode == 2 and "the pivot maps have 2 states, got 5" in r.stderr


def test_the_table_holds_the_care_gains_of_the_sdc_form(scenario):
    out = _json(scenario.parent, "lut", str(scenario), "-o", "table.json")
    assert out["gains"] == ["K1", "K2"] and out["K5_V_per_rad_s"] is None
    assert out["gain_units"] == {"K1": "N m/rad", "K2": "N m/(rad/s)"}
    doc = json.loads((scenario.parent / "table.json").read_text())
    g3, g4 = doc["grid"]["x3_deg"], doc["grid"]["x4_deg_s"]
    assert (g3["lo"], g3["hi"], g4["lo"], g4["hi"]) == (-30, 30, -100, 100)  # plant default
    table = np.asarray(doc["table"])
    for x3, x4 in ((0.0, 0.0), (24.0, -70.0), (-30.0, 100.0)):
        i, j = round((x3 - g3["lo"]) / g3["step"]), round((x4 - g4["lo"]) / g4["step"])
        A, Bm = _sdc(math.radians(x3))
        P = scipy.linalg.solve_continuous_are(A, Bm, np.diag(Q), np.array([[R]]))
        K = (Bm.T @ P / R).ravel()
        np.testing.assert_allclose(table[i, j], K, rtol=1e-8, atol=1e-10)


def test_an_unknown_plant_or_plant_module_is_one_line_and_exit_2(scenario):
    bad = scenario.parent / "hover.yaml"
    bad.write_text(SCENARIO.replace("system: pivot", "system: hovercraft"))
    r = _run(scenario.parent, "simulate", str(bad), "--no-trace")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "plant.system" in r.stderr and "unknown plant 'hovercraft'" in r.stderr
    assert "pivot" in r.stderr  # the registered plants are named
    r = _run(scenario.parent, "simulate", str(scenario), "--no-trace", plants=None)
    assert r.returncode == 2 and "unknown plant 'pivot'" in r.stderr
    r = _run(scenario.parent, "simulate", str(scenario), "--no-trace",
             plants="no_such_plants.module")
    assert r.returncode == 2 and "TWRCTL_PLANTS" in r.stderr and "Traceback" not in r.stderr
