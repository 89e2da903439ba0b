"""HDF5 traces of a simulation (h5py): signals with units, the resolved scenario.

Layout (every dataset has ``units`` and ``description`` attributes)::

    /time                      (N,)        s
    /states/<name>             (N,)        rad, rad/s, rad s (TWR) / m, m/s (cart);
                                           soft_input_state (x6, V) with the soft constraint
    /measured/<name>, /estimated/<name>    the first 4 states as the controller saw them,
                                           and as the filter estimated them (if any)
    /inputs/commanded          (N, m)      V (TWR) or N (cart-pole), before saturation
    /inputs/applied            (N, m)      after saturation
    /gains/K                   (N, m, n)   gain used at each sample (u = -K x)
    /gains/cond_P              (N,)        soft constraint: cond(P) of the CARE behind K
    attrs: twrctl_version, scenario (YAML, all defaults filled in), verdict,
           verdict_time, metrics (JSON), created

Datasets are chunked and gzip-compressed. The file is written atomically.
"""
from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path

import h5py
import numpy as np
import yaml

from .. import __version__
from .atomic import atomic_path
from .targets import check_input

TWR_STATES = [
    ("wheel_angle", "rad", "x1: mean wheel angle theta"),
    ("wheel_rate", "rad/s", "x2: mean wheel angular rate theta_dot"),
    ("pitch", "rad", "x3: body pitch psi (0 = upright)"),
    ("pitch_rate", "rad/s", "x4: body pitch rate psi_dot"),
    ("wheel_integral", "rad s", "x5: integral of the wheel angle"),
]
SOFT_STATE = ("soft_input_state", "V",
              "x6: the soft constraint's input state; the applied voltage is phi(x6)")
CARTPOLE_STATES = [
    ("cart_position", "m", "x1: cart position"),
    ("cart_velocity", "m/s", "x2: cart velocity"),
    ("pitch", "rad", "x3: pendulum angle from the upright"),
    ("pitch_rate", "rad/s", "x4: pendulum angular rate"),
]


def state_table(system: str, n: int | None = None):
    """(name, units, description) of each simulated state (6 with the soft constraint)."""
    table = TWR_STATES if system == "twr" else CARTPOLE_STATES
    if system == "twr" and n == 6:
        table = TWR_STATES + [SOFT_STATE]
    return table


def input_units(system: str) -> str:
    return "V" if system == "twr" else "N"


def _dataset(group, name, data, units, description):
    data = np.asarray(data)
    chunks = None
    if data.size:
        chunks = (min(len(data), 16384),) + data.shape[1:]
    ds = group.create_dataset(name, data=data, chunks=chunks,
                              compression="gzip" if data.size else None,
                              compression_opts=4 if data.size else None,
                              shuffle=bool(data.size))
    ds.attrs["units"] = units
    ds.attrs["description"] = description
    return ds


def write_trace(path: str | Path, result, scenario: dict | None = None,
                extra: dict | None = None) -> Path:
    """Write a :class:`~twrctl.sim.engine.SimResult` to ``path`` atomically."""
    path = Path(path)
    system = result.problem.system
    iu = input_units(system)
    with atomic_path(path, suffix=".h5.tmp") as tmp:
        with h5py.File(tmp, "w") as h5:
            h5.attrs["twrctl_version"] = __version__
            h5.attrs["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat()
            h5.attrs["system"] = system
            h5.attrs["verdict"] = result.verdict.outcome
            h5.attrs["verdict_time"] = (np.nan if result.verdict.time is None
                                        else float(result.verdict.time))
            h5.attrs["verdict_reason"] = result.verdict.reason
            h5.attrs["metrics"] = json.dumps(result.metrics)
            h5.attrs["solver_stats"] = json.dumps(result.solver_stats)
            if scenario is not None:
                h5.attrs["scenario"] = yaml.safe_dump(scenario, sort_keys=False)
            for k, v in (extra or {}).items():
                h5.attrs[k] = v
            _dataset(h5, "time", result.t, "s", "simulation time of each sample")
            g = h5.create_group("states")
            for j, (name, units, desc) in enumerate(state_table(system, result.x.shape[1])):
                _dataset(g, name, result.x[:, j], units, desc)
            for attr, group, what in (("y", "measured", "as the controller saw it (sensor "
                                                       "models applied)"),
                                      ("xhat", "estimated", "estimated by the filter")):
                arr = getattr(result, attr, None)
                if arr is None:
                    continue
                g2 = h5.create_group(group)
                for j, (name, units, desc) in enumerate(state_table(system)[:4]):
                    _dataset(g2, name, arr[:, j], units, f"{desc}, {what}")
            its = getattr(result, "iterates", None)
            if its is not None:
                g3 = h5.create_group("iterations")
                _dataset(g3, "trajectories", its, "m, m/s, rad, rad/s",
                         "every iterate of the iteration scheme at the recorded samples "
                         "(iteration, sample, state)")
                conv = [np.nan if c is None else c for c in result.metrics["convergence"]]
                _dataset(g3, "convergence", np.asarray(conv, float), "mixed (max norm)",
                         "max over time and states of |x^k - x^(k-1)|")
            g = h5.create_group("inputs")
            _dataset(g, "commanded", result.u_cmd, iu,
                     "controller output before saturation, one column per input")
            _dataset(g, "applied", result.u, iu, "input applied to the plant")
            g = h5.create_group("gains")
            _dataset(g, "K", result.K, f"{iu} per state unit",
                     "feedback gain used at each sample, u = -K x")
            if getattr(result, "cond_P", None) is not None:
                _dataset(g, "cond_P", result.cond_P, "1",
                         "cond(P) = lambda_max / lambda_min of the soft constraint's CARE "
                         "solution at each sample (NaN: not resolved in double precision)")
    return path


def read_trace(path: str | Path) -> dict:
    """Read a trace back as plain arrays (``time``, ``x``, ``u``, ``u_cmd``, ``K``, attrs)."""
    from .tracecheck import TraceError, check_file, stored_scenario

    check_input(path, "trace (HDF5)")
    try:
        h5 = h5py.File(path, "r")
    except OSError:
        raise TraceError(f"{path}: not an HDF5 file (damaged, or not written by twrctl)") from None
    with h5:
        check_file(h5, str(path))
        system = str(h5.attrs["system"])
        names = [n for n, _, _ in state_table(system, 6) if n in h5["states"]]
        need = [f"states/{n}" for n, _, _ in state_table(system)] + [
            "inputs/commanded", "inputs/applied", "gains/K"]
        missing = [n for n in need if n not in h5]
        if missing:
            raise TraceError(f"{path}: no {missing[0]} signal (a trace of the {system} has "
                             f"{', '.join(need)})")
        for name, ndim in (("inputs/commanded", 2), ("inputs/applied", 2), ("gains/K", 3)):
            if h5[name].ndim != ndim:
                axes = "sample, input, state" if ndim == 3 else "sample, input"
                raise TraceError(f"{path}: dataset '{name}' has {h5[name].ndim} dimensions, "
                                 f"expected {ndim} ({axes})")
        out = {
            "system": system,
            "time": h5["time"][()],
            "x": np.column_stack([h5["states"][n][()] for n in names]),
            "u_cmd": h5["inputs/commanded"][()],
            "u": h5["inputs/applied"][()],
            "K": h5["gains/K"][()],
            "attrs": {k: h5.attrs[k] for k in h5.attrs},
        }
        for group in ("measured", "estimated"):
            if group in h5:
                out[group] = np.column_stack([h5[group][n][()] for n in names[:4]])
        if "scenario" in h5.attrs:
            out["scenario"] = stored_scenario(h5.attrs["scenario"], str(path))
    return out
