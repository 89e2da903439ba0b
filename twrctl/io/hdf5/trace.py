"""HDF5 traces of a simulation (h5py): signals with units, the resolved scenario.

Layout (every dataset has ``units`` and ``description`` attributes)::

    /time                      (N,)        s, an HDF5 dimension scale
    /states/<name>             (N,)        the plant's states with their units (the plant
                                           registry, models/registry.py): rad, rad/s, rad s
                                           (TWR) / m, m/s (cart); soft_input_state (x6, V)
                                           with the soft constraint
    /measured/<name>, /estimated/<name>    the measured states as the controller saw them,
                                           and as the filter estimated them (if any)
    /inputs/commanded          (N, m)      V (TWR) or N (cart-pole), before saturation
    /inputs/applied            (N, m)      after saturation
    /inputs/input              (m,)        column labels (left_motor, right_motor | cart_force)
    /inputs/command            (1,)        soft constraint: the label of the one command w
                                           (dx6/dt, V/s), which differs from the m inputs
    /gains/K                   (N, m, n)   gain used at each sample (u = -K x)
    /gains/cond_P              (N,)        soft constraint: cond(P) of the CARE behind K
    /gains/held                (N,)        1 where the sample kept the last accepted gain
                                           (controller.on_solver_failure: hold; the
                                           counts are in the metrics: held_steps, ...)
    /gains/input, /gains/state (m,), (n,)  labels of K's rows and columns (gains/command
                                           with the soft constraint's single row)
    attrs: twrctl_version, scenario (YAML, all defaults filled in), scenario_json
           (the same as JSON, for MATLAB's jsondecode), verdict, verdict_time,
           metrics (JSON), created, time_units

Every group holds ``time`` (a hard link to ``/time``, no copy) and every signal
has it attached as the dimension scale of its first axis; the other axes carry
string label scales. So ``xarray.open_dataset(f, engine="h5netcdf",
group="states")`` gives each signal with ``time`` as its coordinate, and
MATLAB's ``h5read(f, '/states/pitch')`` / ``h5readatt(f, '/', 'scenario_json')``
read the same file. Traces written before the scales existed read back the same
way through :func:`read_trace`.

Datasets are chunked and gzip-compressed. The file is written atomically.
"""
from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from ... import __version__
from ...models import registry
from .common import attach, describe, h5_output, scenario_attrs, text_dataset
from ..guard.targets import check_input

def state_table(system: str, n: int | None = None):
    """(name, units, description) of each simulated state of a registered plant (with the
    soft constraint's x6 when ``n`` is one more than the plant's states)."""
    return [(st.name, st.unit, st.description) for st in registry.get(system).state_table(n)]


def input_units(system: str) -> str:
    return registry.get(system).input_unit


def input_labels(system: str, m: int) -> list[str]:
    labels = [i.name for i in registry.get(system).inputs]
    return labels if len(labels) == m else [f"u{k + 1}" for k in range(m)]


@dataclass
class TraceVar:
    """One signal of a trace group: the dataset ``group/name``, its dimensions (``time``,
    a label dimension of the group, or ``sample`` for an axis without a scale), data,
    ``units`` and ``description`` and any further attributes (``extra``)."""

    name: str
    dims: tuple[str, ...]
    data: np.ndarray
    units: str
    description: str
    extra: dict = field(default_factory=dict)


def trace_layout(result) -> dict[str, tuple[list[TraceVar], dict[str, tuple[list, str]]]]:
    """The groups of the trace of a :class:`~twrctl.sim.engine.SimResult` as data: group ->
    (its signals, its label dimensions: dim -> (labels, description)). The one description
    of the layout: :func:`write_trace` writes it, :class:`twrctl.api.Simulation` serves it."""
    system = result.problem.system
    plant = registry.get(system)
    iu = plant.input_unit
    table = state_table(system, result.x.shape[1])  # with the soft constraint's x6
    n_t = len(result.t)
    u, u_cmd = (a if a.ndim == 2 else a.reshape(n_t, -1)
                for a in (np.asarray(result.u), np.asarray(result.u_cmd)))
    m, m_cmd = u.shape[1], u_cmd.shape[1]
    soft = bool(getattr(result.problem, "is_soft", False)) and m_cmd != m
    cu = "V/s" if soft else iu  # the soft constraint commands w = dx6/dt
    layout = {"states": ([TraceVar(name, ("time",), result.x[:, j], units, desc)
                          for j, (name, units, desc) in enumerate(table)], {})}
    for attr, group, what in (("y", "measured", "as the controller saw it (sensor "
                                               "models applied)"),
                              ("xhat", "estimated", "estimated by the filter")):
        arr = getattr(result, attr, None)
        if arr is not None:
            layout[group] = ([TraceVar(name, ("time",), arr[:, j], units, f"{desc}, {what}")
                              for j, (name, units, desc)
                              in enumerate(state_table(system)[:plant.measured])], {})
    labels = {"input": (input_labels(system, m), "input of each column")}
    cmd_dim = "input" if m_cmd == m else "command"
    if cmd_dim == "command":
        labels["command"] = (["w"] if soft else [f"c{k + 1}" for k in range(m_cmd)],
                             "controller output of each column" + (
                                 " (w = dx6/dt, the soft constraint's input)" if soft else ""))
    layout["inputs"] = ([
        TraceVar("commanded", ("time", cmd_dim), u_cmd, cu,
                 "controller output before saturation, one column per output"
                 + (" (w = dx6/dt; the motors get phi(x6))" if soft else "")),
        TraceVar("applied", ("time", "input"), u, iu, "input applied to the plant")], labels)
    K = np.asarray(result.K)
    rows = K.shape[1] if K.ndim == 3 else m
    n_k = K.shape[-1]
    labels = ({"input": (input_labels(system, m), "input of each row of K")} if rows == m
              else {"command": (["w"] if soft else [f"c{k + 1}" for k in range(rows)],
                                "controller output of each row of K")})
    labels["state"] = ([n for n, _, _ in table][:n_k], "state of each column of K")
    gains = [TraceVar("K", ("time", "input" if rows == m else "command", "state"), K,
                      f"{cu} per state unit", "feedback gain used at each sample, u = -K x",
                      {"units_by_state": [f"{cu}/({un})" for _, un, _ in table][:n_k]})]
    if getattr(result, "cond_P", None) is not None:
        gains.append(TraceVar("cond_P", ("time",), result.cond_P, "1",
                              "cond(P) = lambda_max / lambda_min of the soft constraint's "
                              "CARE solution at each sample (NaN: not resolved in double "
                              "precision)"))
    if getattr(result, "held", None) is not None:
        gains.append(TraceVar("held", ("time",), np.asarray(result.held, np.uint8), "1",
                              "1 where the gain at the sample was the last accepted one, "
                              "held because no solver's CARE solution was accepted "
                              "(controller.on_solver_failure: hold)"))
    layout["gains"] = (gains, labels)
    its = getattr(result, "iterates", None)
    if its is not None:
        conv = [np.nan if c is None else c for c in result.metrics["convergence"]]
        layout["iterations"] = ([
            TraceVar("trajectories", ("iteration", "time" if its.shape[1] == n_t else "sample",
                                      "state"), its,
                     ", ".join(un for _, un, _ in table[:its.shape[2]]),
                     "every iterate of the iteration scheme at the recorded samples "
                     "(iteration, sample, state)"),
            TraceVar("convergence", ("iteration",), np.asarray(conv, float),
                     "mixed (max norm)", "max over time and states of |x^k - x^(k-1)|")],
            {"iteration": (np.arange(1, its.shape[0] + 1),
                           "iterate number k of the iteration scheme"),
             "state": ([n for n, _, _ in table][:its.shape[2]], "state of each column")})
    return layout


def _labels(group, name: str, labels, description: str):
    """A dimension scale ``group/name`` (column labels of a multi-column signal: strings,
    or numbers such as the iterate numbers)."""
    if isinstance(labels, np.ndarray) and labels.dtype.kind in "iuf":
        ds = group.create_dataset(name, data=labels)
    else:
        ds = text_dataset(group, name, labels)
    ds.make_scale(name)
    return describe(ds, "1", description)


def _group(h5, name: str, time):
    """A signal group holding ``time`` as a hard link to the root's scale."""
    g = h5.create_group(name)
    g["time"] = time
    return g


def _dataset(group, name, data, units, description, dims=None):
    data = np.asarray(data)
    chunks = None
    if data.size:
        chunks = (min(len(data), 16384),) + data.shape[1:]
    ds = group.create_dataset(name, data=data, chunks=chunks,
                              compression="gzip" if data.size else None,
                              compression_opts=4 if data.size else None,
                              shuffle=bool(data.size))
    describe(ds, units, description)
    ds.attrs["long_name"] = description.split(",")[0]  # xarray's (CF) plot label
    if dims is not None:
        attach(ds, *dims)
    return ds


def write_trace(path: str | Path, result, scenario: dict | None = None,
                extra: dict | None = None) -> Path:
    """Write a :class:`~twrctl.sim.engine.SimResult` to ``path`` atomically (the groups of
    :func:`trace_layout`)."""
    path = Path(path)
    system = result.problem.system
    with h5_output(path) as h5:
        h5.attrs["twrctl_version"] = __version__
        h5.attrs["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat()
        h5.attrs["system"] = system
        h5.attrs["verdict"] = str(result.verdict.outcome)
        h5.attrs["verdict_time"] = (np.nan if result.verdict.time is None
                                    else float(result.verdict.time))
        h5.attrs["verdict_reason"] = result.verdict.reason
        h5.attrs["metrics"] = json.dumps(result.metrics)
        h5.attrs["solver_stats"] = json.dumps(result.solver_stats)
        if scenario is not None:
            for k, v in scenario_attrs(scenario).items():
                h5.attrs[k] = v
        h5.attrs["time_units"] = "s"
        for k, v in (extra or {}).items():
            h5.attrs[k] = v
        time = _dataset(h5, "time", result.t, "s", "simulation time of each sample")
        time.make_scale("time")
        for name, (signals, labels) in trace_layout(result).items():
            g = _group(h5, name, time)
            scales = {"time": time, "sample": None}
            for dim, (labs, desc) in labels.items():
                scales[dim] = _labels(g, dim, labs, desc)
            for v in signals:
                ds = _dataset(g, v.name, v.data, v.units, v.description,
                              dims=tuple(scales[d] for d in v.dims))
                for k, val in v.extra.items():
                    ds.attrs[k] = val
    return path


def read_trace(path: str | Path) -> dict:
    """Read a trace back as plain arrays (``time``, ``x``, ``u``, ``u_cmd``, ``K``, attrs,
    ``path``). Every way a file can fail (missing, not HDF5, not a trace, damaged) is an
    InputError naming the file (:class:`twrctl.io.hdf5.tracecheck.TraceError` for the last three)."""
    from ..guard.messages import InputError
    from .tracecheck import TraceError

    check_input(path, "trace (HDF5)")
    try:
        tr = _read(path)
    except InputError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise TraceError(f"{path}: not a twrctl HDF5 trace ({type(exc).__name__}: "
                         f"{exc})") from None
    tr.setdefault("path", str(path))
    return tr


def _read(path) -> dict:
    from .tracecheck import TraceError, check_file, stored_scenario

    from .read import check_links

    try:
        h5 = h5py.File(path, "r")
    except OSError:
        raise TraceError(f"{path}: not an HDF5 file (damaged, or not written by twrctl)") from None
    with h5:
        check_links(h5, str(path))
        check_file(h5, str(path))
        system = str(h5.attrs["system"])
        plant = registry.get(system)
        names = [n for n, _, _ in state_table(system, plant.n_states + 1)
                 if n in h5["states"]]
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
                out[group] = np.column_stack([h5[group][n][()]
                                              for n in names[:plant.measured]])
        if "scenario" in h5.attrs:
            out["scenario"] = stored_scenario(h5.attrs["scenario"], str(path))
    return out
