"""Pictures: the 2x3 trace panel, maps and sweeps are real PNGs with labelled axes."""
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from twrctl.analysis import ctrb as cm
from twrctl.report import maps, sweep, traces
from twrctl.analysis.sweep import max_angle
from twrctl.io.schema.scenario import load, resolved_dict
from twrctl.io.hdf5.trace import read_trace, write_trace
from twrctl.models import twr
from twrctl.models.params import MOTORS, TWR_PRESETS
from twrctl.sim.engine import simulate
from twrctl.sim.setup import problem_from_scenario

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "scenarios" / "thesis"


def png_stats(path):
    """(width, height, share of non-white pixels, distinct colours) of a PNG."""
    img = np.asarray(Image.open(path).convert("RGB"))
    h, w, _ = img.shape
    ink = (img.astype(int).sum(axis=2) < 3 * 245).mean()
    colours = len(np.unique(img.reshape(-1, 3)[:: max(1, h * w // 200000)], axis=0))
    return w, h, ink, colours


def has_colour(path, rgb, tol=30, min_pixels=50):
    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    return int((np.abs(img - np.array(rgb)).sum(axis=2) < tol).sum()) >= min_pixels


def run(name, *sets):
    sc = load(THESIS / name, ["simulation.duration=2", "simulation.record_every=10", *sets])
    return sc, simulate(problem_from_scenario(sc, source=name))


@pytest.fixture(scope="module")
def two_traces(tmp_path_factory):
    d = tmp_path_factory.mktemp("traces")
    paths = []
    for name in ("twr-ev3-lqr.yaml", "twr-ev3-freezing-A.yaml"):
        sc, res = run(name, "initial.pitch=60")
        paths.append(write_trace(d / f"{Path(name).stem}.h5", res, resolved_dict(sc)))
    return paths


def test_trace_panel_has_six_labelled_axes_in_degrees(two_traces):
    fig = traces.traces_figure(two_traces)
    axes = fig.get_axes()
    assert len(axes) == 6
    titles = [a.get_title() for a in axes]
    assert titles == ["x1 wheel angle", "x3 pitch", "x5 wheel integral", "x2 wheel rate",
                      "x4 pitch rate", "u applied voltage"]
    units = [a.get_ylabel() for a in axes]
    assert units == ["x1 [deg]", "x3 [deg]", "x5 [deg s]", "x2 [deg/s]", "x4 [deg/s]",
                     "u [V]"]
    assert all(a.get_xlabel() == "time [s]" for a in axes)
    pitch = axes[1].get_lines()
    assert len(pitch) == 2
    assert pitch[0].get_ydata()[0] == pytest.approx(60.0)  # degrees, not radians
    assert pitch[0].get_linestyle() == "--" and pitch[1].get_linestyle() == "-"  # LQR dashed
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    verdicts = [read_trace(p)["attrs"]["verdict"] for p in two_traces]
    names = ["TWR EV3, LQR, no saturation", "TWR EV3, freezing control, Model A, no saturation"]
    assert legend == [n if v == "stabilised" else f"{n} ({v})" for n, v in zip(names, verdicts)]
    assert verdicts[0] == "not settled"  # 2 s is too short to settle: the legend says so
    assert "60 deg" in fig._suptitle.get_text()


def test_trace_png_is_a_real_picture_with_both_traces(two_traces, tmp_path):
    out = traces.plot_traces(two_traces, tmp_path / "cmp.png", labels=["LQR", "freezing"])
    w, h, ink, colours = png_stats(out)
    assert (w, h) == (1760, 825)
    assert 0.03 < ink < 0.6 and colours > 50
    assert has_colour(out, (31, 119, 180)) and has_colour(out, (255, 127, 14))  # C0, C1
    assert not list(tmp_path.glob(".*tmp"))


def test_trace_labels_must_match_and_plants_must_agree(two_traces):
    with pytest.raises(ValueError, match="2 traces"):
        traces.traces_figure(two_traces, labels=["only one"])
    sc, cp = run("cartpole-lqr.yaml")
    with pytest.raises(ValueError, match="different plants"):
        traces.traces_figure([two_traces[0], cp])


def test_cartpole_panel_uses_metres_and_newtons(tmp_path):
    _, res = run("cartpole-lqr.yaml")
    fig = traces.traces_figure([res])
    units = [a.get_ylabel() for a in fig.get_axes()]
    assert units == ["x1 [m]", "x3 [deg]", "u [N]", "x2 [m/s]", "x4 [deg/s]", "u [N]"]


def test_soft_constraint_x6_gets_a_symlog_panel():
    _, res = run("twr-ev3-freezing-A.yaml", "saturation.kind=soft", "initial.pitch=14")
    assert res.x.shape[1] == 6
    fig = traces.traces_figure([res], labels=["soft 14 deg"])
    axes = fig.get_axes()
    assert len(axes) == 7
    assert axes[6].get_yscale() == "symlog" and axes[6].get_ylabel() == "x6 [V]"
    assert np.abs(axes[6].get_lines()[0].get_ydata()).max() > 1e3  # x6 far beyond Vmax


def test_decimate_keeps_every_peak():
    t = np.linspace(0, 1, 200001)
    y = np.sin(40 * t)
    y[123457] = 50.0
    y[7] = -9.0
    td, yd = traces.decimate(t, y, 2000)
    assert len(td) <= 2002 and yd.max() == 50.0 and yd.min() == -9.0
    assert np.all(np.diff(td) > 0)


def small_map(form="A", n=41, **kw):
    c = twr.constants(TWR_PRESETS["ev3"], MOTORS["ev3-large"])
    spec = cm.MapSpec("twr", c, form, **kw)
    return cm.compute_map(spec, cm.default_axes("twr", spec.n_states, spec.kind, n2=n, n3=13))


def test_map_figure_panels_axes_and_colour_bars(tmp_path):
    res = small_map("A")
    res.overlay = cm.overlay_stats(res, np.arange(3.0), np.array([0.0, 50, 80]),
                                   np.array([0.0, 5e4, 9e4]), label="probe")
    fig = maps.map_figure(res)
    main = [a for a in fig.get_axes() if a.get_xlabel()]
    assert [a.get_xlabel() for a in main] == ["x3 pitch [deg]"] * 3
    assert [a.get_ylabel() for a in main] == ["x4 pitch rate [deg/s]"] * 3
    bars = [a for a in fig.get_axes() if not a.get_xlabel()]
    assert any("rank" in b.get_ylabel() for b in bars)
    assert any("sigma" in b.get_ylabel() for b in bars)
    title, foot = fig._suptitle.get_text(), fig._supxlabel.get_text()
    assert "Model A" in title  # the details go below the panels, not into the title
    assert "max(size) * eps(sigma_max)" in foot and "probe" in foot
    out = maps.plot_map(res, tmp_path / "a.png")
    w, h, ink, colours = png_stats(out)
    assert (w, h) == (1980, 616) and ink > 0.3 and colours > 100
    assert has_colour(out, (253, 231, 37))  # viridis yellow: full rank
    assert has_colour(out, CLASS_RGB["numerical"])  # the loss-of-rank panel
    assert has_colour(out, (255, 0, 0), tol=60)  # the red trajectory


CLASS_RGB = {k: tuple(int(v[i:i + 2], 16) for i in (1, 3, 5))
             for k, v in maps.CLASS_COLOURS.items()}


def test_structural_loss_is_drawn_in_its_own_colour(tmp_path):
    out = maps.plot_map(small_map("C", n=21), tmp_path / "c.png")
    assert has_colour(out, CLASS_RGB["structural"])
    assert not has_colour(out, CLASS_RGB["numerical"], tol=10)


def test_six_state_map_figure_has_volume_and_sections(tmp_path):
    res = small_map("A", n_states=6)
    fig = maps.map_figure(res)
    names = [a.name for a in fig.get_axes()]
    assert "3d" in names
    titles = " | ".join(a.get_title() for a in fig.get_axes())
    for s in ("rank at x4 = 0 deg/s", "rank at x3 = 0 deg", "rank at x6 = 0 V",
              "sigma ratio at x4 = 0 deg/s"):
        assert s in titles
    w, h, ink, colours = png_stats(maps.plot_map(res, tmp_path / "m6.png"))
    assert (w, h) == (2420, 1100) and ink > 0.2


def test_huge_maps_are_drawn_by_blocks_keeping_the_worst_cell():
    a = np.full((2500, 30), 5, dtype=np.int8)
    a[1234, 7] = 1
    small = maps._coarsen(a, "min")
    assert small.shape[0] <= maps.MAX_CELLS_PER_AXIS and small.min() == 1
    cls = np.zeros((2500, 30), dtype=np.int8)
    cls[10, 3] = cm.NUMERICAL
    cls[2000, 4] = cm.STRUCTURAL
    out = maps._coarsen(cls, "class")
    assert set(np.unique(out)) == {cm.FULL, cm.NUMERICAL, cm.STRUCTURAL}


def test_sweep_plot_of_a_real_sweep(tmp_path):
    sc = load(THESIS / "cartpole-lqr.yaml")
    res = max_angle(problem_from_scenario(sc), lo=40, hi=46, tol=0.5, coarse_step=2, jobs=1)
    assert res.max_angle_deg == pytest.approx(42.5)  # thesis 42.9 at 0.1 deg
    fig = sweep.sweep_figure(res, title=sc.name)
    a1, a2 = fig.get_axes()
    assert a1.get_xlabel() == "initial pitch [deg]" and a2.get_ylabel() == "initial pitch [deg]"
    assert "stabilised" in [t.get_text() for t in a1.get_yticklabels()]
    assert "42.5 deg" in fig._suptitle.get_text()
    out = sweep.plot_sweep(res, tmp_path / "sweep.png")
    w, h, ink, colours = png_stats(out)
    assert (w, h) == (1540, 528) and ink > 0.02
    assert has_colour(out, (26, 152, 80), min_pixels=20)  # stabilised markers
    assert has_colour(out, (253, 174, 97), min_pixels=20)  # "not settled" markers
