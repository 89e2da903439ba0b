"""The soft constraint's EKF (A.6.12, ``estimator.form: thesis``): time per step against
the same loop without the filter and with today's 4-state filter, in the same run.

Table 6.1's Model A at 8.3 V from 14.1 deg (its limit), 10 s at dt = 0.1 ms (100,000
steps), in double precision (``controller.precision: double``), no trace. The loop
without a filter (``controller.kind: freezing``) is the baseline; the 4-state filter
(``estimator.form: physical``) and the 5-state one (``thesis``) are reported as
nanoseconds per step and as ratios to it, so a loaded machine moves them all. A run's
CARE work depends on its trajectory (the listing's filter changes it); the 5-state
filter stepped as the plant (``estimator.step: plant``) follows the baseline's
trajectory to rounding, so its ratio is the filter's own cost. The best of ``--repeat``
runs counts. Run:

    python benchmarks/bench_soft_ekf.py             # 5 repeats
    python benchmarks/bench_soft_ekf.py --repeat 3
"""
from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twrctl.io.schema.scenario import load  # noqa: E402
from twrctl.sim.engine import simulate  # noqa: E402
from twrctl.sim.setup import problem_from_scenario  # noqa: E402

from bench_sampled import best  # noqa: E402 - one best-of-N timer for the loop benchmarks

SCENARIO = ROOT / "scenarios" / "thesis" / "twr-ev3-freezing-ekf-A-soft-8v3.yaml"
COMMON = ["initial.pitch=14.1", "controller.precision=double"]
LOOPS = {  # name: --set overrides (the first is the baseline)
    "no filter (baseline)": ["controller.kind=freezing", "estimator=null"],
    "4-state EKF (form: physical)": ["estimator.form=physical"],
    "5-state EKF of A.6.12 (form: thesis)": [],
    # the same trajectory as the baseline's (the filter follows the state to rounding):
    # the filter's own cost
    "5-state EKF, stepped as the plant (step: plant)": ["estimator.step=plant"],
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    out: dict = {}
    base = None
    for name, sets in LOOPS.items():
        p = problem_from_scenario(load(SCENARIO, COMMON + sets), source=str(SCENARIO))
        res = simulate(p, record=False)
        assert res.verdict.outcome == "stabilised", (name, res.verdict)
        t = best(lambda: simulate(p, record=False), args.repeat) / p.n_steps
        base = t if base is None else base
        out[name] = {"ns_per_step": round(1e9 * t, 1), "ratio": round(t / base, 2)}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
