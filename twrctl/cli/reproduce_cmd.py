"""``twrctl reproduce``: every committed result regenerated (or checked) by one command."""
from __future__ import annotations

import contextlib
import shutil
import tempfile
import time
from pathlib import Path
from typing import List, Optional

import typer

from .app import UserError, announce_compile, app, guarded, note
from .options import progress, quiet
from .out import line
from .study_cmd import CacheOpt, JobsOpt, resources


def duration(seconds: float | None) -> str:
    """``45 s``, ``12 min 30 s``, ``1 h 05 min`` (``unknown`` for None)."""
    if seconds is None:
        return "unknown"
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def _left(seconds: float | None) -> str:
    return "time left unknown" if seconds is None else f"about {duration(seconds)} left"


class _Lines:
    """The run's progress on stderr: a line per item, and on a terminal a bar of its
    cells (elsewhere a line at most every ``every`` seconds)."""

    def __init__(self, bar, plain: bool, every: float = 60.0):
        self.bar, self.plain, self.every = bar, plain, every
        self.task = None
        self.last = 0.0

    def started(self, i, n, item, left):
        src = f" ({', '.join(item.sources)})" if item.sources else ""
        note(f"[{i}/{n}] {item.name}{src}: {_left(left)}")
        self.task = self.bar.add_task(item.name, total=None)
        self.last = time.monotonic()

    def cells(self, item, done, total, left):
        self.bar.update(self.task, completed=done, total=total or None,
                        description=f"{item.name} ({_left(left)})")
        if self.plain and time.monotonic() - self.last >= self.every:
            self.last = time.monotonic()
            note(f"  {item.name}: {done}/{total} cells, {_left(left)}")

    def done(self, i, n, item, seconds, left):
        self.bar.update(self.task, visible=False)
        note(f"[{i}/{n}] {item.name}: done in {duration(seconds)}"
             + (f", {_left(left)}" if i < n else ""))

    def log(self, message):
        note(f"  {message}")


@contextlib.contextmanager
def _folder(path: Path | None, temporary: bool, prefix: str):
    """``path``, or a temporary folder removed afterwards when ``temporary``."""
    if path is not None or not temporary:
        yield path
        return
    tmp = Path(tempfile.mkdtemp(prefix=prefix))
    try:
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _list(manifest) -> None:
    from ..analysis.reproduce.run import estimate

    for it in manifest.items:
        est = estimate(manifest, it, 2)
        line(f"{it.name:24s} {it.kind:12s} {', '.join(it.sources) or '-'}  "
             f"-> {', '.join(it.outputs)}  ({duration(est)} last time)")


@app.command("reproduce")
@guarded
def reproduce_cmd(
    output: Optional[Path] = typer.Option(None, "-o", "--output",
                                          help="Results folder to write: results/X is "
                                               "written as DIR/X (default: the "
                                               "repository's results/; with --check a "
                                               "temporary folder)."),
    only: Optional[List[str]] = typer.Option(None, "--only", metavar="NAME",
                                             help="Only these items of the manifest "
                                                  "(repeatable, or comma-separated; "
                                                  "--list names them)."),
    check: bool = typer.Option(False, "--check", help="Recompute and compare with the "
                                                     "committed results cell by cell "
                                                     "(angles within 0.05 deg, verdicts "
                                                     "exactly); exit 1 naming every cell "
                                                     "that differs."),
    list_items: bool = typer.Option(False, "--list", help="List the items and exit."),
    jobs: Optional[int] = JobsOpt,
    cache_dir: Optional[Path] = CacheOpt,
    no_cache: bool = typer.Option(False, "--no-cache", help="Start from an empty cell "
                                                           "cache (a temporary one, shared "
                                                           "by the items, removed after)."),
    manifest_path: Optional[Path] = typer.Option(None, "--manifest",
                                                 help="The manifest (default "
                                                      "results/manifest.yaml here)."),
):
    """Regenerate every committed result under results/ from its study files, or --check
    that the current code computes what is committed."""
    from ..analysis.reproduce import Reporter, check as compare, load_manifest, reproduce

    manifest = load_manifest(manifest_path)
    if list_items:
        _list(manifest)
        return
    items = manifest.select(only)
    if output is not None and output.exists() and not output.is_dir():
        raise UserError(f"-o {output}: is a file; expected a folder for the results")
    command = "twrctl reproduce" + "".join(f" --only {o}" for o in only or [])
    t0 = time.perf_counter()
    with _folder(cache_dir, no_cache, "twrctl-cache-") as cache_at, \
            _folder(output, check, "twrctl-reproduce-") as out_dir:
        out_dir = out_dir or manifest.root / "results"
        with resources("local", jobs, None, None, cache_at, False) as (ex, cache), \
                progress("reproduce", quiet(), "{task.completed}/{task.total} cells") as bar:
            lines = _Lines(bar, quiet())
            run = reproduce(manifest, items, out_dir, executor=ex, cache=cache,
                            report=Reporter(lines.started, lines.cells, lines.done,
                                            lines.log),
                            prepare=lambda problems: announce_compile(*problems),
                            command=command)
        times = ", ".join(f"{r.item} {duration(r.seconds)}" for r in run.items)
        if not check:
            line(f"reproduced {len(run.items)} item(s) in {duration(run.wall_s)} into "
                 f"{out_dir}: {times}")
            return
        note(f"computed {len(run.items)} item(s) in {duration(run.wall_s)}: {times}")
        res = compare(manifest, items, out_dir)
    for d in res.differences:
        line(d.line())
    wall = duration(time.perf_counter() - t0)
    kept = f"; recomputed files in {output}" if output is not None else ""
    if res.differences:
        line(f"reproduce --check: {len(res.differences)} of {res.compared} cells differ "
             f"({len(res.items)} items, {wall}){kept}")
        raise typer.Exit(1)
    line(f"reproduce --check: {res.compared} cells of {len(res.items)} items equal the "
         f"committed ones (angles within 0.05 deg, verdicts exact) in {wall}{kept}")
