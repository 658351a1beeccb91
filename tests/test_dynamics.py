"""CyberShip II model (asv_envs.dynamics) against the spec's section 1, typed in conftest."""

import math

import numpy as np
import pytest

from asv_envs.dynamics import CYBERSHIP2_LIMITS, PRESETS, VesselModel, VesselParams

BATCH_SHAPES = [(), (5,), (4, 5)]


def _random_state(rng, shape):
    eta = np.concatenate([rng.uniform(-20, 20, shape + (2,)), rng.uniform(-math.pi, math.pi, shape + (1,))], axis=-1)
    nu = rng.uniform([-1.5, -0.8, -0.6], [1.5, 0.8, 0.6], shape + (3,))
    tau = rng.uniform(-5, 5, shape + (3,))
    w = rng.uniform(-1, 1, shape + (3,))
    return eta, nu, tau, w


def _reference_step(spec, eta, nu, f, dt, Dfun=None):
    """Independent RK4 (conftest) applied vessel by vessel over any batch shape."""
    Dfun = Dfun or spec.D
    e1, n1 = np.empty_like(eta), np.empty_like(nu)
    for idx in np.ndindex(eta.shape[:-1]):
        e1[idx], n1[idx] = spec.rk4(eta[idx], nu[idx], f[idx], dt, Dfun)
    return e1, n1


def test_mass_matrix_is_the_spec_value(spec):
    model = VesselModel.cybership2()
    np.testing.assert_allclose(model.M, [[25.8, 0, 0], [0, 33.8, 1.0948], [0, 1.0948, 2.76]], rtol=0, atol=1e-12)
    np.testing.assert_allclose(model.M, spec.M, rtol=0, atol=1e-12)
    assert CYBERSHIP2_LIMITS == spec.limits


@pytest.mark.parametrize("shape", BATCH_SHAPES, ids=str)
@pytest.mark.parametrize("with_w", [False, True], ids=["w=None", "w"])
def test_step_matches_independent_rk4(spec, rng, shape, with_w):
    model = VesselModel.cybership2()
    eta, nu, tau, w = _random_state(rng, shape)
    dt = 0.05
    eta1, nu1 = model.step(eta, nu, tau, dt, w=w if with_w else None)
    f = tau + w if with_w else tau
    ref_eta, ref_nu = _reference_step(spec, eta, nu, f, dt)
    assert eta1.shape == eta.shape and nu1.shape == nu.shape
    assert eta1.dtype == np.float64 and nu1.dtype == np.float64
    np.testing.assert_allclose(eta1, ref_eta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(nu1, ref_nu, rtol=0, atol=1e-12)
    # the step actually moved the state (the comparison above is not between two no-ops)
    assert np.abs(nu1 - nu).max() > 1e-3


def test_step_broadcasts_a_single_tau_and_w(spec, rng):
    model = VesselModel.cybership2()
    eta, nu, _, _ = _random_state(rng, (4, 5))
    tau, w = np.array([1.0, -0.5, 0.2]), np.array([0.1, 0.2, -0.05])
    eta1, nu1 = model.step(eta, nu, tau, 0.02, w=w)
    ref_eta, ref_nu = _reference_step(spec, eta, nu, np.broadcast_to(tau + w, eta.shape), 0.02)
    np.testing.assert_allclose(eta1, ref_eta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(nu1, ref_nu, rtol=0, atol=1e-12)


def test_many_small_steps_track_a_hand_checked_surge_equilibrium():
    """Pure surge: the steady speed solves tau_u = d11(u) u (hand-checkable quadratic-cubic)."""
    model = VesselModel.cybership2()
    tau_u = 2.0
    eta, nu = np.zeros(3), np.zeros(3)
    for _ in range(4000):  # 200 s, about 40 linearised surge time constants
        eta, nu = model.step(eta, nu, [tau_u, 0.0, 0.0], 0.05)
    u = nu[0]
    assert abs((0.7225 + 1.3274 * u + 5.8664 * u * u) * u - tau_u) < 1e-9
    assert abs(nu[1]) < 1e-15 and abs(nu[2]) < 1e-15 and abs(eta[1]) < 1e-15
    assert eta[0] > 20 * u  # it went straight ahead


@pytest.mark.parametrize("shape", BATCH_SHAPES, ids=str)
def test_accel_matches_minv_of_the_force_balance(spec, rng, shape):
    model = VesselModel.cybership2()
    _, nu, tau, w = _random_state(rng, shape)
    got = model.accel(nu, tau, w)
    ref = np.empty_like(nu)
    for idx in np.ndindex(shape):
        ref[idx] = spec.Minv @ (tau[idx] + w[idx] - spec.C(nu[idx]) @ nu[idx] - spec.D(nu[idx]) @ nu[idx])
    assert got.shape == nu.shape
    np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(model.accel(nu, tau), model.accel(nu, tau, np.zeros_like(tau)), rtol=0, atol=0)


def test_coriolis_does_no_work(spec, rng):
    """C(nu) is skew-symmetric: nu . C(nu) nu = 0, so with D = 0 kinetic energy is conserved."""
    for _ in range(20):
        nu = rng.normal(size=3)
        assert abs(nu @ spec.C(nu) @ nu) < 1e-12
    # the package's C enters the same way: with tau = C nu + D nu the acceleration is zero
    model = VesselModel.cybership2()
    nu = np.array([0.7, -0.2, 0.3])
    tau = spec.C(nu) @ nu + spec.D(nu) @ nu
    np.testing.assert_allclose(model.accel(nu, tau), 0.0, atol=1e-13)


def test_2004_preset_differs_as_documented(spec, rng):
    new, old = VesselModel.cybership2(), VesselModel.preset("cybership2_2004")
    np.testing.assert_array_equal(new.M, old.M)  # same rigid body and added mass
    for _ in range(10):
        _, nu, tau, w = _random_state(rng, ())
        ref = spec.Minv @ (tau + w - spec.C(nu) @ nu - spec.D2004(nu) @ nu)
        np.testing.assert_allclose(old.accel(nu, tau, w), ref, rtol=1e-13, atol=1e-13)
        assert np.abs(old.accel(nu, tau, w) - new.accel(nu, tau, w)).max() > 1e-3
    eta, nu, tau, w = _random_state(rng, (3,))
    got = old.step(eta, nu, tau, 0.05, w)
    ref = _reference_step(spec, eta, nu, tau + w, 0.05, spec.D2004)
    np.testing.assert_allclose(got[0], ref[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[1], ref[1], rtol=0, atol=1e-12)


def test_presets_and_unknown_preset():
    assert set(PRESETS) == {"cybership2", "cybership2_2004"}
    assert VesselModel.preset("cybership2").params == VesselModel.cybership2().params
    with pytest.raises(ValueError, match="unknown vessel preset"):
        VesselModel.preset("cybership3")


@pytest.mark.parametrize(
    "eta_shape, nu_shape, tau_shape",
    [((2,), (2,), (2,)), ((5, 3), (4, 3), (5, 3)), ((5, 3), (5, 2), (5, 3)), ((5, 3), (5, 3), (4, 3)),
     ((5, 3), (5, 3), (2,)), ((3,), (3,), (5, 3))],
    ids=["not-3-dof", "eta-nu-batch-mismatch", "nu-2-dof", "tau-batch-mismatch", "tau-2-dof", "tau-larger"],
)
def test_step_rejects_bad_shapes(eta_shape, nu_shape, tau_shape):
    model = VesselModel.cybership2()
    with pytest.raises(ValueError):
        model.step(np.zeros(eta_shape), np.zeros(nu_shape), np.zeros(tau_shape), 0.01)


def test_step_rejects_bad_w_shape():
    with pytest.raises(ValueError):
        VesselModel.cybership2().step(np.zeros((5, 3)), np.zeros((5, 3)), np.zeros((5, 3)), 0.01, w=np.zeros((4, 3)))


@pytest.mark.parametrize("dt", [0.0, -0.01, math.nan, math.inf, -math.inf])
def test_step_rejects_bad_dt(dt):
    with pytest.raises(ValueError, match="dt"):
        VesselModel.cybership2().step(np.zeros(3), np.zeros(3), np.zeros(3), dt)


@pytest.mark.parametrize("with_w", [False, True])
def test_nothing_is_mutated_in_place(rng, with_w):
    model = VesselModel.cybership2()
    eta, nu, tau, w = _random_state(rng, (4, 5))
    copies = [x.copy() for x in (eta, nu, tau, w)]
    eta1, nu1 = model.step(eta, nu, tau, 0.05, w=w if with_w else None)
    acc = model.accel(nu, tau, w)
    for x, c in zip((eta, nu, tau, w), copies):
        np.testing.assert_array_equal(x, c)
    for out in (eta1, nu1, acc):
        for x in (eta, nu, tau, w):
            assert not np.shares_memory(out, x)
    # list inputs are accepted and give the same result as arrays
    e2, n2 = model.step(eta.tolist(), nu.tolist(), tau.tolist(), 0.05, w=w.tolist() if with_w else None)
    np.testing.assert_array_equal(e2, eta1)
    np.testing.assert_array_equal(n2, nu1)


@pytest.mark.parametrize(
    "field, value", [("m", -1.0), ("Iz", 0.0), ("X_u", math.nan), ("Y_vdot", math.inf), ("m", "heavy"), ("Y_vdot", 40.0)]
)
def test_vessel_params_validation(field, value):
    with pytest.raises(ValueError):
        VesselParams(**{field: value})
