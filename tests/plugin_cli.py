"""The real command line with plugin modules named in the environment (the third plant's
and the third controller kind's tests): ``TWRCTL_PLANTS`` and ``TWRCTL_CONTROLLERS`` set
to what the test names, and nothing else inherited for them."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import twrctl
from twrctl.api import contract

ROOT = Path(twrctl.__file__).resolve().parents[1]  # the twrctl the tests import


def run(cwd: Path, *args: str, plants: str | None = None, controllers: str | None = None):
    """``python -m twrctl ARGS`` in ``cwd`` with these plugin modules (None: none)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    for var, value in (("TWRCTL_PLANTS", plants), ("TWRCTL_CONTROLLERS", controllers)):
        env.pop(var, None)
        if value is not None:
            env[var] = value
    return subprocess.run([sys.executable, "-m", "twrctl", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=900)


def run_json(cwd: Path, *args: str, **plugins) -> dict:
    """The command's ``--json`` line, checked against the contract (the plant's own
    units name its keys, peak_u_N_m, as documented)."""
    r = run(cwd, *args, "--json", **plugins)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout.strip().splitlines()[-1])
    contract.validate(doc)
    return doc
