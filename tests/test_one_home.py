"""One home for each default and each list (issue 25, part 5).

The EV3 battery (8.3 V) is a literal in one place of ``twrctl/`` (the robot's program,
``deploy/robot/``, reads it from its config), one default controller period exists, and
the list of table formats is one definition: the CLI's choices, the JSON contract, the
README's and the docs' tables are made from it or checked against it. The scanners are
shown to catch what they look for on a copy of a module with the old literal put back.
"""
from __future__ import annotations

import ast
import inspect
import re
from pathlib import Path

import pytest

import twrctl.io.schema.implementation as implementation
import twrctl.io.schema.timing as timing
import twrctl.models.params as params

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "twrctl"
ROBOT = PACKAGE / "deploy" / "robot"  # the on-brick program: its config gives it the battery
#: non-docstring strings that may spell 8.3: the thesis cells' labels (a study axis's
#: label "8.3", "soft 8.3 V"), which name the thesis's column, not the battery default
LABELS_OK = {PACKAGE / "analysis" / "soft_limits.py"}


def sources(root: Path = PACKAGE) -> list[Path]:
    return [p for p in sorted(root.rglob("*.py")) if ROBOT not in p.parents]


def _docstrings(tree: ast.AST) -> set[int]:
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                ids.add(id(body[0].value))
    return ids


def literal_uses(path: Path, value: float, spelled: str) -> list[str]:
    """``path:line`` of every number equal to ``value`` and of every string (docstrings
    aside) that spells it."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    docs = _docstrings(tree)
    pattern = re.compile(rf"(?<![\d.]){re.escape(spelled)}(?![\d])")
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Constant) or id(node) in docs:
            continue
        v = node.value
        if isinstance(v, (int, float)) and not isinstance(v, bool) and v == value:
            found.append(f"{_rel(path)}:{node.lineno}: the number {v!r}")
        elif isinstance(v, str) and pattern.search(v) and path not in LABELS_OK:
            found.append(f"{_rel(path)}:{node.lineno}: the text {v[:60]!r}")
    return found


def period_literals(path: Path) -> list[str]:
    """Numbers given to a name, field, keyword or default argument named ``*period*``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    found = []
    for node in ast.walk(tree):
        pairs = []
        if isinstance(node, ast.Assign):
            pairs = [(t, node.value) for t in node.targets]
        elif isinstance(node, ast.AnnAssign) and node.value is not None:
            pairs = [(node.target, node.value)]
        elif isinstance(node, ast.keyword) and node.arg:
            pairs = [(node.arg, node.value)]
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            a = node.args
            pos = a.posonlyargs + a.args
            pairs = list(zip([x.arg for x in pos[len(pos) - len(a.defaults):]], a.defaults))
            pairs += [(x.arg, d) for x, d in zip(a.kwonlyargs, a.kw_defaults) if d is not None]
        for target, v in pairs:
            name = target if isinstance(target, str) else getattr(
                target, "id", getattr(target, "attr", ""))
            if ("period" in name.lower() and isinstance(v, ast.Constant)
                    and isinstance(v.value, (int, float)) and not isinstance(v.value, bool)
                    and v.value):
                found.append(f"{_rel(path)}:{node.lineno}: {name} = {v.value!r}")
    return found


def _home(module) -> Path:
    return Path(inspect.getsourcefile(module)).resolve()


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT)) if ROOT in path.parents else str(path)


# ------------------------------------------------------------------ 8.3 V

def test_the_ev3_battery_is_one_literal_in_the_package():
    found = [f for p in sources() for f in literal_uses(p, 8.3, "8.3")]
    home = _home(params).relative_to(ROOT)
    assert len(found) == 1 and found[0].startswith(f"{home}:"), (
        "8.3 (the EV3 battery) outside twrctl.models.params.EV3_BATTERY_V:\n  "
        + "\n  ".join(found))
    assert params.EV3_BATTERY_V == 8.3 == params.MOTORS["ev3-large"].vmax
    assert implementation.ImplementationSpec().battery == params.EV3_BATTERY_V


def test_the_battery_scanner_sees_a_literal_put_back(tmp_path):
    """A copy of deploy/source.py with its old literal and message back is caught; a
    docstring that mentions 8.3 V and a thesis label are not."""
    src = (PACKAGE / "deploy" / "source.py").read_text(encoding="utf-8")
    old = src.replace("else EV3_BATTERY_V", "else 8.3").replace(
        '"the scenario has no hard saturation: the robot clamps at "',
        '"the scenario has no hard saturation: the robot clamps at 8.3 V "')
    assert old != src
    copy = tmp_path / "source.py"
    copy.write_text(old + '\n\ndef f():\n    """hard 8.3 V"""\n    return "8.35"\n')
    found = literal_uses(copy, 8.3, "8.3")
    assert len(found) == 2 and "the number 8.3" in found[0] and "clamps at 8.3" in found[1], found


# ------------------------------------------------------------------ the period

def test_one_default_controller_period():
    found = [f for p in sources() for f in period_literals(p)]
    home = _home(timing).relative_to(ROOT)
    assert len(found) == 1 and found[0].startswith(f"{home}:") and found[0].endswith(
        ": DEFAULT_PERIOD_S = 0.015"), "default periods:\n  " + "\n  ".join(found)
    assert implementation.ImplementationSpec().period == timing.DEFAULT_PERIOD_S
    assert timing.period_report(None).period_s == timing.DEFAULT_PERIOD_S


def test_the_period_scanner_sees_a_second_default(tmp_path):
    src = _home(implementation).read_text(encoding="utf-8")
    old = src.replace("period: Seconds = DEFAULT_PERIOD_S", "period: Seconds = 0.004")
    assert old != src
    copy = tmp_path / "implementation.py"
    copy.write_text(old + "\nTHESIS_PERIOD_S = 0.004\n\ndef g(period_s=0.01):\n"
                          "    return dict(period=0.02, rate=3)\n")
    found = period_literals(copy)
    assert sorted(f.split(": ", 1)[1] for f in found) == sorted([
        "period = 0.004", "THESIS_PERIOD_S = 0.004", "period_s = 0.01", "period = 0.02"]), found


def test_the_committed_robot_inputs_name_their_period():
    """No committed scenario or study leaves ``implementation.period`` to the default
    (the default moved from 4 ms to the robot's 15 ms; each names its own)."""
    from twrctl.io.schema.yamlload import load_file

    for path in sorted([*(ROOT / "scenarios").rglob("*.yaml")]):
        impl = (load_file(path) or {}).get("implementation")
        if impl is not None:
            assert "period" in impl, f"{path}: implementation without a period"


# ------------------------------------------------------------------ the formats and defaults

def formats_table() -> str:
    """The table of ``lut`` formats, as README.md and docs/guide/tables.md show it."""
    from twrctl.tables.catalog import CATALOG
    from twrctl.tables.formats import REGISTRY

    rows = ["| `lut -f` | file | reads back | what it is |", "|---|---|---|---|"]
    rows += [f"| `{f.name}` | `.{f.suffix}` | {'yes' if REGISTRY[f.name].reader else 'no'} "
             f"| {f.about} |" for f in CATALOG]
    return "\n".join(rows) + "\n"


def _axis(lo, hi, step) -> str:
    return f"{lo:g}:{hi:g}:{step:g}"


def defaults_table() -> str:
    """The table of defaults, as README.md shows it."""
    from twrctl.models.registry import get
    from twrctl.tables.catalog import DEFAULT_FORMAT

    g3, g4 = get("twr").table_grid
    rows = ["| default | value |", "|---|---|",
            f"| the EV3 battery (`implementation.battery`, the `ev3-large` motor's limit) "
            f"| {params.EV3_BATTERY_V:g} V |",
            f"| controller period (`implementation.period`; `deploy` of a scenario without "
            f"one) | {timing.DEFAULT_PERIOD_S * 1e3:g} ms |",
            f"| table format (`lut` without `-f` or `-o`) | {DEFAULT_FORMAT} |",
            f"| table grid (`implementation.grid`, `lut`) | pitch {_axis(*g3)} deg x pitch "
            f"rate {_axis(*g4)} deg/s |"]
    return "\n".join(rows) + "\n"


@pytest.mark.parametrize("page", ["README.md", "docs/guide/tables.md"])
def test_the_formats_table_is_the_catalog(page):
    text = (ROOT / page).read_text(encoding="utf-8")
    assert formats_table() in text, f"{page}: the formats table should read:\n{formats_table()}"


def test_the_defaults_table_is_the_definitions():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert defaults_table() in text, f"README.md: the defaults table should read:\n" \
                                     f"{defaults_table()}"
    # the schema's grid is the TWR plant's table grid (two spellings of one default)
    from twrctl.models.registry import get

    grid = implementation.GridSpec().as_tuples()
    assert grid == tuple(tuple(a) for a in get("twr").table_grid)


def test_every_list_of_formats_is_the_catalog():
    """The command table's ``-f`` list (README, getting started), the CLI's choices and
    the --json contract's ``format`` are the catalog's, in its order."""
    import typing

    from twrctl.api import contract
    from twrctl.cli.options import LutFormat
    from twrctl.tables.budget import SIZED
    from twrctl.tables.catalog import CATALOG, FORMATS
    from twrctl.tables.formats import REGISTRY

    for page in ("README.md", "docs/getting-started.md"):
        assert f"[-f {'/'.join(FORMATS)}]" in (ROOT / page).read_text(encoding="utf-8"), page
    other = (ROOT / "docs" / "guide" / "other-tools.md").read_text(encoding="utf-8")
    assert f"lut -f <{'|'.join(FORMATS)}>" in other
    assert [m.value for m in LutFormat] == list(FORMATS) == list(REGISTRY)
    assert typing.get_args(contract.Lut.model_fields["format"].annotation) == FORMATS
    assert SIZED == tuple(f.name for f in CATALOG if f.on_brick)


def test_the_table_checks_see_a_format_left_out(monkeypatch):
    """A format added to the catalog and missing from the docs, or another battery, fails
    the checks."""
    from twrctl.tables import catalog, formats

    extra = catalog.FormatInfo("npy", ("npy",), "NumPy", False)
    monkeypatch.setattr(catalog, "CATALOG", catalog.CATALOG + (extra,))
    monkeypatch.setitem(formats.REGISTRY, "npy", formats.REGISTRY["mat"])
    assert formats_table() not in (ROOT / "README.md").read_text(encoding="utf-8")
    monkeypatch.setattr(params, "EV3_BATTERY_V", 9.0)
    assert defaults_table() not in (ROOT / "README.md").read_text(encoding="utf-8")
