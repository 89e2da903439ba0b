"""The table of controller kinds: what each scenario ``controller.kind`` is and needs.

Vocabulary only (no controller code): the scenario schema validates against it,
``sim/setup`` resolves a kind into the control law the loop runs and the estimator
in front of it, tables and figures ask it whether a gain is fixed or state
dependent. A new kind is a new row here plus its law in the loop.

``needs`` names plant capabilities (:mod:`.registry`: ``estimator``,
``iteration``) the kind cannot run without.
"""
from __future__ import annotations

from dataclasses import dataclass

from .registry import ESTIMATOR, ITERATION


@dataclass(frozen=True)
class Law:
    """A control law as the simulator runs it (``Problem.controller``)."""

    name: str
    fixed_gain: bool = False  # one gain K of the linearised model (u = -K x)
    linear_K: bool = False  # Problem.K holds the linearised model's LQR gain (else zeros)
    sdre: bool = False  # the CARE of the frozen A(x), B(x) at every step (eq. 6.4)
    sdc_b: bool = False  # K(x) = R^-1 B(x)' P_lin with the linear model's P (A.5.3)
    engine: bool = True  # runs in the compiled loop (the iteration scheme has its own)
    description: str = ""

    @property
    def table(self) -> str | None:
        """What a gain table of it holds: "fixed" | "sdc-b" | "freezing" (None: no table)."""
        return ("fixed" if self.fixed_gain else "sdc-b" if self.sdc_b
                else "freezing" if self.sdre else None)


LAWS: dict[str, Law] = {law.name: law for law in (
    Law("lqr", fixed_gain=True, linear_K=True,
        description="fixed LQR gain of the linearised model"),
    Law("lqr-sdc-b", linear_K=True, sdc_b=True,
        description="K(x) = R^-1 B(x)' P_lin (the thesis's cart-pole LQR, A.5.3)"),
    Law("freezing", sdre=True,
        description="SDRE: the CARE of the frozen A(x), B(x) at every step (eq. 6.4)"),
    Law("iteration", engine=False, description="the iteration scheme (thesis 6.3)"),
)}


@dataclass(frozen=True)
class Kind:
    """A scenario's ``controller.kind``."""

    name: str
    law: str  # the law it runs (a key of LAWS)
    estimator: str = "none"  # none | kalman (fixed gain, LQG) | ekf (re-solved every step)
    needs: frozenset = frozenset()  # plant capabilities
    soft: bool = False  # may run with the soft input constraint
    saturation: bool = True  # may run with an input limit
    sdc_law: str | None = None  # the law with gain_input_matrix: sdc (needs SDC_GAIN)
    description: str = ""


KINDS: dict[str, Kind] = {k.name: k for k in (
    Kind("lqr", "lqr", sdc_law="lqr-sdc-b", description="fixed-gain LQR"),
    Kind("lqg", "lqr", "kalman", frozenset({ESTIMATOR}),
         description="LQR with a fixed-gain Kalman filter (eq. 5.11-5.16)"),
    Kind("freezing", "freezing", soft=True, description="freezing (SDRE) controller"),
    Kind("freezing-ekf", "freezing", "ekf", frozenset({ESTIMATOR}), soft=True,
         description="freezing controller with an EKF (eq. 6.19-6.24)"),
    Kind("iteration", "iteration", needs=frozenset({ITERATION}), saturation=False,
         description="the iteration scheme (thesis 6.3)"),
)}
#: every kind with a filter in front of the controller
ESTIMATED = tuple(k for k, v in KINDS.items() if v.estimator != "none")


def law_of(kind: str, gain_input_matrix: str = "linear") -> str:
    """The law a kind runs (``gain_input_matrix: sdc`` turns LQR into K(x) = R^-1 B(x)' P)."""
    k = KINDS[kind]
    return k.sdc_law if (gain_input_matrix == "sdc" and k.sdc_law) else k.law


def fixed_gain(kind_or_law: str) -> bool:
    """A scenario kind or a law whose gain is one fixed K (lqr, lqg)."""
    law = KINDS[kind_or_law].law if kind_or_law in KINDS else kind_or_law
    return LAWS[law].fixed_gain


__all__ = ["Law", "LAWS", "Kind", "KINDS", "ESTIMATED", "law_of", "fixed_gain"]
