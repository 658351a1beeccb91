"""Potential functions (spec section 3): values, gradients against finite differences, bands."""

import math

import numpy as np
import pytest

from asv_envs.control.potentials import (
    connectivity_factor,
    connectivity_gradient,
    connectivity_potential,
    repulsive_factor,
    repulsive_gradient,
    repulsive_potential,
)

# (name, inner radius, outer radius) of the three bands of the paper
REPULSIVE_BANDS = [("collision", 1.0, 2.0), ("obstacle", 6.0, 7.0)]
CONNECTIVITY_BAND = (5.0, 6.0)


def _points_in_band(rng, lo, hi, n=50, margin=0.03):
    """Planar points with lo + margin < |p| < hi - margin, random directions."""
    r = rng.uniform(lo + margin * (hi - lo), hi - margin * (hi - lo), n)
    ang = rng.uniform(-math.pi, math.pi, n)
    return np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)


def _central_fd(f, p, h=1e-6):
    g = np.zeros(2)
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        g[k] = (f(p + e) - f(p - e)) / (2 * h)
    return g


@pytest.mark.parametrize("name, R, Rb", REPULSIVE_BANDS, ids=[b[0] for b in REPULSIVE_BANDS])
def test_repulsive_potential_is_the_spec_formula(spec, rng, name, R, Rb):
    p = _points_in_band(rng, R, Rb)
    got = repulsive_potential(p, R, Rb)
    ref = [spec.V_rep(x, R, Rb) for x in p]
    np.testing.assert_allclose(got, ref, rtol=1e-13)
    assert np.all(got > 0)


@pytest.mark.parametrize("name, R, Rb", REPULSIVE_BANDS, ids=[b[0] for b in REPULSIVE_BANDS])
def test_repulsive_gradient_equals_finite_differences(spec, rng, name, R, Rb):
    p = _points_in_band(rng, R, Rb)
    got = repulsive_gradient(p, R, Rb)
    fd = np.array([_central_fd(lambda x: spec.V_rep(x, R, Rb), x) for x in p])
    np.testing.assert_allclose(got, fd, rtol=1e-5, atol=1e-7)
    # and the spec's closed form, to rounding
    np.testing.assert_allclose(got, [spec.grad_rep(x, R, Rb) for x in p], rtol=1e-12)
    # repulsive: the gradient points towards the other body (descending it pushes apart)
    assert np.all(np.sum(got * p, axis=1) < 0)


def test_connectivity_potential_is_the_spec_formula_made_continuous(spec, rng):
    Rm, Rbm = CONNECTIVITY_BAND
    p = _points_in_band(rng, Rm, Rbm)
    got = connectivity_potential(p, Rm, Rbm)
    ref = [spec.V_con(x, Rm, Rbm) - 1.0 / (2 * (Rbm**2 - Rm**2)) for x in p]
    np.testing.assert_allclose(got, ref, rtol=1e-12)
    # continuous at R_m: zero just inside and just outside
    assert connectivity_potential(np.array([Rm - 1e-9, 0.0]), Rm, Rbm) == 0.0
    assert 0 < connectivity_potential(np.array([Rm + 1e-9, 0.0]), Rm, Rbm) < 1e-9


def test_connectivity_gradient_equals_finite_differences(spec, rng):
    Rm, Rbm = CONNECTIVITY_BAND
    p = _points_in_band(rng, Rm, Rbm)
    got = connectivity_gradient(p, Rm, Rbm)
    fd = np.array([_central_fd(lambda x: spec.V_con(x, Rm, Rbm), x) for x in p])
    np.testing.assert_allclose(got, fd, rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(got, [spec.grad_con(x, Rm, Rbm) for x in p], rtol=1e-12)
    # attractive: descending the gradient shortens the edge
    assert np.all(np.sum(got * p, axis=1) > 0)


@pytest.mark.parametrize("name, R, Rb", REPULSIVE_BANDS, ids=[b[0] for b in REPULSIVE_BANDS])
def test_kernels_give_the_gradient_factor(spec, rng, name, R, Rb):
    for p in _points_in_band(rng, R, Rb, n=20):
        s = float(p @ p)
        np.testing.assert_allclose(repulsive_factor(s, R, Rb) * p, spec.grad_rep(p, R, Rb), rtol=1e-12)
    Rm, Rbm = CONNECTIVITY_BAND
    for p in _points_in_band(rng, Rm, Rbm, n=20):
        s = float(p @ p)
        np.testing.assert_allclose(connectivity_factor(s, Rm, Rbm) * p, spec.grad_con(p, Rm, Rbm), rtol=1e-12)


@pytest.mark.parametrize("kind", ["collision", "obstacle", "connectivity"])
def test_everything_is_zero_outside_the_band(rng, kind):
    lo, hi = {"collision": (1.0, 2.0), "obstacle": (6.0, 7.0), "connectivity": CONNECTIVITY_BAND}[kind]
    if kind == "connectivity":
        pot, grad, factor = connectivity_potential, connectivity_gradient, connectivity_factor
    else:
        pot, grad, factor = repulsive_potential, repulsive_gradient, repulsive_factor
    radii = np.concatenate([rng.uniform(0.0, 0.999 * lo, 20), rng.uniform(1.001 * hi, 3 * hi, 20)])
    ang = rng.uniform(-math.pi, math.pi, radii.size)
    p = np.stack([radii * np.cos(ang), radii * np.sin(ang)], axis=1)
    p = np.concatenate([p, [[0.0, 0.0], [lo, 0.0], [0.0, -lo], [hi, 0.0], [0.0, hi]]])  # exact band edges
    np.testing.assert_array_equal(pot(p, lo, hi), 0.0)
    np.testing.assert_array_equal(grad(p, lo, hi), 0.0)
    for s in (0.0, lo * lo, hi * hi, 0.5 * lo * lo, 4 * hi * hi):  # band edges included
        assert factor(s, lo, hi) == 0.0


def test_repulsive_potential_blows_up_towards_R_and_vanishes_at_R_bar():
    R, Rb = 1.0, 2.0
    near = repulsive_potential(np.array([[R + 1e-4, 0.0]]), R, Rb)[0]
    assert near > 1e7
    far = repulsive_potential(np.array([[Rb - 1e-6, 0.0]]), R, Rb)[0]
    assert 0 < far < 1e-10
    # gradient also vanishes continuously at R_bar (the factor has (s - R_bar^2) in the numerator)
    assert abs(repulsive_factor((Rb - 1e-9) ** 2, R, Rb)) < 1e-8


def test_vectorised_wrappers_keep_batch_shapes(rng):
    p = rng.uniform(-8, 8, (4, 5, 2))
    assert repulsive_potential(p, 1.0, 2.0).shape == (4, 5)
    assert repulsive_gradient(p, 1.0, 2.0).shape == (4, 5, 2)
    assert connectivity_potential(p, 5.0, 6.0).shape == (4, 5)
    assert connectivity_gradient(p, 5.0, 6.0).shape == (4, 5, 2)
    # batched result equals the pointwise one
    flat = repulsive_gradient(p.reshape(-1, 2), 1.0, 2.0).reshape(4, 5, 2)
    np.testing.assert_array_equal(repulsive_gradient(p, 1.0, 2.0), flat)


@pytest.mark.parametrize("fn", [repulsive_potential, repulsive_gradient, connectivity_potential, connectivity_gradient])
def test_non_planar_input_is_rejected(fn):
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\)"):
        fn(np.zeros((4, 3)), 1.0, 2.0)
