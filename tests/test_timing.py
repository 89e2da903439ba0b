"""Brick timing as data: the profile, the period it holds, and the sampled simulation on it."""
from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from twrctl.cli.main import app
from twrctl.io.schema.scenario import ScenarioError, load
from twrctl.io.schema.timing import DEFAULT_PERIOD_S, TimingProfileError, load_profile, period_report
from twrctl.sim.sampled import TimingWarning, deadline_ticks, simulate_implementation
from twrctl.sim.setup import problem_from_scenario

ROOT = Path(__file__).resolve().parents[1]
LQR = ROOT / "scenarios" / "robot" / "twr-ev3-lqr.yaml"
FRZ_A = ROOT / "scenarios" / "robot" / "twr-ev3-freezing-A.yaml"


def test_default_profile_is_cited_and_holds_14_ms():
    p = load_profile()
    numbers = [k for k, v in p.model_dump().items() if isinstance(v, (int, float))]
    assert set(numbers) <= set(p.sources), set(numbers) - set(p.sources)  # every figure cited
    # EV3 figures (issue 27): not PR #564's 61 us read, not #827's 42 ms lag
    assert "#155" in p.sources["sysfs_read_s"] and "#732" in p.sources["sysfs_write_s"]
    assert p.sysfs_read_s != 61e-6 and p.spike_s != 0.042
    assert p.loop_cost_s() == pytest.approx(5 * 0.87e-3 + 2 * 1.12e-3 + 2.5e-3)
    assert p.min_period_s() == pytest.approx(0.014)
    # computation delay: half the reads, the arithmetic, the mean of the two writes
    assert p.actuation_delay_s() == pytest.approx(2.5 * 0.87e-3 + 2.5e-3 + 1.5 * 1.12e-3)
    assert p.holds(DEFAULT_PERIOD_S)
    chk = [p.period_check(T) for T in (0.004, 0.010, 0.014)]
    assert [(c.runs, c.holds) for c in chk] == [(False, False), (True, False), (True, True)]
    assert "cannot hold" in chk[0].describe() and "14 ms" in chk[0].describe()
    # the difference estimator does not read the tacho speed: two reads fewer
    d = p.for_estimator("difference")
    assert d.loop_cost_s() == pytest.approx(p.loop_cost_s() - 2 * 0.87e-3)


def test_profile_errors_are_one_line(tmp_path):
    with pytest.raises(TimingProfileError, match="no timing profile 'nope'.*ev3dev-stretch"):
        load_profile("nope")
    bad = tmp_path / "b.json"
    bad.write_text(json.dumps({"name": "x", "sysfs_read_s": -1, "sysfs_write_s": 0,
                               "compute_s": 0}))
    with pytest.raises(TimingProfileError, match="b.json: sysfs_read_s: .*greater than"):
        load_profile(bad)
    bad.write_text("{")
    with pytest.raises(TimingProfileError, match="not JSON"):
        load_profile(bad)
    bad.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(TimingProfileError, match="not a text"):
        load_profile(bad)


def test_a_period_the_brick_cannot_run_is_refused():
    with pytest.raises(ScenarioError, match="period 4 ms .*cannot hold.*14 ms") as ei:
        problem_from_scenario(load(LQR, ["implementation.period=4 ms"]), str(LQR))
    assert ei.value.field == "implementation.period" and "\n" not in str(ei.value)
    with pytest.warns(TimingWarning, match="without the 1.5x margin"):
        problem_from_scenario(load(LQR, ["implementation.period=12 ms"]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        problem_from_scenario(load(LQR))  # 15 ms: held, no warning
    with pytest.raises(ScenarioError, match="no timing profile") as ei:
        problem_from_scenario(load(LQR, ["implementation.timing=ev3dev-jessie"]))
    assert ei.value.field == "implementation.timing"


def test_the_scheduler_keeps_its_mean_period_and_spikes_at_the_profile_rate():
    p = load_profile()
    dt, T = 1e-4, 0.015
    n_steps = int(1000 / dt)  # 1000 s
    ticks = deadline_ticks(p, T, dt, n_steps, seed=4)
    t = np.cumsum(ticks) * dt
    k = int(np.searchsorted(t, 999.0))
    # deadlines do not drift, but an overrun (a spike) restarts the schedule: each spike
    # costs its length once
    assert t[k] / (k + 1) == pytest.approx(T * (1 + p.spike_rate_hz * p.spike_s), rel=1e-3)
    calm_p = p.model_copy(update={"spike_rate_hz": 0.0})
    t0 = np.cumsum(deadline_ticks(calm_p, T, dt, n_steps)) * dt
    assert t0[k] / (k + 1) == pytest.approx(T, rel=1e-5)
    assert ticks.min() * dt >= p.loop_cost_s() - dt  # never faster than one loop
    late = np.flatnonzero(ticks * dt > T + 0.5 * p.spike_s)
    expected = p.spike_rate_hz * 1000
    assert abs(len(late) - expected) < 4 * math.sqrt(expected)  # Poisson: 100 +- 40
    calm = ticks[(ticks * dt < T + 0.004) & (ticks * dt > T - 0.004)] * dt
    # the difference of two normal jitters (sd 0.5 ms), on the 0.1 ms plant grid
    assert np.std(calm) == pytest.approx(math.sqrt(2) * p.jitter_sd_s, rel=0.15)
    assert not np.array_equal(ticks[:500], deadline_ticks(p, T, dt, n_steps, seed=5)[:500])


def test_the_profiles_delay_and_ticks_drive_the_simulation(tmp_path):
    """A profile without jitter: ticks every 150 steps, each new duty 64 steps (6.4 ms,
    the loop's reads, arithmetic and writes) after its tick; a path beside the scenario."""
    quiet = load_profile().model_dump(by_alias=True) | {"name": "quiet", "jitter_sd_s": 0.0,
                                                         "spike_rate_hz": 0.0}
    (tmp_path / "quiet.json").write_text(json.dumps(quiet))
    scen = tmp_path / "lqr.yaml"
    scen.write_text(LQR.read_text().replace("timing: ev3dev-stretch-py35", "timing: quiet.json"))
    sc = load(scen, ["simulation.duration=2"])
    r = simulate_implementation(sc, problem_from_scenario(sc, str(scen)), str(scen))
    steps = np.flatnonzero(np.any(np.diff(r.u, axis=0) != 0, axis=1)) + 1
    assert len(steps) > 5 and np.all(steps % 150 == 64)
    # the default profile's jitter and spikes: other tick times, same outcome at 15 ms
    sc = load(LQR, ["simulation.duration=2"])
    j = simulate_implementation(sc, problem_from_scenario(sc))
    steps_j = np.flatnonzero(np.any(np.diff(j.u, axis=0) != 0, axis=1)) + 1
    assert not np.all(steps_j % 150 == 64)
    # an explicit delay replaces the profile's (the true wheel rate: see test_sampled)
    sc = load(LQR, ["implementation.delay=0", "implementation.wheel_rate=exact"])
    d = simulate_implementation(sc, problem_from_scenario(sc))
    assert d.verdict.stabilised


runner = CliRunner()


def test_lut_reports_the_period_against_the_profile(tmp_path):
    r = runner.invoke(app, ["lut", str(FRZ_A), "-o", str(tmp_path / "a.json")])
    assert r.exit_code == 0, r.output
    out = " ".join(r.output.split())
    assert "discrete design; period 15 ms against timing profile ev3dev-stretch-py35" in out
    assert "held with margin" in out and "SD card" in out and "64 MB RAM" in out
    assert "flash" not in out
    with pytest.warns(TimingWarning, match="period 12 ms .*without the 1.5x margin"):
        r = runner.invoke(app, ["lut", str(FRZ_A), "--set", "implementation.period=12 ms",
                                "-o", str(tmp_path / "b.json"), "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout.splitlines()[-1])
    assert s["period"]["runs"] and not s["period"]["holds"] and s["period"]["min_period_s"] == 0.014
    r = runner.invoke(app, ["lut", str(FRZ_A), "--set", "implementation.period=4 ms",
                            "-o", str(tmp_path / "c.json")])
    assert r.exit_code == 2 and not (tmp_path / "c.json").exists()
    assert "cannot hold" in r.output
    # a table without a scenario's profile is judged against the default profile
    assert period_report(None).period_s == DEFAULT_PERIOD_S
    assert not period_report(0.004).runs


def test_the_period_study_file_and_a_small_copy_of_it(tmp_path):
    """studies/period.yaml is valid (2 controllers x 2 designs x 3 timings x 2 wheel rates
    x 12 periods); a 3 s copy over three periods computes, refuses the 4 ms cells on the
    Python runtime's profile, runs them on the C runtime's, and draws one line per case."""
    import yaml

    from twrctl.analysis import study as st

    spec = ROOT / "studies" / "period.yaml"
    assert int(np.prod(st.load_study(spec).shape)) == 2 * 2 * 3 * 2 * 12
    assert "twrctl/sim/tacho.py" in spec.read_text()  # the driver's speed, issue 27
    doc = yaml.safe_load(spec.read_text())
    doc["base"] = str(LQR)
    doc["output"] = str(tmp_path / "out" / "p")
    doc["set"] = {"simulation.duration": 3, "initial.pitch": 10}
    doc["compute"] = {"kind": "simulate", "value": "final_window_peak_rate_deg_s"}
    doc["axes"] = [doc["axes"][1], doc["axes"][2],
                   {"name": "period", "path": "implementation.period",
                    "values": [0.004, 0.010, 0.040], "unit": "s"}]
    p = tmp_path / "small.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    r = runner.invoke(app, ["study", str(p), "--cache", str(tmp_path / "c"), "-j", "1"])
    assert r.exit_code == 0, r.output
    md = (tmp_path / "out" / "p.md").read_text()
    rows = [ln for ln in md.splitlines() if ln.startswith("| continuous") or
            ln.startswith("| discrete")]
    assert len(rows) == 6
    # 4 ms on the brick: refused with the Python runtime's loop, held with the C runtime's
    assert all(("error" in ln) == ("py35" in ln) for ln in rows)
    assert "the brick cannot hold it" in md
    assert (tmp_path / "out" / "p.png").read_bytes()[:4] == b"\x89PNG"

