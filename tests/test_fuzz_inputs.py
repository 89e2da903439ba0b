"""Property-based: mutate valid scenarios and study files (types, deletions, non-finite
and enormous numbers, unicode, markup, encodings). Every outcome is a normal result or
one bounded line naming the file (exit 2 on the command line), never anything else.

Kept fast: scenarios go through the whole check-and-set-up path (load, limits, the
problem with its controller designed) but are not simulated; studies go through
``study --dry-run``.
"""
from __future__ import annotations

import copy
from pathlib import Path

import yaml
from hypothesis import HealthCheck, given, settings, strategies as hs

from twrctl.io.guard.limits import check_run
from twrctl.io.guard.messages import InputError
from twrctl.io.schema.scenario import load, resolved_dict

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = [ROOT / "scenarios" / "thesis" / n for n in
             ("twr-ev3-freezing-A.yaml", "twr-ev3-lqg-hard-8v3.yaml", "cartpole-lqr.yaml",
              "twr-ev3-freezing-A-soft-8v3.yaml")] + [
    ROOT / "scenarios" / "robot" / "twr-ev3-freezing-A.yaml"]
RAW = [yaml.safe_load(p.read_text()) for p in SCENARIOS]
STUDY = yaml.safe_load((ROOT / "studies" / "ev3-torque-voltage.yaml").read_text())
STUDY["base"] = str(ROOT / "studies" / "bases" / "twr-ev3.yaml")

MARKUP = ["[/]", "[bold]", "[red]x[/red]", ":smile:", "a:b:c", "$x^$", "\x1b[31m", "\u202e",
          "名前", "𝕏", "\ufeff", "\x00"]
numbers = hs.one_of(
    hs.floats(allow_nan=True, allow_infinity=True),
    hs.sampled_from([0, -1, 1e308, -1e308, 1e-320, 10**400, -10**30, 2**63, 0.5]),
    hs.integers(min_value=-10**6, max_value=10**6))
scalars = hs.one_of(numbers, hs.booleans(), hs.none(), hs.sampled_from(MARKUP),
                    hs.text(max_size=30), hs.sampled_from(["1e999 deg", "inf", "nan", "-0",
                                                           "30 rad", "4 ms", ".inf"]))
values = hs.recursive(scalars, lambda inner: hs.one_of(
    hs.lists(inner, max_size=6), hs.dictionaries(hs.text(max_size=8), inner, max_size=4)),
    max_leaves=12)


def paths(node, prefix=()):
    """Every path into a nested dict/list."""
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += paths(v, prefix + (i,))
    return out


@hs.composite
def mutated(draw, docs):
    doc = copy.deepcopy(draw(hs.sampled_from(docs)))
    for _ in range(draw(hs.integers(1, 3))):
        ps = paths(doc)
        if not ps:
            break
        path = draw(hs.sampled_from(ps))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        how = draw(hs.sampled_from(["replace", "replace", "delete", "new key"]))
        if how == "delete":
            del parent[path[-1]]
        elif how == "new key" and isinstance(parent, dict):
            parent[draw(hs.sampled_from(MARKUP + ["extra", "pitch", "Q"]))] = draw(values)
        else:
            parent[path[-1]] = draw(values)
    return doc


@hs.composite
def encoded(draw, docs):
    doc = draw(mutated(docs))
    text = yaml.safe_dump(doc, allow_unicode=True, sort_keys=False)
    enc = draw(hs.sampled_from(["utf-8", "utf-8", "utf-8", "utf-16", "latin-1", "utf-8-sig"]))
    return doc, text.encode(enc, errors="replace")


def one_line_naming(exc: Exception, path: Path) -> None:
    msg = str(exc)
    assert "\n" not in msg and len(msg) <= 700, msg[:300]
    assert str(path) in msg or msg.startswith(("-o", "--")), msg[:300]


FUZZ = settings(max_examples=120, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@FUZZ
@given(case=encoded(RAW))
def test_mutated_scenarios_load_and_set_up_or_refuse_in_one_line(tmp_path_factory, case):
    from twrctl.sim.setup import problem_from_scenario

    _, data = case
    path = tmp_path_factory.mktemp("fz") / "scenario.yaml"
    path.write_bytes(data)
    try:
        sc = load(path)
        check_run(resolved_dict(sc), record=False, source=str(path))
        problem_from_scenario(sc, source=str(path))
    except InputError as exc:
        one_line_naming(exc, path)


@FUZZ
@given(key=hs.sampled_from(["initial.pitch", "controller.Q", "plant.params",
                                                "saturation.vmax", "simulation.dt", "model",
                                                "sensors", "initial"]),
       value=values)
def test_set_overrides_refuse_in_one_line(key, value):
    """--set with any YAML value, on a valid scenario file."""
    from twrctl.io.schema.scenario import apply_override, validate

    raw = copy.deepcopy(RAW[0])
    text = yaml.safe_dump(value, default_flow_style=True, allow_unicode=True).strip()
    text = text.removesuffix("...").strip()
    try:
        raw = apply_override(raw, f"{key}={text}")
        validate(raw, source="s.yaml")
    except InputError as exc:
        msg = str(exc)
        assert "\n" not in msg and len(msg) <= 700


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case=encoded([STUDY]))
def test_mutated_studies_dry_run_or_exit_2_with_one_line(tmp_path_factory, case):
    from typer.testing import CliRunner

    from twrctl.cli.main import app

    _, data = case
    d = tmp_path_factory.mktemp("fs")
    path = d / "study.yaml"
    path.write_bytes(data)
    r = CliRunner().invoke(app, ["study", str(path), "--dry-run", "--cache", str(d / "c")])
    if r.exception is not None and not isinstance(r.exception, SystemExit):
        raise r.exception
    assert r.exit_code in (0, 2), r.stderr
    if r.exit_code == 2:
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:") and len(lines[0]) <= 700
    assert sorted(p.name for p in d.iterdir()) in (["study.yaml"], ["c", "study.yaml"])


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(what=hs.sampled_from(["delete", "shorten", "strings", "attr", "scenario", "scalar",
                             "flat"]),
       which=hs.sampled_from(["time", "states/pitch", "states/wheel_rate", "inputs/applied",
                              "gains/K", "states"]),
       value=scalars)
def test_mutated_traces_plot_or_exit_2_with_one_line(tmp_path_factory, what, which, value):
    import h5py
    import numpy as np
    from typer.testing import CliRunner

    import badinput_corpus as bc
    from twrctl.cli.main import app

    d = tmp_path_factory.mktemp("ft")
    p = d / "t.h5"
    bc._write_trace_like(p, n=40)
    with h5py.File(p, "a") as h5:
        if what == "delete":
            del h5[which]
        elif what in ("shorten", "strings", "scalar", "flat") and isinstance(h5[which],
                                                                             h5py.Dataset):
            del h5[which]
            data = {"shorten": np.zeros(7), "scalar": np.float64(1.0), "flat": np.zeros(40),
                    "strings": np.array([str(value).replace("\x00", "")] * 40,
                                        dtype=object)}[what]
            h5.create_dataset(which, data=data, dtype=h5py.string_dtype()
                              if what == "strings" else None)
        elif what == "attr":
            h5.attrs["system"] = str(value)
        else:
            h5.attrs["scenario"] = yaml.safe_dump({"name": value, "initial": value})
    r = CliRunner().invoke(app, ["plot", str(p), "-o", str(d / "p.png")])
    if r.exception is not None and not isinstance(r.exception, SystemExit):
        raise r.exception
    assert r.exit_code in (0, 2), r.stderr
    if r.exit_code == 2:
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:"), r.stderr
        assert not (d / "p.png").exists()
