"""What a table is made for: the design it tabulates, and what identifies it.

A table needs only the design part of a simulation problem: the plant, the
design model's constants, form and switch angle, the controller kind, Q, R,
the linear design's P, the design (continuous, or discrete at a period) and
the voltage limit. :class:`Design` names those fields; the simulator's
:class:`twrctl.sim.problem.Problem` has them (so does any object a notebook
builds), and nothing here imports the simulator.
"""
from __future__ import annotations

import hashlib
import json
from typing import Protocol

import numpy as np

from ..control import care as care_mod
from ..control import discrete
from ..models import kinds, registry
from ..models.kinds import LAWS
from .table import LutError


class Design(Protocol):
    """The fields of a design that decide a table's numbers (see the module doc)."""

    system: str  # a registered plant (models/registry.py): "twr", "cartpole", ...
    design_const: np.ndarray  # constants of the design model
    form: str  # model form (A, B, C, AB; SDC for the cart-pole)
    switch_deg: float  # Model AB switch angle [deg]
    controller: str  # the control law, a key of models/kinds.LAWS
    Q: np.ndarray
    R: np.ndarray
    P_lin: np.ndarray  # CARE solution of the linearised design model
    design: str  # "continuous" | "discrete"
    design_period_s: float  # the discrete design's period [s]
    vmax: float  # hard saturation [V or N]
    # (optional) controller_options: dict, what a registered kind's own design reads


def plant_of(problem: Design) -> registry.Plant:
    """The registered plant of a design (its linearisation, SDC forms, states)."""
    return registry.get(problem.system)


def own_gain(law: str, A0, B0, Q, R, period_s: float | None = None,
             options: dict | None = None) -> np.ndarray | None:
    """The fixed gain of a law with a design of its own (a registered kind's:
    :attr:`twrctl.models.kinds.Law.design`) for the linearised model, checked to be a
    finite (inputs x states) array; None for a law without one (LQR). ValueError names
    what is wrong."""
    design = kinds.design_of(law)
    if design is None:
        return None
    K = np.asarray(design(kinds.LinearDesign(np.asarray(A0), np.asarray(B0), np.asarray(Q),
                                             np.asarray(R), period_s, dict(options or {}))),
                   dtype=float)
    if K.shape != (B0.shape[1], A0.shape[0]) or not np.all(np.isfinite(K)):
        raise ValueError(f"the {law} design returned a gain of shape {K.shape} "
                         f"(expected {B0.shape[1]} x {A0.shape[0]}, finite)")
    return K


def linear_gain(problem: Design) -> np.ndarray:
    """K of the linearised design model (the fixed gain: the law's own design, else LQR;
    its K5 is the table's K5)."""
    A0, B0 = plant_of(problem).linearised(problem.design_const)
    discrete_T = problem.design_period_s if problem.design == "discrete" else None
    K = own_gain(problem.controller, A0, B0, problem.Q, problem.R, discrete_T,
                 getattr(problem, "controller_options", None))
    if K is not None:
        return K
    if problem.design == "discrete":  # dlqr on the zero-order hold at the period
        return discrete.same_rows(
            discrete.lqr_sampled(A0, B0, problem.Q, problem.R, problem.design_period_s)[0])
    return care_mod.lqr(A0, B0, problem.Q, problem.R)[0]


def gain_kind(problem: Design) -> str:
    """What a table of the design's control law holds: fixed | sdc-b | freezing."""
    k = problem.controller
    try:
        law = LAWS[k]
    except KeyError:
        law = None
    if law is None or law.table is None:
        raise LutError(f"controller kind {k!r} has no state-dependent gain to tabulate "
                       "(lqr, lqg and freezing kinds do)")
    return law.table


def check_one_row(problem: Design) -> None:
    K = linear_gain(problem)
    if K.shape[0] > 1 and not np.allclose(K, K[0], rtol=1e-9, atol=1e-12):
        raise LutError("the table stores one gain row (both motors get the same voltage), "
                       "but this R gives the two motors different gains; use R = r I")


def design_sha256(problem: Design, what: str = "gains") -> str:
    """sha256 of what determines the tabulated numbers: design constants, form, Q, R."""
    doc = {"system": problem.system, "what": what,
           "design_const": [float(f"{v:.12g}") for v in np.ravel(problem.design_const)],
           "form": problem.form, "controller": gain_kind(problem) if what == "gains" else "ekf",
           "switch_deg": problem.switch_deg if problem.form == "AB" else None}
    if what == "gains":
        doc["Q"] = np.asarray(problem.Q, float).round(12).tolist()
        doc["R"] = np.asarray(problem.R, float).round(12).tolist()
        if problem.design == "discrete":  # (continuous tables keep their old checksum)
            doc["design"] = {"discrete_period_s": float(f"{problem.design_period_s:.12g}")}
        if kinds.design_of(problem.controller) is not None:  # a registered kind's own gain
            doc["law"] = problem.controller
            doc["options"] = getattr(problem, "controller_options", None) or {}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()
