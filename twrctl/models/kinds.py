"""The registry of controller kinds: what each scenario ``controller.kind`` is and needs.

A *law* says what the controller computes at each step (:data:`GAINS`): one fixed gain
designed once on the linearised model, K(x) from the linear model's P with B(x), the
CARE of the frozen A(x), B(x), or a loop of its own (the iteration scheme). A *kind* is
what a scenario names: a law, the estimator in front of it, the plant capabilities it
needs (:mod:`.registry`: ``estimator``, ``iteration``), and whether it may run with the
soft constraint or an input limit. Vocabulary only (no controller code): the scenario
schema validates against it, ``sim/setup`` and ``sim/law`` resolve a kind into the one
description of the law every loop reads (:class:`twrctl.sim.law.ControlLaw`).

The built-in kinds are registered here. Further kinds come from modules named in the
environment variable ``TWRCTL_CONTROLLERS`` (comma-separated import paths or ``.py``
files) or from the ``twrctl.controllers`` entry-point group of an installed package:
the plant registry's mechanism (:func:`twrctl.models.registry.load_plugins`); each is
imported once, on the first lookup of a name not registered, and calls :func:`register`.
A kind with a fixed gain of its own brings its design (``Law.design``: the linearised
model -> K); a law needing anything else at each step reuses one of :data:`GAINS`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .registry import ESTIMATOR, ITERATION

#: environment variable naming extra controller modules (comma-separated import paths)
ENV = "TWRCTL_CONTROLLERS"
#: entry-point group of controller modules in installed packages
ENTRY_POINTS = "twrctl.controllers"
#: the package's modules with a kind of their own (each calls register), imported as
#: the plugins are: a new kind in the package is its module, a line here, its test
BUILTIN: tuple[str, ...] = ()

# what a law computes at each step (the loops' dispatch; sim/codes.py gives the codes)
FIXED = "fixed"  # one gain K of the linearised model, designed once (u = -K x)
SDC_B = "sdc-b"  # K(x) = R^-1 B(x)' P_lin with the linear model's P (A.5.3)
CARE = "care"  # the CARE of the frozen A(x), B(x) at every step (SDRE, eq. 6.4)
OWN_LOOP = "own-loop"  # a loop of its own (the iteration scheme, thesis 6.3)
GAINS = (FIXED, SDC_B, CARE, OWN_LOOP)


@dataclass(frozen=True)
class LinearDesign:
    """What a fixed-gain law's design gets: the design model linearised at the upright
    (SI), the scenario's Q and R, the period of a discrete design (None: continuous),
    the scenario's ``controller.options`` as the kind checked them."""

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    period_s: float | None = None
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Law:
    """A control law as the simulator runs it (``Problem.controller``)."""

    name: str
    gain: str = FIXED  # one of GAINS: what the law computes at each step
    # FIXED only: LinearDesign -> K (m x n); None: the LQR gain (dlqr for a discrete design)
    design: Callable[[LinearDesign], np.ndarray] | None = None
    description: str = ""

    @property
    def fixed_gain(self) -> bool:
        """One gain K of the linearised model (u = -K x)."""
        return self.gain == FIXED

    @property
    def linear_K(self) -> bool:
        """Problem.K holds the linearised model's gain (the law's, else LQR); else zeros."""
        return self.gain in (FIXED, SDC_B)

    @property
    def sdre(self) -> bool:
        """The CARE of the frozen A(x), B(x) at every step (eq. 6.4)."""
        return self.gain == CARE

    @property
    def sdc_b(self) -> bool:
        """K(x) = R^-1 B(x)' P_lin with the linear model's P (A.5.3)."""
        return self.gain == SDC_B

    @property
    def engine(self) -> bool:
        """Runs in the compiled loop (the iteration scheme has its own)."""
        return self.gain != OWN_LOOP

    @property
    def table(self) -> str | None:
        """What a gain table of it holds: "fixed" | "sdc-b" | "freezing" (None: no table)."""
        return {FIXED: "fixed", SDC_B: "sdc-b", CARE: "freezing"}.get(self.gain)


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
    # controller.options -> the options the law's design gets (ValueError: refused);
    # None: the kind takes no options
    options: Callable[[dict], dict] | None = None
    description: str = ""


class _Table(dict):
    """A name -> entry table that loads the controller modules on an unknown name."""

    def __init__(self, what: str, entries):
        super().__init__((e.name, e) for e in entries)
        self.what = what

    def __missing__(self, name):
        load_plugins()
        if dict.__contains__(self, name):
            return dict.__getitem__(self, name)
        raise KeyError(f"unknown controller {self.what} {name!r} "
                       f"(known: {', '.join(map(str, self))})")


LAWS: dict[str, Law] = _Table("law", (
    Law("lqr", FIXED, description="fixed LQR gain of the linearised model"),
    Law("lqr-sdc-b", SDC_B,
        description="K(x) = R^-1 B(x)' P_lin (the thesis's cart-pole LQR, A.5.3)"),
    Law("freezing", CARE,
        description="SDRE: the CARE of the frozen A(x), B(x) at every step (eq. 6.4)"),
    Law("iteration", OWN_LOOP, description="the iteration scheme (thesis 6.3)"),
))

KINDS: dict[str, Kind] = _Table("kind", (
    Kind("lqr", "lqr", sdc_law="lqr-sdc-b", description="fixed-gain LQR"),
    Kind("lqg", "lqr", "kalman", frozenset({ESTIMATOR}),
         description="LQR with a fixed-gain Kalman filter (eq. 5.11-5.16)"),
    Kind("freezing", "freezing", soft=True, description="freezing (SDRE) controller"),
    Kind("freezing-ekf", "freezing", "ekf", frozenset({ESTIMATOR}), soft=True,
         description="freezing controller with an EKF (eq. 6.19-6.24)"),
    Kind("iteration", "iteration", needs=frozenset({ITERATION}), saturation=False,
         description="the iteration scheme (thesis 6.3)"),
))
#: the built-in kinds with a filter in front of the controller
ESTIMATED = tuple(k for k, v in KINDS.items() if v.estimator != "none")
_loaded = False


def register(kind: Kind, law: Law | None = None) -> Kind:
    """Add a controller kind (and the law it runs, if new); a module calls this once at
    import (registering a name again replaces it). Returns the kind."""
    if law is not None:
        if law.gain not in GAINS:
            raise ValueError(f"law {law.name!r}: gain {law.gain!r} is not one of "
                             f"{', '.join(GAINS)}")
        if law.design is not None and law.gain != FIXED:
            raise ValueError(f"law {law.name!r}: a design of its own is a fixed gain's")
        dict.__setitem__(LAWS, law.name, law)
    if not dict.__contains__(LAWS, kind.law):
        raise ValueError(f"kind {kind.name!r}: unknown law {kind.law!r} (register it too)")
    if kind.estimator not in ("none", "kalman", "ekf"):
        raise ValueError(f"kind {kind.name!r}: estimator {kind.estimator!r} is not one of "
                         "none, kalman, ekf")
    dict.__setitem__(KINDS, kind.name, kind)
    return kind


def load_plugins() -> None:
    """Import the controller modules ``TWRCTL_CONTROLLERS`` and entry points name."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    import importlib
    for mod in BUILTIN:
        importlib.import_module(mod)
    from . import registry
    try:
        registry.import_plugins(ENV, ENTRY_POINTS, "controller")
    except registry.PlantError:
        _loaded = False
        raise


def names() -> list[str]:
    """The registered kinds' names (built-in first)."""
    load_plugins()
    return list(KINDS)


def check_options(kind: str, options: dict) -> dict:
    """``controller.options`` as the kind's law gets them (ValueError: refused)."""
    k = KINDS[kind]
    if k.options is None:
        if options:
            raise ValueError(f"kind {kind!r} takes no options, got {', '.join(options)}")
        return {}
    return k.options(dict(options))


def law_of(kind: str, gain_input_matrix: str = "linear") -> str:
    """The law a kind runs (``gain_input_matrix: sdc`` turns LQR into K(x) = R^-1 B(x)' P)."""
    k = KINDS[kind]
    return k.sdc_law if (gain_input_matrix == "sdc" and k.sdc_law) else k.law


def fixed_gain(kind_or_law: str) -> bool:
    """A scenario kind or a law whose gain is one fixed K (lqr, lqg)."""
    if kind_or_law not in KINDS:
        load_plugins()
    law = KINDS[kind_or_law].law if kind_or_law in KINDS else kind_or_law
    return LAWS[law].fixed_gain


def design_of(law: str) -> Callable[[LinearDesign], np.ndarray] | None:
    """A fixed-gain law's own design (None: the LQR gain, or a law not registered)."""
    try:
        return LAWS[law].design
    except KeyError:
        return None


__all__ = ["Law", "LAWS", "Kind", "KINDS", "ESTIMATED", "LinearDesign", "FIXED", "SDC_B",
           "CARE", "OWN_LOOP", "GAINS", "register", "names", "check_options", "law_of",
           "fixed_gain", "design_of", "load_plugins"]

