"""The controller that will run on the robot: sampled, table-driven, quantised, jittered.

The plant is integrated at ``simulation.dt`` by the same step as the exact
kernel (:func:`twrctl.sim.kernel.step_plant`); the controller acts only at its
ticks (every ``implementation.period``, plus jitter, on the plant's step grid)
and holds its voltage in between (zero-order hold), optionally ``delay``
after the tick. At a tick it sees what the EV3 sees:

* gyro rate x4 rounded to ``quantisation.gyro`` deg/s (plus ``gyro_bias``);
* pitch x3 integrated from that rate over the measured tick interval, from the
  true initial pitch (``pitch: exact`` uses the exact pitch instead);
* the encoders measure the wheel relative to the body, x1 - x3, in counts of
  ``quantisation.encoder`` deg, as ev3dev's driver reports them
  (:mod:`twrctl.sim.tacho`: edges timestamped, ``position`` and ``speed``
  copied to sysfs at 500 Hz, so up to 2 ms old); x1 = encoder + pitch estimate;
* x2 (``wheel_rate``, the robot's estimator): ``speed``, the driver's tacho
  ``speed`` (its 20 ms-or-longer average over 4..64 edges, whole counts/s) +
  the gyro rate; ``difference``, x1 differenced over the last
  ``wheel_rate_window`` ticks over their time; or the true rate (``exact``);
* x5 = trapezoid integral of the measured x1 over the ticks.

Gains: the fixed LQR gain, a lookup table (nearest or bilinear, clamped to
the table's range, K5 fixed) or the exact frozen-model gain solved at each
tick (``table: exact``: the CARE; with ``design: discrete`` the DARE of the
frozen model's zero-order hold at the period, solved by the driver). The
voltage u = -K x is clamped by the scenario's saturation, then written as a
duty cycle ``100 u / battery`` rounded to ``quantisation.duty`` % and clamped
to +-100 %, so the motors get ``duty * battery / 100`` volts. The thesis's one-step gain lag and lagged
integral (conventions) belong to its exact simulation and are not used here.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from ..jit import njit

from ..control import acceptance, care as care_mod, tracker as tracking
from ..control.gain import gram_gain
from ..control import discrete
from ..io.schema.implementation import ImplementationSpec
from ..io.schema.paths import beside
from ..io.schema.scenario import ScenarioError
from ..io.schema.timing import TimingProfile, TimingProfileError, load_profile
from ..models import registry
from ..tables.design import linear_gain
from ..tables.lookups import lookup_bilinear, lookup_nearest
from ..tables.source import TableHandle
from ..tables.table import LookupTable
from . import codes as C
from .metrics import metrics_dict
from .kernel import accept_step, update_metrics, new_metrics, plant_sdc, step_plant
from .problem import Problem
from .tacho import new_tacho, tacho_move, tacho_read
from .result import Judgement, SimResult, Verdict, diverged_reason, judge, recorded

# where a tick's gain comes from: codes.MODE_*, from the law's description (codes.tick_mode)
MODE_FIXED, MODE_TABLE = C.MODE_FIXED, C.MODE_TABLE
MODE_EXACT, MODE_EXACT_DISCRETE = C.MODE_EXACT, C.MODE_EXACT_DISCRETE
RATE_DIFFERENCE, RATE_SPEED, RATE_EXACT = 0, 1, 2  # where the wheel rate x2 comes from
_RATE = {"difference": RATE_DIFFERENCE, "speed": RATE_SPEED, "exact": RATE_EXACT}

# controller state (cst) fields
(CS_NEXT, CS_NTICK, CS_LAST, CS_PITCH, CS_THETA, CS_Z, CS_PENDING, CS_APPLY,
 CS_KREADY) = range(9)
N_CST = 9


@njit(cache=True)
def _quant(v, q):
    if q > 0.0:
        return q * math.floor(v / q + 0.5)
    return v


@njit(cache=True)
def _measure(x, xm, cst, hist, i, dt, q_gyro, q_enc, q_speed, bias, pitch_true, rate_mode,
             tst, tring):
    """What the controller reads at tick step i (EV3 sensors), into xm; see module doc.
    ``q_enc``: one encoder count [rad]; ``tst``, ``tring``: the tacho (sim.tacho)."""
    first = cst[CS_NTICK] == 0
    T = (i - cst[CS_LAST]) * dt
    rate = _quant(x[3] + bias, q_gyro)
    if pitch_true:
        pitch = x[2]
    elif first:
        pitch = x[2]
    else:
        pitch = cst[CS_PITCH] + rate * T  # the robot integrates its gyro
    pos, speed = tacho_read(tst, tring, i * dt)  # wheel relative to the body [counts]
    theta = pos * q_enc + pitch
    k = int(cst[CS_NTICK])
    w = hist.shape[1]
    ref = (k - w if k >= w else 0) % w  # the tick `window` ticks ago (or the first)
    if first:
        dtheta = 0.0
        z = x[4]
    else:
        dtheta = (theta - hist[0, ref]) / ((i - hist[1, ref]) * dt)
        z = cst[CS_Z] + 0.5 * T * (theta + cst[CS_THETA])
    hist[0, k % w] = theta
    hist[1, k % w] = i
    if rate_mode == RATE_SPEED:  # the driver's speed: the wheel relative to the body
        dtheta = speed * q_enc + rate
    elif rate_mode == RATE_EXACT:
        dtheta = x[1]
    xm[0] = theta
    xm[1] = dtheta
    xm[2] = pitch
    xm[3] = rate
    xm[4] = z
    cst[CS_PITCH] = pitch
    cst[CS_THETA] = theta
    cst[CS_Z] = z


@njit(cache=True)
def _table_gain(tab, lo3, st3, lo4, st4, bilinear, k5, xm, gk, K):
    x3 = xm[2] * 180.0 / math.pi
    x4 = xm[3] * 180.0 / math.pi
    if bilinear:
        lookup_bilinear(tab, lo3, st3, lo4, st4, x3, x4, gk)
    else:
        lookup_nearest(tab, lo3, st3, lo4, st4, x3, x4, gk)
    for a in range(K.shape[0]):
        for j in range(4):
            K[a, j] = gk[j]
        K[a, 4] = gk[4] if gk.shape[0] > 4 else k5


# the robot's controller is a 5-state CARE: only that size's tracker is compiled (issue 16)
_track5 = tracking.tracker(5)
_gram52, _gain52 = gram_gain(5, 2)


class Plant(NamedTuple):
    """The simulated plant and its integration (codes of :mod:`.codes`)."""
    plant: int  # C.PLANT_TWR
    cp: np.ndarray  # plant constants
    dt: float  # plant step [s]
    integ: int  # C.INTEG_EULER | C.INTEG_RK4
    trap_x5: bool  # thesis: x5 by trapezoid
    clamp: bool  # thesis: pitch clamped to +-90 deg
    bound: float  # a state beyond this (or non-finite): diverged


class Gains(NamedTuple):
    """Where the gains come from: the fixed gain, a table, or the frozen model's CARE."""
    mode: int  # MODE_FIXED | MODE_TABLE | MODE_EXACT | MODE_EXACT_DISCRETE
    Kfix: np.ndarray  # (m, n) fixed gain
    cd: np.ndarray  # design model constants
    form: int  # the plant's model form code (Plant.forms)
    switch: float  # Model AB switch [rad]
    Q: np.ndarray
    Rinv: np.ndarray
    tol: float  # CARE tracker tolerance
    maxit: int
    tab: np.ndarray  # (n3, n4, g) table gains
    lo3: float  # pitch grid start / step [deg]
    st3: float
    lo4: float  # rate grid start / step [deg/s]
    st4: float
    bilinear: bool
    k5: float  # K5 of a K1..K4 table


class Robot(NamedTuple):
    """What the EV3 does to signals: sensors, duty cycle, saturation, tick times."""
    sat: int  # C.SAT_HARD | C.SAT_NONE
    vmax: float  # [V]
    vbatt: float  # [V]; 0: ideal voltage source
    q_gyro: float  # quantisation steps [rad/s, rad, %, rad/s]
    q_enc: float
    q_duty: float
    q_speed: float
    bias: float  # gyro bias [rad/s]
    pitch_true: bool  # exact pitch instead of the integrated gyro
    rate_mode: int  # RATE_*
    ticks: np.ndarray  # plant steps between ticks
    delay_steps: int  # sampling -> new duty [plant steps]
    enc_unit: float  # one encoder count [rad] (the tacho's unit)


class Loop(NamedTuple):
    """The loop's state, kept between calls (the driver resumes after a robust solve)."""
    x: np.ndarray  # plant state
    cst: np.ndarray  # controller state (CS_*)
    hist: np.ndarray  # measured x1 and step of recent ticks
    xm: np.ndarray  # the state as measured at the last tick
    K: np.ndarray  # current gain
    u_cmd: np.ndarray
    u_hold: np.ndarray
    u_next: np.ndarray
    trk: tracking.Tracker  # the CARE tracker (tracker.new_tracker)
    Abuf: np.ndarray  # the model handed to the driver's robust solver
    Bbuf: np.ndarray
    tst: np.ndarray  # the tacho's state and edge ring (sim.tacho)
    tring: np.ndarray


class Record(NamedTuple):
    """Trace buffers, every ``every`` steps (``every`` > n_steps: none)."""
    every: int
    t: np.ndarray
    X: np.ndarray
    Uc: np.ndarray
    Ua: np.ndarray
    K: np.ndarray
    Y: np.ndarray


class Judge(NamedTuple):
    """How long to run and how the run is judged (MODEL_NOTES, "Judging stabilised")."""
    n_steps: int
    metrics: np.ndarray
    i_win: int  # first step of the judged window
    pitch_tol: float  # [rad]
    rate_tol: float  # [rad/s]
    stop_early: bool


@njit(cache=True, nogil=True)
def run_sampled(pl, g, rb, lp, rec, jd, i0):
    """Advance the sampled closed loop from step i0; returns (step, status code)."""
    x, cst, hist, xm, K = lp.x, lp.cst, lp.hist, lp.xm, lp.K
    u_cmd, u_hold, u_next = lp.u_cmd, lp.u_hold, lp.u_next
    n = x.shape[0]
    m = K.shape[0]
    n_steps = jd.n_steps
    A = np.zeros((n, n))
    B = np.zeros((n, m))
    G = np.zeros((n, n))
    gk = np.zeros(g.tab.shape[2])
    xn = np.zeros(n)
    work = np.zeros((5, n))
    for i in range(i0, n_steps + 1):
        if i == int(cst[CS_NEXT]):
            if cst[CS_PENDING] == 0.0:
                _measure(x, xm, cst, hist, i, pl.dt, rb.q_gyro, rb.enc_unit, rb.q_speed,
                         rb.bias, rb.pitch_true, rb.rate_mode, lp.tst, lp.tring)
                cst[CS_PENDING] = 1.0
            if g.mode == MODE_FIXED:
                K[:, :] = g.Kfix
            elif g.mode == MODE_TABLE:
                _table_gain(g.tab, g.lo3, g.st3, g.lo4, g.st4, g.bilinear, g.k5, xm, gk, K)
            elif g.mode == MODE_EXACT_DISCRETE:
                if cst[CS_KREADY] == 0.0:  # the driver solves this tick's DARE into K
                    plant_sdc(pl.plant, xm[2], xm[3], g.cd, g.form, g.switch, lp.Abuf, lp.Bbuf)
                    return i, C.ST_NEED_DARE
                cst[CS_KREADY] = 0.0
            elif cst[CS_KREADY] == 1.0:  # on_solver_failure: hold, the last gain stays in K
                cst[CS_KREADY] = 0.0
            else:
                plant_sdc(pl.plant, xm[2], xm[3], g.cd, g.form, g.switch, A, B)
                _gram52(B, g.Rinv, G)
                if _track5(A, G, g.Q, lp.trk, g.tol, g.maxit) != tracking.OK:
                    lp.Abuf[:, :] = A
                    lp.Bbuf[:, :] = B
                    return i, C.ST_NEED_CARE
                _gain52(g.Rinv, B, lp.trk.P, K)
            cst[CS_PENDING] = 0.0
            for a in range(m):
                s = 0.0
                for j in range(n):
                    s += K[a, j] * xm[j]
                v = -s
                u_cmd[a] = v
                if rb.sat == C.SAT_HARD:  # eq. 5.10
                    v = min(max(v, -rb.vmax), rb.vmax)
                if rb.vbatt > 0.0:  # duty cycle in % of the battery, clamped to +-100
                    d = min(max(_quant(100.0 * v / rb.vbatt, rb.q_duty), -100.0), 100.0)
                    v = d * rb.vbatt / 100.0
                u_next[a] = v
            if rb.delay_steps == 0:
                u_hold[:] = u_next
            else:
                cst[CS_APPLY] = i + rb.delay_steps
            k = int(cst[CS_NTICK])
            cst[CS_LAST] = i
            cst[CS_NEXT] = i + rb.ticks[min(k, rb.ticks.shape[0] - 1)]
            cst[CS_NTICK] = k + 1
        if rb.delay_steps > 0 and i == int(cst[CS_APPLY]):
            u_hold[:] = u_next
        if i % rec.every == 0:
            r = i // rec.every
            if r < rec.t.shape[0]:
                rec.t[r] = i * pl.dt
                rec.X[r, :] = x
                rec.Uc[r, :] = u_cmd
                rec.Ua[r, :] = u_hold
                rec.K[r, :, :] = K
                rec.Y[r, :] = xm[:4]
        update_metrics(jd.metrics, i, x, u_cmd, u_hold, jd.i_win, jd.pitch_tol, jd.rate_tol)
        if jd.stop_early and i >= jd.i_win and (abs(x[2]) >= jd.pitch_tol
                                                or abs(x[3]) >= jd.rate_tol):
            return i, C.ST_UNSETTLED
        if i == n_steps:
            break
        step_plant(pl.plant, x, u_hold, pl.cp, pl.dt, pl.integ, pl.trap_x5, pl.clamp, work, xn)
        if not accept_step(xn, x, n, pl.bound):
            jd.metrics[0].diverged_step = i + 1
            return i + 1, C.ST_DIVERGED
        tacho_move(lp.tst, lp.tring, (i + 1) * pl.dt, (x[0] - x[2]) / rb.enc_unit)
    return n_steps, C.ST_DONE


# ------------------------------------------------------------------ the Python driver

def encoder_unit(q_deg: float) -> float:
    """One encoder count [rad]: ``quantisation.encoder`` deg, or the EV3's (360 counts a
    turn) when it is 0."""
    return math.radians(q_deg if q_deg > 0 else 1.0)


def _steps(seconds: float, dt: float, what: str) -> int:
    k = seconds / dt
    if abs(k - round(k)) > 1e-6 * max(1.0, k):
        raise ScenarioError(f"{seconds:g} s is not a multiple of simulation.dt = {dt:g} s",
                            field=f"implementation.{what}")
    return int(round(k))


def deadline_ticks(profile: TimingProfile, period: float, dt: float, n_steps: int,
                   seed: int = 0) -> np.ndarray:
    """Plant steps between ticks of the robot program's scheduler under a timing profile.

    The program wakes at deadlines ``d[k+1] = d[k] + period``; a tick starts at its
    deadline plus normal jitter (the profile's standard deviation, clipped at 4 sd),
    never sooner than one loop cost after the previous tick (a late loop catches up
    back to back), plus a spike of ``spike_s`` with the Poisson probability
    ``1 - exp(-spike_rate_hz period)``; a tick later than half a period restarts the
    schedule from itself (twrbalance.py does not catch up an overrun).
    """
    rng = np.random.default_rng(seed)
    n = int(n_steps * dt / period) + 3
    sd = profile.jitter_sd_s
    e = np.clip(rng.normal(0.0, sd, n), -4 * sd, 4 * sd) if sd > 0 else np.zeros(n)
    spikes = rng.random(n) < -math.expm1(-profile.spike_rate_hz * period)
    cost = profile.loop_cost_s()
    times = np.empty(n)
    d, prev = 0.0, -math.inf
    for k in range(n):
        a = 0.0 if k == 0 else max(d + e[k], prev + cost)
        if spikes[k] and k:
            a += profile.spike_s
        if a - d > 0.5 * period:
            d = a
        times[k] = prev = a
        d += period
    steps = np.round(times / dt).astype(np.int64)
    return np.maximum(1, np.diff(steps))


def tick_steps(impl: ImplementationSpec, dt: float, n_steps: int,
               profile: TimingProfile | None = None) -> np.ndarray:
    """Plant steps between successive controller ticks (period plus jitter, >= 1)."""
    base = _steps(impl.period, dt, "period")
    if base < 1:
        raise ScenarioError("the controller period must be at least one plant step",
                            field="implementation.period")
    j = impl.jitter
    n = n_steps // max(1, base // 2) + 2
    if j.kind == "profile":
        if profile is None or not (profile.jitter_sd_s or profile.spike_rate_hz):
            return np.full(n, base, dtype=np.int64)
        return deadline_ticks(profile, impl.period, dt, n_steps, j.seed)
    if j.kind == "none" or j.amplitude == 0:
        return np.full(n, base, dtype=np.int64)
    rng = np.random.default_rng(j.seed)
    a = j.amplitude
    if j.kind == "uniform":
        e = rng.uniform(-a, a, n)
    elif j.kind == "normal":
        e = np.clip(rng.normal(0.0, a, n), -4 * a, 4 * a)
    else:  # late: a busy brick only ever delays a tick
        e = rng.uniform(0.0, a, n)
    return np.maximum(1, np.round((impl.period + e) / dt)).astype(np.int64)


def _check_supported(p: Problem) -> None:
    """The implementation mode models the EV3 robot's hardware, without an estimator,
    sensor effects or the soft constraint (ScenarioError naming the first)."""
    if not p.plant.has(registry.EV3):
        raise ScenarioError("the implementation mode models the EV3 robot's sensors and "
                            "motors: it needs plant.system twr", field="implementation")
    unsupported = [what for what, on in (
        ("saturation.kind soft", p.saturation == "soft"),
        ("an estimator (Kalman filter / EKF)",
         getattr(getattr(p, "estimator", None), "kind", "none") != "none"),
        ("sensor effects (use implementation.gyro_bias)", bool(getattr(p, "sensors", ())))) if on]
    if unsupported:
        raise ScenarioError(f"the implementation mode does not model {unsupported[0]} yet",
                            field="implementation")


def _tick_mode(p: Problem, table) -> int:
    """Where a tick's gain comes from (codes.MODE_*), from the law's description."""
    mode = C.tick_mode(replace(p.law, sampled=True, table=table is not None))
    if mode is None:
        raise ScenarioError(f"controller kind {p.controller!r} is not supported in the "
                            "implementation mode", field="controller.kind")
    return mode


def _gains(p: Problem, impl: ImplementationSpec, table: LookupTable | None,
           mode: int) -> Gains:
    """The gains' source: the fixed gain, the table (K5 fixed: the table's, else the
    linear design's) or the frozen model's CARE."""
    if table is not None:
        tab = np.ascontiguousarray(table.gains, dtype=float)
        lo3, _, st3 = table.axis("x3")
        lo4, _, st4 = table.axis("x4")
        k5 = table.K5 if table.K5 is not None else float(linear_gain(p)[0, 4])
    else:
        tab, lo3, st3, lo4, st4, k5 = np.zeros((1, 1, 4)), 0.0, 1.0, 0.0, 1.0, 0.0
    Q = np.ascontiguousarray(p.Q, dtype=float)
    Rinv = np.linalg.inv(np.atleast_2d(p.R))
    return Gains(mode, np.ascontiguousarray(p.K, float), p.design_const, p.plant.forms[p.form],
                 math.radians(p.switch_deg), Q, Rinv, float(p.care_tol), 8, tab, float(lo3),
                 float(st3 or 1.0), float(lo4), float(st4 or 1.0), impl.lookup == "bilinear",
                 float(k5))


def _robot(p: Problem, impl: ImplementationSpec, ticks: np.ndarray | None) -> Robot:
    """What the EV3 does to the signals: quantisation, the duty cycle, the ticks (of the
    period, jitter or timing profile, unless given) and the delay."""
    q = impl.quantisation
    profile = timing_profile(impl)
    if profile is not None and not profile.period_check(impl.period).runs:
        raise ScenarioError(profile.period_check(impl.period).describe(),
                            field="implementation.period")
    ticks = (tick_steps(impl, p.dt, p.n_steps, profile) if ticks is None
             else np.maximum(1, np.asarray(ticks, dtype=np.int64)))
    if impl.delay is not None:
        delay = _steps(impl.delay, p.dt, "delay")
    else:  # the profile's computation delay, on the plant's step grid
        delay = int(round(profile.actuation_delay_s() / p.dt)) if profile is not None else 0
    return Robot(C.SAT_HARD if p.saturation == "hard" else C.SAT_NONE, float(p.vmax),
                 float(impl.battery or 0.0), math.radians(q.gyro), math.radians(q.encoder),
                 float(q.duty), math.radians(q.speed), math.radians(impl.gyro_bias),
                 impl.pitch == "exact", _RATE[impl.wheel_rate], ticks, int(delay),
                 encoder_unit(q.encoder))


def _loop(p: Problem, impl: ImplementationSpec, robot: Robot) -> Loop:
    """The loop's state at the start: the plant at x0, the controller before its first
    tick, the tacho at rest."""
    n, m = p.n_states, p.n_inputs
    x = p.x0.astype(float).copy()
    cst = np.zeros(N_CST)
    cst[CS_APPLY] = -1
    hist = np.zeros((2, impl.wheel_rate_window))  # measured x1 and step of recent ticks
    trk = tracking.new_tracker(n, np.ascontiguousarray(p.Q, dtype=float))
    tst, tring = new_tacho(0.0, (x[0] - x[2]) / robot.enc_unit)  # at rest until the start
    return Loop(x, cst, hist, np.zeros(n), np.zeros((m, n)), np.zeros(m), np.zeros(m),
                np.zeros(m), trk, np.zeros((n, n)), np.zeros((n, m)), tst, tring)


def _record(p: Problem, record: bool) -> Record:
    """Trace buffers, every ``record_every`` plant steps (none unrecorded)."""
    n, m = p.n_states, p.n_inputs
    rec_every = max(1, int(p.record_every))
    n_rec = (p.n_steps // rec_every + 1) if record else 0
    # Y: x1..x4 as the controller measured them at its last tick
    return Record(int(rec_every if record else p.n_steps + 1), np.zeros(n_rec),
                  np.zeros((n_rec, n)), np.zeros((n_rec, m)), np.zeros((n_rec, m)),
                  np.zeros((n_rec, m, n)), np.zeros((n_rec, 4)))


def _judge(p: Problem, stop_early: bool) -> Judge:
    crit = p.criterion
    return Judge(int(p.n_steps), new_metrics(), int(p.window_start),
                 math.radians(crit.pitch_tol_deg), math.radians(crit.rate_tol_deg_s),
                 bool(stop_early))


def _solve_care(p: Problem, loop: Loop, held: "_HeldTicks", hold: bool, i: int):
    """A tick's CARE the tracker handed back, by scipy: placed (None), the last gain held
    (None), or the run's failure (a Judgement)."""
    R = np.atleast_2d(p.R)
    Q = np.ascontiguousarray(p.Q, dtype=float)
    A, B = loop.Abuf, loop.Bbuf
    try:
        P = care_mod.care(A, B, Q, R)
        if not acceptance.accepts(A, care_mod.gram(B, R), P):
            raise care_mod.CareError("its solution is not accepted (acceptance.accepts)")
    except care_mod.CareError as exc:
        if hold and loop.K.any():  # the last accepted gain stays for this tick
            held.tick(int(loop.cst[CS_NTICK]), i)
            loop.cst[CS_KREADY] = 1.0
            return None
        return Judgement(Verdict.CONTROLLER_FAILURE, i * p.dt,
                         f"CARE has no stabilising solution: {exc}", loop.x.tolist())
    held.solved()
    tracking.place(loop.trk, P)
    return None


def _solve_dare(p: Problem, impl: ImplementationSpec, loop: Loop, held: "_HeldTicks",
                hold: bool, i: int):
    """A tick's discrete gain (the DARE of the frozen model's zero-order hold) into the
    loop's K, or the last gain held; a Judgement when the run fails."""
    Q = np.ascontiguousarray(p.Q, dtype=float)
    try:
        with np.errstate(all="ignore"):
            Ad, Bd = discrete.zoh(loop.Abuf, loop.Bbuf, impl.period)
        loop.K[:, :] = discrete.same_rows(discrete.dlqr(Ad, Bd, Q, p.R)[0])
        held.solved()
    except (discrete.DareError, ValueError) as exc:
        if hold and loop.K.any():  # K still holds the last tick's gain
            held.tick(int(loop.cst[CS_NTICK]), i)
        else:
            return Judgement(Verdict.CONTROLLER_FAILURE, i * p.dt,
                             f"DARE has no stabilising solution: {exc}", loop.x.tolist())
    loop.cst[CS_KREADY] = 1.0
    return None


def simulate_sampled(problem: Problem, impl: ImplementationSpec,
                     table: LookupTable | TableHandle | None, *, record: bool = True,
                     stop_early: bool = False, ticks: np.ndarray | None = None) -> SimResult:
    """Simulate the sampled controller; ``table=None`` means fixed (LQR) or exact gains
    (a :class:`~twrctl.tables.source.TableHandle` is resolved first); ``ticks``: plant
    steps between the controller's ticks (e.g. a run log's), instead of the period and
    jitter of ``impl``."""
    p = problem
    if isinstance(table, TableHandle):
        table = table.get()
    _check_supported(p)
    gains = _gains(p, impl, table, _tick_mode(p, table))
    robot = _robot(p, impl, ticks)
    loop = _loop(p, impl, robot)
    rec = _record(p, record)
    jd = _judge(p, stop_early)
    plant = Plant(C.PLANT_TWR, p.plant_const, float(p.dt),
                  C.INTEG_EULER if p.integrator == "euler" else C.INTEG_RK4,
                  bool(p.conventions.thesis_integral), bool(p.conventions.clamp_pitch),
                  float(p.criterion.bound))
    i, verdict = 0, None
    held = _HeldTicks()
    hold = p.on_solver_failure == "hold"
    while verdict is None:
        i, status = run_sampled(plant, gains, robot, loop, rec, jd, i)
        if status == C.ST_NEED_CARE:
            verdict = _solve_care(p, loop, held, hold, i)
        elif status == C.ST_NEED_DARE:
            verdict = _solve_dare(p, impl, loop, held, hold, i)
        else:
            break
    return _result(p, loop, rec, jd, held, i, status, verdict)


def _result(p: Problem, loop: Loop, rec: Record, jd: Judge, held: "_HeldTicks", i: int,
            status: int, verdict) -> SimResult:
    """The run's verdict (a solver failure's, else judged), metrics and trace."""
    x, met, crit = loop.x, jd.metrics, p.criterion
    metrics = metrics_dict(met, p.dt, p)
    metrics["controller_ticks"] = int(loop.cst[CS_NTICK])
    metrics.update(held.metrics(p.dt))
    diverged = status == C.ST_DIVERGED
    verdict = verdict or judge(
        status, metrics, crit, time_s=i * p.dt, duration_s=p.duration,
        window_rad=(met[0]["win_pitch"], met[0]["win_rate"]),
        reason=diverged_reason(p.plant, x, crit.bound, p.conventions.clamp_pitch) if diverged
        else "", state=x.tolist() if diverged else None)
    n_done = recorded(status, i, rec.every, rec.t.shape[0])
    st = tracking.stats(loop.trk)
    stats = {"care_calls": st["calls"], "care_robust_solves": st["robust_solves"]}
    res = SimResult(p, rec.t[:n_done], rec.X[:n_done], rec.Uc[:n_done], rec.Ua[:n_done],
                    rec.K[:n_done], verdict, metrics, stats)
    res.y = rec.Y[:n_done]  # SimResult.y: the states as the controller saw them
    return res


class _HeldTicks:
    """The controller ticks that kept the last gain (on_solver_failure: hold): counted by
    the driver, which sees every failed solve (a tick's gain is solved once). The
    metrics are the exact loop's (sim/metrics.py held_metrics), in plant steps."""

    def __init__(self):
        self.count = 0
        self.first = -1  # plant step of the first held tick
        self.run = self.longest = 0  # consecutive held ticks, in plant steps
        self.run_from = -1
        self.last_tick = -2
        self.step_of_tick: list[int] = []

    def tick(self, k: int, i: int) -> None:
        """Tick k (at plant step i) keeps the last gain."""
        self.count += 1
        self.first = i if self.first < 0 else self.first
        if k != self.last_tick + 1:
            self.run_from = i
        self.last_tick = k
        self.longest = max(self.longest, i - self.run_from + 1)

    def solved(self) -> None:
        self.last_tick = -2

    def metrics(self, dt: float) -> dict:
        return {"held_steps": self.count,
                "first_held_s": self.first * dt if self.first >= 0 else None,
                "longest_hold_steps": self.longest, "longest_hold_s": self.longest * dt}


# ------------------------------------------------------------------ from a scenario

class TimingWarning(UserWarning):
    """The period runs on the brick, but without the timing profile's margin."""


_formatwarning = warnings.formatwarning


def _one_line(message, category, *args, **kw):  # a user's message, not a code location
    if issubclass(category, TimingWarning):
        return f"warning: {message}\n"
    return _formatwarning(message, category, *args, **kw)


warnings.formatwarning = _one_line


def timing_profile(impl: ImplementationSpec) -> TimingProfile | None:
    """The implementation's timing profile (None: ideal timing)."""
    if not impl.has_timing:
        return None
    try:
        return load_profile(impl.timing).for_estimator(impl.wheel_rate)
    except TimingProfileError as exc:
        raise ScenarioError(str(exc), field="implementation.timing") from None


def resolve_timing(scenario, source: str | None = None):
    """The scenario with its timing profile found (a path beside the scenario file made
    absolute) and its period checked: refused if the brick cannot run it at all, a
    :class:`TimingWarning` if it runs without the profile's margin."""
    impl = scenario.implementation
    if impl is None or not impl.has_timing:
        return scenario
    spec = impl.timing
    path = beside(spec, source)  # a profile's path (one rule: beside the scenario) or a name
    if path.exists():
        spec = str(path.resolve())
    impl = impl.model_copy(update={"timing": spec})
    try:
        profile = load_profile(spec).for_estimator(impl.wheel_rate)
    except TimingProfileError as exc:
        raise ScenarioError(str(exc), source=source, field="implementation.timing") from None
    chk = profile.period_check(impl.period)
    if not chk.runs:
        raise ScenarioError(f"{chk.describe()} (rebuild the table with --set "
                            f"implementation.period='{chk.min_period_s * 1e3:g} ms')",
                            source=source, field="implementation.period")
    if not chk.holds:
        warnings.warn(chk.describe(), TimingWarning, stacklevel=2)
    return scenario.model_copy(update={"implementation": impl})


def simulate_implementation(scenario, problem: Problem, source: str | None = None, *,
                            table: LookupTable | None = None, record: bool = True,
                            stop_early: bool = False) -> SimResult:
    """Simulate a scenario that has an ``implementation:`` section (the engine's entry)."""
    if scenario.implementation is None:
        raise ScenarioError("the scenario has no implementation: section", source=source,
                            field="implementation")
    if table is None:
        table = (problem.implementation[1] if problem.implementation is not None
                 else TableHandle.of(problem, scenario.implementation, scenario.name, source))
    # the problem's implementation has its timing profile found (beside the scenario)
    impl = (problem.implementation[0] if problem.implementation is not None
            else resolve_timing(scenario, source).implementation)
    try:
        return simulate_sampled(problem, impl, table, record=record, stop_early=stop_early)
    except ScenarioError as exc:
        if exc.source is None:
            raise ScenarioError(str(exc).split(": ", 1)[-1], source=source,
                                field=exc.field) from None
        raise
