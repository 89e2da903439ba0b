"""Scenario -> Problem: resolve presets, design the fixed gains, fill the numbers."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..control.care import CareError, lqr
from ..io.scenario import MotorSpec, ParamsSpec, Scenario, ScenarioError, as_matrix
from ..models import cartpole, twr
from ..models.params import CARTPOLE_PRESETS, MOTORS, TWR_PRESETS, Motor
from .problem import Conventions, Criterion, Problem


def resolve_body(system: str, spec: ParamsSpec):
    extra = {k: v for k, v in (spec.model_extra or {}).items() if v is not None}
    base = (TWR_PRESETS if system == "twr" else CARTPOLE_PRESETS)[spec.preset]
    return replace(base, **extra)


def resolve_motor(spec: MotorSpec) -> Motor:
    extra = {k: v for k, v in (spec.model_extra or {}).items() if v is not None}
    if spec.preset is None:
        return Motor(name="custom", **extra)
    return replace(MOTORS[spec.preset], **extra)


def plant_constants(system: str, params: ParamsSpec, motor: MotorSpec | None) -> np.ndarray:
    body = resolve_body(system, params)
    if system == "twr":
        return twr.constants(body, resolve_motor(motor))
    return cartpole.constants(body)


def problem_from_scenario(sc: Scenario, source: str | None = None) -> Problem:
    system = sc.plant.system
    cp = plant_constants(system, sc.plant.params, sc.plant.motor)
    if sc.design is not None:
        dparams = sc.design.params or sc.plant.params
        dmotor = sc.design.motor or sc.plant.motor
        cd = plant_constants(system, dparams, dmotor)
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
    kind = sc.controller.kind
    if kind == "lqr" and sc.controller.gain_input_matrix == "sdc":
        kind = "lqr-sdc-b"
    if kind != "lqr":
        K = np.zeros_like(K) if kind == "freezing" else K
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
    cv = sc.simulation.conventions
    init = sc.initial
    wheel_follows = init.wheel == "pitch"
    position0 = 0.0
    if system == "twr" and not wheel_follows:
        position0 = np.radians(float(init.wheel))
    elif system == "cartpole":
        wheel_follows = False
        position0 = init.position
    cr = sc.criterion
    return Problem(
        system=system, plant_const=cp, design_const=cd, form=sc.model.form,
        switch_deg=sc.model.switch_angle, controller=kind, Q=Q, R=R, K=K, P_lin=P,
        saturation=sc.saturation.kind, vmax=float(vmax), dt=sc.simulation.dt,
        duration=sc.simulation.duration, integrator=sc.simulation.integrator,
        conventions=Conventions(cv.gain_lag, cv.thesis_integral, cv.clamp_pitch),
        pitch_deg=init.pitch, rate_deg_s=init.pitch_rate, wheel_follows_pitch=wheel_follows,
        position0=position0,
        criterion=Criterion(cr.window, cr.pitch_tol, cr.rate_tol, cr.bound),
        solver=sc.controller.solver, record_every=sc.simulation.record_every,
    )
