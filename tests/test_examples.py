"""``twrctl examples``, ``example:NAME`` on any command and in the API, and the global
``-q`` given after the subcommand."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

import twrctl
from twrctl.cli.app import command_line
from twrctl.cli.main import app
from twrctl.io.schema import examples
from twrctl.io.guard.messages import InputError

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()


def test_every_example_is_listed_once_with_its_kind_and_title():
    r = runner.invoke(app, ["examples"])
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    files = sorted(p for f in ("scenarios", "studies") for p in (ROOT / f).rglob("*.yaml"))
    bases = [p for p in files if "bases" in p.parts]
    assert len(lines) == len(files) - len(bases)  # a study's base is no example to run
    first = {ln.split()[0]: ln for ln in lines}
    assert first["example:thesis/twr-ev3-freezing-A"].split()[1] == "scenario"
    assert "Table 6.5" in first["example:table-6-5"] and first["example:table-6-5"].split()[1] == "study"
    assert first["example:roa/ev3-lqr"].split()[1] == "scenario"


@pytest.mark.parametrize("name, path", [
    ("example:thesis/twr-ev3-freezing-A", "scenarios/thesis/twr-ev3-freezing-A.yaml"),
    ("example:thesis/twr-ev3-freezing-A.yaml", "scenarios/thesis/twr-ev3-freezing-A.yaml"),
    ("example:twr-ev3-lqr-hard-8v3", "scenarios/thesis/twr-ev3-lqr-hard-8v3.yaml"),
    ("example:table-6-5", "studies/table-6-5.yaml"),
    ("example:roa/ev3-lqr", "studies/roa/ev3-lqr.yaml"),
    ("example:scenarios/robot/twr-ev3-lqr", "scenarios/robot/twr-ev3-lqr.yaml"),
])
def test_names_reach_the_files(name, path):
    assert Path(examples.resolve(name)) == ROOT / path


@pytest.mark.parametrize("name, message", [
    ("example:twr-ev3-lqr", "more than one packaged example has that name: give one of "
                            "example:robot/twr-ev3-lqr, example:thesis/twr-ev3-lqr"),
    ("example:thesis/twr-ev3-lq", "no packaged example of that name (did you mean "
                                  "example:thesis/twr-ev3-lqr"),
    ("example:", "no packaged example of that name"),
])
def test_a_bad_name_is_one_line_and_exit_2(name, message):
    r = runner.invoke(app, ["design", name])
    assert r.exit_code == 2
    assert r.output.count("\n") == 1 and message in r.output, r.output
    with pytest.raises(InputError, match="packaged example"):
        twrctl.load_scenario(name)


def test_a_command_and_the_api_take_example_names():
    r = runner.invoke(app, ["design", "example:thesis/twr-ev3-lqr", "--json"])
    assert r.exit_code == 0, r.output
    by_path = runner.invoke(app, ["design", str(ROOT / "scenarios/thesis/twr-ev3-lqr.yaml"),
                                  "--json"])
    assert json.loads(r.stdout) == json.loads(by_path.stdout)
    sc = twrctl.load_scenario("example:thesis/twr-ev3-lqr", set={"initial.pitch": 3})
    assert sc.initial.pitch == 3.0
    # as an option's value too, and --opt=value
    assert command_line(["roa", "x.yaml", "--compare=example:roa/ev3-lqr"])[-1] == \
        f"--compare={ROOT / 'studies/roa/ev3-lqr.yaml'}"


def test_copy_makes_the_repository_layout_and_refuses_to_overwrite(tmp_path):
    r = runner.invoke(app, ["examples", "copy", str(tmp_path / "mine")])
    assert r.exit_code == 0, r.output
    for f in ("scenarios", "studies"):
        for p in (ROOT / f).rglob("*.yaml"):
            assert (tmp_path / "mine" / p.relative_to(ROOT)).read_bytes() == p.read_bytes()
    # a study's relative base still resolves in the copy
    st = tmp_path / "mine" / "studies" / "period.yaml"
    r = runner.invoke(app, ["study", str(st), "--dry-run", "--no-cache"])
    assert r.exit_code == 0, r.output
    victim = tmp_path / "mine" / "scenarios" / "thesis" / "twr-ev3-lqr.yaml"
    victim.write_text("mine\n")
    r = runner.invoke(app, ["examples", "copy", str(tmp_path / "mine")])
    assert r.exit_code == 2 and "already exists (nothing copied" in r.output
    assert victim.read_text() == "mine\n"
    for bad in (["examples", "paste", "x"], ["examples", "copy"]):
        r = runner.invoke(app, bad)
        assert r.exit_code == 2 and r.output.startswith("error:"), r.output


def test_one_prefix():
    from twrctl.cli import app as cli_app

    assert cli_app.PREFIX == examples.PREFIX


def test_quiet_after_the_subcommand_is_the_global_flag():
    assert command_line(["design", "x.yaml", "-q"]) == ["-q", "design", "x.yaml"]
    assert command_line(["plot", "--", "-q"]) == ["plot", "--", "-q"]  # a file named -q
    loud = runner.invoke(app, ["examples"])
    quiet = runner.invoke(app, ["examples", "-q"])
    assert quiet.exit_code == 0 and quiet.stdout == loud.stdout
    assert "copies them" in loud.stderr and quiet.stderr == ""
