"""``twrctl reproduce``: every item of the manifest computed and written, in order.

Each item runs on one executor and one cell cache shared by all of them (the soft
limits reuse the tables' cells; a map's cells and a study's are cached as they
arrive, so an interrupted run resumes). Every output is written by the run that
computed it, stamped with the code version its cells were computed with; the
provenance page (:mod:`.provenance`) is written last. Progress goes to a
:class:`Reporter`, with the remaining time estimated from the wall time each item
took in the run that wrote the committed files.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

from ...io.guard.messages import InputError
from .manifest import Item, Manifest, output_path
from .provenance import Stamp, expected_seconds, write_page


def _nothing(*args) -> None:
    return None


@dataclass
class Reporter:
    """What a run says as it goes (every callback optional)."""

    #: (index from 1, items, the item, estimated seconds left for the whole run or None)
    started: Callable[[int, int, Item, float | None], None] = _nothing
    #: (the item, cells done, cells in the item, estimated seconds left for the run)
    cells: Callable[[Item, int, int, float | None], None] = _nothing
    #: (index, items, the item, its wall seconds, estimated seconds left)
    done: Callable[[int, int, Item, float, float | None], None] = _nothing
    log: Callable[[str], None] = _nothing


class Eta:
    """Remaining time: each item's expected seconds, scaled by how this run compares
    with the expected so far (a busier or faster machine)."""

    def __init__(self, expected: list[float | None]):
        self.expected = [e if e is not None and e > 0 else None for e in expected]
        self.actual: list[float | None] = [None] * len(expected)

    def _factor(self) -> float:
        pairs = [(a, e) for a, e in zip(self.actual, self.expected)
                 if a is not None and e is not None]
        if not pairs or sum(e for _, e in pairs) < 1:
            return 1.0
        return min(4.0, max(0.25, sum(a for a, _ in pairs) / sum(e for _, e in pairs)))

    def done(self, i: int, seconds: float) -> None:
        self.actual[i] = seconds

    def left(self, i: int, fraction: float = 0.0) -> float | None:
        """Seconds left with item ``i`` a ``fraction`` done (None: nothing to go by)."""
        rest = self.expected[i:]
        if any(e is None for e in rest):
            return None
        f = self._factor()
        return f * (rest[0] * (1.0 - min(1.0, max(0.0, fraction))) + sum(rest[1:])) \
            if rest else 0.0


@dataclass
class ItemRun:
    item: str
    seconds: float
    outputs: list[Path]
    computed: int = 0  # cells computed in this run
    cached: int = 0  # cells taken from the cache


@dataclass
class ReproduceRun:
    out_dir: Path
    items: list[ItemRun] = field(default_factory=list)
    wall_s: float = 0.0


def default_prepare(problems) -> None:
    """Compile the kernels these problems need before the work (pool workers then fork
    with them compiled), silently."""
    from ...sim import warmup

    warmup.compile_all(warmup.plan(list(problems)))


def estimate(manifest: Manifest, item: Item, workers: int) -> float | None:
    """An item's expected wall seconds: its time in the run that wrote the committed
    files, else its committed cells' compute time over the workers (studies), else
    None."""
    known = expected_seconds(manifest)
    if item.name in known:
        return known[item.name]
    if item.kind == "provenance":
        return 1.0
    if item.kind == "study":
        import json

        import h5py
        import numpy as np
        try:
            with h5py.File(manifest.committed(item.outputs[0]), "r") as f:
                recs = [json.loads(r) or {} for r in np.asarray(f["record"][()]).ravel()]
        except (OSError, KeyError, ValueError):
            return None
        return sum(r.get("elapsed_s") or 0.0 for r in recs) / max(1, workers) + 5.0
    if item.kind == "roa":  # a 10 s run to its verdict: about 0.2 s here
        import h5py
        try:
            with h5py.File(manifest.committed(item.outputs[0]), "r") as f:
                n = f["pitch_deg"].size * f["rate_deg_s"].size * len(f["maps"])
        except (OSError, KeyError, ValueError):
            return None
        return 0.2 * n / max(1, workers) + 5.0
    return None


def check_targets(items: list[Item], out_dir: Path) -> None:
    """Every output of these items can be written, before any work (exit 2 otherwise)."""
    from ...io.guard.targets import check_folder, check_outputs

    check_folder(out_dir, "-o")
    check_outputs({f"-o ({it.name})": output_path(o, out_dir) for it in items
                   for o in it.outputs})


def committed_costs(manifest: Manifest, item: Item, study) -> dict[str, float]:
    """Each cell's compute seconds in the committed file of a study item, by the cell's
    key (empty when nothing is committed)."""
    from .compare import study_records
    try:
        seconds = {labs: rec.get("elapsed_s") for labs, rec in
                   study_records(manifest.committed(item.outputs[0])).items()}
    except (OSError, KeyError, ValueError):
        return {}
    return {c.key: float(seconds[tuple(c.labels)]) for c in study.cells
            if c.key and isinstance(seconds.get(tuple(c.labels)), (int, float))}


def _study(manifest: Manifest, item: Item, out_dir: Path, ex, cache, tick, log,
           prepare) -> ItemRun:
    from ..study import load_study, output_paths, run_study, write_outputs
    from ...sim.warmup import problems_of

    src = item.sources[0]
    st = replace(load_study(manifest.source(src)), source=src)  # its command as typed
    stem = output_path(item.outputs[0], out_dir).with_suffix("")
    paths = output_paths(st, stem)
    if sorted(map(str, paths.values())) != sorted(str(output_path(o, out_dir))
                                                 for o in item.outputs):
        raise InputError(f"{manifest.path}: item {item.name!r}: its outputs are not the "
                         f"study's ({', '.join(str(p) for p in paths.values())})")
    hit = cache.get_many(c.key for c in st.cells if c.key)
    prepare(problems_of(c.resolved for c in st.cells if c.key and c.resolved
                        and c.key not in hit))
    # the costliest searches first, all submitted at once: a 30 s soft cell started last,
    # or one batch waiting for its slowest cell, leaves a worker idle (records unchanged)
    search = st.spec.compute.kind == "max_angle"
    run = run_study(st, ex, cache, progress=lambda d, t, c: tick(d + c, len(st.cells)),
                    cost=committed_costs(manifest, item, st),
                    batch=len(st.cells) if search else None)
    write_outputs(st, run, stem)
    return ItemRun(item.name, 0.0, list(paths.values()), run.computed,
                   run.cached + run.shared)


def _roa(manifest: Manifest, item: Item, out_dir: Path, ex, cache, tick, log,
         prepare) -> ItemRun:
    from ...io.schema.scenario import load
    from ...sim.setup import problem_from_scenario
    from ..roa import load_recipe, run_recipe

    path = manifest.source(item.sources[0])
    rec = load_recipe(path)
    files = [path.parent / rec.scenario] + ([path.parent / rec.compare] if rec.compare
                                            else [])
    prepare([problem_from_scenario(load(f, rec.set), source=str(f)) for f in files])
    out = output_path(item.outputs[0], out_dir)
    maps = run_recipe(path, ex, cache, out, root=manifest.root,
                      progress=tick)
    return ItemRun(item.name, 0.0, [out, out.with_suffix(".png")],
                   sum(m.computed for m in maps), sum(m.cached for m in maps))


def _soft_limits(manifest: Manifest, item: Item, out_dir: Path, ex, cache, tick, log,
                 prepare) -> ItemRun:
    """The soft limits (:mod:`twrctl.analysis.soft_limits`) from the table studies, on
    this run's executor and cache (it reuses their cells)."""
    from .. import soft_limits

    t0 = time.perf_counter()
    studies = [str(manifest.source(s)) for s in item.sources]
    folder = output_path(item.outputs[0], out_dir).parent
    names = {output_path(o, out_dir) for o in item.outputs}
    if names != {folder / "soft-limits.md", folder / "soft-limits.csv"}:
        raise InputError(f"{manifest.path}: item {item.name!r}: its outputs are not the "
                         f"soft limits' ({folder / 'soft-limits.md'}, "
                         f"{folder / 'soft-limits.csv'})")
    cells = soft_limits.compute(studies, log=log, executor=ex, cache=cache)
    soft_limits.write(cells, folder, time.perf_counter() - t0)
    return ItemRun(item.name, 0.0, [output_path(o, out_dir) for o in item.outputs],
                   cached=len({c.key for c in cells if c.key}))  # the tables' searches


RUNNERS = {"study": _study, "roa": _roa, "soft-limits": _soft_limits}


def reproduce(manifest: Manifest, items: list[Item], out_dir: Path | None = None, *,
              executor, cache, report: Reporter | None = None,
              prepare: Callable = default_prepare,
              command: str = "twrctl reproduce") -> ReproduceRun:
    """Compute ``items`` (and write the provenance page when the manifest has one) into
    ``out_dir`` (default: the repository's ``results/``); ``command`` is what the
    provenance page says computed them."""
    report = report or Reporter()
    out_dir = Path(out_dir) if out_dir is not None else manifest.root / "results"
    prov = [i for i in manifest.items if i.kind == "provenance"]
    todo = [i for i in items if i.kind != "provenance"] + prov
    check_targets(todo, out_dir)
    eta = Eta([estimate(manifest, it, executor.workers) for it in todo])
    result = ReproduceRun(out_dir)
    ran: dict[str, Stamp] = {}
    t_all = time.perf_counter()
    for k, it in enumerate(todo):
        report.started(k + 1, len(todo), it, eta.left(k))
        t0 = time.perf_counter()
        if it.kind == "provenance":
            r = ItemRun(it.name, 0.0, [write_page(manifest, it, out_dir, ran)])
        else:
            def tick(d: int, t: int, k=k, it=it) -> None:
                report.cells(it, d, t, eta.left(k, d / t if t else 0.0))
            r = RUNNERS[it.kind](manifest, it, out_dir, executor, cache, tick, report.log,
                                 prepare)
        r.seconds = time.perf_counter() - t0
        ran[it.name] = Stamp(it.name, command, "", seconds=round(r.seconds, 1))
        result.items.append(r)
        eta.done(k, r.seconds)
        report.done(k + 1, len(todo), it, r.seconds, eta.left(k + 1))
    result.wall_s = time.perf_counter() - t_all
    return result
