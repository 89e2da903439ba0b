"""The thesis's tables: each shipped scenario gives the thesis's maximum angle to 0.1 deg,
and the committed tables (results/tables/) hold what the code computes."""
import functools
import math
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest

from twrctl.analysis.cache import canonical_json, code_version, scenario_part
from twrctl.analysis.soft_limits import PERTURBATION
from twrctl.analysis.study import IGNORED, load_study
from twrctl.analysis.sweep import judge, max_angle
from twrctl.control.care import care
from twrctl.io.schema.scenario import load, resolved_dict
from twrctl.sim.engine import simulate
from twrctl.sim.setup import problem_from_scenario

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "scenarios" / "thesis"
CASES = sorted(p.name for p in THESIS.glob("*.yaml"))
TABLES = sorted((ROOT / "results" / "tables").glob("table-6-*.h5"))


def _physics(resolved: dict) -> str:
    """What a maximum-angle search reads of a scenario (its cache identity)."""
    return canonical_json(scenario_part(resolved, IGNORED["max_angle"]))


@functools.lru_cache(maxsize=1)
def committed_cells() -> dict:
    """Every committed table cell: scenario physics -> [(table, labels, value)]."""
    out: dict = {}
    for h5path in TABLES:
        st = load_study(ROOT / "studies" / f"{h5path.stem}.yaml")
        with h5py.File(h5path) as f:
            values = f["value"][()]
        for c in st.cells:
            if c.resolved is not None:
                out.setdefault(_physics(c.resolved), []).append(
                    (h5path.stem, c.labels, float(values[c.index])))
    return out


def test_committed_tables_are_what_the_current_code_computes():
    """Each table carries the hash of the numerical source it was computed with: a table
    not regenerated after a change of models/, control/, sim/, ... fails here (regenerate
    with the commands in results/tables/README.md)."""
    assert len(TABLES) == 4
    for h5path in TABLES:
        with h5py.File(h5path) as f:
            assert f.attrs["twrctl_version"] == code_version(), h5path.name
        assert code_version() in h5path.with_suffix(".md").read_text(), h5path.name


def test_the_thesis_cases_cover_committed_table_cells():
    """The cells test_thesis_maximum_angle checks against the committed tables."""
    found = [n for n in CASES if _physics(resolved_dict(load(THESIS / n))) in
             committed_cells()]
    assert len(found) >= 12, found


def test_every_case_of_the_issue_has_a_scenario():
    wanted = {"twr-ev3-lqr.yaml", "twr-ev3-lqr-hard-8v3.yaml", "twr-ev3-freezing-A.yaml",
              "twr-ev3-freezing-B.yaml", "twr-ev3-freezing-AB.yaml",
              "twr-ev3-freezing-A-hard-8v3.yaml", "twr-ec60-lqr-hard-48v.yaml",
              "twr-ec60-freezing-hard-48v.yaml", "cartpole-lqr.yaml", "cartpole-freezing.yaml"}
    assert wanted <= set(CASES)


@pytest.mark.parametrize("name", CASES)
def test_thesis_maximum_angle(name):
    sc = load(THESIS / name)
    ref = sc.reference.max_angle_deg
    if ref is None:
        pytest.skip("no thesis value recorded")
    if sc.reference.twrctl_deg is not None:  # differs from the thesis, with a reason
        ref = sc.reference.twrctl_deg
    prob = problem_from_scenario(sc)
    if prob.is_soft:
        # the soft limit under on_solver_failure: stop is where a step's CARE finds no
        # accepted solution; where rounding decides it, the reference states the range its
        # probes span (analysis/soft_limits.py). Rounding-independent: from the start and
        # from starts perturbed by 1e-12 relative, the low end stabilises and 0.1 deg above
        # the high end does not (the whole search: the committed table, source-hash check)
        assert prob.on_solver_failure == "stop" and prob.precision == "double"
        lo, hi = sc.reference.twrctl_range_deg or (ref, ref)
        for pert in PROBE_PERTURBATIONS:
            p = replace(prob, x0_perturbation=pert)
            assert judge(p, lo)[1] == "stabilised", pert
            if hi < sc.sweep.hi:
                assert judge(p, round(hi + sc.sweep.tol, 9))[1] != "stabilised", pert
        found = lo
    else:
        res = max_angle(prob, lo=sc.sweep.lo, hi=sc.sweep.hi, tol=sc.sweep.tol,
                        coarse_step=sc.sweep.coarse_step, jobs=1)
        assert res.max_angle_deg == pytest.approx(ref, abs=1e-9), res.as_dict()
        assert res.monotone
        found = res.max_angle_deg
    for table, labels, value in committed_cells().get(_physics(resolved_dict(sc)), []):
        assert value == pytest.approx(found, abs=1e-9) or (
            math.isnan(value) and found is None), (table, labels, value)


FREEZING = [n for n in CASES if "freezing" in n and "soft" not in n]
#: the rounding probes of a soft limit's premise (analysis/soft_limits.py PROBES)
PROBE_PERTURBATIONS = (0.0, PERTURBATION, -PERTURBATION)


@pytest.mark.parametrize("name", FREEZING)
def test_fast_gains_equal_scipy_along_the_boundary_trajectories(name):
    """No loss of exactness: along the trajectories that decide the thesis's angle
    (the maximum and 0.1 deg above it), every 200th gain of the fast path equals
    scipy's CARE gain to 1e-8 relative."""
    sc = load(THESIS / name)
    prob = problem_from_scenario(sc)
    ref = sc.reference.twrctl_deg or sc.reference.max_angle_deg
    angles = [ref] + ([ref + 0.1] if ref < 90 else [])
    Rinv = np.linalg.inv(prob.R)
    for a in angles:
        res = simulate(prob.with_pitch(a))
        worst = 0.0
        for k in range(0, len(res.t) - 1, 200):
            x = res.x[k]
            A, B = prob.sdc(x)
            P = care(A, B, prob.Q, prob.R)
            K_ref = Rinv @ B.T @ P
            worst = max(worst, np.abs(res.K[k] - K_ref).max() / np.abs(K_ref).max())
        assert worst < 1e-8, (a, worst)


# one reference scenario per engine path: 5-state, 5-state with scipy fallbacks (Model B),
# 6-state soft constraint (double precision, on_solver_failure: stop); the 4-state tracker is
# checked against scipy in test_care.py (each case here costs 20-40 s of scipy path)
REFERENCE_PATH = {"twr-ev3-freezing-A.yaml": 1e-6, "twr-ev3-freezing-B.yaml": 1e-6,
                  "twr-ev3-freezing-A-soft-8v3.yaml": 1e-3}
# the soft constraint's reference path is compared this far below the fast path's limit:
# scipy's Schur solver alone (no Newton rescue from the last accepted solution) stops
# answering acceptably a few tenths of a degree below it (its QZ reordering fails on the
# ill-conditioned augmented CARE; where, moves with the LAPACK build: 14.6 deg with
# 2026-12-21's wheels, where the fast path's limit is 14.8 on every rounding probe)
SOFT_BELOW_DEG = 1.0


@pytest.mark.parametrize("name", sorted(REFERENCE_PATH))
def test_scipy_reference_path_decides_the_boundary_the_same_way(name):
    """No loss of exactness, on the verdicts: with scipy's CARE at every step
    (``solver: scipy``) the angle just above the maximum fails the same way at the same
    time, and at the maximum the reference trajectory follows the fast one (to 1e-6
    relative; the soft constraint's ill-conditioned CARE: 1e-3) into the settling band
    and 0.2 s beyond. (The stretch after that, where the state is already in the band,
    is covered by the gain check above; a full 10 s scipy run would take a minute.) For
    the soft constraint the trajectories are compared SOFT_BELOW_DEG below the maximum,
    where both paths answer every step, and above the maximum neither stabilises (the
    reference path has no solver the fast path lacks)."""
    sc = load(THESIS / name)
    prob = problem_from_scenario(sc)
    ref = sc.reference.twrctl_deg or sc.reference.max_angle_deg
    at = round(ref - SOFT_BELOW_DEG, 9) if prob.is_soft else ref
    fast = simulate(prob.with_pitch(at))
    assert fast.verdict.outcome == "stabilised"
    cut = min(prob.duration, fast.verdict.time + 0.2)
    slow = simulate(replace(prob.with_pitch(at), solver="scipy", duration=cut))
    assert _deviation(slow.x, fast.x, len(slow.t)) < REFERENCE_PATH[name]
    last = slow.x[-int(0.2 / prob.dt):]
    assert np.all(np.abs(last[:, 2]) < np.radians(prob.criterion.pitch_tol_deg))
    assert np.all(np.abs(last[:, 3]) < np.radians(prob.criterion.rate_tol_deg_s))
    if ref < 90:
        above_fast = simulate(prob.with_pitch(ref + 0.1))
        above_slow = simulate(replace(prob.with_pitch(ref + 0.1), solver="scipy"))
        if prob.is_soft:
            assert "stabilised" != above_fast.verdict.outcome
            assert "stabilised" != above_slow.verdict.outcome
            return
        assert above_fast.verdict.outcome == above_slow.verdict.outcome != "stabilised"
        t_fast, t_slow = above_fast.verdict.time, above_slow.verdict.time
        if abs(t_fast - t_slow) > 2e-3:
            # a robot that has fallen (its pitch held at the +-90 deg clamp: cond(P) passes
            # 1e13 and scipy's rounding decides the steps on both paths) diverges when that
            # rounding lets a state pass 1e8, which moves with the LAPACK build (0.2724 s
            # against 0.2207 s on 2026-12-21's wheels). What must agree is the way there:
            # the same trajectory, to the reference tolerance, up to the same step of the fall
            fall = [_first_clamp(r.x[:, prob.plant.pitch]) for r in (above_fast, above_slow)]
            assert fall[0] is not None and fall[0] == fall[1], fall
            assert min(t_fast, t_slow) > above_fast.t[fall[0]]
            assert _deviation(above_slow.x, above_fast.x, fall[0] + 1) < REFERENCE_PATH[name]


def _deviation(x, x_ref, n: int) -> float:
    """The largest deviation of x from x_ref over their first n samples, relative to each
    state's peak in x_ref."""
    scale = np.maximum(np.abs(x_ref[:n]).max(axis=0), 1e-12)
    return float((np.abs(x[:n] - x_ref[:n]).max(axis=0) / scale).max())


def _first_clamp(pitch):
    """The first sample at which the pitch is held at the +-90 deg clamp (None if never)."""
    at = np.nonzero(np.abs(pitch) >= np.pi / 2)[0]
    return int(at[0]) if len(at) else None


def test_where_scipy_fails_the_fast_path_has_a_certified_solution():
    """The documented exception (twr-ec60-freezing-soft-48v, see its reference note):
    at 86.5 deg scipy's balanced QZ reordering fails after 0.02 s, so the reference path
    in double precision ends in 'controller failure' (its sweep gives 86.3). Up to that
    moment the fast path has certified every solution with cond(P) < 1e14 (its Cholesky
    lower bound < 1e10), and it goes on and balances."""
    sc = load(THESIS / "twr-ec60-freezing-soft-48v.yaml")
    prob = problem_from_scenario(sc).with_pitch(86.5)
    slow = simulate(replace(prob, solver="scipy", precision="double", duration=0.2),
                    record=False)
    assert slow.verdict.outcome == "controller failure" and slow.verdict.time < 0.05
    assert "Reordering" in slow.verdict.reason
    early = simulate(replace(prob, duration=slow.verdict.time + 0.005), record=False)
    assert early.solver_stats["care_max_cond_P_lower_bound"] < 1e10
    assert early.solver_stats["care_max_cond_P"] < 1e14  # the true one: resolved in double
    fast = simulate(prob, record=False)
    assert fast.verdict.outcome == "stabilised"
