"""``twrctl design``: K, P, the closed-loop poles and the model they come from, as
``control.lqr`` reports them."""
from __future__ import annotations

import math
from pathlib import Path
from typing import List, Optional

import typer

from ..api.jsondoc import dumps, emit
from .app import SetOpt, UserError, app, console, guarded

_AT_KEYS = {"pitch": "pitch", "rate": "pitch_rate", "x6": "x6"}  # twrctl.design(state=)


def parse_at(text: str | None) -> dict[str, float]:
    """``"pitch=10,rate=-30"`` (deg, deg/s; ``x6=`` in V) -> the ``state=`` of
    :func:`twrctl.design`."""
    out: dict[str, float] = {}
    for item in (text or "").replace(" ", "").split(","):
        if not item:
            continue
        key, sep, val = item.partition("=")
        if not sep or key not in _AT_KEYS:
            raise UserError(f"--at: expected pitch=DEG,rate=DEG_S (and x6=V), got {item!r}")
        try:
            v = float(val)
        except ValueError:
            raise UserError(f"--at: {key} must be a number, got {val!r}") from None
        if not math.isfinite(v):
            raise UserError(f"--at: {key} must be finite, got {val!r}")
        out[_AT_KEYS[key]] = v
    return out


def _matrix(name: str, M, unit: str = "") -> str:
    import numpy as np

    body = np.array2string(np.asarray(M), precision=6, suppress_small=False,
                           max_line_width=140, separator="  ")
    return f"{name}{(' [' + unit + ']') if unit else ''} =\n{body}"


def _poles(z) -> str:
    return ", ".join(f"{p.real:.6g}" + (f" {'+' if p.imag >= 0 else '-'} {abs(p.imag):.6g}j"
                                        if p.imag else "") for p in z)


def _write(output: Path, d, data: dict) -> None:
    """The design as ``-o`` names it: the --json document, or a MATLAB .mat file."""
    if output.suffix.lower() == ".mat":
        from ..io.export.matlab import save_mat

        mat = {k: v for k, v in data.items()
               if k not in ("closed_loop_poles", "output", "estimator")}
        if d.estimator is not None:
            mat["estimator"] = {k: v for k, v in d.estimator.items() if k != "poles"}
        mat["closed_loop_poles"] = d.poles.astype(complex)
        save_mat(output, mat)
    else:
        from ..io.guard.atomic import write_text

        write_text(output, dumps(d.command, data, indent=2) + "\n")


@app.command("design")
@guarded
def design_cmd(
    scenario: Path = typer.Argument(..., help="Scenario YAML file."),
    at: Optional[str] = typer.Option(None, "--at", metavar="pitch=DEG,rate=DEG_S",
                                     help="State of the frozen model (default the "
                                          "upright); x6=V with the soft constraint."),
    sets: Optional[List[str]] = SetOpt,
    output: Optional[Path] = typer.Option(None, "-o", "--output",
                                          help="Also write the design: .json (the --json "
                                               "document) or .mat (MATLAB)."),
    as_json: bool = typer.Option(False, "--json", help="Print the JSON document (twrctl "
                                                       "schema design)."),
):
    """Print K, P, the closed-loop poles and the model (A, B) of the LQR design.

    As control.lqr reports it: u = -K x, x in SI units (rad, rad/s, m, m/s)."""
    from ..api.designs import design

    state = parse_at(at)
    if output is not None and output.suffix.lower() not in (".json", ".mat"):
        raise UserError(f"-o {output}: expected a .json or .mat file")
    if output is not None:
        from ..io.guard.targets import check_output

        check_output(output, inputs=[scenario])
    d = design(scenario, set=sets, state=state)
    data = d.document(output)
    if output is not None:
        _write(output, d, data)
    if as_json:
        emit(d.command, data)
        return
    console.print(f"[bold]{d.scenario}[/] ({d.controller})", highlight=False)
    console.print(f"linearisation: {d.linearisation}", highlight=False)
    console.print(f"states: {', '.join(f'{n} [{u}]' for n, u in zip(d.states, d.state_units))}"
                  f"; inputs: {', '.join(d.inputs)} [{d.input_units}]", highlight=False)
    for name, M in (("A", d.A), ("B", d.B), ("Q", d.Q), ("R", d.R), ("K", d.K), ("P", d.P)):
        console.print(_matrix(name, M), highlight=False)
    console.print(f"closed-loop poles (eig(A - B K)) [1/s]: {_poles(d.poles)}",
                  highlight=False)
    if d.estimator is not None:
        e = d.estimator
        console.print(f"Kalman filter on x1..x4, C = I ({e['riccati']}):", highlight=False)
        for name in ("Qk", "Rk", "L", "Pk"):
            console.print(_matrix(name, e[f"{name}_si"]), highlight=False)
        z = [complex(p["real_per_s"], p["imag_rad_s"]) for p in e["poles"]]
        console.print(f"filter poles (eig(A4 - L)) [1/s]: {_poles(z)}", highlight=False)
    if output is not None:
        console.print(f"design written to {output}", highlight=False)
