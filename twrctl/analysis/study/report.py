"""A study's results as a reader sees them: rows, Markdown, CSV, HDF5 and a figure.

:func:`render_rows` turns the run's records into rows (twrctl's value as printed,
the reference, the difference, the notes explaining a difference);
:func:`write_outputs` writes the four outputs next to each other, each atomically
(the HDF5 layout is :mod:`twrctl.io.hdf5.study`'s, the figure :mod:`twrctl.report.study`'s).
"""
from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from pathlib import Path

from ..cache import code_version
from .expand import Study
from .run import StudyRun, error_record
from ...sim.result import Verdict


@dataclass
class Row:
    """One cell as it is rendered."""

    labels: tuple[str, ...]
    status: str  # ok | error | skipped
    value: float | None
    shown: str  # twrctl's value as printed
    reference: float | None
    reference_shown: str
    difference: float | None
    matches: bool | None  # None: nothing to compare
    notes: list[str]  # the explanations printed for the cell (the author's first)
    message: str = ""


def _fmt(v: float | None, digits: int) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def render_rows(study: Study, run: StudyRun) -> list[Row]:
    spec = study.spec
    tol = spec.reference.tolerance
    digits = spec.table.digits
    out = []
    for c, rec in zip(study.cells, run.records):
        rec = rec or error_record("not computed")
        ref = c.reference
        rv = ref.value if ref else None
        rshown = (ref.text or _fmt(rv, digits)) if ref and (ref.text or rv is not None) \
            else "—"
        status = rec["status"]
        value = rec.get("value") if status == "ok" else None
        if status == "ok":
            if spec.compute.kind == "max_angle" and value is None:
                shown = f"< {c.compute['lo'] + c.compute['tol']:g}"
            else:
                shown = _fmt(value, digits)
                if spec.compute.kind == "simulate" and rec.get("verdict") != Verdict.STABILISED:
                    shown += f" ({rec.get('verdict')})"
        else:
            shown = status
        diff = None if (value is None or rv is None) else round(value - rv, 10)
        matches = None if diff is None else abs(diff) <= tol + 1e-9
        auto = []  # what the run itself says
        if status == "error":
            auto.append(rec.get("message", ""))
        elif status == "ok" and rec.get("note"):
            auto.append(rec["note"])
        need = status != "ok" or matches is False
        # what ended the first failing run: wherever the cell is noted, so a note need not
        # say it (a typed claim could go stale)
        if (need or (ref and ref.note)) and status == "ok" \
                and rec.get("first_unstable_deg") is not None:
            first = rec["first_unstable_deg"]
            how = next((o for a, o in rec.get("trials", []) if a == first), "failed")
            auto.append(f"twrctl's first failing pitch, {first:g} deg, ended in {how}")
        notes = [n for n in [ref.note if ref else ""] + auto if n]
        if need and not (ref and ref.note):
            notes.insert(0, "could not run" if status == "error" else
                         "differs; no explanation recorded" if matches is False else "")
        out.append(Row(c.labels, status, value, shown, rv, rshown, diff, matches,
                       [n for n in notes if n], rec.get("message", "")))
    return out


def tally(rows: list[Row]) -> dict[str, int]:
    """Cells by what became of them: ``cells``, ``compared`` (with a reference value),
    ``matching`` (within the tolerance), ``errors`` (could not run), ``skipped``."""
    return {"cells": len(rows), "compared": sum(r.matches is not None for r in rows),
            "matching": sum(r.matches is True for r in rows),
            "errors": sum(r.status == "error" for r in rows),
            "skipped": sum(r.status == "skipped" for r in rows)}


def column_axis(study: Study) -> int | None:
    """The axis whose values are the table's columns (None: a single axis)."""
    if len(study.axes) < 2:
        return None
    names = [a.name for a in study.axes]
    return names.index(study.spec.table.columns) if study.spec.table.columns else len(names) - 1


def markdown(study: Study, run: StudyRun, rows: list[Row]) -> str:
    spec = study.spec
    unit = spec.reference.unit if spec.compute.kind == "max_angle" else ""
    has_ref = any(r.reference is not None or r.reference_shown != "—" for r in rows)
    col = column_axis(study)
    row_axes = [i for i in range(len(study.axes)) if i != col]
    col_labels = study.axes[col].labels if col is not None else [""]
    notes: list[str] = []

    def cell_text(r: Row) -> list[str]:
        shown = r.shown
        for n in r.notes:  # the same explanation keeps one number
            if n not in notes:
                notes.append(n)
        if r.notes:
            shown += f" [{', '.join(str(notes.index(n) + 1) for n in r.notes)}]"
        if not has_ref:
            return [shown]
        d = "—" if r.difference is None else f"{r.difference:+.{spec.table.digits}f}"
        if r.matches is True:
            d += " ✓"
        return [r.reference_shown, shown, d]

    sub = ["thesis", "twrctl", "Δ"] if has_ref else [spec.compute.value
                                                     if spec.compute.kind == "simulate"
                                                     else "max angle"]
    head = [study.axes[i].name for i in row_axes]
    for cl in col_labels:
        u = study.axes[col].unit if col is not None else ""
        prefix = f"{cl} {u}".strip() + " " if col is not None else ""
        head += [f"{prefix}{s}" for s in sub]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    by_labels = {r.labels: r for r in rows}
    for idx in itertools.product(*(range(len(study.axes[i].labels)) for i in row_axes)):
        cells = [study.axes[i].labels[j] for i, j in zip(row_axes, idx)]
        for k in range(len(col_labels)):
            full = list(idx)
            if col is not None:
                full.insert(col, k)
            labels = tuple(study.axes[a].labels[j] for a, j in enumerate(full))
            cells += cell_text(by_labels[labels])
        lines.append("| " + " | ".join(cells) + " |")
    t = tally(rows)
    n_ref, n_ok, n_err, n_skip = t["compared"], t["matching"], t["errors"], t["skipped"]
    total_cpu = sum((rec or {}).get("elapsed_s", 0.0) for rec in run.records)
    head_lines = [f"# {spec.name}", ""]
    if spec.description:
        head_lines += [spec.description.strip(), ""]
    what = ("maximum stabilisable initial pitch [deg]" if spec.compute.kind == "max_angle"
            else f"{spec.compute.value} of one simulation")
    head_lines += [
        f"Regenerate with: `{study.command()}`", "",
        f"Each cell: {what}." + (f" Thesis values from {spec.reference.source}; Δ = twrctl − "
                                 f"thesis; ✓ = within {spec.reference.tolerance:g} {unit}."
                                 if has_ref else ""), "",
        f"{len(rows)} cells: {n_ok} of {n_ref} compared match the thesis, "
        f"{n_ref - n_ok} differ, {n_err} could not run, {n_skip} not computed. "
        f"twrctl {code_version()}; cell compute time {total_cpu:.0f} s "
        f"({run.computed} computed in this run in {run.wall_s:.0f} s wall on "
        f"{run.workers} {run.executor} worker(s), {run.cached} from the cache).", ""]
    tail = ["", "Notes:", ""] + [f"{i}. {n}" for i, n in enumerate(notes, 1)] if notes else []
    return "\n".join(head_lines + lines + tail) + "\n"


def csv_text(study: Study, rows: list[Row]) -> str:
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([a.name for a in study.axes] + ["status", "twrctl", "reference",
                                              "reference_text", "difference", "matches",
                                              "note"])
    for r in rows:
        ref_text = r.reference_shown if r.reference is None and r.reference_shown != "—" else ""
        w.writerow(list(r.labels) + [
            r.status, "" if r.value is None else repr(r.value),
            "" if r.reference is None else repr(r.reference), ref_text,
            "" if r.difference is None else f"{r.difference:.6g}",
            "" if r.matches is None else str(r.matches).lower(), " — ".join(r.notes)])
    return buf.getvalue()


def value_units(study: Study) -> str:
    """The unit of the cells' values (and of the reference, difference and tolerance)."""
    if study.spec.compute.kind == "max_angle":
        return "deg"
    from ...sim.metrics import metric_units

    return metric_units(study.spec.compute.value)


def write_hdf5(path: Path, study: Study, run: StudyRun, rows: list[Row]) -> None:
    """The study's HDF5 file (:mod:`twrctl.io.hdf5.study`): value, reference, difference,
    status, note and the cell's record per cell; the axes; the study and its base."""
    import datetime as _dt

    import yaml

    from ...io.hdf5.study import CellData, StudyAxisData, write_study

    nan = float("nan")
    spec = study.spec
    cells = {
        "value": CellData([nan if r.value is None else r.value for r in rows],
                          value_units(study),
                          ("maximum stabilisable initial pitch" if spec.compute.kind ==
                           "max_angle" else spec.compute.value) + "; NaN = no value"),
        "reference": CellData([nan if r.reference is None else r.reference for r in rows],
                              spec.reference.unit,
                              f"reference value ({spec.reference.source}); NaN = none"),
        "difference": CellData([nan if r.difference is None else r.difference for r in rows],
                               spec.reference.unit),
        "status": CellData([r.status for r in rows], text=True),
        "note": CellData([" — ".join(r.notes) for r in rows], text=True),
        "record": CellData([json.dumps(rec) for rec in run.records], text=True),
    }
    axes = [StudyAxisData(a.name, a.path or "", a.unit, a.labels, a.settings)
            for a in study.axes]
    write_study(path, study.shape, cells, axes, {
        "study": study.text, "study_name": spec.name, "command": study.command(),
        "twrctl_version": code_version(), "compute": json.dumps(spec.compute.model_dump()),
        "base_scenario": yaml.safe_dump(study.base_resolved, sort_keys=False),
        "base_scenario_json": json.dumps(study.base_resolved, default=str),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat()})


def plot(path: Path, study: Study, rows: list[Row]) -> None:
    """Heat map for two numeric axes; lines over a numeric column axis of 3 or more values
    (one per combination of the other axes; a cell without a value is a gap); otherwise
    grouped bars with the reference marked. In the format of ``path``'s suffix
    (:mod:`twrctl.report.study`)."""
    from ...report.study import plot_study

    plot_study(path, study, rows, units=value_units(study), column=column_axis(study))


def study_figure(study: Study, rows: list[Row]):
    """The figure of :func:`plot` (legends beside the data, title at most two lines)."""
    from ...report.study import study_figure as figure

    return figure(study, rows, units=value_units(study), column=column_axis(study))


def output_paths(study: Study, stem: Path | None = None,
                 figure: Path | None = None) -> dict[str, Path]:
    """The four outputs of a study: HDF5, Markdown, CSV and a picture (PNG unless
    ``figure`` names another path) next to each other."""
    stem = Path(stem) if stem is not None else study.output_stem
    if not stem.name or stem.name in (".", ".."):
        from ...io.guard.targets import TargetError
        raise TargetError(f"-o {stem}: expected a path stem such as results/studies/name")
    out = {k: stem.with_name(stem.name + ext) for k, ext in
           (("hdf5", ".h5"), ("markdown", ".md"), ("csv", ".csv"), ("figure", ".png"))}
    if figure is not None:
        out["figure"] = Path(figure)
    return out


def write_outputs(study: Study, run: StudyRun, stem: Path | None = None,
                  figure: Path | None = None) -> dict[str, Path]:
    """HDF5, Markdown, CSV and the picture next to each other (each written atomically)."""
    from ...io.guard.atomic import write_text

    rows = render_rows(study, run)
    out = output_paths(study, stem, figure)
    write_hdf5(out["hdf5"], study, run, rows)
    write_text(out["markdown"], markdown(study, run, rows))
    write_text(out["csv"], csv_text(study, rows))
    plot(out["figure"], study, rows)
    return out
