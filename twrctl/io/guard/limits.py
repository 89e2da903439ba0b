"""Resource limits decided before any work starts: one rule per resource.

Each limit protects memory (or an unbounded run) with a clear default and one
override, ``--force``, for the rare user who means it (as ``study`` already
did for its cell count). Every check returns nothing or raises
:class:`LimitError` naming the field or option, the size asked for and the
limit.

=====================  =====================================================
resource               default limit
=====================  =====================================================
simulation steps       10,000,000 per run (100x the thesis's 10 s at 0.1 ms)
local worker processes 4 per core (no override: a pool forks them all at once)
run memory             1 GiB per run (recorded trace and per-step arrays)
sweep                  2,000 simulations, 1,000,000 points on the tol grid
lookup-table grid      250,000 cells (the thesis's table: 8,910)
map / region grids     4,000,000 cells (maps), 10,000 (regions, ``roa``)
=====================  =====================================================
"""
from __future__ import annotations

import math
from typing import Any

from .messages import InputError, brief

MAX_STEPS = 10_000_000
MAX_RUN_BYTES = 1 << 30
MAX_SWEEP_RUNS = 2_000
MAX_SWEEP_POINTS = 1_000_000
MAX_TABLE_CELLS = 250_000
MAX_MAP_CELLS = 4_000_000

FORCE = "pass --force to run it anyway"


class LimitError(InputError):
    """A request beyond a resource limit, or a bound that cannot be simulated."""


def finite(value: Any, name: str, unit: str = "") -> float:
    """``value`` as a finite float, else :class:`LimitError` naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        v = math.nan
    if isinstance(value, bool) or not math.isfinite(v):
        raise LimitError(f"{name}: expected a finite number{' of ' + unit if unit else ''}, "
                         f"got {brief(value)}")
    return v


# ------------------------------------------------------------------ one simulation

def _per_sample_bytes(nx: int, m: int) -> int:
    # time, states, commanded and applied input, gains, measured and estimated x1..x4
    return 8 * (1 + nx + 2 * m + m * nx + 8)


def run_cost(resolved: dict, record: bool = True) -> tuple[int, int]:
    """(steps, bytes) of one simulation of a resolved scenario (every default filled in):
    what the engine will allocate, estimated from the schema alone."""
    sim = resolved["simulation"]
    steps = int(round(float(sim["duration"]) / float(sim["dt"])))
    from ...models import registry
    plant = registry.get(resolved["plant"]["system"])
    nx = plant.n_states + (1 if resolved["saturation"]["kind"] == "soft" else 0)
    m = plant.n_inputs
    every = max(1, int(sim.get("record_every") or 1))
    ctrl = resolved["controller"]
    # the engine's sensor errors and time vector of every step (sim/engine.py), and per
    # noisy sensor its draws, mask and sum; the sampled loop has no per-step arrays
    noisy = sum(1 for s in resolved.get("sensors") or [] if (s or {}).get("noise"))
    per_step = 0 if resolved.get("implementation") else 40 + 40 * noisy
    total = steps
    from ...models.kinds import KINDS, LAWS
    if not LAWS[KINDS[ctrl["kind"]].law].engine:  # the iteration scheme's own loop
        it = ctrl.get("iteration") or {}
        n_iter = int(it.get("iterations", 40))
        per_step = 176 + (128 if it.get("variant") == "backward" else 0)
        total = steps * n_iter
        samples = steps // every + 1 if record else 0
        memory = steps * per_step + n_iter * samples * 32 + samples * 72
    else:
        samples = steps // every + 1 if record else 0
        memory = steps * per_step + samples * _per_sample_bytes(nx, m)
    return total, memory


def check_run(resolved: dict, *, record: bool = True, force: bool = False,
              source: str | None = None) -> None:
    """Refuse a simulation whose steps or memory exceed the limits (unless ``force``)."""
    if force:
        return
    pre = f"{source}: " if source else ""
    steps, memory = run_cost(resolved, record)
    sim = resolved["simulation"]
    if steps > MAX_STEPS:
        raise LimitError(f"{pre}simulation.duration / simulation.dt: {sim['duration']:g} s at "
                         f"dt = {sim['dt']:g} s is {steps:,} steps, beyond the limit of "
                         f"{MAX_STEPS:,}; shorten the run, raise dt, or {FORCE}")
    if memory > MAX_RUN_BYTES:
        what = "the recorded trace" if record else "the run's per-step arrays"
        hint = ("raise simulation.record_every, pass --no-trace, or " if record else "")
        raise LimitError(f"{pre}simulation: {what} would take {memory / 2**20:,.0f} MiB, "
                         f"beyond the limit of {MAX_RUN_BYTES / 2**20:,.0f} MiB; {hint}{FORCE}")
    impl = resolved.get("implementation")
    if impl and impl.get("table") == "build":
        g = impl["grid"]
        check_cells([_count(g["x3"]), _count(g["x4"])], "implementation.grid",
                    MAX_TABLE_CELLS, force=force, source=source)


def _count(ax: dict) -> int:
    return int(round((ax["hi"] - ax["lo"]) / ax["step"])) + 1


# ------------------------------------------------------------------ grids

def check_cells(sizes: list[int], what: str, limit: int, *, force: bool = False,
                source: str | None = None, overridable: bool = True) -> int:
    """The product of ``sizes``, refused beyond ``limit`` unless ``force``."""
    n = math.prod(int(s) for s in sizes)
    if n > limit and not force:
        pre = f"{source}: " if source else ""
        raise LimitError(f"{pre}{what}: {' x '.join(f'{s:,}' for s in sizes)} = {n:,} cells "
                         f"is beyond the limit of {limit:,}; use a coarser grid"
                         + (f" or {FORCE}" if overridable else ""))
    return n


# ------------------------------------------------------------------ processes

def max_jobs() -> int:
    """Most local worker processes: 4 per core (a pool forks all of them at once)."""
    import os

    return 4 * (os.cpu_count() or 1)


def check_jobs(jobs: int | None, option: str = "--jobs") -> None:
    if jobs is None:
        return
    if jobs < 1:
        raise LimitError(f"{option} must be >= 1, got {jobs}")
    if jobs > max_jobs():
        raise LimitError(f"{option} {jobs}: more worker processes than 4 per core "
                         f"({max_jobs()} on this machine)")


# ------------------------------------------------------------------ sweeps

def check_sweep(lo: Any, hi: Any, tol: Any, coarse_step: Any, *, force: bool = False,
                names: tuple[str, str, str, str] = ("--lo", "--hi", "--tol", "--coarse-step"),
                source: str | None = None) -> tuple[float, float, float, float]:
    """A maximum-angle search's bounds, checked: finite, within [-90, 90] deg, lo < hi,
    0 < tol < hi - lo, coarse_step >= tol, and at most :data:`MAX_SWEEP_RUNS` runs
    and :data:`MAX_SWEEP_POINTS` grid points (unless ``force``)."""
    pre = f"{source}: " if source else ""
    n_lo, n_hi, n_tol, n_cs = names
    vals = []
    for v, n in zip((lo, hi, tol, coarse_step), names):
        try:
            vals.append(finite(v, n, "degrees"))
        except LimitError as exc:
            raise LimitError(pre + str(exc)) from None
    lo, hi, tol, cs = vals
    for v, n in ((lo, n_lo), (hi, n_hi)):
        if not -90 <= v <= 90:
            raise LimitError(f"{pre}{n}: the initial pitch must lie within [-90, 90] deg, "
                             f"got {v:g}")
    if not lo < hi:
        raise LimitError(f"{pre}{n_lo}: lo ({lo:g}) must be below {n_hi} ({hi:g})")
    if not 0 < tol < hi - lo:
        raise LimitError(f"{pre}{n_tol}: must be > 0 and below hi - lo = {hi - lo:g} deg, "
                         f"got {tol:g}")
    if not cs > 0:
        raise LimitError(f"{pre}{n_cs}: must be > 0 deg, got {cs:g}")
    if cs < tol:
        raise LimitError(f"{pre}{n_cs}: must be at least the resolution {n_tol} = {tol:g} "
                         f"deg, got {cs:g}")
    points = (hi - lo) / tol
    runs = math.ceil((hi - lo) / cs) + 1 + math.ceil(math.log2(max(2.0, cs / tol)))
    if not force:
        if points > MAX_SWEEP_POINTS:
            raise LimitError(f"{pre}{n_tol}: {tol:g} deg over {lo:g}..{hi:g} is {points:,.0f} "
                             f"grid points, beyond the limit of {MAX_SWEEP_POINTS:,}; "
                             f"{FORCE}")
        if runs > MAX_SWEEP_RUNS:
            raise LimitError(f"{pre}{n_cs}: {cs:g} deg over {lo:g}..{hi:g} needs about "
                             f"{runs:,} simulations, beyond the limit of {MAX_SWEEP_RUNS:,}; "
                             f"{FORCE}")
    return lo, hi, tol, cs
