"""CI: a rotating sample of the committed cells, recomputed from nothing on every run.

Every committed study and map cell is in one chunk of at most BUDGET_S seconds of
compute (its committed record's time); each commit recomputes the next chunk (the
checkout's commit count mod the chunks; ``TWRCTL_SAMPLE_KEY=N`` picks chunk N), so every
cell is recomputed within as many commits as there are chunks. No cell cache is read
or written. The sample is printed in the run's summary ("reproduce sample").

The soft limits' rows are in the rotation bracket by bracket (a search of a row takes
70-170 s): each committed stop probe's and the hold limit's run at the limit and one
grid step above it (twrctl.analysis.reproduce.soft_check); the tests below prove on a
copy of the results whose row is wrong that the check names it."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from twrctl.analysis.reproduce import load_manifest
from twrctl.analysis.reproduce.sample import plan, recompute, rotation_key

ROOT = Path(__file__).resolve().parents[1]
#: seconds of committed compute time per run (the test stays within 2 min on 2 cores)
BUDGET_S = 60.0


@pytest.fixture(scope="module")
def sample():
    m = load_manifest(ROOT / "results" / "manifest.yaml")
    return m, plan(m, BUDGET_S, rotation_key(ROOT, os.environ.get("TWRCTL_SAMPLE_KEY")))


def test_a_rotating_sample_of_committed_cells_is_what_the_code_computes(sample,
                                                                        record_property):
    m, p = sample
    assert p.chosen, "no committed cell to sample"
    lines = []
    diffs, compared = recompute(m, p.chosen, log=lines.append)
    head = (f"chunk {p.index + 1} of {len(p.chunks)} (key {p.key}): {len(p.chosen)} cells, "
            f"{sum(c.cost_s for c in p.chosen):.0f} s committed compute time")
    record_property("reproduce_sample", "\n".join([head] + lines))
    assert compared > 0
    assert not diffs, "\n".join([head] + [d.line() for d in diffs])


def test_every_committed_cell_fits_the_sample(sample):
    """A cell costlier than the per-run budget would never be recomputed in CI."""
    _, p = sample
    assert not p.too_slow, (f"{len(p.too_slow)} committed cells take longer than "
                            f"{BUDGET_S:g} s each and are never sampled: "
                            + "; ".join(f"{c.name} ({c.cost_s:.0f} s)" for c in p.too_slow))


def test_the_chunks_cover_every_cell_once(sample):
    m, p = sample
    names = [c.name for chunk in p.chunks for c in chunk] + [c.name for c in p.too_slow]
    assert len(names) == len(set(names)) and len(names) > 1000
    assert all(sum(c.cost_s for c in chunk) <= BUDGET_S for chunk in p.chunks)
    again = plan(m, BUDGET_S, p.key + 1)
    assert again.index == (p.index + 1) % len(p.chunks)  # the next commit: the next chunk


# ------------------------------------------------- soft-limits rows, by their brackets

#: the cheapest committed soft row to recompute (its table search: about 4 s)
CHEAP_ROW = ("6.1", "Freezing with EKF, soft, Model AB, 12")


def test_every_soft_limits_bracket_is_in_the_rotation(sample):
    """Each committed soft-limits row is checked bracket by bracket (each stop probe,
    the hold limit), every bracket within the per-run budget."""
    import csv

    from twrctl.analysis.reproduce.soft_check import parts
    m, p = sample
    soft = [c for chunk in p.chunks for c in chunk if c.kind == "soft"]
    with open(ROOT / "results" / "soft-limits" / "soft-limits.csv", newline="") as fh:
        rows = [(r["table"], r["cell"]) for r in csv.DictReader(fh)]
    assert rows and sorted(c.where for c in soft) == sorted(
        (t, cell, part) for t, cell in rows for part in parts())
    assert all(0 < c.cost_s <= BUDGET_S for c in soft)


def _repo_copy(tmp_path: Path, edit) -> Path:
    """The manifest, studies, scenarios and results in a temporary folder, with the
    cheap row of the committed soft-limits CSV changed by ``edit(row)``."""
    import csv
    import shutil

    for d in ("results", "studies", "scenarios"):
        shutil.copytree(ROOT / d, tmp_path / d, ignore=shutil.ignore_patterns(".cache"))
    path = tmp_path / "results" / "soft-limits" / "soft-limits.csv"
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    hit = [r for r in rows if (r["table"], r["cell"]) == CHEAP_ROW]
    assert len(hit) == 1, CHEAP_ROW
    edit(hit[0])
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return tmp_path


def _check(root: Path, parts: list[str]):
    from twrctl.analysis.reproduce.sample import candidates
    m = load_manifest(root / "results" / "manifest.yaml")
    chosen = [c for c in candidates(m) if c.kind == "soft" and c.where[:2] == CHEAP_ROW
              and c.where[2] in parts]
    assert len(chosen) == len(parts)
    return recompute(m, chosen)


def _down(v: str) -> str:
    return f"{float(v) - 0.1:.1f}"


def test_a_soft_row_whose_probe_limit_is_wrong_fails_the_check(tmp_path):
    """One probe's committed limit 0.1 deg low (the row otherwise consistent: its range
    and text follow): the run one step above it stabilises, so the check names it."""
    from twrctl.analysis.reproduce.soft_check import parts

    def lower(r):
        probes = r["stop_probes_deg"].split()
        probes[-1] = _down(probes[-1])
        r["stop_probes_deg"] = " ".join(probes)
        lo, hi = min(map(float, probes)), max(map(float, probes))
        r["stop_lo_deg"], r["stop_hi_deg"] = f"{lo:.1f}", f"{hi:.1f}"
        r["stop_deg"] = f"{lo:.1f}" if hi - lo < 0.05 else f"{lo:.1f}-{hi:.1f}"

    probe = parts()[len(parts()) - 2]  # the last stop probe's bracket
    diffs, compared = _check(_repo_copy(tmp_path, lower), [probe])
    assert compared > 0 and len(diffs) == 1, [d.line() for d in diffs]
    assert "stop run at" in diffs[0].what and diffs[0].computed == "stabilised"


def test_a_soft_row_whose_hold_limit_is_wrong_fails_the_check(tmp_path):
    """The hold limit and its first failing angle 0.1 deg low, consistently: the run at
    the committed first failing angle stabilises."""
    def lower(r):
        r["hold_deg"] = _down(r["hold_deg"])
        r["hold_first_failing_deg"] = _down(r["hold_first_failing_deg"])

    diffs, _ = _check(_repo_copy(tmp_path, lower), ["hold"])
    assert [d.column for d in diffs] == ["hold_first_failing_deg"], [d.line() for d in diffs]
    assert diffs[0].committed == "diverged" and diffs[0].computed == "stabilised"


def test_a_soft_row_whose_numbers_disagree_fails_without_a_run(tmp_path):
    from twrctl.analysis.reproduce.soft_check import consistency, read_rows

    def wrong(r):
        r["stop_hi_deg"] = f"{float(r['stop_hi_deg']) + 0.2:.1f}"
        r["thesis_deg"] = "99.0"

    root = _repo_copy(tmp_path, wrong)
    row = next(r for r in read_rows(root / "results" / "soft-limits" / "soft-limits.csv")
               if (r.table, r.cell) == CHEAP_ROW)
    good = next(r for r in read_rows(ROOT / "results" / "soft-limits" / "soft-limits.csv")
                if (r.table, r.cell) == CHEAP_ROW)
    thesis = float(good.values["thesis_deg"])
    assert consistency(good, thesis, 90.0, 0.1, 4) == []
    assert sorted(d.column for d in consistency(row, thesis, 90.0, 0.1, 4)) == \
        ["stop_hi_deg", "thesis_deg"]
