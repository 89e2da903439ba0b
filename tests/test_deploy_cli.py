"""`twrctl deploy ev3 VERB`: every verb's help fits one screen, the old one-command spelling
still pushes (its action flags name the verb that does it now), the connection options
go anywhere and can be kept under a name. Nothing here connects (see
test_deploy_ssh.py for the verbs against a real sshd).
"""
from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from ev3_fakebrick import lqr_table

from twrctl.api import contract
from twrctl.cli import deploy_args
from twrctl.cli import deploy_cmd
from twrctl.cli.app import app, load_commands

ROOT = Path(__file__).resolve().parents[1]
MAX_OPTIONS = 12  # the bound: a verb's --help fits one screen
MAX_HELP_LINES = 50  # one screen, at the test runner's 80 columns
MAX_LINES = 120  # no function of the deploy CLI or library longer
#: an option's row in --help: rich's box ("│ --host") or click's plain layout ("  --host")
OPTION_ROW = re.compile(r"^(?:│ |  )(--?[A-Za-z][\w-]*)")


def cli(*args, env=None):
    return CliRunner().invoke(app, [str(a) for a in args],
                              env={"TWRCTL_SSH_PASSWORD": "", "TWRCTL_BRICK": None,
                                   **(env or {})})


def table_file(tmp: Path, name="t.json") -> Path:
    p = tmp / name
    p.write_text(json.dumps(lqr_table()))
    return p


def ev3_commands(root=None) -> dict[tuple[str, ...], object]:
    """Every command under `deploy ev3` (the group itself, each verb, nested groups' verbs)
    of the CLI as built now, by its path."""
    load_commands()
    top = root or typer.main.get_group(app)
    found = {}

    def walk(cmd, path):
        found[path] = cmd
        for name in getattr(cmd, "commands", {}):
            walk(cmd.commands[name], path + (name,))

    walk(top.commands["deploy"].commands["ev3"], ("deploy", "ev3"))
    return found


def help_text(path) -> str:
    r = CliRunner().invoke(app, [*path, "--help"])
    assert r.exit_code == 0, r.output
    return r.output


def help_options(path) -> list[str]:
    """The options the --help of ``path`` lists (the first name of each row)."""
    return [m.group(1) for ln in help_text(path).splitlines() if (m := OPTION_ROW.match(ln))]


def offending(group) -> dict[str, int]:
    """Path -> option count of every `deploy ev3` help listing more than MAX_OPTIONS."""
    counts = {p: help_options(p) for p in ev3_commands(group)}
    return {" ".join(p): len(o) for p, o in counts.items() if len(o) > MAX_OPTIONS}


def test_every_verb_help_lists_at_most_12_options():
    group = typer.main.get_group(app)
    cmds = ev3_commands(group)
    verbs = {p[-1] for p in cmds}
    assert {"push", "run", "stop", "probe", "status", "log", "replay", "rollback",
            "brick", "save"} <= verbs
    for path, cmd in cmds.items():
        listed = help_options(path)
        # the rows parsed are the command's own visible options (the parse misses none)
        own = [next((o for o in p.opts if o.startswith("--")), p.opts[0])
               for p in cmd.get_params(typer.Context(cmd))
               if p.param_type_name == "option" and not p.hidden]
        assert sorted(listed) == sorted(own), (path, listed, own)
        assert len(listed) <= MAX_OPTIONS, (path, listed)
        assert len(help_text(path).splitlines()) <= MAX_HELP_LINES, path
    assert not offending(group)


def test_a_new_verb_with_too_many_options_is_caught():
    """The check enumerates the CLI: a verb registered later is counted too."""
    def wide(**kw):
        """Too many options."""
    import inspect

    params = [inspect.Parameter(f"o{k}", inspect.Parameter.KEYWORD_ONLY, default=typer.Option(
        None, f"--o{k}"), annotation=str | None) for k in range(12)]
    wide.__signature__ = inspect.Signature(params)
    deploy_cmd.ev3_app.command("wide")(wide)
    try:
        bad = offending(typer.main.get_group(app))
    finally:
        deploy_cmd.ev3_app.registered_commands.pop()
    assert bad == {"deploy ev3 wide": 13}  # 12 + --help


def test_no_function_of_the_deploy_cli_or_library_is_over_120_lines():
    files = [ROOT / "twrctl/cli/deploy_cmd.py", ROOT / "twrctl/cli/deploy_args.py",
             *sorted((ROOT / "twrctl/deploy").glob("*.py"))]
    long = []
    for f in files:
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_LINES:
                    long.append(f"{f.name}:{node.name} {n}")
    assert not long


# ------------------------------------------------------------------ the old spelling

def _plan(r) -> dict:
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout.splitlines()[-1])
    contract.validate(doc)
    # (VERSION.json holds the time it was made, and the sums its checksum)
    doc["plan"] = [re.sub(r"\d{8}T\d{6}\.\d{3}Z", "STAMP", ln) for ln in doc["plan"]
                   if not re.match(r"\s+(VERSION.json|SHA256SUMS) ", ln)]
    return {k: v for k, v in doc.items() if k != "version"}


def test_the_old_spelling_pushes_as_push_does(tmp_path):
    t = table_file(tmp_path)
    conn = ["--host", "127.0.0.1", "--port", "1", "--dir", "/tmp/never"]
    old = _plan(cli("deploy", "ev3", t, *conn, "--dry-run", "--json"))
    new = _plan(cli("deploy", "ev3", "push", t, "--dry-run", "--json", *conn))
    before = _plan(cli("deploy", "ev3", *conn, "push", t, "--dry-run", "--json"))
    assert old == new == before
    assert old["plan"][0] == "connect to robot@127.0.0.1:1" and old["dir"] == "/tmp/never"


def test_old_robot_options_become_settings(tmp_path):
    t = table_file(tmp_path)
    args = ["--host", "127.0.0.1", "--port", "1", "--dry-run", "--json"]
    old = cli("deploy", "ev3", t, *args, "--fall-limit", "30", "--gyro-sign", "+1",
              "--polarity=inversed", "--no-profile")
    new = cli("deploy", "ev3", "push", t, *args, "--setting", "fall_limit_deg=30",
              "--setting", "gyro_sign=1", "--setting", "polarity=inversed", "--profile",
              "none")
    assert _plan(old) == _plan(new)
    # and they are the settings sent: another value, another config.json
    other = cli("deploy", "ev3", t, *args, "--fall-limit", "31")
    assert _plan(other)["plan"] != _plan(old)["plan"]
    bad = cli("deploy", "ev3", t, *args, "--fall-limit", "inf")
    assert bad.exit_code == 2 and "fall_limit_deg must be a number" in bad.output


@pytest.mark.parametrize("flag", sorted(deploy_args.OLD_ACTIONS))
def test_each_old_action_flag_names_its_verb(tmp_path, flag):
    verb = deploy_args.OLD_ACTIONS[flag]
    r = cli("deploy", "ev3", "--host", "127.0.0.1", flag, "1")
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1, r.output
    assert f"`twrctl deploy ev3 {verb}`" in lines[0] and flag in lines[0]
    assert "Traceback" not in r.output
    t = table_file(tmp_path)
    r = cli("deploy", "ev3", t, flag, "1")
    assert r.exit_code == 2 and f"`twrctl deploy ev3 push {t}` then" in r.output
    # the verb named does exist and takes that option
    words = verb.split()
    help_ = cli("deploy", "ev3", *words[:1], "--help")
    assert help_.exit_code == 0 and (len(words) == 1 or words[1] in help_.output)


def test_the_verbs_and_their_options_are_separate(tmp_path):
    r = cli("deploy", "ev3", "status", "--duration", "3")
    assert r.exit_code == 2 and "No such option" in r.output and "--duration" in r.output
    r = cli("deploy", "ev3", "push")
    assert r.exit_code == 2 and "source" in r.output.lower()


# ------------------------------------------------------------------ kept connections

def test_a_kept_connection_stands_for_its_options(tmp_path):
    env = {"XDG_CONFIG_HOME": str(tmp_path / "cfg")}
    key = tmp_path / "key"
    key.write_text("not read before connecting")
    r = cli("deploy", "ev3", "brick", "save", "lab", "--host", "10.0.0.7", "--port", "2222",
            "-i", key, "--dir", "/home/robot/x", env=env)
    assert r.exit_code == 0, r.output
    kept = json.loads((tmp_path / "cfg" / "twrctl" / "connections" / "lab.json").read_text())
    assert kept["host"] == "10.0.0.7" and kept["port"] == 2222 and kept["identity"] == [
        str(key)]
    t = table_file(tmp_path)
    doc = _plan(cli("deploy", "ev3", "--brick", "lab", "push", t, "--dry-run", "--json",
                    env=env))
    assert doc["plan"][0] == "connect to robot@10.0.0.7:2222" and doc["dir"] == "/home/robot/x"
    doc = _plan(cli("deploy", "ev3", "push", t, "--dry-run", "--json", "--port", "22",
                    env={**env, "TWRCTL_BRICK": "lab"}))
    assert doc["plan"][0] == "connect to robot@10.0.0.7:22"  # the option given wins
    listed = cli("deploy", "ev3", "brick", "list", env=env)
    assert "lab: robot@10.0.0.7:2222 /home/robot/x" in listed.output
    assert cli("deploy", "ev3", "brick", "forget", "lab", env=env).exit_code == 0
    r = cli("deploy", "ev3", "--brick", "lab", "status", env=env)
    assert r.exit_code == 2 and "no such brick connection" in r.output
    assert "brick save lab" in r.output


@pytest.mark.parametrize("text,words", [("{", "not valid JSON"),
                                         ('{"hots": "x"}', "hots"),
                                         ('{"port": "ssh"}', "port")])
def test_a_damaged_kept_connection_is_one_line(tmp_path, text, words):
    env = {"XDG_CONFIG_HOME": str(tmp_path)}
    (tmp_path / "twrctl" / "connections").mkdir(parents=True)
    (tmp_path / "twrctl" / "connections" / "b.json").write_text(text)
    r = cli("deploy", "ev3", "--brick", "b", "status", env=env)
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and words in lines[0] and "b.json" in lines[0]
    r = cli("deploy", "ev3", "--brick", "../b", "status", env=env)
    assert r.exit_code == 2 and "expected a name" in r.output
