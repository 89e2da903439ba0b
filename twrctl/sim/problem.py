"""A simulation problem in numbers: what the kernel needs, nothing about files.

:class:`Problem` is the resolved, numeric form of a scenario: plant constants,
the controller's design model and gains, saturation, step, conventions and
the initial state. Build one with :func:`twrctl.sim.setup.problem_from_scenario`
or by hand in a notebook.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from ..models import registry


@dataclass(frozen=True)
class Criterion:
    """When a run counts as stabilised (MODEL_NOTES, "Judging stabilised")."""

    window: float = 1.0  # s, the final stretch that is judged
    pitch_tol_deg: float = 0.5
    rate_tol_deg_s: float = 5.0
    bound: float = 1e8  # a physical state beyond this (or non-finite) = diverged
    # the soft constraint's x6 is the controller's state, not the robot's: its own bound
    # [V] (None: only required finite)
    x6_bound: float | None = None


@dataclass(frozen=True)
class Conventions:
    """Thesis-code conventions; each can be switched off (clean textbook loop)."""

    gain_lag: bool = True  # K1..K4 from the previous step's state (A.6.9)
    thesis_integral: bool = True  # x5 by trapezoid; integral of -x1 lagged one step
    clamp_pitch: bool = True  # pitch limited to +-90 deg after each step

    @classmethod
    def thesis(cls) -> "Conventions":
        return cls()

    @classmethod
    def clean(cls) -> "Conventions":
        return cls(gain_lag=False, thesis_integral=False, clamp_pitch=False)


@dataclass(frozen=True)
class SensorEffect:
    """An additive error on one measured state (what the controller sees).

    ``drift``: a ramp [state unit / s] (the thesis's gyro drift is 0.25 deg/s on
    the pitch); ``bias``: a constant; ``noise``: "uniform" (half-width ``spread``)
    or "gaussian" (standard deviation ``spread``) on every ``every``-th step,
    drawn from a generator seeded with ``seed`` (reproducible).
    """

    state: int  # index 0..3 of the physical state measured
    drift: float = 0.0
    bias: float = 0.0
    noise: str = "none"  # none | uniform | gaussian
    spread: float = 0.0
    every: int = 1
    seed: int = 0


@dataclass(frozen=True)
class Estimator:
    """A Kalman filter on the 4 physical states (eq. 5.11-5.16; EKF eq. 6.19-6.24)."""

    kind: str = "none"  # none | kalman (fixed gain, LQG) | ekf (re-solved every step)
    Qk: np.ndarray = field(default_factory=lambda: np.eye(4))
    Rk: np.ndarray = field(default_factory=lambda: 0.2 * np.eye(4))
    replace: tuple = (2,)  # states whose estimate replaces the measurement in the feedback
    linearise_at: str = "true"  # "true" state (thesis code) | "estimate" (realisable)
    # "thesis": Pk from lqr(A4, C', Qk, Rk) as the thesis code calls it (the control-form
    # CARE A'P + PA - ...); "dual": the textbook filter CARE A P + P A' - ...
    riccati: str = "thesis"
    model_const: np.ndarray | None = None  # constants of the filter's model (None: plant's)
    Kf: np.ndarray | None = None  # fixed filter gain (kind "kalman")
    # "physical": on the measured states; "thesis": with the soft constraint, A.6.12's
    # 5-state filter on [x1..x4, x6] driven by w, weights diag(Qk, Qk_x6), diag(Rk, Rk_x6)
    form: str = "physical"
    Qk_x6: float = 1.0
    Rk_x6: float = 0.2
    # "thesis": the rate from y_{i+1} and xhat_i, trapezoid (the listings); "plant": the
    # rate at (xhat_i, y_i, u_i), explicit Euler, as the plant is stepped
    step: str = "thesis"


@dataclass(frozen=True)
class SoftConstraint:
    """Soft input constraint options (eq. 6.7-6.18)."""

    phi: str = "sine"  # sine (thesis) | clamp
    k5: str = "thesis"  # thesis: K5 from a second CARE with phi = clamp(x6) | same
    Ra: float = 0.001


@dataclass(frozen=True)
class IterationOptions:
    """The iteration scheme (thesis 6.3, A.6.8): 40 iterations, F = I by default."""

    n_iter: int = 40
    variant: str = "forward"  # forward (thesis script) | backward (textbook Riccati sweep)
    F: np.ndarray = field(default_factory=lambda: np.eye(4))


@dataclass(frozen=True)
class Problem:
    system: str  # a registered plant's name (models/registry.py): "twr", "cartpole", ...
    plant_const: np.ndarray  # constants of the simulated plant
    design_const: np.ndarray  # constants the controller is designed on
    form: str  # model form for the controller (A, B, C, AB; SDC for the cart-pole)
    switch_deg: float  # Model AB switch angle
    controller: str  # the control law, a key of models/kinds.LAWS (lqr, lqr-sdc-b, freezing,
    # iteration); the scenario's kind (lqg, freezing-ekf ...) is the law + the estimator;
    # the loops read :attr:`law`, its description
    Q: np.ndarray
    R: np.ndarray
    K: np.ndarray  # fixed gain (LQR, or a registered kind's design); zeros otherwise
    P_lin: np.ndarray  # CARE solution of the linearised design model
    saturation: str  # "none" | "hard" | "soft"
    vmax: float
    dt: float
    duration: float
    integrator: str  # "euler" | "rk4"
    conventions: Conventions
    pitch_deg: float  # initial pitch [deg]
    rate_deg_s: float = 0.0  # initial pitch rate [deg/s]
    # x1(0) = x3(0), as the thesis sets it for the TWR (plants whose position follows it)
    wheel_follows_pitch: bool = True
    position0: float = 0.0  # x1(0) when it does not follow the pitch [rad or m]
    criterion: Criterion = field(default_factory=Criterion)
    solver: str = "fast"  # "fast" (tracked Newton) | "scipy" (every step)
    precision: str = "double"  # "double" | "extended": unaccepted steps in fixed point too
    on_solver_failure: str = "hold"  # "hold": keep the last accepted gain | "stop"
    # the initial state multiplied by (1 + x0_perturbation): a rounding-level probe of a
    # limit (analysis/soft_limits.py), 0 for every scenario
    x0_perturbation: float = 0.0
    estimator: Estimator = field(default_factory=Estimator)
    sensors: tuple = ()  # SensorEffect, ...
    soft: SoftConstraint = field(default_factory=SoftConstraint)
    gain_at_true_state: bool = True  # thesis: K(x) at the true state, not the measured one
    iteration: IterationOptions = field(default_factory=IterationOptions)
    # the controller as the robot runs it: (ImplementationSpec, LookupTable | None), or None
    implementation: tuple | None = None
    # what the gains are designed for: the continuous plant, or (discrete) its zero-order
    # hold at design_period_s (dlqr / DARE tables, twrctl.control.discrete)
    design: str = "continuous"
    design_period_s: float = 0.0
    record_every: int = 1
    care_tol: float = 1e-10
    # controller.options as the kind checked them (what a registered kind's design reads)
    controller_options: dict = field(default_factory=dict)

    @cached_property
    def law(self):
        """The control law as every loop reads it (:class:`~twrctl.sim.law.ControlLaw`),
        built once."""
        from .law import ControlLaw
        return ControlLaw.of(self)

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.dt))

    @property
    def window_start(self) -> int:
        """The first step of the judged window (the last ``criterion.window`` seconds)."""
        return int(math.ceil((self.duration - self.criterion.window) / self.dt - 1e-9))

    @property
    def is_soft(self) -> bool:
        return self.saturation == "soft"

    @property
    def plant(self) -> registry.Plant:
        """The plant's description (states, dynamics, forms) in the registry."""
        return registry.get(self.system)

    @property
    def n_states(self) -> int:
        """States simulated: the plant's (5 for the TWR, 4 cart-pole), plus the soft
        constraint's x6."""
        return self.plant.n_states + (1 if self.is_soft else 0)

    @property
    def filter_x6(self) -> bool:
        """The EKF is the thesis's soft-constraint filter (A.6.12): its states are the
        measured ones and x6, its input the controller's w."""
        est = self.estimator
        return est.kind == "ekf" and est.form == "thesis" and self.is_soft

    def filter_weights(self) -> tuple[np.ndarray, np.ndarray]:
        """The filter's (W, V) = (Qk, Rk), with x6's entries for :attr:`filter_x6`."""
        est = self.estimator
        if not self.filter_x6:
            return est.Qk, est.Rk
        n = est.Qk.shape[0] + 1
        W, V = np.zeros((n, n)), np.zeros((n, n))
        W[:-1, :-1], V[:-1, :-1] = est.Qk, est.Rk
        W[-1, -1], V[-1, -1] = est.Qk_x6, est.Rk_x6
        return W, V

    @property
    def n_plant_inputs(self) -> int:
        return self.plant.n_inputs

    @property
    def x0(self) -> np.ndarray:
        pl = self.plant
        follows = pl.position_follows_pitch and self.wheel_follows_pitch
        return pl.initial_state(self.pitch_deg, self.rate_deg_s,
                                None if follows else self.position0, self.n_states)

    @property
    def n_inputs(self) -> int:
        """Controller outputs: the voltages, or the soft constraint's single w."""
        return 1 if self.is_soft else self.K.shape[0]

    @property
    def at_rest(self) -> bool:
        """x0 = 0 measured exactly: f(0, 0) = 0 and u(0) = 0, so the closed loop stays
        there exactly (sensor errors or the robot's sampled sensors would move it)."""
        return not np.any(self.x0) and not self.sensors and self.implementation is None

    def with_pitch(self, pitch_deg: float) -> "Problem":
        """The same problem from another initial pitch (for sweeps)."""
        return replace(self, pitch_deg=float(pitch_deg))

    def sdc(self, x):
        return self.plant.sdc_matrices(x, self.design_const, self.form, self.switch_deg)
