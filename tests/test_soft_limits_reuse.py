"""The soft-limits page reuses what is exactly known (issue 24, part 4): a ``hold`` run is
the ``stop`` run while no step's CARE fails (so the ``hold`` search takes the ``stop``
search's stabilised verdicts), and the ``stop`` search is the table's cell (its cache
record)."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from twrctl.analysis import soft_limits
from twrctl.analysis.cache import CellCache
from twrctl.analysis.executors import LocalExecutor
from twrctl.analysis.study import load_study
from twrctl.analysis.study.run import compute_cell
from twrctl.analysis.sweep import max_angle
from twrctl.io.schema.scenario import load
from twrctl.sim.engine import simulate
from twrctl.sim.setup import problem_from_scenario

ROOT = Path(__file__).resolve().parents[1]
SOFT = ROOT / "scenarios" / "thesis" / "twr-ev3-freezing-A-soft-8v3.yaml"
# below the stop limit of Model A soft 8.3 V (14.8 deg): no step's CARE fails
BELOW_STOP_DEG = 12.0


def test_hold_is_stop_where_no_solve_fails():
    prob = problem_from_scenario(load(SOFT)).with_pitch(BELOW_STOP_DEG)
    stop, hold = (simulate(replace(prob, on_solver_failure=pol)) for pol in ("stop", "hold"))
    assert stop.verdict.outcome == hold.verdict.outcome == "stabilised"
    assert hold.metrics["held_steps"] == 0 and not hold.held.any()
    assert np.array_equal(stop.t, hold.t)
    assert np.array_equal(stop.x, hold.x)
    assert np.array_equal(stop.K, hold.K)
    assert stop.verdict.time == hold.verdict.time


def _hard_cell():
    st = load_study(ROOT / "studies" / "table-6-1.yaml")
    c = next(c for c in st.cells if tuple(c.labels) == ("Freezing, hard, Model A", "8.3"))
    return soft_limits.Cell("6.1", tuple(c.labels), None, c.resolved, key=c.key,
                            compute=c.compute)


@pytest.fixture(scope="module")
def hard():
    """A fast cell (hard constraint) and its table search."""
    c = _hard_cell()
    return c, compute_cell(c.resolved, c.compute)


def test_a_seeded_search_is_the_unseeded_one(hard):
    c, rec = hard
    prob = replace(problem_from_scenario(load(ROOT / "scenarios" / "thesis" /
                                              "twr-ev3-freezing-A-hard-8v3.yaml")),
                   on_solver_failure="hold")
    plain = max_angle(prob, lo=0.0, hi=90.0, tol=0.1, coarse_step=5.0, jobs=1)
    stable = tuple(a for a, v in rec["trials"] if v == "stabilised")
    seeded = soft_limits.probe(c.resolved, "hold", 0.0, 1, stable=stable)
    assert (seeded["value"], seeded["first_failing"], seeded["monotone"]) == \
        (plain.max_angle_deg, plain.first_unstable_deg, plain.monotone) == \
        (rec["value"], rec["first_unstable_deg"], rec["monotone"])
    assert seeded["seeded"] >= len(stable) - 1 > 3  # (0 deg is at rest: never run)
    assert seeded["runs"] <= len(plain.trials) - 1 - seeded["seeded"] + 2
    # the first failing run's reason is that of the run judged there
    assert seeded["verdict"] == str(simulate(prob.with_pitch(plain.first_unstable_deg),
                                             record=False, stop_early=True).verdict.outcome)
    # a wrong seed (the first failing angle taken as stable) moves the answer: seeds count
    wrong = soft_limits.probe(c.resolved, "hold", 0.0, 1,
                              stable=stable + (rec["first_unstable_deg"],))
    assert wrong["value"] != seeded["value"]


class _NoWork(LocalExecutor):
    def run(self, fn, arglist):
        arglist = list(arglist)
        assert not arglist, f"computed {len(arglist)} cells again"
        return iter(())


def test_the_stop_search_is_the_tables_cached_cell(hard, tmp_path):
    c, rec = hard
    with CellCache(tmp_path / "cache") as cache:
        # not cached: computed as the table computes it, and cached under its key
        got = soft_limits._table_records(LocalExecutor(jobs=1), cache, [c], lambda m: None)
        assert got[c.key]["value"] == rec["value"]
        assert got[c.key]["trials"] == rec["trials"]
        assert cache.get(c.key)["value"] == rec["value"]
        # cached (as a table item of the same run leaves it): nothing computed again
        again = soft_limits._table_records(_NoWork(jobs=1), cache, [c, c], lambda m: None)
        assert again[c.key]["trials"] == rec["trials"]


def test_compute_wants_the_tables_probe_first():
    with pytest.raises(ValueError, match="first probe"):
        soft_limits.compute(probes=((1e-12, 1),), executor=_NoWork(jobs=1))
