"""Rough edges a user meets: the summary's cond(P) values say which Riccati equation
each is, and JSON prints numbers on a decimal grid as the grid's values."""
from __future__ import annotations

import json
import math
from pathlib import Path

from typer.testing import CliRunner

import twrctl
from twrctl.api.jsondoc import dumps, short
from twrctl.cli.main import app
from twrctl.cli.simulate_cmd import cond_summary

ROOT = Path(__file__).resolve().parents[1]
SOFT = ROOT / "scenarios" / "thesis" / "twr-ev3-freezing-A-soft-8v3.yaml"
runner = CliRunner()


def test_every_cond_shown_names_its_riccati_equation():
    sim = twrctl.simulate(SOFT, set={"initial.pitch": 8, "simulation.duration": 1.5},
                          record=False)
    stats = sim.solver_stats
    text = cond_summary(stats)
    assert f"control CARE {stats['care_max_cond_P']:.3g}" in text
    if "k5_care_max_cond_P" in stats:
        assert f"K5 CARE {stats['k5_care_max_cond_P']:.3g}" in text
    # the verdict's figure is that of the extended-precision steps, named as such
    both = cond_summary({**stats, "care_extended_max_cond_P": 4.1e19})
    assert both.endswith("the extended-precision steps 4.1e+19")
    r = runner.invoke(app, ["simulate", str(SOFT), "--set", "initial.pitch=8",
                            "--set", "simulation.duration=1.5", "--no-trace"],
                      terminal_width=250)
    assert r.exit_code == 0, r.output
    assert f"control CARE {stats['care_max_cond_P']:.3g}" in r.stdout


def test_json_prints_grid_numbers_as_the_grid_does():
    assert short(571 * 1e-3) == 0.571 and repr(short(0.1 + 0.2)) == "0.3"
    for exact in (1 / 3, -0.5000000000006102, 228.11744747186142, 5e-324, 1e300, 0.0):
        assert short(exact) == exact  # anything not within 4 ulp of a short decimal
    doc = json.loads(dumps("x", {"t_s": [i * 1e-4 for i in range(5700, 5720)]}))
    assert all(len(repr(v)) <= 6 for v in doc["t_s"]), doc
    assert all(abs(v - i * 1e-4) <= 4 * math.ulp(v) for v, i in zip(doc["t_s"],
                                                                     range(5700, 5720)))
