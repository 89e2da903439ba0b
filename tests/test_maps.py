"""Controllability / observability maps: their structure, and why rank is lost.

The thesis's maps (Figs. 6.3-6.17) lose rank at extreme pitch rates; these
tests pin down where each map is full rank, where it is not, and whether a
loss is structural (no values of the entries could help) or numerical (the
exact rank is full, the tolerance is swamped by the size of A(x)).
"""
import math
import time
from fractions import Fraction

import numpy as np
import pytest

from twrctl.analysis import ctrb as cm
from twrctl.models import cartpole, soft, twr
from twrctl.models.params import CARTPOLE_PRESETS, MOTORS, TWR_PRESETS

C_TWR = twr.constants(TWR_PRESETS["ev3"], MOTORS["ev3-large"])
C_CP = cartpole.constants(CARTPOLE_PRESETS["thesis"])


def twr_map(form, x4=1e5, n=81, kind="ctrb", **kw):
    spec = cm.MapSpec("twr", C_TWR, form, kind=kind, **kw)
    axes = [cm.GridAxis("x3", -90, 90, n, "deg"), cm.GridAxis("x4", -x4, x4, n, "deg/s")]
    return cm.compute_map(spec, axes)


def cell(res, x3, x4):
    """Index of the grid cell nearest (x3, x4)."""
    (i,), (j,) = cm.locate(res, [np.array([x3]), np.array([x4])])[0]
    return i, j


def near_upright(res, pitch=10.0, rate=None):
    v3, v4 = (a.values() for a in res.axes)
    rate = res.axes[1].hi / 10 if rate is None else rate
    return np.ix_(np.abs(v3) <= pitch, np.abs(v4) <= rate)


# ------------------------------------------------------------------ exact arithmetic

def fraction_rank(M):
    """Rank over Q by Gaussian elimination on Fractions (independent reference)."""
    M = [[Fraction(v) for v in row] for row in M]
    rank, rows, cols = 0, len(M), len(M[0])
    for j in range(cols):
        piv = next((i for i in range(rank, rows) if M[i][j] != 0), None)
        if piv is None:
            continue
        M[rank], M[piv] = M[piv], M[rank]
        for i in range(rank + 1, rows):
            f = M[i][j] / M[rank][j]
            M[i] = [a - f * b for a, b in zip(M[i], M[rank])]
        rank += 1
    return rank


def fraction_krylov(A, B):
    A = [[Fraction(float(v)) for v in row] for row in A]
    cols = [[Fraction(float(v)) for v in B[:, j]] for j in range(B.shape[1])]
    out = list(cols)
    for _ in range(len(A) - 1):
        cols = [[sum(A[i][k] * c[k] for k in range(len(c))) for i in range(len(c))]
                for c in cols]
        out += cols
    return [list(r) for r in zip(*out)]


def test_primes_are_prime():
    for p in cm.PRIMES:
        assert p < 2**29 and all(p % d for d in range(2, math.isqrt(p) + 1))


def test_exact_rank_matches_rational_arithmetic_on_wildly_scaled_pairs():
    rng = np.random.default_rng(1)
    A = np.zeros((60, 5, 5))
    B = np.zeros((60, 5, 1))
    designed = []
    for c in range(60):
        r = c % 6  # controllable subspace of dimension r by construction
        Ablk = rng.normal(size=(5, 5))
        Ablk[r:, :r] = 0.0
        b = np.zeros(5)
        b[:r] = rng.normal(size=r)
        d = 10.0 ** rng.integers(-12, 13, size=5)  # a diagonal similarity keeps the zeros
        perm = rng.permutation(5)
        A[c] = (d[:, None] * Ablk / d[None, :])[perm][:, perm]
        B[c, :, 0] = (d * b)[perm]
        designed.append(r)
    got = cm.exact_rank(A, B)
    want = [fraction_rank(fraction_krylov(A[c], B[c])) for c in range(60)]
    assert list(got) == want == designed
    tol_rank = cm.svd_rank(cm.ctrb(A, B))[0]
    assert (tol_rank != got).any()  # the scaling fools the tolerance, not exact arithmetic


def test_exact_rank_of_model_matrices_agrees_with_fractions():
    pts = [("A", -90, -1e5), ("A", 0, 0), ("B", 0, 1000), ("C", 20, 100), ("C", 0, 0)]
    for form, p, r in pts:
        A, B = twr.sdc_matrices([0, 0, math.radians(p), math.radians(r), 0], C_TWR, form)
        assert cm.exact_rank(A[None], B[None])[0] == fraction_rank(fraction_krylov(A, B))


def test_structural_rank_of_known_patterns():
    chain = np.diag(np.ones(4), -1)[None]  # x1 -> x2 -> ... -> x5
    e1 = np.eye(5)[:, :1][None]
    assert cm.structural_rank(chain, e1)[0] == 5
    assert cm.structural_rank(np.zeros((1, 5, 5)), e1)[0] == 1
    # observability by duality: measuring the end of the chain sees everything
    assert cm.structural_rank(chain, np.eye(5)[4:][None], "obsv")[0] == 5
    assert cm.structural_rank(chain, np.eye(5)[:1][None], "obsv")[0] == 1


def test_svd_rank_uses_matlab_tolerance():
    M = np.diag([1.0, 1e-3, 1e-16])[None]
    rank, ratio, smax, tol = cm.svd_rank(M)
    assert rank[0] == 2 and ratio[0] == pytest.approx(1e-16)
    assert tol[0] == 3 * np.spacing(1.0)
    assert cm.svd_rank(M, rtol=1e-2)[0][0] == 1


# ------------------------------------------------------------------ the thesis's maps

def test_cartpole_full_rank_near_upright_numerical_loss_at_extreme_rates():
    spec = cm.MapSpec("cartpole", C_CP, "SDC", n_states=4)
    res = cm.compute_map(spec, cm.default_axes("cartpole", 4, "ctrb", n2=61))
    assert res.axes[1].hi == 3e7  # A.6.1's range
    assert (res.data["rank"][near_upright(res, 45)] == 4).all()
    lost = res.data["rank"] < 4
    assert lost.any()
    v4 = res.axes[1].values()
    assert np.abs(np.broadcast_to(v4, lost.shape)[lost]).min() > 1e6  # only at extreme rates
    assert (res.data["cls"][lost] == cm.NUMERICAL).all()
    assert (res.data["rank_exact"] == 4).all()


def test_twr_model_A_full_near_upright_loses_rank_in_the_corners():
    res = twr_map("A")
    r = res.data["rank"]
    assert (r[near_upright(res, 30)] == 5).all()
    for x3, x4 in ((-90, -1e5), (-90, 1e5), (90, -1e5), (90, 1e5), (-45, 9e4), (45, -9e4)):
        assert r[cell(res, x3, x4)] == 4, (x3, x4)
    assert r[cell(res, 0, 0)] == 5
    lost = r < 5
    assert (res.data["cls"][lost] == cm.NUMERICAL).all()  # every loss is numerical
    assert (res.data["rank_exact"] == 5).all() and (res.data["rank_structural"] == 5).all()
    # the degree of controllability falls below the tolerance exactly where rank is lost
    ratio = res.data["sigma_ratio"]
    assert ratio[lost].max() < 2 * res.spec.relative_tolerance()
    assert ratio[~lost].min() > 0.5 * res.spec.relative_tolerance()


def test_twr_model_A_narrow_rates_all_full_rank():
    res = twr_map("A", x4=440, n=41)  # the EV3 gyro's range
    assert (res.data["rank"] == 5).all()
    assert res.counts()["full"] == 41 * 41


def test_twr_model_B_rank_deficient_along_zero_pitch_and_only_numerically():
    res = twr_map("B")
    v3, v4 = (a.values() for a in res.axes)
    i0 = int(np.flatnonzero(v3 == 0.0)[0])  # the grid hits pitch = 0 exactly
    col = res.data["rank"][i0]
    moving = v4 != 0
    assert (col[moving] < 5).all() and col[~moving][0] == 5
    assert (col[moving] == 1).all()  # the x4/x3 entries (~1e20 x4) swamp everything
    assert (res.data["rank"][np.abs(v3) >= 20][:, np.abs(v4) <= 1e4] == 5).all()
    assert (res.data["cls"][i0, moving] == cm.NUMERICAL).all()
    assert (res.data["rank_exact"][i0] == 5).all()


def test_model_B_near_zero_pitch_is_feedback_equivalent_to_a_bounded_controllable_pair():
    # A_B(x) = A_r(x) + B(x) f(x)' with f ~ x4/x3: the unbounded part is parallel to B,
    # and (A + B F, B) has the controllable subspace of (A, B). So the pole of Model B
    # at pitch 0 cannot be a structural loss of controllability.
    x = [0, 0, 1e-4, 50.0, 0]
    A, B = twr.sdc_matrices(x, C_TWR, "B")
    b = B[:, :1]
    Ar = A - b @ (np.linalg.pinv(b) @ A)
    assert np.abs(A).max() > 1e5 and np.abs(Ar).max() < 1e3
    raw = cm.svd_rank(cm.ctrb(A, B)[None])
    red = cm.svd_rank(cm.ctrb(Ar, B)[None])
    assert raw[0][0] < 5 and red[0][0] == 5 and red[1][0] > 1e3 * raw[1][0]


def test_twr_model_C_is_never_full_rank_structurally():
    res = twr_map("C", x4=1e3, n=41)
    assert (res.data["rank"] < 5).all()
    assert (res.data["rank_structural"] <= 4).all()
    assert (res.data["cls"] == cm.STRUCTURAL).all()
    assert res.counts()["full"] == 0


def test_twr_model_AB_is_A_near_upright_and_B_elsewhere():
    maps = {f: twr_map(f, n=91) for f in ("A", "B", "AB")}
    v3 = maps["A"].axes[0].values()
    inner = np.abs(v3) <= 10.0
    for k in ("rank", "cls", "rank_exact"):
        assert np.array_equal(maps["AB"].data[k][inner], maps["A"].data[k][inner])
        assert np.array_equal(maps["AB"].data[k][~inner], maps["B"].data[k][~inner])
    # which makes AB full rank on the pitch = 0 line where B was not
    i0 = int(np.flatnonzero(v3 == 0.0)[0])
    assert (maps["B"].data["rank"][i0] < 5).sum() > 80
    assert (maps["AB"].data["rank"][i0][np.abs(maps["A"].axes[1].values()) < 2e4] == 5).all()


def test_twr_4_state_map_drops_the_integrator():
    res = twr_map("A", x4=1e3, n=21, n_states=4)
    assert res.spec.matrix_shape() == (4, 8)
    assert (res.data["rank"] == 4).all()


def test_observability_with_C_identity_is_exact_everywhere_losses_numerical():
    spec = cm.MapSpec("cartpole", C_CP, "SDC", n_states=4, kind="obsv")
    res = cm.compute_map(spec, cm.default_axes("cartpole", 4, "obsv", n2=61))
    assert (res.data["rank_exact"] == 4).all() and (res.data["rank_structural"] == 4).all()
    lost = res.data["rank"] < 4
    assert lost.any() and (res.data["cls"][lost] == cm.NUMERICAL).all()
    assert (res.data["rank"][near_upright(res, 90, 1e7)] == 4).all()


def test_observability_without_measuring_x5_is_structurally_deficient():
    res = twr_map("A", x4=500, n=21, kind="obsv", outputs=(0, 3))  # encoder and gyro
    assert (res.data["rank_structural"] == 4).all()  # x5 drives nothing: unobservable
    assert (res.data["cls"] == cm.STRUCTURAL).all()
    res4 = twr_map("A", x4=500, n=21, kind="obsv", outputs=(0, 3), n_states=4)
    assert (res4.data["rank"] == 4).all()  # the physical 4 states are observable


# ------------------------------------------------------------------ 6-state soft system

def test_augment_grid_matches_the_per_point_augmentation():
    rng = np.random.default_rng(0)
    x3, x4 = rng.uniform(-1.5, 1.5, 20), rng.uniform(-5, 5, 20)
    x6 = np.concatenate([rng.uniform(-20, 20, 18), [0.0, 1e16]])
    A5, B5 = twr.sdc_grid(x3, x4, C_TWR, "A")
    for variant in ("sine", "clamp"):
        Aa, Ba = cm.augment_grid(A5, B5, x6, 8.3, variant)
        for i in range(20):
            ref = soft.augmented(A5[i], B5[i], x6[i], 8.3, variant)
            np.testing.assert_allclose(Aa[i], ref[0], rtol=1e-15, atol=0)
            np.testing.assert_array_equal(Ba[i], ref[1])


def test_six_state_map_full_rank_within_thesis_x6_limits():
    spec = cm.MapSpec("twr", C_TWR, "A", n_states=6)
    axes = cm.default_axes("twr", 6, "ctrb", n3=21)
    assert axes[2].hi == 1e16  # A.6.3 / Fig. 6.9
    res = cm.compute_map(spec, axes)
    assert res.shape == (21, 21, 21)
    v6 = axes[2].values()
    r = res.data["rank"]
    assert (r[:, :, np.abs(v6) <= 7e15] == 6).all()
    assert (r[:, :, np.abs(v6) >= 1e16] == 5).all()
    assert (r[:, :, np.abs(v6) >= 9e15] < 6).mean() > 0.9
    assert (res.data["cls"][r < 6] == cm.NUMERICAL).all()


def test_six_state_rank_lost_at_thesis_red_stars():
    # Fig. 6.9: full rank for x6 within about -8.4e15 .. 8.6e15 (red stars at x3 = -90 deg)
    spec = cm.MapSpec("twr", C_TWR, "A", n_states=6)
    x6 = np.geomspace(1e15, 1e17, 200)
    for sign in (1, -1):
        r = cm.evaluate_points(spec, np.full(200, -90.0), np.zeros(200), sign * x6)["rank"]
        first = x6[np.argmax(r < 6)]
        assert (r[x6 < first] == 6).all()
        assert 8.0e15 < first < 9.0e15


def test_six_state_model_AB_loses_rank_only_inside_the_switch_band():
    # Fig. 6.13(a): the red stars move to (-10 deg, -8.4e15) and (-10 deg, 8.6e15)
    spec = cm.MapSpec("twr", C_TWR, "AB", n_states=6)
    axes = [cm.GridAxis("x3", -90, 90, 19, "deg"), cm.GridAxis("x4", -200, 200, 5, "deg/s"),
            cm.GridAxis("x6", -1e16, 1e16, 11, "V")]
    res = cm.compute_map(spec, axes)
    v3, v6 = axes[0].values(), axes[2].values()
    lost = res.data["rank"] < 6
    inside = (np.abs(v3) <= 10)[:, None, None] & (np.abs(v6) >= 9e15)[None, None, :]
    assert np.array_equal(lost, np.broadcast_to(inside, lost.shape))


# ------------------------------------------------------------------ grids, sizes, files

@pytest.mark.parametrize("text, msg", [
    ("-90:90:0n", "whole number >= 1"), ("90:-90:11n", "inverted"), ("5:5:3n", "empty range"),
    ("1:2", "LO:HI:STEP"), ("a:2:3", "numbers"), ("0:1:2.5n", "whole number"),
    ("0:inf:3", "finite"), ("1:2:1n", "one value needs lo == hi"), ("0:1:0.3", "does not divide"),
])
def test_parse_axis_refuses_bad_grids(text, msg):
    with pytest.raises(ValueError, match=msg):
        cm.parse_axis(text, "x3", "deg")


def test_parse_axis_accepts_slices_and_hits_zero():
    assert cm.parse_axis("0:0:1", "x6", "V").values().tolist() == [0.0]
    ax = cm.parse_axis("-1e5:1e5:401n", "x4", "deg/s")
    assert ax.n == 401 and 0.0 in ax.values()
    ax = cm.parse_axis("-90:90:0.5", "x3", "deg")  # a step: the same grid either way
    assert ax.n == 361 and ax.values().tolist() == cm.parse_axis("-90:90:361n", "x3",
                                                                  "deg").values().tolist()


def test_enormous_grid_refused_with_the_size_it_would_take():
    spec = cm.MapSpec("twr", C_TWR, "A")
    axes = [cm.GridAxis("x3", -90, 90, 100001, "deg"), cm.GridAxis("x4", -1, 1, 100001, "deg/s")]
    with pytest.raises(ValueError, match=r"would need about 2[67]\d\.\d GB"):
        cm.check_size(spec, axes, memory=16 << 30)
    cells, need, secs = cm.check_size(spec, cm.default_axes("twr", 5, "ctrb"), memory=1 << 30)
    assert cells == 401 * 401 and need == cells * cm.BYTES_PER_CELL


def test_default_map_takes_a_few_seconds():
    twr_map("A", n=5)  # compile / load the kernels first
    t0 = time.perf_counter()
    res = cm.compute_map(cm.MapSpec("twr", C_TWR, "A"), cm.default_axes("twr", 5, "ctrb"))
    elapsed = time.perf_counter() - t0
    assert res.shape == (401, 401)
    assert elapsed < 15.0, f"401 x 401 took {elapsed:.1f} s"


def test_overlay_counts_samples_in_deficient_cells():
    res = twr_map("A", n=41)
    x3 = np.array([0.0, 10.0, -90.0, 90.0, 45.0, 200.0])
    x4 = np.array([0.0, 100.0, -1e5, 1e5, 5e6, 0.0])  # last two are outside the map
    st = cm.overlay_stats(res, np.arange(6.0), x3, x4, label="probe")
    assert st["inside"] == 4 and st["outside"] == 2
    assert st["deficient_cells"] == 2 and st["fraction_deficient"] == 0.5
    assert st["cells_by_class"]["numerical"] == 2
    assert st["deficient"].tolist() == [False, False, True, True, True, False]
    assert st["first_deficient_time_s"] == 2.0


def test_save_and_load_round_trip(tmp_path):
    import h5py

    res = twr_map("B", n=21)
    res.overlay = cm.overlay_stats(res, np.arange(3.0), np.zeros(3), np.array([0, 5e4, 9e4]))
    path = cm.write_map(tmp_path / "m.h5", res, attrs={"scenario_name": "probe"})
    with h5py.File(path) as h5:
        assert h5["grid/x3"].attrs["units"] == "deg"
        assert h5["grid/x4"].attrs["units"] == "deg/s"
        assert h5["rank"].shape == (21, 21) and h5["class"].dtype == np.int8
        assert "max(size) * eps(sigma_max)" in h5.attrs["tolerance_rule"]
        assert h5.attrs["relative_tolerance"] == pytest.approx(10 * np.finfo(float).eps)
        assert h5.attrs["model_form"] == "B" and h5.attrs["n_states"] == 5
        assert h5["overlay/x4"][1] == 5e4
    from twrctl.io.hdf5.kind import h5_kind

    assert h5_kind(path) == "map"
    back = cm.read_map(path)
    for k in cm.FIELDS:
        np.testing.assert_array_equal(back.data[k], res.data[k])
    assert back.spec.form == "B" and [a.n for a in back.axes] == [21, 21]
    assert back.overlay["deficient"].tolist() == res.overlay["deficient"].tolist()
    assert not list(tmp_path.glob(".*tmp"))
