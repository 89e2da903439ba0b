"""``twrctl sweep-angle``: the maximum stabilisable initial pitch of a scenario."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from ..io.guard import interrupts
from ..io.guard.targets import check_outputs
from .app import ForceOpt, SetOpt, announce_compile, app, guarded, scenario_inputs
from ..api.jsondoc import dumps, emit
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
    from ..io.guard.limits import check_jobs
    check_jobs(jobs)

    if jobs is not None and jobs > 1:
        # workers asked for start up on the other cores while this process does (the
        # default judges its first run here and forks a pool only when the rest would pay
        # for it: measured, workers started ahead for every sweep gained nothing on the
        # main command and cost a short search its worker's start-up)
        def warm():  # in a worker: the kernel of this scenario, if cached
            from ..io.schema.scenario import load
            from ..sim.setup import problem_from_scenario
            from ..sim.warmup import preload
            preload(problem_from_scenario(load(scenario, sets or []), source=str(scenario)))
        prestart(jobs, warm)
    from ..api.sweep import AngleSearch, plan_sweep
    from ..io.guard.atomic import write_text

    figure = check_figure(alias(figure, plot, "--plot", "--figure"))
    out = output or Path("results") / f"{scenario.stem}.sweep.json"
    check_outputs({"-o": out, "--figure": figure}, inputs=[scenario])
    plan = plan_sweep(scenario, set=sets, lo=lo, hi=hi, tol=tol, coarse_step=coarse_step,
                      jobs=jobs, force=force, names=("--lo", "--hi", "--tol", "--coarse-step"))
    sc = plan.scenario
    check_outputs({"-o": out, "--figure": figure}, scenario_inputs(scenario, sc))  # its table
    announce_compile(plan.problem)
    with progress("sweep", quiet(as_json), "{task.completed} runs") as prog:
        task = prog.add_task("sweep", total=None)
        tried: list = []
        try:
            res = plan.run(lambda d, tot: prog.update(task, completed=d, total=tot), tried)
        except KeyboardInterrupt:  # keep the verdicts already paid for
            interrupts.acknowledge()
            write_text(out, dumps(AngleSearch.command, plan.interrupted(tried, out), indent=2))
            line(f"the {len(tried)} verdicts so far are in {out}", err=True)
            raise
    if figure is not None:
        from ..report.sweep import plot_sweep
        plot_sweep(res.raw, figure, title=sc.name)
    data = res.document(out, figure)
    write_text(out, dumps(res.command, data, indent=2))
    if as_json:
        emit(res.command, data)
        return
    _print(res, sc, out, figure)


def _print(res, sc, out, figure) -> None:
    """Every tried angle, the note, the answer."""
    from ..sim.result import Verdict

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
