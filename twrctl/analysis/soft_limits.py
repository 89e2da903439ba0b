"""The soft constraint's limits, rounding-honest, under both solver-failure policies
(issue 24).

For every soft-constraint cell of the thesis's tables (studies/table-6-*.yaml), in
double precision:

* the thesis's value;
* the ``stop`` limit (``controller.on_solver_failure: stop``, the thesis's convention: a
  step whose CARE no solver answers acceptably ends the run), measured from the
  unperturbed start with 1 and 2 BLAS threads and from starts perturbed by
  :data:`PERTURBATION` relative (both signs): where all agree the cell is a number, else
  the range they span (:class:`Limit`), since then rounding, not the robot, decides it.
  The unperturbed 1-thread limit is a full search (the first failure from below); each
  other probe walks the 0.1 deg grid from it (up while its runs stabilise, down until one
  does), which finds the same boundary for a fraction of the runs;
* the ``hold`` limit (the last accepted gain kept: the robot's states decide), and what
  ends its first failing run (its verdict and reason, and how long the gain was held).

What is exactly known already is not run again: the unperturbed 1-thread ``stop`` search
IS the table's cell (its record, taken from the cell cache when a table computed it in
the same run, else computed and cached as the table would); a ``hold`` run is the
``stop`` run until the first step whose CARE no solver answers, so every angle the
``stop`` search saw stabilised is stabilised under ``hold`` (the same trajectory,
nothing held) and the ``hold`` search takes those verdicts instead of running them
(:class:`Seeded`); its first failing run's reason comes from the run the search judged.

    python -m twrctl.analysis.soft_limits -o results/soft-limits   # -> soft-limits.{md,csv}

:func:`compute` and :func:`write` (or :func:`soft_limits`, both) are the library entry
points (``twrctl reproduce`` calls them). Cells with the same physics are computed once.
"""
from __future__ import annotations

import argparse
import csv
import io
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..io.guard.atomic import write_text
from ..io.schema.scenario import validate
from .cache import canonical_json, code_version, scenario_part

STUDIES = ("studies/table-6-1.yaml", "studies/table-6-3.yaml", "studies/table-6-5.yaml",
           "studies/table-6-6.yaml")

#: the relative perturbation of the initial state that probes a limit for rounding
PERTURBATION = 1e-12
#: (relative perturbation of x0, BLAS threads) of the ``stop`` limit's probes
PROBES = ((0.0, 1), (0.0, 2), (PERTURBATION, 1), (-PERTURBATION, 1))

# the independent numpy + scipy implementation, as quoted in issue 24 (double precision,
# Newton-Kleinman + scipy): (table, labels) -> (stop, hold)
INDEPENDENT = {
    ("6.1", "Freezing, soft, Model A", "8.3"): ("16.0 (16.1-16.2 rounding-decided)", "20.3"),
    ("6.1", "Freezing, soft, Model A", "12"): ("", "28.3"),
    ("6.6", "Freezing (Model A)", "soft 8.3 V"): ("16.0 (16.1-16.2 rounding-decided)", "20.3"),
}


@dataclass(frozen=True)
class Limit:
    """A maximum angle measured under rounding probes: the values each probe gave
    (None: even the lowest angle fails). A number when all agree, else a range."""
    values: tuple

    @property
    def known(self) -> list[float]:
        return [v for v in self.values if v is not None]

    @property
    def lo(self) -> float | None:
        return min(self.known) if self.known else None

    @property
    def hi(self) -> float | None:
        return max(self.known) if self.known else None

    @property
    def is_number(self) -> bool:
        """All probes gave the same grid angle (to well within the 0.1 deg grid)."""
        return len(self.known) == len(self.values) and self.hi - self.lo < 0.05

    def text(self) -> str:
        if not self.known:
            return "-"
        return f"{self.lo:.1f}" if self.is_number else f"{self.lo:.1f}-{self.hi:.1f}"

    def holds(self, value: float, tol: float = 1e-9) -> bool:
        """``value`` lies in the range the probes span."""
        return self.lo is not None and self.lo - tol <= value <= self.hi + tol


@dataclass
class Cell:
    """One soft cell of a table and what was measured for it."""
    table: str
    labels: tuple
    thesis: float | None
    resolved: dict
    stop: Limit | None = None
    hold: float | None = None
    hold_first_failing: float | None = None
    hold_failure: str = ""
    hold_reason: str = ""
    hold_held_steps: int | None = None
    hold_longest_s: float | None = None
    extra: dict = field(default_factory=dict)
    key: str | None = None  # the table cell's cache key (its stop search's record)
    compute: dict | None = None  # the table cell's search bounds


def soft_cells(studies=STUDIES) -> list[Cell]:
    """The soft-constraint cells of the studies (skipped cells left out)."""
    from .study import load_study
    out = []
    for path in studies:
        st = load_study(path)
        table = Path(path).stem.removeprefix("table-").replace("-", ".")
        for c in st.cells:
            if c.resolved is None or c.resolved["saturation"]["kind"] != "soft":
                continue
            if c.reference is not None and c.reference.skip:
                continue
            out.append(Cell(table, tuple(c.labels),
                            None if c.reference is None else c.reference.value, c.resolved,
                            key=c.key, compute=c.compute))
    return out


def _physics(resolved: dict) -> str:
    from .study import IGNORED
    return canonical_json(scenario_part(resolved, IGNORED["max_angle"]))


def probe(resolved: dict, policy: str, perturbation: float, threads: int,
          start: float | None = None, stable: tuple = ()) -> dict:
    """One maximum-angle search of a cell: ``policy`` (on_solver_failure), the initial
    state scaled by 1 + ``perturbation``, ``threads`` BLAS threads; from ``start`` (a
    limit found by a full search) a walk on the grid (:func:`walk`). ``stable``: angles
    known to stabilise this very problem (under ``hold``: those the ``stop`` search saw
    stabilised), taken as judged (:class:`Seeded`). With ``policy`` hold, the first
    failing angle's verdict, reason and held steps are those of the run judged there."""
    from dataclasses import replace

    from threadpoolctl import threadpool_limits

    from ..sim.setup import problem_from_scenario
    from .sweep import max_angle
    sc = validate(resolved, source="soft cell")
    p = replace(problem_from_scenario(sc), on_solver_failure=policy, precision="double",
                x0_perturbation=perturbation)
    sw = sc.sweep
    t0 = time.perf_counter()
    with threadpool_limits(threads):
        if start is not None:
            out = {"value": walk(p, start, sw.lo, sw.hi, sw.tol)}
            out["seconds"] = time.perf_counter() - t0
            return out
        ex = Seeded(stable)
        res = max_angle(p, lo=sw.lo, hi=sw.hi, tol=sw.tol, coarse_step=sw.coarse_step,
                        executor=ex)
        out = {"value": res.max_angle_deg, "first_failing": res.first_unstable_deg,
               "monotone": res.monotone, "runs": ex.ran, "seeded": ex.seeded}
        if policy == "hold" and res.first_unstable_deg is not None:
            r = ex.results[res.first_unstable_deg]
            out.update(verdict=str(r.verdict.outcome), reason=r.verdict.reason,
                       held_steps=r.metrics.get("held_steps"),
                       longest_hold_s=r.metrics.get("longest_hold_s"))
    out["seconds"] = time.perf_counter() - t0
    return out


class Seeded:
    """A one-slot, in-process executor for :func:`~.sweep.max_angle`: an angle in
    ``stable`` is answered at once as stabilised; any other is judged here, as
    :func:`~.sweep.judge` does (the same early-stopped run), its result kept in
    ``results`` (the first failing run's reason without running it again). The search's
    answer rests only on verdicts, so it is the one an unseeded search gives."""

    _max_workers = 1

    def __init__(self, stable=()):
        self.stable = {round(float(a), 9) for a in stable}
        self.results: dict[float, object] = {}
        self.ran = self.seeded = 0

    def submit(self, fn, problem, angle_deg: float):
        from concurrent.futures import Future

        from ..sim.engine import simulate
        from .sweep import STABLE, judge
        fut: Future = Future()
        if fn is not judge:  # not the search's judgement: run as asked
            fut.set_result(fn(problem, angle_deg))
            return fut
        if round(angle_deg, 9) in self.stable:
            self.seeded += 1
            fut.set_result((angle_deg, STABLE, None))
            return fut
        try:
            r = simulate(problem.with_pitch(angle_deg), record=False, stop_early=True)
        except Exception as exc:  # noqa: BLE001 - raised again by the search's result()
            fut.set_exception(exc)
            return fut
        self.ran += 1
        self.results[angle_deg] = r
        fut.set_result((angle_deg, r.verdict.outcome, r.verdict.time))
        return fut


def walk(p, start: float, lo: float, hi: float, tol: float) -> float | None:
    """The limit of problem ``p`` near ``start`` on the grid ``lo + k tol``: up from it while
    the next angle stabilises, or down from it until one does (None: none down to lo)."""
    from .sweep import STABLE, judge

    def ok(a: float) -> bool:
        return judge(p, a)[1] == STABLE

    a = start
    if ok(a):
        while round(a + tol, 9) <= hi and ok(round(a + tol, 9)):
            a = round(a + tol, 9)
        return a
    while round(a - tol, 9) >= lo:
        a = round(a - tol, 9)
        if ok(a):
            return a
    return None


def compute(studies=STUDIES, jobs: int = 2, log: Callable[[str], None] = print,
            probes=PROBES, hold: bool = True, executor=None, cache=None) -> list[Cell]:
    """Measure every soft cell (each distinct physics once): the ``stop`` limit under
    ``probes`` and, with ``hold``, the ``hold`` limit and its first failing run.

    ``probes[0]`` must be the unperturbed 1-thread start: that search is the table's cell,
    taken from ``cache`` (the tables' records, when a run computed them on it) or computed
    as the table computes it and put there. ``executor`` (else a local pool of ``jobs``)
    runs the searches; the hold searches take the stop searches' stabilised angles."""
    from .cache import NoCache
    from .executors import LocalExecutor
    if probes[0] != (0.0, 1):
        raise ValueError("the first probe is the table's own search: (0.0, 1)")
    cells = soft_cells(studies)
    unique: dict[str, Cell] = {}
    for c in cells:
        unique.setdefault(_physics(c.resolved), c)
    keys = list(unique)
    cache = NoCache() if cache is None else cache
    results: dict[tuple, dict] = {}
    t0 = time.perf_counter()
    ex = executor or LocalExecutor(jobs=jobs)
    try:
        tables = _table_records(ex, cache, [unique[k] for k in keys], log)
        for k in keys:
            r = tables[unique[k].key]
            results[(k, "stop", 0.0, 1)] = {"value": r.get("value"), "seconds": 0.0,
                                            "table": True}
        stable = {k: tuple(a for a, v in tables[unique[k].key].get("trials", [])
                           if v == "stabilised") for k in keys}
        tasks = ([(k, "hold", 0.0, 1) for k in keys] if hold else []) + \
            [(k, "stop", pert, th) for k in keys for pert, th in probes[1:]]
        starts = {k: results[(k, "stop", 0.0, 1)]["value"] for k in keys}
        # longest first, so no long search runs alone at the end: the hold searches (the
        # angles above the stop limit are theirs to run), then the probes, each by the
        # table search's time (its runs are the same problem's)
        cost = {k: float(tables[unique[k].key].get("elapsed_s") or 0.0) for k in keys}
        tasks.sort(key=lambda t: (t[1] != "hold", -cost[t[0]]))
        _run(ex, tasks, unique, starts, stable, results, log, t0)
    finally:
        if executor is None:
            ex.close()
    for c in cells:
        k = _physics(c.resolved)
        c.stop = Limit(tuple(results[(k, "stop", pert, th)]["value"] for pert, th in probes))
        if hold:
            h = results[(k, "hold", 0.0, 1)]
            c.hold, c.hold_first_failing = h["value"], h["first_failing"]
            c.hold_failure, c.hold_reason = h.get("verdict", ""), h.get("reason", "")
            c.hold_held_steps, c.hold_longest_s = h.get("held_steps"), h.get("longest_hold_s")
    return cells


def _table_records(ex, cache, cells: list[Cell], log) -> dict[str, dict]:
    """The table cells' records (their ``stop`` searches) by cache key: from ``cache``,
    else computed as the table does (:func:`~.study.run.compute_cell`) and cached."""
    from .executors import TaskFailure
    from .study.run import compute_cell, record_problem
    check = record_problem("max_angle")
    hit = cache.get_many((c.key for c in cells), check)
    todo = list({c.key: c for c in cells if c.key not in hit}.values())
    if hit:
        log(f"soft limits: {len(hit)} stop searches are the tables' cells (cached)")
    for i, rec in ex.run(compute_cell, [(c.resolved, c.compute) for c in todo]):
        if isinstance(rec, TaskFailure) or rec.get("status") != "ok":
            msg = rec.error if isinstance(rec, TaskFailure) else rec.get("message")
            raise RuntimeError(f"soft limit of a cell ({', '.join(todo[i].labels)}): {msg}")
        hit[todo[i].key] = rec
        cache.put(todo[i].key, rec)
        log(f"[table cell {', '.join(todo[i].labels)}] stop: {rec['value']} deg "
            f"({rec['elapsed_s']:.1f} s)")
    return hit


def _run(ex, tasks, unique, starts, stable, results, log, t0) -> None:
    """Run the probe ``tasks`` (key, policy, perturbation, threads) into ``results``:
    a hold search seeded with ``stable`` angles, a stop probe a walk from ``starts``."""
    from .executors import TaskFailure
    args = [(unique[k].resolved, pol, pert, th, None, stable[k]) if pol == "hold" else
            (unique[k].resolved, pol, pert, th, starts[k]) for k, pol, pert, th in tasks]
    keep = [i for i, (k, pol, *_) in enumerate(tasks) if pol == "hold" or starts[k] is not None]
    for i in set(range(len(tasks))) - set(keep):  # no limit to walk from
        results[tasks[i]] = {"value": None, "seconds": 0.0}
    tasks, args = [tasks[i] for i in keep], [args[i] for i in keep]
    for n, (i, res) in enumerate(ex.run(probe, args), 1):
        if isinstance(res, TaskFailure):
            raise RuntimeError(f"soft limit of a cell ({tasks[i][1:]}): {res.error}")
        results[tasks[i]] = res
        seeded = f", {res['seeded']} of {res['seeded'] + res['runs']} runs seeded" \
            if "seeded" in res else ""
        log(f"[{n}/{len(tasks)} {time.perf_counter() - t0:.0f} s] {tasks[i][1:]}: "
            f"{res['value']} deg ({res['seconds']:.1f} s{seeded})")


def _f(v) -> str:
    return "-" if v is None else f"{v:.1f}"


def rows(cells: list[Cell]) -> list[dict]:
    """The table's rows (also the CSV's)."""
    out = []
    for c in cells:
        ind = INDEPENDENT.get((c.table, *c.labels), ("", ""))
        out.append({
            "table": c.table, "cell": ", ".join(c.labels), "thesis_deg": c.thesis,
            "stop_deg": c.stop.text() if c.stop else "-",
            "stop_lo_deg": c.stop.lo if c.stop else None,
            "stop_hi_deg": c.stop.hi if c.stop else None,
            "stop_probes_deg": " ".join(_f(v) for v in c.stop.values) if c.stop else "",
            "hold_deg": c.hold, "hold_first_failing_deg": c.hold_first_failing,
            "hold_first_failure": c.hold_failure, "hold_reason": c.hold_reason,
            "hold_held_steps": c.hold_held_steps, "hold_longest_s": c.hold_longest_s,
            "independent_stop": ind[0], "independent_hold": ind[1]})
    return out


def _ends(r: dict) -> str:
    if not r["hold_first_failure"]:
        return "-"
    text = f"{_f(r['hold_first_failing_deg'])} deg: {r['hold_first_failure']}"
    if r["hold_held_steps"]:
        text += (f", gain held {r['hold_held_steps']} steps (longest "
                 f"{r['hold_longest_s']:.3g} s)")
    else:
        text += ", no step held"
    return text


def write(cells: list[Cell], out: Path, seconds: float | None = None) -> list[Path]:
    """``soft-limits.md`` and ``soft-limits.csv`` in ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rs = rows(cells)
    n_range = sum(1 for c in cells if c.stop and not c.stop.is_number)
    probes = ", ".join(f"x0 x (1 {'+' if p >= 0 else '-'} {abs(p):g}), {t} BLAS thread"
                       f"{'s' if t > 1 else ''}" if p else f"unperturbed, {t} BLAS thread"
                       f"{'s' if t > 1 else ''}" for p, t in PROBES)
    lines = [
        "# The soft constraint's limits, under both solver-failure policies",
        "",
        "Regenerate with: `twrctl reproduce --only soft-limits` (it reuses the tables' cells "
        "when they are in the cell cache; also `python -m twrctl.analysis.soft_limits -o "
        "results/soft-limits`).",
        "",
        f"twrctl {code_version()}; {len(cells)} soft-constraint cells"
        + (f"; {seconds:.0f} s" if seconds is not None else "") + ". Double precision "
        "(`controller.precision: double`, the thesis's MATLAB's).",
        "",
        "Columns: the thesis's maximum initial pitch [deg]; twrctl's with "
        "`controller.on_solver_failure: stop` (a step whose CARE no solver answers with a "
        "solution the acceptance rule accepts ends the run, as the thesis's script ends "
        f"where `lqr` fails), measured by {len(PROBES)} probes ({probes}): one number when "
        "all agree, else the range they span (then rounding decides the limit, not the "
        f"robot; {n_range} of {len(cells)} cells); twrctl's with `on_solver_failure: hold` "
        "(the last accepted gain is kept, the robot's states decide); what ends the first "
        "failing angle under `hold`; the independent implementation quoted in issue 24.",
        "",
        "| table | cell | thesis | stop | hold | first failure under hold | independent "
        "(stop / hold) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rs:
        ind = " / ".join(x or "-" for x in (r["independent_stop"], r["independent_hold"]))
        lines.append(f"| {r['table']} | {r['cell']} | {_f(r['thesis_deg'])} | {r['stop_deg']} "
                     f"| {_f(r['hold_deg'])} | {_ends(r)} | {ind if ind != '- / -' else '-'} |")
    if any(r["hold_reason"] for r in rs):
        lines += ["", "The first failing run under `hold`, per cell:", ""]
        for r in rs:
            if r["hold_reason"]:
                lines.append(f"- {r['table']} {r['cell']}, {_f(r['hold_first_failing_deg'])} "
                             f"deg: {r['hold_first_failure']}: {r['hold_reason']}")
    md, cs = out / "soft-limits.md", out / "soft-limits.csv"
    write_text(md, "\n".join(lines) + "\n")
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rs[0]) if rs else ["table"])
    w.writeheader()
    for r in rs:
        w.writerow(r)
    write_text(cs, buf.getvalue())
    return [md, cs]


def soft_limits(out: Path | str = "results/soft-limits", studies=STUDIES, jobs: int = 2,
                log: Callable[[str], None] = print, executor=None,
                cache=None) -> list[Cell]:
    """Compute every soft cell and write the page and its CSV into ``out`` (``executor``
    and ``cache``: see :func:`compute`)."""
    t0 = time.perf_counter()
    cells = compute(studies, jobs=jobs, log=log, executor=executor, cache=cache)
    write(cells, Path(out), time.perf_counter() - t0)
    return cells


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m twrctl.analysis.soft_limits",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("studies", nargs="*", default=list(STUDIES))
    ap.add_argument("-o", "--out", default="results/soft-limits")
    ap.add_argument("-j", "--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    from .cache import open_cache
    with open_cache() as cache:  # the tables' cells: their stop searches
        soft_limits(a.out, a.studies, a.jobs, cache=cache)
    return 0


if __name__ == "__main__":
    sys.exit(main())
