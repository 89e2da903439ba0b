"""Every bad input refused before work starts: one line, exit 2, nothing written.

The corpus (tests/badinput_corpus.py) runs in process, one class per test; then
the library pieces each class rests on, checked directly.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

import badinput_corpus as bc
from twrctl.io.guard import limits
from twrctl.io.schema import yamlload
from twrctl.io.guard.messages import brief, one_line
from twrctl.io.schema.scenario import ScenarioError, load, read_raw
from twrctl.io.guard.targets import TargetError, check_folder, check_output

CLASSES = ["YAML and encoding", "non-finite numbers", "resources", "output targets", "traces",
           "messages",
           # issue 26
           "output over input", "numbers", "hostile HDF5", "options and paths"]


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    work = tmp_path_factory.mktemp("corpus")
    return work, bc.build(work)


@pytest.mark.parametrize("cls", CLASSES)
def test_corpus_class_is_refused_cleanly(corpus, cls, monkeypatch):
    work, cases = corpus
    monkeypatch.chdir(work)
    mine = [c for c in cases if c.cls == cls]
    assert len(mine) >= 30
    failures = []
    for case in mine:
        res = bc.run_case(case, work, bc.cli_invoke)
        why = res.why if not res.ok else bc.check_line_names_what(case, res.line)
        if why:
            failures.append(f"{case.label}: {why}: {res.line[:200]}")
    assert not failures, "\n".join(failures)


# ------------------------------------------------------------------ YAML and encoding

def test_alias_bomb_is_refused_at_once_and_never_echoed(tmp_path):
    p = tmp_path / "bomb.yaml"
    p.write_text(bc._bomb())  # expands to 9**9 = 387 million strings
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError) as e:
        read_raw(p)
    assert time.perf_counter() - t0 < 1.0
    assert "alias" in str(e.value) and len(str(e.value)) < 300 and "lol" not in str(e.value)


def test_duplicate_keys_are_refused_with_both_lines(tmp_path):
    p = tmp_path / "d.yaml"
    p.write_text("name: a\nplant:\n  system: twr\n  system: cartpole\n")
    with pytest.raises(ScenarioError, match=r"line 4.*duplicate key 'system' \(first at line 3\)"):
        read_raw(p)


def test_merge_keys_still_work():
    assert yamlload.parse("a: &a {x: 1, y: 2}\nb:\n  <<: *a\n  y: 3\n")["b"] == {"x": 1, "y": 3}


@pytest.mark.parametrize("data, words", [
    ("café: 1\n".encode("latin-1"), "not UTF-8 text (byte 0xE9 at line 1, column 4)"),
    ("a: 1\n".encode("utf-16"), "UTF-16"),
    ("a: 1\n".encode("utf-32"), "UTF-32"),
    (b"\x89PNG\r\n\x1a\n\x00\x00", "binary"),
    ("\ufeffname: x\n".encode(), None),  # a UTF-8 byte-order mark is fine
])
def test_encodings(tmp_path, data, words):
    p = tmp_path / "e.yaml"
    p.write_bytes(data)
    if words is None:
        assert read_raw(p) == {"name": "x"}
        return
    with pytest.raises(ScenarioError, match=words.replace("(", r"\(").replace(")", r"\)")):
        read_raw(p)


def test_deep_nesting_is_refused_not_a_recursion_error():
    with pytest.raises(yamlload.YamlError, match="deeper than 64"):
        yamlload.parse("[" * 100_000 + "]" * 100_000)


def test_non_finite_numbers_are_refused_in_every_schema():
    for sets in (["initial.pitch_rate=.inf"], ["saturation.kind=hard", "saturation.vmax=.inf"],
                 ["simulation.dt=.nan"], ["criterion.bound=.inf"]):
        with pytest.raises(ScenarioError, match="finite"):
            load(bc.BASE, sets)


# ------------------------------------------------------------------ messages

def test_messages_are_one_bounded_line():
    assert len(brief("x" * 10**6)) <= 200
    assert len(brief([[list(range(1000))] * 1000])) <= 200
    assert "\n" not in one_line("a\nb\r\nc") and len(one_line("y" * 10**5)) <= 600


def test_user_text_is_never_markup(tmp_path):
    code, err = bc.cli_invoke(["simulate", str(tmp_path / "[/]x [bold]y :smile:.yaml")])
    assert code == 2
    assert "[/]x [bold]y :smile:.yaml: file not found" in err and "😄" not in err


# ------------------------------------------------------------------ resources

def test_limits_have_an_override(tmp_path):
    from twrctl.io.schema.scenario import resolved_dict

    res = resolved_dict(load(bc.BASE, ["simulation.duration=500"]))
    with pytest.raises(limits.LimitError, match="--force"):
        limits.check_run(res)
    limits.check_run(res, force=True)
    limits.check_run(res, record=False)  # 5 M steps, no trace (it would be 1.2 GiB)
    with pytest.raises(limits.LimitError, match="steps"):
        limits.check_run(resolved_dict(load(bc.BASE, ["simulation.duration=1e4"])),
                         record=False)


def test_no_trace_allocates_no_trace():
    from twrctl.sim.engine import simulate
    from twrctl.sim.setup import problem_from_scenario

    r = simulate(problem_from_scenario(load(bc.BASE, bc.FAST[1:])), record=False)
    assert r.x.shape[0] <= 1 and r.verdict.outcome


def test_sweep_bounds():
    assert limits.check_sweep(0, 90, 0.1, 10) == (0, 90, 0.1, 10)
    limits.check_sweep(0, 90, 1e-5, 1e-5 * 100, force=True)
    for args in ((0, float("inf"), 0.1, 10), (0, 90, 0.1, 0), (-200, 200, 0.1, 10),
                 (0, 90, 1e-7, 1e-7)):
        with pytest.raises(limits.LimitError):
            limits.check_sweep(*args)


# ------------------------------------------------------------------ output targets

def test_targets(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    assert check_output(tmp_path / "new" / "deeper" / "x.h5") == tmp_path / "new/deeper/x.h5"
    assert not (tmp_path / "new").exists()  # checked, nothing created
    assert check_output(f) == f  # a regular file may be replaced
    for bad, words in ((tmp_path, "is a folder"), (f / "x.h5", "is a file, not a folder"),
                       ("/dev/null", "never replaced")):
        with pytest.raises(TargetError, match=words):
            check_output(bad)
    with pytest.raises(TargetError, match="expected a folder"):
        check_folder(f, "--cache")
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(TargetError, match="not a regular file"):
        check_output(fifo)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes anywhere")
def test_unwritable_folder_as_a_user(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(TargetError, match="cannot write"):
            check_output(ro / "x.h5")
    finally:
        ro.chmod(0o700)


def test_device_is_never_replaced_by_the_writer(tmp_path):
    from twrctl.io.guard.atomic import write_text

    link = tmp_path / "null.h5"
    link.symlink_to("/dev/null")
    with pytest.raises(TargetError):
        write_text(link, "data")
    assert Path("/dev/null").is_char_device() and link.is_symlink()


def test_pictures_draw_user_text_literally(tmp_path):
    """TeX-like text (unbalanced $) in a name, label or title is drawn, not parsed."""
    trace = tmp_path / "$x[/].h5"
    code, err = bc.cli_invoke(["simulate", str(bc.BASE), *bc.FAST, "--set",
                               r"name=$\alpha [/] {x", "-o", str(trace)])
    assert code == 0, err
    code, err = bc.cli_invoke(["plot", str(trace), "--title", r"$^\frac", "--label", "$_",
                               "-o", str(tmp_path / "p.png")])
    assert code == 0, err
    assert (tmp_path / "p.png").stat().st_size > 10_000


@pytest.mark.parametrize("record", [False, True])
def test_the_memory_estimate_matches_what_a_run_allocates(record):
    """The limit is on an estimate: it must be the engine's real peak (tracemalloc)."""
    import tracemalloc

    from twrctl.io.schema.scenario import resolved_dict
    from twrctl.sim.engine import simulate
    from twrctl.sim.setup import problem_from_scenario

    sc = load(bc.BASE, ["simulation.duration=20"])
    problem = problem_from_scenario(sc)
    simulate(problem, record=record)  # kernels loaded
    tracemalloc.start()
    simulate(problem, record=record)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    estimate = limits.run_cost(resolved_dict(sc), record)[1]
    assert 0.75 * peak <= estimate <= 1.25 * peak + 1e6, (estimate, peak)


def test_usage_mistakes_are_one_line_too(tmp_path):
    """Option parsing (click's errors) speaks like every other refusal."""
    for args, words in ((["simulate", bc.BASE, "--bogus"], "No such option: --bogus"),
                        (["sweep-angle", bc.BASE, "--lo", "abc"], "Invalid value for '--lo'"),
                        (["simulate"], "Missing argument"), (["nosuch"], "No such command")):
        p = bc.spawn(*args, cwd=tmp_path)
        _, err = p.communicate(timeout=120)
        lines = err.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1, err
        assert lines[0].startswith("error:") and words in lines[0] and "--help" in lines[0]
    assert list(tmp_path.iterdir()) == []
