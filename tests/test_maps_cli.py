"""``twrctl controllability-map`` and ``twrctl plot`` end to end."""
import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from twrctl.cli.main import app

from test_plots import png_stats

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "scenarios" / "thesis"
TWR_A = THESIS / "twr-ev3-freezing-A.yaml"
SMALL = ["--x3", "-90:90:61n", "--x4=-1e5:1e5:61n"]


def cli(*args):
    r = CliRunner().invoke(app, [str(a) for a in args])
    return r.exit_code, r.stdout, r.stderr


def cli_json(*args):
    code, out, err = cli(*args, "--json")
    assert code == 0, err + out
    return json.loads(out)


@pytest.fixture(scope="module")
def traces(tmp_path_factory):
    """Short real runs: Model A and Model B at 30 deg, the cart-pole at 20 deg."""
    d = tmp_path_factory.mktemp("tr")
    out = {}
    for key, scen, sets in (("A", TWR_A, []), ("B", THESIS / "twr-ev3-freezing-B.yaml", []),
                            ("cart", THESIS / "cartpole-lqr.yaml", ["initial.pitch=20"])):
        path = d / f"{key}.h5"
        args = ["simulate", scen, "-o", path, "--set", "simulation.duration=2",
                "--set", "simulation.record_every=20"]
        for s in sets or ["initial.pitch=30"]:
            args += ["--set", s]
        code, o, e = cli(*args)
        assert code == 0, e
        out[key] = path
    return out


def test_map_writes_hdf5_and_png_with_the_structure(tmp_path):
    out = tmp_path / "a.h5"
    s = cli_json("controllability-map", TWR_A, *SMALL, "-o", out)
    assert s["cells"] == 61 * 61 and s["upright_rank"] == 5
    assert s["classes"]["numerical"] > 0 and s["classes"]["structural"] == 0
    assert (s["output"], s["figure"]) == (str(out), str(out.with_suffix(".png")))
    with h5py.File(out) as h5:
        assert h5["grid/x3"].attrs["units"] == "deg" and h5["grid/x4"][0] == -1e5
        assert h5["rank"].shape == (61, 61)
        assert set(np.unique(h5["rank"][()])) == {4, 5}
        assert h5.attrs["model_form"] == "A" and h5.attrs["kind"] == "ctrb"
        assert h5.attrs["scenario_name"] == "TWR EV3, freezing control, Model A, no saturation"
        assert "tolerance" in h5 and h5["sigma_ratio"].attrs["units"] == "1"
        assert json.loads(h5.attrs["scenario_json"]) == yaml.safe_load(h5.attrs["scenario"])
    import xarray as xr  # the grid is each field's coordinates, as xarray users expect

    with xr.open_dataset(out, engine="h5netcdf") as ds:
        assert ds["rank"].dims == ("x3", "x4") and ds["x4"].attrs["units"] == "deg/s"
        assert int(ds["rank"].sel(x3=0, x4=0)) == 5
    w, h, ink, colours = png_stats(out.with_suffix(".png"))
    assert w > 1500 and h > 500 and ink > 0.3 and colours > 100


def test_default_output_names_and_observability(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = cli("controllability-map", TWR_A, "--observability", "--x3", "-90:90:21n",
                         "--x4=-1e6:1e6:21n")
    assert code == 0, err
    h5path = tmp_path / "results" / "twr-ev3-freezing-A.obsv.h5"
    assert h5path.with_suffix(".png").exists()
    with h5py.File(h5path) as h5:
        assert h5.attrs["kind"] == "obsv"
        assert (h5["rank_exact"][()] == 5).all()  # C = I: exactly observable everywhere
        assert h5.attrs["C"].shape == (5, 5)
        assert (h5["rank"][()] < 5).any()  # ... yet the tolerance loses rank at 1e6 deg/s
    code, out, err = cli("controllability-map", TWR_A, "--states", "4", "--x3", "-90:90:5n",
                         "--x4=-1:1:5n", "--no-figure")
    assert code == 0 and (tmp_path / "results" / "twr-ev3-freezing-A.ctrb-4state.h5").exists()


def test_structural_and_numerical_losses_reported(tmp_path):
    c = cli_json("controllability-map", THESIS / "twr-ev3-freezing-B.yaml", *SMALL,
                 "--set", "model=C", "-o", tmp_path / "c.h5", "--no-png")
    assert c["classes"]["structural"] == 61 * 61 and c["rank_counts"].get("5") is None
    code, out, err = cli("controllability-map", TWR_A, *SMALL, "-o", tmp_path / "a.h5",
                         "--no-figure")
    assert code == 0
    assert "numerical" in out and "rank first lost at |x4|" in out


def test_simulate_overlay_reports_fraction_in_deficient_cells(tmp_path):
    # Fig. 6.27(a) / 6.28(a): from 30 deg the path stays in the full-rank region;
    # from 87.3 deg (unstable) it crosses rank-deficient cells
    ok = cli_json("controllability-map", TWR_A, *SMALL, "--simulate", "--set",
                  "initial.pitch=30", "-o", tmp_path / "ok.h5")
    assert ok["trajectory"]["fraction_deficient"] == 0.0 and ok["trajectory"]["samples"] > 1000
    bad = cli_json("controllability-map", TWR_A, *SMALL, "--simulate", "--set",
                   "initial.pitch=87.3", "-o", tmp_path / "bad.h5")
    tr = bad["trajectory"]
    # the run fails (since the acceptance rule judges scipy's answers in the diverging tail,
    # the thesis scenario's run ends in controller failure there: on_solver_failure stop)
    assert "diverged" in tr["label"] or "controller failure" in tr["label"]
    # how many samples of the diverging tail land in deficient cells depends on rounding
    # (the last milliseconds are chaotic); that some do, and only numerically, does not
    assert tr["fraction_deficient"] > 0.005 and tr["cells_by_class"]["numerical"] > 0
    assert tr["cells_by_class"].get("structural", 0) == 0
    with h5py.File(tmp_path / "bad.h5") as h5:
        assert h5["overlay/x3"].attrs["units"] == "deg"
        assert len(h5["overlay/time"]) == tr["samples"]


def test_overlay_of_a_matching_trace(traces, tmp_path):
    s = cli_json("controllability-map", TWR_A, *SMALL, "--overlay", traces["A"],
                 "-o", tmp_path / "o.h5", "--no-png")
    assert s["trajectory"]["inside"] == s["trajectory"]["samples"] > 50
    assert s["trajectory"]["deficient_cells"] == 0


@pytest.mark.parametrize("key, msg", [("B", "model form"), ("cart", "cartpole")])
def test_overlay_of_another_model_or_plant_is_refused(traces, tmp_path, key, msg):
    out = tmp_path / "never.h5"
    code, o, err = cli("controllability-map", TWR_A, *SMALL, "--overlay", traces[key],
                       "-o", out)
    assert code == 2 and msg in err and str(traces[key]) in err
    assert not out.exists()


@pytest.mark.parametrize("args, msg", [
    (["--x3", "-90:90:0n"], "whole number >= 1"),
    (["--x3", "-90:90:0"], "step must be > 0"),
    (["--x3", "-90:90:7"], "for 7 values write -90:90:7n"),
    (["--x3", "90:-90:11n"], "inverted"),
    (["--x4=-1:1:3000000n", "--x3", "-90:90:3000000n"], "would need about"),
    (["--x6", "-1:1:3n", "--states", "5"], "--x6"),
    (["--figure", "m.jpg"], "use .png, .pdf, .svg"),
    (["--overlay", "x.h5", "--simulate"], "not both"),
    (["--outputs", "1,9", "--observability"], "--outputs"),
    (["--outputs", "1,4"], "--observability maps only"),
    (["--rtol", "2"], "--rtol"),
])
def test_bad_input_is_refused_with_a_message(tmp_path, args, msg):
    out = tmp_path / "never.h5"
    code, o, err = cli("controllability-map", TWR_A, *args, "-o", out)
    assert code == 2, o
    assert msg in err
    assert not list(tmp_path.iterdir())


def test_six_state_map_from_the_command_line(tmp_path):
    out = tmp_path / "six.h5"
    s = cli_json("controllability-map", TWR_A, "--x3", "-90:90:7n", "--x4=-200:200:7n",
                 "--x6=-2e16:2e16:9n", "-o", out)
    assert s["shape"] == [7, 7, 9] and s["full_rank"] == 6
    with h5py.File(out) as h5:
        assert h5["grid/x6"].attrs["units"] == "V" and h5.attrs["n_states"] == 6
        r = h5["rank"][()]
        assert (r[:, :, 4] == 6).all() and (r[:, :, [0, -1]] < 6).all()
    assert png_stats(out.with_suffix(".png"))[2] > 0.2


def test_soft_scenario_maps_six_states_and_overlays_its_simulation(tmp_path):
    s = cli_json("controllability-map", TWR_A, "--set", "saturation.kind=soft", "--set",
                 "initial.pitch=10", "--set", "simulation.duration=1.5", "--x3", "-90:90:30",
                 "--x4=-200:200:7n", "--x6=-1e16:1e16:5n", "--simulate", "-o", tmp_path / "s.h5")
    assert s["full_rank"] == 6 and s["trajectory"]["fraction_deficient"] == 0.0


def test_plot_command_traces_map_and_errors(traces, tmp_path):
    out = tmp_path / "two.png"
    code, o, e = cli("plot", traces["A"], traces["B"], "-o", out, "--label", "A",
                     "--label", "B")
    assert code == 0, e
    w, h, ink, _ = png_stats(out)
    assert (w, h) == (1760, 825) and ink > 0.03
    code, o, e = cli("plot", traces["A"], traces["cart"], "-o", tmp_path / "x.png")
    assert code == 2 and "different plants" in e
    code, o, e = cli("plot", traces["A"], "-o", tmp_path / "y.png", "--label", "a", "--label", "b")
    assert code == 2 and "2 labels for 1 traces" in e
    bogus = tmp_path / "bogus.h5"
    bogus.write_text("not hdf5")
    code, o, e = cli("plot", bogus, "-o", tmp_path / "z.png")
    assert code == 2 and "not an HDF5 file" in e
    m = tmp_path / "m.h5"
    cli_json("controllability-map", TWR_A, "--x3", "-90:90:18", "--x4=-1e5:1e5:11n", "-o", m,
             "--no-figure")
    code, o, e = cli("plot", m, "-o", tmp_path / "m.png")
    assert code == 0 and png_stats(tmp_path / "m.png")[2] > 0.3
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "z.png").exists()


def test_sweep_angle_plot_option(tmp_path):
    png = tmp_path / "sweep.png"
    code, o, e = cli("sweep-angle", THESIS / "cartpole-lqr.yaml", "--lo", "41", "--hi", "44",
                     "--tol", "0.5", "--coarse-step", "1", "-j", "1", "-o",
                     tmp_path / "s.json", "--plot", png)  # the deprecated name still works
    assert code == 0, e
    assert "--plot is deprecated, use --figure" in e
    w, h, ink, _ = png_stats(png)
    assert (w, h) == (1540, 528) and ink > 0.02


def test_real_entry_point_exit_code_and_no_traceback(tmp_path):
    # (the console script's entry point: `python -m twrctl.cli.main` runs main.py as
    # __main__, whose app lacks the commands registered by the command modules)
    r = subprocess.run([sys.executable, "-c", "from twrctl.cli.main import app; app()",
                        "controllability-map", str(TWR_A), "--x4", "5:1:10n", "-o",
                        str(tmp_path / "n.h5")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "inverted range" in r.stderr
