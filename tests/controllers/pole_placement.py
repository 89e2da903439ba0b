"""A controller kind defined in this one file: a fixed gain placing the closed-loop poles.

    controller: {kind: poles, Q: [...], R: [...], options: {poles: [-2, -3, [-1, 0.5]]}}

The gain is designed once on the linearised design model with ``scipy.signal.place_poles``
(``u = -K x``); every input gets the same command (the two-wheeled robot's motors), so
the poles are placed for the sum of B's columns and K repeats one row. A number is a real
pole, a pair ``[re, im]`` a complex pair re +- im j [1/s]; with ``implementation.design:
discrete`` the poles exp(p T) of the zero-order hold at the period are placed. Registered
with the controller registry on import:
``TWRCTL_CONTROLLERS=tests/controllers/pole_placement.py`` (docs/guide/extending.md,
"Adding a controller kind").
"""
from __future__ import annotations

import numpy as np
import scipy.linalg
from scipy.signal import place_poles

from twrctl.models.kinds import FIXED, Kind, Law, register


def poles_of(entries) -> np.ndarray:
    """The poles an options list names (a pair [re, im]: re + im j and its conjugate)."""
    out = []
    for p in entries:
        if isinstance(p, (list, tuple)):
            re, im = map(float, p)
            out += [complex(re, im), complex(re, -im)]
        else:
            out.append(complex(float(p), 0.0))
    return np.array(out)


def check(options: dict) -> dict:
    """controller.options: ``poles`` (required), in the open left half-plane."""
    unknown = sorted(set(options) - {"poles"})
    if unknown:
        raise ValueError(f"unknown option(s) {', '.join(unknown)} (known: poles)")
    if not isinstance(options.get("poles"), list) or not options["poles"]:
        raise ValueError("poles: expected a list of closed-loop poles [1/s] (a number, or "
                         "[re, im] for a complex pair)")
    try:
        p = poles_of(options["poles"])
    except (TypeError, ValueError):
        raise ValueError("poles: each pole is a number or a pair [re, im]") from None
    if not np.all(p.real < 0):
        raise ValueError("poles: every pole must have a negative real part")
    return {"poles": options["poles"]}


def design(d) -> np.ndarray:
    """K (inputs x states) placing the poles for the linearised model ``d``
    (twrctl.models.kinds.LinearDesign)."""
    n, m = d.A.shape[0], d.B.shape[1]
    poles = poles_of(d.options["poles"])
    if len(poles) != n:
        raise ValueError(f"poles: the model has {n} states, {len(poles)} poles given")
    A, b = d.A, d.B.sum(axis=1, keepdims=True)  # one command on every input
    if d.period_s:  # the zero-order hold at the period: place exp(p T)
        M = scipy.linalg.expm(np.block([[A, b], [np.zeros((1, n + 1))]]) * d.period_s)
        A, b, poles = M[:n, :n], M[:n, n:], np.exp(poles * d.period_s)
    k = place_poles(A, b, poles).gain_matrix
    return np.repeat(k, m, axis=0)


register(Kind("poles", "poles", options=check,
              description="fixed gain by pole placement (tests)"),
         Law("poles", FIXED, design=design,
             description="u = -K x, K placing the closed-loop poles (scipy place_poles)"))
