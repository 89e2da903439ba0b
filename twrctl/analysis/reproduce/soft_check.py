"""A committed soft-limits row checked by its bracket, not searched again (CI's sample).

A row of ``results/soft-limits/soft-limits.csv`` says, for one soft-constraint cell:
the ``stop`` limit each rounding probe found (``stop_probes_deg``, in the order of
:data:`~twrctl.analysis.soft_limits.PROBES`) and their range, the ``hold`` limit, and
the angle and verdict that end it. Searching them again costs 70-170 s a row; checking
them costs one run on each side of each limit:

* each ``stop`` probe (perturbation, BLAS threads) stabilises at its committed limit and
  fails one grid step (the study's ``sweep.tol``) above it; the unperturbed 1-thread
  probe's failing run ends as the committed table's cell says (its verdict at the first
  failing angle); the range columns are the probes' min and max;
* under ``hold`` the committed limit stabilises, and the committed first failing angle
  (one grid step above) fails with the committed verdict (a limit at the search's upper
  bound has no failing angle);
* the thesis's column is the study's reference.

A wrong committed number fails one of these (a limit too low: the run above it
stabilises; too high: the run at it fails; a wrong verdict: the failing run's
differs). What it does not re-prove is that no angle below a limit fails (the full
search's coarse scan): ``twrctl reproduce --check`` does. Runs are shared between rows
of the same physics (Table 6.6 repeats cells of 6.1).
"""
from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from .compare import ANGLE_TOL_DEG, Difference, parse_value, shown

TABLE = "soft-limits"


@dataclass(frozen=True)
class Row:
    """One committed row, as written."""

    table: str  # "6.1"
    cell: str  # the study cell's labels, ", "-joined
    values: dict

    @property
    def name(self) -> str:
        return f"{self.table}, {self.cell}"


def read_rows(path: Path) -> list[Row]:
    with open(path, newline="", encoding="utf-8") as fh:
        return [Row(r["table"], r["cell"], r) for r in csv.DictReader(fh)]


@dataclass
class Runs:
    """Verdicts of single runs, shared by the rows checked in one process."""

    done: dict = field(default_factory=dict)
    seconds: float = 0.0
    count: int = 0
    log: list = field(default_factory=list)  # (policy, perturbation, threads, angle, s)

    def outcome(self, resolved: dict, policy: str, perturbation: float, threads: int,
                angle: float) -> str:
        """The verdict (outcome) of one early-stopped run at ``angle``, as the search
        judges it (:func:`~twrctl.analysis.sweep.judge`)."""
        from threadpoolctl import threadpool_limits

        from ...io.schema.scenario import validate
        from ...sim.setup import problem_from_scenario
        from ..cache import canonical_json
        from ..sweep import judge
        key = (canonical_json(resolved), policy, perturbation, threads, round(angle, 9))
        if key not in self.done:
            t0 = time.perf_counter()
            p = replace(problem_from_scenario(validate(resolved, source="soft cell")),
                        on_solver_failure=policy, precision="double",
                        x0_perturbation=perturbation)
            with threadpool_limits(threads):
                self.done[key] = str(judge(p, angle)[1])
            self.seconds += time.perf_counter() - t0
            self.count += 1
            self.log.append((policy, perturbation, threads, angle,
                             round(time.perf_counter() - t0, 2), self.done[key]))
        return self.done[key]


def _num(v) -> float | None:
    x = parse_value(v)
    return x if isinstance(x, float) else None


def expectations(row: Row, lo: float, hi: float, tol: float, probes,
                 table_ending: str | None = None) -> list[tuple]:
    """The runs a row's numbers imply: (part, column, policy, perturbation, threads,
    angle, expected outcome: ``"stabilised"``, ``"fails"`` or a verdict); the part is
    :func:`parts`'s name of the bracket. ``table_ending``: the verdict the unperturbed
    1-thread probe's failing run must end with."""
    from ..sweep import STABLE
    ok = str(STABLE)
    v = row.values
    out = []
    vals = [parse_value(x) for x in (v.get("stop_probes_deg") or "").split()]
    for (pert, threads), val in zip(probes, vals):
        part = f"stop {probe_name(pert, threads)}"
        col = f"stop_probes_deg ({probe_name(pert, threads)})"
        if not isinstance(val, float):  # no angle stabilises: the lowest fails
            out.append((part, col, "stop", pert, threads, lo, "fails"))
            continue
        out.append((part, col, "stop", pert, threads, val, ok))
        if round(val + tol, 9) <= hi:
            end = table_ending if (pert, threads) == (0.0, 1) and table_ending else "fails"
            out.append((part, col, "stop", pert, threads, round(val + tol, 9), end))
    hold, first = _num(v.get("hold_deg")), _num(v.get("hold_first_failing_deg"))
    if hold is not None:
        out.append(("hold", "hold_deg", "hold", 0.0, 1, hold, ok))
    elif first is None:
        out.append(("hold", "hold_deg", "hold", 0.0, 1, lo, "fails"))
    if first is not None:
        out.append(("hold", "hold_first_failing_deg", "hold", 0.0, 1, first,
                    (v.get("hold_first_failure") or "").strip() or "fails"))
    return out


def probe_name(perturbation: float, threads: int) -> str:
    """``+0, 1 thread``, ``-1e-12, 1 thread``, ``+0, 2 threads``."""
    return f"{perturbation:+g}, {threads} thread{'s' if threads > 1 else ''}"


def parts(probes=None) -> list[str]:
    """A row's brackets, each checked on its own (a CI sample may take any of them):
    one per ``stop`` probe, and the ``hold`` limit. The numbers' consistency (no run)
    comes with the first."""
    from ..soft_limits import PROBES
    return [f"stop {probe_name(p, t)}" for p, t in (PROBES if probes is None else probes)] \
        + ["hold"]


def consistency(row: Row, thesis: float | None, hi: float, tol: float,
                n_probes: int) -> list[Difference]:
    """What a row's numbers must say of each other (no run needed)."""
    from ..soft_limits import Limit
    v, out = row.values, []

    def diff(column: str, what: str, committed, computed) -> None:
        out.append(Difference(TABLE, row.name, column, what, shown(committed),
                              shown(computed)))

    vals = [parse_value(x) for x in (v.get("stop_probes_deg") or "").split()]
    if len(vals) != n_probes:
        diff("stop_probes_deg", "probes", v.get("stop_probes_deg"), f"{n_probes} values")
        return out
    lim = Limit(tuple(x if isinstance(x, float) else None for x in vals))
    for column, want in (("stop_lo_deg", lim.lo), ("stop_hi_deg", lim.hi)):
        got = _num(v.get(column))
        if (got is None) != (want is None) or (got is not None and
                                               abs(got - want) > ANGLE_TOL_DEG):
            diff(column, "the probes' " + column[5:7], got, want)
    if (v.get("stop_deg") or "").strip() != lim.text():
        diff("stop_deg", "the probes' limit", v.get("stop_deg"), lim.text())
    c = _num(v.get("thesis_deg"))
    if (c is None) != (thesis is None) or (c is not None and abs(c - thesis) > 1e-9):
        diff("thesis_deg", "the study's reference", c, thesis)
    hold, first = _num(v.get("hold_deg")), _num(v.get("hold_first_failing_deg"))
    if hold is not None and first is None and hold < hi - 1e-9:
        diff("hold_first_failing_deg", "a limit below the search's top fails above",
             None, round(hold + tol, 9))
    if hold is not None and first is not None and abs(first - hold - tol) > 1e-6:
        diff("hold_first_failing_deg", "one grid step above the hold limit", first,
             round(hold + tol, 9))
    if first is None and (v.get("hold_first_failure") or "").strip():
        diff("hold_first_failure", "no failing angle, no verdict",
             v.get("hold_first_failure"), None)
    return out


def check_row(row: Row, cell, runs: Runs, table_ending: str | None = None,
              probes=None, only: list[str] | None = None) -> list[Difference]:
    """Every difference between a committed row and what the code computes at its
    brackets (:mod:`this module <.soft_check>`'s rules); ``cell`` is its
    :class:`~twrctl.analysis.soft_limits.Cell` (the study's resolved scenario),
    ``table_ending`` the committed table cell's verdict at its first failing angle;
    ``only``: these :func:`parts` (default all)."""
    from ...io.schema.scenario import validate
    from ..soft_limits import PROBES
    from ..sweep import STABLE
    probes = PROBES if probes is None else probes
    names = parts(probes)
    only = names if only is None else only
    sw = validate(cell.resolved, source="soft cell").sweep  # the soft limits' bounds
    lo, hi, tol = float(sw.lo), float(sw.hi), float(sw.tol)
    diffs = consistency(row, cell.thesis, hi, tol, len(probes)) if names[0] in only else []
    for part, column, policy, pert, threads, angle, want in expectations(
            row, lo, hi, tol, probes, table_ending):
        if part not in only:
            continue
        got = runs.outcome(cell.resolved, policy, pert, threads, angle)
        bad = (got == str(STABLE)) if want == "fails" else (got != want)
        if bad:
            what = f"{policy} run at {angle:g} deg"
            diffs.append(Difference(TABLE, row.name, column, what,
                                    "a failure" if want == "fails" else want, got))
    return diffs


def soft_row_cells(studies) -> dict[tuple[str, str], object]:
    """The soft cells of the studies by (table, cell) as the CSV names them."""
    from ..soft_limits import soft_cells
    return {(c.table, ", ".join(c.labels)): c for c in soft_cells(studies)}


#: a bracket's cost in units of the table search of its cell (its committed compute
#: time): one run at the limit, which stabilises over the whole judged window, and
#: one above it; a ``hold`` run above the limit keeps going on the held gain until the
#: robot falls. Measured on Table 6.1 "Freezing with EKF, soft, Model AB, 12" (search
#: 38 s; a stop bracket 10.8 + 2.6 s, the hold one 10.6 + 31.6 s, the same load),
#: rounded up.
COST_STOP, COST_HOLD = 0.5, 1.5


def part_cost(part: str, table_record: dict | None) -> float:
    """A bracket's expected seconds, from the committed table search of its cell."""
    t = float((table_record or {}).get("elapsed_s") or 0.0)
    if not math.isfinite(t) or t <= 0:
        t = 20.0  # no committed search to go by: a typical soft cell's
    return t * (COST_HOLD if part == "hold" else COST_STOP)
