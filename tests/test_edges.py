"""The machine's faults and the process's edges (issue 26), with real processes.

- a full disk (a small tmpfs mounted here, as root) and a file-size limit (RLIMIT_FSIZE,
  ``ulimit -f``) for every writer: one line naming the target and the cause, exit 1,
  no traceback, no crash, no temporary file, a previous output unchanged;
- closed, non-UTF-8 and broken standard streams: the work is done or refused exactly
  as with open streams, the exit status says which, never a traceback;
- usage mistakes of the real command line (a number option given ``on``): one line.

Broken copies (see the report of issue 26): writing HDF5 through the library to disk
again (``h5py.File(tmp, "w")`` in :func:`twrctl.io.hdf5.common.h5_output`) makes the
HDF5 cases crash (exit 139, the ~100-line HDF5 stack); :func:`twrctl.cli.streams.make_safe`
emptied makes the closed-stream cases fail.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

import badinput_corpus as bc

WRITERS = ["HDF5 trace (simulate)", "JSON (sweep-angle)", "PNG (sweep-angle --figure)",
           "CSV (lut -f csv)", "HDF5 table (lut -f h5)", "PNG (plot)", "MAT (export)",
           "JSON (design -o)", "HDF5 map (controllability-map)",
           "HDF5 region (roa) and its cache", "study cache and outputs (study)"]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    w = tmp_path_factory.mktemp("edges")
    bc.write_fault_cases(w)  # its inputs
    return w


def _case(work: Path, writer: str, folder: Path):
    argv, keep = bc.write_fault_cases(work)[writer]
    args, before = bc.aim_write_case(argv, keep, folder)
    return args, keep, before


@pytest.mark.parametrize("writer", WRITERS)
def test_file_size_limit_is_one_line(work, tmp_path, writer):
    folder = tmp_path / "out"
    folder.mkdir()
    args, keep, before = _case(work, writer, folder)
    code, err = bc.run_cli(args, cwd=work, fsize=600)
    why = bc.judge_write_fault(code, err, folder, keep, before)
    assert why is None, f"{writer}: {why}"


@pytest.fixture
def full_disk(tmp_path):
    """A 256 KiB tmpfs (root only), to be filled by the test."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root (the file-size limit cases still run)")
    mnt = tmp_path / "tmpfs"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)],
                       capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode()[:100]}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)])


@pytest.mark.parametrize("writer", WRITERS)
def test_full_disk_is_one_line(work, full_disk, writer):
    args, keep, before = _case(work, writer, full_disk)
    bc.fill(full_disk)
    code, err = bc.run_cli(args, cwd=work)
    (full_disk / "filler").unlink()
    why = bc.judge_write_fault(code, err, full_disk, keep, before)
    assert why is None, f"{writer}: {why}"


NEARLY = ["HDF5 trace (simulate)", "HDF5 table (lut -f h5)", "CSV (lut -f csv)", "PNG (plot)"]


@pytest.mark.parametrize("writer", NEARLY)
def test_nearly_full_disk_is_one_line(work, full_disk, writer):
    """The disk fills part-way through the write (the case that crashed HDF5: exit 139)."""
    args, keep, before = _case(work, writer, full_disk)
    bc.fill(full_disk, leave=24 * 1024)
    code, err = bc.run_cli(args, cwd=work)
    (full_disk / "filler").unlink()
    why = bc.judge_write_fault(code, err, full_disk, keep, before)
    assert why is None, f"{writer}: {why}"


def test_a_full_disk_keeps_every_cached_cell(work, tmp_path):
    """The study cache under a full disk is not 'damaged': not moved aside, its cells kept."""
    cache = tmp_path / "c"
    args = ["study", work / "fault-study.yaml", "-j", "1", "--cache", cache,
            "-o", tmp_path / "st"]
    code, err = bc.run_cli(args, cwd=work)
    assert code == 0, err
    cells = _cells(cache)
    assert cells == 2
    code, err = bc.run_cli([*args[:-1], tmp_path / "st2"], cwd=work, fsize=0)
    assert code == 1 and "damaged" not in err and "Traceback" not in err, err
    assert not [p for p in cache.iterdir() if "damaged" in p.name]
    assert _cells(cache) == cells
    code, err = bc.run_cli(args, cwd=work)
    assert code == 0 and "0 cells computed" in err + _stdout(args, work), err


def _cells(cache: Path) -> int:
    import sqlite3

    con = sqlite3.connect(cache / "cells.sqlite")
    try:
        return con.execute("SELECT COUNT(*) FROM cells").fetchone()[0]
    finally:
        con.close()


def _stdout(args, cwd) -> str:
    env = dict(os.environ, PYTHONPATH=str(bc.ROOT))
    r = subprocess.run([sys.executable, "-m", "twrctl", *map(str, args)], cwd=cwd, env=env,
                       capture_output=True, text=True, timeout=600)
    return r.stdout


# ------------------------------------------------------------------ streams

def _trace_ok(p: Path) -> bool:
    with h5py.File(p, "r") as h5:
        return "states" in h5 and len(h5["time"]) > 10


@pytest.mark.parametrize("closed", ["stdout", "stderr", "stdin", "all"])
@pytest.mark.parametrize("as_json", [False, True])
def test_closed_streams_change_nothing(tmp_path, closed, as_json):
    out = tmp_path / "t.h5"
    streams = {k: "closed" for k in (("stdin", "stdout", "stderr") if closed == "all"
                                     else (closed,))}
    code, err = bc.run_cli(["simulate", bc.BASE, "-o", out, *bc.FAST,
                            *(["--json"] if as_json else [])], cwd=tmp_path, **streams)
    assert code == 0 and "Traceback" not in err, err
    assert _trace_ok(out)
    # a refusal is still a refusal (and writes nothing)
    code, err = bc.run_cli(["simulate", bc.BASE, "-o", tmp_path / "u.h5", "--set",
                            "simulation.dt=on"], cwd=tmp_path, **streams)
    assert code == 2 and "Traceback" not in err
    assert not (tmp_path / "u.h5").exists()


def test_closed_stdout_sweep_json_is_written(tmp_path):
    code, err = bc.run_cli(["sweep-angle", bc.BASE, "-o", tmp_path / "s.json", "--json",
                            "--coarse-step", "15", "--tol", "10", *bc.FAST],
                           cwd=tmp_path, stdout="closed")
    assert code == 0 and "Traceback" not in err, err
    assert json.loads((tmp_path / "s.json").read_text())["trials"]


@pytest.mark.parametrize("command", ["table", "json", "sweep", "refused"])
def test_ascii_streams_and_a_greek_name(tmp_path, command):
    name = "θ-Ünïcode — run"
    sets = ["--set", f"name={name}", *bc.FAST]
    args = {"table": ["simulate", bc.BASE, "-o", tmp_path / "t.h5", *sets],
            "json": ["simulate", bc.BASE, "-o", tmp_path / "t.h5", "--json", *sets],
            "sweep": ["sweep-angle", bc.BASE, "-o", tmp_path / "s.json", "--coarse-step",
                      "15", "--tol", "10", *sets],
            "refused": ["simulate", tmp_path / "café-θ.yaml", "-o", tmp_path / "t.h5"]}
    r = subprocess.run([sys.executable, "-m", "twrctl", *map(str, args[command])],
                       cwd=tmp_path, capture_output=True,
                       env=dict(os.environ, PYTHONPATH=str(bc.ROOT), PYTHONIOENCODING="ascii"),
                       timeout=600)
    err = r.stderr.decode("ascii", "replace")
    assert b"Traceback" not in r.stderr, err
    assert r.returncode == (2 if command == "refused" else 0), err
    if command == "refused":
        assert err.count("\n") == 1 and "caf" in err
    else:
        assert r.stdout.decode("ascii")  # written, and ASCII


def _closed_pipe():
    r, w = os.pipe()
    os.close(r)  # the reader is gone before anything is written
    return w


@pytest.mark.parametrize("what", ["schema", "sweep", "sweep --json", "refused"])
def test_a_closed_pipe_ends_quietly(tmp_path, what):
    args = {"schema": ["schema", "simulate"],
            "sweep": ["sweep-angle", bc.BASE, "-o", tmp_path / "s.json", "--coarse-step",
                      "15", "--tol", "10", *bc.FAST],
            "refused": ["simulate", bc.BASE, "--set", "simulation.dt=on", "-o",
                        tmp_path / "u.h5"]}
    args["sweep --json"] = args["sweep"] + ["--json"]
    w = _closed_pipe()
    try:
        if what == "refused":  # the error line itself meets the closed pipe
            code, err = bc.run_cli(args[what], cwd=tmp_path, stderr=w)
        else:
            code, err = bc.run_cli(args[what], cwd=tmp_path, stdout=w)
    finally:
        os.close(w)
    assert "Traceback" not in err and "Broken pipe" not in err, err
    if what == "refused":
        assert code == 2
    else:
        assert code == 141 and not err.strip(), (code, err)
    if what.startswith("sweep"):  # the work was done before anything was printed
        assert json.loads((tmp_path / "s.json").read_text())["trials"]


@pytest.mark.parametrize("args", [["sweep-angle", str(bc.BASE), "--lo", "on"],
                                  ["sweep-angle", str(bc.BASE), "--tol", "1:30"],
                                  ["deploy", "ev3", "status", "--port", "ssh"],
                                  ["simulate", str(bc.BASE), "--record-every", "true"]])
def test_usage_mistakes_are_one_line(tmp_path, args):
    code, err = bc.run_cli(args, cwd=tmp_path)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error:"), err
