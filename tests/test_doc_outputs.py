"""Every command output the documentation shows is produced by a test: this one.

README.md and docs/**/*.md are scanned for fenced blocks whose info string is
``console``. In such a block a line ``$ twrctl ...`` (``\\`` at its end continues it
on the next line) is a command, and the lines up to the next ``$`` line are its
expected output. Each block runs in a fresh copy of the repository's tracked files (a
command that writes cannot touch the checkout; the cell cache is a temporary folder),
with ``NO_COLOR=1``, ``COLUMNS=100`` and ``TERM=dumb``; the command's stdout (and its
stderr when it exits non-zero: an error line) must equal the expected output after
whitespace is normalised (trailing spaces and runs of spaces; leading and trailing
blank lines). Numbers must be exactly as printed. ``...`` inside a line matches any
text, and a line that is only ``...`` any number of lines: for what cannot repeat
(a wall time), never for a result.

A block may opt out only with an HTML comment on the line just before its fence,
``<!-- output-not-tested: the reason -->``. A console block with a command other than
twrctl fails (mark it, or show it as ``bash``).
"""
from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = Path(__file__).resolve().parent / "doc_fixtures"
OPT_OUT = re.compile(r"^\s*<!--\s*output-not-tested:\s*(\S.*?)\s*-->\s*$")
FENCE = re.compile(r"^(\s*)(`{3,}|~{3,})\s*([^\s`]*)")
ENV = {"NO_COLOR": "1", "COLUMNS": "100", "TERM": "dumb", "PYTHONHASHSEED": "0"}


@dataclass
class Command:
    line: int
    text: str
    expected: list[str] = field(default_factory=list)


@dataclass
class Block:
    path: Path
    line: int  # of the opening fence, from 1
    commands: list[Command]
    opt_out: str = ""  # the reason given
    problem: str = ""  # a console block the test cannot run


def documents(root: Path = ROOT) -> list[Path]:
    docs = [root / "README.md"] if (root / "README.md").exists() else []
    return docs + sorted((root / "docs").rglob("*.md")) if (root / "docs").is_dir() else docs


def console_blocks(path: Path) -> list[Block]:
    """The ``console`` blocks of a Markdown file."""
    lines = path.read_text(encoding="utf-8").splitlines()
    out: list[Block] = []
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, info = m.group(2), m.group(3)
        start = i
        body = []
        i += 1
        while i < len(lines) and not lines[i].strip().startswith(fence):
            body.append(lines[i])
            i += 1
        i += 1
        if info != "console":
            continue
        before = next((lines[k] for k in range(start - 1, -1, -1) if lines[k].strip()), "")
        opt = OPT_OUT.match(before)
        out.append(_parse(path, start + 1, body, opt.group(1) if opt else ""))
    return out


def _parse(path: Path, line: int, body: list[str], opt_out: str) -> Block:
    block = Block(path, line, [], opt_out)
    cont = False
    for k, text in enumerate(body, line + 1):
        if cont:
            block.commands[-1].text += " " + text.strip().removesuffix("\\").strip()
            cont = text.rstrip().endswith("\\")
        elif text.startswith("$ "):
            cmd = text[2:].strip()
            cont = cmd.endswith("\\")
            block.commands.append(Command(k, cmd.removesuffix("\\").strip()))
        elif block.commands:
            block.commands[-1].expected.append(text)
        elif text.strip():
            block.problem = f"output before any command: {text.strip()!r}"
    for c in block.commands:
        words = shlex.split(c.text)
        if words[:1] != ["twrctl"] and words[:3] != ["python", "-m", "twrctl"]:
            block.problem = block.problem or (
                f"line {c.line} runs {c.text!r}: only twrctl commands are tested (show it "
                "as a bash block, or mark the block <!-- output-not-tested: reason -->)")
    if not block.commands and not block.problem:
        block.problem = "a console block without a `$ twrctl` command"
    return block


def normalise(lines: list[str]) -> list[str]:
    out = [" ".join(x.split()) for x in lines]
    while out and not out[0]:
        out.pop(0)
    while out and not out[-1]:
        out.pop()
    return out


def _line_matches(expected: str, actual: str) -> bool:
    if "..." not in expected:
        return expected == actual
    pattern = ".*".join(re.escape(part) for part in expected.split("..."))
    return re.fullmatch(pattern, actual) is not None


def matches(expected: list[str], actual: list[str]) -> bool:
    """``actual`` against ``expected`` (normalised), ``...`` as the module says."""
    e, a = normalise(expected), normalise(actual)

    def go(i: int, j: int) -> bool:
        if i == len(e):
            return j == len(a)
        if e[i] == "...":
            return any(go(i + 1, k) for k in range(j, len(a) + 1))
        return j < len(a) and _line_matches(e[i], a[j]) and go(i + 1, j + 1)
    return go(0, 0)


def copy_repository(dest: Path, root: Path = ROOT) -> Path:
    """The tracked files of the repository (not .git, venvs or caches) in ``dest``."""
    try:
        files = subprocess.run(["git", "ls-files"], cwd=root, capture_output=True,
                               text=True, check=True).stdout.splitlines()
    except (OSError, subprocess.CalledProcessError):
        files = [p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()
                 and not {".git", ".venv", ".venv-ci", "__pycache__", ".cache"} &
                 set(p.relative_to(root).parts)]
    for f in files:
        src = root / f
        if src.is_file():
            (dest / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / f)
    return dest


def run_block(block: Block, work: Path) -> list[str]:
    """Run the block's commands in ``work``; one message per command whose output is not
    the expected one (empty: all match)."""
    env = {**os.environ, **ENV, "TWRCTL_CACHE": str(work / ".doc-cache")}
    env.pop("FORCE_COLOR", None)
    env.pop("TTY_COMPATIBLE", None)
    bad = []
    for c in block.commands:
        words = shlex.split(c.text)
        argv = [sys.executable, "-m", "twrctl"] + (words[1:] if words[0] == "twrctl"
                                                   else words[3:])
        r = subprocess.run(argv, cwd=work, env=env, capture_output=True, text=True,
                           timeout=600)
        got = r.stdout.splitlines() + (r.stderr.splitlines() if r.returncode else [])
        if not matches(c.expected, got):
            bad.append(f"{block.path.name}:{c.line}: `{c.text}` (exit {r.returncode}) "
                       "printed:\n" + "\n".join(got) + "\n--- the document shows:\n"
                       + "\n".join(c.expected))
    return bad


def _blocks() -> list[Block]:
    return [b for p in documents() for b in console_blocks(p)]


BLOCKS = _blocks()


@pytest.mark.parametrize("block", [b for b in BLOCKS if not b.opt_out],
                         ids=lambda b: f"{b.path.relative_to(ROOT)}:{b.line}")
def test_the_documented_output_is_what_the_command_prints(block, tmp_path):
    assert not block.problem, f"{block.path.relative_to(ROOT)}:{block.line}: {block.problem}"
    bad = run_block(block, copy_repository(tmp_path / "repo"))
    assert not bad, "\n\n".join(bad)


def test_the_scanner_finds_the_documented_commands():
    """docs/guide/thesis-numbers.md shows real console blocks (its section "Reproducing
    every published number")."""
    notes = [b for b in BLOCKS if b.path.name == "thesis-numbers.md"]
    assert len(notes) >= 2 and all(b.commands and not b.opt_out for b in notes)
    assert all(b.opt_out for b in BLOCKS if b.opt_out)  # an opt-out gives a reason


def test_a_wrong_documented_output_is_caught(tmp_path):
    """The fixture shows a `twrctl sweep-angle` answer one step off (20.8 for 20.9 deg):
    the check fails on it and names the line; the true output passes."""
    (wrong,) = console_blocks(FIXTURES / "wrong-output.md")
    work = copy_repository(tmp_path / "repo")
    bad = run_block(wrong, work)
    assert len(bad) == 1 and "wrong-output.md:" in bad[0] and "20.9 deg" in bad[0]
    fixed = Block(wrong.path, wrong.line, [Command(c.line, c.text, [x.replace("20.8 deg",
                                                                              "20.9 deg")
                                                                    for x in c.expected])
                                           for c in wrong.commands])
    assert run_block(fixed, work) == []


def test_opt_out_needs_the_comment_just_before_the_block():
    blocks = console_blocks(FIXTURES / "opt-out.md")
    assert [b.opt_out for b in blocks] == ["prints a wall time", ""]
    assert "only twrctl commands are tested" in blocks[1].problem


@pytest.mark.parametrize("expected, actual, ok", [
    (["a  b", ""], ["a b   "], True),
    (["x: 1.50 s"], ["x: 1.5 s"], False),  # numbers exactly as printed
    (["took ... s", "done"], ["took 3.2 s", "done"], True),
    (["head", "...", "tail"], ["head", "1", "2", "tail"], True),
    (["head", "tail"], ["head", "1", "tail"], False),
])
def test_whitespace_is_normalised_and_ellipsis_matches(expected, actual, ok):
    assert matches(expected, actual) is ok
