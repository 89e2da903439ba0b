"""What a simulation returns: the one :class:`Verdict`, the one judge, the result.

Every run ends with a :class:`Verdict` (a ``str`` enum, so JSON, HDF5 attributes and
the CLI print exactly ``"stabilised"``, ``"not settled"``, ...), decided with the time
and the reason in a :class:`Judgement`. :func:`judge` is the one place where
"stabilised" is decided (MODEL_NOTES, "Judging stabilised"): the exact engine, the
sampled loop and the iteration scheme all call it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING

from . import codes as C

if TYPE_CHECKING:  # (annotations only: the CLI imports this module for the verdicts)
    import numpy as np

    from .problem import Problem


class Verdict(StrEnum):
    """How a run ended (the value is the text every output uses)."""
    STABILISED = "stabilised"
    NOT_SETTLED = "not settled"
    DIVERGED = "diverged"
    CONTROLLER_FAILURE = "controller failure"
    ESTIMATOR_FAILURE = "estimator failure"

    @property
    def stabilised(self) -> bool:
        return self is Verdict.STABILISED


#: the verdicts as integer codes (region-of-attraction grids, compact maps): one per member
VERDICT_CODES = {v: k for k, v in enumerate(Verdict)}


@dataclass
class Judgement:
    """A verdict with when it was decided (divergence / failure / last unsettled), why,
    and the state at a failure."""
    outcome: Verdict
    time: float | None
    reason: str = ""
    state: list[float] | None = None

    @property
    def stabilised(self) -> bool:
        return self.outcome is Verdict.STABILISED


def settled(window_pitch_rad: float, window_rate_rad_s: float, criterion) -> bool:
    """Inside the settling band over the judged window: |pitch| < ``pitch_tol`` and
    |pitch rate| < ``rate_tol`` (a NaN peak, no window, is not settled)."""
    return bool(window_pitch_rad < math.radians(criterion.pitch_tol_deg)
                and window_rate_rad_s < math.radians(criterion.rate_tol_deg_s))


def judge(status: int, metrics: dict, criterion, *, time_s: float, duration_s: float,
          window_rad: tuple[float, float], reason: str = "",
          state: list[float] | None = None) -> Judgement:
    """The verdict of a run that the loop ended with ``status`` (a ``codes.ST_*`` of
    the loop: done, diverged or left the band early) at ``time_s``; ``window_rad``:
    the largest |pitch| [rad] and |pitch rate| [rad/s] over the judged window;
    ``metrics``: the run's summary (its settling time and window peaks in degrees);
    ``reason`` replaces the default one of a divergence."""
    if status == C.ST_DIVERGED:
        return Judgement(Verdict.DIVERGED, time_s, reason or
                         f"a state left the bound {criterion.bound:g} or became non-finite",
                         state)
    if status == C.ST_UNSETTLED:
        return Judgement(Verdict.NOT_SETTLED, time_s, "left the settling band inside the "
                         "judged window (stopped early)")
    if status != C.ST_DONE:
        raise ValueError(f"status {status} is not an end of a run")
    if settled(*window_rad, criterion):
        return Judgement(Verdict.STABILISED, metrics["settling_time_s"],
                         "inside the settling band over the judged window")
    return Judgement(Verdict.NOT_SETTLED, duration_s,
                     f"over the last {criterion.window:g} s |pitch| reached "
                     f"{metrics['final_window_peak_pitch_deg']:.3g} deg and |rate| "
                     f"{metrics['final_window_peak_rate_deg_s']:.3g} deg/s")


def diverged_reason(plant, x, bound: float, clamp: bool) -> str:
    """Why a run diverged, from its last state ``x`` (SI): the first of the plant's states
    that left ``bound`` or became non-finite, and whether the pitch lay at the +-90 deg
    clamp then (the thesis code's convention: the plant has fallen, its rates run away);
    "" when no state is past the bound (:func:`judge`'s own reason then)."""
    bad = [j for j in range(plant.n_states) if not abs(x[j]) <= bound]
    if not bad:
        return ""
    st = plant.states[bad[0]]
    v = float(x[bad[0]])
    why = (f"{st.name} became non-finite" if not math.isfinite(v) else
           f"{st.name} reached {v:.3g} {st.unit} (the bound is {bound:g})")
    pitch = float(x[plant.pitch])
    if clamp and abs(abs(pitch) - 0.5 * math.pi) < 1e-12:
        why += (f", with the {plant.states[plant.pitch].name} at the "
                f"{'+' if pitch > 0 else '-'}90 deg clamp: fallen")
    return why


def recorded(status: int, i: int, every: int, capacity: int) -> int:
    """The trace rows a loop filled when it returned ``(i, status)``. It records step i
    before the plant step, so a run that diverged (``i``: the state that left the bound,
    never acted on) or stopped at a gain it could not compute (before step i's record)
    filled the rows up to step i - 1."""
    last = i if status in (C.ST_DONE, C.ST_UNSETTLED) else i - 1
    return max(0, min(capacity, last // every + 1)) if last >= 0 else 0


@dataclass
class SimResult:
    problem: Problem
    t: np.ndarray
    x: np.ndarray  # (samples, states), SI (rad, rad/s, m)
    u_cmd: np.ndarray  # commanded input before saturation
    u: np.ndarray  # applied input
    K: np.ndarray  # (samples, inputs, states) gain used at each sample
    verdict: Judgement
    metrics: dict = field(default_factory=dict)
    solver_stats: dict = field(default_factory=dict)
    xhat: np.ndarray | None = None  # estimated physical states (when there is a filter)
    y: np.ndarray | None = None  # the 4 states as the controller saw them
    iterates: np.ndarray | None = None  # iteration scheme: (iteration, sample, state)
    cond_P: np.ndarray | None = None  # soft constraint: cond(P) of its CARE per sample
    # per sample: the gain was held (on_solver_failure: hold; None: a loop that holds none)
    held: np.ndarray | None = None
