"""The plant registry: every plant twrctl can simulate, described in one place.

A plant module builds one :class:`Plant` (its states with names and units, its
inputs, its compiled dynamics ``f(x, u, c, out)`` and state-dependent-coefficient
forms ``sdc(pitch, rate, c, form, switch, A, B)``, its linearisation, parameter
presets and constants builder, default grids for maps and gain tables) and calls
:func:`register`. Everything else in twrctl asks :func:`get` (by the scenario's
``plant.system``) instead of testing plant names.

The built-in plants (:mod:`.twr`, :mod:`.cartpole`) register when first asked
for. Further plants come from modules named in the environment variable
``TWRCTL_PLANTS`` (comma-separated import paths or ``.py`` files, e.g.
``TWRCTL_PLANTS=mylab.plants.pendulum`` or ``TWRCTL_PLANTS=plants/pendulum.py``) or from the ``twrctl.plants`` entry-point
group of an installed package; each is imported once, on the first lookup, and
must call :func:`register`.

Conventions a plant follows (what the simulation loop relies on): the states
``0 .. measured-1`` are the ones measured and fed back (``u = -K x``); an
integral state, if any, follows them and integrates state ``integrand``; the
gain-scheduling variables are the states ``pitch`` and ``rate`` (what sweeps
vary, what maps and tables are gridded over).
"""
from __future__ import annotations

import importlib
import math
import os
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

#: environment variable naming extra plant modules (comma-separated import paths)
ENV = "TWRCTL_PLANTS"
#: entry-point group of plant modules in installed packages
ENTRY_POINTS = "twrctl.plants"
_BUILTIN = ("twrctl.models.twr", "twrctl.models.cartpole")

#: plant capabilities (what controllers and modes may need of a plant)
SOFT = "soft"  # the soft input constraint (an input state x6, eq. 6.7-6.18)
ESTIMATOR = "estimator"  # a measurement model for the Kalman filter / EKF (C = I)
ITERATION = "iteration"  # the iteration scheme of thesis 6.3
SDC_GAIN = "sdc-gain"  # LQR with the state-dependent B(x) in the gain (A.5.3)
EV3 = "ev3"  # the sampled EV3 implementation mode (sensors, motors, tables on the brick)


class PlantError(ValueError):
    """A plant's parameters are not physical; ``field`` is the scenario field path."""

    def __init__(self, message: str, field: str | None = None):
        super().__init__(message)
        self.field = field


@dataclass(frozen=True)
class State:
    """One state: its name (trace dataset), SI unit, description; ``angle``: shown in
    degrees in scenarios and summaries (and its rate in deg/s)."""

    name: str
    unit: str
    description: str
    angle: bool = False


@dataclass(frozen=True)
class Input:
    """One plant input: its name (trace column label), SI unit, description."""

    name: str
    unit: str
    description: str = ""


@dataclass(frozen=True)
class Plant:
    """Everything twrctl needs to know of one plant (numbers and compiled functions)."""

    name: str  # the scenario's plant.system
    title: str  # "two-wheeled robot" (figure titles, messages)
    short: str  # "TWR" (map descriptions)
    states: tuple[State, ...]  # the simulated states
    inputs: tuple[Input, ...]
    f: Any  # compiled f(x, u, c, out): xdot into out
    sdc: Any  # compiled sdc(pitch, rate, c, form_code, switch_rad, A, B): A(x), B(x)
    sdc_grid: Callable  # (pitch_rad, rate_rad, c, form, switch_deg) -> (A, B) arrays
    linearised: Callable  # c -> (A0, B0) at the upright
    params: type  # the parameter dataclass (SI)
    presets: dict  # name -> params instance
    constants: Callable  # (params, motor or None) -> the flat constants array
    default_preset: str = "default"
    forms: dict = field(default_factory=lambda: {"SDC": 0})  # model form -> code
    default_form: str = "SDC"
    form_help: str = ""  # how a message names the forms ("forms A, B, C, AB")
    form_labels: dict = field(default_factory=dict)  # form -> description ("SDC eq. 4.10")
    pitch: int = 2  # the angle swept, gridded and judged (0 = upright)
    rate: int = 3  # its rate
    position: int | None = 0  # the excursion reported (wheel angle, cart position), if any
    position_follows_pitch: bool = False  # initial x[position] = x[pitch] (TWR, thesis)
    measured: int = 4  # states 0..measured-1 are measured and fed back
    integral: int | None = None  # index of an integral state (x5 = int x1), if any
    integrand: int = 0  # the state it integrates
    motor: bool = False  # a DC motor model (plant.motor; its voltage is the input limit)
    may_be_zero: frozenset = frozenset()  # parameters that may be 0 (others > 0)
    capabilities: frozenset = frozenset()  # SOFT, ESTIMATOR, ITERATION, SDC_GAIN, EV3
    soft_state: State | None = None  # the soft constraint's input state, if SOFT
    # default controllability / observability grids: (n_states, "ctrb" | "obsv") ->
    # (pitch range deg, rate range deg/s, x6 range V or None)
    map_defaults: dict = field(default_factory=dict)
    map_help: dict = field(default_factory=dict)  # n_states -> what that map is
    table_grid: tuple = ((-20.0, 20.0, 1.0), (-130.0, 130.0, 5.0))  # lut: pitch, rate
    # the trace figure's panels (title, display unit, state index or "u" / "u_cmd"), in
    # the thesis's order; () -> every state, then the applied input
    panels: tuple = ()
    input_noun: str = "input"  # what the input limit bounds ("force")
    tag: str = ""  # the kernel's cache-name tag ("" -> the name)

    # ---- sizes
    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @property
    def input_unit(self) -> str:
        return self.inputs[0].unit

    @property
    def kernel_tag(self) -> str:
        return self.tag or f"{self.name}."

    def has(self, capability: str) -> bool:
        return capability in self.capabilities

    def state_names(self, n: int | None = None) -> list[str]:
        return [s.name for s in self.state_table(n)]

    def state_table(self, n: int | None = None) -> list[State]:
        """The simulated states (with the soft constraint's input state when n is one more)."""
        out = list(self.states)
        if n is not None and n == self.n_states + 1 and self.soft_state is not None:
            out.append(self.soft_state)
        return out

    def state_label(self, j: int) -> str:
        """How a figure or file names state ``j`` ("x3 pitch")."""
        return f"x{j + 1} {self.states[j].name.replace('_', ' ')}"

    def gain_unit(self, j: int) -> str:
        """The unit of gain K_(j+1) of u = -K x: input unit / state unit ("V/(rad/s)")."""
        su = self.state_table(self.n_states + 1)[j].unit
        return f"{self.input_unit}/{f'({su})' if (' ' in su or '/' in su) else su}"

    def trace_panels(self) -> list[tuple[str, str, Any, float]]:
        """(title, unit, state index or "u"/"u_cmd", scale from SI) of each trace panel."""
        if self.panels:
            return [(t, u, k, 180.0 / math.pi if u.startswith("deg") else 1.0)
                    for t, u, k in self.panels]
        out = []
        for j, st in enumerate(self.states):
            unit = ("deg" + st.unit[3:]) if st.angle and st.unit.startswith("rad") else st.unit
            out.append((self.state_label(j), unit, j,
                        180.0 / math.pi if st.angle else 1.0))
        return out + [(f"u applied {self.inputs[0].name.replace('_', ' ')}", self.input_unit,
                       "u", 1.0)]

    def position_unit(self) -> str:
        """The reported excursion's unit in summaries (deg for an angle)."""
        s = self.states[self.position]
        return "deg" if s.angle else s.unit

    def initial_state(self, pitch_deg: float, rate_deg_s: float, position0: float | None,
                      n: int | None = None) -> np.ndarray:
        """x(0) from the scenario's initial pitch, rate and position (``None``: the
        position follows the pitch, or 0)."""
        x = np.zeros(n or self.n_states)
        x[self.pitch] = math.radians(pitch_deg)
        x[self.rate] = math.radians(rate_deg_s)
        if self.position is not None:
            if position0 is None:
                x[self.position] = x[self.pitch] if self.position_follows_pitch else 0.0
            else:
                x[self.position] = position0
        return x

    def sdc_matrices(self, x, c, form: str | None = None, switch_deg: float = 10.0):
        """A(x), B(x) for one state (NumPy arrays)."""
        A = np.zeros((self.n_states, self.n_states))
        B = np.zeros((self.n_states, self.n_inputs))
        self.sdc(float(x[self.pitch]), float(x[self.rate]), c,
                 self.forms[form or self.default_form], math.radians(switch_deg), A, B)
        return A, B

    def dynamics(self, x, u, c) -> np.ndarray:
        """f(x, u) for one state (NumPy convenience)."""
        out = np.empty(self.n_states)
        self.f(np.asarray(x, dtype=float), np.atleast_1d(np.asarray(u, dtype=float)), c, out)
        return out


_PLANTS: dict[str, Plant] = {}
_CODES: list[str] = ["twr", "cartpole"]  # the built-in plants' codes, whatever loads first
_loaded = False


def register(plant: Plant) -> Plant:
    """Add a plant (a module calls this once at import; registering a name again
    replaces it); returns it."""
    _check(plant)
    if plant.name not in _CODES:
        _CODES.append(plant.name)
    _PLANTS[plant.name] = plant
    return plant


def _check(p: Plant) -> None:
    n = p.n_states
    for what, i in (("pitch", p.pitch), ("rate", p.rate)):
        if not 0 <= i < n:
            raise ValueError(f"plant {p.name!r}: {what} index {i} outside 0..{n - 1}")
    if not 1 <= p.measured <= n:
        raise ValueError(f"plant {p.name!r}: measured = {p.measured} outside 1..{n}")
    if p.integral is not None and p.integral != p.measured:
        raise ValueError(f"plant {p.name!r}: the integral state must follow the measured ones")
    if p.default_form not in p.forms:
        raise ValueError(f"plant {p.name!r}: default form {p.default_form!r} not in its forms")
    if SOFT in p.capabilities and (p.n_states != 5 or p.soft_state is None):
        raise ValueError(f"plant {p.name!r}: the soft constraint (models/soft.py) augments "
                         "a 5-state plant and needs its soft_state")
    if ITERATION in p.capabilities and p.name != "cartpole":
        raise ValueError(f"plant {p.name!r}: the iteration scheme (sim/iteration.py) is "
                         "written for the cart-pole's model only")
    if p.default_preset not in p.presets:
        raise ValueError(f"plant {p.name!r}: default preset {p.default_preset!r} unknown")


def load_plugins() -> None:
    """Import the built-in plants and those named by ``TWRCTL_PLANTS`` / entry points."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    _builtins()
    try:
        import_plugins(ENV, ENTRY_POINTS, "plant")
    except PlantError:
        _loaded = False
        raise


def import_plugins(env: str, group: str, what: str) -> None:
    """Import the modules the environment variable ``env`` names (comma-separated import
    paths or ``.py`` files) and the entry points of ``group``: how plants and controller
    kinds (:mod:`.kinds`) come from outside the package. PlantError names a module that
    does not import."""
    for mod in [m.strip() for m in os.environ.get(env, "").split(",") if m.strip()]:
        try:
            _import(mod, f"twrctl_{what}_")
        except (ImportError, OSError) as exc:
            raise PlantError(f"cannot import the {what} module {mod!r} that {env} "
                             f"names ({exc})") from None
    try:
        from importlib.metadata import entry_points
        for ep in entry_points(group=group):
            ep.load()
    except Exception:  # a broken third-party package must not stop the built-in ones
        pass


def _import(mod: str, prefix: str = "twrctl_plant_") -> None:
    """Import a module by its dotted path, or a ``.py`` file by its path."""
    if not mod.endswith(".py"):
        importlib.import_module(mod)
        return
    import sys
    from importlib import util
    path = os.path.abspath(mod)
    name = prefix + os.path.splitext(os.path.basename(path))[0]
    if name in sys.modules:
        return
    spec = util.spec_from_file_location(name, path)
    if spec is None or not os.path.isfile(path):
        raise ImportError(f"no file {path}")
    module = util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise


#: the environment variables naming plugin modules (plants, controller kinds)
PLUGIN_ENVS = (ENV, "TWRCTL_CONTROLLERS")


def plugin_files() -> list[str]:
    """The source files of the plant and controller modules ``TWRCTL_PLANTS`` and
    ``TWRCTL_CONTROLLERS`` name (found, not imported): what a cache of computed numbers
    must also be keyed by."""
    from importlib import util
    out = []
    for mod in (m.strip() for env in PLUGIN_ENVS for m in os.environ.get(env, "").split(",")):
        if not mod:
            continue
        if mod.endswith(".py"):
            out.append(os.path.abspath(mod))
            continue
        try:
            spec = util.find_spec(mod)
        except (ImportError, ValueError):
            continue
        if spec is not None and spec.origin and os.path.isfile(spec.origin):
            out.append(spec.origin)
    return out


def names() -> list[str]:
    """The registered plants' names (built-in first)."""
    load_plugins()
    return [n for n in _CODES if n in _PLANTS]


def _builtins() -> None:
    for mod in _BUILTIN:
        importlib.import_module(mod)


def get(name: str) -> Plant:
    """The plant registered as ``name``; KeyError naming the known ones (PlantError when a
    module named by ``TWRCTL_PLANTS`` cannot be imported)."""
    _builtins()
    if not isinstance(name, str):
        raise KeyError(f"a plant is named by a string, got {type(name).__name__}")
    if name in _PLANTS:  # (a built-in plant needs no plugin)
        return _PLANTS[name]
    load_plugins()
    try:
        return _PLANTS[name]
    except (KeyError, TypeError):
        raise KeyError(f"unknown plant {name!r} (known: {', '.join(_CODES)})") from None


def code(name: str) -> int:
    """A small integer per plant, fixed within a process (the kernel's configuration);
    the built-in plants keep 0 (twr) and 1 (cartpole)."""
    get(name)
    return _CODES.index(name)


def by_code(c: int) -> Plant:
    return get(_CODES[c])
