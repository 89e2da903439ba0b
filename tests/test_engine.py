"""Engine: fast and scipy paths agree step by step; verdicts; failures are verdicts."""
import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from twrctl.io.schema.scenario import load, validate
from twrctl.sim.engine import simulate
from twrctl.sim.problem import Conventions
from twrctl.sim.setup import problem_from_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
THESIS = SCENARIOS / "thesis"


def _short(problem, steps):
    return replace(problem, duration=steps * problem.dt,
                   criterion=replace(problem.criterion, window=steps * problem.dt / 2))


@pytest.mark.parametrize("name,angle", [("twr-ev3-freezing-A.yaml", 87.2),
                                        ("twr-ev3-freezing-AB.yaml", 60.0),
                                        ("cartpole-freezing.yaml", 80.5)])
def test_fast_and_scipy_paths_give_the_same_trajectory(name, angle):
    prob = _short(problem_from_scenario(load(THESIS / name)).with_pitch(angle), 1500)
    fast = simulate(prob)
    ref = simulate(replace(prob, solver="scipy"))
    assert ref.solver_stats["care_robust_solves"] == 1501
    np.testing.assert_allclose(fast.K, ref.K, rtol=1e-8, atol=1e-8 * np.abs(ref.K).max())
    # the violent first second amplifies 1e-12 differences of P: agreement to 1e-6
    np.testing.assert_allclose(fast.x, ref.x, rtol=1e-6, atol=1e-9)
    assert fast.verdict.outcome == ref.verdict.outcome


def test_one_judge_for_every_loop():
    """sim.result.judge decides "stabilised" for the exact engine, the sampled loop and
    the iteration scheme: strictly inside the band over the window (a peak at the
    tolerance, or no window at all, is not settled); the loop's status decides the rest."""
    import math

    from twrctl.api.contract import Outcome
    from twrctl.sim import codes as C
    from twrctl.sim.result import Verdict, judge
    crit = problem_from_scenario(load(THESIS / "twr-ev3-lqr.yaml")).criterion
    m = {"settling_time_s": 1.5, "final_window_peak_pitch_deg": 0.1,
         "final_window_peak_rate_deg_s": 1.0}
    tol = (math.radians(crit.pitch_tol_deg), math.radians(crit.rate_tol_deg_s))

    def run(status, window):
        return judge(status, m, crit, time_s=2.0, duration_s=10.0, window_rad=window)
    ok = run(C.ST_DONE, (0.5 * tol[0], 0.5 * tol[1]))
    assert ok.outcome is Verdict.STABILISED and ok.time == 1.5 and ok.stabilised
    for window in ((tol[0], 0.0), (0.0, tol[1]), (math.nan, math.nan)):
        late = run(C.ST_DONE, window)
        assert late.outcome == "not settled" and late.time == 10.0
    assert run(C.ST_DIVERGED, (0.0, 0.0)).outcome is Verdict.DIVERGED
    assert run(C.ST_UNSETTLED, (0.0, 0.0)).time == 2.0
    with pytest.raises(ValueError):
        run(C.ST_NEED_CARE, (0.0, 0.0))  # not an end of a run: the driver's business
    assert list(Outcome.__args__) == [v.value for v in Verdict]  # the --json contract


def test_verdicts_and_metrics():
    prob = problem_from_scenario(load(THESIS / "twr-ev3-lqr-hard-8v3.yaml"))
    ok = simulate(prob.with_pitch(20.9))
    assert ok.verdict.outcome == "stabilised"
    assert ok.metrics["peak_u_V"] == pytest.approx(8.3)
    assert ok.metrics["peak_u_cmd_V"] > 8.3
    assert 0 < ok.metrics["settling_time_s"] < 9
    bad = simulate(prob.with_pitch(21.0))
    assert bad.verdict.outcome == "diverged"
    assert 0 < bad.verdict.time < 10
    assert len(bad.t) < len(ok.t)  # the trace up to the divergence is kept
    # nothing past the end of the run: the judged window was never reached
    assert math.isnan(bad.metrics["final_window_peak_pitch_deg"])
    assert math.isnan(bad.metrics["final_window_peak_rate_deg_s"])


@pytest.mark.parametrize("path", ["thesis/twr-ev3-lqr-hard-8v3.yaml",
                                  "robot/twr-ev3-freezing-A.yaml"])  # the exact, sampled loop
@pytest.mark.parametrize("every", [1, 7])
def test_a_diverged_runs_trace_ends_at_the_last_state_acted_on(path, every):
    """The loop records step i before the plant step, so the state that left the bound
    (at the verdict's time) has no row: the trace ends one step before it, every row
    filled (an unfilled last row read as t = 0 and a zero state in every diverged trace)."""
    p = problem_from_scenario(load(SCENARIOS / path)).with_pitch(60.0)
    res = simulate(replace(p, record_every=every))
    assert res.verdict.outcome == "diverged"
    last = round(res.verdict.time / p.dt) - 1  # the last step the controller acted on
    assert len(res.t) == last // every + 1
    np.testing.assert_allclose(res.t, np.arange(len(res.t)) * every * p.dt, atol=1e-12)
    assert np.all(np.abs(res.x[:, 2]) > 0.5)  # a fallen robot's pitch, in every row
    assert res.metrics.get("controller_ticks", 0) > 0 or "thesis" in path
    # the reason names the state that ran away, and the fall behind it
    assert re.fullmatch(r"wheel_rate reached 1\.\d+e\+08 rad/s \(the bound is 1e\+08\), with "
                        r"the pitch at the \+90 deg clamp: fallen", res.verdict.reason)
    state = np.array(res.verdict.state)
    assert abs(state[1]) > 1e8 and state[2] == pytest.approx(math.pi / 2)


def test_riccati_failure_is_a_verdict_not_a_crash():
    raw = {"name": "Model C", "plant": {"system": "twr"}, "model": "C",
           "controller": {"kind": "freezing", "Q": [20, 1, 1, 1, 5], "R": [10, 10]},
           "initial": {"pitch": 10}}
    res = simulate(problem_from_scenario(validate(raw)))
    assert res.verdict.outcome == "controller failure"
    assert res.verdict.time == 0.0
    assert res.verdict.state is not None and "CARE" in res.verdict.reason
    assert len(res.t) == 0  # no gain at step 0: nothing was recorded


def test_rk4_and_clean_conventions_run_and_agree_near_the_upright():
    prob = problem_from_scenario(load(THESIS / "twr-ev3-freezing-A.yaml")).with_pitch(5)
    e = simulate(prob)
    r = simulate(replace(prob, integrator="rk4", conventions=Conventions.clean()))
    assert e.verdict.stabilised and r.verdict.stabilised
    # same physics: the pitch histories agree to a small fraction of the initial pitch
    assert np.abs(np.degrees(e.x[:, 2] - r.x[:, 2])).max() < 0.1


def test_decimated_recording():
    prob = replace(problem_from_scenario(load(THESIS / "twr-ev3-lqr.yaml")).with_pitch(10),
                   record_every=100)
    res = simulate(prob)
    assert len(res.t) == 1001
    assert res.t[1] == pytest.approx(0.01)


def test_sweep_results_do_not_depend_on_the_number_of_jobs():
    from twrctl.analysis.sweep import max_angle
    prob = problem_from_scenario(load(THESIS / "twr-ev3-lqr-hard-8v3.yaml"))
    one = max_angle(prob, jobs=1)
    two = max_angle(prob, jobs=2)
    assert one.max_angle_deg == two.max_angle_deg == 20.9
    assert sorted((t.angle_deg, t.outcome) for t in one.trials) == \
        sorted((t.angle_deg, t.outcome) for t in two.trials)


def test_sweep_reports_non_monotone_verdicts(monkeypatch):
    """The sweep logic against a synthetic stable set that is not an interval
    ([0, 33.3] and [61.0, 70.0]); the simulation is replaced by that oracle only here."""
    import twrctl.analysis.sweep as sw
    def oracle(problem, angle):
        ok = angle <= 33.3 + 1e-9 or 61.0 - 1e-9 <= angle <= 70.0 + 1e-9
        return angle, "stabilised" if ok else "diverged", 1.0
    monkeypatch.setattr(sw, "judge", oracle)
    prob = problem_from_scenario(load(THESIS / "cartpole-lqr.yaml"))
    res = sw.max_angle(prob, lo=0, hi=90, tol=0.1, coarse_step=10, jobs=1)
    assert res.max_angle_deg == pytest.approx(33.3)
    assert res.first_unstable_deg == pytest.approx(33.4)
    assert not res.monotone and "not monotone" in res.note and "70" in res.note


@pytest.mark.parametrize("stable_set,expected", [
    ([(0.0, 87.2)], 87.2),                  # the freezing Model A case
    ([(0.0, 20.9)], 20.9),                  # a low boundary: most coarse points fail
    ([(0.0, 33.3), (61.0, 70.0)], 33.3),    # not an interval: an island above
    ([(0.0, 44.4), (44.6, 90.0)], 90.0),    # a hole no coarse point sees
    ([(0.0, 44.4), (44.6, 49.9)], 49.9),    # a hole in the bracket: bisection finds a
                                            # boundary of it (here the upper one)
    ([], 0.0),                              # nothing stable but the equilibrium
])
def test_pipelined_sweep_equals_the_sequential_one(monkeypatch, stable_set, expected):
    """Workers finish in random order and run speculative points; the answer and the
    trials it rests on are still those of the one-worker sweep (real threads here,
    the simulation replaced by an oracle of the stable set)."""
    import random
    import time as _time
    from concurrent.futures import ThreadPoolExecutor

    import twrctl.analysis.sweep as sw
    rnd = random.Random(1)

    def oracle(problem, angle):
        _time.sleep(rnd.random() * 2e-3)
        ok = any(a - 1e-9 <= angle <= b + 1e-9 for a, b in stable_set)
        return angle, "stabilised" if ok else "diverged", 1.0
    monkeypatch.setattr(sw, "judge", oracle)
    prob = problem_from_scenario(load(THESIS / "cartpole-lqr.yaml"))
    one = sw.max_angle(prob, jobs=1)
    for workers in (2, 3, 5):
        with ThreadPoolExecutor(workers) as ex:
            par = sw.max_angle(prob, executor=ex)
        assert par.as_dict() == one.as_dict()
    # the local pool: this process judges too, beside jobs - 1 workers
    pools = []
    monkeypatch.setattr(sw, "shared_pool", lambda n: pools.append(ThreadPoolExecutor(n))
                        or pools[-1])
    for jobs in (2, 3):
        assert sw.max_angle(prob, jobs=jobs).as_dict() == one.as_dict()
    assert [p._max_workers for p in pools] == [1, 2]
    for p in pools:
        p.shutdown()
    assert one.max_angle_deg == pytest.approx(expected)


def test_this_process_judges_in_a_thread_and_keeps_the_workers_busy(monkeypatch):
    """While this process's own run goes on, a worker that finishes gets its next point
    at once (judged in the scheduling loop itself, a worker waited for that run to end).
    The oracle makes this process's runs slow and the workers' fast; the kernels that
    make this pay release the GIL."""
    import threading
    import time as _time
    from concurrent.futures import ThreadPoolExecutor

    import twrctl.analysis.sweep as sw
    from twrctl.sim.kernel import Spec, kernel
    from twrctl.sim.engine import config
    spans = {"here": [], "pool": []}

    def oracle(problem, angle):
        here = not threading.current_thread().name.startswith("ThreadPoolExecutor")
        t0 = _time.monotonic()
        _time.sleep(0.3 if here else 0.01)
        spans["here" if here else "pool"].append((t0, _time.monotonic()))
        return angle, "stabilised" if angle <= 87.2 + 1e-9 else "diverged", 1.0
    monkeypatch.setattr(sw, "judge", oracle)
    monkeypatch.setattr(sw, "shared_pool", lambda n: ThreadPoolExecutor(n))
    prob = problem_from_scenario(load(THESIS / "twr-ev3-freezing-A.yaml"))
    assert sw.max_angle(prob, jobs=2).max_angle_deg == pytest.approx(87.2)
    t0, t1 = spans["here"][0]  # the first of this process's runs
    during = [s for s in spans["pool"] if t0 <= s[0] and s[1] <= t1]
    assert len(during) >= 5, (len(during), spans)
    assert kernel(Spec.of(config(prob))).targetoptions.get("nogil")


def test_scipy_is_imported_during_the_first_run_and_before_the_pool_forks(monkeypatch):
    """A tracked law's sweep imports scipy.linalg (the reference CARE its violent steps
    need) in a thread while its first run goes on, and forks its pool only once that
    import is done: a fork in the middle of an import would leave the import's lock held
    in the workers. A fixed-gain law's sweep does not import it, nor a hard-saturated
    one's (whose runs hand the reference no step)."""
    import threading
    import time as _time
    from concurrent.futures import ThreadPoolExecutor

    import twrctl.analysis.sweep as sw
    imported, forked_after = threading.Event(), []

    def slow_import():
        _time.sleep(0.3)
        imported.set()

    def oracle(problem, angle):
        _time.sleep(0.02)
        return angle, "stabilised" if angle <= 87.2 + 1e-9 else "diverged", 1.0
    monkeypatch.setattr(sw, "scipy_linalg", slow_import)
    monkeypatch.setattr(sw, "judge", oracle)
    monkeypatch.setattr(sw, "pool_size", lambda serial_s, jobs: jobs)
    monkeypatch.setattr(sw, "default_jobs", lambda: 2)
    monkeypatch.setattr(sw, "shared_pool", lambda n: forked_after.append(imported.is_set())
                        or ThreadPoolExecutor(n))
    freezing = problem_from_scenario(load(THESIS / "twr-ev3-freezing-A.yaml"))
    assert sw.max_angle(freezing).max_angle_deg == pytest.approx(87.2)
    assert forked_after == [True]
    for name in ("twr-ev3-lqr.yaml", "twr-ev3-freezing-A-hard-8v3.yaml"):
        imported.clear()
        sw.max_angle(problem_from_scenario(load(THESIS / name)))
        _time.sleep(0.4)
        assert not imported.is_set(), name
    hard = problem_from_scenario(load(THESIS / "twr-ev3-freezing-A-hard-8v3.yaml"))
    for angle in (20.9, 30.0, 90.0):  # the premise: stabilised or diverging, no scipy
        r = simulate(hard.with_pitch(angle), record=False, stop_early=True)
        assert r.solver_stats.get("care_robust_solves") == 0, angle


def test_a_full_rate_10_s_run_holds_arrays_not_python_objects(tmp_path):
    """Issue 5, memory: 100,001 recorded steps are a few NumPy arrays (no Python object
    per step), and the trace on disk is chunked and compressed."""
    import gc

    import h5py

    from twrctl.io.hdf5.trace import write_trace
    prob = problem_from_scenario(load(THESIS / "twr-ev3-freezing-A.yaml")).with_pitch(30)
    simulate(prob.with_pitch(5))  # compile and warm up first
    gc.collect()
    before = len(gc.get_objects())
    res = simulate(prob)
    grown = len(gc.get_objects()) - before
    assert len(res.t) == prob.n_steps + 1 == 100_001
    assert grown < 1_000, grown  # vs > 100,000 for one object per step
    for a in (res.t, res.x, res.u, res.K):
        assert isinstance(a, np.ndarray) and a.dtype == np.float64
    out = tmp_path / "run.h5"
    write_trace(out, res)
    with h5py.File(out) as h5:
        ds = h5["states/pitch"]
        assert ds.chunks is not None and ds.chunks[0] < len(ds)
        assert ds.compression == "gzip"
        assert out.stat().st_size < 0.5 * sum(a.nbytes for a in (res.t, res.x, res.u, res.K))


def test_a_run_compiles_only_its_kernels_and_says_how_long(tmp_path):
    """From an empty numba cache (a fresh folder), `twrctl simulate` of the fixed-gain LQR
    compiles its one kernel (no CARE tracker: it solves none), announcing an estimate and
    the kernel; a second run finds it in the cache and says nothing. The compile time is
    recorded for the next estimate."""
    import os
    import subprocess
    import sys
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "nb"),
           "XDG_CACHE_HOME": str(tmp_path / "user")}
    cmd = [sys.executable, "-m", "twrctl", "simulate", str(THESIS / "twr-ev3-lqr.yaml"),
           "--no-trace", "--json", "--set", "simulation.duration=2"]
    first = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    assert re.search(r"compiling 1 simulation kernel for this CPU .*about \d+ s on this "
                     r"machine", first.stderr), first.stderr
    assert re.search(r"\[1/1\] closed loop \(twr, lqr\): compiled in \d+\.\d s", first.stderr)
    assert "tracker" not in first.stderr
    names = [p.name for p in (tmp_path / "nb").rglob("*.nbi")]
    assert any("_build.locals.run" in n for n in names)
    assert not any("track_n" in n or "soft_gain" in n for n in names), names
    rec = tmp_path / "user" / "twrctl" / "twrctl-compile-times.json"
    assert "loop-0000" in json.loads(rec.read_text())["seconds"]
    second = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    assert "compiling" not in second.stderr, second.stderr
    assert json.loads(second.stdout)["verdict"] == json.loads(first.stdout)["verdict"]


def test_the_trace_carries_the_true_cond_of_the_soft_constraints_care(tmp_path):
    """cond(P) per recorded sample is lambda_max / lambda_min of the soft constraint's
    CARE solution behind that sample's gain (checked against scipy's P); the statistics'
    largest is the largest over the run, and the HDF5 trace holds it. (Without the soft
    constraint only the Cholesky lower bound is kept: the fast path pays nothing.)"""
    import h5py

    from twrctl.control.care import care
    from twrctl.io.hdf5.trace import write_trace
    from twrctl.models import soft
    prob = problem_from_scenario(load(THESIS / "twr-ev3-freezing-A-soft-8v3.yaml"))
    res = simulate(_short(prob.with_pitch(10.0), 2000))
    assert res.cond_P.shape == (2001,) and np.all(np.isfinite(res.cond_P))
    for k in range(0, 2001, 400):
        A5, B5 = prob.sdc(res.x[k, :5])
        Aa, Ba = soft.augmented(A5, B5, res.x[k, 5], prob.vmax)
        Qa, Ra = soft.augmented_weights(prob.Q, prob.R[0, 0], res.x[k, 5], prob.vmax)
        ev = np.linalg.eigvalsh(care(Aa, Ba, Qa, Ra))
        assert res.cond_P[k] == pytest.approx(ev[-1] / ev[0], rel=1e-6)
    assert res.solver_stats["care_max_cond_P"] == pytest.approx(res.cond_P.max(), rel=1e-9)
    assert res.solver_stats["care_max_cond_P_lower_bound"] < res.cond_P.max()
    write_trace(tmp_path / "t.h5", res)
    with h5py.File(tmp_path / "t.h5") as h5:
        np.testing.assert_array_equal(h5["gains/cond_P"][:], res.cond_P)
    hard = simulate(_short(problem_from_scenario(load(THESIS / "twr-ev3-freezing-A.yaml")),
                           100))
    assert hard.cond_P is None and "care_max_cond_P" not in hard.solver_stats


def test_prestarted_workers_warm_up_and_idle_ones_end_at_once(tmp_path):
    """prestart forks the workers a search beside this process would use and runs their
    warm-up in them; a pool nobody used ends without waiting for a warm-up."""
    import os
    import time as _time

    from twrctl.analysis import parallel

    def warm():
        (tmp_path / f"warm-{os.getpid()}").write_text("x")
        _time.sleep(30)  # a warm-up still going when the command ends

    assert parallel.prestart(1, warm) == 0  # -j 1: this process alone
    try:
        assert parallel.prestart(3, warm) == 2
        deadline = _time.monotonic() + 120
        while len(list(tmp_path.glob("warm-*"))) < 2 and _time.monotonic() < deadline:
            _time.sleep(0.05)
        pids = {int(p.name.split("-")[1]) for p in tmp_path.glob("warm-*")}
        assert len(pids) == 2 and os.getpid() not in pids
    finally:
        t0 = _time.monotonic()
        parallel.shutdown_pool()
        assert _time.monotonic() - t0 < 10  # not the 30 s of the warm-ups
