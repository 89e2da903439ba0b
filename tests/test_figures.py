"""Figures in the format the suffix names (by the files' magic bytes), and legends and
titles that never cover data or run past two lines (checked with matplotlib's renderer)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from twrctl.analysis import ctrb as cm
from twrctl.report import maps, sweep, traces
from twrctl.analysis import roa as aroa
from twrctl.analysis import study as st
from twrctl.analysis.cache import open_cache
from twrctl.analysis.executors import LocalExecutor
from twrctl.analysis.sweep import SweepResult, Trial
from twrctl.cli.main import app
from twrctl.io.schema.scenario import load, resolved_dict
from twrctl.io.hdf5.trace import write_trace
from twrctl.sim.engine import simulate
from twrctl.sim.setup import problem_from_scenario

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "scenarios" / "thesis"
runner = CliRunner()
MAGIC = {"png": (b"\x89PNG\r\n\x1a\n",), "pdf": (b"%PDF-",), "svg": (b"<?xml", b"<svg")}
LONG = ("a deliberately long title naming the scenario, the controller, the saturation, "
        "the motor, the supply voltage, the grid and what else a user may put in a title "
        "that a figure of ordinary width cannot hold on one line or even on two lines")


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    sc = load(THESIS / "twr-ev3-lqr.yaml", ["simulation.duration=2",
                                            "simulation.record_every=20"])
    res = simulate(problem_from_scenario(sc))
    return write_trace(tmp_path_factory.mktemp("f") / "t.h5", res, resolved_dict(sc))


@pytest.mark.parametrize("fmt", ["png", "pdf", "svg"])
def test_plot_writes_the_format_its_suffix_names(trace, tmp_path, fmt):
    out = tmp_path / f"a.{fmt.upper() if fmt == 'pdf' else fmt}"  # suffixes are case-blind
    r = runner.invoke(app, ["plot", str(trace), "-o", str(out)])
    assert r.exit_code == 0, r.output
    head = out.read_bytes()[:16]
    assert head.startswith(MAGIC[fmt]), head
    others = [m for f, ms in MAGIC.items() if f != fmt for m in ms]
    assert not any(head.startswith(m) for m in others)


@pytest.mark.parametrize("name", ["a.jpg", "a", "a.png.bak"])
def test_unknown_suffix_is_refused_before_any_work(trace, tmp_path, name):
    r = runner.invoke(app, ["plot", str(trace), "-o", str(tmp_path / name)])
    assert r.exit_code == 2 and "use .png, .pdf, .svg" in r.output
    assert not list(tmp_path.iterdir())
    r = runner.invoke(app, ["sweep-angle", str(THESIS / "cartpole-lqr.yaml"), "--figure",
                            str(tmp_path / name), "-o", str(tmp_path / "s.json")])
    assert r.exit_code == 2 and not list(tmp_path.iterdir())  # refused before the sweep


# ------------------------------------------------------------------ layout checks

def _texts_ok(fig) -> None:
    """Titles at most two lines, inside the figure; every text (tick labels and their
    offsets too) reads as plain text, as TeX parsing is off: no ``$\\mathdefault{..}$``."""
    from matplotlib.text import Text

    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    for t in fig.findobj(Text):
        assert "\\mathdefault" not in t.get_text() and "$" not in t.get_text(), t.get_text()
    box = fig.bbox
    titles = [t for t in (fig._suptitle, fig._supxlabel) if t is not None]
    titles += [a.title for a in fig.get_axes()]
    for t in titles:
        text = t.get_text()
        if not text:
            continue
        assert len(text.split("\n")) <= 2, text
        e = t.get_window_extent(r)
        assert e.x0 >= box.x0 - 1 and e.x1 <= box.x1 + 1, (text, e, box)


def _data_boxes(fig, r):
    """Display boxes of what each axes draws: its data area (heat maps fill it), bars,
    and the points of its lines."""
    out = []
    for a in fig.get_axes():
        if a.name == "3d" or not a.get_visible():
            continue
        if a.collections and any(type(c).__name__ == "QuadMesh" for c in a.collections):
            out.append(("heat map", a.get_window_extent(r)))
        for p in a.patches:
            out.append(("bar", p.get_window_extent(r)))
        for ln in a.get_lines():
            xy = ln.get_xydata()
            if len(xy):
                pts = a.transData.transform(np.asarray(xy, float))
                out.append(("line", pts[np.isfinite(pts).all(axis=1)]))
    return out


def _legends_clear(fig) -> None:
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    legends = list(fig.legends) + [a.get_legend() for a in fig.get_axes() if a.get_legend()]
    assert legends, "no legend to check"
    for leg in legends:
        lb = leg.get_window_extent(r)
        assert fig.bbox.x0 - 1 <= lb.x0 and lb.x1 <= fig.bbox.x1 + 1  # inside the figure
        assert fig.bbox.y0 - 1 <= lb.y0 and lb.y1 <= fig.bbox.y1 + 1
        for kind, d in _data_boxes(fig, r):
            if kind == "line":
                inside = ((d[:, 0] > lb.x0) & (d[:, 0] < lb.x1) & (d[:, 1] > lb.y0)
                          & (d[:, 1] < lb.y1))
                assert not inside.any(), "a legend covers a line's data"
            else:
                assert not lb.overlaps(d), f"a legend covers a {kind}"


@pytest.mark.parametrize("n", [2, 6])
def test_trace_figure_legend_and_long_title(trace, n):
    labels = ["one", "two"] if n == 2 else [f"{k}: {LONG[:90]}" for k in range(n)]
    fig = traces.traces_figure([trace] * n, labels=labels, title=LONG + LONG)
    _texts_ok(fig)
    _legends_clear(fig)
    assert fig._suptitle.get_text().endswith("\u2026")  # cut, not run off the figure


def test_map_figure_legends_and_titles():
    sc = load(THESIS / "twr-ev3-freezing-A.yaml", ["simulation.duration=2"])
    problem = problem_from_scenario(sc)
    spec = cm.spec_from_problem(problem)
    axes = [cm.parse_axis("-90:90:31n", "x3", "deg"), cm.parse_axis("-1e5:1e5:31n", "x4",
                                                                   "deg/s")]
    res = cm.compute_map(spec, axes)
    sim = simulate(problem.with_pitch(60))
    res.overlay = cm.overlay_stats(res, sim.t, np.degrees(sim.x[:, 2]), np.degrees(sim.x[:, 3]),
                                   label=sc.name + ", 60 deg, a long trajectory label")
    fig = maps.map_figure(res, title=f"{sc.name}: {spec.describe()}")
    _texts_ok(fig)
    _legends_clear(fig)


def test_six_state_map_figure_titles():
    sc = load(THESIS / "twr-ev3-freezing-A-soft-8v3.yaml")
    spec = cm.spec_from_problem(problem_from_scenario(sc), n_states=6)
    axes = [cm.parse_axis("-90:90:7n", "x3", "deg"), cm.parse_axis("-200:200:7n", "x4", "deg/s"),
            cm.parse_axis("-1e16:1e16:5n", "x6", "V")]
    fig = maps.map_figure(cm.compute_map(spec, axes), title=f"{sc.name}: {spec.describe()}")
    _texts_ok(fig)
    _legends_clear(fig)


def test_sweep_figure_legend_and_title():
    trials = [Trial(a, "stabilised" if a <= 42.9 else "diverged", 1.0, ph) for a, ph in
              ((0, "coarse"), (10, "coarse"), (20, "coarse"), (30, "coarse"), (40, "coarse"),
               (50, "coarse"), (45, "bisect"), (42.5, "bisect"), (43.8, "bisect"),
               (42.9, "bisect"), (43.0, "bisect"))]
    res = SweepResult(42.9, 43.0, 0, 50, 0.1, trials, note="a note on islands " * 8)
    fig = sweep.sweep_figure(res, title=LONG)
    _texts_ok(fig)
    _legends_clear(fig)


@pytest.mark.parametrize("supplies", [[8.3, 12], [6, 8.3, 12]])  # bars; lines
def test_study_figure_legend_does_not_cover_a_bar(tmp_path, supplies):
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump({
        "name": "bars: " + LONG, "base": str(ROOT / "studies" / "bases" / "twr-ev3.yaml"),
        "set": {"controller.kind": "lqr", "simulation.duration": 2, "initial.pitch": 5},
        "compute": {"kind": "simulate", "value": "peak_pitch_rate_deg_s"},
        "axes": [{"name": "model", "path": "model", "values": ["A", "AB"]},
                 {"name": "supply", "path": "saturation.vmax", "values": supplies,
                  "unit": "V"}],
        "reference": {"unit": "deg/s", "cells": [{"at": {"model": "A", "supply": "12"},
                                                  "value": 80.0}]}}))
    study = st.load_study(p)
    cache = open_cache(None, enabled=False)
    run = st.run_study(study, LocalExecutor(1), cache)
    fig = st.study_figure(study, st.render_rows(study, run))
    drawn = [a.patches if len(supplies) == 2 else a.get_lines() for a in fig.get_axes()]
    assert any(drawn)
    _texts_ok(fig)
    _legends_clear(fig)
    st.plot(tmp_path / "s.svg", study, st.render_rows(study, run))
    assert (tmp_path / "s.svg").read_bytes()[:5] == b"<?xml"


def test_roa_figure_legend_and_title(tmp_path):
    pitch = np.linspace(-30, 30, 13)
    rate = np.linspace(-200, 200, 9)
    P, R = np.meshgrid(pitch, rate)
    v = np.where(np.abs(P) + np.abs(R) / 20 < 20, 0, 2).astype(np.int8)
    maps = [aroa.RoaMap("freezing control, Model A, " + LONG[:60], "a.yaml", pitch, rate, v,
                        np.zeros(v.shape), {"saturation": {"kind": "hard", "vmax": 8.3}}),
            aroa.RoaMap("LQR", "b.yaml", pitch, rate, np.where(np.abs(P) < 10, 0, 2),
                        np.zeros(v.shape), {"saturation": {"kind": "hard", "vmax": 8.3}})]
    fig = aroa.roa_figure(maps, title=LONG)
    _texts_ok(fig)
    _legends_clear(fig)
    aroa.plot_roa(tmp_path / "r.pdf", maps)
    assert (tmp_path / "r.pdf").read_bytes()[:5] == b"%PDF-"


def test_robot_log_figure_legends_beside_the_axes(tmp_path):
    from twrctl.deploy.runlog import RunLog
    from twrctl.report.runlog import log_figure, plot_log

    t = np.arange(0, 2, 0.004)
    data = {"t": t, "pitch_deg": 3 * np.sin(7 * t), "rate_deg_s": 20 * np.cos(7 * t),
            "wheel_deg": 40 * t, "wheel_rate_deg_s": 40 + 0 * t, "u_v": 2 * np.sin(5 * t),
            "battery_v": 8 + 0 * t, "dt": 0.004 + 0 * t, "busy": 0.0012 + 0 * t}
    log = RunLog(tmp_path / "run-1.csv", {"period_s": 0.004, "table_sha256": "ab" * 32}, data,
                 {"reason": "duration " + LONG})
    fig = log_figure(log)
    _texts_ok(fig)
    _legends_clear(fig)
    assert plot_log(log, tmp_path / "r.svg").read_bytes()[:5] == b"<?xml"


def test_the_report_room_loads_matplotlib_only_to_draw():
    """Importing every figure module (as the CLI's commands do) leaves matplotlib unloaded;
    the first figure loads it."""
    import subprocess
    import sys

    code = ("import sys\n"
            "from twrctl.report import figures, maps, roa, runlog, study, sweep, traces\n"
            "import twrctl.cli.options\n"
            "assert 'matplotlib' not in sys.modules, 'imported at module level'\n"
            "figures.new_figure(2, 2)\n"
            "assert 'matplotlib' in sys.modules\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
