"""The command line end to end: simulate, sweep-angle, errors, atomic outputs."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "scenarios" / "thesis"


def twrctl(*args, cwd=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "twrctl.cli.main", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout)


def test_simulate_writes_a_trace_with_units_and_the_resolved_scenario(tmp_path):
    out = tmp_path / "run.h5"
    r = twrctl("simulate", THESIS / "twr-ev3-freezing-A.yaml", "-o", out, "--json",
               "--set", "initial.pitch=30", "--set", "simulation.duration=3")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["verdict"] == "stabilised"
    assert summary["trace"] == str(out)
    with h5py.File(out) as h5:
        assert h5["time"].attrs["units"] == "s"
        assert h5["states/pitch"].attrs["units"] == "rad"
        assert h5["inputs/applied"].attrs["units"] == "V"
        assert h5["gains/K"].shape[1:] == (2, 5)
        assert h5["states/pitch"].compression == "gzip"
        assert h5.attrs["twrctl_version"]
        sc = yaml.safe_load(h5.attrs["scenario"])
        assert sc["initial"]["pitch"] == 30
        assert sc["criterion"]["pitch_tol"] == 0.5  # defaults filled in
        assert h5["states/pitch"][0] == pytest.approx(0.5235987756)
        assert len(h5["time"]) == 30001


def test_simulate_rich_summary(tmp_path):
    r = twrctl("simulate", THESIS / "twr-ev3-lqr-hard-8v3.yaml", "-o", tmp_path / "a.h5",
               "--set", "initial.pitch=21")
    assert r.returncode == 0, r.stderr
    assert "diverged" in r.stdout and "peak pitch" in r.stdout


def test_bad_scenario_exit_2_no_traceback_no_output(tmp_path):
    out = tmp_path / "never.h5"
    r = twrctl("simulate", THESIS / "twr-ev3-lqr.yaml", "-o", out, "--set",
               "plant.params.M=-1")
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert "twr-ev3-lqr.yaml" in r.stderr and "plant.params.M" in r.stderr
    assert not out.exists() and not list(tmp_path.iterdir())


def test_sweep_angle_json(tmp_path):
    out = tmp_path / "sweep.json"
    r = twrctl("sweep-angle", THESIS / "cartpole-lqr.yaml", "--json", "-o", out)
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert data["max_angle_deg"] == pytest.approx(42.9)
    assert data["thesis_max_angle_deg"] == 42.9
    saved = json.loads(out.read_text())
    assert len(saved["trials"]) >= 10
    assert {t["outcome"] for t in saved["trials"]} >= {"stabilised"}


def test_sweep_angle_bad_options(tmp_path):
    r = twrctl("sweep-angle", THESIS / "cartpole-lqr.yaml", "--lo", "50", "--hi", "10")
    assert r.returncode == 2 and "--lo" in r.stderr


def interrupted(*args, after: float) -> str:
    """Run twrctl, send it Ctrl-C (SIGINT) after ``after`` s; check exit 130; stderr."""
    p = subprocess.Popen([sys.executable, "-m", "twrctl", *map(str, args)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(after)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Traceback" not in err
    return err


def test_ctrl_c_leaves_no_partial_file(tmp_path):
    out = tmp_path / "slow.h5"
    # the scipy reference path is slow enough to interrupt mid-run
    interrupted("simulate", THESIS / "twr-ev3-freezing-A.yaml", "-o", out,
                "--set", "controller.solver=scipy", after=4)
    assert not out.exists() and not list(tmp_path.iterdir())


def test_atomic_write_keeps_the_old_file_on_interrupt(tmp_path):
    from twrctl.io.guard.atomic import atomic_path
    target = tmp_path / "f.txt"
    target.write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise KeyboardInterrupt
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.txt"]


def test_ctrl_c_during_a_sweep_keeps_the_verdicts_so_far(tmp_path):
    out = tmp_path / "sweep.json"
    # compile (or load) the kernel first, so that the interrupted run starts at once
    assert twrctl("simulate", THESIS / "twr-ev3-freezing-A.yaml", "--no-trace",
                  "--set", "simulation.duration=0.2", "--set", "criterion.window=0.1",
                  timeout=600).returncode == 0
    # the scipy path takes ~7 s per 0.6 s run here and the sweep a dozen runs: a few
    # verdicts arrive, then Ctrl-C, long before the sweep could end by itself
    interrupted("sweep-angle", THESIS / "twr-ev3-freezing-A.yaml", "-j", "1", "-o", out,
                "--set", "controller.solver=scipy", "--set", "simulation.duration=0.6",
                "--set", "criterion.window=0.1", after=25)
    data = json.loads(out.read_text())
    assert data["interrupted"] is True
    from twrctl.api import contract
    contract.validate(data)  # the same contract as a finished sweep's file
    assert len([t for t in data["trials"] if t["phase"] == "coarse"]) >= 1
