"""The package's rooms and the direction of their imports (docs/guide/extending.md, "Layout and extending").

Every module of ``twrctl`` is in one room (its first folder under ``twrctl/``), and a
room imports only the rooms below it: ``cli`` > ``api`` > ``deploy`` > ``analysis`` >
``report`` > ``sim`` > ``tables`` > ``io`` > ``models``, ``control``, with the narrower
rules of the layout (``report`` draws plain data: it imports ``io`` only; ``io`` knows
the plants' names and units, nothing else; ``models`` and ``control`` import only
``jit``, numba as the package uses it, which imports nothing of twrctl; the robot's
program, ``deploy/robot``, runs on the brick and imports nothing of twrctl). Every import counts, also one inside a function or under ``TYPE_CHECKING``:
deferring an import changes when it runs, not what the module depends on. Each test
reports every violation it finds in one message.
"""
from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "twrctl"

#: room -> the rooms it may import (besides itself); the order of the docs' "Layout and extending"
MAY_IMPORT = {
    "cli": {"api", "deploy", "analysis", "report", "sim", "tables", "io", "models",
            "control", "jit"},
    # the public API's functions (twrctl/__init__.py re-exports them)
    "api": {"deploy", "analysis", "report", "sim", "tables", "io", "models", "control", "jit"},
    "deploy": {"analysis", "report", "sim", "tables", "io", "models", "control", "jit"},
    "deploy.robot": set(),
    "analysis": {"report", "sim", "tables", "io", "models", "control", "jit"},
    "report": {"io"},
    "sim": {"tables", "io", "models", "control", "jit"},
    "tables": {"io", "models", "control", "jit"},
    "io": {"models"},
    "models": {"jit"},
    "control": {"jit"},
    "jit": set(),  # numba as the package uses it (every room with compiled code)
}
#: the package itself (``twrctl/__init__.py``, the public API) may import every room;
#: a room may take only the version from it
API = "twrctl"
ENTRY = {"twrctl.__main__": "cli"}  # ``python -m twrctl``: the command line's entry


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def room(name: str) -> str | None:
    """The room of a module (None: the package itself, or a module in no room)."""
    if name in ENTRY:
        return ENTRY[name]
    parts = name.split(".")
    if parts[:3] == ["twrctl", "deploy", "robot"]:
        return "deploy.robot"
    if len(parts) >= 2 and parts[1] in MAY_IMPORT:
        return parts[1]
    return None


def _resolve(importer: str, is_package: bool, node: ast.ImportFrom, known) -> list[tuple]:
    """(module, name) targets of ``from X import a, b`` inside the package."""
    if node.level:
        base = importer.split(".")
        base = base[:len(base) - node.level + (1 if is_package else 0)]
        mod = ".".join(base + ([node.module] if node.module else []))
    else:
        mod = node.module or ""
    if mod != API and not mod.startswith(API + "."):
        return []
    return [((f"{mod}.{a.name}" if f"{mod}.{a.name}" in known else mod), a.name)
            for a in node.names]


def imports(name: str, path: Path, known) -> list[tuple]:
    """(line, target module, imported name) of every import of a twrctl module in
    ``path``, at module level or inside a function."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.extend((node.lineno, a.name, None) for a in node.names
                       if a.name == API or a.name.startswith(API + "."))
        elif isinstance(node, ast.ImportFrom):
            out.extend((node.lineno, mod, what)
                       for mod, what in _resolve(name, path.name == "__init__.py", node,
                                                 known))
    return out


def violations() -> list[str]:
    mods = modules()
    found = []
    for name, path in mods.items():
        if name == API:
            continue
        src = room(name)
        where = path.relative_to(PACKAGE.parent)
        if src is None:
            found.append(f"{where}: in no room of the layout (add its room to "
                         "tests/test_layout.py and docs/guide/extending.md)")
            continue
        for line, target, what in sorted(set(imports(name, path, mods)), key=str):
            dst = room(target)
            if target == API:
                if what == "__version__":
                    continue
                found.append(f"{where}:{line}: {src} imports the public API "
                             f"(twrctl.{what or ''}), which sits above every room")
            elif dst is None:
                found.append(f"{where}:{line}: imports {target}, in no room")
            elif dst != src and dst not in MAY_IMPORT[src]:
                found.append(f"{where}:{line}: {src} imports {dst} ({target}): "
                             f"{src} may import only "
                             f"{', '.join(sorted(MAY_IMPORT[src])) or 'nothing of twrctl'}")
    return list(dict.fromkeys(found))  # one line per import, not per imported name


def cycles() -> list[list[str]]:
    """Circles among the modules; an import inside a function closes a circle too (it
    only postpones it to the first call)."""
    mods = modules()
    return circles({n: sorted({t for _, t, _ in imports(n, p, mods)
                               if t in mods and t != API}) for n, p in mods.items()})


def circles(graph: dict[str, list[str]]) -> list[list[str]]:
    """Strongly connected components of more than one node, or a node reaching itself."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def strong(v):  # Tarjan
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph[v]:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            strong(v)
    return out


def private_uses() -> list[str]:
    """``from twrctl.x import _name`` and ``x._name`` in another module: a private name
    used across modules (make it public, in the room where it belongs)."""
    mods = modules()
    found = []
    for name, path in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        where = path.relative_to(PACKAGE.parent)
        aliases = set()  # names bound to a twrctl module in this file
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                for mod, what in _resolve(name, path.name == "__init__.py", node, mods):
                    private = what.startswith("_") and not what.startswith("__")
                    if private and mod != name:
                        found.append(f"{where}:{node.lineno}: {mod}.{what}")
                    if f"{mod}.{what}" in mods or mod == f"{API}.{what}":
                        aliases.add(next(a.asname or a.name for a in node.names
                                         if a.name == what))
            elif isinstance(node, ast.Import):
                aliases |= {a.asname for a in node.names
                            if a.asname and a.name.startswith(API + ".")}
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and node.attr.startswith("_")
                    and not node.attr.startswith("__")):
                found.append(f"{where}:{node.lineno}: {node.value.id}.{node.attr}")
    return found


def test_no_private_names_used_across_modules():
    found = private_uses()
    assert not found, ("private names used outside their module:\n  "
                       + "\n  ".join(found))


def test_every_module_is_in_a_room_and_imports_only_rooms_below_it():
    found = violations()
    assert not found, (f"{len(found)} import(s) against the layout:\n  "
                       + "\n  ".join(found))


def test_no_import_circles():
    found = cycles()
    assert not found, ("modules that import each other:\n  "
                       + "\n  ".join(" <-> ".join(c) for c in found))


def test_the_checker_sees_a_wrong_arrow(tmp_path):
    """The rules catch what they are meant to: an upward import inside a function,
    a relative import, an import of the API, and a room importing nothing."""
    mods = {"twrctl.sim.x": None, "twrctl.analysis.sweep": None, "twrctl.sim": None}
    src = tmp_path / "x.py"
    src.write_text("def f():\n    from ..analysis.sweep import max_angle\n"
                   "from .. import simulate\nimport twrctl.models.twr\n")
    found = imports("twrctl.sim.x", src, mods)
    assert (2, "twrctl.analysis.sweep", "max_angle") in found
    assert (3, "twrctl", "simulate") in found
    assert (4, "twrctl.models.twr", None) in found
    assert "analysis" not in MAY_IMPORT["sim"] and MAY_IMPORT["models"] == {"jit"}
    assert circles({"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"], "e": ["e"]}) \
        == [["a", "b", "c"], ["e"]]
    assert circles({"a": ["b"], "b": []}) == []
    assert room("twrctl.deploy.robot.lut") == "deploy.robot" and room("twrctl.foo") is None


# --- the io room's folders (written by tools/split_io.py; edit it there) ---
#: the io room's folders, by format (a reader finds a format by its folder), and the
#: folders each may import besides itself (docs/guide/extending.md)
IO_FOLDERS = {
    "export": {"hdf5", "schema", "guard"},
    "hdf5": {"schema", "guard"},
    "schema": {"guard"},
    "guard": set(),
}


def io_folder_violations() -> list[str]:
    """Every io module in a folder of :data:`IO_FOLDERS`, importing only the folders
    its folder may (any import: in a function, relative, ``from twrctl.io import x``)."""
    mods = modules()
    found = []
    for name, path in mods.items():
        parts = name.split(".")
        if parts[:2] != ["twrctl", "io"] or len(parts) == 2:
            continue
        where = path.relative_to(PACKAGE.parent)
        src = parts[2]
        if src not in IO_FOLDERS or len(parts) == 3 and path.name != "__init__.py":
            found.append(f"{where}: in no folder of io (one of {', '.join(IO_FOLDERS)})")
            continue
        for line, target, _ in sorted(set(imports(name, path, mods)), key=str):
            t = target.split(".")
            if t[:2] != ["twrctl", "io"] or len(t) < 3:
                continue
            if t[2] != src and t[2] not in IO_FOLDERS[src]:
                found.append(f"{where}:{line}: io/{src} imports io/{t[2]} ({target}): "
                             f"io/{src} may import only "
                             f"{', '.join(sorted(IO_FOLDERS[src])) or 'no other io folder'}")
    return list(dict.fromkeys(found))


def test_io_modules_sit_in_folders_that_import_only_folders_below():
    found = io_folder_violations()
    assert not found, (f"{len(found)} io module(s) against the io folders:\n  "
                       + "\n  ".join(found))


def test_the_io_checker_sees_a_wrong_arrow(tmp_path, monkeypatch):
    """A guard module importing the schema, and a module left directly in io/, are caught."""
    pkg = tmp_path / "twrctl"
    (pkg / "io" / "guard").mkdir(parents=True)
    (pkg / "io" / "schema").mkdir()
    for f in ("__init__.py", "io/__init__.py", "io/guard/__init__.py", "io/schema/__init__.py",
              "io/schema/scenario.py", "io/loose.py"):
        (pkg / f).write_text("")
    (pkg / "io" / "guard" / "messages.py").write_text(
        "def f():\n    from ..schema.scenario import load\n")
    import sys
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", pkg)
    found = io_folder_violations()
    assert any("io/guard/messages.py:2: io/guard imports io/schema" in f for f in found), found
    assert any("io/loose.py: in no folder of io" in f for f in found), found
    assert len(found) == 2, found
# --- end of the io room's folders ---
