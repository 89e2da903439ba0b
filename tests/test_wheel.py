"""The wheel a user installs: built from this checkout, installed into a fresh virtual
environment (no system site-packages, no editable link, none of the test or dask
extras), then README's quick start run from an empty folder.

The environment gets its dependencies from pip's usual sources (the index, through
pip's cache after the first run); with ``TWRCTL_WHEELHOUSE=DIR`` (a folder of wheels,
e.g. ``pip download -d DIR .``) it installs offline from there. The wheel is built here
without build isolation, from a copy of the checkout (the worktree gets no build/).
"""
from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

import twrctl

ROOT = Path(__file__).resolve().parents[1]
#: what the copy of the checkout leaves out (environments, outputs, caches)
IGNORE = shutil.ignore_patterns(".git", ".venv*", "results", "build", "dist", "*.egg-info",
                                "__pycache__", "_build", ".pytest_cache", "docs")


def quick_start() -> list[str]:
    """The shell lines of README's quick start (its ``sh`` block), comments dropped."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("\n## Quick start\n", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```sh\n(.*?)```", section, re.S).group(1)
    return [ln.split(" #")[0].strip() for ln in block.splitlines() if ln.strip()]


def test_the_quick_start_installs_the_wheel_and_no_extras():
    lines = quick_start()
    installs = [ln for ln in lines if "pip install" in ln]
    assert installs and not any("[" in ln for ln in installs), installs  # no extras
    runs = [ln for ln in lines if ln.startswith("twrctl ")]
    assert any("example:" in ln for ln in runs), "the quick start names a packaged example"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src") / "twrctl"
    shutil.copytree(ROOT, src, ignore=IGNORE)
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps",
                    "--no-build-isolation", "-w", str(out), str(src)], check=True,
                   capture_output=True, text=True, timeout=300)
    (whl,) = out.glob("twrctl-*.whl")
    return whl


def test_the_wheel_ships_examples_types_and_licence(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "twrctl/py.typed" in names
    for folder in ("scenarios", "studies"):  # every example file of the checkout
        for f in (ROOT / folder).rglob("*.yaml"):
            assert f"twrctl/examples/{f.relative_to(ROOT).as_posix()}" in names, f
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    meta = zipfile.ZipFile(wheel).read(f"twrctl-{twrctl.__version__}.dist-info/METADATA")
    assert b"License-Expression: MIT" in meta
    assert f"Version: {twrctl.__version__}".encode() in meta


def test_the_quick_start_from_an_empty_folder(wheel, tmp_path):
    env = tmp_path / "env"
    venv.EnvBuilder(with_pip=True, system_site_packages=False).create(env)
    pip = [str(env / "bin" / "python"), "-m", "pip", "install", "-q"]
    house = os.environ.get("TWRCTL_WHEELHOUSE")
    if house:
        pip += ["--no-index", "--find-links", house]
    r = subprocess.run([*pip, str(wheel)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    # the environment has twrctl's own dependencies only: no extras came with it
    listed = subprocess.run([str(env / "bin" / "python"), "-m", "pip", "list"],
                            capture_output=True, text=True).stdout.lower()
    assert "pytest" not in listed and "dask" not in listed and "twrctl" in listed

    empty = tmp_path / "empty"
    empty.mkdir()
    envvars = {**os.environ, "PATH": f"{env / 'bin'}{os.pathsep}{os.environ['PATH']}",
               "NO_COLOR": "1"}
    envvars.pop("PYTHONPATH", None)
    envvars.pop("VIRTUAL_ENV", None)
    outputs = []
    for ln in (ln for ln in quick_start() if ln.startswith("twrctl ")):
        r = subprocess.run(shlex.split(ln), cwd=empty, env=envvars, capture_output=True,
                           text=True, timeout=600)
        assert r.returncode == 0, (ln, r.stdout[-2000:], r.stderr[-2000:])
        outputs.append(r.stdout)
    # the installed package runs from its own files, not this checkout
    where = subprocess.run(["twrctl", "examples"], cwd=empty, env=envvars,
                           capture_output=True, text=True)
    assert str(env) in where.stderr and str(ROOT) not in where.stderr, where.stderr
    assert "example:thesis/twr-ev3-freezing-A " in where.stdout
    # the main job's answer, the thesis's 87.2 deg
    assert any("maximum stabilisable initial pitch: 87.2 deg" in o for o in outputs), outputs
    # examples copy: the README's file paths then work in that folder too
    r = subprocess.run(["twrctl", "examples", "copy", "."], cwd=empty, env=envvars,
                       capture_output=True, text=True)
    assert r.returncode == 0 and (empty / "scenarios/thesis/twr-ev3-lqr.yaml").is_file()
    r = subprocess.run(["twrctl", "design", "scenarios/thesis/twr-ev3-lqr.yaml", "--json"],
                       cwd=empty, env=envvars, capture_output=True, text=True)
    assert r.returncode == 0 and '"K_si"' in r.stdout, r.stderr
