"""CI: a rotating sample of the committed cells, recomputed from nothing on every run.

Every committed study and map cell is in one chunk of at most BUDGET_S seconds of
compute (its committed record's time); each commit recomputes the next chunk (the
checkout's commit count mod the chunks; ``TWRCTL_SAMPLE_KEY=N`` picks chunk N), so every
cell is recomputed within as many commits as there are chunks. No cell cache is read
or written. The sample is printed in the run's summary ("reproduce sample")."""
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
