"""The JSON contract of every command's ``--json`` output (one pydantic model each).

Every document is one JSON object on stdout with ``schema_version`` (an integer,
raised on any incompatible change: a key removed, renamed or given another
meaning or unit; added keys do not raise it) and ``command``. Rules:

- every numeric key names its unit as a suffix (``_deg``, ``_deg_s``, ``_rad``,
  ``_s``, ``_V``, ``_N``, ``_m``, ``_V_s``, ``_bytes``, ``_pct``, ``_si`` for a
  matrix or gain in SI units of the states listed beside it); counts, ranks,
  fractions and condition numbers are dimensionless and carry none; a study's
  ``value``/``reference``/``difference`` are in the document's ``value_units``;
- grids are ``{lo, hi, step}`` in the unit of their key (``x3_deg``,
  ``x4_deg_s``, ``pitch_deg`` ...), as in twrctl's table files;
- non-finite numbers are ``null`` (JSON has no NaN);
- paths of written files are strings: ``output`` the main product (``trace`` for
  ``simulate``, null with ``--no-trace``), ``figure`` the picture.

``twrctl schema [COMMAND]`` prints the JSON Schema; ``docs/guide/other-tools.md`` has the table
of keys (generated from these models by :func:`markdown_table`).
"""
from __future__ import annotations

import re
from typing import Any, Literal, Optional, Union

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..sim.result import Verdict
from ..tables.catalog import FORMATS
from .jsondoc import SCHEMA_VERSION, document, dumps, emit  # noqa: F401 - the writers

#: unit -> the suffix a key in that unit ends with
UNIT_SUFFIX = {"deg": "_deg", "deg/s": "_deg_s", "rad": "_rad", "s": "_s", "V": "_V",
               "N": "_N", "m": "_m", "V/s": "_V_s", "bytes": "_bytes", "%": "_pct",
               "SI": "_si", "V/(rad s)": "_V_per_rad_s", "1/s": "_per_s",
               "rad/s": "_rad_s", "ms": "_ms"}
DIMENSIONLESS = "1"
STUDY_UNIT = "value_units"  # the unit named by the document's value_units key


def F(unit: str | None = None, description: str = "", default: Any = ..., **kw):
    """A field with its unit (``None``: not a number) in the schema."""
    extra = {"unit": unit} if unit is not None else {}
    return Field(default, description=description, json_schema_extra=extra or None, **kw)


class _Doc(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Grid(_Doc):
    lo: float = F("key", "first value, in the unit of the grid's key")
    hi: float = F("key", "last value (inclusive)")
    step: float = F("key", "spacing (0 for a single value)")


class Head(_Doc):
    schema_version: Literal[1] = F(None, "version of this contract")
    command: str = F(None, "the twrctl command that wrote the document")


#: every :class:`~twrctl.sim.result.Verdict`, as the text the documents carry
Outcome = Literal[tuple(v.value for v in Verdict)]


# ------------------------------------------------------------------ simulate

#: the peaks of a registered plant whose units the built-in keys do not name
#: (``peak_u_N_m`` for a torque): allowed in ``simulate`` by this pattern
PLANT_PEAK = re.compile(r"^peak_(position|u_cmd|u)_[A-Za-z][A-Za-z0-9_]*$")


class Simulate(Head):
    model_config = ConfigDict(extra="allow")  # only keys of PLANT_PEAK (checked below)

    @model_validator(mode="after")
    def _plant_peaks(self) -> "Simulate":
        for k, v in (self.model_extra or {}).items():
            if not PLANT_PEAK.match(k):
                raise ValueError(f"{k}: unknown key (a plant's peaks are "
                                 "peak_position_<unit>, peak_u_<unit>, peak_u_cmd_<unit>)")
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise ValueError(f"{k}: expected a number, got {type(v).__name__}")
        return self

    command: Literal["simulate"]
    scenario: str = F(None, "scenario name")
    verdict: Outcome = F(None, "how the run ended")
    verdict_time_s: Optional[float] = F("s", "time the verdict was decided")
    reason: str = F(None, "why, in words")
    peak_pitch_deg: Optional[float] = F("deg", "largest |pitch|")
    peak_pitch_rate_deg_s: Optional[float] = F("deg/s", "largest |pitch rate|")
    peak_position_rad: Optional[float] = F("rad", "TWR: largest |wheel angle|", None)
    peak_position_m: Optional[float] = F("m", "cart-pole: largest |cart position|", None)
    peak_u_V: Optional[float] = F("V", "TWR: largest applied |voltage|", None)
    peak_u_N: Optional[float] = F("N", "cart-pole: largest applied |force|", None)
    peak_u_cmd_V: Optional[float] = F("V", "TWR: largest commanded |voltage| (before "
                                           "saturation)", None)
    peak_u_cmd_N: Optional[float] = F("N", "cart-pole: largest commanded |force|", None)
    peak_u_cmd_V_s: Optional[float] = F("V/s", "soft constraint: largest |w| = |dx6/dt|",
                                        None)
    peak_x6_V: Optional[float] = F("V", "soft constraint: largest |x6|", None)
    settling_time_s: Optional[float] = F("s", "last time outside the settling band")
    final_window_peak_pitch_deg: Optional[float] = F("deg", "largest |pitch| in the judged "
                                                            "window (null: the run ended "
                                                            "before it)")
    final_window_peak_rate_deg_s: Optional[float] = F("deg/s", "largest |pitch rate| in "
                                                               "the judged window (null: the "
                                                               "run ended before it)")
    steps_run: int = F(DIMENSIONLESS, "integration steps run")
    held_steps: Optional[int] = F(DIMENSIONLESS, "steps (sampled loop: ticks) that kept the "
                                                 "last accepted gain (controller."
                                                 "on_solver_failure: hold)", None)
    first_held_s: Optional[float] = F("s", "time of the first held step (null: none)", None)
    longest_hold_steps: Optional[int] = F(DIMENSIONLESS, "longest run of consecutive held "
                                                         "steps", None)
    longest_hold_s: Optional[float] = F("s", "its duration", None)
    controller_ticks: Optional[int] = F(DIMENSIONLESS, "sampled controller: periods run",
                                        None)
    iterations: Optional[int] = F(DIMENSIONLESS, "iteration scheme: iterates run", None)
    convergence: Optional[list[Optional[float]]] = F(
        DIMENSIONLESS, "iteration scheme: max |x^k - x^(k-1)| per iterate (max norm over "
                       "states of mixed units m, m/s, rad, rad/s)", None)
    solver: dict[str, float] = F(DIMENSIONLESS, "solver statistics: call counts and the "
                                                "largest cond(P) (lower bound)")
    trace: Optional[str] = F(None, "the HDF5 trace written (null with --no-trace)")


# ------------------------------------------------------------------ sweep-angle

class Trial(_Doc):
    angle_deg: float = F("deg", "initial pitch tried")
    outcome: Outcome = F(None, "its verdict")
    time_s: Optional[float] = F("s", "when the verdict was decided")
    phase: Literal["coarse", "bisect", "equilibrium"] = F(None, "search phase")


class SweepAngle(Head):
    command: Literal["sweep-angle"]
    scenario: str = F(None, "scenario name")
    max_angle_deg: Optional[float] = F("deg", "maximum stabilisable initial pitch (null: "
                                              "the lowest angle fails)")
    first_unstable_deg: Optional[float] = F("deg", "smallest angle above it that fails")
    lo_deg: float = F("deg", "search range, low end")
    hi_deg: float = F("deg", "search range, high end")
    tol_deg: float = F("deg", "resolution")
    monotone: bool = F(None, "no stabilised angle above a failure was seen")
    note: str = F(None, "remark on the search (islands ...)")
    trials: list[Trial] = F(None, "every tried angle, ascending")
    thesis_max_angle_deg: Optional[float] = F("deg", "the thesis's value", None)
    output: str = F(None, "JSON file of the tried angles (this document)")
    figure: Optional[str] = F(None, "picture of the tried angles", None)
    interrupted: Optional[bool] = F(None, "the file of a sweep stopped by Ctrl-C: the "
                                          "verdicts so far, no answer", None)


# ------------------------------------------------------------------ controllability-map

class MapTrajectory(_Doc):
    label: str = F(None, "trajectory name")
    samples: int = F(DIMENSIONLESS, "samples of the trajectory")
    inside: int = F(DIMENSIONLESS, "samples inside the map")
    outside: int = F(DIMENSIONLESS, "samples outside the map")
    deficient_cells: int = F(DIMENSIONLESS, "samples in rank-deficient cells")
    fraction_deficient: Optional[float] = F(DIMENSIONLESS, "their fraction of `inside`")
    cells_by_class: dict[str, int] = F(DIMENSIONLESS, "samples per loss-of-rank class")
    fraction_deficient_at_samples: Optional[float] = F(DIMENSIONLESS, "fraction rank "
                                                       "deficient at the samples themselves")
    first_deficient_time_s: Optional[float] = F("s", "first time at a deficient sample")


class ControllabilityMap(Head):
    command: Literal["controllability-map"]
    map: str = F(None, "what is mapped")
    cells: int = F(DIMENSIONLESS, "grid cells")
    shape: list[int] = F(DIMENSIONLESS, "cells per axis")
    grid: dict[str, Grid] = F(None, "x3_deg, x4_deg_s (and x6_V): {lo, hi, step}")
    full_rank: int = F(DIMENSIONLESS, "rank of a full-rank cell")
    rank_counts: dict[str, int] = F(DIMENSIONLESS, "cells per rank")
    classes: dict[str, int] = F(DIMENSIONLESS, "cells per class (full, numerical, "
                                               "structural, exact, undefined)")
    fraction_full: float = F(DIMENSIONLESS, "fraction of full-rank cells")
    tolerance_rule: str = F(None, "rank tolerance rule")
    relative_tolerance: float = F(DIMENSIONLESS, "tolerance relative to sigma_max")
    sigma_ratio_range: Optional[list[float]] = F(DIMENSIONLESS, "[min, max] of "
                                                 "sigma_min/sigma_max")
    upright_rank: int = F(DIMENSIONLESS, "rank at the cell nearest the upright")
    min_abs_x4_deficient_deg_s: Optional[float] = F("deg/s", "smallest |x4| of a "
                                                    "rank-deficient cell")
    wall_time_s: float = F("s", "time to compute the map")
    output: str = F(None, "HDF5 map")
    figure: Optional[str] = F(None, "picture (null with --no-figure)")
    trajectory: Optional[MapTrajectory] = F(None, "with --overlay or --simulate", None)


# ------------------------------------------------------------------ lut

class LookupError_(_Doc):
    gain: str = F(None, "gain name")
    units: str = F(None, "its SI unit")
    max_abs_si: float = F("SI", "largest |lookup - exact| at the midpoints, in `units`")
    max_rel_pct: float = F("%", "the same, as % of the gain's largest |value|")
    x3_deg: float = F("deg", "pitch where it occurs")
    x4_deg_s: float = F("deg/s", "pitch rate where it occurs")


class InterpolationError(_Doc):
    points: int = F(DIMENSIONLESS, "midpoints compared")
    skipped_points: int = F(DIMENSIONLESS, "midpoints without an exact value")
    gains: list[str] = F(None, "gain names")
    nearest: list[LookupError_] = F(None, "nearest-neighbour lookup, per gain")
    bilinear: list[LookupError_] = F(None, "bilinear lookup, per gain")


class LutPeriod(_Doc):
    profile: Optional[str] = F(None, "the brick timing profile used")
    period_s: Optional[float] = F("s", "the controller's period")
    loop_cost_s: Optional[float] = F("s", "one loop's cost on the brick")
    min_period_s: Optional[float] = F("s", "the shortest period it holds with margin")
    runs: Optional[bool] = F(None, "the loop fits in the period")
    holds: Optional[bool] = F(None, "it fits with the profile's margin")


class Lut(Head):
    command: Literal["lut"]
    scenario: str = F(None, "scenario name")
    output: str = F(None, "table file")
    format: Literal[FORMATS] = F(None, "its format")
    shape: list[int] = F(DIMENSIONLESS, "[pitches, rates, gains]")
    gains: list[str] = F(None, "gain names (K1..K4 [K5], or P31..P34)")
    gain_units: dict[str, str] = F(None, "SI unit of each gain")
    K5_V_per_rad_s: Optional[float] = F("V/(rad s)", "the fixed K5 used with a K1..K4 table")
    grid: dict[str, Grid] = F(None, "x3_deg and x4_deg_s: {lo, hi, step}")
    design: Optional[str] = F(None, "continuous, or the discrete design the table holds")
    period: Optional[LutPeriod] = F(None, "can the brick hold the controller's period")
    size_bytes: int = F("bytes", "size of the file written")
    storage: str = F(None, "what limits a table on the brick (not its file size)")
    ram_python_bytes: int = F("bytes", "estimated RAM as Python lists on the brick")
    ram_budget_bytes: int = F("bytes", "the EV3's RAM")
    sizes_by_format_bytes: dict[str, int] = F("bytes", "file size in every format")
    sha256: str = F(None, "checksum of the gains (float64 little-endian, C order)")
    interpolation_error: InterpolationError = F(None, "worst lookup errors")


# ------------------------------------------------------------------ study

class StudyRow(_Doc):
    labels: dict[str, str] = F(None, "axis name -> label of the cell")
    status: str = F(None, "ok | error | skipped | ...")
    value: Optional[float] = F(STUDY_UNIT, "twrctl's value")
    reference: Optional[float] = F(STUDY_UNIT, "the reference (thesis) value")
    difference: Optional[float] = F(STUDY_UNIT, "value - reference")
    matches: Optional[bool] = F(None, "within the reference tolerance")
    notes: list[str] = F(None, "why a cell differs or was not computed")


class Study(Head):
    command: Literal["study"]
    study: str = F(None, "study name")
    quantity: str = F(None, "what each cell holds (max_angle or a simulate metric)")
    value_units: str = F(None, "unit of value, reference, difference and tolerance")
    cells: int = F(DIMENSIONLESS, "cells in the study")
    computed: int = F(DIMENSIONLESS, "cells computed in this run")
    cached: int = F(DIMENSIONLESS, "cells read from the cache")
    errors: int = F(DIMENSIONLESS, "cells that failed")
    compared: int = F(DIMENSIONLESS, "cells with a reference")
    matching: int = F(DIMENSIONLESS, "of those, cells within the tolerance")
    tolerance: Optional[float] = F(STUDY_UNIT, "the reference tolerance")
    workers: int = F(DIMENSIONLESS, "workers used")
    executor: Literal["local", "dask"] = F(None, "where the cells ran")
    wall_time_s: float = F("s", "wall time of the run")
    rows: list[StudyRow] = F(None, "every cell")
    output: str = F(None, "HDF5 data (the table as arrays)")
    markdown: str = F(None, "Markdown table")
    csv: str = F(None, "CSV table")
    figure: str = F(None, "picture")


class PlannedCell(_Doc):
    labels: dict[str, str] = F(None, "axis name -> label of the cell")
    status: Literal["cached", "to compute", "error"] = F(None, "what a run would do")
    error: Optional[str] = F(None, "why the cell does not validate")


class StudyPlan(Head):
    command: Literal["study --dry-run"]
    study: str = F(None, "study name")
    cells: int = F(DIMENSIONLESS, "cells in the study")
    rows: list[PlannedCell] = F(None, "every cell")


# ------------------------------------------------------------------ roa

class RoaBand(_Doc):
    rate_deg_s: float = F("deg/s", "initial pitch rate of the row")
    pitch_lo_deg: Optional[float] = F("deg", "lowest stabilised initial pitch (null: none)")
    pitch_hi_deg: Optional[float] = F("deg", "highest stabilised initial pitch")


class RoaMap(_Doc):
    name: str = F(None, "controller (scenario) name")
    scenario_file: str = F(None, "scenario file")
    cells: int = F(DIMENSIONLESS, "grid cells")
    stabilised: int = F(DIMENSIONLESS, "cells stabilised")
    stabilised_fraction: float = F(DIMENSIONLESS, "their fraction")
    computed: int = F(DIMENSIONLESS, "cells computed in this run")
    cached: int = F(DIMENSIONLESS, "cells from the cache")
    failed: int = F(DIMENSIONLESS, "cells that could not be computed")
    wall_time_s: float = F("s", "wall time")
    boundary: list[RoaBand] = F(None, "stabilised pitch band at each rate")


class Roa(Head):
    command: Literal["roa"]
    grid: dict[str, Grid] = F(None, "pitch_deg and rate_deg_s: {lo, hi, step}")
    maps: list[RoaMap] = F(None, "one per scenario (the second from --compare)")
    output: str = F(None, "HDF5 map")
    figure: str = F(None, "picture")


# ------------------------------------------------------------------ design

class Pole(_Doc):
    real_per_s: float = F("1/s", "real part")
    imag_rad_s: float = F("rad/s", "imaginary part")


class DesignAt(_Doc):
    pitch_deg: float = F("deg", "pitch of the frozen model")
    pitch_rate_deg_s: float = F("deg/s", "pitch rate of the frozen model")
    x6_V: Optional[float] = F("V", "soft constraint: x6 of the frozen model", None)


class DesignEstimator(_Doc):
    kind: Literal["kalman"] = F(None, "the LQG's fixed-gain filter on x1..x4 (C = I)")
    riccati: str = F(None, "which Riccati equation gives Pk (the thesis's or the dual)")
    Qk_si: list[list[float]] = F("SI", "process noise weight")
    Rk_si: list[list[float]] = F("SI", "measurement noise weight")
    L_si: list[list[float]] = F("SI", "filter gain, xhat' = A xhat + B u + L (y - xhat)")
    Pk_si: list[list[float]] = F("SI", "its Riccati solution")
    poles: list[Pole] = F(None, "eigenvalues of A4 - L")


class Design(Head):
    command: Literal["design"]
    scenario: str = F(None, "scenario name")
    system: str = F(None, "plant (a registered plant: twr, cartpole, ...)")
    controller: str = F(None, "controller kind")
    linearisation: str = F(None, "the model A, B come from, in words")
    at: DesignAt = F(None, "state of the linearisation")
    states: list[str] = F(None, "state names, in order")
    state_units: list[str] = F(None, "SI unit of each state")
    inputs: list[str] = F(None, "input names")
    input_units: str = F(None, "unit of the inputs")
    A_si: list[list[float]] = F("SI", "state matrix (n x n)")
    B_si: list[list[float]] = F("SI", "input matrix (n x m)")
    Q_si: list[list[float]] = F("SI", "state weight")
    R_si: list[list[float]] = F("SI", "input weight")
    K_si: list[list[float]] = F("SI", "gain, u = -K x (m x n), as control.lqr")
    P_si: list[list[float]] = F("SI", "stabilising CARE solution (n x n)")
    closed_loop_poles: list[Pole] = F(None, "eigenvalues of A - B K")
    estimator: Optional[DesignEstimator] = F(None, "LQG: the Kalman filter, as control.lqe "
                                                   "reports it", None)
    output: Optional[str] = F(None, "file written with -o (.json or .mat)", None)


# ------------------------------------------------------------------ export

class Export(Head):
    command: Literal["export"]
    input: str = F(None, "file read")
    output: str = F(None, "file written")
    format: Literal["mat"] = F(None, "its format")
    variables: list[str] = F(None, "top-level variables in the file")


# ------------------------------------------------------------------ deploy

class DeployTable(_Doc):
    sha256: str = F(None, "checksum of the gains")
    period_s: Optional[float] = F("s", "controller period")
    vmax_V: Optional[float] = F("V", "voltage limit")
    lookup: str = F(None, "nearest | bilinear")
    gain_count: int = F(DIMENSIONLESS, "gains per cell")
    K5_V_per_rad_s: Optional[float] = F("V/(rad s)", "the fixed K5")
    grid: dict[str, Grid] = F(None, "x3_deg and x4_deg_s: {lo, hi, step}")
    controller: Optional[str] = F(None, "controller kind")
    model: Optional[str] = F(None, "model form")
    scenario: Optional[str] = F(None, "scenario name")


class DeployLog(_Doc):
    log: str = F(None, "the fetched log file")
    loops: int = F(DIMENSIONLESS, "control loops logged")
    duration_s: float = F("s", "length of the run")
    stop: Optional[dict[str, Any]] = F(None, "the program's stop record (reason, ...)")
    table_sha256: Optional[str] = F(None, "table the run used")
    period_s: Optional[float] = F("s", "controller period")
    dt_mean_ms: Optional[float] = F("ms", "mean loop period")
    dt_max_ms: Optional[float] = F("ms", "longest loop period")
    busy_mean_ms: Optional[float] = F("ms", "mean computing time per loop")
    busy_max_ms: Optional[float] = F("ms", "longest computing time")
    peak_pitch_deg: Optional[float] = F("deg", "largest |pitch|")
    period_warnings: Optional[int] = F(DIMENSIONLESS, "times the mean period was off the "
                                                      "design", None)


class DeployStatus(_Doc):
    root: str = F(None, "deploy folder on the brick")
    current: Optional[str] = F(None, "current version")
    previous: Optional[str] = F(None, "previous version")
    versions: list[str] = F(None, "versions on the brick")
    latest_log: Optional[str] = F(None, "latest run log")
    running_pid: Optional[int] = F(DIMENSIONLESS, "pid of a running controller")
    stale_pid: Optional[int] = F(DIMENSIONLESS, "pid in a stale pid file", None)


class ReplayRun(_Doc):
    log: str = F(None, "the run log replayed")
    loops: int = F(DIMENSIONLESS, "control loops compared")
    rms_pitch_deg: float = F("deg", "RMS of measured - predicted pitch")
    rms_wheel_deg: float = F("deg", "RMS of measured - predicted wheel angle")
    rms_duty_pct: float = F("%", "RMS of measured - predicted duty")
    simulated: Outcome = F(None, "the simulation's verdict on the replayed run")
    plot: Optional[str] = F(None, "measured against predicted (PNG)")


class Deploy(Head):
    """``deploy ev3 VERB --json``: the keys present depend on the verb."""

    command: Literal["deploy ev3"]
    host: str = F(None, "the brick")
    dir: str = F(None, "deploy folder on the brick")
    version: Optional[str] = F(None, "the version deployed", None)
    table: Optional[DeployTable] = F(None, "the table sent", None)
    size_bytes: Optional[int] = F("bytes", "bytes sent", None)
    plan: Optional[list[str]] = F(None, "push --dry-run: what would be done", None)
    previous: Optional[str] = F(None, "the version before", None)
    unchanged: Optional[bool] = F(None, "the same bundle was already current", None)
    removed: Optional[list[str]] = F(None, "old versions pruned (--keep)", None)
    rolled_back_from: Optional[str] = F(None, "rollback: the version left", None)
    current: Optional[str] = F(None, "rollback: the version now current", None)
    stopped: Optional[bool] = F(None, "stop: a controller was running", None)
    exit_code: Optional[int] = F(DIMENSIONLESS, "run: the program's exit code", None)
    stop: Optional[str] = F(None, "run: what the exit code means", None)
    log: Optional[DeployLog] = F(None, "log, replay: the log's summary", None)
    figure: Optional[str] = F(None, "log --figure: the picture of the log", None)
    status: Optional[DeployStatus] = F(None, "status", None)
    profile: Optional[str] = F(None, "the brick timing profile used", None)
    pid_file: Optional[str] = F(None, "stop: stopped | stale | none", None)
    stop_button: Optional[Any] = F(None, "run: the brick's stop button ended the run", None)
    replay: Optional[ReplayRun] = F(None, "replay: the log replayed in simulation "
                                          "(log, loops, rms_*, simulated, plot)", None)
    probe: Optional[dict[str, Any]] = F(None, "probe: the measured brick profile", None)


class Replay(ReplayRun, Head):
    """``replay LOG --json``: a robot run re-simulated as logged, compared."""

    command: Literal["replay"]


MODELS: dict[str, type[Head]] = {m.model_fields["command"].annotation.__args__[0]: m
                                 for m in (Simulate, SweepAngle, ControllabilityMap, Lut,
                                           Study, StudyPlan, Roa, Design, Export, Deploy,
                                           Replay)}


def validate(doc: dict) -> Head:
    """Check a document against its command's model (ValueError naming the problem)."""
    cmd = doc.get("command")
    if cmd not in MODELS:
        raise ValueError(f"unknown command {cmd!r} (known: {', '.join(MODELS)})")
    return MODELS[cmd].model_validate(doc)


def json_schema(command: str) -> dict:
    schema = MODELS[command].model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    slug = re.sub(r"[^a-z0-9]+", "-", command).strip("-")
    schema["$id"] = f"twrctl/{slug}/v{SCHEMA_VERSION}"
    return schema


def _fields(model: type[BaseModel], prefix: str = ""):
    """(dotted key, unit, description, type text) of every field, nested models unrolled."""
    for name, f in model.model_fields.items():
        extra = f.json_schema_extra or {}
        unit = extra.get("unit") if isinstance(extra, dict) else None
        yield prefix + name, unit, f.description or "", f.annotation
        for sub in _submodels(f.annotation):
            yield from _fields(sub, prefix + name + ("[]." if _is_list(f.annotation) else
                                                     "{}." if _is_dict(f.annotation) else "."))


def _args(tp):
    return getattr(tp, "__args__", ()) or ()


def _is_list(tp) -> bool:
    return getattr(tp, "__origin__", None) is list or any(_is_list(a) for a in _args(tp)
                                                          if a is not type(None))


def _is_dict(tp) -> bool:
    return getattr(tp, "__origin__", None) is dict or any(_is_dict(a) for a in _args(tp)
                                                          if a is not type(None))


def _submodels(tp):
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [tp]
    out = []
    for a in _args(tp):
        out += _submodels(a)
    return out


def fields(command: str):
    return list(_fields(MODELS[command]))


def markdown_table() -> str:
    """The table of docs/guide/other-tools.md: command, key, unit, meaning."""
    lines = ["| command | key | unit | meaning |", "|---|---|---|---|"]
    for cmd, model in MODELS.items():
        for key, unit, desc, _ in _fields(model):
            if key in ("schema_version", "command"):
                continue
            u = {None: "", DIMENSIONLESS: "1", STUDY_UNIT: "value_units",
                 "key": "of the key"}.get(unit, unit)
            lines.append(f"| `{cmd}` | `{key}` | {u} | {desc} |")
    return "\n".join(lines) + "\n"


__all__ = ["SCHEMA_VERSION", "MODELS", "document", "dumps", "emit", "validate",
           "json_schema", "markdown_table", "fields", "Union", "UNIT_SUFFIX", "DIMENSIONLESS",
           "STUDY_UNIT", "PLANT_PEAK", "F", "Grid", "Head", "Outcome",
           *(m.__name__ for m in MODELS.values())]
