"""``twrctl sweep-angle``: the maximum stabilisable initial pitch of a scenario."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from ..io import interrupts
from ..io.targets import check_outputs
from .app import (ForceOpt, SetOpt, announce_compile, app, guarded, load_scenario,
                  scenario_inputs)
from .jsondoc import dumps, emit
from .options import FigureOpt, HiddenAlias, alias, check_figure, progress, quiet
from .out import line


@app.command("sweep-angle")
@guarded
def sweep_angle_cmd(
    scenario: Path = typer.Argument(..., help="Scenario YAML file."),
    lo: Optional[float] = typer.Option(None, help="Lowest pitch in deg (default sweep.lo)."),
    hi: Optional[float] = typer.Option(None, help="Highest pitch in deg (default sweep.hi)."),
    tol: Optional[float] = typer.Option(None, help="Resolution in deg (default sweep.tol)."),
    coarse_step: Optional[float] = typer.Option(None, help="Coarse scan step in deg."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j",
                                       help="Processes judging runs: this one and N-1 "
                                            "workers started with the command (default: "
                                            "this one, and a pool of the free cores once "
                                            "the first run shows that one pays)."),
    sets: Optional[List[str]] = SetOpt,
    as_json: bool = typer.Option(False, "--json", help="Print the JSON document "
                                                       "(twrctl schema sweep-angle)."),
    output: Optional[Path] = typer.Option(None, "-o", "--output",
                                          help="JSON file of every tried angle "
                                               "(default results/<scenario>.sweep.json)."),
    figure: Optional[Path] = FigureOpt("none unless given"),
    plot: Optional[Path] = HiddenAlias("--plot"),
    force: bool = ForceOpt,
):
    """Find the maximum stabilisable initial pitch (coarse scan, then bisection)."""
    from ..analysis.parallel import prestart
    from ..io.limits import check_jobs
    check_jobs(jobs)

    if jobs is not None and jobs > 1:
        # workers asked for start up on the other cores while this process does (the
        # default judges its first run here and forks a pool only when the rest would pay
        # for it: measured, workers started ahead for every sweep gained nothing on the
        # main command and cost a short search its worker's start-up)
        def warm():  # in a worker: the kernel of this scenario, if cached
            from ..io.scenario import load
            from ..sim.setup import problem_from_scenario
            from ..sim.warmup import preload
            preload(problem_from_scenario(load(scenario, sets or []), source=str(scenario)))
        prestart(jobs, warm)
    from ..analysis.sweep import max_angle
    from ..io.atomic import write_text
    from ..io.limits import check_run, check_sweep
    from ..io.scenario import resolved_dict
    from ..sim.result import Verdict
    from ..sim.setup import problem_from_scenario

    figure = check_figure(alias(figure, plot, "--plot", "--figure"))
    out = output or Path("results") / f"{scenario.stem}.sweep.json"
    check_outputs({"-o": out, "--figure": figure}, inputs=[scenario])
    sc = load_scenario(scenario, sets)
    sw = sc.sweep
    lo, hi, tol, coarse_step = check_sweep(
        sw.lo if lo is None else lo, sw.hi if hi is None else hi,
        sw.tol if tol is None else tol, sw.coarse_step if coarse_step is None else coarse_step,
        force=force)
    check_run(resolved_dict(sc), record=False, force=force, source=str(scenario))
    check_outputs({"-o": out, "--figure": figure}, scenario_inputs(scenario, sc))  # its table
    problem = problem_from_scenario(sc, source=str(scenario))
    announce_compile(problem)
    with progress("sweep", quiet(as_json), "{task.completed} runs") as prog:
        task = prog.add_task("sweep", total=None)
        tried: list = []
        try:
            res = max_angle(problem, lo=lo, hi=hi, tol=tol, coarse_step=coarse_step,
                            jobs=jobs, trials=tried,
                            progress=lambda d, tot: prog.update(task, completed=d, total=tot))
        except KeyboardInterrupt:  # keep the verdicts already paid for
            interrupts.acknowledge()
            partial = {"scenario": sc.name, "interrupted": True, "max_angle_deg": None,
                       "first_unstable_deg": None, "lo_deg": lo, "hi_deg": hi, "tol_deg": tol,
                       "monotone": True, "note": "interrupted before the search ended",
                       "trials": [t.as_dict() for t in sorted(tried,
                                                             key=lambda t: t.angle_deg)],
                       "output": str(out)}
            write_text(out, dumps("sweep-angle", partial, indent=2))
            line(f"the {len(tried)} verdicts so far are in {out}", err=True)
            raise
    data = {"scenario": sc.name, **res.as_dict()}
    if sc.reference.max_angle_deg is not None:
        data["thesis_max_angle_deg"] = sc.reference.max_angle_deg
    data["output"] = str(out)
    if figure is not None:
        from ..report.sweep import plot_sweep
        plot_sweep(res, figure, title=sc.name)
        data["figure"] = str(figure)
    write_text(out, dumps("sweep-angle", data, indent=2))
    if as_json:
        emit("sweep-angle", data)
        return
    for tr in sorted(res.trials, key=lambda t: t.angle_deg):
        ok = tr.outcome == Verdict.STABILISED
        line(f"  {tr.angle_deg:7.2f} deg  ", ("ok", "green") if ok else (str(tr.outcome), "red"))
    if res.note:
        line(("note:", "yellow"), f" {res.note}")
    line(f"tried angles saved to {out}" + (f", picture {figure}" if figure else ""))
    ans = "none (the lowest angle fails)" if res.max_angle_deg is None else \
        f"{res.max_angle_deg:g} deg"
    ref = (f"  (thesis: {sc.reference.max_angle_deg:g} deg)"
           if sc.reference.max_angle_deg is not None else "")
    line((f"maximum stabilisable initial pitch: {ans}", "bold"), ref)
