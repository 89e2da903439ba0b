"""The public API (``import twrctl``): cheap to import, the CLI's numbers, labelled results."""
from __future__ import annotations

import doctest
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import twrctl
from twrctl.io.guard.messages import InputError

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "scenarios" / "thesis"
xr = pytest.importorskip("xarray")
pd = pytest.importorskip("pandas")


def cli(*args) -> dict:
    """``twrctl ... --json`` in a fresh process (as a user runs it); its JSON document."""
    r = subprocess.run([sys.executable, "-m", "twrctl", *map(str, args), "--json"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def open_h5(path, group=None):
    return xr.load_dataset(path, engine="h5netcdf", group=group)


def same_as_file(ours, theirs) -> None:
    """Every variable and coordinate of ``ours`` is in the file with equal values,
    dimensions and units."""
    xr.testing.assert_equal(theirs[list(ours.data_vars)], ours)
    for name in ours.variables:
        assert ours[name].attrs.get("units") == theirs[name].attrs.get("units"), name


# ------------------------------------------------------------------ the front door

def test_import_twrctl_imports_no_engine():
    code = ("import json, sys, twrctl; print(json.dumps(sorted(m for m in sys.modules if "
            "m.split('.')[0] in ('numba', 'scipy', 'h5py', 'matplotlib', 'xarray', "
            "'pandas') or m == 'twrctl.api')))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == []


def test_public_names_are_listed_and_loaded_on_use():
    from twrctl import api

    assert set(api.__all__) <= set(twrctl.__all__) <= set(dir(twrctl))
    for name in twrctl.__all__:
        assert getattr(twrctl, name).__name__ == name
    assert twrctl.simulate is api.simulate and twrctl.Simulation is api.Simulation
    assert issubclass(twrctl.InputError, ValueError)
    with pytest.raises(AttributeError, match="no attribute 'simulat'"):
        twrctl.simulat  # noqa: B018
    for name in ("load_scenario", "simulate", "max_angle", "controllability_map",
                 "build_table", "run_study"):
        doc = getattr(twrctl, name).__doc__
        for part in ("Parameters\n", "Returns\n", "Raises\n", "Examples\n"):
            assert part in doc, (name, part)


#: the user guide's page of the Python API (README's "From Python" before issue 28)
PYTHON_PAGE = ROOT / "docs" / "guide" / "python.md"


def docs_example() -> str:
    """Every ``python`` block of the page with ``>>>`` in it, in order (one session)."""
    text = PYTHON_PAGE.read_text()
    return "".join(b for b in re.findall(r"```python\n(.*?)```", text, re.S) if ">>>" in b)


def test_docs_example_runs_and_prints_what_it_says(monkeypatch):
    monkeypatch.chdir(ROOT)  # the example's paths are the repository's
    test = doctest.DocTestParser().get_doctest(docs_example(), {}, "docs: From Python",
                                               str(PYTHON_PAGE), 0)
    assert len(test.examples) >= 18
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    out: list[str] = []
    runner.run(test, out=out.append)
    assert runner.failures == 0, "".join(out)


# ------------------------------------------------------------------ the CLI's numbers

@pytest.mark.parametrize("scenario, sets, groups", [
    # soft constraint: the one command w [V/s] and cond(P); LQG: measured and estimated
    ("twr-ev3-freezing-A-soft-8v3.yaml", {"initial.pitch": 10, "simulation.duration": 2},
     ("states", "inputs", "gains")),
    ("twr-ev3-lqg-hard-8v3.yaml", {"initial.pitch": 15, "simulation.duration": 2},
     ("states", "measured", "estimated", "inputs", "gains")),
    ("cartpole-lqr.yaml", {"initial.pitch": 20, "simulation.duration": 2},
     ("states", "inputs", "gains")),
])
def test_simulate_gives_the_cli_numbers_and_its_trace(tmp_path, scenario, sets, groups):
    trace = tmp_path / "run.h5"
    sets_cli = [a for k, v in sets.items() for a in ("--set", f"{k}={v}")]
    doc = cli("simulate", THESIS / scenario, "-o", trace, *sets_cli)
    sim = twrctl.simulate(THESIS / scenario, set=sets)
    ours = sim.summary()
    for key in ("verdict", "verdict_time_s", "reason", "scenario"):
        assert ours[key] == doc[key]
    for key in sim.metrics:
        assert ours[key] == doc[key], key  # bit-identical
    timing = [k for k in doc["solver"] if k.endswith("_seconds")]
    assert {k: v for k, v in ours["solver"].items() if k not in timing} == \
        {k: v for k, v in doc["solver"].items() if k not in timing}
    for group in groups:
        same_as_file(sim.to_xarray(group), open_h5(trace, group))
    whole = sim.to_xarray()
    assert whole.time.attrs["units"] == "s"
    for name in sim.states:
        assert whole[name].attrs["units"] == sim.states.units[name]
    df = sim.to_pandas()
    assert df.index.name == "time" and len(df) == len(sim.time)
    assert np.array_equal(df["pitch"].to_numpy(), open_h5(trace, "states").pitch.values)
    assert df.attrs["units"]["pitch"] == "rad"
    for col in df.columns:
        assert df.attrs["units"][col], col
    named = sim.to_pandas("inputs", units_in_names=True)
    unit = "N" if scenario.startswith("cartpole") else "V"
    assert all(c.endswith(f" [{unit}]") or "[V/s]" in c for c in named.columns)


def test_soft_constraint_names_its_command_and_lqg_its_estimates():
    soft = twrctl.simulate(THESIS / "twr-ev3-freezing-A-soft-8v3.yaml", record_every=100,
                           set={"initial.pitch": 10, "simulation.duration": 2})
    assert soft.commanded.names == ["w"] and soft.commanded.units["w"] == "V/s"
    assert soft.states.names[-1] == "soft_input_state" and soft.gains.rows == ["w"]
    assert len(soft.time) == 2 * 10000 // 100 + 1
    assert "cond_P" in soft.to_xarray("gains")
    cart = twrctl.simulate(THESIS / "cartpole-lqr.yaml", record=False,
                           set={"simulation.duration": 2})
    assert cart.inputs.names == ["cart_force"] and len(cart.time) == 0
    assert cart.states.units["cart_position"] == "m"


def test_max_angle_gives_the_cli_search(tmp_path):
    sc = THESIS / "twr-ev3-lqr-hard-8v3.yaml"
    doc = cli("sweep-angle", sc, "--lo", 10, "--hi", 30, "--tol", 0.1, "--coarse-step", 5,
              "-j", 1, "-o", tmp_path / "s.json")
    res = twrctl.max_angle(sc, lo=10, hi=30, tol=0.1, coarse_step=5, jobs=1)
    ours = res.as_dict()
    for key in ("schema_version", "command", "output"):
        doc.pop(key)
    # the same numbers: JSON prints one within 4 ulp of a short decimal as that decimal
    # (a verdict's time 571 * 1e-3 as 0.571: twrctl.api.jsondoc.short)
    from twrctl.api.jsondoc import finite

    assert finite(ours) == doc
    assert res.max_angle_deg == 20.9  # the thesis's Table 6.1 value
    df = res.to_pandas()
    assert df.index.name == "pitch" and df.attrs["index_units"] == {"pitch": "deg"}
    assert df.loc[20.9, "outcome"] == "stabilised" and df.loc[21.0, "outcome"] != "stabilised"
    assert res.to_xarray().pitch.attrs["units"] == "deg"
    # a Problem searches the same numbers
    from twrctl.sim.setup import problem_from_scenario

    again = twrctl.max_angle(problem_from_scenario(twrctl.load_scenario(sc)), lo=10, hi=30,
                             coarse_step=5, jobs=1)
    assert again.max_angle_deg == res.max_angle_deg


def test_controllability_map_gives_the_cli_map(tmp_path):
    sc = THESIS / "twr-ev3-freezing-B.yaml"
    out = tmp_path / "m.h5"
    doc = cli("controllability-map", sc, "--x3", "-90:90:21n", "--x4", "-1e5:1e5:31n",
              "-o", out, "--no-figure", "--simulate", "--set", "simulation.duration=3")
    m = twrctl.controllability_map(sc, x3="-90:90:21n", x4=(-1e5, 1e5, 2e5 / 30))
    ours = m.summary()
    for key in ("wall_time_s",):
        ours.pop(key), doc.pop(key)
    assert {k: v for k, v in doc.items() if k in ours} == json.loads(json.dumps(ours))
    path = m.overlay(twrctl.simulate(sc, set={"simulation.duration": 3}))
    assert json.loads(json.dumps(path)) == doc["trajectory"]
    ds = m.to_xarray()
    same_as_file(ds, open_h5(out))
    assert ds.x3.attrs["units"] == "deg" and ds.x4.attrs["units"] == "deg/s"
    assert int(ds["rank"].sel(x3=0, x4=0)) == 5
    df = m.to_pandas()
    assert df.index.names == ["x3", "x4"] and len(df) == 21 * 31
    assert (df["rank"] < 5).sum() == sum(v for k, v in doc["rank_counts"].items() if int(k) < 5)


def test_build_table_gives_the_cli_table(tmp_path):
    from twrctl.tables import formats

    sc = ROOT / "scenarios" / "robot" / "twr-ev3-freezing-A.yaml"
    out = tmp_path / "t.json"
    doc = cli("lut", sc, "--x3", "-20:20:5", "--x4", "-130:130:65", "-o", out)
    table = twrctl.build_table(sc, x3="-20:20:5", x4=(-130, 130, 65))
    assert table.sha256() == doc["sha256"]
    assert np.array_equal(formats.read(out).gains, table.gains)
    ds = table.to_xarray()
    assert {n: ds[n].attrs["units"] for n in table.gain_names} == \
        {n: doc["gain_units"][n] for n in table.gain_names}
    assert ds.x3_deg.attrs["units"] == "deg" and ds.x4_deg_s.attrs["units"] == "deg/s"
    assert float(ds.K3.sel(x3_deg=5, x4_deg_s=-65)) == table["K3"][5, 1]
    # the same dimension names as the table's HDF5 file, as xarray reads it
    h5 = xr.open_dataset(table.write(tmp_path / "t.h5"), engine="h5netcdf")
    assert h5.K3.dims == ds.K3.dims == ("x3_deg", "x4_deg_s")
    xr.testing.assert_equal(h5.K3.reset_coords(drop=True).drop_attrs(),
                            ds.K3.reset_coords(drop=True).drop_attrs())
    assert ds.attrs["K5"] == doc["K5_V_per_rad_s"]
    assert table.interpolation_error() == doc["interpolation_error"]
    tidy = pd.read_csv(table.write(tmp_path / "t.tidy.csv"))  # the format from the suffix
    ours = table.to_pandas(units_in_names=True).reset_index(drop=True)
    assert list(ours.columns) == list(tidy.columns)[2:]
    np.testing.assert_array_equal(ours.to_numpy(), tidy.iloc[:, 2:].to_numpy())


def test_run_study_gives_the_cli_study(tmp_path):
    study = tmp_path / "s.yaml"
    study.write_text(yaml.safe_dump({
        "name": "api study",
        "base": str(ROOT / "studies" / "bases" / "twr-ev3.yaml"),
        "set": {"controller.kind": "lqr", "simulation.duration": 2},
        "compute": {"kind": "simulate", "value": "peak_u_V"},
        "axes": [{"path": "saturation.vmax", "values": [8.3, 12], "unit": "V"},
                 {"path": "initial.pitch", "values": [5, 15]}]}))
    doc = cli("study", study, "-o", tmp_path / "cli.h5", "--no-cache", "-j", 1)
    res = twrctl.run_study(study, jobs=1, cache=False)
    df = res.to_pandas()
    assert len(df) == doc["cells"] == 4
    assert df["value"].tolist() == [r["value"] for r in doc["rows"]]
    assert df["saturation.vmax"].tolist() == [8.3, 8.3, 12.0, 12.0]
    assert df.attrs["units"]["value"] == doc["value_units"] == "V"
    same_as_file(res.to_xarray(), open_h5(tmp_path / "cli.h5"))
    written = res.write(tmp_path / "api.h5")
    assert open_h5(written["hdf5"]).value.equals(open_h5(tmp_path / "cli.h5").value)


# ------------------------------------------------------------------ inputs and errors

def test_overrides_as_list_or_mapping_and_mistakes_name_the_field():
    path = THESIS / "twr-ev3-lqr.yaml"
    a = twrctl.load_scenario(path, set=["initial.pitch=12", "model=AB"])
    b = twrctl.load_scenario(path, set={"initial.pitch": 12, "model": "AB"})
    assert a == b and a.initial.pitch == 12 and a.model.form == "AB"
    c = twrctl.load_scenario(path, set={"initial.pitch": np.int64(12), "model": "AB",
                                        "controller.Q": np.array([20, 1, 1, 1, 5])})
    assert c == b
    with pytest.raises(InputError, match=r"twr-ev3-lqr\.yaml.*plant\.params\.M"):
        twrctl.simulate(path, set={"plant.params.M": -1})
    with pytest.raises(InputError, match="twr-ev3-lqr.yaml: .*simulation.duration"):
        twrctl.simulate(a, set={"simulation.duration": 1e7})  # too many steps
    with pytest.raises(InputError, match="hi"):
        twrctl.max_angle(path, lo=30, hi=10)
    with pytest.raises(InputError, match="x3"):
        twrctl.build_table(path, x3="-20:20:3")
    with pytest.raises(TypeError, match="Scenario"):
        twrctl.simulate(42)


def test_without_pandas_or_xarray_the_error_names_the_package(monkeypatch):
    sim = twrctl.simulate(THESIS / "cartpole-lqr.yaml", record_every=1000,
                          set={"simulation.duration": 2})
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas -> ImportError
    monkeypatch.setitem(sys.modules, "xarray", None)
    with pytest.raises(ImportError, match="'pandas' package"):
        sim.to_pandas()
    with pytest.raises(ImportError, match="'xarray' package"):
        sim.to_xarray()


def test_docstring_examples_print_what_they_say(monkeypatch):
    import importlib
    import pkgutil

    from twrctl import api

    monkeypatch.chdir(ROOT)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    out: list[str] = []
    for mod in [api] + [importlib.import_module(f"twrctl.api.{m.name}")
                        for m in pkgutil.iter_modules(api.__path__)]:
        for test in doctest.DocTestFinder().find(mod, globs={"twrctl": twrctl}):
            runner.run(test, out=out.append)
    assert runner.tries >= 15 and runner.failures == 0, "".join(out)


# ------------------------------------------------------------------ a plant from tests/

PIVOT = ROOT / "tests" / "plants" / "pivot_pendulum.py"
PIVOT_SCENARIO = """\
name: pivot pendulum
plant: {system: pivot, params: {preset: default, m: 0.4, l: 0.35, b: 0.03}}
controller: {kind: freezing, Q: [10, 1], R: [2]}
saturation: {kind: hard, vmax: 0.5}
initial: {pitch: 5}
simulation: {dt: 0.001, duration: 5}
"""


def test_a_plant_defined_under_tests_runs_through_the_api(tmp_path, monkeypatch):
    """The plant registry is all the API knows of a plant: names, units and grids come
    from tests/plants/pivot_pendulum.py, and the numbers are the CLI's."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("twrctl_plant_pivot_pendulum", PIVOT)
    monkeypatch.setitem(sys.modules, spec.name, importlib.util.module_from_spec(spec))
    spec.loader.exec_module(sys.modules[spec.name])  # registers the plant "pivot"
    sc = tmp_path / "pivot.yaml"
    sc.write_text(PIVOT_SCENARIO)
    monkeypatch.setenv("TWRCTL_PLANTS", str(PIVOT))  # for the CLI's processes
    doc = cli("simulate", sc, "-o", tmp_path / "pivot.h5")
    sim = twrctl.simulate(sc)
    assert sim.states.names == ["angle", "rate"] and sim.states.units["angle"] == "rad"
    assert sim.inputs.names == ["torque"] and sim.inputs.units["torque"] == "N m"
    assert {k: doc[k] for k in sim.metrics} == sim.metrics
    for group in ("states", "inputs", "gains"):
        same_as_file(sim.to_xarray(group), open_h5(tmp_path / "pivot.h5", group))
    assert sim.to_pandas().attrs["units"]["K_torque_rate"] == "N m/(rad/s)"
    sweep = cli("sweep-angle", sc, "--coarse-step", 10, "-j", 1, "-o", tmp_path / "s.json")
    assert twrctl.max_angle(sc, coarse_step=10, jobs=1).max_angle_deg == \
        sweep["max_angle_deg"] is not None
    m = twrctl.controllability_map(sc, x3="-90:90:19n", x4="-500:500:11n")
    assert m.spec.n_states == 2 and (m.to_xarray()["rank"] == 2).all()
    table = twrctl.build_table(sc, x3="-30:30:10", x4="-100:100:50")
    assert table.gain_names == ["K1", "K2"] and table.units["K2"] == "N m/(rad/s)"
    assert table.to_xarray().K1.attrs["units"] == "N m/rad"
