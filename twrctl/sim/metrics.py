"""The summary of a run: its metrics' names and units, from the loop's record or from a
trajectory computed outside the kernel (the iteration scheme), judged by :func:`.result.judge`.
"""
from __future__ import annotations

import math

import numpy as np

from ..models import registry
from . import codes as C
from .problem import Problem
from .result import judge


def metric_keys(system: str = "twr", soft: bool = False) -> dict[str, str]:
    """The unit-suffixed names of the peaks whose unit depends on the plant (its
    registry entry): ``position`` (wheel angle in rad, or cart position in m; None for a
    plant without one), ``u`` (applied input, V or N) and ``u_cmd`` (commanded input;
    with the soft constraint the command is w = dx6/dt in V/s)."""
    pl = registry.get(system)
    u = _suffix(pl.input_unit)
    pos = (None if pl.position is None
           else "peak_position_" + _suffix(pl.states[pl.position].unit))
    return {"position": pos, "u": f"peak_u_{u}",
            "u_cmd": "peak_u_cmd_" + (f"{u}_s" if soft else u)}


def _suffix(unit: str) -> str:
    return unit.replace("/", "_").replace(" ", "_")


def metric_names() -> list[str]:
    """Every key a simulation's ``metrics`` can have, over all plants."""
    keys = ["peak_pitch_deg", "peak_pitch_rate_deg_s", "settling_time_s",
            "final_window_peak_pitch_deg", "final_window_peak_rate_deg_s", "steps_run",
            "peak_x6_V", "controller_ticks", "iterations", "convergence"]
    for system in registry.names():
        for soft in ((False, True) if registry.get(system).has(registry.SOFT) else (False,)):
            keys += [k for k in metric_keys(system, soft).values() if k and k not in keys]
    return keys


def metric_units(name: str) -> str:
    """The unit a metric's name ends with (``peak_u_cmd_V_s`` -> ``V/s``)."""
    for suffix, unit in (("_deg_s", "deg/s"), ("_V_s", "V/s"), ("_deg", "deg"),
                         ("_rad", "rad"), ("_V", "V"), ("_N", "N"), ("_m", "m"),
                         ("_s", "s")):
        if name.endswith(suffix):
            return unit
    return "1"


def metrics_dict(met: np.ndarray, dt: float, p: Problem | None = None) -> dict:
    """The summary of a run as its keys name it (units in the names), from the loop's
    :data:`~.kernel.METRICS` record."""
    m = met[0]
    last = int(m["last_unsettled"])
    names = metric_keys(p.system if p else "twr", bool(p and p.is_soft))
    # a run that ended before the judged window has no peaks there (not zeros)
    window = p is None or m["last_step"] >= p.window_start
    out = {
        "peak_pitch_deg": math.degrees(m["peak_pitch"]),
        "peak_pitch_rate_deg_s": math.degrees(m["peak_rate"]),
        names["position"]: float(m["peak_pos"]),
        names["u_cmd"]: float(m["peak_ucmd"]),
        names["u"]: float(m["peak_uapp"]),
        "settling_time_s": (last + 1) * dt if last >= 0 else 0.0,
        "final_window_peak_pitch_deg": math.degrees(m["win_pitch"]) if window else math.nan,
        "final_window_peak_rate_deg_s": math.degrees(m["win_rate"]) if window else math.nan,
        "steps_run": int(m["last_step"]),
    }
    out.pop(None, None)  # a plant without a position
    return out


def held_metrics(met: np.ndarray, dt: float) -> dict:
    """The held steps of a run (on_solver_failure: hold: steps that kept the last accepted
    gain because no solver's answer was accepted): how many, the time of the first (None:
    none), the longest run of consecutive ones in steps and in seconds."""
    m = met[0]
    first = int(m["held_first"])
    return {"held_steps": int(m["held_steps"]),
            "first_held_s": first * dt if first >= 0 else None,
            "longest_hold_steps": int(m["held_longest"]),
            "longest_hold_s": float(m["held_longest"]) * dt}


def metrics_from_trace(p: Problem, t, x, u_cmd, u):
    """Metrics and verdict of a full-rate trajectory computed outside the kernel."""
    crit = p.criterion
    fin = np.all(np.isfinite(x), axis=1)
    xs = x[fin]
    pt, rt = math.radians(crit.pitch_tol_deg), math.radians(crit.rate_tol_deg_s)
    pl = p.plant
    pi, ri = pl.pitch, pl.rate
    unsettled = np.nonzero((np.abs(xs[:, pi]) >= pt) | (np.abs(xs[:, ri]) >= rt))[0]
    win = t[fin] >= p.duration - crit.window - 1e-12
    names = metric_keys(p.system, p.is_soft)
    metrics = {
        "peak_pitch_deg": math.degrees(np.abs(xs[:, pi]).max()),
        "peak_pitch_rate_deg_s": math.degrees(np.abs(xs[:, ri]).max()),
        names["position"]: float(np.abs(xs[:, pl.position or 0]).max()),
        names["u_cmd"]: float(np.nanmax(np.abs(u_cmd))),
        names["u"]: float(np.nanmax(np.abs(u))),
        "settling_time_s": float((unsettled[-1] + 1) * p.dt) if len(unsettled) else 0.0,
        "final_window_peak_pitch_deg": math.degrees(np.abs(xs[win, pi]).max()) if win.any()
        else float("nan"),
        "final_window_peak_rate_deg_s": math.degrees(np.abs(xs[win, ri]).max()) if win.any()
        else float("nan"),
        "steps_run": int(fin.sum()) - 1,
    }
    metrics.pop(None, None)
    window = ((np.abs(xs[win, pi]).max(), np.abs(xs[win, ri]).max()) if win.any() and fin.all()
              else (math.nan, math.nan))
    return metrics, judge(C.ST_DONE, metrics, crit, time_s=p.duration, duration_s=p.duration,
                          window_rad=window)
