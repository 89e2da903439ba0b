"""Scenario files: the YAML schema, loading, ``--set`` overrides and clear errors.

A scenario says *what* to run (plant, model form, controller, saturation,
initial state, step); :func:`twrctl.sim.setup.problem_from_scenario` turns it
into numbers. Angles are degrees unless a unit says otherwise (``"0.5 rad"``,
``"30 deg/s"``). Every user mistake surfaces as :class:`ScenarioError` naming
the file, the field path and what was expected.
"""
from __future__ import annotations

import copy
import math
import re
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import (BeforeValidator, ConfigDict, Field,
                      ValidationError,
                      field_validator, model_validator)

from .fields import POSITIVE, Count, Positive, StrictModel, non_negative, not_a_number
from ..guard.limits import LimitError, check_sweep
from ..guard.messages import InputError, brief, field_path, one_line
from .yamlload import YamlError, load_file, parse_value
from .implementation import ImplementationSpec
from ...models import registry
from ...models import kinds
from ...models.params import MOTORS, field_names


class ScenarioError(InputError):
    """A scenario (or override) is invalid; ``str()`` is the message for the user."""

    def __init__(self, message: str, *, source: str | None = None, field: str | None = None):
        self.source = source
        self.field = field
        where = ": ".join(x for x in (source, field) if x)
        super().__init__(one_line(f"{where}: {message}" if where else message))


# ------------------------------------------------------------------ units

_UNIT = re.compile(r"^\s*([-+]?[0-9.]+(?:[eE][-+]?[0-9]+)?)\s*([a-zA-Z/°]*)\s*$")
_ANGLE = {"": 1.0, "deg": 1.0, "°": 1.0, "degree": 1.0, "degrees": 1.0, "rad": 180 / math.pi}
_RATE = {"": 1.0, "deg/s": 1.0, "°/s": 1.0, "rad/s": 180 / math.pi}


def _with_unit(table: dict, what: str):
    def parse(v: Any) -> float:
        if isinstance(v, bool):
            raise ValueError(f"expected {what}, got a boolean")
        if isinstance(v, (int, float)):
            return float(v)
        if isinstance(v, str):
            mt = _UNIT.match(v)
            if mt and mt.group(2) in table:
                return float(mt.group(1)) * table[mt.group(2)]
            raise ValueError(f"expected {what} such as 30 or '30 {list(table)[1]}' "
                             f"(units: {', '.join(k for k in table if k)}), got {brief(v)}")
        raise ValueError(f"expected {what}, got {type(v).__name__}")
    return parse


Degrees = Annotated[float, BeforeValidator(_with_unit(_ANGLE, "an angle in degrees"))]
DegPerSec = Annotated[float, BeforeValidator(_with_unit(_RATE, "a rate in deg/s"))]


PositiveDeg = Annotated[Degrees, POSITIVE]
PositiveRate = Annotated[DegPerSec, POSITIVE]




# ------------------------------------------------------------------ sections

class ParamsSpec(StrictModel):
    """A preset plus overrides of any of its fields (SI units)."""

    model_config = ConfigDict(extra="allow")
    preset: str = "ev3"


class MotorSpec(StrictModel):
    model_config = ConfigDict(extra="allow")
    preset: str | None = "ev3-large"


def _as_preset(v: Any) -> Any:
    return {"preset": v} if isinstance(v, str) else v


def plant_of(system: str) -> registry.Plant:
    """The registered plant of a ``plant.system`` value; ValueError naming the known ones."""
    try:
        return registry.get(system)
    except KeyError:
        raise ValueError(f"unknown plant {brief(system)} (known: "
                         f"{', '.join(registry.names())}; a plant module is registered "
                         f"through {registry.ENV})") from None
    except registry.PlantError as exc:
        raise ValueError(str(exc)) from None


class PlantSpec(StrictModel):
    system: str
    params: Annotated[ParamsSpec, BeforeValidator(_as_preset)] = None  # type: ignore
    motor: Annotated[MotorSpec, BeforeValidator(_as_preset)] = None  # type: ignore

    @model_validator(mode="before")
    @classmethod
    def _defaults(cls, data: Any) -> Any:
        if isinstance(data, dict):
            data = dict(data)
            try:
                plant = registry.get(data.get("system"))
            except (KeyError, registry.PlantError):
                return data  # the field validator says what is wrong
            if data.get("params") is None:
                data["params"] = plant.default_preset
            if data.get("motor") is None:
                data["motor"] = {"preset": "ev3-large" if plant.motor else None}
        return data

    @field_validator("system")
    @classmethod
    def _known(cls, v: str) -> str:
        plant_of(v)
        return v

    @property
    def registered(self) -> registry.Plant:
        """The plant's description in the registry (states, dynamics, forms, grids)."""
        return registry.get(self.system)

    @model_validator(mode="after")
    def _check(self) -> "PlantSpec":
        plant = self.registered
        presets = plant.presets
        if self.params.preset not in presets:
            raise ValueError(f"params.preset: unknown preset {brief(self.params.preset)} for "
                             f"{self.system} (known: {', '.join(presets)})")
        _check_fields("params", self.params.model_extra or {}, field_names(plant.params),
                      plant.may_be_zero)
        if plant.motor:
            mp = self.motor.preset
            extra = self.motor.model_extra or {}
            if mp is not None and mp not in MOTORS:
                raise ValueError(f"motor.preset: unknown motor {brief(mp)} (known: "
                                 f"{', '.join(MOTORS)}; or give preset: null and all of "
                                 "Jm, Rm, Kb, Kt, vmax)")
            mfields = ["Jm", "Rm", "Kb", "Kt", "vmax", "fm", "n", "body_mass_delta"]
            ds = extra.get("datasheet")
            _check_fields("motor", {k: v for k, v in extra.items() if k != "datasheet"},
                          mfields + ["datasheet"])
            if ds is not None:
                need = ["terminal_resistance_ohm", "torque_constant_mNm_per_A",
                        "rotor_inertia_g_cm2", "nominal_voltage_V"]
                if not isinstance(ds, dict):
                    raise ValueError("motor.datasheet: expected a mapping of " + ", ".join(need))
                _check_fields("motor.datasheet", ds, need)
                missing = [k for k in need if k not in ds]
                if missing:
                    raise ValueError(f"motor.datasheet: missing {', '.join(missing)}")
                if mp is not None:
                    raise ValueError("motor.preset: give preset: null with a datasheet")
            elif mp is None:
                missing = [k for k in ("Jm", "Rm", "Kb", "Kt", "vmax") if k not in extra]
                if missing:
                    raise ValueError(f"motor: a custom motor needs {', '.join(missing)}")
        elif self.motor.preset is not None or self.motor.model_extra:
            raise ValueError(f"motor: the {plant.short} has no motor model (remove 'motor')")
        return self


_MAY_BE_ZERO = {"fm", "Jm"}  # of the motor; a plant's own in Plant.may_be_zero
_ANY_SIGN = {"body_mass_delta"}  # a lighter motor than the EV3's lowers the body mass


def _check_fields(section: str, values: dict, allowed: list[str],
                  may_be_zero=frozenset()) -> None:
    for k, v in values.items():
        if k not in allowed:
            raise ValueError(f"{section}.{k}: unknown field (allowed: {', '.join(allowed)})")
        if v is None:
            continue
        why = not_a_number(v, f"{section}.{k}")  # a bool, or an int beyond a double
        if why:
            raise ValueError(why)
        if not isinstance(v, (int, float)):
            raise ValueError(f"{section}.{k}: expected a number, got {brief(v)}")
        if not math.isfinite(v):
            raise ValueError(f"{section}.{k}: expected a finite number, got {brief(v)}")
        if k in _ANY_SIGN:
            continue
        if k in _MAY_BE_ZERO or k in may_be_zero:
            if v < 0:
                raise ValueError(f"{section}.{k}: must be >= 0 (non-physical), got {brief(v)}")
        elif v <= 0:
            raise ValueError(f"{section}.{k}: must be > 0 (non-physical), got {brief(v)}")


class DesignSpec(StrictModel):
    """The model the controller is designed on, when it differs from the plant."""

    params: Annotated[ParamsSpec, BeforeValidator(_as_preset)] | None = None
    motor: Annotated[MotorSpec, BeforeValidator(_as_preset)] | None = None


class ModelSpec(StrictModel):
    form: str = "A"  # one of the plant's forms (checked against it)
    switch_angle: Degrees = 10.0  # Model AB: Model A inside |pitch| <= this

    @field_validator("switch_angle")
    @classmethod
    def _pos(cls, v: float) -> float:
        if not 0 < v <= 90:
            raise ValueError("must be in (0, 90] degrees")
        return v


Matrix = Union[list[float], list[list[float]]]


class IterationSpec(StrictModel):
    """Iteration scheme options (thesis 6.3)."""

    iterations: int = 40
    variant: Literal["forward", "backward"] = "forward"  # forward = the thesis script
    F: Matrix = [1, 1, 1, 1]  # terminal / initial Riccati weight

    @field_validator("iterations")
    @classmethod
    def _n(cls, v):
        if not 1 <= v <= 10000:
            raise ValueError("must be between 1 and 10000")
        return v


class ControllerSpec(StrictModel):
    kind: str  # a registered controller kind (models/kinds.py: the built-in, TWRCTL_CONTROLLERS)
    Q: Matrix
    R: Matrix
    solver: Literal["fast", "scipy"] = "fast"
    # "double": every CARE in double precision (the thesis's MATLAB); "extended": a step
    # the double-precision solvers cannot accept is solved and certified in extended
    # precision too (control/care_ext.py; opt-in: slow, and it moves the limit only where
    # rounding decides it). docs/guide/thesis-numbers.md
    precision: Literal["double", "extended"] = "double"
    # a step whose CARE no solver answers with an accepted solution (acceptance.accepts):
    # "stop" ends the run as 'controller failure' (the thesis's MATLAB ends where `lqr`
    # fails); "hold" keeps the last accepted gain and goes on (an embedded SDRE
    # controller), so the robot's states decide the verdict
    on_solver_failure: Literal["hold", "stop"] = "hold"
    # cart-pole LQR: the thesis's closed loop uses the state-dependent B(x) in the gain
    gain_input_matrix: Literal["linear", "sdc"] = "linear"
    iteration: IterationSpec | None = None  # options of kind: iteration
    # a registered kind's own options (checked by the kind: models/kinds.py Kind.options)
    options: dict[str, Any] = {}

    @field_validator("kind")
    @classmethod
    def _known(cls, v: str) -> str:
        if v not in kinds.names():
            raise ValueError(f"expected one of {', '.join(map(repr, kinds.names()))}, "
                             f"got {brief(v)}")
        return v


class SaturationSpec(StrictModel):
    kind: Literal["none", "hard", "soft"] = "none"
    vmax: float | None = Field(default=None, description="V (TWR) or N (cart-pole)")
    # soft constraint (eq. 6.7-6.18): phi(x6) = Vmax sin(pi x6 / 2 Vmax) or clamp(x6);
    # K5 from the thesis's helper CARE (phi = clamp) or from the same CARE
    phi: Literal["sine", "clamp"] = "sine"
    k5: Literal["thesis", "same"] = "thesis"
    Ra: Positive = 0.001

    @field_validator("vmax")
    @classmethod
    def _pos(cls, v):
        if v is not None and not v > 0:
            raise ValueError("must be > 0")
        return v


class NoiseSpec(StrictModel):
    kind: Literal["uniform", "gaussian"] = "uniform"
    # half-width (uniform) or standard deviation (gaussian), deg or deg/s
    spread: Annotated[float, non_negative("(a spread cannot be negative)")]
    every: Count = 1  # on every n-th step (the thesis: every other step)
    seed: int = 0


class SensorSpec(StrictModel):
    """An error on what the controller sees of one state (angles in deg, rates deg/s)."""

    state: str = "pitch"  # a measured state of the plant (models/registry.py names)
    drift: DegPerSec = 0.0  # ramp [deg/s] (gyro drift; thesis: 0.25)
    bias: Degrees = 0.0
    noise: NoiseSpec | None = None


class EstimatorSpec(StrictModel):
    """Kalman filter / EKF on the 4 physical states, C = I4 (eq. 5.11-5.16, 6.19-6.24)."""

    Qk: Matrix = [1, 1, 1, 1]
    Rk: Matrix = [0.2, 0.2, 0.2, 0.2]
    replace: list[str] = ["pitch"]  # measured states of the plant (checked against it)
    linearise_at: Literal["true", "estimate"] = "true"  # thesis: at the true state
    model: Literal["plant", "design"] = "plant"  # thesis: the plant's (real) parameters
    # thesis: Pk from lqr(A4, C', Qk, Rk) as the thesis code does (it reproduces the
    # printed Pk); dual: the textbook filter Riccati equation A P + P A' - ...
    riccati: Literal["thesis", "dual"] = "thesis"
    # physical: the filter on x1..x4, driven by the applied voltage (phi(x6) when soft);
    # thesis: as the thesis's listings build it, the same without the soft constraint
    # (A.6.10), with it the 5-state filter on [x1..x4, x6] driven by w (A.6.12)
    form: Literal["physical", "thesis"] = "physical"
    Qk_x6: Annotated[float, non_negative()] = 1.0  # W[x6, x6] of the 5-state filter (A.6.12)
    Rk_x6: Positive = 0.2  # V[x6, x6]
    # thesis: the rate from the new measurement and the old estimate, integrated as
    # conventions.thesis_integral says (the listings); plant: the rate at the estimate and
    # measurement of the same step, explicit Euler, as the plant is stepped
    step: Literal["thesis", "plant"] = "thesis"


class InitialSpec(StrictModel):
    pitch: Degrees
    pitch_rate: DegPerSec = 0.0
    wheel: Union[Literal["pitch"], Degrees] = "pitch"  # TWR: x1(0) = x3(0) (thesis)
    position: float = 0.0  # cart-pole: cart position [m]

    @field_validator("pitch")
    @classmethod
    def _range(cls, v: float) -> float:
        if not -90 <= v <= 90:
            raise ValueError("must be within [-90, 90] degrees")
        return v


class ConventionsSpec(StrictModel):
    gain_lag: bool = True
    thesis_integral: bool = True
    clamp_pitch: bool = True
    gain_at_true_state: bool = True


def _conventions(v: Any) -> Any:
    if v == "thesis":
        return {}
    if v == "clean":
        return {"gain_lag": False, "thesis_integral": False, "clamp_pitch": False,
                "gain_at_true_state": False}
    if isinstance(v, str):
        raise ValueError("expected 'thesis', 'clean' or a mapping of gain_lag, "
                         f"thesis_integral, clamp_pitch; got {brief(v)}")
    return v


class SimulationSpec(StrictModel):
    dt: Positive = 1e-4
    duration: Positive = 10.0
    integrator: Literal["euler", "rk4"] = "euler"
    conventions: Annotated[ConventionsSpec, BeforeValidator(_conventions)] = "thesis"  # type: ignore
    record_every: Count = 1


class CriterionSpec(StrictModel):
    window: Positive = 1.0
    pitch_tol: PositiveDeg = 0.5
    rate_tol: PositiveRate = 5.0
    bound: Positive = 1e8  # the physical states (x1..x5)
    # the soft constraint's internal state x6 [V]: null = only required finite
    x6_bound: Positive | None = None


class SweepSpec(StrictModel):
    lo: Degrees = 0.0
    hi: Degrees = 90.0
    tol: Degrees = 0.1
    coarse_step: Degrees = 10.0


class ReferenceSpec(StrictModel):
    """What the thesis reports for this case (used by tests and studies)."""

    max_angle_deg: float | None = None
    source: str = ""
    # what twrctl gives where it differs from the thesis; ``note`` must say why
    twrctl_deg: float | None = None
    # where rounding decides twrctl's limit: the range its rounding probes span
    # (analysis/soft_limits.py; twrctl_deg then is its low end)
    twrctl_range_deg: tuple[float, float] | None = None
    # the limit with controller.on_solver_failure: hold (the robot's), where it differs
    twrctl_hold_deg: float | None = None
    note: str = ""

    @model_validator(mode="after")
    def _explained(self) -> "ReferenceSpec":
        if self.twrctl_deg is not None and not self.note.strip():
            raise ValueError("reference.note: explain why twrctl_deg differs from the thesis")
        return self


class Scenario(StrictModel):
    name: str
    description: str = ""
    plant: PlantSpec
    design: DesignSpec | None = None
    model: Annotated[ModelSpec, BeforeValidator(lambda v: {"form": v} if isinstance(v, str) else v)] = None  # type: ignore
    controller: ControllerSpec
    saturation: SaturationSpec = SaturationSpec()
    estimator: EstimatorSpec | None = None
    sensors: list[SensorSpec] = []
    initial: InitialSpec
    simulation: SimulationSpec = SimulationSpec()
    criterion: CriterionSpec = CriterionSpec()
    sweep: SweepSpec = SweepSpec()
    reference: ReferenceSpec = ReferenceSpec()
    # the controller as it will run on the robot (sampled, table-driven); None = exact
    implementation: ImplementationSpec | None = None

    @model_validator(mode="before")
    @classmethod
    def _model_default(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("model") is None:
            data = dict(data)
            sysname = (data.get("plant") or {}).get("system") if isinstance(
                data.get("plant"), dict) else None
            try:
                data["model"] = registry.get(sysname).default_form
            except (KeyError, registry.PlantError):
                data["model"] = "A"
        return data

    @model_validator(mode="after")
    def _consistent(self) -> "Scenario":
        plant = self.plant.registered
        n, m = plant.n_states, plant.n_inputs
        if self.model.form not in plant.forms:
            known = [f for n in registry.names() for f in registry.get(n).forms]
            if self.model.form in known:  # another plant's form
                raise ValueError(f"model: {plant.form_help or plant.title + ' forms: ' + ', '.join(plant.forms)}")
            raise ValueError(f"model.form: expected one of {', '.join(map(repr, plant.forms))} "
                             f"(the {plant.title}'s forms), got {brief(self.model.form)}")
        _square("controller.Q", self.controller.Q, n, psd=True)
        _square("controller.R", self.controller.R, m, pd=True)
        if self.criterion.window >= self.simulation.duration:
            raise ValueError(f"simulation.duration: {self.simulation.duration:g} s is not "
                             f"longer than the settling window criterion.window = "
                             f"{self.criterion.window:g} s")
        if self.simulation.dt * 10 > self.simulation.duration:
            raise ValueError("simulation.dt: must be far smaller than the duration")
        kind = self.controller.kind
        spec = kinds.KINDS[kind]
        if self.controller.gain_input_matrix == "sdc" and not (
                plant.has(registry.SDC_GAIN) and spec.sdc_law):
            raise ValueError("controller.gain_input_matrix: 'sdc' applies to the cart-pole "
                             "LQR only")
        if self.saturation.kind == "soft" and not (plant.has(registry.SOFT) and spec.soft):
            raise ValueError("saturation.kind: 'soft' applies to the freezing controllers "
                             "of the two-wheeled robot (eq. 6.7-6.18)")
        if registry.ESTIMATOR in spec.needs and not plant.has(registry.ESTIMATOR):
            raise ValueError(f"controller.kind: '{kind}' needs a measurement model; the "
                             f"{plant.short} has none here (use lqr or freezing)")
        if self.estimator is not None and spec.estimator == "none":
            raise ValueError("estimator: only the lqg and freezing-ekf controllers use a "
                             "filter")
        if registry.ITERATION in spec.needs and not plant.has(registry.ITERATION):
            raise ValueError("controller.kind: the iteration scheme is implemented for the "
                             "cart-pole (thesis 6.3)")
        if not spec.saturation and self.saturation.kind != "none":
            raise ValueError("saturation.kind: the iteration scheme runs unconstrained")
        if self.controller.iteration is not None and kind != "iteration":
            raise ValueError("controller.iteration: only for kind: iteration")
        try:
            kinds.check_options(kind, self.controller.options)
        except ValueError as exc:
            raise ValueError(f"controller.options: {exc}") from None
        if self.controller.iteration is not None:
            _square("controller.iteration.F", self.controller.iteration.F, plant.measured,
                    psd=True)
        names = plant.state_names()
        for k, sen in enumerate(self.sensors):
            if sen.state not in names[:plant.measured]:
                raise ValueError(f"sensors[{k}].state: {brief(sen.state)} is not a state of the "
                                 f"{self.plant.system} (measured: "
                                 f"{', '.join(names[:plant.measured])})")
        if self.estimator is not None:
            for k, name in enumerate(self.estimator.replace):
                if name not in names[:plant.measured]:
                    raise ValueError(f"estimator.replace[{k}]: {brief(name)} is not a measured "
                                     f"state of the {self.plant.system} (measured: "
                                     f"{', '.join(names[:plant.measured])})")
            _square("estimator.Qk", self.estimator.Qk, plant.measured, psd=True)
            _square("estimator.Rk", self.estimator.Rk, plant.measured, pd=True)
        sw = self.sweep
        try:  # the search's own rules; its size is checked where it runs (with --force)
            check_sweep(sw.lo, sw.hi, sw.tol, sw.coarse_step, force=True,
                        names=("sweep.lo", "sweep.hi", "sweep.tol", "sweep.coarse_step"))
        except LimitError as exc:
            raise ValueError(str(exc)) from None
        return self


def _square(name: str, v, n: int, psd: bool = False, pd: bool = False) -> np.ndarray:
    try:
        raw = np.asarray(v, dtype=float)
    except (ValueError, TypeError, OverflowError):
        raise ValueError(f"{name}: expected {n} diagonal entries or {n} rows of {n} numbers "
                         "each (the rows differ in length)") from None
    if raw.ndim == 1 and raw.shape[0] != n:
        raise ValueError(f"{name}: expected {n} diagonal entries or a {n}x{n} matrix, "
                         f"got {raw.shape[0]} entries")
    a = as_matrix(raw, n)
    if a.shape != (n, n):
        raise ValueError(f"{name}: expected a {n}x{n} matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: entries must be finite")
    if not np.allclose(a, a.T, rtol=1e-12, atol=1e-12):
        raise ValueError(f"{name}: must be symmetric")
    ev = np.linalg.eigvalsh(a)
    if pd and ev.min() <= 0:
        raise ValueError(f"{name}: must be positive definite (smallest eigenvalue "
                         f"{ev.min():.3g})")
    if psd and ev.min() < -1e-12 * max(1.0, abs(ev.max())):
        raise ValueError(f"{name}: must be positive semi-definite (smallest eigenvalue "
                         f"{ev.min():.3g})")
    return a


def as_matrix(v, n: int) -> np.ndarray:
    """A weight given as its diagonal or as a full matrix, as a matrix."""
    a = np.asarray(v, dtype=float)
    return np.diag(a) if a.ndim == 1 else a


# ------------------------------------------------------------------ loading

def explain(exc: ValidationError) -> tuple[str | None, str]:
    """(field path, message) of a pydantic error, in the words of this project: the
    first problem, what was expected and (briefly) what was given."""
    errors = exc.errors()
    err = errors[0]
    loc = field_path(err["loc"])
    msg = err["msg"].removeprefix("Value error, ")
    # messages that carry their own field path ("params.M: ...") are joined to it
    mt = re.match(r"^([A-Za-z_][\w.\[\]]*): (.*)$", msg)
    if mt and not msg.startswith(("expected", "must")):
        sub, msg = mt.group(1), mt.group(2)
        loc = f"{loc}.{sub}" if loc and not sub.startswith(loc) else sub
    if err["type"] == "extra_forbidden":
        msg = "unknown field (misspelt?)"
    elif err["type"] == "missing":
        msg = "required field is missing"
    elif err["type"] not in ("value_error", "assertion_error"):
        msg = re.sub(r"^Input should be", "expected", msg) + f", got {brief(err.get('input'))}"
    more = f" (and {len(errors) - 1} more problem(s))" if len(errors) > 1 else ""
    return loc or None, msg + more


def validate(raw: Any, source: str = "<scenario>") -> Scenario:
    if not isinstance(raw, dict):
        raise ScenarioError("expected a mapping of scenario fields at the top level",
                            source=source)
    try:
        return Scenario.model_validate(raw)
    except ValidationError as exc:
        loc, msg = explain(exc)
        raise ScenarioError(msg, source=source, field=loc) from None
    except RecursionError:
        raise ScenarioError("nested too deeply", source=source) from None


def read_raw(path: str | Path, what: str = "scenario") -> dict:
    """A YAML file as a mapping, with the checks of :mod:`twrctl.io.schema.yamlload` (UTF-8 text,
    bounded size, depth and aliases, no duplicate keys)."""
    p = Path(path)
    try:
        raw = load_file(p, what=f"{what} (YAML)")
    except YamlError as exc:
        raise ScenarioError(str(exc)) from None
    if not isinstance(raw, dict):
        raise ScenarioError(f"expected a mapping of {what} fields at the top level, got "
                            f"{_kind(raw)}", source=str(p))
    return raw


def _kind(v: Any) -> str:
    return "nothing (an empty file)" if v is None else f"a {type(v).__name__}"


_PRESET_SHORTHAND = {("plant", "params"), ("plant", "motor"), ("design", "params"),
                     ("design", "motor")}


def apply_override(raw: dict, assignment: str, source: str = "--set") -> dict:
    """Apply ``path.to.field=value`` (value parsed as YAML) to a raw scenario dict."""
    if "=" not in assignment:
        raise ScenarioError(f"expected path=value, got {brief(assignment)}", source=source)
    path, _, text = assignment.partition("=")
    keys = [k for k in path.strip().split(".") if k]
    if not keys:
        raise ScenarioError(f"empty field path in {brief(assignment)}", source=source)
    try:
        value = parse_value(text) if text.strip() else None
    except YamlError as exc:
        raise ScenarioError(str(exc), source=source, field=".".join(keys)) from None
    return set_path(raw, keys, value, source=source)


def set_path(raw: dict, keys: list[str], value: Any, source: str = "--set") -> dict:
    out = copy.deepcopy(raw)
    node = out
    for depth, k in enumerate(keys[:-1]):
        nxt = node.get(k) if isinstance(node, dict) else None
        if isinstance(nxt, str) and (tuple(keys[:depth + 1][-2:]) in _PRESET_SHORTHAND
                                     or k == "model"):
            nxt = {"preset": nxt} if k != "model" else {"form": nxt}
        if nxt is None:
            nxt = {}
        if not isinstance(nxt, dict):
            raise ScenarioError(f"{'.'.join(keys[:depth + 1])} is not a mapping",
                                source=source, field=".".join(keys))
        node[k] = nxt
        node = nxt
    node[keys[-1]] = value
    return out


def load(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Read, override and validate a scenario file."""
    raw = read_raw(path)
    for ov in overrides:
        raw = apply_override(raw, ov)
    return validate(raw, source=str(path))


def resolved_dict(sc: Scenario) -> dict:
    """The scenario with every default filled in (stored with traces)."""
    return sc.model_dump(mode="json")
