"""Scenario -> Problem: resolve presets, design the fixed gains, fill the numbers."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..control.care import CareError, care, lqr
from ..control.discrete import DareError, lqr_sampled, same_rows
from ..io.scenario import (STATE_INDEX, EstimatorSpec, MotorSpec, ParamsSpec, Scenario,
                           ScenarioError, as_matrix)
from ..models import cartpole, twr
from ..models.params import CARTPOLE_PRESETS, MOTORS, TWR_PRESETS, Motor
from ..tables.build import THESIS_X3, THESIS_X4, table_from_problem
from ..tables.source import TableHandle
from ..tables.table import LookupTable
from .problem import (Conventions, Criterion, Estimator, IterationOptions, Problem,
                      SensorEffect, SoftConstraint)


def resolve_body(system: str, spec: ParamsSpec):
    extra = {k: v for k, v in (spec.model_extra or {}).items() if v is not None}
    base = (TWR_PRESETS if system == "twr" else CARTPOLE_PRESETS)[spec.preset]
    return replace(base, **extra)


def resolve_motor(spec: MotorSpec) -> Motor:
    extra = {k: v for k, v in (spec.model_extra or {}).items() if v is not None}
    ds = extra.pop("datasheet", None)
    if ds is not None:  # datasheet units -> SI in Motor.from_datasheet
        m = Motor.from_datasheet("custom", **ds)
        return replace(m, **extra)
    if spec.preset is None:
        return Motor(name="custom", **extra)
    return replace(MOTORS[spec.preset], **extra)


def plant_constants(system: str, params: ParamsSpec, motor: MotorSpec | None,
                    source: str | None = None) -> np.ndarray:
    body = resolve_body(system, params)
    if system == "twr":
        mot = resolve_motor(motor)
        if body.M + mot.body_mass_delta <= 0:
            raise ScenarioError(f"the body mass with this motor is {body.M:g} + "
                                f"{mot.body_mass_delta:g} kg, not positive", source=source,
                                field="plant.motor.body_mass_delta")
        return twr.constants(body, mot)
    return cartpole.constants(body)


def problem_from_scenario(sc: Scenario, source: str | None = None) -> Problem:
    system = sc.plant.system
    cp = plant_constants(system, sc.plant.params, sc.plant.motor, source)
    if sc.design is not None:
        dparams = sc.design.params or sc.plant.params
        dmotor = sc.design.motor or sc.plant.motor
        cd = plant_constants(system, dparams, dmotor, source)
    else:
        cd = cp
    n, m = (5, 2) if system == "twr" else (4, 1)
    Q = as_matrix(sc.controller.Q, n)
    R = as_matrix(sc.controller.R, m)
    mod = twr if system == "twr" else cartpole
    A0, B0 = mod.linearised(cd)
    try:
        K, P = lqr(A0, B0, Q, R)
    except CareError as exc:
        raise ScenarioError(f"the linearised design model has no stabilising LQR gain "
                            f"for this Q and R ({exc})", source=source,
                            field="controller") from None
    design, design_T = "continuous", 0.0
    impl = sc.implementation
    if impl is not None and impl.design == "discrete":
        design, design_T = "discrete", impl.period
        try:
            K = same_rows(lqr_sampled(A0, B0, Q, R, design_T)[0])
        except DareError as exc:
            raise ScenarioError(f"the zero-order hold of the linearised design model at "
                                f"{design_T * 1e3:g} ms has no stabilising discrete LQR gain "
                                f"for this Q and R ({exc})", source=source,
                                field="implementation.design") from None
    kind = sc.controller.kind
    est = Estimator()
    if kind in ("lqg", "freezing-ekf"):
        est = _estimator(sc, A0, cd, source)
        kind = "lqr" if kind == "lqg" else "freezing"
    if kind == "lqr" and sc.controller.gain_input_matrix == "sdc":
        kind = "lqr-sdc-b"
    if kind in ("freezing", "iteration"):
        K = np.zeros_like(K)
    itopt = IterationOptions()
    if sc.controller.iteration is not None:
        io_ = sc.controller.iteration
        itopt = IterationOptions(n_iter=io_.iterations, variant=io_.variant,
                                 F=as_matrix(io_.F, 4))
    if system == "twr":
        motor = resolve_motor(sc.plant.motor)
        vmax = sc.saturation.vmax if sc.saturation.vmax is not None else motor.vmax
    else:
        vmax = sc.saturation.vmax
        if vmax is None:
            if sc.saturation.kind == "hard":
                raise ScenarioError("the cart-pole has no motor: give the force limit in N",
                                    source=source, field="saturation.vmax")
            vmax = float("inf")
    sat = sc.saturation
    soft = SoftConstraint(phi=sat.phi, k5=sat.k5, Ra=sat.Ra)
    sensors = tuple(_sensor(x) for x in sc.sensors)
    cv = sc.simulation.conventions
    init = sc.initial
    wheel_follows = init.wheel == "pitch"
    position0 = 0.0
    if system == "twr" and not wheel_follows:
        position0 = math.radians(float(init.wheel))
    elif system == "cartpole":
        wheel_follows = False
        position0 = init.position
    cr = sc.criterion
    prob = Problem(
        system=system, plant_const=cp, design_const=cd, form=sc.model.form,
        switch_deg=sc.model.switch_angle, controller=kind, Q=Q, R=R, K=K, P_lin=P,
        saturation=sc.saturation.kind, vmax=float(vmax), dt=sc.simulation.dt,
        duration=sc.simulation.duration, integrator=sc.simulation.integrator,
        conventions=Conventions(cv.gain_lag, cv.thesis_integral, cv.clamp_pitch),
        pitch_deg=init.pitch, rate_deg_s=init.pitch_rate, wheel_follows_pitch=wheel_follows,
        position0=position0,
        criterion=Criterion(cr.window, cr.pitch_tol, cr.rate_tol, cr.bound, cr.x6_bound),
        solver=sc.controller.solver, precision=sc.controller.precision,
        record_every=sc.simulation.record_every,
        estimator=est, sensors=sensors, soft=soft, gain_at_true_state=cv.gain_at_true_state,
        iteration=itopt, design=design, design_period_s=design_T,
    )
    if sc.implementation is not None:
        from .sampled import resolve_timing
        sc = resolve_timing(sc, source)
        # the table is built (or read) once, when first needed: by the simulator, or by
        # `lut` / `deploy`, which reuse it (a failure is raised then, naming its cells)
        table = TableHandle.of(prob, sc.implementation, sc.name, source)
        prob = replace(prob, implementation=(sc.implementation, table))
    return prob


def build_table(scenario: Scenario, x3=THESIS_X3, x4=THESIS_X4, include_k5: bool = False,
                what: str = "gains", *, source: str | None = None,
                allow_failures: bool = False) -> LookupTable:
    """Tabulate a scenario's controller over the grid
    (:func:`twrctl.tables.build.table_from_problem` on the scenario's problem)."""
    return table_of(problem_from_scenario(scenario, source=source), scenario, x3, x4,
                    include_k5, what, allow_failures=allow_failures)


def table_of(problem: Problem, scenario: Scenario, x3=None, x4=None,
             include_k5: bool = False, what: str = "gains", *,
             allow_failures: bool = False) -> LookupTable:
    """The table of a scenario's problem over x3 x x4 (None: ``implementation.grid``,
    else the thesis's): the problem's own (built once, shared with its simulation) when
    the request is what the implementation builds, else one built for the request."""
    impl = scenario.implementation
    g3, g4 = impl.grid.as_tuples() if impl is not None else (THESIS_X3, THESIS_X4)
    grid = (tuple(x3 or g3), tuple(x4 or g4))
    handle = problem.implementation[1] if problem.implementation is not None else None
    if (handle is not None and handle.spec.strip() == "build" and not include_k5
            and what == "gains" and not allow_failures and problem.controller != "lqr"):
        return handle.with_grid(grid).get(None)
    return table_from_problem(problem, *grid, include_k5=include_k5, what=what,
                              name=scenario.name,
                              lookup=impl.lookup if impl is not None else "nearest",
                              period_s=impl.period if impl is not None else None,
                              allow_failures=allow_failures)



def _sensor(spec) -> SensorEffect:
    """Scenario units (deg, deg/s) -> SI (rad, rad/s)."""
    k = STATE_INDEX[spec.state]
    nz = spec.noise
    return SensorEffect(state=k, drift=math.radians(spec.drift), bias=math.radians(spec.bias),
                        noise=nz.kind if nz else "none",
                        spread=math.radians(nz.spread) if nz else 0.0,
                        every=nz.every if nz else 1, seed=nz.seed if nz else 0)


def kalman_gain(A4, Qk, Rk, riccati: str = "thesis"):
    """Kf = Pk C' Rk^-1 with C = I4 (eq. 5.14-5.16).

    ``riccati="dual"``: Pk from the filter CARE A P + P A' - P Rk^-1 P + Qk = 0;
    ``"thesis"``: from lqr(A4, C', Qk, Rk) as the thesis code calls it, which solves
    A'P + PA - ... and reproduces the Pk printed in appendix A.5.7.
    """
    Pk = care(A4.T if riccati == "dual" else A4, np.eye(4), Qk, Rk)
    return Pk @ np.linalg.inv(Rk), Pk


def _estimator(sc: Scenario, A0, cd, source) -> Estimator:
    spec = sc.estimator or EstimatorSpec()
    Qk = as_matrix(spec.Qk, 4)
    Rk = as_matrix(spec.Rk, 4)
    kind = "kalman" if sc.controller.kind == "lqg" else "ekf"
    Kf = None
    if kind == "kalman":
        try:
            Kf, _ = kalman_gain(A0[:4, :4], Qk, Rk, spec.riccati)
        except CareError as exc:
            raise ScenarioError(f"no stabilising Kalman gain for this Qk, Rk ({exc})",
                                source=source, field="estimator") from None
    return Estimator(kind=kind, Qk=Qk, Rk=Rk,
                     replace=tuple(STATE_INDEX[s] for s in spec.replace),
                     linearise_at=spec.linearise_at, riccati=spec.riccati,
                     model_const=cd if spec.model == "design" else None, Kf=Kf)
