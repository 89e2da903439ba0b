"""The compiled fixed-step simulation loop.

One function, :func:`run`, advances plant + controller from step ``i0`` until
the end, a divergence, or a point where it needs the robust Riccati solver
(then it returns, the driver in :mod:`twrctl.sim.engine` solves with scipy,
places the solution in the tracker and calls again: the loop resumes exactly
where it stopped). Its arguments are named tuples of plain arrays and scalars (:class:`Config`,
:class:`Model`, :class:`State`, :class:`Trackers`, :class:`Requests`, :class:`Record`,
:class:`Workspace`), which numba compiles with attribute access by name; the integer
codes (plant, controller, status ...) live in :mod:`.codes`.
"""
from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
from ..jit import njit, stable_name, stable_names

from ..control import tracker as _tracking
from ..control.gain import gram_gain
from ..models import kinds as _kinds
from ..models import registry as _registry
from ..models import soft as _soft
from . import codes as K_


def _plant_functions(plant):
    """``plant_f``, ``plant_sdc`` and ``step_plant`` of one registered plant
    (:class:`twrctl.models.registry.Plant`): its compiled ``f`` and ``sdc`` and its
    facts (integral state, pitch index) are constants of the closures, so that numba
    compiles only this plant's code. The ``plant`` argument of the three is unused
    (kept for the callers' signatures)."""
    F = plant.f
    SDC = plant.sdc
    _stable_tree(F)
    _stable_tree(SDC)
    INTEG = -1 if plant.integral is None else plant.integral  # x5 = integral of x1 (TWR)
    INTEGRAND = plant.integrand
    PITCH = plant.pitch
    tag = plant.kernel_tag

    @njit(cache=True, error_model="numpy", inline="always")
    def plant_f(plant, x, u, c, out):
        F(x, u, c, out)

    @njit(cache=True, error_model="numpy", inline="always")
    def plant_sdc(plant, x3, x4, c, form, switch, A, B):
        SDC(x3, x4, c, form, switch, A, B)

    @njit(cache=True, error_model="numpy", inline="always")
    def step_plant(plant, x, u, c, dt, integ, trap_x5, clamp, work, xn):
        """One fixed step of the plant with the input held (ZOH); result in xn.

        ``trap_x5``: the integral state (TWR x5) is the trapezoid integral of its
        integrand as in the thesis code; ``clamp``: pitch limited to +-90 deg after the
        step (thesis code).
        """
        n = x.shape[0]
        k1 = work[0]
        plant_f(plant, x, u, c, k1)
        if integ == K_.INTEG_EULER:
            for j in range(n):
                xn[j] = x[j] + dt * k1[j]
        else:  # classical RK4
            k2 = work[1]
            k3 = work[2]
            k4 = work[3]
            xt = work[4]
            for j in range(n):
                xt[j] = x[j] + 0.5 * dt * k1[j]
            plant_f(plant, xt, u, c, k2)
            for j in range(n):
                xt[j] = x[j] + 0.5 * dt * k2[j]
            plant_f(plant, xt, u, c, k3)
            for j in range(n):
                xt[j] = x[j] + dt * k3[j]
            plant_f(plant, xt, u, c, k4)
            for j in range(n):
                xn[j] = x[j] + dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        if trap_x5 and INTEG >= 0:  # the integral state by the trapezoid rule
            xn[INTEG] = x[INTEG] + 0.5 * dt * (x[INTEGRAND] + xn[INTEGRAND])
        if clamp:
            xn[PITCH] = clamp_pitch(xn[PITCH])

    for fn in (plant_f, plant_sdc, step_plant):
        stable_name(fn, f"kernel.{fn.py_func.__name__}.{tag}")
    return plant_f, plant_sdc, step_plant


def _stable_tree(disp) -> None:
    """A fixed identity (its module and name) for a plant's compiled function and every
    compiled function it calls: the closures below hold it as a constant, and numba's
    cache key pickles a constant dispatcher with its globals (see care.stable_name)."""
    from numba.core.dispatcher import Dispatcher
    if not isinstance(disp, Dispatcher) or getattr(disp, "_MemoMixin__uuid", None) is not None:
        return
    fn = disp.py_func
    stable_name(disp, f"{fn.__module__}.{fn.__qualname__}")
    for name in fn.__code__.co_names:
        _stable_tree(fn.__globals__.get(name))


@functools.lru_cache(maxsize=None)
def plant_functions(code: int):
    """:func:`_plant_functions` of the plant with this registry code, made once."""
    return _plant_functions(_registry.by_code(code))


@njit(cache=True, error_model="numpy", inline="always")
def clamp_pitch(v):
    """The thesis code limits the pitch to +-90 deg after every step."""
    lim = 0.5 * math.pi
    return lim if v > lim else (-lim if v < -lim else v)


@njit(cache=True, error_model="numpy", inline="always")
def accept_step(xn, x, n, bound):
    """x[:n] = xn[:n]; False if one of them is beyond ``bound`` or NaN (diverged)."""
    ok = True
    for j in range(n):
        val = xn[j]
        if not (abs(val) <= bound):  # also catches NaN
            ok = False
        x[j] = val
    return ok


# the two-wheeled robot's (the sampled EV3 loop in sampled.py, the fake brick of the tests)
plant_f, plant_sdc, step_plant = plant_functions(_registry.code("twr"))


@njit(cache=True, error_model="numpy", _nrt=False)
def _fill_req(r, A, B, Q):
    """Copy the CARE the tracker could not certify to the robust-solver request
    (its R is constant and filled once by the driver)."""
    n = A.shape[0]
    m = B.shape[1]
    for i in range(n):
        for j in range(n):
            r.A[i, j] = A[i, j]
            r.Q[i, j] = Q[i, j]
        for j in range(m):
            r.B[i, j] = B[i, j]


class Config(NamedTuple):
    """How one run's loop is configured (scalars; :func:`twrctl.sim.engine.simulate`
    fills it from the problem). Angles in rad, times in s, voltages in V."""
    plant: int  # PLANT_*
    ctrl: int  # CTRL_*
    soft: bool  # the soft constraint's x6 (eq. 6.7)
    est: int  # EST_*
    form: int  # the model form (twr.FORMS)
    sat: int  # SAT_*
    integ: int  # INTEG_*
    gain_lag: bool  # K1..K4 of the previous step (thesis convention)
    thesis_int: bool  # integral of -x1 and xhat by the trapezoid rule, one step late
    clamp: bool  # pitch clamped to +-90 deg after each step
    gain_at_true: bool  # the gain at the true state, not the controller's view
    robust_only: bool  # the reference solver at every step (solver: scipy)
    stop_early: bool  # return as soon as the run can no longer be stabilised
    phi_var: int  # the soft constraint's phi (models.soft.PHI_*)
    k5_thesis: bool  # K5 from the thesis's helper CARE with phi = clamp(x6)
    est_at_true: bool  # the estimator's model at the true state
    est_dual: bool  # the textbook filter CARE (A P + P A' ...), not the thesis's
    est_plant_step: bool  # the filter stepped as the plant: rate at (xhat_i, y_i), Euler
    n_steps: int
    rec_every: int  # record every n-th step (n_steps + 1: nothing recorded)
    i_win: int  # first step of the judged window
    maxit: int  # tracker iterations per step
    dt: float
    switch: float  # Model AB's switching pitch [rad]
    vmax: float  # saturation [V]
    tol: float  # tracker tolerance, relative to P
    pitch_tol: float  # settling band [rad]
    rate_tol: float  # [rad/s]
    bound: float  # |state| beyond it: diverged
    x6_bound: float  # |x6| beyond it: diverged [V] (inf: finite is enough)
    R11: float  # R[0, 0]


class Model(NamedTuple):
    """The fixed numbers of a run: plant constants (true, design, estimator model),
    gains and weights, the sensors' errors."""
    cp: np.ndarray  # the plant's constants
    cd: np.ndarray  # the constants the controller is designed on
    ce: np.ndarray  # the estimator model's constants
    Kfix: np.ndarray  # (mc, nk) fixed gain (the law's FIXED gain: LQR, a registered kind's)
    Plin: np.ndarray  # P of the linearised model (lqr-sdc-b)
    Q: np.ndarray
    Rinv: np.ndarray
    Kf_fix: np.ndarray  # (ne, ne) fixed filter gain (LQG; ne = 4, 5 for A.6.12's EKF)
    Wk: np.ndarray  # (ne, ne) filter weight Qk
    Vinv: np.ndarray  # (ne, ne) inverse of the filter weight Rk
    fbmask: np.ndarray  # (4,) int: 1 where the estimate replaces the measurement
    merr: np.ndarray  # (n_steps + 1, 4) additive measurement error per step


class State(NamedTuple):
    """What the loop carries from step to step (resumed where it stopped)."""
    x: np.ndarray  # true state (5 TWR, 6 with x6, 4 cart-pole)
    cs: np.ndarray  # (2,) integral of -x1 (thesis), previous -x1 (CS_*)
    Klag: np.ndarray  # (mc, nx) the previous step's gain
    v: np.ndarray  # (4,) the physical states as the controller sees them
    xhat: np.ndarray  # (ne,) estimator state (A.6.12's EKF: x1..x4, x6)
    dxh: np.ndarray  # (ne,) its last derivative
    # (3,) int: steps left that keep the last accepted gain of the controller's CARE, the
    # K5 helper's, the Kalman filter's (HOLD_*; on_solver_failure: hold, set by the driver)
    held: np.ndarray


CS_X1_INT, CS_X1_PREV = range(2)  # State.cs
HOLD_CTRL, HOLD_K5, HOLD_KALMAN = range(3)  # State.held


class Trackers(NamedTuple):
    """The tracked CAREs (:class:`twrctl.control.care.Tracker`)."""
    ctrl: _tracking.Tracker  # the controller's
    k5: _tracking.Tracker  # the soft constraint's K5 helper
    kalman: _tracking.Tracker  # the Kalman filter's (EKF)


class Request(NamedTuple):
    """A CARE the tracker could not certify, for the robust solver (R filled once)."""
    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray


class Requests(NamedTuple):
    ctrl: Request
    k5: Request
    kalman: Request


class Record(NamedTuple):
    """The recorded trace (one row per recorded sample; length 0: nothing recorded)."""
    t: np.ndarray
    X: np.ndarray  # (n, nx) states
    Uc: np.ndarray  # (n, mc) commanded input
    Ua: np.ndarray  # (n, mp) applied input
    K: np.ndarray  # (n, mc, nx) gain
    Xh: np.ndarray  # (n, 4) estimate
    Y: np.ndarray  # (n, 4) what the controller saw
    C: np.ndarray  # (n,) cond(P) of the soft constraint's CARE solution (NaN elsewhere)
    H: np.ndarray  # (n,) 1 where the step kept a held gain (on_solver_failure: hold)


class Workspace(NamedTuple):
    """The loop's scratch arrays (:func:`workspace`)."""
    A: np.ndarray  # (npl, npl) A(x) of the plant (SDC)
    B: np.ndarray  # (npl, mp) B(x)
    Aa: np.ndarray  # (6, 6) the soft constraint's augmented A_a
    Ba: np.ndarray  # (6, 1) B_a
    Qa: np.ndarray  # (6, 6) Q_a
    G: np.ndarray  # (npl, npl) B R^-1 B'
    Ga: np.ndarray  # (6, 6) B_a R_a^-1 B_a'
    K: np.ndarray  # (mc, nx) the gain
    K5: np.ndarray  # (mc,) the integral's gain
    u: np.ndarray  # (mc,) commanded input
    ua: np.ndarray  # (mp,) applied input
    xn: np.ndarray  # (nx,) the next state
    y: np.ndarray  # (ne,) the measurement (A.6.12's EKF: and x6)
    work: np.ndarray  # (5, npl) the integrator's stages
    A4t: np.ndarray  # (ne, ne) the filter CARE's A
    Ae: np.ndarray  # (npl, npl) the estimator's A(x)
    Be: np.ndarray  # (npl, mp) its B(x)
    Kf: np.ndarray  # (ne, ne) the filter gain (LQG: fixed; the EKF overwrites it every step)
    I4: np.ndarray  # (ne, ne) identity (C' of the filter CARE)
    dxn: np.ndarray  # (ne,) the estimate's derivative
    rinv: np.ndarray  # (1, 1) R_a^-1
    Ab: np.ndarray  # (ne, ne) A.6.12's filter model Ab(x)


def workspace(nx: int, npl: int, mp: int, mc: int, Kf_fix: np.ndarray,
              nv: int = 4, ne: int | None = None, soft_Q: np.ndarray | None = None,
              Ra: float = 1.0) -> Workspace:
    """The loop's scratch arrays, allocated once per run outside compiled code (the loop
    is compiled without reference counting, which costs more than an LQR step); ``npl``
    the plant's states, ``nv`` its measured ones, ``ne`` the filter's (default ``nv``;
    A.6.12's soft-constraint EKF: ``nv + 1``). With the soft constraint (``soft_Q``,
    its Q), the constant parts of its CARE are filled here, not at every step: Q_a's
    5 x 5 block Q and R_a^-1."""
    z = np.zeros
    ne = nv if ne is None else ne
    Qa = z((6, 6))
    if soft_Q is not None:
        Qa[:5, :5] = soft_Q[:5, :5]
    return Workspace(A=z((npl, npl)), B=z((npl, mp)), Aa=z((6, 6)), Ba=z((6, 1)),
                     Qa=Qa, G=z((npl, npl)), Ga=z((6, 6)), K=z((mc, nx)), K5=z(mc),
                     u=z(mc), ua=z(mp), xn=z(nx), y=z(ne), work=z((5, npl)),
                     A4t=z((ne, ne)), Ae=z((npl, npl)), Be=z((npl, mp)), Kf=Kf_fix.copy(),
                     I4=np.eye(ne), dxn=z(ne), rinv=np.full((1, 1), 1.0 / Ra),
                     Ab=z((ne, ne)))


class Spec(NamedTuple):
    """What selects the compiled code of a run: plant, controller, soft constraint,
    estimator (codes of :mod:`.codes`, from the law's description:
    :func:`~.codes.kernel_codes`). One kernel per spec, compiled when first needed:
    freezing Model A never compiles the soft constraint's, the EKF's or the cart-pole's
    code (each kernel also names only the tracker sizes it calls)."""
    plant: int
    ctrl: int
    soft: bool
    est: int

    @classmethod
    def of(cls, cfg: Config) -> "Spec":
        return cls(cfg.plant, cfg.ctrl, cfg.soft, cfg.est)

    @property
    def tag(self) -> str:
        return f"{_registry.by_code(self.plant).kernel_tag}{self.ctrl}{int(self.soft)}{self.est}"

    @property
    def n_care(self) -> int:
        """Size of the control CARE (its tracker): the plant's states (+ x6 if soft)."""
        return _registry.by_code(self.plant).n_states + (1 if self.soft else 0)


@functools.lru_cache(maxsize=None)
def kernel(spec: Spec):
    """The compiled loop for one :class:`Spec` (see :func:`_build`)."""
    return _build(*spec)


def _build(plant: int, ctrl: int, soft: bool, est: int):
    # (long by design: the compiled loop is one body so numba prunes the other laws' code)
    """``run`` with the spec as compile-time constants: numba prunes the branches of
    the other controllers, estimators and plants before typing, so their code (and the
    trackers they call) is never compiled."""
    PLANT = plant
    pl = _registry.by_code(plant)  # the plant's facts are compile-time constants
    NP = pl.n_states  # its states (x6, the soft constraint's, is state NP)
    NV = pl.measured  # measured and fed back: x[0 .. NV-1]
    MP = pl.n_inputs
    PI, RI = pl.pitch, pl.rate  # the gain-scheduling (and judged) pitch and rate
    HAS_INT = pl.integral is not None
    INTEG = pl.integral if HAS_INT else 0  # the integral state (TWR x5), gain K[:, INTEG]
    # the law's gain, as its description says (sim/law.py ControlLaw.gain -> codes.CTRL)
    FIXED = ctrl == K_.CTRL[_kinds.FIXED]  # one gain designed once (LQR, a registered kind's)
    SDC_B = ctrl == K_.CTRL[_kinds.SDC_B]
    SOFT = bool(soft) and pl.has(_registry.SOFT)
    EST = est != K_.EST_NONE
    EKF_X6 = SOFT and est == K_.EST_EKF_X6  # the soft constraint's EKF of A.6.12
    EKF = est == K_.EST_EKF or EKF_X6
    NE = NV + 1 if EKF_X6 else NV  # the filter's states (A.6.12: x1..x4 and x6)
    plant_f, plant_sdc, step_plant = plant_functions(plant)
    update_metrics = _metrics_updater(PI, RI, -1 if pl.position is None else pl.position, NP)
    track_c = _tracking.tracker(NP + 1 if SOFT else NP)
    gram_c, gain_c = gram_gain(NP, MP)
    gram_s, gain_s = gram_gain(6, 1)
    track_f = _tracking.tracker(NE)
    track6 = _tracking.tracker(6)

    @njit(cache=True, error_model="numpy", inline="always")
    def filter_rate(Ab, Ae, Be, Kf, xhat, y, ua, w, dxn):
        """The estimate's rate into ``dxn`` from the measurement ``y``."""
        if EKF_X6:  # A.6.12: dXhat = Bb w + Lk y + (Ab - Lk Cb) Xhat, Cb = I5, Bb = e5
            for r_ in range(NE):
                ly = 0.0
                alc = 0.0
                for c_ in range(NE):
                    ly += Kf[r_, c_] * y[c_]
                    alc += (Ab[r_, c_] - Kf[r_, c_]) * xhat[c_]
                dxn[r_] = ((w if r_ == NV else 0.0) + ly) + alc
        else:
            for r_ in range(NV):  # xhat_dot = A xhat + B u + Kf (y - C xhat) (eq. 5.11)
                s = 0.0
                for c_ in range(NV):
                    s += Ae[r_, c_] * xhat[c_] + Kf[r_, c_] * (y[c_] - xhat[c_])
                for a in range(Be.shape[1]):
                    s += Be[r_, a] * ua[a]
                dxn[r_] = s

    @njit(cache=True, error_model="numpy", inline="always")
    def measure(x, merr, i, y):
        """What the filter is told of x_i: x1..x4 with their errors (A.6.12's: and x6)."""
        for j in range(NV):
            y[j] = x[j] + merr[i, j]
        if EKF_X6:
            y[NV] = x[NP]  # x6, the controller's own state


    @njit(cache=True, error_model="numpy", _nrt=False)
    def soft_gain(cfg, x3, x4, x6, cd, trks, req, ws, held):
        """Gain of the soft-constrained 6-state augmented CARE (eq. 6.7-6.18) into
        ``ws.K``; with the thesis's K5 helper, K5 from a second CARE with phi = clamp(x6)
        (A.6.11), into ``ws.K5``.

        Returns ST_CONTINUE, or ST_NEED_CARE / ST_NEED_K5 when the main / K5-helper CARE
        needs the robust solver (its A, B, Q are left in ``req``). A CARE whose ``held``
        count is positive is not solved: its last gain stays (on_solver_failure: hold).
        """
        A, B, Aa, Ba, Qa, Ga, rinv = ws.A, ws.B, ws.Aa, ws.Ba, ws.Qa, ws.Ga, ws.rinv
        plant_sdc(PLANT, x3, x4, cd, cfg.form, cfg.switch, A, B)
        vmax = cfg.vmax
        for variant in range(2):
            if variant == 1 and not cfg.k5_thesis:
                break
            if held[variant] > 0:  # (HOLD_CTRL, HOLD_K5) the last accepted gain stays
                continue
            pv = cfg.phi_var if variant == 0 else _soft.PHI_CLAMP
            _soft.augment(A, B, x6, vmax, pv, Aa, Ba)
            ph = _soft.phi(x6 if x6 != 0.0 else _soft.TINY, vmax, pv)
            Qa[5, 5] = 2.0 * ph * ph * cfg.R11  # Q_a = diag(Q, 2 phi^2 R11), Q from workspace()
            gram_s(Ba, rinv, Ga)
            t = trks.ctrl if variant == 0 else trks.k5
            if cfg.robust_only and t.meta[_tracking.M_READY] == 0:
                st = _tracking.NEED_ROBUST
            else:
                st = track6(Aa, Ga, Qa, t, cfg.tol, cfg.maxit)
            if st != _tracking.OK:
                if variant == 0:
                    _fill_req(req.ctrl, Aa, Ba, Qa)
                    return K_.ST_NEED_CARE
                _fill_req(req.k5, Aa, Ba, Qa)
                return K_.ST_NEED_K5
            if variant == 0:
                gain_s(rinv, Ba, t.P, ws.K)
            else:
                ws.K5[0] = t.P[5, 4] * rinv[0, 0]  # column 5 of R_a^-1 B_a' P (K5 helper)
        return K_.ST_CONTINUE

    @njit(cache=True, error_model="numpy", _nrt=False, nogil=True)
    def run(cfg, mod, state, trks, req, rec, metrics, ws, i0):
        # (long by design: one compiled step, inline; a call per stage costs more than it)
        """Advance the closed loop from step i0; returns (step, status code ``ST_*``).

        ``cfg``: :class:`Config`; ``mod``: :class:`Model` (``merr[i]``: additive
        measurement error at step i, sensor models); ``state``: :class:`State`, resumed
        where the last call stopped (``v``: the plant's measured states as the controller
        sees them, measured or estimated where ``fbmask`` says so); ``trks``: the tracked
        CAREs, ``req``: the CAREs handed back to the robust solver; ``rec``: the trace
        (:class:`Record`; ``C``: cond(P) of the soft constraint's CARE solution at each
        recorded sample, NaN where it is not resolved in double and was not solved in
        extended precision, and without the soft constraint); ``metrics``: the run's
        summary (a :data:`METRICS` record); ``ws``: scratch arrays from :func:`workspace`.
        """
        plant = PLANT
        form = cfg.form
        switch = cfg.switch
        robust_only = cfg.robust_only
        tol = cfg.tol
        maxit = cfg.maxit
        sat = cfg.sat
        gain_lag = cfg.gain_lag
        thesis_int = cfg.thesis_int
        clamp = cfg.clamp
        at_true = cfg.gain_at_true
        est_at_true = cfg.est_at_true
        n_steps = cfg.n_steps
        rec_every = cfg.rec_every
        i_win = cfg.i_win
        stop_early = cfg.stop_early
        dt = cfg.dt
        vmax = cfg.vmax
        bound = cfg.bound
        x6_bound = cfg.x6_bound  # x6 is the controller's state: its own bound
        pitch_tol = cfg.pitch_tol
        rate_tol = cfg.rate_tol
        cp, cd, ce, Kfix, Plin, Q = mod.cp, mod.cd, mod.ce, mod.Kfix, mod.Plin, mod.Q
        Rinv, Wk, Vinv, fbmask, merr = mod.Rinv, mod.Wk, mod.Vinv, mod.fbmask, mod.merr
        x, cs, Klag, v = state.x, state.cs, state.Klag, state.v
        held = state.held
        xhat, dxh = state.xhat, state.dxh
        trk, trkf = trks.ctrl, trks.kalman
        nx = x.shape[0]
        n_phys = NP if SOFT else nx
        mc = Kfix.shape[0]  # controller outputs
        mp = MP  # plant inputs
        A, B, G, K, K5, u, ua, xn, y = ws.A, ws.B, ws.G, ws.K, ws.K5, ws.u, ws.ua, ws.xn, ws.y
        work, A4t, Ae, Be, Kf, I4, dxn = ws.work, ws.A4t, ws.Ae, ws.Be, ws.Kf, ws.I4, ws.dxn
        Ab = ws.Ab
        # cond(P) of the soft solutions is recorded (rec.C) and summarised (solver_stats);
        # a sweep's run (no record, stopped early: only its verdict is used) skips it,
        # which changes nothing else (cond_now writes only the stat and its scratch)
        want_cond = SOFT and (rec.t.shape[0] > 0 or not stop_early)
        plant_step = EST and cfg.est_plant_step
        if plant_step and i0 == 0:
            measure(x, merr, 0, y)
        for i in range(i0, n_steps + 1):
            # ---- gain at x_i (true state, as the thesis code does, or the controller's view)
            x3g = x[PI] if at_true else v[PI]
            x4g = x[RI] if at_true else v[RI]
            x6 = x[NP] if SOFT else 0.0
            # (kept inline: a call passing the trackers' arrays costs more than the LQR step)
            st = K_.ST_CONTINUE
            hold_now = held[HOLD_CTRL] > 0 or held[HOLD_K5] > 0 or held[HOLD_KALMAN] > 0
            if FIXED:
                if i == i0:
                    for a in range(mc):
                        for j in range(nx):
                            K[a, j] = Kfix[a, j]
            elif SDC_B:  # K(x) = R^-1 B(x)' P_lin (A.5.3)
                plant_sdc(plant, x3g, x4g, cd, form, switch, A, B)
                gain_c(Rinv, B, Plin, K)
            elif not SOFT and held[HOLD_CTRL] > 0:
                pass  # on_solver_failure: hold, the last accepted gain stays in K
            elif not SOFT:  # freezing: CARE for the frozen A(x), B(x) (eq. 6.4)
                plant_sdc(plant, x3g, x4g, cd, form, switch, A, B)
                gram_c(B, Rinv, G)
                if robust_only and trk.meta[_tracking.M_READY] == 0:
                    stc = _tracking.NEED_ROBUST
                else:
                    stc = track_c(A, G, Q, trk, tol, maxit)
                if stc != _tracking.OK:
                    _fill_req(req.ctrl, A, B, Q)
                    st = K_.ST_NEED_CARE
                else:
                    gain_c(Rinv, B, trk.P, K)
            else:
                st = soft_gain(cfg, x3g, x4g, x6, cd, trks, req, ws, held)
                if st == K_.ST_CONTINUE and held[HOLD_CTRL] == 0 and want_cond and \
                        np.isnan(trk.stat[_tracking.S_COND]):
                    _tracking.cond_now(trk)  # the true cond(P) of every accepted soft solution
            if HAS_INT and not (SOFT and cfg.k5_thesis):
                for a in range(mc):
                    K5[a] = K[a, INTEG]
            if st != K_.ST_CONTINUE:
                return i, st
            # ---- estimator model at x_i (before the step: A.6.10 evaluates it with x_4s)
            if EST and i < n_steps:
                x3e = x[PI] if est_at_true else xhat[PI]
                x4e = x[RI] if est_at_true else xhat[RI]
                plant_sdc(plant, x3e, x4e, ce, form, switch, Ae, Be)
                if EKF_X6:  # A.6.12: Ab = [[A4, B4 [phi, phi]' / x6], [0 ... 0]], Bb = e5
                    x6e = x[NP] if est_at_true else xhat[NV]
                    r6 = _soft.phi_over_x6(x6e, vmax, cfg.phi_var)
                    for r_ in range(NV):
                        s = 0.0
                        for a in range(mp):
                            s += Be[r_, a]
                        for c_ in range(NV):
                            Ab[r_, c_] = Ae[r_, c_]
                        Ab[r_, NV] = s * r6
                    for c_ in range(NE):
                        Ab[NV, c_] = 0.0
                if EKF:  # Kalman CARE for A4(x) (eq. 6.19-6.24), A.6.12: for Ab(x)
                    # the filter CARE is A P + P A' - P V^-1 P + W = 0 (dual); the thesis code
                    # calls lqr(A4, C', W, V), i.e. A' P + P A - ...: both are offered
                    dual = cfg.est_dual
                    Am = Ab if EKF_X6 else Ae
                    for r_ in range(NE):
                        for c_ in range(NE):
                            A4t[r_, c_] = Am[c_, r_] if dual else Am[r_, c_]
                    if held[HOLD_KALMAN] > 0:
                        stf = -1  # on_solver_failure: hold, the last filter gain stays
                    elif robust_only and trkf.meta[_tracking.M_READY] == 0:
                        stf = _tracking.NEED_ROBUST
                    else:
                        stf = track_f(A4t, Vinv, Wk, trkf, tol, maxit)
                    if stf != _tracking.OK and stf != -1:
                        _fill_req(req.kalman, A4t, I4, Wk)  # B = C' = I, R = V
                        return i, K_.ST_NEED_KALMAN
                    if stf == _tracking.OK:
                        Pk = trkf.P
                        for r_ in range(NE):  # Kf = Pk C' V^-1 (C = I)
                            for c_ in range(NE):
                                s = 0.0
                                for k in range(NE):
                                    s += Pk[r_, k] * Vinv[k, c_]
                                Kf[r_, c_] = s
            # ---- the held steps (on_solver_failure: hold), counted once the step's gains
            # are settled (a request above re-enters this step)
            if hold_now:
                for h in range(3):
                    if held[h] > 0:
                        held[h] -= 1
            update_held(metrics, i, hold_now)
            # ---- control law
            if HAS_INT:
                if thesis_int:
                    e_new = -x[0]
                    cs[CS_X1_INT] += 0.5 * dt * (cs[CS_X1_PREV] + e_new)  # trapezoid (A.6.9)
                    cs[CS_X1_PREV] = e_new
                    z = -cs[CS_X1_INT]
                else:
                    z = x[INTEG]
                for a in range(mc):
                    s = K5[a] * z
                    if gain_lag:  # K1..K4 (and K6) of the previous step (A.6.9)
                        if i > 0:  # step 0 has no previous gain
                            for j in range(NV):
                                s += Klag[a, j] * v[j]
                            if SOFT:
                                s += Klag[a, NP] * x[NP]
                    else:
                        for j in range(NV):
                            s += K[a, j] * v[j]
                        if SOFT:
                            s += K[a, NP] * x[NP]
                    u[a] = -s
                if gain_lag:
                    for a in range(mc):
                        for j in range(nx):
                            Klag[a, j] = K[a, j]
            else:
                for a in range(mc):
                    s = 0.0
                    for j in range(NV):
                        s += K[a, j] * v[j]
                    u[a] = -s
            # ---- the input applied to the plant
            if SOFT:  # phi(x6) on both motors (eq. 6.7)
                ph = _soft.phi(x[NP], vmax, cfg.phi_var)
                for a in range(mp):
                    ua[a] = ph
            else:
                for a in range(mp):
                    val = u[a]
                    if sat == K_.SAT_HARD:  # eq. 5.10
                        if val > vmax:
                            val = vmax
                        elif val < -vmax:
                            val = -vmax
                    ua[a] = val
            # ---- record and judge x_i
            if i % rec_every == 0:
                r = i // rec_every
                if r < rec.t.shape[0]:
                    rec.t[r] = i * dt
                    for j in range(nx):
                        rec.X[r, j] = x[j]
                    for a in range(mc):
                        rec.Uc[r, a] = u[a]
                        for j in range(nx):
                            rec.K[r, a, j] = K[a, j]
                    for a in range(mp):
                        rec.Ua[r, a] = ua[a]
                    for j in range(NV):
                        rec.Xh[r, j] = xhat[j]
                        rec.Y[r, j] = v[j]
                    rec.C[r] = trk.stat[_tracking.S_COND] if SOFT else np.nan
                    rec.H[r] = 1.0 if hold_now else 0.0
            update_metrics(metrics, i, x, u, ua, i_win, pitch_tol, rate_tol)
            if stop_early and i >= i_win and (abs(x[PI]) >= pitch_tol or abs(x[RI]) >= rate_tol):
                return i, K_.ST_UNSETTLED
            if i == n_steps:
                break
            # ---- plant step
            if SOFT:
                step_plant(plant, x[:NP], ua, cp, dt, cfg.integ, thesis_int, clamp, work,
                           xn[:NP])
                xn[NP] = x[NP] + dt * u[0]  # x6_dot = w
            else:
                step_plant(plant, x, ua, cp, dt, cfg.integ, thesis_int, clamp, work, xn)
            ok = accept_step(xn, x, n_phys, bound)
            if SOFT:
                x[NP] = xn[NP]
                if not (abs(xn[NP]) <= x6_bound):
                    ok = False
            if not ok:
                metrics[0].diverged_step = i + 1
                return i + 1, K_.ST_DIVERGED
            # ---- measurement of x_{i+1}, estimator update, the controller's view
            if plant_step:  # the rate at (xhat_i, y_i, u_i), explicit Euler as the plant
                filter_rate(Ab, Ae, Be, Kf, xhat, y, ua, u[0], dxn)
            measure(x, merr, i + 1, y)
            if EST and not plant_step:  # the thesis's: y_{i+1} with xhat_i
                filter_rate(Ab, Ae, Be, Kf, xhat, y, ua, u[0], dxn)
            if EST:
                for r_ in range(NE):
                    if thesis_int and not plant_step:  # trapezoid as the thesis code has it
                        xhat[r_] += 0.5 * dt * (dxh[r_] + dxn[r_])
                    else:
                        xhat[r_] += dt * dxn[r_]
                    dxh[r_] = dxn[r_]
                if clamp:
                    xhat[PI] = clamp_pitch(xhat[PI])
                for j in range(NV):
                    v[j] = xhat[j] if fbmask[j] == 1 else y[j]
            else:
                for j in range(NV):
                    v[j] = y[j]
        return n_steps, K_.ST_DONE



    tag = Spec(plant, ctrl, SOFT, est).tag
    stable_name(soft_gain, f"kernel.soft_gain.{tag}")
    stable_name(filter_rate, f"kernel.filter_rate.{tag}")
    stable_name(measure, f"kernel.measure.{tag}")
    return stable_name(run, f"kernel.run.{tag}")


#: the run's summary as the loops accumulate it (one record; angles in rad, steps as
#: floats): peaks of |pitch|, |pitch rate|, |wheel angle or cart position|, |commanded|
#: and |applied input|, |x6|; the last step outside the settling band (-1: none), the
#: peaks over the judged window, the last step run, the step a state left its bound;
#: the steps that kept a held gain (on_solver_failure: hold): their count, the first
#: (-1: none), the longest run of consecutive ones and the current run
METRICS = np.dtype([("peak_pitch", "f8"), ("peak_rate", "f8"), ("peak_pos", "f8"),
                    ("peak_ucmd", "f8"), ("peak_uapp", "f8"), ("last_unsettled", "f8"),
                    ("win_pitch", "f8"), ("win_rate", "f8"), ("last_step", "f8"),
                    ("diverged_step", "f8"), ("peak_x6", "f8"),
                    ("held_steps", "f8"), ("held_first", "f8"), ("held_longest", "f8"),
                    ("held_run", "f8")], align=True)


def new_metrics() -> np.ndarray:
    """A zeroed :data:`METRICS` record (in an array of one, as compiled code takes it)."""
    met = np.zeros(1, dtype=METRICS)
    met["last_unsettled"] = -1
    met["held_first"] = -1
    return met


@njit(cache=True, error_model="numpy", inline="always")
def update_held(metrics, i, held):
    """Count step ``i`` as held (it kept the last accepted gain) or not."""
    m = metrics[0]
    if held:
        m.held_steps += 1.0
        if m.held_first < 0:
            m.held_first = i
        m.held_run += 1.0
        if m.held_run > m.held_longest:
            m.held_longest = m.held_run
    else:
        m.held_run = 0.0


@functools.lru_cache(maxsize=None)
def _metrics_updater(PI: int, RI: int, POS: int, X6: int):
    """The per-step update of a plant's :data:`METRICS` record: pitch and rate at
    ``PI``/``RI``, the excursion at ``POS`` (-1: none), the soft constraint's x6 at ``X6``
    (the indices are the plant's, from the registry: compile-time constants)."""
    @njit(cache=True, error_model="numpy", inline="always")
    def update_metrics(metrics, i, x, u, ua, i_win, pitch_tol, rate_tol):
        m = metrics[0]
        p = abs(x[PI])
        r = abs(x[RI])
        if p > m.peak_pitch:
            m.peak_pitch = p
        if r > m.peak_rate:
            m.peak_rate = r
        if POS >= 0:
            w = abs(x[POS])
            if w > m.peak_pos:
                m.peak_pos = w
        for a in range(u.shape[0]):
            if abs(u[a]) > m.peak_ucmd:
                m.peak_ucmd = abs(u[a])
            if abs(ua[a]) > m.peak_uapp:
                m.peak_uapp = abs(ua[a])
        if p >= pitch_tol or r >= rate_tol:
            m.last_unsettled = i
        if i >= i_win:
            if p > m.win_pitch:
                m.win_pitch = p
            if r > m.win_rate:
                m.win_rate = r
        m.last_step = i
        if x.shape[0] > X6 and abs(x[X6]) > m.peak_x6:
            m.peak_x6 = abs(x[X6])

    return stable_name(update_metrics, f"kernel.update_metrics.{PI}{RI}{POS}{X6}")


#: the two-wheeled robot's (the sampled EV3 loop in sampled.py)
update_metrics = _metrics_updater(2, 3, 0, 5)


stable_names(globals(), "kernel")
