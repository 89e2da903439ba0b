"""``twrctl controllability-map``: rank maps of a scenario's SDC model (thesis 6.4)."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import List, Optional

import typer

from .jsondoc import emit
from .app import ForceOpt, SetOpt, UserError, app, console, guarded, load_scenario
from .out import escape
from .options import (FigureOpt, GridOpt, HiddenAlias, alias, check_figure,
                      progress, quiet)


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


def _trajectory_from_trace(path: Path, sc) -> tuple:
    from ..io.trace import read_trace
    from ..io.tracecheck import check_trace_matches

    tr = read_trace(path)
    check_trace_matches(tr, sc, path)
    label = (tr.get("scenario") or {}).get("name") or path.stem
    return tr["time"], tr["x"], label


def _trajectory_from_simulation(problem, sc) -> tuple:
    from ..sim.engine import simulate

    res = simulate(problem)
    label = f"{sc.name}, {problem.pitch_deg:g} deg ({res.verdict.outcome})"
    return res.t, res.x, label


def _axes(spec, x3, x4, x6):
    from ..analysis import ctrb as cm

    axes = cm.default_axes(spec.system, spec.n_states, spec.kind)
    given = {"x3": (x3, "deg"), "x4": (x4, "deg/s"), "x6": (x6, "V")}
    if x6 is not None and spec.dims != 3:
        raise UserError("--x6: applies to the 6-state soft-constrained system (--states 6)")
    out = []
    for ax in axes:
        text, units = given[ax.name]
        try:
            out.append(cm.parse_axis(text, ax.name, units, f"--{ax.name}") if text is not None
                       else ax)
        except ValueError as exc:
            raise UserError(str(exc)) from None
    return out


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
    from ..analysis import ctrb as cm
    from ..io.scenario import resolved_dict
    from ..report.maps import plot_map
    from ..sim.setup import problem_from_scenario

    figure = check_figure(alias(figure, png, "--png", "--figure"))
    no_figure = alias(no_figure, no_png, "--no-png", "--no-figure")
    if overlay is not None and simulate:
        raise UserError("--overlay and --simulate: give one trajectory, not both")
    if rtol is not None and not 0 < rtol < 1:
        raise UserError(f"--rtol: must be in (0, 1), got {rtol:g}")
    sc = load_scenario(scenario, sets)
    if simulate:
        from ..io.limits import check_run

        check_run(resolved_dict(sc), record=True, force=force, source=str(scenario))
    problem = problem_from_scenario(sc, source=str(scenario))
    if x6 is not None and states is None:  # x6: the soft constraint's augmented system
        states = problem.plant.n_states + 1
    kind = "obsv" if observability else "ctrb"
    if outputs is not None and not observability:
        raise UserError("--outputs: applies to --observability maps only")
    try:
        spec = cm.spec_from_problem(problem, kind=kind, n_states=states,
                                    outputs=parse_outputs(outputs), rtol=rtol)
    except cm.MapSpecError as exc:  # the library names its parameter; the user, a flag
        flag = {"n_states": "--states", "outputs": "--outputs"}.get(exc.parameter)
        raise UserError(f"{flag}: {exc.message}" if flag else str(exc)) from None
    except ValueError as exc:
        raise UserError(str(exc)) from None
    axes = _axes(spec, x3, x4, x6)
    from ..io.limits import MAX_MAP_CELLS, check_cells

    try:
        cm.check_size(spec, axes)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    check_cells([a.n for a in axes], " x ".join(f"--{a.name}" for a in axes), MAX_MAP_CELLS,
                force=force)
    traj = None
    if overlay is not None:
        traj = _trajectory_from_trace(overlay, sc)
    own = cm.spec_from_problem(problem).n_states  # the scenario's own system size
    suffix = kind if spec.n_states == own else f"{kind}-{spec.n_states}state"
    from ..io.targets import check_output, check_outputs

    inputs = [scenario, overlay]
    out = check_output(output or Path("results") / f"{scenario.stem}.{suffix}.h5",
                       inputs=inputs)
    out_png = figure or out.with_suffix(".png")

    check_outputs({"-o": out, "--figure": None if no_figure else out_png}, inputs)
    with progress("map", quiet(as_json), "{task.percentage:>3.0f} %") as prog:
        task = prog.add_task("map", total=None)
        result = cm.compute_map(spec, axes,
                                progress=lambda d, tot: prog.update(task, completed=d,
                                                                    total=tot))
    if simulate:
        traj = _trajectory_from_simulation(problem, sc)
    stats = None
    if traj is not None:
        import numpy as np

        t, x, label = traj
        x6v = x[:, 5] if x.shape[1] >= 6 else None
        try:
            stats = cm.overlay_stats(result, t, np.degrees(x[:, 2]), np.degrees(x[:, 3]), x6v,
                                     label=label)
        except ValueError as exc:
            raise UserError(f"{overlay or 'simulation'}: {exc}") from None
        result.overlay = stats
    import yaml

    resolved = resolved_dict(sc)
    cm.write_map(out, result, attrs={"scenario": yaml.safe_dump(resolved, sort_keys=False),
                                "scenario_json": json.dumps(resolved, default=str),
                                "scenario_name": sc.name, "scenario_file": str(scenario)})
    files = [out]
    if not no_figure:
        plot_map(result, out_png, title=f"{sc.name}: {spec.describe()}")
        files.append(out_png)
    if as_json:
        summary = result.summary()
        summary["output"] = str(out)
        summary["figure"] = None if no_figure else str(out_png)
        if stats is not None:
            summary["trajectory"] = {k: v for k, v in stats.items()
                                     if k not in ("t", "coords", "deficient")}
        emit("controllability-map", summary)
        return
    _print(result, files, stats)
