"""The soft constraint's limits as the dynamics set them, cell by cell (issue 17).

For every soft-constraint cell of the thesis's tables (studies/table-6-*.yaml) this
puts side by side: the thesis's value, twrctl's maximum angle with the default
engine (extended precision where double cannot decide a step), the same search in
double precision only (``controller.precision: double``, what twrctl reported
before), and the independent implementation's figures quoted in the issue; and it
says what decides each limit, from the first failing angle's verdict: the robot
not returning (``not settled``: it falls, the pitch is clamped at 90 deg), a state
leaving its bound (``diverged``; x6 has its own ``criterion.x6_bound``, off by
default), or a step no precision certifies (``controller failure``).

    python -m twrctl.analysis.soft_limits            # -> results/soft-limits/soft-limits.{md,csv}

The default-engine limits come from the tables' own study cells (cached, so after
``twrctl study studies/table-6-*.yaml`` this only computes the double-precision
searches and one run per cell at its first failing angle).
"""
from __future__ import annotations

import argparse
import csv
import io
import sys
import time
from pathlib import Path

from ..io.atomic import write_text
from ..io.scenario import validate
from ..sim.engine import simulate
from ..sim.result import Verdict
from ..sim.setup import problem_from_scenario
from .cache import code_version, open_cache
from .executors import make_executor
from .study import load_study, run_study

STUDIES = ("studies/table-6-1.yaml", "studies/table-6-3.yaml", "studies/table-6-5.yaml",
           "studies/table-6-6.yaml")

# the independent numpy + scipy implementation (warm-started Newton-Kleinman, written
# separately), as quoted in issue 17: (table, labels) -> largest angle it stabilised
INDEPENDENT = {
    ("6.1", "Freezing, soft, Model A", "8.3"): "stable at 16.1",
    ("6.1", "Freezing, soft, Model A", "12"): "stable at 20.1",
    ("6.6", "Freezing (Model A)", "soft 8.3 V"): "stable at 16.1",
    ("6.5", "Freezing, soft"): "stable at 86.6",
}

DECIDES = {
    Verdict.NOT_SETTLED: "the robot: it does not return to upright (falls)",
    Verdict.DIVERGED: "a state past its bound",
    Verdict.CONTROLLER_FAILURE: "no precision certifies a stabilising CARE solution",
    Verdict.ESTIMATOR_FAILURE: "the Kalman filter's CARE",
    Verdict.STABILISED: "non-monotone: stabilised again above",
}


def soft_cells(path: str):
    """(table, labels, cell) of the soft-constraint cells of one study."""
    st = load_study(path)
    table = Path(path).stem.removeprefix("table-").replace("-", ".")
    for c in st.cells:
        if c.resolved is not None and c.resolved["saturation"]["kind"] == "soft" and \
                not (c.reference is not None and c.reference.skip):
            yield st, table, c


def _outcome_at(record: dict, angle: float | None) -> str:
    """The search's verdict at ``angle`` (from its trials)."""
    for a, outcome in record.get("trials", []):
        if angle is not None and abs(a - angle) < 1e-9:
            return outcome
    return ""


def _first_failure(resolved: dict, angle: float | None):
    """Verdict and solver statistics at the first failing angle (early stop, as a sweep)."""
    if angle is None:
        return None
    p = problem_from_scenario(validate(resolved, source="cell")).with_pitch(angle)
    return simulate(p, record=False, stop_early=True)


def run(studies=STUDIES, out: Path = Path("results/soft-limits"), jobs: int = 2,
        detail: bool = False, log=print) -> dict:
    """``detail``: also rerun the first failing angle for its verdict's reason (x6, cond,
    the extended-precision steps); otherwise the outcomes come from the searches."""
    t0 = time.perf_counter()
    cache = open_cache(None)
    ex = make_executor("local", jobs=jobs)
    try:
        rows = _rows(studies, ex, cache, detail, log)
    finally:
        ex.close()
        cache.close()
    write_outputs(rows, out, time.perf_counter() - t0)
    return {"rows": rows}


def _rows(studies, ex, cache, detail: bool, log) -> list[dict]:
    rows = []
    for path in studies:
        st = load_study(path)
        st_d = load_study(path, ["controller.precision=double"])
        rec = run_study(st, ex, cache).records  # the default engine, from the cache
        rec_d = run_study(st_d, ex, cache).records  # double precision only
        by_index = {c.index: (r or {}, rd or {}) for c, r, rd in zip(st.cells, rec, rec_d)}
        for _, table, c in soft_cells(path):
            r, dbl = by_index[c.index]
            fail = _first_failure(c.resolved, r.get("first_unstable_deg")) if detail else None
            lab = tuple(c.labels)
            ref = c.reference
            row = {
                "table": table, "cell": ", ".join(lab),
                "thesis_deg": None if ref is None else ref.value,
                "twrctl_deg": r.get("value"),
                "double_deg": dbl.get("value"),
                "independent": INDEPENDENT.get((table, *lab), ""),
                "first_failing_deg": r.get("first_unstable_deg"),
                "decided_by": _outcome_at(r, r.get("first_unstable_deg")),
                "reason": "" if fail is None else fail.verdict.reason,
                "extended_steps_at_failure": 0 if fail is None else
                fail.solver_stats.get("care_extended_solves", 0),
                "peak_x6_at_failure_V": None if fail is None else fail.metrics.get("peak_x6_V"),
                "double_first_failing_deg": dbl.get("first_unstable_deg"),
                "double_decided_by": _outcome_at(dbl, dbl.get("first_unstable_deg")),
            }
            rows.append(row)
            log(f"{table} {row['cell']}: thesis {row['thesis_deg']}, twrctl "
                f"{row['twrctl_deg']}, double {row['double_deg']} -> {row['decided_by']}")
    return rows


def _f(v) -> str:
    return "-" if v is None else f"{v:.1f}"


def _note(r: dict) -> str:
    what = DECIDES.get(r["decided_by"], r["decided_by"])
    moved = (None if r["twrctl_deg"] is None or r["double_deg"] is None
             else r["twrctl_deg"] - r["double_deg"])
    text = f"decided by {what}"
    if r["first_failing_deg"] is not None:
        text += f" at {_f(r['first_failing_deg'])} deg"
        if r["peak_x6_at_failure_V"] is not None:
            text += f" (x6 up to {r['peak_x6_at_failure_V']:.2g} V"
            text += (f", {r['extended_steps_at_failure']} extended-precision steps)"
                     if r["extended_steps_at_failure"] else ")")
    if moved is not None and abs(moved) > 1e-9:
        text += (f"; extended precision moves the limit by {moved:+.1f} deg: in double the "
                 f"search stops at {_f(r['double_first_failing_deg'])} deg with "
                 f"'{r['double_decided_by']}' (a step double cannot certify)")
    elif moved is not None:
        text += ("; extended precision does not move it: the double-precision search fails "
                 f"first at the same angle, with '{r['double_decided_by']}'")
    return text


def write_outputs(rows: list[dict], out: Path, seconds: float) -> None:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    moved = [r["twrctl_deg"] - r["double_deg"] for r in rows
             if r["twrctl_deg"] is not None and r["double_deg"] is not None]
    decided = sorted({r["decided_by"] for r in rows})
    summary = (f"Extended precision moves {sum(abs(d) > 1e-9 for d in moved)} of {len(moved)} "
               f"limits, by {min(moved):+.1f} to {max(moved):+.1f} deg; the first failing "
               f"angles end in: {', '.join(decided)}." if moved else "")
    lines = [
        "# The soft constraint's limits and what decides them",
        "",
        "Regenerate with: `python -m twrctl.analysis.soft_limits` (after `twrctl study "
        "studies/table-6-*.yaml`, whose cached cells it reuses).",
        "",
        f"twrctl {code_version()}; {len(rows)} soft-constraint cells; {seconds:.0f} s.",
        "",
        summary,
        "",
        "Columns: the thesis's maximum initial pitch [deg]; twrctl's with the default "
        "engine (a step the double-precision tracker and scipy cannot certify is solved "
        "and certified in extended precision, `controller.precision: extended`); twrctl "
        "in double precision only (`controller.precision: double`); the independent "
        "numpy + scipy implementation quoted in issue 17 (largest angle it stabilised); "
        "what decides the limit, from the verdict of the first failing angle.",
        "",
        "'No precision certifies' means: at that step neither the double-precision tracker, "
        "scipy's solver, nor the extended-precision solver (fixed-point residual, at least "
        "256 fractional bits and 150 more than cond(P) needs; Newton correction from the "
        "closed loop's Lyapunov operator factorised in double) found a solution with a "
        "Lyapunov certificate. In the case examined (Model A, 8.3 V, 18.0 deg) x6 grows to "
        "8.8e28 V and cond(P) to 2e62; one mode of the closed loop comes within about 1e-13 "
        "of the imaginary axis, the Lyapunov operator's cond passes 1e16 and the "
        "double-precision correction stops contracting. A solver with the Lyapunov solve in extended precision too would "
        "go further; what then ends the run (the robot falling, or x6 without bound) is not "
        "measured here. The independent implementation's figures are those quoted in issue 17 "
        "(it also stabilised the three EC 32 motors beyond twrctl's double-precision limits, "
        "without figures).",
        "",
        "| table | cell | thesis | twrctl | double only | independent | note |",
        "|---|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(rows, 1):
        lines.append(f"| {r['table']} | {r['cell']} | {_f(r['thesis_deg'])} | "
                     f"{_f(r['twrctl_deg'])} | {_f(r['double_deg'])} | "
                     f"{r['independent'] or '-'} | {_note(r)} |")
    if any(r["reason"] for r in rows):
        lines += ["", "Verdicts at the first failing angle:", ""]
        for r in rows:
            lines.append(f"- {r['table']} {r['cell']}, {_f(r['first_failing_deg'])} deg: "
                         f"{r['decided_by']}: {r['reason']}")
    write_text(out / "soft-limits.md", "\n".join(lines) + "\n")
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else ["table"])
    w.writeheader()
    for r in rows:
        w.writerow(r)
    write_text(out / "soft-limits.csv", buf.getvalue())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m twrctl.analysis.soft_limits",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("studies", nargs="*", default=list(STUDIES))
    ap.add_argument("-o", "--out", default="results/soft-limits")
    ap.add_argument("-j", "--jobs", type=int, default=2)
    ap.add_argument("--detail", action="store_true",
                    help="rerun each first failing angle for its verdict's reason")
    a = ap.parse_args(argv)
    run(a.studies, Path(a.out), a.jobs, a.detail)
    return 0


if __name__ == "__main__":
    sys.exit(main())
