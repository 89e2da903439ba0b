"""``twrctl simulate``: one run of a scenario, its summary and its HDF5 trace."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from ..io.guard.targets import check_output
from .app import ForceOpt, SetOpt, announce_compile, app, console, guarded, scenario_inputs
from ..api.jsondoc import emit


@app.command("simulate")
@guarded
def simulate_cmd(
    scenario: Path = typer.Argument(..., help="Scenario YAML file."),
    output: Optional[Path] = typer.Option(None, "-o", "--output",
                                          help="HDF5 trace (default results/<scenario>.h5)."),
    sets: Optional[List[str]] = SetOpt,
    as_json: bool = typer.Option(False, "--json", help="Print a JSON document (twrctl "
                                                       "schema simulate)."),
    no_trace: bool = typer.Option(False, "--no-trace", help="Do not write a trace file."),
    record_every: Optional[int] = typer.Option(None, help="Record every N-th step."),
    force: bool = ForceOpt,
):
    """Simulate one scenario, print a summary and write an HDF5 trace."""
    from ..api.simulation import simulate

    out = None if no_trace else check_output(
        output or Path("results") / f"{scenario.stem}.h5", inputs=[scenario])

    def prepare(problem, sc):
        if out is not None:  # nor the table the scenario names, before any work
            check_output(out, inputs=scenario_inputs(scenario, sc))
        announce_compile(problem)
    sim = simulate(scenario, set=sets, record=not no_trace, record_every=record_every,
                   force=force, prepare=prepare)
    if out is not None:  # h5py only for a trace
        sim.write_trace(out)
    if as_json:
        emit(sim.command, sim.document(out))
        return
    _print(sim, out)


def _print(sim, out) -> None:
    """The run's summary as a table."""
    from rich.markup import escape
    from rich.table import Table

    result, problem = sim.raw, sim.problem
    plant = problem.plant
    unit = plant.input_unit
    t = Table(title=escape(sim.scenario.name), show_header=False)
    colour = "green" if result.verdict.stabilised else "red"
    t.add_row("verdict", f"[{colour}]{result.verdict.outcome}[/] "
              f"(t = {result.verdict.time:.4g} s)" if result.verdict.time is not None
              else result.verdict.outcome)
    t.add_row("", escape(result.verdict.reason))
    t.add_row("peak pitch", f"{result.metrics['peak_pitch_deg']:.3f} deg")
    t.add_row("peak pitch rate", f"{result.metrics['peak_pitch_rate_deg_s']:.1f} deg/s")
    from ..sim.metrics import metric_keys
    keys = metric_keys(problem.system, problem.is_soft)
    if problem.is_soft:  # the controller commands w = dx6/dt; the motors get phi(x6)
        t.add_row("peak applied voltage", f"{result.metrics[keys['u']]:.3f} V")
        t.add_row("peak x6 / peak w", f"{result.metrics['peak_x6_V']:.4g} V / "
                  f"{result.metrics[keys['u_cmd']]:.4g} V/s")
    else:
        t.add_row("peak input (commanded / applied)",
                  f"{result.metrics[keys['u_cmd']]:.3f} / {result.metrics[keys['u']]:.3f} "
                  f"{unit}")
    conds = cond_summary(result.solver_stats)
    if conds:
        t.add_row("largest cond(P)", conds)
    held = result.metrics.get("held_steps")
    if held:  # on_solver_failure: hold
        t.add_row("held gain", f"{held} steps, from t = {result.metrics['first_held_s']:.4g} s "
                  f"(longest {result.metrics['longest_hold_s']:.4g} s)")
    settle = result.metrics["settling_time_s"]  # the last time outside the settling band
    t.add_row("settling time", f"{settle:.3f} s" if result.verdict.stabilised else
              f"not settled (outside the band at {settle:.3f} s)")
    if keys["position"] is not None:  # the wheel's or the cart's excursion
        import math
        ps = plant.states[plant.position]
        pos = result.metrics[keys["position"]]
        pos = math.degrees(pos) if ps.angle else pos
        t.add_row(f"{ps.name.split('_')[0]} excursion", f"{pos:.3f} {plant.position_unit()}")
    if out:
        t.add_row("trace", escape(str(out)))
    console.print(t)


#: solver_stats prefix -> the Riccati equation it counts (twrctl.sim.engine)
CARES = {"care": "control CARE", "k5_care": "K5 CARE", "kalman_care": "Kalman CARE",
         "care_extended": "the extended-precision steps"}


def cond_summary(stats: dict) -> str:
    """The largest cond(P) of each Riccati equation the run solved, each named (the
    verdict's "largest cond(P)" is that of its extended-precision steps, one of them)."""
    parts = [f"{what} {stats[f'{key}_max_cond_P']:.3g}" for key, what in CARES.items()
             if stats.get(f"{key}_max_cond_P") is not None]
    return ", ".join(parts)
