"""Every command's ``--json`` is its API result's own serialisation (issue 25, part 3).

The commands with ``--json`` are found in the command line itself (every command and
subcommand that has the option), so a new one without a case here fails
:func:`test_every_json_command_has_a_case`. Each case runs the command (through the
app, as the console entry point does) in one folder and the API, in this process, on
the same inputs in another; the two documents must be equal, file paths aside (each
names its own folder) and the keys that measure time.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import click
import pytest
import typer
from typer.testing import CliRunner

from twrctl import api
from twrctl.api.contract import validate
from twrctl.api.jsondoc import dumps
from twrctl.cli.app import app, load_commands

from test_contract import _study  # the contract's two-cell study  # noqa: E402
from test_deploy_ssh import brick  # noqa: E402,F401 - its sshd brick fixture

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "scenarios" / "thesis"
ROBOT_A = ROOT / "scenarios" / "robot" / "twr-ev3-freezing-A.yaml"
runner = CliRunner()

#: commands whose --json is not compared here, and why (one line each)
EXEMPT = {
    "deploy ev3 probe": "probe.py waits for a person to tilt the robot (test_deploy_ssh "
                        "drives one over a lock-step sshd of its own); its Probed result "
                        "is the library's, as every verb's",
}
#: keys that measure time (the two runs differ there and only there)
TIMING = {"wall_time_s"}
#: a deploy version's UTC stamp (``20261224T051200.123Z-<content>``): the time it was made
STAMP = re.compile(r"\d{8}T\d{6}\.\d{3}Z")
#: a plan's checksums of the two files that record the stamp (VERSION.json, SHA256SUMS)
STAMPED = re.compile(r"((?:VERSION\.json|SHA256SUMS) .* sha256 )[0-9a-f]+")


def json_commands() -> list[str]:
    """Every command path (``"simulate"``, ``"deploy ev3"``) with a ``--json`` option."""
    load_commands()
    found = []

    def walk(cmd: click.Command, path: str) -> None:
        if any("--json" in getattr(p, "opts", ()) for p in cmd.params):
            found.append(path)
        for name, sub in getattr(cmd, "commands", {}).items():
            walk(sub, f"{path} {name}".strip())
    walk(typer.main.get_group(app), "")
    return found


# ------------------------------------------------------------------ the cases
# each: (the command line in folder d, the API's document in folder d); d is
# tmp/cli for the command, tmp/api for the API

def simulate_case(d: Path):
    sets = ["simulation.duration=2", "initial.pitch=5"]
    args = ["simulate", THESIS / "twr-ev3-freezing-A-soft-8v3.yaml", "-o", d / "t.h5",
            "--record-every", "50", *[x for s in sets for x in ("--set", s)]]

    def ours():
        sim = api.simulate(THESIS / "twr-ev3-freezing-A-soft-8v3.yaml", set=sets,
                           record_every=50)
        sim.write_trace(d / "t.h5")
        return sim, sim.document(d / "t.h5")
    return args, ours


def sweep_case(d: Path):
    sc = THESIS / "cartpole-lqr.yaml"
    args = ["sweep-angle", sc, "--lo", "41", "--hi", "44", "--tol", "0.5", "--coarse-step",
            "1", "-j", "1", "-o", d / "s.json"]

    def ours():
        res = api.max_angle(sc, lo=41, hi=44, tol=0.5, coarse_step=1, jobs=1)
        return res, res.document(d / "s.json")
    return args, ours


def map_case(d: Path):
    sc = THESIS / "twr-ev3-freezing-A.yaml"
    args = ["controllability-map", sc, "--x3", "-90:90:10", "--x4=-1e5:1e5:11n",
            "--observability", "--outputs", "1,4", "--simulate", "--no-figure",
            "--set", "simulation.duration=2", "-o", d / "m.h5"]

    def ours():
        m = api.controllability_map(sc, x3="-90:90:10", x4="-1e5:1e5:11n",
                                    observability=True, outputs=[1, 4])
        m.overlay(api.simulate(sc, set=["simulation.duration=2"]))
        m.save(d / "m.h5")
        return m, m.document(d / "m.h5")
    return args, ours


def lut_case(d: Path):
    args = ["lut", ROBOT_A, "--x3", "-20:20:5", "--x4", "-130:130:65", "-o", d / "k.json"]

    def ours():
        table = api.build_table(ROBOT_A, x3="-20:20:5", x4="-130:130:65")
        table.write(d / "k.json")
        return table, table.document(d / "k.json", "json")
    return args, ours


def design_case(d: Path):
    sc = THESIS / "twr-ev3-lqg-hard-8v3.yaml"
    args = ["design", sc, "--at", "pitch=10,rate=30", "-o", d / "d.json"]

    def ours():
        des = api.design(sc, state={"pitch": 10, "pitch_rate": 30})
        return des, des.document(d / "d.json")
    return args, ours


def study_case(d: Path):
    study = _study(d)
    args = ["study", study, "-o", d / "st.h5", "-j", "1", "--no-cache"]

    def ours():
        res = api.run_study(study, jobs=1, cache=False)
        return res, res.document(res.write(d / "st.h5"))
    return args, ours


def study_plan_case(d: Path):
    study = _study(d)
    args = ["study", study, "--dry-run", "--no-cache"]

    def ours():
        from twrctl.analysis.cache import NoCache

        from twrctl.api.studies import plan_study

        setup = plan_study(study)
        return setup, setup.document(setup.states(NoCache()))
    return args, ours


def roa_case(d: Path):
    sc, other = THESIS / "twr-ev3-lqr-hard-8v3.yaml", THESIS / "twr-ev3-freezing-A.yaml"
    args = ["roa", sc, "--compare", other, "--pitch", "0:30:30", "--rate", "0:0:1", "--set",
            "simulation.duration=3", "-j", "1", "--no-cache", "-o", d / "r.h5"]

    def ours():
        res = api.region_of_attraction(sc, compare=other, pitch="0:30:30", rate=(0, 0, 1),
                                       set=["simulation.duration=3"], jobs=1, cache=False)
        res.save(d / "r.h5", d / "r.png")
        return res, res.document(d / "r.h5", d / "r.png")
    return args, ours


def export_case(d: Path):
    table = d / "k.csv"

    def ours():
        done = api.export_mat(table, d / "k.mat")
        return done, done.document()
    return ["export", table, "-o", d / "k.mat"], ours


def push_dry_run_case(d: Path):
    from ev3_fakebrick import lqr_table

    from twrctl.deploy import actions

    table = d / "t.json"
    table.write_text(json.dumps(lqr_table()))
    args = ["deploy", "ev3", "push", table, "--dry-run", "--host", "ev3.test", "--dir", "twrctl",
            "--profile", "none"]

    def ours():
        p = actions.prepare_push(table, "ev3.test", {}, None, None, None, use_profile=False)
        res = actions.dry_run(p, "ev3.test", "twrctl", "robot@ev3.test:22")
        return res, res.document()
    return args, ours


#: command path -> its cases (a command with several documents has several)
CASES = {
    "simulate": [simulate_case],
    "sweep-angle": [sweep_case],
    "controllability-map": [map_case],
    "lut": [lut_case],
    "design": [design_case],
    "study": [study_case, study_plan_case],
    "roa": [roa_case],
    "export": [export_case],
    "deploy ev3 push": [push_dry_run_case],
}


def test_every_json_command_has_a_case():
    commands = json_commands()
    assert {"simulate", "sweep-angle", "lut", "study"} <= set(commands)  # the walk works
    covered = set(CASES) | set(BRICK_CASES) | set(LOG_CASES) | set(EXEMPT)
    missing = [c for c in commands if c not in covered]
    assert not missing, (f"commands with --json but no check that it is the API result's "
                         f"serialisation (add a case to {__name__}.CASES): {missing}")
    assert not covered - set(commands), "a case for a command without --json"


def _same_paths(doc, api_dir: Path, cli_dir: Path):
    """The API's document with its folder named as the command's."""
    if isinstance(doc, str):
        return doc.replace(str(api_dir), str(cli_dir))
    if isinstance(doc, dict):
        return {k: _same_paths(v, api_dir, cli_dir) for k, v in doc.items()}
    if isinstance(doc, list):
        return [_same_paths(v, api_dir, cli_dir) for v in doc]
    return doc


def _timeless(doc):
    """Without the keys that measure time (``wall_time_s``, the solver's seconds; a
    deploy version's stamp)."""
    if isinstance(doc, str):
        return STAMPED.sub(r"\1<stamped>", STAMP.sub("<stamp>", doc))
    if isinstance(doc, dict):
        return {k: _timeless(v) for k, v in doc.items()
                if k not in TIMING and not k.endswith("_seconds")}
    if isinstance(doc, list):
        return [_timeless(v) for v in doc]
    return doc


def _cli_json(args) -> dict:
    r = runner.invoke(app, [str(a) for a in args] + ["--json"])
    assert r.exit_code == 0, r.output
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1, r.stdout
    return json.loads(lines[0])


@pytest.mark.parametrize("case", [c for cases in CASES.values() for c in cases],
                         ids=lambda c: c.__name__)
def test_the_cli_json_is_the_api_result_serialised(tmp_path, case):
    cli_dir, api_dir = tmp_path / "cli", tmp_path / "api"
    for d in (cli_dir, api_dir):
        d.mkdir()
    if case is export_case:  # a table in both folders to export
        for d in (cli_dir, api_dir):
            api.build_table(ROBOT_A, x3="-20:20:10", x4="-130:130:130").write(d / "k.csv")
    args, _ = case(cli_dir)
    doc = _cli_json(args)
    _, ours_in = case(api_dir)
    result, data = ours_in()
    theirs = json.loads(dumps(result.command, data))  # the API result, serialised
    assert doc["command"] == result.command
    validate(doc)  # the one schema: the documented models of twrctl.api.contract
    assert _timeless(doc) == _timeless(_same_paths(theirs, api_dir, cli_dir))


# ------------------------------------------------------------------ the brick's verbs
# over a real sshd on 127.0.0.1 (tests/sshd.py) with a fake ev3dev tree
# (tests/ev3_fakebrick.py), as tests/test_deploy_ssh.py; each case: (home, the command
# line, the library's result) with a session to the brick, after the case's setup in
# that home (``shared``: one home for both, else one each)

def _session(brick):
    from test_deploy_ssh import target

    from twrctl.deploy.ssh import Session

    return Session.open(target(brick))


def _push(brick, home: Path, table: Path, *settings: str) -> None:
    from test_deploy_ssh import cli

    r = cli("deploy", "ev3", "push", table, *brick.args(home), *settings)
    assert r.exit_code == 0, r.output


def _ran(brick, home: Path, table: Path) -> None:
    from test_deploy_ssh import FAST_CAL, cli

    _push(brick, home, table, *FAST_CAL)
    r = cli("deploy", "ev3", "run", *brick.args(home), "--duration", "0.3")
    assert r.exit_code == 0, r.output


def status_case(brick, home, d, table):
    from twrctl.deploy import actions

    _push(brick, home, table)
    return ["status"], lambda sess, layout: actions.status(sess, layout, brick.host)


def stop_case(brick, home, d, table):
    from twrctl.deploy import actions

    return ["stop"], lambda sess, layout: actions.stop(sess, layout, brick.host)


def rollback_case(brick, home, d, table):
    from twrctl.deploy import actions

    _push(brick, home, table)
    _push(brick, home, table, "--setting", "fall_limit_deg=30")
    return ["rollback"], lambda sess, layout: actions.rollback(sess, layout, brick.host)


def brick_push_case(brick, home, d, table):
    from twrctl.deploy import actions

    def ours(sess, layout):
        p = actions.prepare_push(table, brick.host, {}, use_profile=False)
        return actions.push(sess, p, layout, brick.host)
    return ["push", table, "--profile", "none"], ours


def run_case(brick, home, d, table):
    from test_deploy_ssh import FAST_CAL

    from twrctl.deploy import actions

    _push(brick, home, table, *FAST_CAL)
    return (["run", "--duration", "0.3"],
            lambda sess, layout: actions.run(sess, layout, brick.host, 0.3, timeout=120.3,
                                             silence=15))


def log_case(brick, home, d, table):
    from twrctl.deploy import actions

    return (["log", "--log-dir", d / "logs", "--figure", d / "log.png"],
            lambda sess, layout: actions.fetch(sess, layout, d / "logs", d / "log.png",
                                               host=brick.host))


def replay_verb_case(brick, home, d, table):
    from twrctl.deploy import actions

    return (["replay", "--log-dir", d / "logs"],
            lambda sess, layout: actions.fetch(sess, layout, d / "logs", replay=True,
                                               host=brick.host))


#: command path -> (its case, the case's setup in a home shared by both sides or None)
BRICK_CASES = {
    "deploy ev3 push": (brick_push_case, None),  # and its --dry-run in CASES
    "deploy ev3 status": (status_case, None),
    "deploy ev3 stop": (stop_case, None),
    "deploy ev3 rollback": (rollback_case, None),
    "deploy ev3 run": (run_case, None),
    "deploy ev3 log": (log_case, _ran),
    "deploy ev3 replay": (replay_verb_case, _ran),
}


def _brick_docs(brick, tmp_path, name):
    from ev3_fakebrick import lqr_table
    from test_deploy_ssh import cli

    from twrctl.deploy import ev3 as dep

    case, shared = BRICK_CASES[name]
    table = tmp_path / "t.json"
    table.write_text(json.dumps(lqr_table()))
    cli_dir, api_dir = tmp_path / "cli", tmp_path / "api"
    if shared:
        shared(brick, tmp_path / "home", table)
    docs = []
    for d in (cli_dir, api_dir):
        d.mkdir()
        home = tmp_path / "home" if shared else d / "home"
        args, ours = case(brick, home, d, table)
        if d is cli_dir:
            r = cli("deploy", "ev3", *args, *brick.args(home), "--json")
            assert r.exit_code == 0, r.output
            lines = r.stdout.strip().splitlines()
            docs.append(json.loads(lines[-1]))
        else:
            with _session(brick) as sess:
                result = ours(sess, dep.Layout(str(home)))
            docs.append(json.loads(dumps(result.command, result.document())))
    doc, theirs = docs
    if not shared:  # each side's own home
        theirs = _same_paths(theirs, api_dir / "home", cli_dir / "home")
    return doc, result, _same_paths(theirs, api_dir, cli_dir)


@pytest.mark.parametrize("name", list(BRICK_CASES))
def test_the_brick_verbs_json_is_the_library_result_serialised(brick, tmp_path, name):
    doc, result, theirs = _brick_docs(brick, tmp_path, name)
    assert doc["command"] == result.command == "deploy ev3"
    validate(doc)
    assert set(doc) - {"schema_version", "command", "host", "dir"}, doc  # the verb's keys
    assert _timeless(doc) == _timeless(theirs)


def replay_case(d: Path, log: Path, table: Path):
    from twrctl.deploy.replay import replay_log
    from twrctl.deploy.runlog import read_log

    def ours():
        res = replay_log(read_log(log), table, png=d / "r.png")
        return res, res.document()
    return ["replay", log, "--table", table, "-o", d / "r.png"], ours


#: commands over a run log (test_replay_json_is_the_replay_serialised)
LOG_CASES = {"replay": replay_case}


def test_replay_json_is_the_replay_serialised(brick, tmp_path):
    """``twrctl replay LOG --json`` on a log the sshd brick ran and ``log`` fetched."""
    from ev3_fakebrick import lqr_table
    from test_deploy_ssh import cli

    table = tmp_path / "t.json"
    table.write_text(json.dumps(lqr_table()))
    _ran(brick, tmp_path / "home", table)
    r = cli("deploy", "ev3", "log", *brick.args(tmp_path / "home"), "--log-dir",
            tmp_path / "logs", "--json")
    assert r.exit_code == 0, r.output
    log = Path(json.loads(r.stdout.splitlines()[-1])["log"]["log"])
    cli_dir, api_dir = tmp_path / "cli", tmp_path / "api"
    for d in (cli_dir, api_dir):
        d.mkdir()
    doc = _cli_json(replay_case(cli_dir, log, table)[0])
    result, data = replay_case(api_dir, log, table)[1]()
    assert doc["command"] == result.command == "replay"
    assert validate(doc).loops == data["loops"] > 20
    assert doc == _same_paths(json.loads(dumps(result.command, data)), api_dir, cli_dir)


def test_the_comparison_sees_a_difference(tmp_path):
    """The check fails when the API's document differs from the command's (here: a
    design at another state), so the equality above says something."""
    args, _ = design_case(tmp_path)
    doc = _cli_json(args)
    other = api.design(THESIS / "twr-ev3-lqg-hard-8v3.yaml", state={"pitch": 11,
                                                                     "pitch_rate": 30})
    theirs = json.loads(dumps(other.command, other.document(tmp_path / "d.json")))
    assert _timeless(doc) != _timeless(theirs)
    assert doc["at"] != theirs["at"] and doc["A_si"] != theirs["A_si"]


# ------------------------------------------------------------------ set= and the builtin

def test_an_observability_map_with_outputs_keeps_the_set_builtin():
    """``set=`` is a public keyword of the API (``twrctl.simulate(set={...})``); a function
    that has it must not call the builtin by that name (it raised TypeError in
    ``controllability_map(..., observability=True, outputs=[1, 4])``)."""
    m = api.controllability_map(THESIS / "twr-ev3-freezing-A.yaml", x3="-90:90:5n",
                                x4="-1e5:1e5:5n", observability=True, outputs=[1, 4])
    assert m.spec.kind == "obsv" and m.summary()["cells"] == 25
    with pytest.raises(ValueError, match="outputs: a state is listed twice in"):
        api.controllability_map(THESIS / "twr-ev3-freezing-A.yaml", x3="-90:90:5n",
                                x4="-1e5:1e5:5n", observability=True, outputs=[1, 1])


def _set_shadowing(tree) -> list[str]:
    import ast

    found = []
    for fn in ast.walk(tree):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        params = {a.arg for a in fn.args.args + fn.args.kwonlyargs + fn.args.posonlyargs}
        if "set" not in params:
            continue
        for node in ast.walk(fn):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                    and node.func.id == "set"):
                found.append(f"{fn.name}:{node.lineno}")
    return found


def test_no_function_with_a_set_parameter_calls_set():
    import ast

    found = [f"{p.relative_to(ROOT)}:{hit}" for p in sorted((ROOT / "twrctl").rglob("*.py"))
             for hit in _set_shadowing(ast.parse(p.read_text(encoding="utf-8")))]
    assert not found, f"set(...) called where the parameter set= hides the builtin: {found}"
    # the check finds the bug as it was (api/maps.py before the fix)
    broken = ("def controllability_map(scenario, *, set=None, outputs=None):\n"
              "    if len(set(outputs)) != len(outputs):\n        pass\n")
    assert _set_shadowing(ast.parse(broken)) == ["controllability_map:2"]


# ------------------------------------------------------------------ one design, short functions

def test_one_design_class():
    """``twrctl.Design`` is the design ``twrctl design`` prints (one class, control.lqr's
    names beside the command's)."""
    import numpy as np

    import twrctl
    from twrctl.analysis.design import Design

    assert twrctl.Design is api.Design is Design
    d = twrctl.design(THESIS / "twr-ev3-lqr.yaml")
    K, S, E = d
    assert S is d.P and E is d.poles and K is d.K
    doc = d.document()
    assert doc["P_si"] == np.asarray(d.S).tolist() and doc["scenario"] and doc["controller"]
    assert len(doc["closed_loop_poles"]) == len(E)


#: functions that may be longer (each is someone's part of issue 25)
LONG_OK: dict[str, str] = {}  # file -> why a function there may be longer


def test_no_function_of_the_cli_or_the_api_is_over_120_lines():
    import ast

    long = []
    for room in ("cli", "api"):
        for p in sorted((ROOT / "twrctl" / room).glob("*.py")):
            if str(p.relative_to(ROOT)) in LONG_OK:
                continue
            for fn in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
                if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    n = fn.end_lineno - fn.lineno + 1
                    if n > 120:
                        long.append(f"{p.relative_to(ROOT)}: {fn.name} {n} lines")
    assert not long, long
