"""No worker outlives the command (issue 26, class 5), by listing the process tree.

Each case starts a real ``twrctl`` in a session of its own (``start_new_session``),
waits until it has worker processes, ends it (SIGTERM, SIGINT or SIGHUP to the
process group as a terminal or a job control would, the same to the parent alone, or
SIGKILL to the parent, which nothing can handle), and then lists every process of
that session: none may be left. The sweep's, the study's and the region of
attraction's process pools and the local Dask cluster are each tried.

Proof that the listing catches an orphan: ``test_listing_sees_an_orphan`` leaves one
on purpose (a child that ignores the parent's death) and the listing finds it.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from badinput_corpus import BASE, ROOT, STUDY_BASE

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")


def _stat(pid: int) -> tuple[int, int] | None:
    """(parent pid, session id) of a process, None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    if fields[0] == "Z":  # a zombie has ended (its parent has not reaped it yet)
        return None
    return int(fields[1]), int(fields[3])


def session(sid: int) -> list[int]:
    """Every live process of session ``sid``."""
    out = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            st = _stat(int(name))
            if st is not None and st[1] == sid:
                out.append(int(name))
    return out


def descendants(pid: int) -> list[int]:
    kids: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            st = _stat(int(name))
            if st is not None:
                kids.setdefault(st[0], []).append(int(name))
    out, todo = [], [pid]
    while todo:
        for k in kids.get(todo.pop(), []):
            out.append(k)
            todo.append(k)
    return out


def start(*args, cwd: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    # stderr to a file, not a pipe: waiting for a pipe's end would wait for every process
    # holding it, an orphan too (which would then not be seen)
    with open(cwd / "stderr.txt", "w") as err:
        return subprocess.Popen([sys.executable, "-m", "twrctl", *map(str, args)], cwd=cwd,
                                env=env, stdout=subprocess.DEVNULL, stderr=err,
                                start_new_session=True, preexec_fn=_hangup_default)


def _hangup_default() -> None:
    """SIGHUP as a terminal's command gets it: a suite run under nohup (SIG_IGN, inherited)
    would otherwise start commands that ignore it, as twrctl rightly keeps nohup's choice."""
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


def wait_for_workers(p: subprocess.Popen, n: int = 1, timeout: float = 240.0) -> None:
    t0 = time.monotonic()
    while len(descendants(p.pid)) < n:
        if p.poll() is not None:
            raise AssertionError(f"ended before its workers started (exit {p.returncode})")
        if time.monotonic() - t0 > timeout:
            raise AssertionError("no worker processes appeared")
        time.sleep(0.05)
    time.sleep(1.0)  # the workers at work (not only forked)


def end_and_list(p: subprocess.Popen, how: str) -> list[int]:
    """End the command ``how`` and return the processes of its session left after it."""
    sid = p.pid  # a session leader's pid is its session id
    sig = {"TERM": signal.SIGTERM, "INT": signal.SIGINT, "HUP": signal.SIGHUP,
           "KILL": signal.SIGKILL}[how.split()[0]]
    if how.endswith("group"):
        os.killpg(p.pid, sig)
    else:
        p.send_signal(sig)
    try:
        p.wait(timeout=120)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
        raise AssertionError(f"{how}: the command did not end") from None
    left = session(sid)
    t0 = time.monotonic()
    while left and time.monotonic() - t0 < 10.0:  # the kernel delivers, a worker exits
        time.sleep(0.1)
        left = session(sid)
    for pid in left:  # never leave them to the machine
        with_suppressed(os.kill, pid, signal.SIGKILL)
    return left


def with_suppressed(fn, *args):
    try:
        fn(*args)
    except OSError:
        pass


def sweep(tmp: Path) -> subprocess.Popen:
    return start("sweep-angle", BASE, "-j", "2", "-o", tmp / "s.json",
                 "--set", "controller.solver=scipy", "--set", "simulation.duration=3",
                 cwd=tmp)


def _study_file(tmp: Path) -> Path:
    sp = tmp / "study.yaml"
    sp.write_text(json.dumps({
        "name": "workers", "base": str(STUDY_BASE),
        # freezing control with scipy's CARE at every step: seconds a run, so the study is
        # still at work when the signal comes (an LQR study ended first on a quiet machine)
        "set": {"controller.kind": "freezing", "simulation.duration": 3,
                "controller.solver": "scipy"},
        "compute": {"kind": "max_angle", "coarse_step": 5},
        "axes": [{"path": "saturation.vmax", "values": [6, 7, 8.3, 9, 10, 11, 12, 14]}]}))
    return sp


def study(tmp: Path, *extra) -> subprocess.Popen:
    return start("study", _study_file(tmp), "-j", "2", "--cache", tmp / "c", "-o",
                 tmp / "o", *extra, cwd=tmp)


def roa(tmp: Path) -> subprocess.Popen:
    return start("roa", BASE, "--pitch", "-30:30:13n", "--rate", "-100:100:9n", "-j", "2",
                 "--set", "controller.solver=scipy", "--cache", tmp / "c",
                 "-o", tmp / "r.h5", cwd=tmp)


CASES = [("sweep", sweep, "TERM group"), ("sweep", sweep, "INT group"),
         ("sweep", sweep, "HUP group"), ("sweep", sweep, "TERM"), ("sweep", sweep, "KILL"),
         ("study", study, "TERM group"), ("study", study, "HUP"), ("study", study, "KILL"),
         ("roa", roa, "INT group"), ("roa", roa, "KILL")]


@pytest.mark.parametrize("what,make,how", CASES, ids=[f"{w}-{h.replace(' ', '-')}"
                                                      for w, _, h in CASES])
def test_no_worker_outlives_the_command(tmp_path, what, make, how):
    p = make(tmp_path)
    wait_for_workers(p)
    left = end_and_list(p, how)
    assert not left, f"{what}, {how}: processes {left} outlived the command"
    if how != "KILL":
        assert p.returncode in (130, 143, 129), p.returncode


@pytest.mark.parametrize("how", ["TERM group", "INT", "KILL"])
def test_no_dask_worker_outlives_the_command(tmp_path, how):
    pytest.importorskip("distributed")
    p = study(tmp_path, "--executor", "dask")
    wait_for_workers(p, n=2)
    left = end_and_list(p, how)
    assert not left, f"dask study, {how}: processes {left} outlived the command"


def test_listing_sees_an_orphan(tmp_path):
    """The check above can fail: a child that outlives its parent is listed."""
    code = ("import os, subprocess, sys, time\n"
            "subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])\n"
            "time.sleep(60)\n")
    p = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    wait_for_workers(p)
    left = end_and_list(p, "KILL")
    assert len(left) == 1
