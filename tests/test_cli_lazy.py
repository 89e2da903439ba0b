"""The command line loads what the invoked command needs, and lists every command.

``twrctl.cli.app`` names each command's module (:data:`~twrctl.cli.app.COMMANDS`) and
imports it only when that command is looked up; these tests hold the list to what the
modules register, and check with ``python -X importtime`` what a run really imports.
"""
import os
import subprocess
import sys
from pathlib import Path

import typer

from twrctl.analysis.parallel import POOL_WORTH_S, default_jobs, free_cores, pool_size
from twrctl.cli.app import COMMANDS, app, load_commands

ROOT = Path(__file__).resolve().parents[1]
LQR = ROOT / "scenarios" / "thesis" / "twr-ev3-lqr.yaml"
FREEZING_A = ROOT / "scenarios" / "thesis" / "twr-ev3-freezing-A.yaml"
#: what no sweep or untraced simulation needs (figures, SSH, Dask, HDF5, a worker pool,
#: rich: their lines are plain text where stdout is not a terminal, as here)
HEAVY = ("matplotlib", "paramiko", "dask", "distributed", "h5py", "threadpoolctl",
         "twrctl.analysis.plots", "twrctl.report", "rich", "typer.rich_utils")
#: what --help and shell completion need none of
NUMERICS = ("numpy", "scipy", "numba", "h5py", "pydantic", "yaml", "twrctl.sim",
            "twrctl.io.schema.scenario")


def heavy(mods: set[str], names=HEAVY) -> list[str]:
    return sorted(m for m in mods if any(m == h or m.startswith(h + ".") for h in names))


def run(*args, env=None, code=None) -> tuple[subprocess.CompletedProcess, set[str]]:
    """``python -X importtime -m twrctl ARGS`` (or ``-c code``): the process, and the
    modules it imported."""
    how = ["-c", code] if code else ["-m", "twrctl"]
    base = {k: v for k, v in os.environ.items()  # a CI's colour settings are not ours
            if k not in ("FORCE_COLOR", "TTY_COMPATIBLE")}
    r = subprocess.run([sys.executable, "-X", "importtime", *how, *map(str, args)],
                       capture_output=True, text=True, cwd=ROOT, timeout=300,
                       env={**base, **(env or {})})
    mods = {line.rsplit("|", 1)[1].strip() for line in r.stderr.splitlines()
            if line.startswith("import time:") and "cumulative" not in line}
    r.stderr = "\n".join(ln for ln in r.stderr.splitlines()
                         if not ln.startswith("import time:"))
    return r, mods


def imported(*args) -> set[str]:
    r, mods = run(*args)
    assert r.returncode == 0, r.stderr[-2000:]
    return mods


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
                    "--coarse-step", "5", "-j", "1", "--json", "-o", tmp_path / "s.json")
    assert "twrctl.cli.sweep_cmd" in mods
    others = {f"twrctl.cli.{m}" for m in COMMANDS.values()} - {"twrctl.cli.sweep_cmd"}
    assert not mods & others
    assert not heavy(mods)


def test_a_freezing_sweep_prints_plain_lines_without_rich(tmp_path):
    # -j 1 (here and in the test above): a pool's forked workers would add their own imports
    # (threadpoolctl) to the -X importtime tree on the same stderr; whether the default
    # starts one depends on how busy the cores are at that moment
    r, mods = run("sweep-angle", FREEZING_A, "--lo", "60", "--hi", "70", "--tol", "1",
                  "--coarse-step", "5", "-j", "1", "-o", tmp_path / "s.json")
    assert r.returncode == 0, r.stderr
    assert "twrctl.cli.sweep_cmd" in mods and "twrctl.sim.engine" in mods
    assert not mods & {f"twrctl.cli.{m}" for m in COMMANDS.values()} - {"twrctl.cli.sweep_cmd"}
    assert not heavy(mods)
    lines = r.stdout.splitlines()
    assert lines[:3] == ["    60.00 deg  ok", "    65.00 deg  ok", "    70.00 deg  ok"]
    assert lines[3] == "note: every tried angle was stabilised: the maximum is at least hi"
    assert lines[-1] == ("maximum stabilisable initial pitch: 70 deg  (thesis: 87.2 deg)")
    assert "\x1b" not in r.stdout + r.stderr


def test_on_a_terminal_rich_styles_the_same_lines(tmp_path):
    """What the plain path defers still runs where rich would write escape codes: its
    rule (FORCE_COLOR, TTY_COMPATIBLE) decides, and the text is the same."""
    args = ("sweep-angle", LQR, "--lo", "0", "--hi", "0.2", "--tol", "0.1",
            "--coarse-step", "0.2", "-o", tmp_path / "s.json")
    r, mods = run(*args, env={"FORCE_COLOR": "1"})
    assert r.returncode == 0 and "rich.console" in mods, r.stderr
    assert "\x1b[32mok\x1b[0m" in r.stdout and "\x1b[1mmaximum stabilisable" in r.stdout
    plain, mods = run(*args, env={"FORCE_COLOR": "1", "TTY_COMPATIBLE": "0"})
    assert "rich.console" not in mods and "\x1b" not in plain.stdout
    strip = __import__("re").compile(r"\x1b\[[0-9;]*m").sub
    assert strip("", r.stdout) == plain.stdout
    for env in ({"FORCE_COLOR": "1"}, {}):  # an error line: styled, or plain
        r, mods = run("sweep-angle", tmp_path / "nosuch.yaml", env=env)
        assert r.returncode == 2 and ("rich.console" in mods) == bool(env)
        assert r.stderr.startswith("\x1b[1;31merror:\x1b[0m " if env else "error: ")
        assert len(r.stderr.splitlines()) == 1 and "nosuch.yaml" in r.stderr


def test_help_and_completion_load_no_numerics():
    r, mods = run("--help", env={"COLUMNS": "200"})
    assert r.returncode == 0 and " sweep-angle " in r.stdout
    assert not heavy(mods, NUMERICS), heavy(mods, NUMERICS)
    r, mods = run("sweep-angle", "--help", env={"COLUMNS": "200"})
    assert r.returncode == 0 and "--coarse-step" in r.stdout
    assert not heavy(mods, NUMERICS), heavy(mods, NUMERICS)
    entry = "import sys; sys.argv[0] = 'twrctl'; from twrctl.cli.entry import main; main()"
    for words, cword, want in (("twrctl sw", 1, ["sweep-angle"]),
                               ("twrctl sweep-angle --co", 2, ["--coarse-step"]),
                               ("twrctl deploy ", 2, ["ev3"])):
        r, mods = run(code=entry, env={"_TWRCTL_COMPLETE": "complete_bash",
                                       "COMP_WORDS": words, "COMP_CWORD": str(cword)})
        assert r.returncode == 0 and r.stdout.split() == want, (words, r.stdout, r.stderr)
        # no pydantic: typer's coercion of a parameter is built when it gets a value
        assert not heavy(mods, NUMERICS + ("rich",)), (words, heavy(mods, NUMERICS))


def test_an_untraced_simulation_does_not_load_h5py(tmp_path):
    mods = imported("simulate", LQR, "--no-trace", "--json",
                    "--set", "simulation.duration=2")
    assert "twrctl.cli.simulate_cmd" in mods and "twrctl.sim.engine" in mods
    assert not heavy(mods)


def test_a_cheap_sweep_stays_in_process():
    assert pool_size(POOL_WORTH_S / 10, 8) == 1
    # (the free cores are counted at each call: the machine's load may change between)
    assert 1 <= pool_size(100 * POOL_WORTH_S, 8) <= min(8, default_jobs())
    assert 1 <= free_cores() <= default_jobs()
    assert pool_size(100 * POOL_WORTH_S, 1) == 1


def test_a_misspelt_command_is_refused_with_a_suggestion():
    r = subprocess.run([sys.executable, "-m", "twrctl", "sweep-angel", str(LQR)],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert "No such command 'sweep-angel'. Did you mean 'sweep-angle'?" in r.stderr
