"""Wave disturbance: spectrum, realisation, Froude-Krylov forces, drift, validation.

Reference values are computed here independently: the JONSWAP formula typed again from
DNV-RP-C205, Welch PSD estimates (scipy), and a brute-force quadrature of the incident
pressure over the box hull's faces.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

scipy_signal = pytest.importorskip("scipy.signal")

from asv_envs.core import waves as W  # noqa: E402

RHO_G = 1025.0 * 9.81


def jonswap_ref(w, hs, tp, gamma):
    """DNV-RP-C205 (3.5.5.1-3.5.5.4), typed independently."""
    wp = 2 * math.pi / tp
    spm = 5 / 16 * hs**2 * wp**4 / w**5 * np.exp(-5 / 4 * (wp / w) ** 4)
    sig = np.where(w <= wp, 0.07, 0.09)
    return (1 - 0.287 * np.log(gamma)) * spm * gamma ** np.exp(-0.5 * ((w - wp) / (sig * wp)) ** 2)


def band_target(hs, tp, gamma):
    """Target S on [0.5 wp, 4 wp], normalised to m0 = hs^2/16 as the module does."""
    wp = 2 * math.pi / tp
    w = np.linspace(0.5 * wp, 4 * wp, 20001)
    s = jonswap_ref(w, hs, tp, gamma)
    s *= (hs**2 / 16) / np.trapezoid(s, w)
    return w, s


def welch(x, fs, nperseg=4096):
    f, p = scipy_signal.welch(x, fs=fs, nperseg=nperseg, detrend=False)
    return 2 * math.pi * f, p / (2 * math.pi)  # one-sided PSD per rad/s


@pytest.mark.parametrize("gamma", [1.0, 3.3])
def test_jonswap_formula_and_m0(gamma):
    w = np.linspace(0.05, 40, 200001)
    s = W.jonswap(w, 0.05, 1.0, gamma)
    np.testing.assert_allclose(s, jonswap_ref(w, 0.05, 1.0, gamma), rtol=1e-12, atol=0)
    # the 1 - 0.287 ln(gamma) normalisation is approximate: m0 within 3 % of hs^2/16
    assert abs(np.trapezoid(s, w) / (0.05**2 / 16) - 1) < 0.03
    # peak at wp
    assert abs(w[np.argmax(s)] - 2 * math.pi) < 0.01 * 2 * math.pi


def test_components_exact_m0_and_band():
    wv = W.Waves(hs=0.07, tp=1.2, gamma=3.3, seed=3)
    om, k, a, ph = wv.components()
    assert abs(0.5 * np.sum(a**2) - 0.07**2 / 16) < 1e-15
    wp = 2 * math.pi / 1.2
    assert om.min() >= 0.5 * wp and om.max() <= 4 * wp
    np.testing.assert_allclose(k, om**2 / 9.81)
    assert np.all(np.diff(om) > 0)


@pytest.mark.parametrize("gamma,tp,seed", [(3.3, 1.0, 0), (1.0, 1.4, 1), (6.0, 0.8, 2)])
def test_realised_lines_follow_target_cdf(gamma, tp, seed):
    # the cumulative line spectrum sum_{w_i <= w} a_i^2/2 tracks int S within 1/M of m0
    hs = 0.05
    om, _, a, _ = W.Waves(hs=hs, tp=tp, gamma=gamma, seed=seed).components()
    wt, st = band_target(hs, tp, gamma)
    cdf_t = np.concatenate([[0], np.cumsum(0.5 * (st[1:] + st[:-1]) * np.diff(wt))])
    cdf_r = np.array([0.5 * np.sum(a[om <= w] ** 2) for w in wt[::50]])
    assert np.max(np.abs(cdf_r - cdf_t[::50])) <= (hs**2 / 16) * (1.0 / len(om) + 1e-3)


@pytest.mark.parametrize("gamma,tp", [(3.3, 1.0), (1.0, 1.4)])
def test_elevation_welch_matches_spectrum(gamma, tp):
    hs = 0.05
    wp_ = W.Waves(hs=hs, tp=tp, gamma=gamma, seed=11).vector()
    fs = 10.0  # [Hz] > 2 x 4 wp / 2 pi
    t = np.arange(0, 4000.0, 1 / fs)
    z = W.elevation_series(wp_, t, 1.3, -2.0)
    m0 = hs**2 / 16
    # significant height of the record
    assert abs(4 * z.std() / hs - 1) < 0.03
    w, p = welch(z, fs)
    wt, st = band_target(hs, tp, gamma)
    assert abs(np.trapezoid(p, w) / m0 - 1) < 0.10
    # peak frequency of the estimate (smoothed over +-0.05 wp) within 5 %
    wpk = 2 * math.pi / tp
    nsm = max(1, int(round(0.1 * wpk / (w[1] - w[0]))))
    ps = np.convolve(p, np.ones(nsm) / nsm, mode="same")
    assert abs(w[np.argmax(ps)] / wpk - 1) < 0.05
    # shape: energy in bands of 0.25 wp, each within 3 % of m0 of the target band energy
    for lo in np.arange(0.5, 3.0, 0.25) * wpk:
        sel = (w >= lo) & (w < lo + 0.25 * wpk)
        selt = (wt >= lo) & (wt < lo + 0.25 * wpk)
        e_est = np.trapezoid(p[sel], w[sel])
        e_tgt = np.trapezoid(st[selt], wt[selt])
        assert abs(e_est - e_tgt) < 0.03 * m0, (lo / wpk, e_est / m0, e_tgt / m0)


def brute_force_fk(k, chi, theta, L, B, T, n=48):
    """Integrate p = rho g e^{kz} cos(theta - k(x c + y s)) over the box's vertical faces."""
    c, s = math.cos(chi), math.sin(chi)
    gx, gw = np.polynomial.legendre.leggauss(n)

    def nodes(lo, hi):
        return 0.5 * (hi - lo) * gx + 0.5 * (hi + lo), 0.5 * (hi - lo) * gw

    zs, zw = nodes(-T, 0.0)
    xs, xw = nodes(-L / 2, L / 2)
    ys, yw = nodes(-B / 2, B / 2)

    def p(x, y, z):
        return RHO_G * np.exp(k * z) * np.cos(theta - k * (x * c + y * s))

    X = Y = N = 0.0
    Y_, Z_ = np.meshgrid(ys, zs, indexing="ij")
    WY = np.outer(yw, zw)
    for xf, sign in ((L / 2, -1.0), (-L / 2, 1.0)):  # bow: outward normal +x; stern: -x
        dF = sign * p(xf, Y_, Z_) * WY  # force in x per element
        X += dF.sum()
        N += (-Y_ * dF).sum()  # N = x Fy - y Fx
    X_, Z_ = np.meshgrid(xs, zs, indexing="ij")
    WX = np.outer(xw, zw)
    for yf, sign in ((B / 2, -1.0), (-B / 2, 1.0)):
        dF = sign * p(X_, yf, Z_) * WX
        Y += dF.sum()
        N += (X_ * dF).sum()
    return X, Y, N


@pytest.mark.parametrize("k,chi", [(4.0, 0.3), (4.0, math.pi / 2), (10.0, 2.4), (1.5, -1.0), (25.0, math.pi)])
def test_froude_krylov_against_quadrature(k, chi):
    L, B, T = W.CS2_LENGTH, W.CS2_BEAM, W.CS2_DRAFT
    cx, cy, cn = W.fk_coefficients(k, chi, L, B, T)
    for theta in (0.0, 0.9, 2.5):
        X, Y, N = brute_force_fk(k, chi, theta, L, B, T)
        ref = (-cx * RHO_G * math.sin(theta), -cy * RHO_G * math.sin(theta), cn * RHO_G * math.cos(theta))
        np.testing.assert_allclose((X, Y, N), ref, rtol=1e-9, atol=1e-9)


def test_long_wave_limit_is_buoyancy_of_slope():
    # X -> -rho g V d(zeta)/dx with zeta = cos(theta - k x): slope k sin(theta)
    L, B, T = W.CS2_LENGTH, W.CS2_BEAM, W.CS2_DRAFT
    k = 1e-3
    cx, _, _ = W.fk_coefficients(k, 0.0, L, B, T)
    assert abs(cx / (L * B * T * k) - 1) < 1e-3


def test_force_welch_matches_transfer_times_spectrum():
    hs, tp, gamma = 0.05, 1.0, 3.3
    wv = W.Waves(hs=hs, tp=tp, gamma=gamma, direction=0.4, seed=5)
    wp_ = wv.vector()
    psi = 0.4 - math.pi / 3  # chi = 60 deg
    fs = 10.0
    t = np.arange(0, 3000.0, 1 / fs)
    f = W.wave_force_series(wp_, t, 0.0, 0.0, psi, parts=True)
    wt, st = band_target(hs, tp, gamma)
    kt = wt**2 / 9.81
    coef = np.array([W.fk_coefficients(kk, math.pi / 3, wv.length, wv.beam, wv.draft) for kk in kt])
    for j in range(3):
        target = np.trapezoid((RHO_G * coef[:, j]) ** 2 * st, wt)
        w, p = welch(f[:, j], fs)
        assert abs(np.trapezoid(p, w) / target - 1) < 0.10
        assert abs(f[:, j].var() / target - 1) < 0.10


def test_drift_mean_direction_and_hs_squared():
    for hs in (0.03, 0.06):
        wv = W.Waves(hs=hs, tp=1.0, direction=1.0, seed=7)
        wp_ = wv.vector()
        t = np.arange(0, 3000.0, 0.1)
        for chi in (0.0, math.pi / 2, 2.0):
            f = W.wave_force_series(wp_, t, 0.0, 0.0, 1.0 - chi, parts=True)
            m0 = hs**2 / 16
            proj = wv.beam * abs(math.cos(chi)) + wv.length * abs(math.sin(chi))
            mean_ref = wv.drift_coeff * RHO_G * m0 * proj
            fd = f[:, 3:5].mean(0)
            assert abs(math.hypot(*fd) / mean_ref - 1) < 0.08
            # along the wave direction, seen from the body: (cos chi, sin chi)
            np.testing.assert_allclose(fd / math.hypot(*fd), (math.cos(chi), math.sin(chi)), atol=1e-9)
            assert np.all(f[:, 5] == 0.0)
            # slowly varying (difference frequencies): most of its fluctuation lies below wp / 2,
            # where the first-order force has almost none
            x = f[:, 4] if chi else f[:, 3]
            w, p = welch(x - x.mean(), 10.0)
            lo = w < 0.5 * 2 * math.pi
            assert np.trapezoid(p[lo], w[lo]) > 0.6 * np.trapezoid(p, w)
            x1 = f[:, 1] if chi else f[:, 0]
            w1, p1 = welch(x1, 10.0)
            assert np.trapezoid(p1[w1 < math.pi], w1[w1 < math.pi]) < 0.01 * np.trapezoid(p1, w1)


def test_first_order_force_has_zero_mean():
    wp_ = W.Waves(hs=0.05, tp=1.0, seed=2).vector()
    f = W.wave_force_series(wp_, np.arange(0, 2000.0, 0.1), 0.0, 0.0, 0.7, parts=True)
    assert np.all(np.abs(f[:, :3].mean(0)) < 0.02 * f[:, :3].std(0) + 1e-12)


def test_body_frame_depends_on_relative_angle_and_rotation():
    wa = W.Waves(hs=0.05, tp=1.0, direction=0.3, seed=9).vector()
    wb = W.Waves(hs=0.05, tp=1.0, direction=1.5, seed=9).vector()
    for t in (0.0, 3.7, 12.2):
        np.testing.assert_allclose(W.wave_force(wa, t, 0.1), W.wave_force(wb, t, 1.3), rtol=1e-12, atol=1e-12)
    # the earth-frame first-order force of a beam sea is along the wave direction for any heading
    wv = W.Waves(hs=0.05, tp=1.0, direction=0.3, seed=9, drift_coeff=0.0)
    psi = 0.3 - math.pi / 2
    X, Y, N = W.wave_force(wv.vector(), 5.0, psi)
    assert abs(X) < 1e-9 * abs(Y) and abs(N) < 1e-9 * abs(Y)
    Fe = (math.cos(psi) * X - math.sin(psi) * Y, math.sin(psi) * X + math.cos(psi) * Y)
    assert abs(Fe[0] * math.sin(0.3) - Fe[1] * math.cos(0.3)) < 1e-9 * abs(Y)


def test_position_shifts_phase_by_wavenumber():
    # a one-component sea: moving the vessel by one wavelength along the wave leaves the force unchanged
    wv = W.Waves(hs=0.05, tp=1.0, direction=0.8, seed=4, n_components=1)
    wp_ = wv.vector()
    lam = 2 * math.pi / wp_[W.N_HEADER + 1]
    a = W.wave_force_at(wp_, 2.0, 0.5, 0.2, 0.1)
    b = W.wave_force_at(wp_, 2.0, 0.5 + lam * math.cos(0.8), 0.2 + lam * math.sin(0.8), 0.1)
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
    z0 = W.wave_elevation(wp_, 2.0, 0.5, 0.2)
    zh = W.wave_elevation(wp_, 2.0, 0.5 + 0.5 * lam * math.cos(0.8), 0.2 + 0.5 * lam * math.sin(0.8))
    assert abs(z0 + zh) < 1e-12


def test_determinism_and_seed():
    a = W.Waves(hs=0.05, tp=1.0, seed=1).vector()
    b = W.Waves(hs=0.05, tp=1.0, seed=1).vector()
    c = W.Waves(hs=0.05, tp=1.0).vector(seed=2)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    t = np.linspace(0, 50, 501)
    assert np.array_equal(W.wave_force_series(a, t, psi=0.3), W.wave_force_series(b, t, psi=0.3))
    with pytest.raises(ValueError, match="seed"):
        W.Waves(hs=0.05, tp=1.0).vector()


def test_zero_hs_zero_force():
    wp_ = W.Waves(hs=0.0, tp=1.0, seed=0).vector()
    f = W.wave_force_series(wp_, np.linspace(0, 100, 1001), 3.0, -1.0, 0.4, parts=True)
    assert np.all(f == 0.0)
    assert W.wave_elevation(wp_, 3.0, 1.0, 1.0) == 0.0


def test_validation_and_dict_round_trip():
    wv = W.Waves.from_dict({"kind": "waves", "hs": 0.04, "tp": 0.9, "direction": 1.0, "gamma": 2.0, "seed": 3})
    assert wv == W.Waves.from_dict(wv.to_dict())
    for bad, key in (
        ({"hs": -0.1}, "hs"),
        ({"tp": 0.0}, "tp"),
        ({"hs": float("nan")}, "hs"),
        ({"direction": float("inf")}, "direction"),
        ({"gamma": 0.5}, "gamma"),
    ):
        with pytest.raises(ValueError, match=key):
            W.Waves(**bad)
    with pytest.raises(ValueError, match="Hs"):
        W.Waves.from_dict({"kind": "waves", "Hs": 0.1})
    with pytest.raises(ValueError, match="kind"):
        W.Waves.from_dict({"kind": "wind"})
    with pytest.raises(TypeError, match="seed"):
        W.Waves(seed=1.5)


def test_callable_from_a_numba_kernel_and_pure_python():
    from numba import njit

    @njit
    def fleet_wave_forces(wp, t, eta, w):
        for i in range(eta.shape[0]):
            w[i, 0], w[i, 1], w[i, 2] = W.wave_force_at(wp, t, eta[i, 0], eta[i, 1], eta[i, 2])

    wp_ = W.Waves(hs=0.05, tp=1.0, direction=0.5, seed=8).vector()
    eta = np.array([[0.0, 0.0, 0.1], [3.0, -1.0, 1.2], [-2.0, 4.0, -2.0]])
    w = np.empty((3, 3))
    fleet_wave_forces(wp_, 7.3, eta, w)
    for i in range(3):
        np.testing.assert_allclose(w[i], W.wave_force_at.py_func(wp_, 7.3, *eta[i]), rtol=1e-12, atol=1e-12)
    # vessels at different positions feel different phases of the same sea
    assert not np.allclose(w[0], w[1])
