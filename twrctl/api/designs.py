"""Designs as python-control reports them: :func:`lqr` (``K, S, E`` as
``control.lqr`` returns them) and :func:`design` (a scenario's controller at a state:
the model, the gain, the Riccati solution, the closed-loop poles), with conversions to
and from ``control.StateSpace`` when python-control is installed."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from ..analysis.design import Design
from .inputs import Overrides, resolve_problem

__all__ = ["Design", "design", "lqr", "gain_matrix"]


def _system_matrices(args: tuple) -> tuple[np.ndarray, ...]:
    """(A, B, Q, R, N) from ``(A, B, Q, R[, N])`` or ``(sys, Q, R[, N])``."""
    if args and hasattr(args[0], "A") and hasattr(args[0], "B"):  # a StateSpace
        sys_, *rest = args
        args = (sys_.A, sys_.B, *rest)
    if len(args) not in (4, 5):
        raise TypeError("lqr takes (A, B, Q, R[, N]) or (sys, Q, R[, N]), "
                        f"got {len(args)} arguments")
    A, B, Q, R = (np.atleast_2d(np.asarray(a, float)) for a in args[:4])
    n, m = B.shape
    N = (np.zeros((n, m)) if len(args) == 4 or args[4] is None
         else np.atleast_2d(np.asarray(args[4], float)))
    if A.shape != (n, n) or Q.shape != (n, n) or R.shape != (m, m) or N.shape != (n, m):
        raise ValueError(f"lqr: shapes A {A.shape}, B {B.shape}, Q {Q.shape}, R {R.shape}, "
                         f"N {N.shape} do not fit (A n x n, B n x m, Q n x n, R m x m, "
                         "N n x m)")
    return A, B, Q, R, N


def lqr(*args) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear quadratic regulator, as ``control.lqr`` computes it.

    Minimises the integral of ``x'Qx + u'Ru + 2x'Nu`` for ``dx/dt = Ax + Bu``
    with the law ``u = -K x``.

    Parameters
    ----------
    A, B : array_like
        The model: A is n x n, B n x m. Or, in their place, one
        ``control.StateSpace`` (its ``A`` and ``B``), as ``control.lqr(sys, Q, R)``.
    Q, R : array_like
        State (n x n, positive semi-definite) and input (m x m, positive
        definite) weights.
    N : array_like, optional
        Cross weight (n x m); zero when omitted.

    Returns
    -------
    K : ndarray
        The gain (m x n), ``K = R^-1 (B' S + N')``.
    S : ndarray
        The stabilising solution of the continuous algebraic Riccati equation
        ``A'S + SA - (SB + N) R^-1 (B'S + N') + Q = 0`` (n x n).
    E : ndarray
        The closed-loop eigenvalues, ``eig(A - B K)`` (n).

    Raises
    ------
    ValueError
        If the shapes do not fit, or the Riccati equation has no stabilising
        solution (the message says why).

    See Also
    --------
    design : a scenario's controller at a state, with its model.

    Notes
    -----
    The Riccati equation is solved by twrctl's certified solver (Newton
    corrections on a Hamiltonian Schur start, accepted only with a residual and a
    Hurwitz closed loop it checks: ``twrctl.control.care``), the one the freezing
    controller uses; the cross term is removed first (``A - B R^-1 N'``,
    ``Q - N R^-1 N'``). ``tests/test_design_api.py`` checks K, S and E against
    ``control.lqr`` to 1e-10 on the thesis's LQR case.

    Examples
    --------
    >>> import numpy as np
    >>> K, S, E = twrctl.lqr([[0, 1], [0, 0]], [[0], [1]], [[1, 0], [0, 1]], [[1]])
    >>> K.round(4)
    array([[1.    , 1.7321]])
    >>> np.sort_complex(E).round(4)
    array([-0.866-0.5j, -0.866+0.5j])
    """
    from ..control.care import CareError, lqr as care_lqr

    A, B, Q, R, N = _system_matrices(args)
    Rinv_Nt = np.linalg.solve(R, N.T)
    try:  # eq. 4.69 with the cross term folded into A and Q
        _, S = care_lqr(A - B @ Rinv_Nt, B, Q - N @ Rinv_Nt, R)
    except CareError as exc:
        raise ValueError(f"lqr: no stabilising Riccati solution ({exc})") from None
    S = (S + S.T) / 2
    K = np.linalg.solve(R, B.T @ S + N.T)
    E = np.linalg.eigvals(A - B @ K)
    return K, S, E


def _at(state: Mapping[str, float] | None) -> dict[str, float]:
    """``state=`` as the CLI's ``--at`` keys: pitch [deg], rate [deg/s], x6 [V]."""
    from ..io.guard.messages import InputError

    if state is None:
        return {}
    if not isinstance(state, Mapping):
        raise TypeError("state= is a mapping: {'pitch': deg, 'pitch_rate': deg/s, 'x6': V}")
    aliases = {"pitch": "pitch", "pitch_deg": "pitch", "rate": "rate", "pitch_rate": "rate",
               "pitch_rate_deg_s": "rate", "x6": "x6", "x6_V": "x6"}
    out = {}
    for key, value in state.items():
        if key not in aliases:
            raise InputError(f"state: {key!r}: expected pitch [deg], pitch_rate [deg/s] or "
                             "x6 [V]")
        out[aliases[key]] = float(value)
    return out


def design(scenario, *, state: Mapping[str, float] | None = None,
           set: Overrides = None) -> Design:
    """The design of a scenario's controller at a state (``twrctl design --at``).

    Parameters
    ----------
    scenario : str, Path, Scenario or Problem
        The scenario (``"example:thesis/twr-ev3-lqr"`` for a packaged one).
    state : dict, optional
        Where to design: ``{"pitch": deg, "pitch_rate": deg/s}`` (and ``"x6": V``
        with the soft constraint); the upright when omitted.
    set : list of str or dict, optional
        Scenario field overrides, as ``--set``.

    Returns
    -------
    Design
        ``K``, ``S`` (= ``P``), ``E`` as ``control.lqr`` returns them, and the
        model (``A``, ``B``: the SDC matrices at the state for freezing control),
        ``Q``, ``R``, the state and input names. It unpacks as ``K, S, E``.

    Raises
    ------
    InputError
        If the scenario is invalid, a key of ``state`` is unknown, or there is
        no stabilising design at the state (the message says why).

    See Also
    --------
    lqr : the same triple from matrices.

    Examples
    --------
    >>> import numpy as np
    >>> d = twrctl.design("scenarios/thesis/twr-ev3-lqr.yaml")
    >>> d.K[0].round(4)
    array([ -1.3908,  -1.4487, -59.8476,  -7.1681,  -0.5   ])
    >>> K, S, E = twrctl.design("scenarios/thesis/twr-ev3-freezing-A.yaml",
    ...                         state={"pitch": 30, "pitch_rate": 100})
    >>> bool(np.all(E.real < 0))
    True
    """
    from ..analysis.design import DesignError, design as run
    from ..io.guard.messages import InputError

    problem, sc, source = resolve_problem(scenario, set)
    at = _at(state)
    try:
        d = run(problem, at.get("pitch", 0.0), at.get("rate", 0.0), at.get("x6"))
    except DesignError as exc:
        raise InputError(f"{source or 'design'}: {exc}") from None
    if sc is None:
        return d
    return replace(d, scenario=sc.name, controller=sc.controller.kind)


def gain_matrix(gain: Any, problem) -> np.ndarray:
    """A user's gain for ``simulate(gain=...)``: an array (inputs x states, or one
    row for every input), a :class:`Design`, or a ``(K, S, E)`` triple."""
    from ..io.guard.messages import InputError
    from ..models.kinds import LAWS

    if not LAWS[problem.controller].fixed_gain:
        raise InputError(f"gain: the controller kind {problem.controller!r} computes its "
                         "own gain at every step; a fixed gain applies to lqr and lqg "
                         "scenarios")
    if isinstance(gain, Design):
        gain = gain.K
    elif isinstance(gain, tuple) and len(gain) == 3:
        gain = gain[0]
    K = np.atleast_2d(np.asarray(gain, float))
    want = np.shape(problem.K)
    if K.shape[0] == 1 and want[0] > 1 and K.shape[1] == want[1]:
        K = np.repeat(K, want[0], axis=0)  # one row for both motors
    if K.shape != want or not np.all(np.isfinite(K)):
        raise InputError(f"gain: expected a finite {want[0]} x {want[1]} matrix "
                         f"(inputs x states), got shape {K.shape}")
    return K
