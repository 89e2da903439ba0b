"""Two-wheeled robot (EV3 Gyroboy): nonlinear dynamics and SDC factorisations.

State ``x = [theta, theta_dot, psi, psi_dot, x5]``: mean wheel angle, its
rate, body pitch, pitch rate and ``x5 = integral of theta``; inputs
``u = [v_left, v_right]`` in volts (thesis chapter 4, appendix A.5.4/A.6.9).

The plant is described by a flat float array of model constants (see
:func:`constants`), so that the same functions run compiled inside the
simulation kernel and on NumPy arrays over a grid (``coefficients`` is
written with elementwise operations only). Nothing here knows about
controllers or files.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from ..jit import njit

from .grid import evaluate_grid
from .params import TWR_PRESETS, Motor, TWRParams
from .registry import EV3, ESTIMATOR, SOFT, Input, Plant, PlantError, State, register

N_STATES = 5
N_INPUTS = 2
#: model forms and their integer codes inside compiled code
FORMS = {"A": 0, "B": 1, "C": 2, "AB": 3}
#: the thesis's replacement for an exact zero in a divisor (Gyroboy_Nonlinear_Model_5s.m)
TINY = 1.0e-20

# indices into the constants array
(_A, _CB1, _CB2, _CE23A, _CE23B, _CE24, _F21, _CF22A, _CF22B, _CE43, _CE44A, _CE44B,
 _F42, _ALPHA, _BETA, _FW) = range(16)
N_CONST = 16


def constants(body: TWRParams, motor: Motor) -> np.ndarray:
    """Model constants of eq. 4.30-4.55 for a body and the motor on both wheels."""
    p = replace(body, M=body.M + motor.body_mass_delta).resolved()
    g, m, R, M, L, Jw, Jpsi, fw = p.g, p.m, p.R, p.M, p.L, p.Jw, p.Jpsi, p.fw
    Jm, n = motor.Jm, motor.n
    nJ = n * n * Jm
    c = np.empty(N_CONST)
    # mass-matrix determinant a + b (thesis "a", "b")
    c[_A] = (2 * Jw * Jpsi + 2 * m * R**2 * M * L**2 + 4 * m * R**2 * nJ + 2 * M * R**2 * nJ
             + 2 * nJ * M * L**2 + 2 * m * R**2 * Jpsi + M * R**2 * Jpsi + 2 * Jw * M * L**2
             + 4 * Jw * nJ + 2 * nJ * Jpsi)
    c[_CB1] = M**2 * R**2 * L**2
    c[_CB2] = 4 * M * R * L * nJ
    c[_CE23A] = 2 * nJ * M * g * L
    c[_CE23B] = M**2 * R * L**2 * g
    c[_CE24] = M**2 * R * L**3 + 2 * M * R * L * nJ + M * R * L * Jpsi
    c[_F21] = M * L**2 + 2 * nJ + Jpsi
    c[_CF22A] = 2 * nJ
    c[_CF22B] = M * R * L
    c[_CE43] = M * g * L * (2 * Jw + 2 * m * R**2 + M * R**2 + 2 * nJ)
    c[_CE44A] = M**2 * R**2 * L**2
    c[_CE44B] = 2 * M * R * L * nJ
    c[_F42] = 2 * nJ + 2 * Jw + 2 * m * R**2 + M * R**2
    c[_ALPHA] = n * motor.Kt / motor.Rm
    c[_BETA] = n * motor.Kt * motor.Kb / motor.Rm + motor.fm
    c[_FW] = fw
    return c


@njit(cache=True, error_model="numpy")
def _sinc(x):
    return math.sin(x) / x if x != 0.0 else 1.0


@njit(cache=True, error_model="numpy")
def _nz(v):
    return v if v != 0.0 else TINY


@njit(cache=True, error_model="numpy")
def _coeffs(x3, x4, c):
    """Rows 2 and 4 of the dynamics at pitch x3, rate x4 (eq. 4.30-4.55).

    Returns ``d, em22, e23/x3, em24, em42, e43/x3, em44, fm2, fm4`` with
    d = a + b the mass-matrix determinant; e23/x3, e43/x3 are smooth
    (sin(x3)/x3 -> 1) and f41 = f22.
    """
    s = math.sin(x3)
    co = math.cos(x3)
    sinc = _sinc(x3)
    d = c[_A] + c[_CB1] * s * s + c[_CB2] * co
    e23_x3 = (c[_CE23A] - c[_CE23B] * co) * sinc
    e24 = x4 * s * c[_CE24]
    f22 = c[_CF22A] - c[_CF22B] * co
    e43_x3 = c[_CE43] * sinc
    e44 = x4 * s * (c[_CE44B] - c[_CE44A] * co)
    f21 = c[_F21]
    f42 = c[_F42]
    beta = c[_BETA]
    em22 = 2 * beta * (f22 - f21) - 2 * c[_FW] * f21
    em24 = e24 + 2 * beta * (f21 - f22)
    em42 = 2 * beta * (f42 - f22) - 2 * c[_FW] * f22
    em44 = e44 + 2 * beta * (f22 - f42)
    fm2 = c[_ALPHA] * (f21 - f22)
    fm4 = c[_ALPHA] * (f22 - f42)
    return d, em22, e23_x3, em24, em42, e43_x3, em44, fm2, fm4


@njit(cache=True, error_model="numpy")
def accel(x2, x3, x4, vsum, c):
    """(theta_ddot, psi_ddot) of the nonlinear model; vsum = v_left + v_right."""
    d, em22, e23_x3, em24, em42, e43_x3, em44, fm2, fm4 = _coeffs(x3, x4, c)
    td = (em22 * x2 + e23_x3 * x3 + em24 * x4 + fm2 * vsum) / d
    pd = (em42 * x2 + e43_x3 * x3 + em44 * x4 + fm4 * vsum) / d
    return td, pd


@njit(cache=True, error_model="numpy")
def f(x, u, c, out):
    """xdot = f(x, u) for the 5-state robot (x5dot = theta)."""
    td, pd = accel(x[1], x[2], x[3], u[0] + u[1], c)
    out[0] = x[1]
    out[1] = td
    out[2] = x[3]
    out[3] = pd
    out[4] = x[0]


@njit(cache=True, error_model="numpy")
def resolve_form(form, x3, switch):
    """Model AB is Model A inside |x3| <= switch [rad], Model B outside."""
    if form == 3:
        return 0 if (x3 <= switch and x3 >= -switch) else 1
    return form


@njit(cache=True, error_model="numpy", _nrt=False)  # (fills arrays: no runtime)
def sdc(x3, x4, c, form, switch, A, B):
    """Fill the 5x5 A(x) and 5x2 B(x) of a model form (eq. 4.61, 6.34, 6.35).

    Rows 1, 3, 5 are the kinematic rows; zero divisors are replaced by 1e-20 as
    the thesis code does.
    """
    d, em22, e23_x3, em24, em42, e43_x3, em44, fm2, fm4 = _coeffs(x3, x4, c)
    A[:, :] = 0.0
    B[:, :] = 0.0
    A[0, 1] = 1.0
    A[2, 3] = 1.0
    A[4, 0] = 1.0
    A[1, 1] = em22 / d
    A[3, 1] = em42 / d
    fm = resolve_form(form, x3, switch)
    if fm == 0:  # Model A (primary, eq. 4.61)
        A[1, 2] = e23_x3 / d
        A[1, 3] = em24 / d
        A[3, 2] = e43_x3 / d
        A[3, 3] = em44 / d
    elif fm == 1:  # Model B (eq. 6.34)
        A[1, 2] = e23_x3 / d + em24 * x4 / (d * _nz(x3))
        A[3, 2] = e43_x3 / d + em44 * x4 / (d * _nz(x3))
    else:  # Model C (eq. 6.35)
        A[1, 3] = (e23_x3 * x3 + em24 * x4) / (d * _nz(x4))
        A[3, 3] = (e43_x3 * x3 + em44 * x4) / (d * _nz(x4))
    B[1, 0] = fm2 / d
    B[1, 1] = fm2 / d
    B[3, 0] = fm4 / d
    B[3, 1] = fm4 / d


def sdc_matrices(x, c, form: str = "A", switch_deg: float = 10.0):
    """A(x), B(x) for one state (NumPy arrays, for notebooks and tests)."""
    A = np.zeros((N_STATES, N_STATES))
    B = np.zeros((N_STATES, N_INPUTS))
    sdc(float(x[2]), float(x[3]), c, FORMS[form], math.radians(switch_deg), A, B)
    return A, B


@njit(cache=True, error_model="numpy")
def _sdc_grid(x3, x4, c, form, switch, A, B):
    for i in range(x3.shape[0]):
        sdc(x3[i], x4[i], c, form, switch, A[i], B[i])


def sdc_grid(x3, x4, c, form: str = "A", switch_deg: float = 10.0):
    """A(x), B(x) over arrays of pitch x3 and rate x4 [rad, rad/s] (compiled loop)."""
    return evaluate_grid(_sdc_grid, N_STATES, N_INPUTS, x3, x4, c, FORMS[form],
                         math.radians(switch_deg))


def linearised(c):
    """The linear model at the upright, eq. 4.66 (Model A at x3, x4 -> 0)."""
    return sdc_matrices(np.zeros(N_STATES), c, "A")


def dynamics(x, u, c) -> np.ndarray:
    """f(x, u) for one state (NumPy convenience wrapper)."""
    out = np.empty(N_STATES)
    f(np.asarray(x, dtype=float), np.asarray(u, dtype=float), c, out)
    return out


def _constants(body: TWRParams, motor: Motor) -> np.ndarray:
    if body.M + motor.body_mass_delta <= 0:
        raise PlantError(f"the body mass with this motor is {body.M:g} + "
                         f"{motor.body_mass_delta:g} kg, not positive",
                         field="plant.motor.body_mass_delta")
    return constants(body, motor)


PLANT = register(Plant(
    name="twr", title="two-wheeled robot", short="TWR",
    states=(State("wheel_angle", "rad", "x1: mean wheel angle theta", angle=True),
            State("wheel_rate", "rad/s", "x2: mean wheel angular rate theta_dot", angle=True),
            State("pitch", "rad", "x3: body pitch psi (0 = upright)", angle=True),
            State("pitch_rate", "rad/s", "x4: body pitch rate psi_dot", angle=True),
            State("wheel_integral", "rad s", "x5: integral of the wheel angle")),
    inputs=(Input("left_motor", "V", "left motor voltage"),
            Input("right_motor", "V", "right motor voltage")),
    f=f, sdc=sdc, sdc_grid=sdc_grid, linearised=linearised,
    params=TWRParams, presets=TWR_PRESETS, default_preset="ev3",
    constants=_constants, forms=FORMS, default_form="A",
    form_help="the two-wheeled robot has forms A, B, C, AB",
    pitch=2, rate=3, position=0, position_follows_pitch=True, measured=4, integral=4,
    integrand=0, motor=True, may_be_zero=frozenset({"fw"}),
    capabilities=frozenset({SOFT, ESTIMATOR, EV3}),
    soft_state=State("soft_input_state", "V",
                     "x6: the soft constraint's input state; the applied voltage is phi(x6)"),
    # the thesis's ranges (appendix A.6.2, A.6.3, A.6.5, A.6.6)
    map_defaults={(4, "ctrb"): ((-90, 90), (-1e5, 1e5), None),
                  (4, "obsv"): ((-90, 90), (-1e6, 1e6), None),
                  (5, "ctrb"): ((-90, 90), (-1e5, 1e5), None),
                  (5, "obsv"): ((-90, 90), (-1e6, 1e6), None),
                  (6, "ctrb"): ((-90, 90), (-200, 200), (-1e16, 1e16)),
                  (6, "obsv"): ((-90, 90), (-1e5, 1e5), (-1e20, 1e20))},
    map_help={4: "without the wheel integral x5", 5: "the thesis's system",
              6: "the soft constraint's augmented system"},
    table_grid=((-20.0, 20.0, 1.0), (-130.0, 130.0, 5.0)),  # appendix A.6.14
    panels=(("x1 wheel angle", "deg", 0), ("x3 pitch", "deg", 2),
            ("x5 wheel integral", "deg s", 4), ("x2 wheel rate", "deg/s", 1),
            ("x4 pitch rate", "deg/s", 3), ("u applied voltage", "V", "u")),
    input_noun="voltage", tag="0"))
