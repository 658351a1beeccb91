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


# ----------------------------------------------------------------------------- waves in the simulator
# Disturbance(kind="waves") through FleetSim and the Gymnasium env. The applied force is read back
# from the trajectory by inverse dynamics with the spec's independent M, C(nu), D(nu) (conftest):
# with the force f held over an RK4 step, (nu_{k+1} - nu_k) / dt = M^-1 f - avg M^-1 (C + D) nu,
# the average taken by the trapezoid rule (error O(dt^2) of a term ~100 x smaller than f).

from asv_envs.core.plant import fleet_wave_forces  # noqa: E402
from asv_envs.sim.fleet_sim import FleetSim, SimSettings  # noqa: E402
from asv_envs.task.scenario import Disturbance, Formation, Path, Scenario  # noqa: E402


def _fleet(dist, eta=((0.0, 0.0, 0.0),)):
    eta = np.array(eta, dtype=np.float64)
    n = len(eta)
    return Scenario(name="waves-test", edges=tuple((i, i + 1) for i in range(n - 1)), leader=(0,), path=Path(),
                    formation=Formation(offsets=np.zeros((n, 3))), initial_eta=eta, duration=1e5, disturbance=dist)


def _record(sim, n, seed):
    """Reset with default_rng(seed), n zero-action steps: t (n+1,), eta, nu (n+1, N, 3), bias (n, N, 3)."""
    rng = np.random.default_rng(seed)
    sim.reset(rng)
    st = sim.state
    a = np.zeros((sim.B, sim.N, 3))
    t, eta, nu, bias = np.empty(n + 1), np.empty((n + 1, sim.N, 3)), np.empty((n + 1, sim.N, 3)), np.empty((n, sim.N, 3))
    t[0], eta[0], nu[0] = st.t[0], st.eta[0], st.nu[0]
    for k in range(n):
        sim.step(a, rng)
        assert np.all(st.tau[0] == 0.0)  # zero action: the plant sees the disturbance only
        t[k + 1], eta[k + 1], nu[k + 1], bias[k] = st.t[0], st.eta[0], st.nu[0], st.bias[0]
    return t, eta, nu, bias


def _applied_force(spec, nu, dt):
    """(n, N, 3) force held over each step, by inverse dynamics of the recorded nu (n+1, N, 3)."""
    cd = np.array([[(spec.C(x) + spec.D(x)) @ x for x in row] for row in nu])
    return ((nu[1:] - nu[:-1]) / dt + 0.5 * (cd[1:] + cd[:-1]) @ spec.Minv.T) @ spec.M.T


def _forces_at(wp, t, eta):
    return np.array([fleet_wave_forces(wp, t[k], eta[k], np.empty((eta.shape[1], 3))) for k in range(len(t) - 1)])


def test_simulator_applies_each_vessels_wave_force_at_its_pose_and_time(spec):
    dt = 0.01  # one control step per agent step: every RK4 step is observable
    d = Disturbance(kind="waves", hs=0.04, tp=0.9, direction=0.5)
    sim = FleetSim([_fleet(d, ((0.0, 0.0, 0.3), (2.5, 0.5, -1.0), (5.0, -0.5, 2.0)))], SimSettings(dt=dt, control_dt=dt))
    t, eta, nu, _ = _record(sim, 600, 3)
    w = _applied_force(spec, nu, dt)
    ref = _forces_at(sim.task.waves[0], t, eta)
    scale = ref.std(axis=0)  # (N, 3) rms of each vessel's force
    assert np.all(scale > 0.05)
    np.testing.assert_array_less(np.abs(w - ref), 3e-3 * scale.max())
    # held at the pose and time of the step's start: the force one step later is far off
    late = _forces_at(sim.task.waves[0], t + dt, eta)
    assert np.abs(w - late).max() > 0.05 * scale.max()
    # each vessel feels its own phase of the sea
    assert np.abs(ref[:, 0] - ref[:, 1]).max() > 0.5 * scale.max()


def test_sway_force_spectrum_through_the_simulator_matches_the_target(spec):
    """Welch PSD of the beam-sea sway force the plant receives vs (rho g c_y)^2 S_J, 2000 s record.

    Tolerances: the realisation puts m0 / M of the elevation energy on each of M = 100 lines
    (random frequencies inside equal-energy bins), so its cumulative force spectrum can lie one
    line's force variance (`line`, 1.9 % here) off the target's anywhere, plus the realised total's
    own offset (a weighted sum over the random line positions, ~2 %); Welch's Hann window
    (resolution 0.06 rad/s) smears it by less than that. Cumulative spectra within 2 lines + 1 %
    (4.8 %; seeds 1-3 give 1.8-3.3 %), total variance within 6 % (seeds 1-3: 1.2-2.2 %; the record
    is 2000 peak periods long, statistical error < 1 %), the smoothed peak within 5 % of the target's.
    """
    hs, tp, gamma, dt = 0.03, 1.0, 3.3, 0.05  # 20 Hz > 2 x 4 wp / 2 pi
    d = Disturbance(kind="waves", hs=hs, tp=tp, direction=math.pi / 2, gamma=gamma, drift_coeff=0.0)  # beam sea
    sim = FleetSim([_fleet(d)], SimSettings(dt=dt, control_dt=dt))
    t, eta, nu, _ = _record(sim, 40000, 1)
    y = _applied_force(spec, nu, dt)[:, 0, 1]
    wt, st = band_target(hs, tp, gamma)
    cy = np.array([W.fk_coefficients(k, math.pi / 2, W.CS2_LENGTH, W.CS2_BEAM, W.CS2_DRAFT)[1] for k in wt**2 / 9.81])
    target = (RHO_G * cy) ** 2 * st
    var_t = np.trapezoid(target, wt)
    w, p = welch(y, 1 / dt, nperseg=2048)
    assert abs(y.var() / var_t - 1) < 0.06
    assert abs(np.trapezoid(p, w) / var_t - 1) < 0.06
    om, _, a, _ = W.Waves(hs=hs, tp=tp, gamma=gamma, seed=0).components()
    line = np.max((RHO_G * np.interp(om, wt, cy)) ** 2 * a**2 / 2) / var_t  # largest line share of the variance
    cdf_t = np.concatenate([[0], np.cumsum(0.5 * (target[1:] + target[:-1]) * np.diff(wt))]) / var_t
    cdf_e = np.concatenate([[0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(w))]) / var_t
    grid = np.linspace(0.3, 4.5, 400) * 2 * math.pi / tp
    assert np.max(np.abs(np.interp(grid, w, cdf_e) - np.interp(grid, wt, cdf_t))) < 2 * line + 0.01
    wpk = 2 * math.pi / tp
    nsm = max(1, int(round(0.1 * wpk / (w[1] - w[0]))))
    ps = np.convolve(p, np.ones(nsm) / nsm, mode="same")
    peak_t = wt[np.argmax(target)]
    assert abs(w[np.argmax(ps)] / peak_t - 1) < 0.05


def test_beam_sea_sways_head_sea_surges_and_drift_follows_the_waves(spec):
    dt, hs = 0.05, 0.03
    out = {}
    for name, direction in (("head", math.pi), ("beam", math.pi / 2)):  # vessels head along x (psi = 0)
        sim = FleetSim([_fleet(Disturbance(kind="waves", hs=hs, tp=1.0, direction=direction))],
                       SimSettings(dt=dt, control_dt=dt))
        _, _, nu, _ = _record(sim, 4000, 2)
        out[name] = _applied_force(spec, nu, dt)[:, 0]
    assert out["beam"][:, 1].std() > 1e3 * out["head"][:, 1].std()  # a head sea has no sway force (symmetry)
    assert out["beam"][:, 1].std() > 3.0 * out["head"][:, 0].std()  # the long side takes the beam sea
    # the mean drift pushes along the waves: C_dr rho g m0 x projected length (B head on, L abeam)
    m0 = hs**2 / 16
    assert abs(out["head"][:, 0].mean() / (-0.2 * RHO_G * m0 * W.CS2_BEAM) - 1) < 0.1
    assert abs(out["beam"][:, 1].mean() / (0.2 * RHO_G * m0 * W.CS2_LENGTH) - 1) < 0.15


def test_sea_is_seeded_by_the_reset_and_new_every_episode():
    import gymnasium as gym

    kw = dict(disturbance={"kind": "waves", "hs": 0.03, "tp": 1.0, "direction": 0.5})
    env = gym.make("ASVFormation-v0", **kw)
    rows = []
    for seed in (5, 5, 6, None):
        env.reset(seed=seed)
        a = np.zeros(env.action_space.shape, dtype=np.float32)
        for _ in range(10):
            env.step(a)
        u = env.unwrapped
        rows.append((u.sim.task.waves[0].copy(), u.sim.state.eta[0].copy()))
    (w5, e5), (w5b, e5b), (w6, e6), (wn, _) = rows
    assert np.array_equal(w5, w5b) and np.array_equal(e5, e5b)
    assert not np.array_equal(w6[W.N_HEADER:], w5[W.N_HEADER:]) and not np.array_equal(e6, e5)
    assert not np.array_equal(wn[W.N_HEADER:], w6[W.N_HEADER:])  # reset without a seed: the next sea of the stream
    # the header is the scenario's sea, the lines a realisation of it
    assert w5[W.W_M] == 100 and w5[W.W_BETA] == 0.5 and w5[W.W_GAIN] == 1.0
    om, a = w5[W.N_HEADER:W.N_HEADER + 100], w5[W.N_HEADER + 200:W.N_HEADER + 300]
    assert abs(0.5 * np.sum(a**2) - 0.03**2 / 16) < 1e-15 and np.all(np.diff(om) > 0)
    # the same sea as the standalone model's for the seed the reset drew
    rng = np.random.default_rng(77)
    sim = FleetSim([_fleet(Disturbance(kind="waves", hs=0.03, tp=1.0, direction=0.5))])
    sim.reset(rng)
    rng2 = np.random.default_rng(77)
    rng2.standard_normal((1, 1, 3))  # the reset's sensor-noise draw comes first
    ref = W.Waves(hs=0.03, tp=1.0, direction=0.5).vector(int(rng2.integers(2**63 - 1)))
    np.testing.assert_array_equal(sim.task.waves[0, : len(ref)], ref)
    assert np.all(sim.task.waves[0, len(ref):] == 0.0)


def test_waves_compose_with_currents_as_the_sum_of_the_parts(spec):
    dt = 0.05
    waves = dict(kind="waves", hs=0.03, tp=1.0, direction=1.0)
    gm = dict(sigma=(0.3, 0.2, 0.05), tau_c=5.0, bias=(0.2, -0.1, 0.02))
    both = FleetSim([_fleet(Disturbance(**waves, currents=True, **gm))], SimSettings(dt=dt, control_dt=dt))
    t, eta, nu, bias = _record(both, 400, 9)
    w = _applied_force(spec, nu, dt)
    wave_part = _forces_at(both.task.waves[0], t, eta)
    np.testing.assert_array_less(np.abs(w - (wave_part + bias)), 3e-3 * wave_part.std())
    assert bias[:, 0].std() > 0.02  # the Gauss-Markov force varies
    # the sea of a seed does not depend on the currents
    alone = FleetSim([_fleet(Disturbance(**waves, **gm))], SimSettings(dt=dt, control_dt=dt))
    ta, etaa, nua, biasa = _record(alone, 400, 9)
    np.testing.assert_array_equal(alone.task.waves, both.task.waves)
    # without currents, bias is the constant force it is with every kind
    assert np.all(biasa == np.array(gm["bias"]))
    np.testing.assert_array_less(np.abs(_applied_force(spec, nua, dt) - (_forces_at(alone.task.waves[0], ta, etaa) + biasa)),
                                 3e-3 * wave_part.std())
    # the currents are the Gauss-Markov kind's: stationary start of the same std (over many fleets)
    many = FleetSim([_fleet(Disturbance(**waves, currents=True, **gm))] * 400)
    many.reset(np.random.default_rng(1))
    np.testing.assert_allclose(many.state.bias[:, 0].std(axis=0), gm["sigma"], rtol=0.15)
    np.testing.assert_allclose(many.state.bias[:, 0].mean(axis=0), gm["bias"], atol=0.05)


@pytest.mark.parametrize("kind", ["none", "sinusoid", "gauss_markov"])
def test_other_kinds_draw_and_apply_what_they_did(spec, kind):
    dt = 0.05
    sim = FleetSim([_fleet(Disturbance(kind=kind, bias=(0.1, 0.2, -0.05)))], SimSettings(dt=dt, control_dt=dt))
    rng = np.random.default_rng(4)
    sim.reset(rng)
    ref = np.random.default_rng(4)  # the reset draws the sensor noise, then the Gauss-Markov start, nothing else
    ref.standard_normal((1, 1, 3))
    if kind == "gauss_markov":
        ref.standard_normal((1, 1, 3))
    assert rng.bit_generator.state == ref.bit_generator.state
    assert np.all(sim.task.waves == 0.0)
    t, eta, nu, bias = _record(sim, 200, 4)
    w = _applied_force(spec, nu, dt)
    if kind == "sinusoid":
        expect = np.array([spec.w(x) for x in t[:-1]])[:, None, :] + bias
    else:
        expect = bias
    np.testing.assert_allclose(w, expect, atol=2e-5)


def test_invalid_waves_raise_naming_the_field():
    for bad, field, exc in (
        ({"hs": -0.01}, "Disturbance.hs", ValueError),
        ({"hs": float("nan")}, "Disturbance.hs", ValueError),
        ({"tp": 0.0}, "Disturbance.tp", ValueError),
        ({"tp": 50.0}, "Disturbance.tp", ValueError),
        ({"direction": float("inf")}, "Disturbance.direction", ValueError),
        ({"gamma": 0.5}, "Disturbance.gamma", ValueError),
        ({"n_components": 0}, "Disturbance.n_components", ValueError),
        ({"n_components": 2.5}, "Disturbance.n_components", TypeError),
        ({"wf_gain": -1.0}, "Disturbance.wf_gain", ValueError),
        ({"drift_coeff": -0.1}, "Disturbance.drift_coeff", ValueError),
        ({"currents": 1}, "Disturbance.currents", TypeError),
        ({"hs": "big"}, "Disturbance.hs", TypeError),
    ):
        with pytest.raises(exc, match=field.replace(".", r"\.")):
            Disturbance(kind="waves", **bad)
    with pytest.raises(ValueError, match="currents"):
        Disturbance(kind="gauss_markov", currents=True)
    import gymnasium as gym

    with pytest.raises(TypeError, match="Hs"):
        gym.make("ASVFormation-v0", disturbance={"kind": "waves", "Hs": 0.03})
    # more components than the simulator holds: refused before anything is written
    sim = FleetSim([_fleet(Disturbance(kind="waves", n_components=50))])
    before = sim.task.waves.copy()
    with pytest.raises(ValueError, match="components"):
        sim.set_scenario(0, _fleet(Disturbance(kind="waves", n_components=101)))
    assert np.array_equal(sim.task.waves, before) and sim.task.waves.shape[1] == W.N_HEADER + 400


def test_gym_env_with_waves_passes_the_checker_and_keeps_forces_out_of_observations():
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    kw = dict(disturbance={"kind": "waves", "hs": 0.03, "tp": 1.0, "direction": 0.5})
    env = gym.make("ASVFormation-v0", **kw)
    check_env(env.unwrapped)
    obs_a, info = env.reset(seed=1)
    assert "waves" not in info
    wa = env.unwrapped.sim.task.waves.copy()
    obs_b, _ = env.reset(seed=2)  # another sea, same start: the observation cannot tell them apart
    assert not np.array_equal(wa, env.unwrapped.sim.task.waves)
    np.testing.assert_array_equal(obs_a, obs_b)
    for _ in range(30):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs) and not term
    res = gym.make("ASVFormationResidual-v0", disturbance=dict(kw["disturbance"], currents=True))
    check_env(res.unwrapped)


def test_benchmark_wave_cases_are_two_sea_states_with_their_full_scale_values():
    import re

    from baselines import suite

    cases = suite.make_suite("default", episodes=1, cases=["waves-moderate", "waves-rough"])
    names = [c.name for c in suite.make_suite("default", episodes=1)]
    # appended after the first release's cases: earlier cases keep their place (and their committed results)
    assert names[14:16] == ["waves-moderate", "waves-rough"] and names[:3] == ["nominal", "saturated", "noise"]
    hs = []
    for c in cases:
        kw, _ = c.episode(c.seeds[0])
        d = Disturbance(**kw["disturbance"])
        assert kw["scenario"] == "peng2020-saturated" and d.kind == "waves"
        # beam sea on the path (heading pi / 4): the direction is pi / 2 off it
        assert abs(abs(d.direction - math.pi / 4) - math.pi / 2) < 1e-12
        # the description's full-scale values are Froude-scaled (1:70) model values
        full_hs, full_tp = (float(x) for x in re.search(r"Hs ([\d.]+) m, Tp ([\d.]+) s", c.description).groups())
        assert abs(full_hs - 70 * d.hs) < 0.05 and abs(full_tp - math.sqrt(70) * d.tp) < 0.05
        hs.append(d.hs)
    assert hs[1] > hs[0]


def test_wave_force_in_infos_matches_the_standalone_model():
    """Ground truth only: the info's wave_force is waves.wave_force_at of the realised sea at the true poses."""
    import gymnasium as gym

    from asv_envs.core.waves import wave_force_at

    env = gym.make("ASVFormation-v0", disable_env_checker=True, scenario="peng2020-saturated",
                   disturbance={"kind": "waves", "hs": 0.03, "tp": 1.0, "direction": 0.5})
    obs, info = env.reset(seed=2)
    for _ in range(3):
        obs, _, _, _, info = env.step(np.zeros(env.action_space.shape))
    sim = env.unwrapped.sim
    wp = sim.task.waves[0]
    expect = np.array([wave_force_at(wp, info["t"], *info["eta"][i]) for i in range(sim.N)])
    np.testing.assert_allclose(info["wave_force"], expect, rtol=1e-12, atol=1e-12)
    assert np.abs(expect).max() > 0.1  # a real sea, not zeros
    plain = gym.make("ASVFormation-v0", disable_env_checker=True, scenario="peng2020-saturated")
    assert "wave_force" not in plain.reset(seed=2)[1]
