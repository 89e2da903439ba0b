"""The tables room: one rule for the path a scenario names, one table build per command."""
from __future__ import annotations

import json
import pickle
from pathlib import Path

import pytest
import scipy.io
from typer.testing import CliRunner

from twrctl.analysis.sweep import max_angle
from twrctl.cli.main import app
from twrctl.deploy.source import load_source
from twrctl.io.hdf5.kind import h5_kind
from twrctl.io.schema.scenario import load
from twrctl.sim.engine import simulate
from twrctl.sim.setup import build_table, problem_from_scenario
from twrctl.tables import build, formats

ROBOT_A = Path("scenarios/robot/twr-ev3-freezing-A.yaml").resolve()
# a small grid keeps the builds short; the rule and the counts do not depend on its size
GRID = ["implementation.grid.x3={lo: -10, hi: 10, step: 5}",
        "implementation.grid.x4={lo: -100, hi: 100, step: 50}"]
SMALL = (5, 5)  # cells of GRID


def _scenario_naming(tmp_path: Path, table: str) -> Path:
    """The robot scenario, copied to tmp_path/scen/ with ``implementation.table: table``
    and the small grid."""
    text = ROBOT_A.read_text()
    assert "  table: build" in text
    text = text.replace("  table: build", f"  table: {table}")
    text = text.replace("x3: {lo: -20, hi: 20, step: 1}", "x3: {lo: -10, hi: 10, step: 5}")
    text = text.replace("x4: {lo: -130, hi: 130, step: 5}", "x4: {lo: -100, hi: 100, step: 50}")
    path = tmp_path / "scen" / "robot.yaml"
    path.parent.mkdir()
    path.write_text(text)
    return path


def test_the_simulator_and_deploy_read_the_same_file_for_a_relative_table_path(
        tmp_path, monkeypatch):
    """``implementation.table: tables/k.json`` is beside the scenario file for both, not in
    the working directory (which holds a decoy with that name)."""
    scen = _scenario_naming(tmp_path, "tables/k.json")
    table = build_table(load(ROBOT_A, GRID), (-10, 10, 5), (-100, 100, 50))
    beside = formats.write(scen.parent / "tables" / "k.json", table)
    decoy = tmp_path / "cwd" / "tables" / "k.json"
    decoy.parent.mkdir(parents=True)
    decoy.write_text("not a table")
    monkeypatch.chdir(decoy.parent.parent)

    # the true wheel rate: with the driver's speed the robot falls (studies/wheel-rate.yaml)
    problem = problem_from_scenario(load(scen, ["implementation.wheel_rate=exact"]),
                                    source=str(scen))
    handle = problem.implementation[1]
    assert handle.get().sha256() == table.sha256()  # the simulator's table
    assert simulate(problem, record=False).verdict.stabilised  # (pitch 15 deg)
    src = load_source(scen)  # deploy's
    assert src.doc["sha256"] == table.sha256()
    assert beside.exists() and Path(src.label) == scen

    beside.unlink()  # without the file beside the scenario, both refuse (not the decoy)
    with pytest.raises(Exception, match=r"scen/tables/k.json: table file not found"):
        simulate(problem_from_scenario(load(scen), source=str(scen)), record=False)
    with pytest.raises(Exception, match=r"scen/tables/k.json: table file not found"):
        load_source(scen)


@pytest.fixture
def builds(monkeypatch):
    """Counts the table builds on the small grid: exact values solved on that grid."""
    calls = []
    exact = build.exact_values

    def counting(problem, x3, x4, what="gains"):
        if (len(x3), len(x4)) == SMALL:
            calls.append(what)
        return exact(problem, x3, x4, what)

    monkeypatch.setattr(build, "exact_values", counting)
    return calls


def test_lut_builds_the_table_once(builds, tmp_path):
    out = tmp_path / "k.json"
    r = CliRunner().invoke(app, ["lut", str(ROBOT_A), "-o", str(out), "--json",
                                 *[a for s in GRID for a in ("--set", s)]])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["shape"] == [5, 5, 4]
    assert builds == ["gains"]  # before the tables room: 3 (setup twice, lut once)


def test_deploy_builds_the_table_once(builds):
    src = load_source(ROBOT_A, GRID)
    assert len(src.doc["table"]) == 5
    assert builds == ["gains"]


def test_a_sweep_builds_its_table_once(builds):
    """Every run of a sweep shares the problem's table (in-process; a pool's workers get
    it built)."""
    sets = GRID + ["simulation.duration=1.5", "criterion.window=0.5"]
    problem = problem_from_scenario(load(ROBOT_A, sets), source=str(ROBOT_A))
    assert builds == []  # nothing built until something needs the table
    res = max_angle(problem, lo=0, hi=30, tol=5, coarse_step=10, jobs=1)
    assert res.max_angle_deg is not None
    assert builds == ["gains"]
    fresh = problem_from_scenario(load(ROBOT_A, sets), source=str(ROBOT_A))
    sent = pickle.loads(pickle.dumps(fresh))  # what a pool's worker receives
    assert sent.implementation[1].resolved and builds == ["gains", "gains"]
    assert sent.implementation[1].get().sha256() == problem.implementation[1].get().sha256()


def test_an_h5_table_opens_in_xarray_with_its_grid_and_units(tmp_path):
    import xarray as xr

    table = build_table(load(ROBOT_A, GRID), (-10, 10, 5), (-100, 100, 50))
    path = formats.write(tmp_path / "k.h5", table, dtype="float32")
    back = formats.read(path)
    assert back.meta["_read_as"] == "h5" and back.K5 == table.K5
    assert (back.gains == table.gains.astype("<f4")).all()  # as stored; sha256 verified
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        assert ds["K3"].dims == ("x3_deg", "x4_deg_s") and ds["K3"].attrs["units"] == "V/rad"
        assert float(ds["K3"].sel(x3_deg=5, x4_deg_s=-50)) == back.gains[3, 1, 2]
    assert h5_kind(path) == "table"
    r = CliRunner().invoke(app, ["export", str(path), "-o", str(tmp_path / "k.mat"), "--json"])
    assert r.exit_code == 0, r.output
    mat = scipy.io.loadmat(tmp_path / "k.mat")
    assert (mat["gains"] == back.gains).all() and mat["sha256"][0] == back.sha256()
    (tmp_path / "cut.h5").write_bytes(path.read_bytes()[:400])
    with pytest.raises(formats.LutError, match="cut.h5: not a readable twrctl table"):
        formats.read(tmp_path / "cut.h5")
