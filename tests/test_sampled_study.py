"""How much of the maximum initial pitch survives the move to the robot's controller.

For the robot scenarios (LQR, freezing Model A, freezing Model AB; hard 8.3 V) the
maximum stabilisable initial pitch of the exact simulation (0.1 ms, exact gains) is
set against the sampled one (the robot's 15 ms, lookup table, EV3 quantisation), next to what the
thesis measured on the robot (Table 6.6). Run with ``-s`` to see the table. The
hardware numbers are reported, not asserted.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from twrctl.analysis.sampled import compare_exact_sampled

ROBOT = Path(__file__).resolve().parents[1] / "scenarios" / "robot"
# thesis Table 6.1 / 6.6: simulations with hard 8.3 V saturation, exact gains, 0.1 ms
THESIS_SIM = {"twr-ev3-lqr": 20.9, "twr-ev3-freezing-A": 20.9, "twr-ev3-freezing-AB": 20.8}
SWEEP = ["sweep.lo=12", "sweep.hi=28", "sweep.coarse_step=4"]  # brackets every case
# the period, the table and the brick's timing, with the true wheel rate: with the driver's
# `speed` (the default) no estimator settles at these gains (studies/wheel-rate.yaml)
EXACT_RATE = ["implementation.wheel_rate=exact"]


@pytest.mark.slow
def test_max_angle_exact_vs_robot_table():
    rows = {stem: compare_exact_sampled(ROBOT / f"{stem}.yaml", overrides=SWEEP + EXACT_RATE,
                                       jobs=1)
            for stem in THESIS_SIM}
    print("\n%-22s %8s %10s %6s %10s" % ("scenario", "exact", "15 ms LUT", "drop", "hardware"))
    for stem, r in rows.items():
        print("%-22s %8.1f %10.1f %6.1f %10.0f" % (stem, r["exact_max_angle_deg"],
                                                    r["sampled_max_angle_deg"], r["drop_deg"],
                                                    r["reference_deg"]))
    for stem, r in rows.items():
        # the exact runs reproduce the thesis's hard-saturation simulations
        assert r["exact_max_angle_deg"] == pytest.approx(THESIS_SIM[stem], abs=0.05), stem
        # the robot's controller still balances 15 deg and gains nothing over the exact one
        assert 15 <= r["sampled_max_angle_deg"] <= r["exact_max_angle_deg"] + 0.5, stem
        assert r["reference_deg"] in (16, 18, 20) and r["period_s"] == pytest.approx(0.015)


def test_the_exact_side_ignores_the_implementation():
    """The exact column is the scenario without its implementation: a 100 ms controller
    cannot even hold 10 deg, while the exact gains at 0.1 ms still reach the thesis's 20.9."""
    r = compare_exact_sampled(ROBOT / "twr-ev3-freezing-A.yaml", jobs=1,
                              overrides=["implementation.period=0.1",
                                         "implementation.design=continuous", *SWEEP])
    assert r["exact_max_angle_deg"] == pytest.approx(20.9, abs=1e-9)
    assert r["sampled_max_angle_deg"] is None or r["sampled_max_angle_deg"] < 10
    assert r["drop_deg"] is None or r["drop_deg"] > 10
