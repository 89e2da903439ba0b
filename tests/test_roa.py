"""Region of attraction: grid parsing, verdicts that match single runs, boundary, files."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from twrctl.analysis import roa
from twrctl.analysis.cache import CellCache
from twrctl.analysis.executors import LocalExecutor
from twrctl.analysis.study import linspace_spec
from twrctl.cli.main import app
from twrctl.io.schema.scenario import load
from twrctl.sim.engine import simulate
from twrctl.sim.setup import problem_from_scenario

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios" / "thesis" / "twr-ev3-freezing-A.yaml"
SHORT = ["simulation.duration=3", "saturation.kind=hard"]
runner = CliRunner()


def test_linspace_spec():
    assert linspace_spec("-30:30:5n") == [-30, -15, 0, 15, 30]
    assert linspace_spec("-30:30:15") == [-30, -15, 0, 15, 30]  # a step
    assert linspace_spec("2:2:1") == linspace_spec("2:2:1n") == [2.0]
    for bad, words in (("0:10:0n", "whole number >= 1"), ("0:10", "LO:HI:STEP"),
                       ("a:b:3", "numbers"), ("0:10:2.5n", "whole"), ("0:1:1n", "lo == hi"),
                       ("0:10:3", "for 3 values write 0:10:3n")):
        with pytest.raises(ValueError, match=words):
            linspace_spec(bad)


def test_pitch_band_and_contours():
    p = np.array([-20.0, -10, 0, 10, 20])
    stab = np.array([[0, 1, 1, 1, 0],    # -10 .. 10
                     [1, 1, 1, 0, 1],    # -20 .. 0 (the island at 20 is not connected)
                     [0, 0, 0, 1, 1]],   # zero fails: none
                    dtype=bool)
    lo, hi = roa.pitch_band(p, stab)
    assert list(lo[:2]) == [-10, -20] and list(hi[:2]) == [10, 0]
    assert np.isnan(lo[2]) and np.isnan(hi[2])
    lines = roa.contour_lines(p, np.array([-1.0, 0, 1]), stab)
    assert lines and all(ln.shape[1] == 2 for ln in lines)
    assert roa.contour_lines(p, np.array([-1.0, 0, 1]), np.ones_like(stab)) == []


def test_map_matches_single_simulations(tmp_path):
    sc = load(SCEN, SHORT)
    pitches, rates = [0.0, 15.0, 30.0], [-100.0, 0.0, 100.0]
    with CellCache(tmp_path / "c") as cache:
        m = roa.roa_map(sc, pitches, rates, LocalExecutor(2), cache)
        assert m.computed == 9 and m.cached == 0
        again = roa.roa_map(sc, pitches, rates, LocalExecutor(1), cache)
    assert again.computed == 0 and np.array_equal(again.verdict, m.verdict)
    problem = problem_from_scenario(sc)
    for i, r in enumerate(rates):
        for j, p in enumerate(pitches):
            v = simulate(replace(problem, pitch_deg=p, rate_deg_s=r), record=False,
                         stop_early=True).verdict.outcome
            assert roa.NAMES[int(m.verdict[i, j])] == v, (p, r)
    assert m.verdict[1, 0] == roa.CODES["stabilised"]  # upright, at rest
    assert m.verdict[1, 2] != roa.CODES["stabilised"]  # 30 deg is beyond 20.9 (hard 8.3 V)


def test_cli_roa_compare_writes_map_and_picture(tmp_path):
    out = tmp_path / "map.h5"
    other = tmp_path / "lqr.yaml"
    other.write_text(SCEN.read_text().replace("kind: freezing", "kind: lqr")
                     .replace("name: TWR EV3, freezing control", "name: TWR EV3, LQR"))
    args = ["roa", str(SCEN), "--pitch", "-30:30:15", "--rate", "-200:200:5n",
            "--compare", str(other), "-o", str(out), "--cache", str(tmp_path / "c")]
    for s in SHORT:
        args += ["--set", s]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "stabilised" in res.output
    from twrctl.io.hdf5.kind import h5_kind

    assert h5_kind(out) == "roa"
    with h5py.File(out) as f:
        assert f["pitch_deg"].attrs["units"] == "deg"
        assert f["rate_deg_s"].attrs["units"] == "deg/s"
        assert list(f["pitch_deg"][:]) == [-30, -15, 0, 15, 30]
        assert f.attrs["command"].startswith(f"twrctl roa {SCEN} --compare {other}")
        codes = json.loads(f.attrs["codes"])
        assert codes["0"] == "stabilised"
        names = [f[f"maps/{k}"].attrs["name"] for k in ("0", "1")]
        assert json.loads(f["maps/0"].attrs["scenario_json"])["controller"]["kind"] == "freezing"
        assert "LQR" in names[1] and "freezing" in names[0]
        for k in ("0", "1"):
            v = f[f"maps/{k}/verdict"][:]
            assert v.shape == (5, 5) and set(np.unique(v)) <= {0, 1, 2, 3}
            assert v[2, 2] == 0
            hi = f[f"maps/{k}/boundary/pitch_max_deg"][:]
            assert hi[2] == 15  # at rate 0: 15 deg is inside, 30 outside (hard 8.3 V)
            assert f[f"maps/{k}/boundary/pitch_max_deg"].attrs["units"] == "deg"
    assert out.with_suffix(".png").read_bytes()[:4] == b"\x89PNG"
    import xarray as xr  # the grid is the maps' coordinates, as xarray users expect

    with xr.open_dataset(out, engine="h5netcdf", group="maps/0") as ds:
        assert ds["verdict"].dims == ("rate_deg_s", "pitch_deg")
        assert int(ds["verdict"].sel(pitch_deg=0, rate_deg_s=0)) == 0
    with xr.open_dataset(out, engine="h5netcdf", group="maps/0/boundary") as ds:
        assert ds["pitch_max_deg"].dims == ("rate_deg_s",)


@pytest.mark.parametrize("args, words", [
    (["--pitch", "0:10:0", "--rate", "0:0:1"], "--pitch"),
    (["--pitch", "-100:0:3n", "--rate", "0:0:1"], "within [-90, 90]"),
    (["--pitch", "0:10:300n", "--rate", "0:10:300n"], "--force"),
    (["--pitch", "0:10:5", "--rate", "0:10:5", "--executor", "spark"], "is not one of"),
    (["--pitch", "0:10:5", "--rate", "0:10:5", "--executor", "spark", "--json"],
     "is not one of"),
    (["--pitch", "0:10:5", "--rate", "0:10:5", "--figure", "m.gif"], "use .png, .pdf, .svg"),
    (["--pitch", "0:10:5", "--rate", "0:10:5", "--scheduler", "tcp://127.0.0.1:1"],
     "need --executor dask"),
])
def test_cli_roa_bad_grid(tmp_path, args, words):
    res = runner.invoke(app, ["roa", str(SCEN), "-o", str(tmp_path / "m.h5")] + args)
    assert res.exit_code == 2
    assert words in res.output
    assert not (tmp_path / "m.h5").exists()


def test_every_verdict_has_a_code_a_name_and_a_colour():
    from twrctl.sim.result import Verdict
    assert sorted(roa.CODES.values()) == list(range(len(Verdict)))
    for v in Verdict:
        assert roa.NAMES[roa.CODES[v]] == v.value and roa.CODES[v.value] == roa.CODES[v]
        assert roa.CODES[v] in roa.COLOURS and roa.record_problem({"code": roa.CODES[v]}) is None


def test_ekf_map_with_an_estimator_failure_cell(tmp_path):
    """A filter weight Rk of 1e-9 makes the EKF's explicit Euler step unstable: the
    estimate leaves every bound in a few steps while the hard-saturated robot does not,
    so the run ends in the Kalman filter's CARE (estimator failure), a cell the map
    must code (the old table had no code for it: a KeyError)."""
    sc = load(ROOT / "scenarios" / "thesis" / "twr-ev3-freezing-ekf-A-hard-8v3.yaml",
              ["simulation.duration=2", "estimator.linearise_at=estimate",
               "estimator.Rk=[1e-9, 1e-9, 1e-9, 1e-9]"])
    with CellCache(tmp_path / "c") as cache:
        m = roa.roa_map(sc, [10.0], [0.0], LocalExecutor(1), cache)
    assert roa.NAMES[int(m.verdict[0, 0])] == "estimator failure"
    assert m.failed == 0 and 0 < m.time_s[0, 0] < 0.01
