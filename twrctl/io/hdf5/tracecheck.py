"""Checks on an HDF5 trace given to ``plot`` or ``--overlay``, before and after reading it.

A trace from another tool, a damaged or hand-edited one, or one far larger than
memory is refused with one line naming the file and the dataset or attribute:
unknown plant, missing ``time``, datasets that are not numbers, signals whose
length differs from ``time``'s, more than :data:`MAX_TRACE_BYTES` of signals,
or a stored scenario that is not a YAML mapping.
"""
from __future__ import annotations

from ..guard.messages import InputError, brief
from ..schema.yamlload import YamlError, parse

#: groups whose datasets are signals over the samples of /time
SIGNAL_GROUPS = ("states", "measured", "estimated", "inputs", "gains")
#: largest trace read (what `plot` loads into memory)
MAX_TRACE_BYTES = 1 << 30
#: sections of the stored scenario read as mappings (labels, line styles)
MAPPING_SECTIONS = ("plant", "controller", "saturation", "initial", "simulation")


class TraceError(InputError):
    """Not a usable twrctl trace; ``str()`` names the file and what is wrong."""


def _is_scale(ds) -> bool:
    """A dimension scale (``time`` in a group, the label datasets of io/hdf5/trace.py)."""
    return ds.attrs.get("CLASS") in (b"DIMENSION_SCALE", "DIMENSION_SCALE")


def check_file(h5, source: str) -> None:
    """Refuse an open ``h5py.File`` that is not a well-formed trace (reads no data)."""
    import h5py
    import numpy as np

    system = h5.attrs.get("system")
    if isinstance(system, bytes):
        system = system.decode("utf-8", "replace")
    from ...models import registry
    try:
        systems = registry.names()
    except registry.PlantError as exc:
        raise TraceError(f"{source}: {exc}") from None
    if system not in systems:
        raise TraceError(f"{source}: attribute 'system' is {brief(system, 60)}; expected one "
                         f"of {', '.join(systems)} (not a twrctl trace? a plant of a module "
                         f"that {registry.ENV} names?)")
    time = h5.get("time")
    if not isinstance(time, h5py.Dataset) or time.ndim != 1:
        raise TraceError(f"{source}: no 1-D dataset 'time' (not a twrctl trace?)")
    n = time.shape[0]
    datasets = [("time", time)]
    for g in SIGNAL_GROUPS:
        grp = h5.get(g)
        if grp is None:
            continue
        if not isinstance(grp, h5py.Group):
            raise TraceError(f"{source}: '{g}' is not a group of signals")
        # dimension scales are not signals: the time link and the column labels
        datasets += [(f"{g}/{k}", v) for k, v in grp.items()
                     if not (isinstance(v, h5py.Dataset) and _is_scale(v))]
    if not isinstance(h5.get("states"), h5py.Group) or not len(h5["states"]):
        raise TraceError(f"{source}: no group 'states' of signals (not a twrctl trace?)")
    total = 0
    for name, ds in datasets:
        if not isinstance(ds, h5py.Dataset):
            raise TraceError(f"{source}: '{name}' is not a dataset")
        if ds.dtype.kind not in "fiu":
            raise TraceError(f"{source}: dataset '{name}' holds {ds.dtype} values; expected "
                             "numbers")
        if ds.ndim == 0 or ds.shape[0] != n:
            got = "a scalar" if ds.ndim == 0 else f"{ds.shape[0]:,} samples"
            raise TraceError(f"{source}: dataset '{name}' has {got} but 'time' has {n:,}; "
                             "the signals must have one sample per time")
        total += int(np.prod(ds.shape, dtype=np.int64)) * 8
    if total > MAX_TRACE_BYTES:
        raise TraceError(f"{source}: its signals take {total / 2**20:,.0f} MiB, beyond the "
                         f"limit of {MAX_TRACE_BYTES / 2**20:,.0f} MiB for a trace to plot")


def check_map_file(path, source: str) -> None:
    """Refuse a map file (``controllability-map``'s HDF5) whose datasets are not numbers
    or would take more than :data:`MAX_TRACE_BYTES` to read."""
    import h5py
    import numpy as np

    total = 0
    bad: list[str] = []

    def visit(name, obj):
        nonlocal total
        if isinstance(obj, h5py.Dataset):
            if obj.dtype.kind not in "fiub":
                bad.append(f"{name} ({obj.dtype})")
            total += int(np.prod(obj.shape, dtype=np.int64)) * max(1, obj.dtype.itemsize)

    from .read import open_h5

    with open_h5(path, source) as h5:
        h5.visititems(visit)
    if bad:
        raise TraceError(f"{source}: dataset {bad[0]} does not hold numbers (not a twrctl map?)")
    if total > MAX_TRACE_BYTES:
        raise TraceError(f"{source}: its datasets take {total / 2**20:,.0f} MiB, beyond the "
                         f"limit of {MAX_TRACE_BYTES / 2**20:,.0f} MiB for a map to plot")


def stored_scenario(text, source: str) -> dict:
    """The scenario stored in a trace's attributes as a mapping (never executed, bounded
    like any YAML a user wrote)."""
    if isinstance(text, bytes):
        text = text.decode("utf-8", "replace")
    if not isinstance(text, str):
        raise TraceError(f"{source}: attribute 'scenario' is {type(text).__name__}, expected "
                         "YAML text")
    try:
        sc = parse(text)
    except YamlError as exc:
        raise TraceError(f"{source}: attribute 'scenario': {exc}") from None
    if not isinstance(sc, dict):
        raise TraceError(f"{source}: attribute 'scenario' is not a mapping of scenario "
                         f"fields (got {brief(sc, 60)})")
    for key in MAPPING_SECTIONS:
        if key in sc and sc[key] is not None and not isinstance(sc[key], dict):
            raise TraceError(f"{source}: attribute 'scenario': '{key}' is "
                             f"{brief(sc[key], 60)}, expected a mapping")
    name = sc.get("name")
    if name is not None and not isinstance(name, str):
        sc["name"] = str(name)
    return sc


def check_same_plant(traces: list[dict], paths) -> None:
    """Refuse traces of different plants (they cannot share axes)."""
    if len({tr["system"] for tr in traces}) > 1:
        which = ", ".join(f"{p} ({tr['system']})" for p, tr in zip(paths, traces))
        raise TraceError(f"traces of different plants cannot share axes: {which}")


def _sections(d: dict | None, keys=("plant", "design", "model")) -> dict:
    return {k: (d or {}).get(k) for k in keys}


def check_trace_matches(trace: dict, sc, path) -> None:
    """Refuse a trace of another plant or model form than the scenario ``sc`` (a map's:
    the trajectory drawn on a map must be of the system mapped)."""
    import json

    from ..schema.scenario import ScenarioError, resolved_dict, validate

    if trace["system"] != sc.plant.system:
        raise TraceError(f"{path}: the trace is of the {trace['system']} but the map is of the "
                         f"{sc.plant.system}; overlay a trace of the same plant")
    raw = trace.get("scenario")
    if not isinstance(raw, dict):
        raise TraceError(f"{path}: the trace has no scenario attribute, so its plant and "
                         "model cannot be checked against the map's")
    try:
        theirs = _sections(resolved_dict(validate(raw, source=str(path))))
    except ScenarioError:
        theirs = _sections(raw)  # written by another version: compare what is there
    ours = _sections(resolved_dict(sc))
    for key, what in (("model", "model form"), ("plant", "plant"), ("design", "design model")):
        if theirs[key] != ours[key] and theirs[key] is not None:
            raise TraceError(
                f"{path}: the trace's {what} differs from the map's ({key}: trace "
                f"{json.dumps(theirs[key])}, map {json.dumps(ours[key])}); "
                "map the trace's own scenario instead")
