"""The compiled CARE tracker: Newton-Kleinman continuation for a *sequence* of slowly
varying CAREs ``A'P + PA - P G P + Q = 0`` (eq. 5.5), one per step of a freezing (SDRE)
simulation.

:func:`track` starts from the previous steps' solutions (quadratic extrapolation),
applies chord/Newton corrections ``P <- P + L^-1(-Res(P))`` where ``L(X) = Acl'X + X Acl``
is the Lyapunov operator of the closed loop ``Acl = A - G P`` (factorised once and
reused while it still contracts, :mod:`.newton`), and stops when the correction is below
``tol`` relative to P. Acceptance requires proofs that P > 0 and ``Q + P G P > 0``
(:mod:`.certificate`): then ``Acl'P + P Acl = -(Q + PGP) < 0`` with ``P > 0`` proves the
closed loop Hurwitz, so the answer is the stabilising solution. When the continuation
stalls, a *rescue* runs exact Newton-Kleinman from the last accepted P (accepted only if
certified and cond(P) < :data:`~twrctl.control.acceptance.RESCUE_MAX_COND`). Anything
else returns a status asking the caller for a solution: the caller first offers
(:func:`offer`) a :func:`~twrctl.control.care.care_eig` candidate, which the tracker
refines and certifies the same way, then scipy's (:func:`place`). It never returns an
unverified gain.

The rooms: :mod:`.workspace` (the arrays a tracked CARE lives in, and what the host does
with them), :mod:`.kernels` (the compiled call, one per size), :mod:`.certificate` and
:mod:`.newton` (its parts); the dense linear algebra is :mod:`twrctl.control.dense`.
"""
from __future__ import annotations

from .kernels import SIZES, track, tracker
from .workspace import (M_HEAD, M_NO_RESCUE, M_READY, NEED_ROBUST, OK, S_COND, S_COND_MAX,
                        S_LB_MAX, S_MU, Tracker, cond_now, forget, last_cond, max_cond,
                        new_tracker, offer, place, stats)

__all__ = ["SIZES", "track", "tracker", "M_HEAD", "M_NO_RESCUE", "M_READY", "NEED_ROBUST",
           "OK", "S_COND", "S_COND_MAX", "S_LB_MAX", "S_MU", "Tracker", "cond_now",
           "forget", "last_cond", "max_cond", "new_tracker", "offer", "place", "stats"]
