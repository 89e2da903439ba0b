"""Ctrl-C and SIGTERM at any moment: exit 130 / 143, no traceback, the target absent or
whole, no temporary file left; a SIGKILL's leftovers removed by the next run."""
from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import h5py
import pytest

from badinput_corpus import handlers_installed, spawn, temporaries, wait_for

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "scenarios" / "thesis" / "twr-ev3-freezing-A.yaml"
CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}


def finish(p, sig) -> str:
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == CODES[sig], err
    assert "Traceback" not in err and "Exception ignored" not in err, err
    return err


SCRIPT = Path(sys.executable).parent / "twrctl"


@pytest.mark.parametrize("sig, how", [(signal.SIGINT, "-m"), (signal.SIGTERM, "-m"),
                                      (signal.SIGINT, "script")])
def test_signal_during_start_up_imports(tmp_path, sig, how):
    """``python -m twrctl``, and the console script (whatever entry point it was made
    from; it runs this worktree's code through PYTHONPATH)."""
    import os
    import subprocess

    out = tmp_path / "t.h5"
    if how == "-m":
        p = spawn("simulate", BASE, "-o", out)
    elif not SCRIPT.exists():
        pytest.skip("no twrctl console script next to this Python")
    else:
        p = subprocess.Popen([str(SCRIPT), "simulate", str(BASE), "-o", str(out)],
                             env=dict(os.environ, PYTHONPATH=str(ROOT)),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for(lambda: handlers_installed(p.pid) or p.poll() is not None, what="start-up")
    err = finish(p, sig)  # lands in the imports (or at the latest in the run)
    assert "no output was written" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_during_the_hdf5_write_keeps_the_old_file(tmp_path, sig):
    out = tmp_path / "t.h5"
    old = spawn("simulate", BASE, "-o", out, "--set", "simulation.duration=1.5")
    assert old.wait(timeout=300) == 0, old.stderr.read()
    before = out.read_bytes()
    p = spawn("simulate", BASE, "-o", out, "--set", "simulation.duration=40")
    wait_for(lambda: temporaries(tmp_path) or p.poll() is not None, what="the temporary file")
    assert p.poll() is None, "the write ended before the signal"
    err = finish(p, sig)
    assert "no output was written" in err
    assert out.read_bytes() == before  # whole: the previous file, untouched
    assert temporaries(tmp_path) == []


def test_sigkill_leftovers_are_removed_by_the_next_run(tmp_path):
    out = tmp_path / "t.h5"
    p = spawn("simulate", BASE, "-o", out, "--set", "simulation.duration=40")
    wait_for(lambda: temporaries(tmp_path) or p.poll() is not None, what="the temporary file")
    p.kill()
    p.wait()
    left = temporaries(tmp_path)
    assert left and not out.exists()
    q = spawn("simulate", BASE, "-o", out, "--set", "simulation.duration=1.5")
    assert q.wait(timeout=300) == 0, q.stderr.read()
    assert temporaries(tmp_path) == []
    with h5py.File(out) as h5:
        assert h5["time"].shape[0] == 15001


def _children(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return []


def _cpu_s(pid: str) -> float:
    """User + system CPU seconds of a process (0 when it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_sigterm_during_a_parallel_sweep_keeps_the_verdicts(tmp_path):
    out = tmp_path / "s.json"
    p = spawn("sweep-angle", BASE, "-j", "2", "-o", out, "--set",
              "controller.solver=scipy", "--set", "simulation.duration=3")
    wait_for(lambda: handlers_installed(p.pid), what="start-up")
    # inside the sweep: a worker of its pool is running a task (the workers start with
    # the command and import for about a second of CPU time; a run of the scipy path
    # costs seconds), then a moment into the runs
    wait_for(lambda: any(_cpu_s(c) > 2.0 for c in _children(p.pid)), timeout=300,
             what="a run in the sweep's pool")
    time.sleep(0.5)
    err = finish(p, signal.SIGTERM)
    assert "terminated (SIGTERM): these outputs were written completely" in err
    data = json.loads(out.read_text())
    assert data["interrupted"] is True
    assert temporaries(tmp_path) == []


def test_study_interrupted_while_writing_says_which_outputs_exist(tmp_path, monkeypatch):
    """The interrupt lands while the picture (the last output) is drawn."""
    from typer.testing import CliRunner

    import badinput_corpus as bc
    from twrctl.analysis.study import report
    from twrctl.cli.main import app

    def interrupted_plot(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "plot", interrupted_plot)
    import yaml
    spec = {"name": "int", "base": str(bc.STUDY_BASE),
            "set": {"controller.kind": "lqr", "simulation.duration": 1.5},
            "compute": {"kind": "simulate", "value": "peak_pitch_deg"},
            "axes": [{"path": "saturation.vmax", "values": [8.3]}]}
    sp = tmp_path / "s.yaml"
    sp.write_text(yaml.safe_dump(spec))
    r = CliRunner().invoke(app, ["study", str(sp), "-o", str(tmp_path / "o"), "--cache",
                                 str(tmp_path / "c")])
    assert r.exit_code == 130
    written = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("o."))
    assert written == ["o.csv", "o.h5", "o.md"]
    line = r.stderr.strip().splitlines()[-1]
    for name in written:
        assert name in line
    assert "o.png" not in line and "nothing else was written" in line


def test_library_write_holds_a_signal_then_raises_keeping_the_old_file(tmp_path):
    import os

    from twrctl.io.guard.atomic import atomic_path, write_text

    target = tmp_path / "f.txt"
    target.write_text("old")
    seen = []
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(target) as tmp:
            tmp.write_text("new")
            os.kill(os.getpid(), signal.SIGINT)
            seen.append("the block ran to its end")
    assert seen and target.read_text() == "old"
    assert temporaries(tmp_path) == []
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    write_text(target, "later")  # the process goes on writing normally
    assert target.read_text() == "later"

