"""A sweep's soft-constraint run (no record, stopped early: only its verdict is used) skips
the true cond(P) of every accepted solution (issue 24 part 3: about 8% of a soft step) and
nothing else: the same verdict, metrics and solver counters as the run that computes it."""
from dataclasses import replace
from pathlib import Path

from twrctl.io.schema.scenario import load
from twrctl.sim.engine import simulate
from twrctl.sim.setup import problem_from_scenario

THESIS = Path(__file__).resolve().parents[1] / "scenarios" / "thesis"


def test_a_sweep_run_skips_only_the_cond_of_P():
    p = problem_from_scenario(load(THESIS / "twr-ev3-freezing-A-soft-8v3.yaml"))
    p = replace(p.with_pitch(8.0), duration=2.0, on_solver_failure="stop",
                criterion=replace(p.criterion, window=1.0))
    full = simulate(p, record=False, stop_early=False)
    sweep = simulate(p, record=False, stop_early=True)
    assert full.verdict.outcome == sweep.verdict.outcome == "stabilised"
    assert full.verdict.time == sweep.verdict.time
    assert full.metrics == sweep.metrics
    assert full.solver_stats.pop("care_max_cond_P") > 1.0
    assert "care_max_cond_P" not in sweep.solver_stats
    assert full.solver_stats == sweep.solver_stats  # the same steps, the same counters
    recorded = simulate(p, record=True, stop_early=True)  # a recorded run keeps it
    assert recorded.solver_stats["care_max_cond_P"] == recorded.cond_P.max()
