"""The controller that will run on the robot: sampled, table-driven, quantised, jittered.

The plant is integrated at ``simulation.dt`` by the same step as the exact
kernel (:func:`twrctl.sim.kernel.step_plant`); the controller acts only at its
ticks (every ``implementation.period``, plus jitter, on the plant's step grid)
and holds its voltage in between (zero-order hold), optionally ``delay``
after the tick. At a tick it sees what the EV3 sees:

* gyro rate x4 rounded to ``quantisation.gyro`` deg/s (plus ``gyro_bias``);
* pitch x3 integrated from that rate over the measured tick interval, from the
  true initial pitch (``pitch: exact`` uses the exact pitch instead);
* the encoders measure the wheel relative to the body, x1 - x3, rounded to
  ``quantisation.encoder`` deg; x1 = encoder + pitch estimate;
* x2 = the motors' tacho speed (x2 - x4, rounded to ``quantisation.speed``
  deg/s, as ev3dev's ``speed``) + the gyro rate; or (``wheel_rate:
  difference``) the difference of x1 over the last ``wheel_rate_window``
  ticks over their time; or the true rate (``exact``);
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
from pathlib import Path

import numpy as np
from numba import njit

from ..analysis.lut import check_table, linear_gain, lookup_bilinear, lookup_nearest
from ..analysis.lut import table_from_problem
from ..control import care as care_mod
from ..control import discrete
from ..io.implementation import ImplementationSpec
from ..io.lut import LookupTable, LutError
from ..io.lut import read as read_table
from ..io.scenario import ScenarioError
from ..io.timing import TimingProfile, TimingProfileError, load_profile
from ..models import registry
from ..models.kinds import LAWS
from . import codes as C
from .engine import (CONTROLLER_FAILURE, DIVERGED, NOT_SETTLED, STABILISED, SimResult,
                     Verdict, _metrics_dict)
from .kernel import _update_metrics, plant_sdc, step_plant
from .problem import Problem

MODE_FIXED = 0  # LQR: the fixed gain
MODE_TABLE = 1  # gains from a lookup table
MODE_EXACT = 2  # frozen-model CARE solved at every tick
MODE_EXACT_DISCRETE = 3  # the DARE of the frozen model's zero-order hold, every tick
ST_NEED_DARE = 101  # the kernel asks the driver for a tick's discrete gain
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
def _measure(x, xm, cst, hist, i, dt, q_gyro, q_enc, q_speed, bias, pitch_true, rate_mode):
    """What the controller reads at tick step i (EV3 sensors), into xm; see module doc."""
    first = cst[CS_NTICK] == 0
    T = (i - cst[CS_LAST]) * dt
    rate = _quant(x[3] + bias, q_gyro)
    if pitch_true:
        pitch = x[2]
    elif first:
        pitch = x[2]
    else:
        pitch = cst[CS_PITCH] + rate * T  # the robot integrates its gyro
    theta = _quant(x[0] - x[2], q_enc) + pitch  # encoder: wheel relative to the body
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
    if rate_mode == RATE_SPEED:  # tacho speed: the wheel relative to the body
        dtheta = _quant(x[1] - x[3], q_speed) + rate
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


@njit(cache=True)
def run_sampled(plant, cp, cd, form, switch, mode, Kfix, Q, Rinv,
                tab, lo3, st3, lo4, st4, bilinear, k5,
                sat, vmax, vbatt, q_gyro, q_enc, q_duty, q_speed, bias, pitch_true, rate_mode,
                dt, n_steps, integ, trap_x5, clamp, ticks, delay_steps,
                x, cst, hist, xm, K, u_cmd, u_hold, u_next, trk, tol, maxit, Abuf, Bbuf,
                rec_every, t_rec, X_rec, Uc_rec, Ua_rec, K_rec, Y_rec,
                metrics, i_win, pitch_tol, rate_tol, bound, stop_early, i0):
    """Advance the sampled closed loop from step i0; returns (step, status code)."""
    n = x.shape[0]
    m = K.shape[0]
    A = np.zeros((n, n))
    B = np.zeros((n, m))
    G = np.zeros((n, n))
    gk = np.zeros(tab.shape[2])
    xn = np.zeros(n)
    work = np.zeros((5, n))
    for i in range(i0, n_steps + 1):
        if i == int(cst[CS_NEXT]):
            if cst[CS_PENDING] == 0.0:
                _measure(x, xm, cst, hist, i, dt, q_gyro, q_enc, q_speed, bias, pitch_true,
                         rate_mode)
                cst[CS_PENDING] = 1.0
            if mode == MODE_FIXED:
                K[:, :] = Kfix
            elif mode == MODE_TABLE:
                _table_gain(tab, lo3, st3, lo4, st4, bilinear, k5, xm, gk, K)
            elif mode == MODE_EXACT_DISCRETE:
                if cst[CS_KREADY] == 0.0:  # the driver solves this tick's DARE into K
                    plant_sdc(plant, xm[2], xm[3], cd, form, switch, Abuf, Bbuf)
                    return i, ST_NEED_DARE
                cst[CS_KREADY] = 0.0
            else:
                plant_sdc(plant, xm[2], xm[3], cd, form, switch, A, B)
                care_mod.gram(B, Rinv, G)
                if care_mod.track(A, G, Q, trk, tol, maxit) != care_mod.OK:
                    Abuf[:, :] = A
                    Bbuf[:, :] = B
                    return i, C.ST_NEED_CARE
                care_mod.gain(Rinv, B, trk[care_mod.T_P], K)
            cst[CS_PENDING] = 0.0
            for a in range(m):
                s = 0.0
                for j in range(n):
                    s += K[a, j] * xm[j]
                v = -s
                u_cmd[a] = v
                if sat == C.SAT_HARD:  # eq. 5.10
                    v = min(max(v, -vmax), vmax)
                if vbatt > 0.0:  # duty cycle in % of the battery, clamped to +-100
                    d = min(max(_quant(100.0 * v / vbatt, q_duty), -100.0), 100.0)
                    v = d * vbatt / 100.0
                u_next[a] = v
            if delay_steps == 0:
                u_hold[:] = u_next
            else:
                cst[CS_APPLY] = i + delay_steps
            k = int(cst[CS_NTICK])
            cst[CS_LAST] = i
            cst[CS_NEXT] = i + ticks[min(k, ticks.shape[0] - 1)]
            cst[CS_NTICK] = k + 1
        if delay_steps > 0 and i == int(cst[CS_APPLY]):
            u_hold[:] = u_next
        if i % rec_every == 0:
            r = i // rec_every
            if r < t_rec.shape[0]:
                t_rec[r] = i * dt
                X_rec[r, :] = x
                Uc_rec[r, :] = u_cmd
                Ua_rec[r, :] = u_hold
                K_rec[r, :, :] = K
                Y_rec[r, :] = xm[:4]
        _update_metrics(metrics, i, x, u_cmd, u_hold, i_win, pitch_tol, rate_tol)
        if stop_early and i >= i_win and (abs(x[2]) >= pitch_tol or abs(x[3]) >= rate_tol):
            return i, C.ST_UNSETTLED
        if i == n_steps:
            break
        step_plant(plant, x, u_hold, cp, dt, integ, trap_x5, clamp, work, xn)
        ok = True
        for j in range(n):
            v = xn[j]
            if not (abs(v) <= bound):
                ok = False
            x[j] = v
        if not ok:
            metrics[C.MET_DIVERGED_STEP] = i + 1
            return i + 1, C.ST_DIVERGED
    return n_steps, C.ST_DONE


# ------------------------------------------------------------------ the Python driver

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


def simulate_sampled(problem: Problem, impl: ImplementationSpec, table: LookupTable | None,
                     *, record: bool = True, stop_early: bool = False,
                     ticks: np.ndarray | None = None) -> SimResult:
    """Simulate the sampled controller; ``table=None`` means fixed (LQR) or exact gains;
    ``ticks``: plant steps between the controller's ticks (e.g. a run log's), instead of
    the period and jitter of ``impl``."""
    p = problem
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
    if LAWS[p.controller].fixed_gain and table is None:
        mode = MODE_FIXED
    elif LAWS[p.controller].sdre or table is not None:
        mode = MODE_TABLE if table is not None else MODE_EXACT
        if mode == MODE_EXACT and p.design == "discrete":
            mode = MODE_EXACT_DISCRETE
    else:
        raise ScenarioError(f"controller kind {p.controller!r} is not supported in the "
                            "implementation mode", field="controller.kind")
    n, m = p.n_states, p.n_inputs
    n_steps = p.n_steps
    crit = p.criterion
    rec_every = max(1, int(p.record_every))
    n_rec = (n_steps // rec_every + 1) if record else 0
    t_rec, X_rec = np.zeros(n_rec), np.zeros((n_rec, n))
    Uc_rec, Ua_rec, K_rec = np.zeros((n_rec, m)), np.zeros((n_rec, m)), np.zeros((n_rec, m, n))
    Y_rec = np.zeros((n_rec, 4))  # x1..x4 as the controller measured them at its last tick
    rec_k = rec_every if record else n_steps + 1
    if table is not None:
        tab = np.ascontiguousarray(table.gains, dtype=float)
        lo3, _, st3 = table.axis("x3")
        lo4, _, st4 = table.axis("x4")
        k5 = table.K5 if table.K5 is not None else float(linear_gain(p)[0, 4])
    else:
        tab, lo3, st3, lo4, st4, k5 = np.zeros((1, 1, 4)), 0.0, 1.0, 0.0, 1.0, 0.0
    q = impl.quantisation
    profile = timing_profile(impl)
    if profile is not None and not profile.period_check(impl.period).runs:
        raise ScenarioError(profile.period_check(impl.period).describe(),
                            field="implementation.period")
    ticks = (tick_steps(impl, p.dt, n_steps, profile) if ticks is None
             else np.maximum(1, np.asarray(ticks, dtype=np.int64)))
    if impl.delay is not None:
        delay = _steps(impl.delay, p.dt, "delay")
    else:  # the profile's computation delay, on the plant's step grid
        delay = int(round(profile.actuation_delay_s() / p.dt)) if profile is not None else 0
    x = p.x0.astype(float).copy()
    cst = np.zeros(N_CST)
    cst[CS_APPLY] = -1
    hist = np.zeros((2, impl.wheel_rate_window))  # measured x1 and step of recent ticks
    xm, K = np.zeros(n), np.zeros((m, n))
    u_cmd, u_hold, u_next = np.zeros(m), np.zeros(m), np.zeros(m)
    Q = np.ascontiguousarray(p.Q, dtype=float)
    trk = care_mod.new_tracker(n, Q)
    Abuf, Bbuf = np.zeros((n, n)), np.zeros((n, m))
    met = np.zeros(C.N_METRICS)
    met[C.MET_LAST_UNSETTLED] = -1
    i_win = int(math.ceil((p.duration - crit.window) / p.dt - 1e-9))
    Rinv = np.linalg.inv(np.atleast_2d(p.R))
    pitch_tol, rate_tol = math.radians(crit.pitch_tol_deg), math.radians(crit.rate_tol_deg_s)
    i, verdict = 0, None
    while True:
        i, status = run_sampled(
            C.PLANT_TWR, p.plant_const, p.design_const, p.plant.forms[p.form],
            math.radians(p.switch_deg), mode, np.ascontiguousarray(p.K, float), Q, Rinv,
            tab, lo3, st3 or 1.0, lo4, st4 or 1.0, impl.lookup == "bilinear", float(k5),
            C.SAT_HARD if p.saturation == "hard" else C.SAT_NONE, float(p.vmax),
            float(impl.battery or 0.0), math.radians(q.gyro), math.radians(q.encoder),
            float(q.duty), math.radians(q.speed), math.radians(impl.gyro_bias),
            impl.pitch == "exact", _RATE[impl.wheel_rate], float(p.dt), n_steps,
            C.INTEG_EULER if p.integrator == "euler" else C.INTEG_RK4,
            bool(p.conventions.thesis_integral), bool(p.conventions.clamp_pitch), ticks, delay,
            x, cst, hist, xm, K, u_cmd, u_hold, u_next, trk, float(p.care_tol), 8, Abuf, Bbuf,
            rec_k, t_rec, X_rec, Uc_rec, Ua_rec, K_rec, Y_rec, met, i_win, pitch_tol, rate_tol,
            float(crit.bound), stop_early, i)
        if status == C.ST_NEED_CARE:
            try:
                care_mod.place(trk, care_mod.care(Abuf, Bbuf, Q, np.atleast_2d(p.R)))
            except care_mod.CareError as exc:
                verdict = Verdict(CONTROLLER_FAILURE, i * p.dt,
                                  f"CARE has no stabilising solution: {exc}", x.tolist())
                break
            continue
        if status == ST_NEED_DARE:
            try:
                with np.errstate(all="ignore"):
                    Ad, Bd = discrete.zoh(Abuf, Bbuf, impl.period)
                K[:, :] = discrete.same_rows(discrete.dlqr(Ad, Bd, Q, p.R)[0])
            except (discrete.DareError, ValueError) as exc:
                verdict = Verdict(CONTROLLER_FAILURE, i * p.dt,
                                  f"DARE has no stabilising solution: {exc}", x.tolist())
                break
            cst[CS_KREADY] = 1.0
            continue
        break
    metrics = _metrics_dict(met, p.dt, p)
    metrics["controller_ticks"] = int(cst[CS_NTICK])
    verdict = verdict or _verdict(status, i, p, met, metrics)
    n_done = min(n_rec, i // rec_k + 1) if record else 0
    st = care_mod.stats(trk)
    stats = {"care_calls": st["calls"], "care_robust_solves": st["robust_solves"]}
    res = SimResult(p, t_rec[:n_done], X_rec[:n_done], Uc_rec[:n_done], Ua_rec[:n_done],
                    K_rec[:n_done], verdict, metrics, stats)
    res.y = Y_rec[:n_done]  # SimResult.y: the states as the controller saw them
    return res


def _verdict(status: int, i: int, p: Problem, met: np.ndarray, metrics: dict) -> Verdict:
    """The same judgement as the exact engine (MODEL_NOTES, "Judging stabilised")."""
    crit = p.criterion
    if status == C.ST_DIVERGED:
        return Verdict(DIVERGED, i * p.dt, f"a state left the bound {crit.bound:g} or became "
                       "non-finite")
    if status == C.ST_UNSETTLED:
        return Verdict(NOT_SETTLED, i * p.dt, "left the settling band inside the judged "
                       "window (stopped early)")
    if (met[C.MET_WIN_PITCH] < math.radians(crit.pitch_tol_deg)
            and met[C.MET_WIN_RATE] < math.radians(crit.rate_tol_deg_s)):
        return Verdict(STABILISED, metrics["settling_time_s"],
                       "inside the settling band over the judged window")
    return Verdict(NOT_SETTLED, p.duration,
                   f"over the last {crit.window:g} s |pitch| reached "
                   f"{metrics['final_window_peak_pitch_deg']:.3g} deg and |rate| "
                   f"{metrics['final_window_peak_rate_deg_s']:.3g} deg/s")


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
        return load_profile(impl.timing)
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
    path = _table_path(spec, source)
    if path.exists():
        spec = str(path.resolve())
    impl = impl.model_copy(update={"timing": spec})
    try:
        profile = load_profile(spec)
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


def _table_path(spec: str, source: str | None) -> Path:
    p = Path(spec).expanduser()
    if p.is_absolute() or p.exists() or source is None:
        return p
    beside = Path(source).parent / p
    return beside if beside.exists() else p


def resolve_table(scenario, problem: Problem, source: str | None = None) -> LookupTable | None:
    """The table a scenario's implementation uses (None: fixed LQR gain or exact gains)."""
    impl = scenario.implementation
    spec = impl.table.strip()
    grid = impl.grid.as_tuples()
    if spec == "exact" or (spec == "build" and LAWS[problem.controller].fixed_gain):
        return None
    try:
        if spec == "build":
            return table_from_problem(problem, *grid, name=scenario.name, lookup=impl.lookup,
                                      period_s=impl.period)
        path = _table_path(spec, source)
        table = read_table(path)
        check_table(table, problem, grid=grid, source=str(path))
        return table
    except LutError as exc:
        raise ScenarioError(str(exc), source=source, field="implementation.table") from None


def simulate_implementation(scenario, problem: Problem, source: str | None = None, *,
                            table: LookupTable | None = None, record: bool = True,
                            stop_early: bool = False) -> SimResult:
    """Simulate a scenario that has an ``implementation:`` section (the engine's entry)."""
    if scenario.implementation is None:
        raise ScenarioError("the scenario has no implementation: section", source=source,
                            field="implementation")
    if table is None:
        table = resolve_table(scenario, problem, source)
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


# ------------------------------------------------------------------ exact vs sampled

def compare_exact_sampled(path: str | Path, *, overrides=(), jobs: int | None = None) -> dict:
    """Maximum initial pitch of a scenario's exact simulation (its ``implementation:``
    set aside: exact gains, the plant's step) and of its implementation."""
    from ..analysis.sweep import max_angle
    from ..io.scenario import load
    from .setup import problem_from_scenario

    sc = load(path, list(overrides))
    problem = problem_from_scenario(sc, source=str(path))
    if problem.implementation is None:
        raise ScenarioError("the scenario has no implementation: section", source=str(path),
                            field="implementation")
    sw = sc.sweep
    kw = dict(lo=sw.lo, hi=sw.hi, tol=sw.tol, coarse_step=sw.coarse_step, jobs=jobs)
    # the exact side: the scenario without its implementation (continuous design, exact gains)
    exact_problem = problem_from_scenario(sc.model_copy(update={"implementation": None}),
                                          source=str(path))
    exact = max_angle(exact_problem, **kw)
    sampled = max_angle(problem, **kw)  # the engine runs the problem's implementation
    return {"scenario": sc.name, "exact_max_angle_deg": exact.max_angle_deg,
            "sampled_max_angle_deg": sampled.max_angle_deg,
            "drop_deg": (None if None in (exact.max_angle_deg, sampled.max_angle_deg)
                         else round(exact.max_angle_deg - sampled.max_angle_deg, 10)),
            "reference_deg": sc.reference.max_angle_deg, "reference": sc.reference.source,
            "period_s": sc.implementation.period, "sampled_note": sampled.note}
