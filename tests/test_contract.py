"""The --json contract: every command's document validates against its model, every
numeric key names its unit, grids are {lo, hi, step}; the docs document every key;
and the command line's shared vocabulary (choices, completion, --quiet, ETA, aliases)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from twrctl.api import contract
from twrctl.cli.main import app

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "scenarios" / "thesis"
ROBOT_A = ROOT / "scenarios" / "robot" / "twr-ev3-freezing-A.yaml"
BASE = ROOT / "studies" / "bases" / "twr-ev3.yaml"
runner = CliRunner()


def _strict(text: str) -> dict:
    def no_nan(c):
        raise ValueError(f"non-JSON constant {c}")
    return json.loads(text, parse_constant=no_nan)


def _study(tmp_path: Path) -> Path:
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump({
        "name": "contract study", "base": str(BASE),
        "set": {"controller.kind": "lqr", "simulation.duration": 2, "initial.pitch": 5},
        "compute": {"kind": "simulate", "value": "peak_u_V"},
        "axes": [{"name": "supply", "path": "saturation.vmax", "values": [8.3, 12],
                  "unit": "V"}],
        "reference": {"unit": "V", "cells": [{"at": {"supply": "8.3"}, "value": 1.0}]}}))
    return p


def _commands(tmp: Path):
    sim = ["simulate", THESIS / "cartpole-lqr.yaml", "-o", tmp / "c.h5",
           "--set", "simulation.duration=2", "--set", "simulation.record_every=50"]
    return {
        "simulate": sim,
        "simulate soft": ["simulate", THESIS / "twr-ev3-freezing-A-soft-8v3.yaml", "-o",
                          tmp / "s.h5", "--set", "simulation.duration=2", "--set",
                          "initial.pitch=5", "--set", "simulation.record_every=50"],
        "sweep-angle": ["sweep-angle", THESIS / "cartpole-lqr.yaml", "--lo", "41", "--hi",
                        "44", "--tol", "0.5", "--coarse-step", "1", "-j", "1", "-o",
                        tmp / "sw.json", "--figure", tmp / "sw.svg"],
        "controllability-map": ["controllability-map", THESIS / "twr-ev3-freezing-A.yaml",
                                "--x3", "-90:90:10", "--x4=-1e5:1e5:11n", "--simulate",
                                "--set", "simulation.duration=2", "-o", tmp / "m.h5"],
        "lut": ["lut", ROBOT_A, "-o", tmp / "k.json"],
        "study": ["study", _study(tmp), "-o", tmp / "st.h5", "-j", "1", "--no-cache"],
        "study --dry-run": ["study", _study(tmp), "--dry-run", "--no-cache"],
        "roa": ["roa", THESIS / "twr-ev3-lqr-hard-8v3.yaml", "--pitch", "0:30:30", "--rate",
                "0:0:1", "--set", "simulation.duration=3", "-j", "1", "--no-cache",
                "-o", tmp / "r.h5"],
        "design": ["design", THESIS / "twr-ev3-freezing-A.yaml", "--at", "pitch=10,rate=30"],
        "export": ["export", tmp / "c.h5", "-o", tmp / "c.mat"],
        "deploy ev3": ["deploy", "ev3", "push", ROBOT_A, "--dry-run"],
    }


@pytest.fixture(scope="module")
def documents(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("contract")
    docs = {}
    for name, args in _commands(tmp).items():  # in order: export reads simulate's trace
        r = runner.invoke(app, [str(a) for a in args] + ["--json"])
        assert r.exit_code == 0, (name, r.output)
        lines = r.stdout.strip().splitlines()
        assert len(lines) == 1, (name, r.stdout)  # stdout is the document, nothing else
        docs[name] = _strict(lines[0])
    return docs


#: models whose document needs more than a file here, and where it is validated
ELSEWHERE = {"replay": "a run log: test_cli_api_json.test_replay_json_is_the_replay_serialised"}


def test_every_command_has_a_model_and_a_document(documents):
    assert {d["command"] for d in documents.values()} == set(contract.MODELS) - set(ELSEWHERE)


@pytest.mark.parametrize("name", ["simulate", "simulate soft", "sweep-angle",
                                  "controllability-map", "lut", "study", "study --dry-run",
                                  "roa", "design", "export", "deploy ev3"])
def test_document_validates_against_its_model(documents, name):
    doc = documents[name]
    assert doc["schema_version"] == contract.SCHEMA_VERSION == 1
    contract.validate(doc)  # extra keys are refused: every key is documented
    bad = dict(doc, schema_version=2)
    with pytest.raises(ValueError):
        contract.validate(bad)


def test_documents_carry_units_and_one_grid_format(documents):
    sim, soft = documents["simulate"], documents["simulate soft"]
    assert "peak_position_m" in sim and "peak_u_N" in sim and "peak_u_cmd_N" in sim
    assert "peak_u_V" in soft and "peak_u_cmd_V_s" in soft and "peak_x6_V" in soft
    grids = [documents["lut"]["grid"], documents["controllability-map"]["grid"],
             documents["roa"]["grid"]]
    for g in grids:
        for key, axis in g.items():
            assert set(axis) == {"lo", "hi", "step"}, key
            assert key.endswith(("_deg", "_deg_s", "_V")), key
    assert documents["roa"]["grid"]["pitch_deg"] == {"lo": 0, "hi": 30, "step": 30}
    assert documents["controllability-map"]["grid"]["x3_deg"]["step"] == 10
    lut_file = json.loads((Path(documents["lut"]["output"])).read_text())
    assert lut_file["grid"] == documents["lut"]["grid"]  # the table file's own format
    sweep_file = _strict(Path(documents["sweep-angle"]["output"]).read_text())
    assert sweep_file == documents["sweep-angle"]  # the file is the same document
    assert Path(documents["sweep-angle"]["figure"]).read_bytes()[:5] in (b"<?xml", b"<svg ")
    st = documents["study"]
    assert st["value_units"] == "V" and st["quantity"] == "peak_u_V" and st["compared"] == 1
    assert [r["labels"] for r in st["rows"]] == [{"supply": "8.3"}, {"supply": "12"}]
    assert [Path(st[k]).name for k in ("output", "markdown", "csv", "figure")] == \
        ["st.h5", "st.md", "st.csv", "st.png"]  # -o is the HDF5 file, the rest beside it
    assert st["rows"][0]["value"] == pytest.approx(st["rows"][0]["difference"] + 1.0)
    band = documents["roa"]["maps"][0]["boundary"]
    assert band == [{"rate_deg_s": 0.0, "pitch_lo_deg": 0.0, "pitch_hi_deg": 0.0}]


def _numeric(tp) -> bool:
    if tp in (int, float):
        return True
    return any(_numeric(a) for a in getattr(tp, "__args__", ()) if a is not type(None))


@pytest.mark.parametrize("command", list(contract.MODELS))
def test_every_numeric_key_names_its_unit(command):
    for key, unit, desc, tp in contract.fields(command):
        if not _numeric(tp) or key in ("schema_version",):
            continue
        assert unit is not None, f"{command}: {key} has no unit"
        assert desc, f"{command}: {key} has no description"
        if unit in (contract.DIMENSIONLESS, contract.STUDY_UNIT, "key"):
            continue
        leaf = key.split(".")[-1]
        assert leaf.endswith(contract.UNIT_SUFFIX[unit]), f"{command}: {key} is in {unit}"


def test_the_docs_document_every_key():
    # the user guide's "Working with other tools" page (README's before issue 28)
    page = (ROOT / "docs" / "guide" / "other-tools.md").read_text()
    assert contract.markdown_table() in page
    r = runner.invoke(app, ["schema", "--markdown"])
    assert r.exit_code == 0 and r.stdout == contract.markdown_table()
    r = runner.invoke(app, ["schema", "roa"])
    schema = json.loads(r.stdout)
    assert schema["$id"] == "twrctl/roa/v1" and "grid" in schema["properties"]
    r = runner.invoke(app, ["schema", "nope"])
    assert r.exit_code == 2 and "unknown command" in r.output


# ------------------------------------------------------------------ vocabulary

def _help(*cmd) -> str:
    r = runner.invoke(app, [*cmd, "--help"], terminal_width=200)
    assert r.exit_code == 0
    return r.stdout


@pytest.mark.parametrize("cmd", [["simulate"], ["sweep-angle"], ["controllability-map"],
                                 ["plot"], ["lut"], ["study"], ["roa"], ["design"],
                                 ["export"]])
def test_every_command_speaks_the_same_vocabulary(cmd):
    text = _help(*cmd)
    assert "-o, --output" in text or ("--output" in text and "-o" in text)
    for old in ("--png", "--plot", "--no-png"):
        assert old not in text  # deprecated names are hidden
    if cmd[0] in ("sweep-angle", "controllability-map", "study", "roa"):
        assert "--figure" in text
    if cmd[0] in ("controllability-map", "lut", "roa"):
        assert "LO:HI:STEP|LO:HI:Nn" in text


def test_choices_completion_quiet():
    assert "<local|dask>" in _help("study") and "<local|dask>" in _help("roa")
    assert "<csv|tidy|json|bin|c|mat|h5>" in _help("lut")
    assert "<gains|ekf-row>" in _help("lut")
    top = _help()
    assert "--install-completion" in top and "--quiet" in top and "LO:HI:Nn" in top


@pytest.mark.parametrize("words, cword, want", [
    ("twrctl stu", 1, ["study"]),
    ("twrctl lut x.yaml --format ", 4, ["csv", "tidy", "json", "bin", "c", "mat", "h5"]),
    ("twrctl roa x.yaml --executor ", 4, ["local", "dask"]),
])
def test_shell_completion_completes_commands_and_choices(words, cword, want):
    env = {"_TWRCTL_COMPLETE": "complete_bash", "COMP_WORDS": words, "COMP_CWORD": str(cword)}
    r = runner.invoke(app, [], env=env, prog_name="twrctl")
    assert r.exit_code == 0 and r.stdout.split() == want


def test_study_output_is_its_hdf5_file(tmp_path):
    r = runner.invoke(app, ["study", str(_study(tmp_path)), "-o", str(tmp_path / "t.csv")])
    assert r.exit_code == 2 and "-o is the study's HDF5 file" in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.yaml"]


def test_unknown_executor_is_refused_before_any_work(tmp_path):
    r = runner.invoke(app, ["study", str(_study(tmp_path)), "--executor", "foo", "--dry-run"])
    assert r.exit_code == 2 and "'foo' is not one of 'local'," in r.output


def test_deprecated_alias_warns_and_quiet_silences_it(tmp_path):
    args = ["controllability-map", str(THESIS / "cartpole-lqr.yaml"), "--x3", "-90:90:30",
            "--x4=-1e7:1e7:3n", "-o", str(tmp_path / "m.h5"), "--png", str(tmp_path / "a.pdf")]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "--png is deprecated, use --figure" in r.stderr
    assert (tmp_path / "a.pdf").read_bytes()[:5] == b"%PDF-"
    r = runner.invoke(app, ["--quiet"] + args)
    assert r.exit_code == 0 and r.stderr == ""
    r = runner.invoke(app, args[:-2] + ["--figure", str(tmp_path / "b.png"), "--png",
                                        str(tmp_path / "c.png")])
    assert r.exit_code == 2 and "give one of them" in r.output


def test_every_progress_bar_shows_the_remaining_time():
    from rich.progress import TimeRemainingColumn

    from twrctl.cli.options import progress

    bar = progress("x", disable=False)  # built, not started: shows nothing here
    assert any(isinstance(c, TimeRemainingColumn) for c in bar.columns)
    import inspect

    from twrctl.cli import main, maps_cmd, study_cmd
    for mod in (main, maps_cmd, study_cmd):  # no command builds its own bar
        assert "Progress(" not in inspect.getsource(mod)
