"""Plant models: every factorisation gives the same f(x, u); linear = Jacobian at upright."""
import numpy as np
import pytest

from twrctl.control.care import lqr
from twrctl.models import cartpole, twr
from twrctl.models.params import MOTORS, CartPoleParams, TWRParams

C_EV3 = twr.constants(TWRParams(), MOTORS["ev3-large"])


def _random_states(n, seed=1):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, size=(n, 5)) * np.array([3.0, 20.0, 1.5, 20.0, 5.0])
    return X


@pytest.mark.parametrize("form", ["A", "B", "C", "AB"])
def test_every_factorisation_gives_the_same_dynamics(form):
    rng = np.random.default_rng(2)
    for x in _random_states(200):
        u = rng.uniform(-8.3, 8.3, size=2)
        A, B = twr.sdc_matrices(x, C_EV3, form)
        np.testing.assert_allclose(A @ x + B @ u, twr.dynamics(x, u, C_EV3), rtol=1e-9,
                                   atol=1e-9)


def test_cartpole_sdc_gives_the_dynamics():
    c = cartpole.constants(CartPoleParams())
    rng = np.random.default_rng(3)
    for _ in range(200):
        x = rng.uniform(-1.5, 1.5, size=4) * np.array([1, 3, 1, 5])
        u = rng.uniform(-10, 10, size=1)
        A, B = cartpole.sdc_matrices(x, c)
        np.testing.assert_allclose(A @ x + B @ u, cartpole.dynamics(x, u, c), rtol=1e-10,
                                   atol=1e-10)


def _jacobian(fun, x0, u0, eps=1e-7):
    n, m = len(x0), len(u0)
    A = np.zeros((n, n))
    B = np.zeros((n, m))
    for j in range(n):
        dx = np.zeros(n)
        dx[j] = eps
        A[:, j] = (fun(x0 + dx, u0) - fun(x0 - dx, u0)) / (2 * eps)
    for j in range(m):
        du = np.zeros(m)
        du[j] = eps
        B[:, j] = (fun(x0, u0 + du) - fun(x0, u0 - du)) / (2 * eps)
    return A, B


@pytest.mark.parametrize("system", ["twr", "cartpole"])
def test_linear_model_is_the_jacobian_at_the_upright(system):
    if system == "twr":
        c, mod, n, m = C_EV3, twr, 5, 2
    else:
        c, mod, n, m = cartpole.constants(CartPoleParams()), cartpole, 4, 1
    A_num, B_num = _jacobian(lambda x, u: mod.dynamics(x, u, c), np.zeros(n), np.zeros(m))
    A_lin, B_lin = mod.linearised(c)
    np.testing.assert_allclose(A_lin, A_num, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(B_lin, B_num, rtol=1e-6, atol=1e-6)


def test_cartpole_linear_model_matches_eq_4_12():
    p = CartPoleParams()
    A, B = cartpole.linearised(cartpole.constants(p))
    assert A[1, 2] == pytest.approx(-p.m2 * p.g / p.m1)
    assert A[3, 2] == pytest.approx((p.m1 + p.m2) * p.g / (p.r * p.m1))
    assert B[1, 0] == pytest.approx(1 / p.m1)
    assert B[3, 0] == pytest.approx(-1 / (p.r * p.m1))


Q = np.diag([20.0, 1, 1, 1, 5])
R = 10 * np.eye(2)


def test_lqr_gain_ev3_matches_thesis():
    K, _ = lqr(*twr.linearised(C_EV3), Q, R)
    np.testing.assert_allclose(K[0, :4], [-1.3908, -1.4487, -59.8476, -7.1681], atol=5e-5)
    assert K[0, 4] == pytest.approx(-0.5, abs=5e-5)
    np.testing.assert_array_equal(K[0], K[1])


def test_lqr_gain_maxon_ec60_matches_thesis():
    c = twr.constants(TWRParams(), MOTORS["maxon-ec60-48v"])
    K, _ = lqr(*twr.linearised(c), Q, R)
    np.testing.assert_allclose(K[0, :4], [-1.2606, -0.7236, -34.5003, -4.2534], atol=5e-5)


def test_model_ab_switches_at_the_configured_angle():
    x_in = np.array([0, 0, np.radians(9.9), 0.5, 0])
    x_out = np.array([0, 0, np.radians(10.1), 0.5, 0])
    for x, ref in [(x_in, "A"), (x_out, "B")]:
        np.testing.assert_array_equal(twr.sdc_matrices(x, C_EV3, "AB")[0],
                                      twr.sdc_matrices(x, C_EV3, ref)[0])
    A5, _ = twr.sdc_matrices(x_out, C_EV3, "AB", switch_deg=20)
    np.testing.assert_array_equal(A5, twr.sdc_matrices(x_out, C_EV3, "A")[0])


def test_sdc_grid_equals_pointwise():
    x3 = np.radians(np.linspace(-30, 30, 7))
    x4 = np.radians(np.linspace(-200, 200, 5))
    X3, X4 = np.meshgrid(x3, x4, indexing="ij")
    A, B = twr.sdc_grid(X3, X4, C_EV3, "B")
    i, j = 2, 3
    Ap, Bp = twr.sdc_matrices([0, 0, X3[i, j], X4[i, j], 0], C_EV3, "B")
    np.testing.assert_array_equal(A[i, j], Ap)
    np.testing.assert_array_equal(B[i, j], Bp)


def test_motor_from_datasheet_units():
    m = MOTORS["maxon-ec32-24v"]
    assert m.Kt == pytest.approx(0.049) and m.Kb == m.Kt
    assert m.Jm == pytest.approx(3.5e-6) and m.Rm == 13.8 and m.vmax == 24


# ---- the plant registry: what every registered plant declares holds of its functions

from dataclasses import replace as _replace  # noqa: E402

from twrctl.models import registry  # noqa: E402


@pytest.mark.parametrize("name", registry.names())
def test_a_registered_plant_is_consistent_with_its_functions(name):
    """A(x) x + B(x) u = f(x, u) through the registry's description, A(0) is the
    linearisation, and the declared sizes, indices and presets fit."""
    pl = registry.get(name)
    body = pl.presets[pl.default_preset]
    c = pl.constants(body, MOTORS["ev3-large"] if pl.motor else None)
    rng = np.random.default_rng(4)
    for form in pl.forms:
        for _ in range(50):
            x = rng.uniform(-1, 1, pl.n_states)
            u = rng.uniform(-1, 1, pl.n_inputs)
            A, B = pl.sdc_matrices(x, c, form)
            assert A.shape == (pl.n_states, pl.n_states) and B.shape == (pl.n_states,
                                                                          pl.n_inputs)
            np.testing.assert_allclose(A @ x + B @ u, pl.dynamics(x, u, c), rtol=1e-9,
                                       atol=1e-9)
    A0, B0 = pl.linearised(c)
    Az, Bz = pl.sdc_matrices(np.zeros(pl.n_states), c, pl.default_form)
    np.testing.assert_allclose(A0, Az) and np.testing.assert_allclose(B0, Bz)
    Ag, Bg = pl.sdc_grid(np.zeros(3), np.zeros(3), c, pl.default_form, 10.0)
    np.testing.assert_allclose(Ag[1], A0) and np.testing.assert_allclose(Bg[1], B0)
    assert pl.states[pl.pitch].angle and pl.states[pl.rate].angle
    assert all(n in (pl.n_states, pl.n_states - 1, pl.n_states + 1) for n, _ in pl.map_defaults)
    assert registry.by_code(registry.code(name)) is pl


def test_the_built_in_plants_keep_their_kernel_codes():
    assert (registry.code("twr"), registry.code("cartpole")) == (0, 1)
    assert registry.get("twr").gain_unit(4) == "V/(rad s)"
    assert registry.get("cartpole").gain_unit(1) == "N/(m/s)"


def test_a_plant_whose_indices_do_not_fit_is_refused():
    pl = registry.get("cartpole")
    with pytest.raises(ValueError, match="pitch index 7"):
        registry.register(_replace(pl, name="broken", pitch=7))
    with pytest.raises(ValueError, match="integral state must follow"):
        registry.register(_replace(pl, name="broken", integral=1))
    with pytest.raises(KeyError, match="unknown plant 'broken'"):
        registry.get("broken")


def test_every_controller_kind_runs_a_law_the_loop_knows():
    """The table of kinds is the one place a kind is defined: its law exists, a law that
    runs in the compiled loop has the loop's code, and what it needs is a capability."""
    from twrctl.models.kinds import GAINS, KINDS, LAWS, OWN_LOOP, law_of
    from twrctl.sim import codes

    caps = {registry.SOFT, registry.ESTIMATOR, registry.ITERATION, registry.SDC_GAIN,
            registry.EV3}
    # every gain the compiled loop runs has its code (the one place codes are derived)
    assert set(codes.CTRL) == set(GAINS) - {OWN_LOOP}
    assert {law.gain for law in LAWS.values() if law.engine} <= set(codes.CTRL)
    for name, kind in KINDS.items():
        assert kind.law in LAWS and kind.needs <= caps, name
        assert law_of(name, "sdc") in LAWS
    assert law_of("lqr", "sdc") == "lqr-sdc-b" and law_of("freezing", "sdc") == "freezing"
    assert [LAWS[k].table for k in ("lqr", "lqr-sdc-b", "freezing", "iteration")] == [
        "fixed", "sdc-b", "freezing", None]
