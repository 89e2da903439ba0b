"""What the API takes: scenarios (a path, a Scenario or a Problem), ``set=``
overrides, grids; and the optional packages its results convert to."""
from __future__ import annotations

import contextlib
import json
import weakref
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Sequence, Union

import numpy as np

PathLike = Union[str, Path]
Overrides = Union[None, str, Sequence[str], Mapping[str, Any]]

# the file each loaded scenario came from (for messages naming it); dropped with it
_SOURCES: dict[int, str] = {}


def need_package(package: str, what: str):
    """Import an optional package, or say which one is missing and how to get it."""
    import importlib

    try:
        return importlib.import_module(package)
    except ImportError as exc:
        raise ImportError(f"{what} needs the '{package}' package, which is not installed "
                          f"(pip install {package}, or pip install \"twrctl[frames]\")"
                          ) from exc



# ------------------------------------------------------------------ scenarios

def assignments(overrides: Overrides) -> list[str]:
    """``set=`` as ``--set`` strings: "path=value" items, or {path: value} (JSON is YAML)."""
    if overrides is None:
        return []
    if isinstance(overrides, str):
        return [overrides]
    if isinstance(overrides, Mapping):
        return [f"{k}={json.dumps(v, default=_plain)}" for k, v in overrides.items()]
    return [str(s) for s in overrides]


def _plain(v):
    """NumPy numbers and arrays as Python ones (``np.int64(5)`` -> 5), anything else as text."""
    return v.tolist() if hasattr(v, "tolist") else str(v)


def load_scenario(path: PathLike, set: Overrides = None):
    """Read, override and validate a scenario file.

    Parameters
    ----------
    path : str or Path
        The scenario YAML file, or ``"example:NAME"`` for a packaged example
        (``"example:thesis/twr-ev3-lqr"``; ``twrctl examples`` lists them).
    set : list of str or dict, optional
        Field overrides by dotted path, as ``twrctl --set`` takes them:
        ``["initial.pitch=87.2", "model=AB"]`` (values are read as YAML) or
        ``{"initial.pitch": 87.2, "model": "AB"}``. Angles are in degrees
        unless a unit says otherwise (``"0.5 rad"``).

    Returns
    -------
    scenario : Scenario
        The validated scenario (:class:`twrctl.io.schema.scenario.Scenario`, a
        pydantic model; ``scenario.model_dump()`` is every field with its
        default filled in).

    Raises
    ------
    ScenarioError
        If the file cannot be read, a field is misspelt or a value is out of
        range; the message names the file, the field and what was expected.

    See Also
    --------
    simulate, max_angle

    Examples
    --------
    >>> sc = twrctl.load_scenario("scenarios/thesis/twr-ev3-lqr.yaml",
    ...                           set={"initial.pitch": 20})
    >>> sc.initial.pitch
    20.0
    """
    from ..io.schema.examples import resolve
    from ..io.schema.scenario import load

    sc = load(resolve(path) if isinstance(path, str) else path, assignments(set))
    _remember(sc, str(path))
    return sc


def _remember(sc, source: str) -> None:
    key = id(sc)
    _SOURCES[key] = source
    weakref.finalize(sc, _SOURCES.pop, key, None)


def resolve_scenario(scenario, overrides: Overrides = None):
    """(Scenario, source) from a path or a Scenario, with the overrides applied."""
    from ..io.schema.scenario import Scenario, apply_override, resolved_dict, validate

    sets = assignments(overrides)
    if isinstance(scenario, (str, Path)):
        return load_scenario(scenario, sets), str(scenario)
    if not isinstance(scenario, Scenario):
        raise TypeError(f"expected a scenario path or a Scenario, got "
                        f"{type(scenario).__name__}")
    source = _SOURCES.get(id(scenario), "<scenario>")
    if not sets:
        return scenario, source
    raw = resolved_dict(scenario)
    for s in sets:
        raw = apply_override(raw, s)
    sc = validate(raw, source=source)
    _remember(sc, source)
    return sc, source


def resolve_problem(scenario, overrides: Overrides = None):
    """(Problem, Scenario or None, source) from a path, a Scenario or a Problem."""
    from ..sim.problem import Problem
    from ..sim.setup import problem_from_scenario

    if isinstance(scenario, Problem):
        if overrides:
            raise TypeError("set= applies to a scenario, not to a Problem (use "
                            "dataclasses.replace on the Problem)")
        return scenario, None, None
    sc, source = resolve_scenario(scenario, overrides)
    return problem_from_scenario(sc, source=source), sc, source


@contextlib.contextmanager
def input_errors():
    """A library ``ValueError`` about an argument (a grid, a state count) as the
    :class:`InputError` the command reports in the same words."""
    from ..io.guard.messages import InputError

    try:
        yield
    except InputError:
        raise
    except ValueError as exc:
        raise InputError(str(exc)) from None


def grid_text(grid) -> str | None:
    """A grid as the command line writes it: "LO:HI:STEP", "LO:HI:Nn" or (lo, hi, step)."""
    if grid is None or isinstance(grid, str):
        return grid
    lo, hi, step = grid
    return f"{float(lo)!r}:{float(hi)!r}:{float(step)!r}"

def data_frame(pd, index, columns: dict[str, np.ndarray], units: dict[str, str],
               units_in_names: bool, attrs: dict | None = None,
               index_units: dict[str, str] | None = None):
    """A DataFrame whose units are in ``df.attrs["units"]`` (or in the column names), and
    its index's in ``df.attrs["index_units"]``."""
    if units_in_names:
        columns = {f"{k} [{units[k]}]": v for k, v in columns.items()}
    df = pd.DataFrame(columns, index=index)
    df.attrs.update(attrs or {})
    df.attrs["units"] = {} if units_in_names else dict(units)
    df.attrs["index_units"] = dict(index_units or {})
    return df
