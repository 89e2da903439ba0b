"""The numba and typer internals twrctl patches: with versions or shapes other than the
tested ones the patches step aside and the commands still work (typer's and numba's own
paths), rather than crashing."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numba
import pytest

from twrctl import jit

ROOT = Path(__file__).resolve().parents[1]

#: a typer whose coercion layer has another shape: RuntimeParam takes other fields
BROKEN_TYPER = """
import sys
import twrctl.cli.coercion as c
class Moved:
    def __init__(self, *, something_else):
        pass
c.Deferred = Moved
from twrctl.cli.app import run_app
sys.exit(run_app(sys.argv[1:]))
"""


def run(code: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)


def test_commands_run_with_typers_own_coercion_when_its_layer_moved():
    sc = "scenarios/thesis/twr-ev3-lqr.yaml"
    r = run(BROKEN_TYPER, "design", sc, "--at", "pitch=10,rate=20", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["at"] == {"pitch_deg": 10.0, "pitch_rate_deg_s": 20.0}
    # typer's own checks still refuse a value of the wrong type, in one line
    r = run(BROKEN_TYPER, "sweep-angle", sc, "--lo", "abc")
    assert r.returncode == 2 and r.stderr.startswith("error:") and "Traceback" not in r.stderr
    from twrctl.cli import coercion

    if coercion.RuntimeParam is None:  # pragma: no cover - a typer without the layer
        pytest.skip("this typer has no coercion layer to defer")


def test_the_numba_fast_load_is_off_for_an_untested_numba(monkeypatch):
    monkeypatch.delenv(jit.ENV, raising=False)
    assert jit.wanted() == (jit.version() in jit.TESTED)
    monkeypatch.setattr(numba, "__version__", "0.99.0")
    assert jit.version() == (0, 99) and not jit.wanted()
    monkeypatch.setenv(jit.ENV, "1")
    assert jit.wanted()


def test_a_run_with_numbas_standard_load_is_the_same():
    """TWRCTL_NUMBA_FAST_LOAD=0: what an untested numba gets; the same numbers."""
    code = ("import json, twrctl; s = twrctl.simulate('scenarios/thesis/twr-ev3-lqr.yaml',"
            " duration=2); print(json.dumps([s.x[:, -1].tolist(), twrctl.jit.FAST]))")
    import os

    out = {}
    for flag in ("0", "1"):
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           cwd=ROOT, timeout=300, env={**os.environ, jit.ENV: flag})
        assert r.returncode == 0, r.stderr
        out[flag] = json.loads(r.stdout)
    assert out["0"][1] is False and out["1"][1] is True
    assert out["0"][0] == out["1"][0]
