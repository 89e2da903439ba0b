"""When a CARE solution counts as the stabilising one: the acceptance rule and the
Lyapunov certificate, in double precision.

* :func:`accepts` -- THE ACCEPTANCE RULE of a step's solution from any solver (scipy,
  extended precision, a held gain's check): P finite and the closed loop ``A - G P``
  Hurwitz by :data:`HURWITZ_MARGIN` roundings of its eigenvalues.
* :func:`certify` -- the numpy path's proof (:func:`twrctl.control.care.care_certified`):
  Cholesky factors of P and of ``-(Acl'P + P Acl)`` prove Acl Hurwitz whatever the
  residual, with cond(P) below :data:`RESCUE_MAX_COND`. The compiled tracker proves the
  same in its own code (:mod:`twrctl.control.tracker`).
* :func:`cond` and the bars on cond(P) the callers decide by (:data:`RESCUE_MAX_COND`,
  :data:`COND_DOUBLE`).
"""
from __future__ import annotations

import numpy as np

#: The acceptance rule's margin (:func:`accepts`), in units of the rounding of the closed
#: loop's eigenvalues
HURWITZ_MARGIN = 10.0
#: a solution the tracker or the numpy path found itself must be well-conditioned,
#: otherwise the reference solver decides
RESCUE_MAX_COND = 1e10
#: a double-precision solution is trusted to be resolved only below this cond(P): beyond
#: it the smallest eigenvalues of P are within 1e3 roundings of the largest
COND_DOUBLE = 1e13


def hurwitz_margin(A, G, P) -> tuple[float, float]:
    """``(abscissa, rounding)`` of the closed loop ``Acl = A - G P`` (eq. 5.6): its largest
    eigenvalue real part, and the size of the rounding in its computed eigenvalues,
    ``u ||Acl||_1`` (u the unit roundoff: the backward error of a computed eigenvalue,
    before any conditioning; NaN/inf when P is not finite)."""
    with np.errstate(all="ignore"):
        Acl = np.asarray(A, float) - np.asarray(G, float) @ np.asarray(P, float)
        if not np.all(np.isfinite(Acl)):
            return np.inf, np.inf
        ev = np.linalg.eigvals(Acl)
    return float(ev.real.max()), float(np.finfo(float).eps * np.abs(Acl).sum(axis=0).max())


def accepts(A, G, P) -> bool:
    """THE ACCEPTANCE RULE of a step's CARE solution (docs/guide/thesis-numbers.md): P is
    the stabilising solution when it is finite and the closed loop ``A - G P`` is Hurwitz
    by a margin of :data:`HURWITZ_MARGIN` roundings of its eigenvalues
    (:func:`hurwitz_margin`). "max Re(eig) < 0" alone would let the sign of rounding
    decide: near the soft limit the slowest closed-loop mode sits at ``|Re| ~ 1e-7`` while
    ``u ||Acl||`` is ~ 1e-5."""
    if not np.all(np.isfinite(P)):
        return False
    abscissa, rounding = hurwitz_margin(A, G, P)
    return bool(abscissa < -HURWITZ_MARGIN * rounding)


def cond(P) -> float:
    """cond(P) = lambda_max / lambda_min of a symmetric P in double precision (inf unless
    P > 0 there)."""
    ev = np.linalg.eigvalsh(P)
    return float(ev[-1] / ev[0]) if ev[0] > 0 else np.inf


def certify(A, G, Q, P) -> float | None:
    """cond(P) if P is certified as the stabilising CARE solution, else None: P > 0 and
    ``-(Acl'P + P Acl) > 0`` (Cholesky factorisations) for ``Acl = A - G P``, which
    proves Acl Hurwitz (Lyapunov) whatever the residual; and cond(P) below
    :data:`RESCUE_MAX_COND`, the tracker's bar for a solution it found itself (beyond it
    the reference solver decides)."""
    Acl = A - G @ P
    S = Acl.T @ P
    S = -(S + S.T)
    try:
        np.linalg.cholesky(P)
        np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        return None
    c = cond(P)
    return c if c < RESCUE_MAX_COND else None
