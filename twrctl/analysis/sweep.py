"""Maximum stabilisable initial pitch: a coarse scan, then k-section of the first boundary.

The stable set is not assumed to be an interval. All angles live on the grid
``lo + k * tol``. Every coarse point is judged; the first coarse failure brackets
the boundary with the coarse point below it, and the bracket is then narrowed by
bisection (or k-section, ``points_per_round`` points a round) to one grid step. Coarse points
that are stable again above the first failure are reported as non-monotone.

What is judged depends only on verdicts, never on the number of workers: the
rounds are a pure function of the verdicts (:class:`_Plan`). Workers are kept
busy by starting the bisection as soon as the likely bracket is known (as if the
coarse points still running were stable), with the coarse points as fillers and
the next bisection points for either verdict as speculation; a verdict the answer
does not rest on is dropped, so ``trials`` is the same for any ``jobs``.
"""
from __future__ import annotations

import math
import time
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import dataclass, field
from typing import Callable

from ..control.care import scipy_linalg
from ..models.kinds import fixed_gain
from ..sim.engine import simulate
from ..sim.problem import Problem
from ..sim.result import Verdict
from .parallel import default_jobs, in_thread, pool_size, shared_pool

STABLE = Verdict.STABILISED


@dataclass
class Trial:
    angle_deg: float
    outcome: Verdict
    time: float | None
    phase: str  # "coarse" | "bisect" | "equilibrium"

    def as_dict(self) -> dict:
        return {"angle_deg": self.angle_deg, "outcome": self.outcome, "time_s": self.time,
                "phase": self.phase}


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
            "trials": [t.as_dict() for t in sorted(self.trials, key=lambda t: t.angle_deg)],
        }


def judge(problem: Problem, angle_deg: float) -> tuple[float, Verdict, float | None]:
    """Verdict of one initial pitch (early stop: only the verdict matters here; the
    judgement itself is :func:`twrctl.sim.result.judge`'s)."""
    r = simulate(problem.with_pitch(angle_deg), record=False, stop_early=True)
    return angle_deg, r.verdict.outcome, r.verdict.time


class _Plan:
    """The search as a function of the verdicts known so far (grid indices k)."""

    def __init__(self, n_grid: int, stride: int, width: int):
        self.coarse = sorted(set(range(0, n_grid + 1, stride)) | {n_grid})
        self.width = max(1, int(width))
        self.ok: dict[int, bool] = {}  # k -> stabilised?

    def _points(self, good: int, bad: int) -> list[int]:
        span = bad - good
        n_pts = min(self.width, span - 1)
        return sorted({good + min(span - 1, max(1, round(span * (j + 1) / (n_pts + 1))))
                       for j in range(n_pts)})

    def rounds(self, assume_stable: bool = False):
        """Walk the k-section from the coarse bracket as far as the verdicts allow.

        Returns ``(bracket, used, frontier)``: the bracket (good, bad) reached (None
        before the coarse scan decides it), the points the answer rests on so far,
        and the unknown points of the next undecided round. ``assume_stable``: take
        unknown coarse points as stable (to plan ahead).
        """
        ok = self.ok
        used = [k for k in self.coarse if k in ok]
        first_bad = None
        for k in self.coarse:
            if k not in ok and not assume_stable:
                return None, used, []
            if not ok.get(k, True):
                first_bad = k
                break
        if first_bad is None or first_bad == self.coarse[0]:
            return (None, first_bad), used, []
        good = max(k for k in self.coarse if k < first_bad)
        bad = first_bad
        if assume_stable and good not in ok:  # plan ahead only from a known-stable point
            return None, used, []
        while bad - good > 1:
            pts = self._points(good, bad)
            for k in pts:  # a round is decided by its lowest failure (or all stable)
                if k not in ok:
                    return (good, bad), used, [q for q in pts if q not in ok]
                used.append(k)
                if not ok[k]:
                    bad = k
                    break
                good = k
        return (good, bad), used, []

    def _children(self, bracket, frontier, levels: int = 2) -> list[int]:
        """Bisection points of the next ``levels`` rounds for either verdict of the
        frontier point (width 1), nearest round first."""
        if self.width != 1 or bracket is None or len(frontier) != 1:
            return []
        out, level = [], [(bracket[0], frontier[0], bracket[1])]
        for _ in range(levels):
            nxt = []
            for good, mid, bad in level:
                for lo_, hi_ in ((mid, bad), (good, mid)):  # mid stable / mid fails
                    if hi_ - lo_ > 1:
                        c = self._points(lo_, hi_)[0]
                        out.append(c)
                        nxt.append((lo_, c, hi_))
            level = nxt
        return out

    def wanted(self, ahead: bool = True) -> list[int]:
        """Unknown points in order of priority. Without ``ahead`` (one worker): the
        decided next round, then the coarse points upwards. With it: the decided round,
        the round planned as if the unjudged coarse points were stable (the critical
        path), the coarse points from the top (certainly needed), then the next
        bisection rounds for either verdict (speculation)."""
        bracket, _, now = self.rounds()
        out = list(now)
        plan_b, _, planned = self.rounds(assume_stable=True) if ahead else (None, None, [])
        out += [k for k in planned if k not in out]
        rest = [k for k in self.coarse if k not in self.ok and k not in out]
        out += rest[::-1] if ahead else rest
        if ahead:
            spec = self._children(bracket, now) or self._children(plan_b, planned)
            out += [k for k in spec if k not in self.ok and k not in out]
        return out

    def finished(self) -> bool:
        bracket, _, frontier = self.rounds()
        return bracket is not None and not frontier and all(k in self.ok for k in self.coarse)


def max_angle(problem: Problem, *, lo: float = 0.0, hi: float = 90.0, tol: float = 0.1,
              coarse_step: float = 10.0, jobs: int | None = None,
              progress: Callable[[int, int], None] | None = None,
              executor=None, points_per_round: int = 1,
              trials: list | None = None) -> SweepResult:
    """Largest stabilisable initial pitch on the ``tol`` grid below the first boundary.

    The angles the answer rests on depend only on the verdicts, never on ``jobs``
    (each narrowing round has ``points_per_round`` points: 1 is bisection). ``executor``: a
    ``concurrent.futures`` executor to use instead of the local pool. Without ``jobs`` or
    ``executor`` the first run is judged in this process, and the rest go to a pool
    only when what they are likely to cost makes one pay (:func:`~.parallel.pool_size`).
    With a local pool this process judges too (the lowest coarse points, in a thread,
    so that it keeps the workers busy meanwhile), beside ``jobs`` - 1 workers (those
    :func:`~.parallel.prestart` started, if it did). Pass a list as ``trials`` to see
    every verdict as it arrives (it survives an interrupted sweep).
    """
    n_grid = int(round((hi - lo) / tol))
    if n_grid < 1:
        raise ValueError("sweep range is narrower than its tolerance")

    def angle(k: int) -> float:
        return round(lo + k * tol, 10)

    stride = max(1, int(round(coarse_step / tol)))
    plan = _Plan(n_grid, stride, points_per_round)
    seen: dict[int, Trial] = {}
    trials = [] if trials is None else trials
    est = len(plan.coarse) + max(1, int(math.ceil(math.log2(max(stride, 2)))))
    coarse_set = set(plan.coarse)

    def record(k: int, outcome: Verdict, t) -> None:
        plan.ok[k] = outcome == STABLE
        seen[k] = Trial(angle(k), outcome, t, "coarse" if k in coarse_set else "bisect")
        trials.append(seen[k])
        if progress:
            progress(len(trials), max(est, len(trials)))

    if problem.with_pitch(angle(0)).at_rest:  # the equilibrium: nothing to simulate
        plan.ok[0] = True
        seen[0] = Trial(angle(0), STABLE, 0.0, "equilibrium")
        trials.append(seen[0])
    auto = jobs is None and executor is None  # the pool only if it pays
    jobs = default_jobs() if jobs is None else max(1, int(jobs))
    scipy_ahead = None
    if auto and jobs > 1 and _may_need_scipy(problem):  # (loaded already: returns at once)
        # the reference CARE of a tracked run's violent steps, imported while the first
        # run goes on (its kernel releases the GIL): a pool forked after it has it loaded
        # (measured: the main command 0.89x the wall time, issue 16's notes)
        scipy_ahead = in_thread(scipy_linalg)
    if executor is None and (jobs == 1 or auto):
        judged, spent = 0, 0.0
        while not plan.finished():
            if auto and jobs > 1 and judged >= 1:  # the first run prices the rest
                left = max(est - len(trials), 1) * spent / judged
                jobs = pool_size(left, jobs)
                if jobs > 1:
                    break
            k = plan.wanted(ahead=False)[0]
            t0 = time.perf_counter()
            record(k, *judge(problem, angle(k))[1:])
            judged, spent = judged + 1, spent + time.perf_counter() - t0
            auto = auto and jobs > 1
    if not plan.finished():
        # the local pool: this process judges too, beside jobs - 1 workers (one fork
        # fewer, and its runs need no pickling), in a thread, so that the loop hands a
        # worker that finished its next point while this process's own run goes on (the
        # kernels release the GIL; judged in the loop itself, a worker waited for that
        # run to end: the main command took 1.08x the wall time, issue 16's notes); an
        # executor given is used as it is
        here = executor is None
        if scipy_ahead is not None:  # (a fork in the middle of an import: its lock held)
            wait([scipy_ahead])
        ex = executor or shared_pool(jobs - 1)
        slots = getattr(ex, "_max_workers", jobs)
        running: dict = {}
        mine = None  # this process's own run
        try:
            while not plan.finished():
                busy = set(running.values())
                want = [q for q in plan.wanted() if q not in busy]
                free = max(0, slots - (len(running) - (mine is not None)))
                for k in want[:free]:
                    running[ex.submit(judge, problem, angle(k))] = k
                want = want[free:]
                if here and mine is None and want:
                    # this process takes the lowest coarse point left (likely stable:
                    # no violent steps for the reference solver), the workers the
                    # critical path
                    low = [q for q in want if q in coarse_set]
                    k = min(low) if low else want[0]
                    mine = in_thread(judge, problem, angle(k))
                    running[mine] = k
                for fut in wait(running, return_when=FIRST_COMPLETED)[0]:
                    if fut is mine:
                        mine = None
                    record(running.pop(fut), *fut.result()[1:])
        finally:
            for fut in running:  # speculations nobody needs any more
                fut.cancel()
    return _result(plan, seen, lo, hi, tol, angle)


def _may_need_scipy(problem: Problem) -> bool:
    """Whether a sweep's runs are likely to hand steps to the reference CARE: a tracked
    law (not a fixed gain) without a hard input limit (a fallen robot's unbounded input
    runs its wheel rate away and the frozen CARE out of the tracker's reach; the soft
    constraint's extended precision uses scipy's LU). Measured: with hard saturation the
    thesis's freezing runs, stabilised or diverging, hand it none."""
    return not fixed_gain(problem.controller) and problem.saturation != "hard"


def _result(plan: _Plan, seen: dict, lo, hi, tol, angle) -> SweepResult:
    bracket, used, _ = plan.rounds()
    res = SweepResult(None, None, lo, hi, tol, [seen[k] for k in sorted(set(used))])
    good, bad = bracket
    if bad is None:
        res.max_angle_deg = angle(plan.coarse[-1])
        res.note = "every tried angle was stabilised: the maximum is at least hi"
        return res
    if good is None:
        res.first_unstable_deg = angle(bad)
        res.note = "the lowest angle already fails"
        return res
    res.max_angle_deg = angle(good)
    res.first_unstable_deg = angle(bad)
    above = [angle(k) for k in plan.coarse if k > bad and plan.ok[k]]
    if above:
        res.monotone = False
        res.note = (f"verdicts are not monotone: stabilised again at "
                    f"{', '.join(f'{a:g}' for a in above[:5])} deg above the first "
                    f"failure at {angle(bad):g} deg; the maximum reported is below the "
                    f"first boundary")
    return res
