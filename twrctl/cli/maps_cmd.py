"""``twrctl controllability-map``: rank maps of a scenario's SDC model (thesis 6.4)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import List, Optional

import typer

from ..api.jsondoc import emit
from .app import ForceOpt, SetOpt, UserError, app, console, guarded
from .out import escape
from .options import FigureOpt, GridOpt, HiddenAlias, alias, check_figure, progress, quiet


def parse_outputs(text: str | None) -> tuple[int, ...] | None:
    """``"1,4"`` -> (0, 3): measured states, numbered like the thesis (x1..x6)."""
    if text is None:
        return None
    try:
        out = tuple(int(s) - 1 for s in text.replace(" ", "").split(",") if s)
    except ValueError:
        raise UserError(f"--outputs: expected state numbers such as 1,4, got {text!r}") from None
    if len(set(out)) != len(out):
        raise UserError(f"--outputs: a state is listed twice in {text!r}")
    return out


#: the words of the map's messages: this command's flags (twrctl.api.maps.plan_map)
FLAGS = {"x3": "--x3", "x4": "--x4", "x6": "--x6", "states": "--states",
         "outputs": "--outputs", "rtol": "--rtol", "observability": "--observability"}


def _simulated(plan) -> tuple:
    """(t, x, label) of the scenario's own run (``--simulate``)."""
    from ..sim.engine import simulate

    res = simulate(plan.problem)
    label = f"{plan.scenario.name}, {plan.problem.pitch_deg:g} deg ({res.verdict.outcome})"
    return res.t, res.x, label


def _pct(k: int, n: int) -> str:
    return f"{k} ({100.0 * k / n:.1f} %)" if n else str(k)


def _print(result, files, stats) -> None:
    from rich.table import Table

    from ..analysis import ctrb as cm

    s = result.summary()
    n = s["cells"]
    t = Table(title=result.spec.describe(), show_header=False, title_justify="left")
    t.add_row("grid", ", ".join(f"{a.name} {a.text()} {a.units}" for a in result.axes)
              + f"  ({n} cells, {s['wall_time_s']:.2f} s)")
    t.add_row("tolerance", s["tolerance_rule"])
    t.add_row("rank", ", ".join(f"{k}: {_pct(v, n)}" for k, v in
                                sorted(s["rank_counts"].items(), reverse=True)))
    t.add_row("rank loss", "; ".join(f"{k} {_pct(v, n)}" for k, v in s["classes"].items()
                                     if v and k != "full") or "none")
    for k, v in s["classes"].items():
        if v and k != "full":
            t.add_row("", f"{k}: {cm.CLASS_HELP[k]}")
    at = ", ".join(f"{a.name} = {a.values()[i]:.3g}" for a, i in
                   zip(result.axes, result.nearest_origin()))
    t.add_row("upright", f"rank {s['upright_rank']} at {at}")
    if s["min_abs_x4_deficient_deg_s"] is not None:
        t.add_row("", f"rank first lost at |x4| = {s['min_abs_x4_deficient_deg_s']:.4g} deg/s")
    if s["sigma_ratio_range"]:
        lo, hi = s["sigma_ratio_range"]
        t.add_row("sigma ratio", f"{lo:.3g} .. {hi:.3g}")
    if stats is not None:
        frac = stats["fraction_deficient"]
        t.add_row("trajectory", f"{escape(str(stats['label']))}: "
                  f"{_pct(stats['deficient_cells'], stats['inside'])}"
                  f" of the samples inside the map lie in rank-deficient cells"
                  + (f"; {stats['outside']} of {stats['samples']} samples are outside the map"
                     if stats["outside"] else ""))
        by = {k: v for k, v in stats["cells_by_class"].items() if v and k != "full"}
        if by:
            t.add_row("", "by cause: " + ", ".join(f"{k} {v}" for k, v in by.items()))
        t.add_row("", f"at the samples themselves: "
                  f"{100 * stats['fraction_deficient_at_samples']:.1f} % rank deficient"
                  + (f", first at t = {stats['first_deficient_time_s']:.4g} s"
                     if stats["first_deficient_time_s"] is not None else ""))
        if math.isnan(frac):
            t.add_row("", "[yellow]no sample lies inside the map: widen the grid[/]")
    t.add_row("files", escape(", ".join(str(f) for f in files)))
    console.print(t)


@app.command("controllability-map")
@guarded
def controllability_map(
    scenario: Path = typer.Argument(..., help="Scenario YAML file (plant and model form)."),
    x3: Optional[str] = GridOpt("--x3", "Pitch grid in deg (default -90:90:401n; 61 values "
                                        "for 6 states)."),
    x4: Optional[str] = GridOpt("--x4", "Pitch-rate grid in deg/s (default: the thesis's "
                                        "range, e.g. -1e5:1e5:401n for the TWR)."),
    x6: Optional[str] = GridOpt("--x6", "Soft-constraint state grid in V of the 6-state "
                                        "system (default -1e16:1e16:61n); implies --states 6."),
    observability: bool = typer.Option(False, "--observability",
                                       help="Map the observability matrix [C; CA; ...] "
                                            "(C = I as the thesis, or --outputs)."),
    outputs: Optional[str] = typer.Option(None, "--outputs", metavar="I,J",
                                          help="Measured states for --observability, e.g. "
                                               "1,4 (wheel encoder and gyro)."),
    states: Optional[int] = typer.Option(None, "--states",
                                         help="States of the system mapped, one the plant "
                                              "offers: TWR 5 (thesis), 4 (without x5) or 6 "
                                              "(soft constraint; the default when "
                                              "saturation.kind is soft); cart-pole 4."),
    rtol: Optional[float] = typer.Option(None, "--rtol",
                                         help="Relative rank tolerance (default MATLAB's "
                                              "max(size) * eps(sigma_max))."),
    overlay: Optional[Path] = typer.Option(None, "--overlay",
                                           help="Draw this HDF5 trace's path on the map."),
    simulate: bool = typer.Option(False, "--simulate",
                                  help="Simulate the scenario and draw its path."),
    output: Optional[Path] = typer.Option(None, "-o", "--output",
                                          help="HDF5 file (default results/<scenario>.ctrb.h5"
                                               " or .obsv.h5)."),
    figure: Optional[Path] = FigureOpt("default: the HDF5 path with .png"),
    no_figure: bool = typer.Option(False, "--no-figure", help="Do not draw the picture."),
    png: Optional[Path] = HiddenAlias("--png"),
    no_png: bool = typer.Option(False, "--no-png", hidden=True),
    sets: Optional[List[str]] = SetOpt,
    as_json: bool = typer.Option(False, "--json", help="Print the JSON document (twrctl "
                                                       "schema controllability-map)."),
    force: bool = ForceOpt,
):
    """Rank of the controllability (or observability) matrix of A(x), B(x) over a grid.

    Each cell also gets the smallest singular value relative to the largest, the
    exact rank and the rank the zero pattern allows, so a loss of rank is told
    apart as numerical (tolerance swamped by the size of A(x)) or structural.
    """
    from ..api.inputs import load_scenario
    from ..api.maps import plan_map, trace_trajectory

    figure = check_figure(alias(figure, png, "--png", "--figure"))
    no_figure = alias(no_figure, no_png, "--no-png", "--no-figure")
    if overlay is not None and simulate:
        raise UserError("--overlay and --simulate: give one trajectory, not both")
    if rtol is not None and not 0 < rtol < 1:
        raise UserError(f"--rtol: must be in (0, 1), got {rtol:g}")
    sc = load_scenario(scenario, sets)  # (remembers its file, for the messages)
    if simulate:
        from ..io.guard.limits import check_run
        from ..io.schema.scenario import resolved_dict

        check_run(resolved_dict(sc), record=True, force=force, source=str(scenario))
    chosen = parse_outputs(outputs)
    plan = plan_map(sc, observability=observability, states=states, x3=x3, x4=x4, x6=x6,
                    outputs=None if chosen is None else [i + 1 for i in chosen], rtol=rtol,
                    force=force, names=FLAGS)
    traj = None if overlay is None else trace_trajectory(overlay, sc)
    from ..io.guard.targets import check_output, check_outputs

    inputs = [scenario, overlay]
    out = check_output(output or Path("results") / f"{scenario.stem}.{plan.suffix}.h5",
                       inputs=inputs)
    out_png = None if no_figure else figure or out.with_suffix(".png")
    check_outputs({"-o": out, "--figure": out_png}, inputs)
    with progress("map", quiet(as_json), "{task.percentage:>3.0f} %") as prog:
        task = prog.add_task("map", total=None)
        m = plan.compute(lambda d, tot: prog.update(task, completed=d, total=tot))
    if simulate:
        traj = _simulated(plan)
    if traj is not None:
        m.overlay_points(*traj, name=str(overlay or "simulation"))
    m.save(out)
    if out_png is not None:
        from ..report.maps import plot_map

        plot_map(m.raw, out_png, title=f"{sc.name}: {plan.spec.describe()}")
    if as_json:
        emit(m.command, m.document(out, out_png))
        return
    _print(m.raw, [f for f in (out, out_png) if f is not None], m.raw.overlay)
