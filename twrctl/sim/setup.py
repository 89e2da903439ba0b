"""Scenario -> Problem: resolve presets, design the fixed gains, fill the numbers."""
from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from ..control.care import CareError, care_fast, lqr
from ..control.discrete import DareError, lqr_sampled, same_rows
from ..io.schema.scenario import EstimatorSpec, MotorSpec, ParamsSpec, Scenario, ScenarioError, as_matrix
from ..models import registry
from ..models.kinds import KINDS, LAWS, check_options, law_of
from ..models.params import MOTORS, Motor
from .problem import (Conventions, Criterion, Estimator, IterationOptions, Problem,
                      SensorEffect, SoftConstraint)

if TYPE_CHECKING:  # (the tables room loads only for a table-driven scenario)
    from ..tables.table import LookupTable


def resolve_body(system: str, spec: ParamsSpec):
    extra = {k: v for k, v in (spec.model_extra or {}).items() if v is not None}
    base = registry.get(system).presets[spec.preset]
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
    plant = registry.get(system)
    body = resolve_body(system, params)
    try:
        return plant.constants(body, resolve_motor(motor) if plant.motor else None)
    except registry.PlantError as exc:
        raise ScenarioError(str(exc), source=source, field=exc.field) from None


def problem_from_scenario(sc: Scenario, source: str | None = None) -> Problem:
    system = sc.plant.system
    cp = plant_constants(system, sc.plant.params, sc.plant.motor, source)
    if sc.design is not None:
        dparams = sc.design.params or sc.plant.params
        dmotor = sc.design.motor or sc.plant.motor
        cd = plant_constants(system, dparams, dmotor, source)
    else:
        cd = cp
    plant = registry.get(system)
    n, m = plant.n_states, plant.n_inputs
    Q = as_matrix(sc.controller.Q, n)
    R = as_matrix(sc.controller.R, m)
    A0, B0 = plant.linearised(cd)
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
    est = Estimator()
    if KINDS[sc.controller.kind].estimator != "none":
        est = _estimator(sc, A0, cd, source)
    kind = law_of(sc.controller.kind, sc.controller.gain_input_matrix)
    options = _options(sc, source)
    own = _own_gain(kind, A0, B0, Q, R, design_T if design == "discrete" else None, options,
                    source)
    if own is not None:  # a registered kind's fixed gain (models/kinds.py Law.design)
        K = own
    if not LAWS[kind].linear_K:
        K = np.zeros_like(K)
    itopt = IterationOptions()
    if sc.controller.iteration is not None:
        io_ = sc.controller.iteration
        itopt = IterationOptions(n_iter=io_.iterations, variant=io_.variant,
                                 F=as_matrix(io_.F, plant.measured))
    if plant.motor:
        motor = resolve_motor(sc.plant.motor)
        vmax = sc.saturation.vmax if sc.saturation.vmax is not None else motor.vmax
    else:
        vmax = sc.saturation.vmax
        if vmax is None:
            if sc.saturation.kind == "hard":
                raise ScenarioError(f"the {plant.short} has no motor: give the "
                                    f"{plant.input_noun} limit in {plant.input_unit}",
                                    source=source, field="saturation.vmax")
            vmax = float("inf")
    sat = sc.saturation
    soft = SoftConstraint(phi=sat.phi, k5=sat.k5, Ra=sat.Ra)
    sensors = tuple(_sensor(x, plant) for x in sc.sensors)
    cv = sc.simulation.conventions
    init = sc.initial
    wheel_follows = init.wheel == "pitch" and plant.position_follows_pitch
    position0 = 0.0
    if plant.position_follows_pitch and not wheel_follows:
        position0 = math.radians(float(init.wheel))
    elif not plant.position_follows_pitch and plant.position is not None:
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
        on_solver_failure=sc.controller.on_solver_failure,
        record_every=sc.simulation.record_every,
        estimator=est, sensors=sensors, soft=soft, gain_at_true_state=cv.gain_at_true_state,
        iteration=itopt, design=design, design_period_s=design_T,
        controller_options=options,
    )
    if sc.implementation is not None:
        from .sampled import resolve_timing
        sc = resolve_timing(sc, source)
        # the table is built (or read) once, when first needed: by the simulator, or by
        # `lut` / `deploy`, which reuse it (a failure is raised then, naming its cells)
        from ..tables.source import TableHandle
        table = TableHandle.of(prob, sc.implementation, sc.name, source)
        prob = replace(prob, implementation=(sc.implementation, table))
    return prob


def _options(sc: Scenario, source: str | None) -> dict:
    """``controller.options`` as the kind checks them."""
    try:
        return check_options(sc.controller.kind, sc.controller.options)
    except ValueError as exc:
        raise ScenarioError(str(exc), source=source, field="controller.options") from None


def _own_gain(law: str, A0, B0, Q, R, period_s, options: dict, source: str | None):
    """The fixed gain of a law with a design of its own, or None (LQR)."""
    from ..tables.design import own_gain
    try:
        return own_gain(law, A0, B0, Q, R, period_s, options)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ScenarioError(f"the {law} design found no gain for this scenario ({exc})",
                            source=source, field="controller") from None


def build_table(scenario: Scenario, x3=None, x4=None, include_k5: bool = False,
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
    else the plant's default, the thesis's for the TWR): the problem's own (built once, shared with its simulation) when
    the request is what the implementation builds, else one built for the request."""
    impl = scenario.implementation
    g3, g4 = impl.grid.as_tuples() if impl is not None else problem.plant.table_grid
    grid = (tuple(x3 or g3), tuple(x4 or g4))
    handle = problem.implementation[1] if problem.implementation is not None else None
    if (handle is not None and handle.spec.strip() == "build" and not include_k5
            and what == "gains" and not allow_failures and not LAWS[problem.controller].fixed_gain):
        return handle.with_grid(grid).get(None)
    from ..tables.build import table_from_problem
    return table_from_problem(problem, *grid, include_k5=include_k5, what=what,
                              name=scenario.name,
                              lookup=impl.lookup if impl is not None else "nearest",
                              period_s=impl.period if impl is not None else None,
                              allow_failures=allow_failures)



def _sensor(spec, plant: registry.Plant) -> SensorEffect:
    """Scenario units (deg, deg/s) -> SI (rad, rad/s)."""
    k = plant.state_names().index(spec.state)
    nz = spec.noise
    return SensorEffect(state=k, drift=math.radians(spec.drift), bias=math.radians(spec.bias),
                        noise=nz.kind if nz else "none",
                        spread=math.radians(nz.spread) if nz else 0.0,
                        every=nz.every if nz else 1, seed=nz.seed if nz else 0)


def kalman_gain(A4, Qk, Rk, riccati: str = "thesis"):
    """Kf = Pk C' Rk^-1 with C = I (eq. 5.14-5.16).

    ``riccati="dual"``: Pk from the filter CARE A P + P A' - P Rk^-1 P + Qk = 0;
    ``"thesis"``: from lqr(A4, C', Qk, Rk) as the thesis code calls it, which solves
    A'P + PA - ... and reproduces the Pk printed in appendix A.5.7.
    """
    Pk = care_fast(A4.T if riccati == "dual" else A4, np.eye(len(A4)), Qk, Rk)
    return Pk @ np.linalg.inv(Rk), Pk


def _estimator(sc: Scenario, A0, cd, source) -> Estimator:
    spec = sc.estimator or EstimatorSpec()
    plant = sc.plant.registered
    nm = plant.measured
    Qk = as_matrix(spec.Qk, nm)
    Rk = as_matrix(spec.Rk, nm)
    kind = KINDS[sc.controller.kind].estimator
    Kf = None
    if kind == "kalman":
        try:
            Kf, _ = kalman_gain(A0[:nm, :nm], Qk, Rk, spec.riccati)
        except CareError as exc:
            raise ScenarioError(f"no stabilising Kalman gain for this Qk, Rk ({exc})",
                                source=source, field="estimator") from None
    return Estimator(kind=kind, Qk=Qk, Rk=Rk,
                     replace=tuple(plant.state_names().index(s) for s in spec.replace),
                     linearise_at=spec.linearise_at, riccati=spec.riccati,
                     model_const=cd if spec.model == "design" else None, Kf=Kf,
                     form=spec.form, Qk_x6=spec.Qk_x6, Rk_x6=spec.Rk_x6, step=spec.step)
