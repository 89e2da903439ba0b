"""The thesis's EKF for the soft constraint (``estimator.form: thesis``, appendix A.6.12)
against an independent numpy + scipy implementation of its listing
(tests/soft_ekf_reference.py), and the same filter stepped as the plant is."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import soft_ekf_reference as ref
from twrctl.io.schema.scenario import ScenarioError, load
from twrctl.sim.engine import simulate
from twrctl.sim.setup import problem_from_scenario

THESIS = Path(__file__).resolve().parents[1] / "scenarios" / "thesis"
NOMINAL = "twr-ev3-freezing-ekf-A-soft-8v3.yaml"
UNCERTAIN_B = "twr-ev3-uncertain-freezing-ekf-B-soft-8v3.yaml"
STEPS = 300  # 0.03 s: x6 grows from 0 to about 1e4 V, three scipy CAREs a step (~3 s)


def _short(name: str, pitch: float, steps: int = STEPS, **estimator):
    p = problem_from_scenario(load(THESIS / name)).with_pitch(pitch)
    d = steps * p.dt
    return replace(p, duration=d, criterion=replace(p.criterion, window=min(1.0, d / 2)),
                   estimator=replace(p.estimator, **estimator))


def _rel(a, b) -> float:
    """The largest deviation of a from b, relative to each column's peak in b."""
    return float((np.abs(a - b).max(axis=0) / np.maximum(np.abs(b).max(axis=0), 1e-12)).max())


def _reference(name: str, pitch: float, model: str):
    sc = load(THESIS / name)
    extra = sc.plant.params.model_extra or {}
    plant = dict(ref.EV3, M=extra.get("M", ref.EV3["M"]), H=extra.get("H", ref.EV3["H"]))
    return ref.run(pitch, STEPS, model=model, vmax=sc.saturation.vmax, plant=plant)


CASES = [(NOMINAL, 14.1, "A"), (UNCERTAIN_B, 12.5, "B")]


@pytest.mark.parametrize("name,pitch,model", CASES)
def test_the_compiled_filter_is_the_listings(name, pitch, model):
    """Along the first 0.03 s the robot's states equal the listing's to 1e-9 relative,
    the estimates to 1e-7; x6 and the controller's w to 1e-8 over the first 0.01 s and
    1e-4 over all: the difference is rounding (1e-13 at the first step), amplified by the
    soft constraint's CARE as x6 grows (its cond(P) about as x6^2). The uncertain case:
    plant and filter with +10 % M and H, the controller designed on the nominal ones."""
    res = simulate(_short(name, pitch))
    want = _reference(name, pitch, model)
    assert want["end"] == "done"
    n = STEPS + 1
    assert np.abs(want["x"][:, 5]).max() > 1e3  # through the growth of x6
    assert _rel(res.x[:n, :5], want["x"][:, :5]) < 1e-9
    assert _rel(res.xhat[:n], want["xhat"][:, :4]) < 1e-7
    w, w_ref = res.u_cmd[:n - 1, :1], want["u"][:, None]
    assert _rel(res.x[:101, 5:], want["x"][:101, 5:]) < 1e-8
    assert _rel(w[:100], w_ref[:100]) < 1e-8
    assert _rel(res.x[:n, 5:], want["x"][:, 5:]) < 1e-4
    assert _rel(w, w_ref) < 1e-4
    # the estimate is not the state: the listing's filter lags (its pitch by > 0.1 deg)
    assert np.degrees(np.abs(want["xhat"][:, 2] - want["x"][:, 2]).max()) > 0.1


@pytest.mark.parametrize("change", [{"riccati": "dual"}, {"step": "plant"}, {"form": "physical"}])
def test_another_filter_is_told_apart_from_the_listings(change):
    """The tolerance above tells filters apart: the textbook filter CARE, the same
    filter stepped as the plant, today's 4-state filter each miss the listing by far
    more than 1e-6 along the same 0.03 s."""
    res = simulate(_short(NOMINAL, 14.1, **change))
    want = _reference(NOMINAL, 14.1, "A")
    assert _rel(res.xhat[:STEPS + 1], want["xhat"][:, :4]) > 1e-3


def test_stepped_as_the_plant_the_filter_changes_nothing():
    """With no sensor error the filter stepped as the plant (the rate at the estimate
    and measurement of the same step, explicit Euler: ``estimator.step: plant``) follows
    the state to rounding, so the run is the one without the filter: at 14.2 deg, where
    the listing's filter ends the run (x6 past 1e6 V within 0.4 s), both stabilise alike."""
    p = _short(NOMINAL, 14.2, 30_000, step="plant")
    with_ekf = simulate(p)
    without = simulate(replace(p, estimator=replace(p.estimator, kind="none")))
    assert with_ekf.verdict.outcome == without.verdict.outcome == "stabilised"
    assert np.degrees(np.abs(with_ekf.xhat[:, 2] - with_ekf.x[:, 2]).max()) < 1e-9
    assert _rel(with_ekf.x, without.x) < 1e-9
    listing = simulate(replace(p, estimator=replace(p.estimator, step="thesis")))
    assert listing.verdict.outcome != "stabilised" and listing.verdict.time < 0.4
    assert listing.metrics["peak_x6_V"] > 1e6


@pytest.mark.parametrize("override,field", [
    ("estimator.form=kalman", "estimator.form"),
    ("estimator.Rk_x6=0", "estimator.Rk_x6"),
    ("estimator.Qk_x6=-1", "estimator.Qk_x6"),
    ("estimator.step=rk4", "estimator.step"),
])
def test_bad_filter_choices_name_their_field(override, field):
    with pytest.raises(ScenarioError) as exc:
        load(THESIS / NOMINAL, [override])
    assert field in str(exc.value)
