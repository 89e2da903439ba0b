"""Maximum stabilisable initial pitch: a coarse scan, then bisection of the first boundary.

The stable set is not assumed to be an interval. All angles live on the grid
``lo + k * tol``; the scan evaluates every coarse point (in parallel), the
first coarse failure brackets the boundary with the stable point before it,
and the bracket is then narrowed by k-section (k = number of workers) to one
grid step. Coarse points that are stable again above the first failure are
reported as non-monotone verdicts. Every tried angle and its verdict is kept.
"""
from __future__ import annotations

import math

import numpy as np
from dataclasses import dataclass, field
from typing import Callable

from ..sim.engine import simulate
from ..sim.problem import Problem
from .parallel import map_jobs


@dataclass
class Trial:
    angle_deg: float
    outcome: str
    time: float | None
    phase: str  # "coarse" | "bisect"


@dataclass
class SweepResult:
    max_angle_deg: float | None  # None when even the lowest angle fails
    first_unstable_deg: float | None
    lo: float
    hi: float
    tol: float
    trials: list[Trial] = field(default_factory=list)
    monotone: bool = True
    note: str = ""

    def as_dict(self) -> dict:
        return {
            "max_angle_deg": self.max_angle_deg,
            "first_unstable_deg": self.first_unstable_deg,
            "lo_deg": self.lo, "hi_deg": self.hi, "tol_deg": self.tol,
            "monotone": self.monotone, "note": self.note,
            "trials": [t.__dict__ for t in sorted(self.trials, key=lambda t: t.angle_deg)],
        }


def judge(problem: Problem, angle_deg: float) -> tuple[float, str, float | None]:
    """Verdict of one initial pitch (early stop: only the verdict matters here)."""
    r = simulate(problem.with_pitch(angle_deg), record=False, stop_early=True)
    return angle_deg, r.verdict.outcome, r.verdict.time


def max_angle(problem: Problem, *, lo: float = 0.0, hi: float = 90.0, tol: float = 0.1,
              coarse_step: float = 10.0, jobs: int | None = None,
              progress: Callable[[int, int], None] | None = None,
              executor=None, points_per_round: int = 2,
              trials: list | None = None) -> SweepResult:
    """Largest stabilisable initial pitch on the ``tol`` grid below the first boundary.

    The angles tried depend only on the verdicts, never on ``jobs``: each narrowing
    round evaluates ``points_per_round`` interior points (in parallel when it can).
    Pass a list as ``trials`` to see every verdict as it arrives (it survives an
    interrupted sweep).
    """
    n_grid = int(round((hi - lo) / tol))
    if n_grid < 1:
        raise ValueError("sweep range is narrower than its tolerance")

    def angle(k: int) -> float:
        return round(lo + k * tol, 10)

    stride = max(1, int(round(coarse_step / tol)))
    coarse = sorted(set(list(range(0, n_grid + 1, stride)) + [n_grid]))
    verdicts: dict[int, str] = {}
    trials = [] if trials is None else trials
    # a rough total for the progress bar: coarse points + bisection rounds
    est = len(coarse) + max(1, int(math.ceil(math.log2(max(stride, 2)))))

    def run(ks: list[int], phase: str) -> None:
        todo = [k for k in ks if k not in verdicts]
        results = map_jobs(judge, [(problem, angle(k)) for k in todo], jobs=jobs,
                           executor=executor)
        for k, (a, outcome, t) in zip(todo, results):  # results come back in order
            verdicts[k] = outcome
            trials.append(Trial(a, outcome, t, phase))
            if progress:
                progress(len(trials), max(est, len(trials)))

    if not np.any(problem.with_pitch(angle(0)).x0):
        # x0 = 0 is the equilibrium: f(0, 0) = 0 and u(0) = 0, so it stays there exactly
        verdicts[0] = "stabilised"
        trials.append(Trial(angle(0), "stabilised", 0.0, "equilibrium"))
    run(coarse, "coarse")
    ok = {k: verdicts[k] == "stabilised" for k in coarse}
    first_bad = next((k for k in coarse if not ok[k]), None)
    res = SweepResult(None, None, lo, hi, tol, trials)
    if first_bad is None:
        res.max_angle_deg = angle(n_grid)
        res.note = "every tried angle was stabilised: the maximum is at least hi"
        return res
    if first_bad == 0:
        res.first_unstable_deg = angle(0)
        res.note = "the lowest angle already fails"
        return res
    good = max(k for k in coarse if k < first_bad)
    bad = first_bad
    width = max(1, int(points_per_round))
    while bad - good > 1:  # k-section: the same points for any number of jobs
        span = bad - good
        n_pts = min(width, span - 1)
        pts = sorted({good + min(span - 1, max(1, round(span * (j + 1) / (n_pts + 1))))
                      for j in range(n_pts)})
        run(pts, "bisect")
        bad = min([k for k in pts if verdicts[k] != "stabilised"] + [bad])
        good = max([k for k in pts if verdicts[k] == "stabilised" and k < bad] + [good])
    res.max_angle_deg = angle(good)
    res.first_unstable_deg = angle(bad)
    above = [angle(k) for k, v in sorted(verdicts.items()) if k > bad and v == "stabilised"]
    if above:
        res.monotone = False
        res.note = (f"verdicts are not monotone: stabilised again at "
                    f"{', '.join(f'{a:g}' for a in above[:5])} deg above the first "
                    f"failure at {angle(bad):g} deg; the maximum reported is below the "
                    f"first boundary")
    return res
