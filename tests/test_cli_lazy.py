"""The command line loads what the invoked command needs, and lists every command.

``twrctl.cli.app`` names each command's module (:data:`~twrctl.cli.app.COMMANDS`) and
imports it only when that command is looked up; these tests hold the list to what the
modules register, and check with ``python -X importtime`` what a run really imports.
"""
import subprocess
import sys
from pathlib import Path

import typer

from twrctl.analysis.parallel import POOL_WORTH_S, free_cores, pool_size
from twrctl.cli.app import COMMANDS, app, load_commands

ROOT = Path(__file__).resolve().parents[1]
LQR = ROOT / "scenarios" / "thesis" / "twr-ev3-lqr.yaml"
#: what no sweep or untraced simulation needs (figures, SSH, Dask, HDF5, a worker pool)
HEAVY = ("matplotlib", "paramiko", "dask", "distributed", "h5py", "threadpoolctl",
         "twrctl.analysis.plots", "twrctl.report", "rich.progress")


def heavy(mods: set[str]) -> list[str]:
    return sorted(m for m in mods if any(m == h or m.startswith(h + ".") for h in HEAVY))


def imported(*args) -> set[str]:
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "twrctl", *map(str, args)],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return {line.rsplit("|", 1)[1].strip() for line in r.stderr.splitlines()
            if line.startswith("import time:") and "cumulative" not in line}


def test_the_command_list_is_what_the_modules_register():
    load_commands()
    built = typer.main.get_group(app)
    assert set(built.commands) == set(COMMANDS)
    listed = built.list_commands(None)
    assert listed == list(COMMANDS)  # --help's order


def test_help_lists_every_command_with_its_help():
    r = subprocess.run([sys.executable, "-m", "twrctl", "--help"], capture_output=True,
                       text=True, cwd=ROOT, timeout=120, env={"COLUMNS": "200",
                                                                "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr
    for name in COMMANDS:
        assert f" {name} " in r.stdout, name
    assert "Find the maximum stabilisable initial pitch" in r.stdout
    assert "Deploy a controller to a robot." in r.stdout


def test_a_sweep_imports_only_its_own_command(tmp_path):
    mods = imported("sweep-angle", LQR, "--lo", "60", "--hi", "70", "--tol", "1",
                    "--coarse-step", "5", "--json", "-o", tmp_path / "s.json")
    assert "twrctl.cli.sweep_cmd" in mods
    others = {f"twrctl.cli.{m}" for m in COMMANDS.values()} - {"twrctl.cli.sweep_cmd"}
    assert not mods & others
    assert not heavy(mods)


def test_an_untraced_simulation_does_not_load_h5py(tmp_path):
    mods = imported("simulate", LQR, "--no-trace", "--json",
                    "--set", "simulation.duration=2")
    assert "twrctl.cli.simulate_cmd" in mods and "twrctl.sim.engine" in mods
    assert not heavy(mods)


def test_a_cheap_sweep_stays_in_process():
    assert pool_size(POOL_WORTH_S / 10, 8) == 1
    assert pool_size(100 * POOL_WORTH_S, 8) == min(8, free_cores()) >= 1
    assert pool_size(100 * POOL_WORTH_S, 1) == 1


def test_a_misspelt_command_is_refused_with_a_suggestion():
    r = subprocess.run([sys.executable, "-m", "twrctl", "sweep-angel", str(LQR)],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert "No such command 'sweep-angel'. Did you mean 'sweep-angle'?" in r.stderr
