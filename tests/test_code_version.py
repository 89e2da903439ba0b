"""``code_version()`` follows the numeric source's code, not its comments and docstrings
(issue 24): a comment or docstring edit keeps every cached cell and committed stamp; any
code edit, a string literal's text included, changes the version; the timing tables
(not Python) count byte for byte."""
from __future__ import annotations

import io
import re
import shutil
import tokenize
from pathlib import Path

import pytest

from twrctl.analysis import cache as cache_mod

PKG = Path(cache_mod.__file__).resolve().parents[1]


@pytest.fixture
def copy(tmp_path, monkeypatch):
    """A copy of the package whose code_version() is computed (its cache.py's place)."""
    dst = tmp_path / "twrctl"
    shutil.copytree(PKG, dst, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(cache_mod, "__file__", str(dst / "analysis" / "cache.py"))
    cache_mod.code_version.cache_clear()
    yield dst
    cache_mod.code_version.cache_clear()


def _version() -> str:
    cache_mod.code_version.cache_clear()
    return cache_mod.code_version()


def _numeric_py(root: Path) -> list[Path]:
    return [f for part in ("control", "models", "sim") for f in sorted((root / part).rglob("*.py"))]


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text(encoding="utf-8")
    assert old in text, (path, old)
    path.write_text(text.replace(old, new, 1), encoding="utf-8")


def test_a_comment_or_docstring_edit_keeps_the_version(copy):
    v = _version()
    assert v.startswith(cache_mod.__version__ + "+")
    files = _numeric_py(copy)
    with_doc = [f for f in files if re.search(r'^    """\S', f.read_text(), re.M)]
    assert len(files) > 5 and with_doc
    for f in [f for f in files if f.stat().st_size > 200][:5]:
        # comments: a line of its own, one after a statement, and blank lines
        text = f.read_text(encoding="utf-8")
        end = next(t for t in tokenize.generate_tokens(io.StringIO(text).readline)
                   if t.type == tokenize.NEWLINE and t.string)  # a statement's end
        lines = text.splitlines()
        (row, col) = end.start
        lines[row - 1] = lines[row - 1][:col] + "  # an added comment" + lines[row - 1][col:]
        f.write_text("# a new first line\n\n" + "\n".join(lines) + "\n\n# the end\n",
                     encoding="utf-8")
    # docstrings: a module's, a function's (reworded, and one more line)
    first = with_doc[0]
    m = re.search(r'^    """(\S+)', first.read_text(), re.M)
    _edit(first, f'    """{m.group(1)}', f'    """Reworded: {m.group(1)}\n\n    and more.')
    mod = next(f for f in files if f.read_text().startswith('"""'))
    _edit(mod, '"""', '"""A changed module docstring. ')
    assert _version() == v


def test_a_code_edit_changes_the_version(copy):
    v = _version()
    const = re.compile(r"^([A-Z_]+) = (\d[\d.e+-]*)\s*(#.*)?$", re.M)
    f = next(f for f in _numeric_py(copy) if const.search(f.read_text()))
    m = const.search(f.read_text())
    _edit(f, m.group(0), f"{m.group(1)} = {m.group(2)}1" + (f"  {m.group(3)}" if m.group(3)
                                                            else ""))
    assert _version() != v, (f.name, m.group(0))


def test_a_string_literal_edit_changes_the_version(copy):
    """Text inside a literal is code (the C runtime's lookup source is one), blank lines
    and trailing spaces too; a '#' inside one is not a comment."""
    v = _version()
    f = copy / "tables" / "formats.py"
    text = f.read_text(encoding="utf-8")
    m = re.search(r"\n\n(?=[^\n]*\bvoid\b)", text)  # a blank line inside the C source
    assert m and text.count("'") > 2, "tables/formats.py: no C source literal to edit"
    f.write_text(text[:m.start()] + "\n" + text[m.end():], encoding="utf-8")
    assert _version() != v
    f.write_text(text, encoding="utf-8")
    assert _version() == v
    g = _numeric_py(copy)[0]
    g.write_text(g.read_text(encoding="utf-8") + '\n_X = "a # not a comment"\n',
                 encoding="utf-8")
    w = _version()
    g.write_text(g.read_text(encoding="utf-8").replace("# not a comment", "# other"),
                 encoding="utf-8")
    assert w != v and _version() != w


def test_the_timing_tables_count_byte_for_byte(copy):
    v = _version()
    f = sorted((copy / "data" / "timing").glob("*.json"))[0]
    f.write_bytes(f.read_bytes() + b" ")
    assert _version() != v


def test_python_text_is_the_code_without_comments_and_docstrings():
    src = ('"""module"""\n# c\ndef f(x):  # t\n    """doc\n    more"""\n'
           '    s = """a\n\nb"""\n    return x + 1\nclass A:\n    "d" "e"\n    y = 2\n'
           'z = "not" "doc"\n')
    out = cache_mod._python_text(src)
    assert "doc" not in out.replace('"doc"', "") and "module" not in out
    assert '"""a\n\nb"""' in out and 'z = "not" "doc"' in out and "# " not in out
    assert cache_mod._python_text(src.replace("# t", "# other")) == out
    assert cache_mod._python_text(src.replace("x + 1", "x + 2")) != out
