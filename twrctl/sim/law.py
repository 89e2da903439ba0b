"""The one description of a run's control law: what it needs at each step.

:class:`ControlLaw` is built once from a problem (:attr:`Problem.law
<twrctl.sim.problem.Problem.law>`, from the scenario's kind in the registry of
:mod:`twrctl.models.kinds`) and read by every loop: the engine chooses the loop by it
(:attr:`ControlLaw.loop`), the compiled kernel and the sampled loop get their integer
codes from it in one place (:func:`twrctl.sim.codes.kernel_codes`,
:func:`twrctl.sim.codes.tick_mode`), the warm-up lists the CARE trackers it needs.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..models import kinds

#: the loops that run a law
ENGINE, SAMPLED, ITERATION = "engine", "sampled", "iteration"


@dataclass(frozen=True)
class ControlLaw:
    """What a run's controller needs at each step."""

    name: str  # the law (a key of models/kinds.LAWS): lqr, lqr-sdc-b, freezing, ...
    gain: str  # kinds.FIXED | SDC_B | CARE | OWN_LOOP: how the gain is had each step
    estimator: str = "none"  # none | kalman (fixed gain) | ekf | ekf-x6 (A.6.12, with x6)
    soft: bool = False  # the augmented input state x6 (eq. 6.7): a 6-state CARE, input w
    sampled: bool = False  # run as the robot runs it (implementation:): ticks, sensors
    table: bool = False  # the sampled loop reads its gains from a table (else fixed/exact)
    discrete: bool = False  # the gains are designed for the zero-order hold at the period

    @classmethod
    def of(cls, problem) -> "ControlLaw":
        """The law of a :class:`~twrctl.sim.problem.Problem`."""
        law = kinds.LAWS[problem.controller]
        est = problem.estimator.kind
        if problem.filter_x6:
            est = "ekf-x6"
        impl = problem.implementation
        table = False
        if impl is not None:
            from ..tables.source import needs_table
            table = needs_table(impl[0].table, problem.controller)
        return cls(law.name, law.gain, est, bool(problem.is_soft), impl is not None, table,
                   problem.design == "discrete")

    @property
    def loop(self) -> str:
        """The loop that runs it: ENGINE (compiled, exact), SAMPLED, or ITERATION."""
        if self.sampled:
            return SAMPLED
        return ITERATION if self.gain == kinds.OWN_LOOP else ENGINE

    @property
    def fixed(self) -> bool:
        return self.gain == kinds.FIXED

    @property
    def care(self) -> bool:
        """A CARE of the frozen model at every step (its tracker is compiled)."""
        return self.gain == kinds.CARE

    @property
    def filtered(self) -> bool:
        return self.estimator != "none"

    @property
    def ekf(self) -> bool:
        """The filter's gain is re-solved every step (its CARE tracked)."""
        return self.estimator in ("ekf", "ekf-x6")
