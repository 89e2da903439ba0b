"""One LQR design as ``control.lqr`` reports it: the model (A, B) it is computed on,
Q, R, the gain K (u = -K x), the CARE solution P and the closed-loop poles.

The model is the scenario's *design* model (``design:`` parameters when given):

- LQR / LQG: the linearisation at the upright (eq. 4.66); ``at`` moves only the
  frozen model the fixed gain is checked against (its poles are those of
  A(x) - B(x) K at that state);
- freezing (SDRE): the state-dependent coefficients A(x), B(x) of the model form
  at the state ``at`` (pitch, pitch rate; x6 with the soft constraint, eq. 6.18),
  and K(x), P(x) from the CARE there (eq. 5.5), as the controller computes them at
  each step.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..control.care import CareError, lqr
from ..io.hdf5.trace import input_labels, input_units, state_table
from ..models.kinds import LAWS
from ..sim.problem import Problem


class DesignError(ValueError):
    """No stabilising design at this state (the message says why)."""


@dataclass(frozen=True)
class Design:
    """A controller's design at one state, as ``control.lqr`` would report it (the one
    result of ``twrctl design`` and :func:`twrctl.design`).

    Attributes
    ----------
    linearisation : str
        What the model is, in words (the command's first line).
    at : dict
        The state it is designed at (``pitch_deg``, ``pitch_rate_deg_s``, ``x6_V``).
    states, inputs : list of str
        Names of the columns of K (rows of A) and of its rows (columns of B).
    state_units : list of str
        Unit of each state.
    input_units : str
        Unit of the inputs.
    A, B : ndarray
        The model the design is made on: the linearisation at the upright (LQR,
        LQG) or the state-dependent coefficients A(x), B(x) at the state
        (freezing control, eq. 5.5; with the soft constraint augmented by x6).
    Q, R : ndarray
        The weights.
    K : ndarray
        Gain (inputs x states), ``u = -K x`` in SI units (rad, rad/s, V).
    P : ndarray
        The Riccati solution (states x states); ``S`` is the same array.
    poles : ndarray
        Closed-loop poles ``eig(A - B K)`` [1/s], sorted by real then imaginary
        part; ``E`` is the same array.
    estimator : dict or None
        The LQG's Kalman filter (``L_si``, ``Pk_si``, ``poles``), as
        ``control.lqe`` reports it; None without one.
    system : str
        The plant (a registered plant's name).
    controller, scenario : str or None
        The scenario's controller kind and name (None for a design of a Problem).
    """

    linearisation: str
    at: dict
    states: list[str]
    state_units: list[str]
    inputs: list[str]
    input_units: str
    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    K: np.ndarray
    P: np.ndarray
    poles: np.ndarray
    estimator: dict | None = None  # LQG: the Kalman filter, as control.lqe reports it
    system: str = ""
    controller: str | None = None
    scenario: str | None = None

    #: the command whose ``--json`` is :meth:`document`
    command = "design"
    S = property(lambda self: self.P, doc="The Riccati solution (control.lqr's name).")
    E = property(lambda self: self.poles, doc="The closed-loop poles (control.lqr's name).")

    def __iter__(self):
        """``K, S, E = twrctl.design(...)``, as ``control.lqr``."""
        return iter((self.K, self.P, self.poles))

    def as_dict(self) -> dict:
        """The design as ``twrctl design --json`` reports it: every matrix as nested
        lists in SI units (``A_si`` ... ``P_si``), the poles as ``real_per_s`` /
        ``imag_rad_s``, the names, units and the state."""
        return {"linearisation": self.linearisation, "at": self.at, "states": self.states,
                "state_units": self.state_units, "inputs": self.inputs,
                "input_units": self.input_units,
                **{f"{k}_si": np.asarray(getattr(self, k), float).tolist()
                   for k in ("A", "B", "Q", "R", "K", "P")},
                "closed_loop_poles": _poles(self.poles), "estimator": self.estimator}

    def document(self, output=None) -> dict:
        """``twrctl design --json`` (schema ``design``): the scenario, the plant, the
        controller kind, :meth:`as_dict`, and the file written with ``-o``."""
        out = {"scenario": self.scenario, "system": self.system,
               "controller": self.controller, **self.as_dict()}
        if output is not None:
            out["output"] = str(output)
        return out

    def to_statespace(self, closed_loop: bool = False):
        """The model as a ``control.StateSpace`` with C = I, D = 0.

        Parameters
        ----------
        closed_loop : bool, default False
            False: ``(A, B)``, the plant the design is made on (``control.lqr(sys,
            Q, R)`` of it gives this design). True: ``(A - B K, B)``.

        Returns
        -------
        control.StateSpace
            With the states and inputs named as twrctl names them.

        Raises
        ------
        ImportError
            If python-control is not installed (``pip install "twrctl[control]"``).
        """
        try:
            import control as ct
        except ImportError as exc:
            raise ImportError("Design.to_statespace() needs the 'control' package, which "
                              "is not installed (pip install control, or pip install "
                              "\"twrctl[control]\")") from exc
        A = self.A - self.B @ self.K if closed_loop else self.A
        n, m = self.B.shape
        names = [s.replace(" ", "_") for s in self.states]
        return ct.ss(A, self.B, np.eye(n), np.zeros((n, m)), states=names,
                     inputs=[s.replace(" ", "_") for s in self.inputs], outputs=names)


def _poles(p: np.ndarray) -> list[dict]:
    p = p[np.lexsort((p.imag, p.real))]
    return [{"real_per_s": float(z.real), "imag_rad_s": float(z.imag)} for z in p]


def kalman(problem: Problem) -> dict | None:
    """The LQG's fixed Kalman filter on x1..x4 (C = I, eq. 5.11-5.16): the gain L, the
    Riccati solution Pk and the filter's poles eig(A4 - L C); None without one."""
    from ..sim.setup import kalman_gain

    est = problem.estimator
    if est.kind != "kalman":
        return None
    nv = problem.plant.measured
    A4 = linearised(problem)[0][:nv, :nv]
    L, Pk = kalman_gain(A4, est.Qk, est.Rk, est.riccati)
    conv = ("thesis: Pk from lqr(A4, C', Qk, Rk), the control-form CARE"
            if est.riccati == "thesis" else "dual: the filter CARE A P + P A' - ...")
    return {"kind": "kalman", "riccati": conv, "Qk_si": np.asarray(est.Qk).tolist(),
            "Rk_si": np.asarray(est.Rk).tolist(), "L_si": np.asarray(L).tolist(),
            "Pk_si": np.asarray(Pk).tolist(),
            "poles": _poles(np.linalg.eigvals(A4 - L))}


def _state(problem: Problem, pitch_deg: float, rate_deg_s: float) -> np.ndarray:
    pl = problem.plant
    x = np.zeros(pl.n_states)
    x[pl.pitch], x[pl.rate] = math.radians(pitch_deg), math.radians(rate_deg_s)
    return x


def design(problem: Problem, pitch_deg: float = 0.0, rate_deg_s: float = 0.0,
           x6_V: float | None = None) -> Design:
    """The design of a problem's controller at a state, as ``control.lqr`` reports it.

    Parameters
    ----------
    problem : Problem
        The numeric problem (:func:`twrctl.sim.setup.problem_from_scenario`).
    pitch_deg : float, default 0
        Pitch of the state [deg].
    rate_deg_s : float, default 0
        Pitch rate of the state [deg/s].
    x6_V : float, optional
        The soft constraint's x6 [V] (freezing control with ``saturation.kind: soft``).

    Returns
    -------
    Design
        The model (A, B), Q, R, the gain K, the CARE solution P and the closed-loop
        poles eig(A - B K), with the state and input names and units.

    Raises
    ------
    DesignError
        If the CARE has no stabilising solution there, the model is not defined there,
        or the controller kind has no single design.
    """
    from ..models import soft

    at = {"pitch_deg": float(pitch_deg), "pitch_rate_deg_s": float(rate_deg_s)}
    freezing = LAWS[problem.controller].sdre  # the CARE of A(x), B(x)
    soft_on = problem.is_soft and freezing
    if x6_V is not None and not soft_on:
        raise DesignError("x6 applies to a freezing controller with the soft constraint "
                          "(saturation.kind: soft)")
    upright = (pitch_deg, rate_deg_s) == (0, 0)
    linear = LAWS[problem.controller].linear_K
    A, B = (linearised(problem) if linear and upright else
            problem.sdc(_state(problem, pitch_deg, rate_deg_s)))
    Q, R = np.asarray(problem.Q, float), np.asarray(problem.R, float)
    where = f"pitch {pitch_deg:g} deg, pitch rate {rate_deg_s:g} deg/s"
    if freezing:
        what = f"SDC model {problem.form} at {where} (freezing control, eq. 5.5)"
        if soft_on:
            x6 = 0.0 if x6_V is None else float(x6_V)
            at["x6_V"] = x6
            variant = problem.soft.phi
            A, B = soft.augmented(A, B, x6, problem.vmax, variant)
            Q, R = soft.augmented_weights(Q, R[0, 0], x6, problem.vmax, variant,
                                          problem.soft.Ra)
            what += f", soft constraint at x6 = {x6:g} V (eq. 6.18)"
        try:
            K, P = lqr(A, B, Q, R)
        except CareError as exc:
            raise DesignError(f"no stabilising CARE solution at {where}: {exc}") from None
    elif linear:
        K, P = np.asarray(problem.K, float), np.asarray(problem.P_lin, float)
        own = LAWS[problem.controller].design is not None  # a registered kind's own gain
        what = ("linearised model at the upright (eq. 4.66), the fixed "
                + (f"{problem.controller} gain (P: the LQR's)" if own else "LQR gain")
                + ("" if upright else f"; A, B and the poles: SDC model {problem.form} at "
                                      f"{where}"))
        if LAWS[problem.controller].sdc_b:  # u = -R^-1 B(x)' P x (the thesis script)
            K = np.linalg.solve(R, B.T @ P)
            what += "; K = R^-1 B(x)' P with B of the SDC model"
    else:
        raise DesignError(f"controller kind {problem.controller!r} has no single LQR "
                          "design to print (lqr, lqg and freezing kinds do)")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise DesignError(f"the model is not defined at {where} (a division by zero of "
                          f"model form {problem.form}); choose another state")
    if not np.array_equal(np.asarray(problem.plant_const), np.asarray(problem.design_const)):
        what += "; on the design parameters (design:), not the simulated plant's"
    poles = np.linalg.eigvals(A - B @ K)
    poles = poles[np.lexsort((poles.imag, poles.real))]
    est = kalman(problem)
    table = state_table(problem.system, A.shape[0])
    inputs = ["w (x6 rate)"] if soft_on else input_labels(problem.system, B.shape[1])
    return Design(what, at, [n for n, _, _ in table], [u for _, u, _ in table], inputs,
                  "V/s" if soft_on else input_units(problem.system), A, B, Q, R, K, P, poles,
                  est, problem.system, problem.controller)


def linearised(problem: Problem):
    """(A, B) of the design model linearised at the upright (eq. 4.66)."""
    return problem.plant.linearised(problem.design_const)
