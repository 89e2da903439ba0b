"""Studies: checks before any work, expansion, per-cell results, cache, outputs."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from twrctl.analysis import study as st
from twrctl.analysis.cache import CellCache, cell_key
from twrctl.analysis.executors import LocalExecutor
from twrctl.cli.main import app
from twrctl.io.schema.scenario import ScenarioError

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "studies" / "bases" / "twr-ev3.yaml"
runner = CliRunner()


def write_study(tmp_path: Path, **over) -> Path:
    """A small, fast study: LQR (hard, 3 s runs) over the supply voltage."""
    doc = {
        "name": "test study",
        "base": str(BASE),
        "set": {"controller.kind": "lqr", "simulation.duration": 3},
        "compute": {"kind": "max_angle", "coarse_step": 10},
        "axes": [{"path": "saturation.vmax", "values": [8.3, 12], "unit": "V"}],
    }
    doc.update(over)
    p = tmp_path / "study.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def run(study, tmp_path, jobs=1):
    with CellCache(tmp_path / "cache") as cache:
        return st.run_study(study, LocalExecutor(jobs), cache)


# ------------------------------------------------------------------ bad files

@pytest.mark.parametrize("axes, field, words", [
    ([{"path": "controler.kind", "values": ["lqr"]}], "axes[0].path", "has no field 'controler'"),
    ([{"path": "plant.params.mass", "values": [0.7]}], "axes[0].path", "has no field 'mass'"),
    ([{"path": "saturation.vmax.x", "values": [1]}], "axes[0].path", "is a value"),
    ([{"path": "saturation.vmax", "values": []}], "axes[0].values", "has no values"),
    ([{"path": "saturation.vmax", "range": "8:12:0n"}], "axes[0].range", "whole number"),
    ([{"path": "saturation.vmax", "range": "8:12:5"}], "axes[0].range", "8:12:5n"),
    ([{"path": "saturation.vmax", "range": {"start": 12, "stop": 8, "step": 1}}],
     "axes[0].range", "no values"),
    ([{"path": "saturation.vmax", "range": "8:12"}], "axes[0].range", "LO:HI:STEP"),
    ([{"name": "c", "cases": [{"label": "x", "set": {"controller.knd": "lqr"}}]}],
     "axes[0].cases[0].set.controller.knd", "has no field 'knd'"),
    ([{"path": "saturation.vmax", "values": [8, 8.0]}], "axes[0]", "appears twice"),
    ([], "axes", "at least one axis"),
])
def test_bad_axes_are_refused_before_any_work(tmp_path, axes, field, words):
    p = write_study(tmp_path, axes=axes)
    with pytest.raises(ScenarioError) as ei:
        st.load_study(p)
    assert ei.value.source == str(p)
    assert ei.value.field == field
    assert words in str(ei.value)


def test_unknown_study_field_and_bad_reference(tmp_path):
    with pytest.raises(ScenarioError, match="unknown field") as ei:
        st.load_study(write_study(tmp_path, axis=[]))
    assert ei.value.field == "axis"
    ref = {"cells": [{"at": {"saturation.vmax": 9}, "value": 20}]}
    with pytest.raises(ScenarioError, match="no value labelled '9'"):
        st.load_study(write_study(tmp_path, reference=ref))
    ref = {"cells": [{"at": {"supply": 8.3}, "value": 20}]}
    with pytest.raises(ScenarioError, match="no axis named 'supply'"):
        st.load_study(write_study(tmp_path, reference=ref))


@pytest.mark.parametrize("compute, field, words", [
    ({"kind": "simulate", "value": "peak_pich"}, "compute.value", "unknown metric"),
    ({"kind": "max_angle", "lo": 10, "hi": 5}, "compute", "must be below hi"),
    ({"kind": "max_angle", "tol": 0}, "compute.tol", "must be > 0"),
    ({"kind": "maximum"}, "compute.kind", "max_angle"),
])
def test_bad_compute(tmp_path, compute, field, words):
    with pytest.raises(ScenarioError) as ei:
        st.load_study(write_study(tmp_path, compute=compute))
    assert ei.value.field == field and words in str(ei.value)


def test_cell_limit_needs_force(tmp_path):
    axes = [{"path": "saturation.vmax", "range": "1:12:101n"},
            {"path": "initial.pitch", "range": "0:10:101n"}]
    p = write_study(tmp_path, axes=axes)
    with pytest.raises(ScenarioError, match=r"101 x 101 = 10201 cells .* --force"):
        st.load_study(p)
    res = runner.invoke(app, ["study", str(p), "--cache", str(tmp_path / "c")])
    assert res.exit_code == 2 and "--force" in res.output
    assert not (tmp_path / "c").exists()  # nothing started
    assert len(st.load_study(p, force=True).cells) == 101 * 101


def test_cli_bad_file_one_message_no_output(tmp_path):
    p = write_study(tmp_path, axes=[{"path": "plant.motr", "values": ["ev3-large"]}],
                    output=str(tmp_path / "out"))
    res = runner.invoke(app, ["study", str(p)])
    assert res.exit_code == 2
    assert "plant.motr" not in res.output or "axes[0].path" in res.output
    assert "Traceback" not in res.output
    assert not list(tmp_path.glob("out*"))


# ------------------------------------------------------------------ expansion

def test_expansion_cases_times_values_and_errors(tmp_path):
    axes = [{"name": "ctrl", "cases": [
                {"label": "LQR", "set": {"controller.kind": "lqr"}},
                {"label": "bogus", "set": {"controller.kind": "no-such-kind"}}]},
            {"path": "plant.params.M", "range": {"start": 0.6, "stop": 0.7, "step": 0.05}}]
    s = st.load_study(write_study(tmp_path, axes=axes))
    assert s.shape == (2, 3)
    assert [c.labels for c in s.cells][:3] == [("LQR", "0.6"), ("LQR", "0.65"), ("LQR", "0.7")]
    good = [c for c in s.cells if c.error is None]
    assert len(good) == 3
    assert [c.resolved["plant"]["params"]["M"] for c in good] == [0.6, 0.65, 0.7]
    assert len({c.key for c in good}) == 3
    bad = [c for c in s.cells if c.error]
    assert all("controller.kind" in c.error for c in bad)


def test_cache_key_ignores_names_and_unused_fields(tmp_path):
    s1 = st.load_study(write_study(tmp_path))
    s2 = st.load_study(write_study(tmp_path, name="renamed",
                                   set={"controller.kind": "lqr", "simulation.duration": 3,
                                        "initial.pitch": 3.5}))
    assert [c.key for c in s1.cells] == [c.key for c in s2.cells]  # max angle ignores pitch
    s3 = st.load_study(write_study(tmp_path, set={"controller.kind": "lqr",
                                                  "simulation.duration": 4}))
    assert not set(c.key for c in s1.cells) & set(c.key for c in s3.cells)
    r = s1.cells[0].resolved
    assert cell_key(r, s1.cells[0].compute, version="9.9") != s1.cells[0].key


# ------------------------------------------------------------------ running

def test_run_caches_resumes_and_extends(tmp_path):
    s = st.load_study(write_study(tmp_path))
    r1 = run(s, tmp_path)
    assert (r1.computed, r1.cached) == (2, 0)
    assert all(rec["status"] == "ok" for rec in r1.records)
    r2 = run(s, tmp_path)
    assert (r2.computed, r2.cached) == (0, 2)
    assert [x["value"] for x in r2.records] == [x["value"] for x in r1.records]
    s3 = st.load_study(write_study(tmp_path, axes=[
        {"path": "saturation.vmax", "values": [8.3, 10, 12], "unit": "V"}]))
    r3 = run(s3, tmp_path)
    assert (r3.computed, r3.cached) == (1, 2)
    # more supply voltage, a larger stabilisable angle (LQR, hard constraint)
    v = [x["value"] for x in r3.records]
    assert v[0] < v[1] < v[2]


def test_interrupted_study_keeps_finished_cells(tmp_path):
    s = st.load_study(write_study(tmp_path, axes=[
        {"path": "saturation.vmax", "values": [7, 8.3, 12], "unit": "V"}]))

    def stop(done, total, cached):
        if done == 1:
            raise KeyboardInterrupt

    with CellCache(tmp_path / "cache") as cache:
        with pytest.raises(KeyboardInterrupt):
            st.run_study(s, LocalExecutor(1), cache, progress=stop)
        assert len(cache) == 1
    r = run(s, tmp_path)
    assert (r.computed, r.cached) == (2, 1)


def test_error_cells_are_recorded_not_cached(tmp_path):
    axes = [{"path": "controller.kind", "values": ["lqr", "not-a-kind"]}]
    s = st.load_study(write_study(tmp_path, axes=axes))
    r = run(s, tmp_path)
    assert r.records[0]["status"] == "ok"
    assert r.records[1]["status"] == "error"
    assert "controller.kind" in r.records[1]["message"]
    with CellCache(tmp_path / "cache") as cache:
        assert len(cache) == 1


def test_simulate_cells_in_blocks(tmp_path):
    axes = [{"path": "initial.pitch", "values": [5, 10, 15, 40]}]
    p = write_study(tmp_path, axes=axes, compute={"kind": "simulate",
                                                  "value": "peak_pitch_deg"})
    s = st.load_study(p)
    r = run(s, tmp_path, jobs=2)
    assert r.cells_per_task >= 1
    recs = r.records
    assert [x["verdict"] for x in recs[:3]] == ["stabilised"] * 3
    assert recs[3]["verdict"] != "stabilised"
    assert recs[0]["value"] == pytest.approx(5.0, abs=0.2)


# ------------------------------------------------------------------ outputs

def test_outputs_table_csv_hdf5_png(tmp_path):
    ref = {"source": "made-up numbers", "tolerance": 0.1, "cells": [
        {"at": {"saturation.vmax": 8.3}, "value": 1.0, "note": "made up to differ"}]}
    p = write_study(tmp_path, reference=ref, output=str(tmp_path / "out" / "t"))
    res = runner.invoke(app, ["study", str(p), "--cache", str(tmp_path / "c")])
    assert res.exit_code == 0, res.output
    md = (tmp_path / "out" / "t.md").read_text()
    assert "| saturation.vmax | thesis | twrctl | Δ |" in md
    assert f"Regenerate with: `twrctl study {p}`" in md
    assert "made up to differ" in md
    rows = (tmp_path / "out" / "t.csv").read_text().splitlines()
    assert rows[0].startswith("saturation.vmax,status,twrctl,reference")
    assert len(rows) == 3
    with h5py.File(tmp_path / "out" / "t.h5") as f:
        assert f["value"].shape == (2,)
        assert f["value"].attrs["units"] == "deg"
        v = f["value"][:]
        assert np.all(np.isfinite(v))
        assert f["reference"][0] == 1.0 and np.isnan(f["reference"][1])
        assert f["difference"][0] == pytest.approx(v[0] - 1.0)
        assert json.loads(f["record"][0])["status"] == "ok"
        assert list(f["axes/0/labels"].asstr()[:]) == ["8.3", "12"]
        assert "saturation.vmax" in f.attrs["study"]
        assert json.loads(f.attrs["base_scenario_json"])["controller"]["kind"] == "lqr"
    import xarray as xr  # the axes' labels are the cells' coordinates

    with xr.open_dataset(tmp_path / "out" / "t.h5", engine="h5netcdf") as ds:
        assert ds["value"].dims == ("saturation.vmax",)
        assert float(ds["reference"].sel({"saturation.vmax": "8.3"})) == 1.0
    png = (tmp_path / "out" / "t.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    from twrctl.io.hdf5.kind import h5_kind

    assert h5_kind(tmp_path / "out" / "t.h5") == "study"
    res = runner.invoke(app, ["study", str(p), "--cache", str(tmp_path / "c")])
    assert "0 cells computed" in res.output and "2 from the cache" in res.output


def test_dry_run_computes_nothing(tmp_path):
    p = write_study(tmp_path, output=str(tmp_path / "o"))
    res = runner.invoke(app, ["study", str(p), "--dry-run", "--cache", str(tmp_path / "c")])
    assert res.exit_code == 0
    assert res.output.count("to compute") == 2
    assert not list(tmp_path.glob("o*"))


# ------------------------------------------------------------------ the thesis's tables

def _thesis_cells(name, keep):
    s = st.load_study(ROOT / "studies" / name)
    cells = [c for c in s.cells if keep(c)]
    assert cells and all(c.error is None for c in cells), [c.error for c in cells]
    return replace(s, cells=cells)


def test_thesis_tables_are_valid_studies():
    for name in ("table-6-1.yaml", "table-6-3.yaml", "table-6-5.yaml", "table-6-6.yaml"):
        s = st.load_study(ROOT / "studies" / name)
        assert s.spec.output.startswith("results/tables/")
        refs = [c for c in s.cells if c.reference and c.reference.value is not None]
        assert len(refs) >= 6
        # every cell that runs today is LQR or freezing with none/hard saturation
        for c in s.cells:
            if c.error is None:
                assert c.resolved["controller"]["kind"] in ("lqr", "freezing", "lqg",
                                                            "freezing-ekf")


def test_thesis_lqr_cells_reproduce(tmp_path):
    """LQR with hard saturation: Table 6.1 (8.3 V, 12 V), 6.3 (EC32 motors), 6.5 (EC60)."""
    def lqr(c):
        return c.resolved is not None and c.resolved["controller"]["kind"] == "lqr" \
            and c.resolved["saturation"]["kind"] == "hard" \
            and c.resolved["design"] is None

    for name in ("table-6-1.yaml", "table-6-3.yaml", "table-6-5.yaml"):
        s = _thesis_cells(name, lqr)
        r = run(s, tmp_path, jobs=2)
        for c, rec in zip(s.cells, r.records):
            assert rec["status"] == "ok"
            assert abs(rec["value"] - c.reference.value) <= 0.1 + 1e-9, (name, c.labels, rec)


def test_code_version_names_the_numeric_source(tmp_path, monkeypatch):
    from twrctl import __version__
    from twrctl.analysis import cache as cache_mod

    v = cache_mod.code_version()
    assert v.startswith(__version__ + "+") and len(v.split("+")[1]) == 12
    # a copy of the package with one changed model file has another code version
    import shutil
    pkg = Path(cache_mod.__file__).resolve().parents[1]
    copy = tmp_path / "twrctl"
    shutil.copytree(pkg, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(cache_mod, "__file__", str(copy / "analysis" / "cache.py"))
    cache_mod.code_version.cache_clear()
    try:
        assert cache_mod.code_version() == v
        (copy / "models" / "twr.py").write_text((copy / "models" / "twr.py").read_text()
                                               + "\n_X = 1\n")  # code (a comment: same)
        cache_mod.code_version.cache_clear()
        assert cache_mod.code_version() != v
    finally:
        cache_mod.code_version.cache_clear()
