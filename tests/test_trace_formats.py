"""Traces as xarray, MATLAB (h5read / jsondecode) and scipy.io users read them; old
traces still read; `twrctl export` writes .mat files."""
from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
import xarray as xr
import yaml
from typer.testing import CliRunner

from twrctl.report.traces import traces_figure
from twrctl.cli.main import app
from twrctl.io.schema.scenario import load, resolved_dict
from twrctl.io.hdf5.trace import read_trace, write_trace
from twrctl.sim.engine import simulate
from twrctl.sim.setup import problem_from_scenario

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "scenarios" / "thesis"
runner = CliRunner()


def _trace(tmp_path: Path, name: str, *sets: str) -> Path:
    sc = load(THESIS / name, ["simulation.duration=2", "simulation.record_every=20", *sets])
    res = simulate(problem_from_scenario(sc, source=name))
    return write_trace(tmp_path / f"{Path(name).stem}.h5", res, resolved_dict(sc))


@pytest.fixture(scope="module")
def traces(tmp_path_factory):
    d = tmp_path_factory.mktemp("tr")
    return {"lqg": _trace(d, "twr-ev3-lqg.yaml", "initial.pitch=10"),  # measured, estimated
            "soft": _trace(d, "twr-ev3-freezing-A-soft-8v3.yaml", "initial.pitch=5"),
            "cart": _trace(d, "cartpole-lqr.yaml", "initial.pitch=10")}


def _groups(path):
    with h5py.File(path, "r") as h5:
        return [k for k in h5 if isinstance(h5[k], h5py.Group)]


@pytest.mark.parametrize("which", ["lqg", "soft", "cart"])
def test_xarray_opens_every_group_with_time_as_its_coordinate(traces, which):
    path = traces[which]
    groups = _groups(path)
    assert {"states", "inputs", "gains"} <= set(groups)
    if which == "lqg":
        assert {"measured", "estimated"} <= set(groups)
    with h5py.File(path, "r") as h5:
        t = h5["time"][()]
    for g in groups:
        ds = xr.open_dataset(path, engine="h5netcdf", group=g)
        try:
            assert not [d for d in ds.dims if str(d).startswith("phony_dim")], (g, ds.dims)
            assert "time" in ds.coords and np.array_equal(ds["time"].values, t)
            for name, var in ds.data_vars.items():
                assert var.dims[0] == "time", (g, name)
                assert var.attrs["units"] and var.attrs["long_name"], (g, name)
        finally:
            ds.close()
    inp = xr.open_dataset(path, engine="h5netcdf", group="inputs")
    gains = xr.open_dataset(path, engine="h5netcdf", group="gains")
    try:
        labels = ["left_motor", "right_motor"] if which != "cart" else ["cart_force"]
        assert list(inp["input"].values) == labels and inp["applied"].dims == ("time", "input")
        rows = "input"
        if which == "soft":  # the motors get phi(x6); the controller commands one w
            rows = "command"
            assert inp["commanded"].dims == ("time", "command")
            assert list(inp["command"].values) == ["w"]
            assert inp["commanded"].attrs["units"] == "V/s" != inp["applied"].attrs["units"]
        assert gains["K"].dims == ("time", rows, "state")
        with h5py.File(path, "r") as h5:  # what xarray reads is what is stored
            for grp, ds in (("inputs", inp), ("gains", gains)):
                for name, var in ds.data_vars.items():
                    np.testing.assert_array_equal(var.values, h5[f"{grp}/{name}"][()])
        n = 6 if which == "soft" else (4 if which == "cart" else 5)
        assert len(gains["state"]) == n
        assert list(gains["state"].values)[2] == "pitch"
        assert len(gains["K"].attrs["units_by_state"]) == n
        # select by label, as xarray users do
        k3 = gains["K"].sel(state="pitch").isel({rows: 0})
        assert k3.dims == ("time",) and np.isfinite(k3.values).all()
    finally:
        inp.close()
        gains.close()


def test_plain_h5py_reads_it_as_matlab_would(traces):
    """h5read('/states/pitch'), the dimension scale it is attached to, units on every
    dataset, and the scenario through jsondecode (no YAML parser in MATLAB)."""
    path = traces["lqg"]
    with h5py.File(path, "r") as h5:
        pitch = h5["states/pitch"]
        assert pitch.dims[0][0] == h5["time"]  # the attached scale is the one /time
        assert h5["states/time"] == h5["time"]  # a hard link, no copy
        assert h5["gains/K"].dims[1][0] == h5["gains/input"]
        missing = []
        h5.visititems(lambda n, o: missing.append(n) if isinstance(o, h5py.Dataset)
                      and not o.attrs.get("units") else None)
        assert missing == []
        scenario = json.loads(h5.attrs["scenario_json"])
        assert scenario == yaml.safe_load(h5.attrs["scenario"])
        assert scenario["initial"]["pitch"] == 10 and scenario["controller"]["kind"] == "lqg"
        assert h5.attrs["time_units"] == "s"
        assert json.loads(h5.attrs["metrics"])["peak_u_V"] > 0


def _old_style_copy(src: Path, dst: Path) -> Path:
    """The layout twrctl wrote before dimension scales: plain datasets, YAML only."""
    with h5py.File(src, "r") as a, h5py.File(dst, "w") as b:
        for k, v in a.attrs.items():
            if k not in ("scenario_json", "time_units"):
                b.attrs[k] = v
        b.create_dataset("time", data=a["time"][()]).attrs["units"] = "s"
        for g in _groups(src):
            for name, ds in a[g].items():
                if name in ("time", "input", "state", "iteration"):
                    continue
                b.create_dataset(f"{g}/{name}", data=ds[()]).attrs.update(
                    {"units": ds.attrs["units"], "description": ds.attrs["description"]})
    return dst


def test_old_traces_still_read_plot_and_export(traces, tmp_path):
    old = _old_style_copy(traces["lqg"], tmp_path / "old.h5")
    new, back = read_trace(traces["lqg"]), read_trace(old)
    for key in ("time", "x", "u", "u_cmd", "K", "measured", "estimated"):
        np.testing.assert_array_equal(new[key], back[key])
    assert back["scenario"] == new["scenario"]
    fig = traces_figure([old, traces["lqg"]])
    assert len(fig.get_axes()[1].get_lines()) == 2
    r = runner.invoke(app, ["controllability-map", str(THESIS / "twr-ev3-lqg.yaml"),
                            "--overlay", str(old), "--x3", "-90:90:10", "--x4=-1e5:1e5:5n",
                            "-o", str(tmp_path / "m.h5"), "--no-figure", "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["trajectory"]["samples"] == len(back["time"])
    r = runner.invoke(app, ["export", str(old), "-o", str(tmp_path / "old.mat")])
    assert r.exit_code == 0, r.output
    m = scipy.io.loadmat(tmp_path / "old.mat", simplify_cells=True)
    assert json.loads(m["scenario_json"])["controller"]["kind"] == "lqg"


def test_export_trace_to_mat(traces, tmp_path):
    out = tmp_path / "run.mat"
    r = runner.invoke(app, ["export", str(traces["cart"]), "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["output"] == str(out) and "states" in doc["variables"]
    m = scipy.io.loadmat(out, simplify_cells=True)
    tr = read_trace(traces["cart"])
    np.testing.assert_array_equal(m["time"], tr["time"])
    np.testing.assert_array_equal(m["states"]["pitch"], tr["x"][:, 2])
    assert m["units"]["states"]["cart_position"] == "m"
    assert m["units"]["inputs"]["applied"] == "N"
    assert list(np.atleast_1d(m["inputs"]["input"])) == ["cart_force"]
    raw = scipy.io.loadmat(out)  # unsqueezed, as MATLAB sees it
    assert raw["gains"]["K"][0, 0].shape == tr["K"].shape == (len(tr["time"]), 1, 4)
    recorded = np.abs(tr["x"][:, 0]).max()  # every 20th step: the full-rate peak is higher
    assert recorded <= m["metrics"]["peak_position_m"] == pytest.approx(recorded, rel=1e-3)
    assert json.loads(m["scenario_json"])["plant"]["system"] == "cartpole"
    # a user mistake: one line, exit 2, nothing written
    r = runner.invoke(app, ["export", str(traces["cart"]), "-o", str(tmp_path / "x.csv")])
    assert r.exit_code == 2 and "expected a .mat file" in r.output
    assert not (tmp_path / "x.csv").exists()


def test_export_a_map_to_mat(tmp_path):
    m = tmp_path / "m.h5"
    r = runner.invoke(app, ["controllability-map", str(THESIS / "twr-ev3-freezing-A.yaml"),
                            "--x3", "-90:90:30", "--x4=-1e5:1e5:5n", "-o", str(m),
                            "--no-figure"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["export", str(m), "--json"])
    assert r.exit_code == 0, r.output
    out = Path(json.loads(r.stdout)["output"])
    assert out == m.with_suffix(".mat")
    mat = scipy.io.loadmat(out, simplify_cells=True)
    with h5py.File(m, "r") as h5:
        np.testing.assert_array_equal(mat["rank"], h5["rank"][()])
        np.testing.assert_array_equal(mat["grid"]["x3"], h5["grid/x3"][()])
    assert mat["grid"]["units"]["x4"] == "deg/s" and mat["attrs"]["kind"] == "ctrb"


def test_h5_kind_tells_a_trace_from_other_hdf5_and_from_text(traces, tmp_path):
    from twrctl.io.hdf5.kind import H5KindError, expect_kind, h5_kind

    assert h5_kind(traces["lqg"]) == "trace"
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["time"] = np.arange(3.0)  # HDF5, but no plant: not a twrctl file
    assert h5_kind(other) is None
    with pytest.raises(H5KindError, match="neither a trace .* nor a map"):
        expect_kind(other, ("trace", "map"))
    text = tmp_path / "text.h5"
    text.write_text("name: not hdf5\n")
    with pytest.raises(H5KindError, match="not an HDF5 file"):
        h5_kind(text)
