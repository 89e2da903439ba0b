"""A step whose CARE no solver answers acceptably (issue 24): the acceptance rule, the
policies ``controller.on_solver_failure: stop | hold``, what a held run records, the
rounding probes of a limit."""
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

from twrctl.analysis.soft_limits import Limit
from twrctl.analysis.study import load_study
from twrctl.control import acceptance, care
from twrctl.io.schema.scenario import load
from twrctl.io.hdf5.trace import write_trace
from twrctl.sim.engine import simulate
from twrctl.sim.setup import problem_from_scenario

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "scenarios" / "thesis"
SOFT = THESIS / "twr-ev3-freezing-A-soft-8v3.yaml"
# Model A soft at 8.3 V: at 16 deg a step of the augmented CARE finds no accepted solution
# at about 0.035 s (x6 ~ 1e6 V); the run is short, the failure early
FAILING_DEG = 16.0


def _soft(policy: str, duration: float = 0.12):
    prob = problem_from_scenario(load(SOFT)).with_pitch(FAILING_DEG)
    return replace(prob, on_solver_failure=policy, duration=duration)


# ------------------------------------------------------------------ the acceptance rule

def test_the_rule_accepts_the_stabilising_solution_and_refuses_others():
    A = np.array([[0.0, 1.0], [2.0, -0.5]])
    B = np.array([[0.0], [1.0]])
    Q, R = np.eye(2), np.eye(1)
    G = care.gram(B, R)
    P = care.care(A, B, Q, R)
    assert acceptance.accepts(A, G, P)
    assert not acceptance.accepts(A, G, np.zeros((2, 2)))  # A itself is unstable
    assert not acceptance.accepts(A, G, np.full((2, 2), np.nan))


def test_the_rule_wants_a_margin_over_the_rounding_not_just_a_negative_sign():
    """A closed loop whose slowest mode lies at -1e-7 while the rounding of its eigenvalues
    is ~1e-5 (an entry of 1e11): 'max Re(eig) < 0' holds, the rule refuses it; at -1e-3
    (100 roundings) it accepts. (With HURWITZ_MARGIN = 0 the first assertion fails.)"""
    big = 1e11
    for slow, ok in ((-1e-7, False), (-1e-3, True)):
        Acl = np.array([[slow, 0.0, 0.0], [0.0, -1.0, big], [0.0, 0.0, -2.0]])
        ab, rounding = acceptance.hurwitz_margin(Acl, np.zeros((3, 3)), np.zeros((3, 3)))
        assert ab < 0 and 1e-6 < rounding < 1e-4
        assert acceptance.accepts(Acl, np.zeros((3, 3)), np.zeros((3, 3))) is ok, slow


# ------------------------------------------------------------------ the policies

def test_schema_defaults_hold_and_double_the_thesis_cases_say_stop():
    sc = load(ROOT / "scenarios" / "robot" / "twr-ev3-freezing-A.yaml")
    assert sc.controller.on_solver_failure == "hold" and sc.controller.precision == "double"
    for path in sorted(THESIS.glob("*.yaml")):  # said in the file, not left to the default
        raw = yaml.safe_load(path.read_text())
        assert raw["controller"]["on_solver_failure"] == "stop", path.name
    for t in ("6-1", "6-3", "6-5", "6-6"):
        st = load_study(ROOT / "studies" / f"table-{t}.yaml")
        raw = yaml.safe_load((ROOT / "studies" / f"table-{t}.yaml").read_text())
        assert raw["set"]["controller.on_solver_failure"] == "stop"
        assert {c.resolved["controller"]["on_solver_failure"] for c in st.cells
                if c.resolved is not None} == {"stop"}


@pytest.fixture(scope="module")
def runs():
    return {pol: simulate(_soft(pol)) for pol in ("stop", "hold")}


def test_stop_ends_the_run_where_hold_keeps_the_gain(runs):
    stop, hold = runs["stop"], runs["hold"]
    assert stop.verdict.outcome == "controller failure"
    assert "no accepted solution" in stop.verdict.reason
    assert stop.metrics["held_steps"] == 0 and stop.metrics["first_held_s"] is None
    assert hold.verdict.outcome != "controller failure"
    m = hold.metrics
    # the first held step is the step stop ended at; the runs agree up to it
    assert m["first_held_s"] == pytest.approx(stop.verdict.time, abs=1e-12)
    assert 0 < m["longest_hold_steps"] <= m["held_steps"]
    assert m["longest_hold_s"] == pytest.approx(m["longest_hold_steps"] * 1e-4)
    n = len(stop.t)
    assert np.array_equal(hold.x[:n], stop.x[:n])
    # the trace marks the held samples (record_every = 1: one per step)
    assert int(hold.held.sum()) == m["held_steps"]
    first = int(np.argmax(hold.held))
    assert hold.t[first] == pytest.approx(m["first_held_s"])
    # while held, the gain does not change
    assert np.array_equal(hold.K[first], hold.K[first - 1])


def test_held_steps_retry_the_solvers_sparingly(runs):
    """Held steps do not each pay a failing solve: retries back off (1, 2, 4 ... steps)."""
    hold = runs["hold"]
    assert hold.solver_stats["care_hold_attempts"] < hold.metrics["held_steps"] / 4


def test_the_trace_records_the_held_steps_with_units(runs, tmp_path):
    out = tmp_path / "hold.h5"
    write_trace(out, runs["hold"], {"name": "hold"})
    with h5py.File(out) as f:
        ds = f["gains/held"]
        assert ds.attrs["units"] == "1" and "held" in ds.attrs["description"]
        assert int(ds[()].sum()) == runs["hold"].metrics["held_steps"]


# ------------------------------------------------------------------ rounding probes

def test_a_limit_is_a_number_only_when_every_probe_agrees():
    same = Limit((14.8, 14.8, 14.8, 14.8))
    assert same.is_number and same.text() == "14.8" and same.holds(14.8)
    spread = Limit((16.0, 16.2, 16.1, 16.0))
    assert not spread.is_number and spread.text() == "16.0-16.2"
    assert spread.holds(16.1) and not spread.holds(16.3) and not spread.holds(15.9)
    assert not Limit((14.8, None)).is_number and Limit((None,)).text() == "-"
