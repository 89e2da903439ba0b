"""The provenance page (``results/tables/README.md``): which command and code version
computed each item, read from the outputs themselves.

Each output says what computed it: a study's and a region of attraction's HDF5 file
(``command``, ``twrctl_version`` attributes; a study's cells also carry the version
each was computed with, so a file whose stamp is not its cells' version says so), the
soft limits' page (its ``twrctl`` line). The page is written by ``twrctl reproduce``
and only by it; its last line keeps, as an HTML comment, each item's command, version
and wall time in JSON, read back for the next run's time estimate.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from .manifest import Item, Manifest, output_path

_BLOB = re.compile(r"<!-- reproduce: (\{.*\}) -->")
#: the libraries whose versions decide the numbers (constraints/reproduce.txt pins them)
NUMERIC_LIBRARIES = ("numpy", "scipy", "numba", "llvmlite", "h5py")
CONSTRAINTS = "constraints/reproduce.txt"


@dataclass
class Stamp:
    """What an item's outputs say computed them."""

    item: str
    command: str  # the command that wrote the files in this folder
    version: str  # the code version in the files ("" if none is there)
    cells_version: str = ""  # the version the cells themselves carry, when it differs
    seconds: float | None = None  # wall time of the run that wrote them
    present: bool = True


def _text(v) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


def file_version(item: Item, out_dir: Path) -> tuple[str, str, bool]:
    """(stamp, the cells' own version if it differs, present) of an item's outputs."""
    import h5py
    import numpy as np

    main = output_path(item.outputs[0], out_dir)
    if not all(output_path(o, out_dir).exists() for o in item.outputs):
        return "", "", False
    if main.suffix == ".h5":
        with h5py.File(main, "r") as f:
            stamp = _text(f.attrs.get("twrctl_version", ""))
            cells = set()
            if "record" in f:
                for r in np.asarray(f["record"][()]).ravel():
                    v = (json.loads(_text(r)) or {}).get("twrctl_version")
                    if v:
                        cells.add(v)
        other = sorted(cells - {stamp})
        return stamp, ", ".join(other), True
    if main.suffix == ".md":
        m = re.search(r"^twrctl (\S+?);", main.read_text(encoding="utf-8"), re.M)
        return (m.group(1) if m else ""), "", True
    return "", "", True


def previous(page: Path) -> dict[str, dict]:
    """The items' records kept in an existing page (empty if there is none)."""
    try:
        m = _BLOB.search(page.read_text(encoding="utf-8"))
    except OSError:
        return {}
    try:
        return json.loads(m.group(1))["items"] if m else {}
    except (ValueError, KeyError, TypeError):
        return {}


def library_versions() -> dict[str, str]:
    from importlib import metadata

    out = {}
    for name in NUMERIC_LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def pinned(root: Path) -> dict[str, str]:
    """``name -> version`` of the constraints file (empty if there is none)."""
    out = {}
    try:
        lines = (root / CONSTRAINTS).read_text(encoding="utf-8").splitlines()
    except OSError:
        return out
    for line in lines:
        m = re.match(r"^\s*([A-Za-z0-9_.-]+)\s*==\s*([^\s;#]+)", line)
        if m:
            out[m.group(1).lower().replace("_", "-")] = m.group(2)
    return out


def stamps(manifest: Manifest, out_dir: Path, ran: dict[str, Stamp],
           before: dict[str, dict]) -> list[Stamp]:
    """Every item's stamp: from this run (``ran``), else from the files and the previous
    page's record of the command that wrote them."""
    out = []
    for it in manifest.items:
        if it.kind == "provenance":
            continue
        version, cells, present = file_version(it, out_dir)
        if it.name in ran:
            s = ran[it.name]
            s.version, s.cells_version, s.present = version, cells, present
        else:
            old = before.get(it.name, {})
            same = old.get("version") == version
            s = Stamp(it.name, old.get("command", "") if same else "", version, cells,
                      old.get("seconds") if same else None, present)
        out.append(s)
    return out


def _files(outputs: list[str]) -> str:
    """``tables/table-6-1.{h5,md,csv,png}``: the outputs under results/, by stem."""
    stems: dict[str, list[str]] = {}
    for o in outputs:
        p = PurePosixPath(o.removeprefix("results/"))
        stems.setdefault(str(p.with_suffix("")), []).append(p.suffix.lstrip("."))
    return ", ".join(f"`{s}.{exts[0]}`" if len(exts) == 1 else f"`{s}.{{{','.join(exts)}}}`"
                     for s, exts in stems.items())


def page(manifest: Manifest, rows: list[Stamp], versions: dict[str, str]) -> str:
    """The provenance page's Markdown."""
    pins = pinned(manifest.root)
    libs = ", ".join(f"{k} {v}" for k, v in versions.items())
    off = [k for k, v in versions.items() if pins and pins.get(k) not in (None, v)]
    lines = [
        "# Provenance of the committed results",
        "",
        "Generated by `twrctl reproduce` (never edited by hand). From the repository's "
        "root, in a venv installed with the pinned versions "
        f"(`pip install -c {CONSTRAINTS} -e .`):",
        "",
        "    twrctl reproduce            # every item below, written into results/",
        "    twrctl reproduce --check    # recompute and compare with these files, "
        "cell by cell",
        "",
        "| item | outputs (under results/) | computed by | code version | wall time |",
        "|---|---|---|---|---|",
    ]
    for s in rows:
        it = manifest.item(s.item)
        outs = _files(it.outputs)
        if not s.present:
            lines.append(f"| {s.item} | {outs} | not in this folder | | |")
            continue
        version = f"`{s.version}`" if s.version else "not stamped"
        if s.cells_version:
            version += f" (its cells: `{s.cells_version}`)"
        cmd = f"`{s.command}`" if s.command else "not recorded"
        secs = "" if s.seconds is None else f"{s.seconds:.0f} s"
        lines.append(f"| {s.item} | {outs} | {cmd} | {version} | {secs} |")
    secs = [s.seconds for s in rows if s.present and s.seconds is not None]
    if secs:
        lines += ["", f"Wall time of these items together: {sum(secs):.0f} s "
                      f"({sum(secs) / 60:.1f} min; `python benchmarks/bench_reproduce.py` "
                      "times the whole `twrctl reproduce --check --no-cache` here)."]
    lines += ["", f"Libraries of the run that wrote this page: {libs}" + (
        f" (not the pinned versions of {CONSTRAINTS} for: {', '.join(off)})" if off else
        (f" (as pinned in {CONSTRAINTS})" if pins else "") + "."), ""]
    blob = {"items": {s.item: {"command": s.command, "version": s.version,
                               "seconds": s.seconds} for s in rows if s.present},
            "libraries": versions}
    lines.append(f"<!-- reproduce: {json.dumps(blob, sort_keys=True)} -->")
    return "\n".join(lines) + "\n"


def write_page(manifest: Manifest, item: Item, out_dir: Path,
               ran: dict[str, Stamp]) -> Path:
    """Write the provenance page of ``out_dir`` (the previous page's records kept for
    the items this run did not compute)."""
    from ...io.guard.atomic import write_text

    target = output_path(item.outputs[0], out_dir)
    before = previous(target)
    text = page(manifest, stamps(manifest, out_dir, ran, before), library_versions())
    write_text(target, text)
    return target


def expected_seconds(manifest: Manifest) -> dict[str, float]:
    """Each item's wall time in the run that wrote the committed files (from the
    committed page; missing items: none)."""
    prov = [i for i in manifest.items if i.kind == "provenance"]
    if not prov:
        return {}
    rec = previous(manifest.committed(prov[0].outputs[0]))
    return {k: float(v["seconds"]) for k, v in rec.items()
            if isinstance(v, dict) and isinstance(v.get("seconds"), (int, float))}

