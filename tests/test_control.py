"""The reference law (asv_envs.control) against an independent transcription of spec section 4.

The independent versions below are typed from the spec's formulas in plain numpy, vessel by
vessel, with explicit matrices (R(psi), M, K1, K2); they share nothing with the package but
the input arrays.
"""

import math

import numpy as np
import pytest

from asv_envs.control import ControlParams, ObserverBackstepping, control_law, control_update
from asv_envs.core.actuation import actuate_force
from asv_envs.core.state import FleetTask as asv_task
from asv_envs.core.state import LawParams, zero_state
from asv_envs.dynamics import PRESETS
from asv_envs.sim.fleet_sim import FleetSim, SimSettings, perfect_net
from asv_envs.scenarios import Formation, Path, Radii, make_scenario

PNOM = PRESETS["cybership2"].vector()
DT = 0.005  # the control period of spec section 5 [s]

GAINS = {
    "paper": ControlParams(),
    "custom": ControlParams(K1=(0.3, 0.2, 0.1), Delta1=0.8, Delta2=1.3, K2=(100.0, 150.0, 12.0), omega=15.0,
                            gamma=8.0, k1=1.2, k2=0.7, rho1=0.4),
}


# ----------------------------------------------------------------------------- independent law


def sig(x, a):
    return np.sign(x) * np.abs(x) ** a


class Path0:
    """Leader path of the form documented by asv_envs.scenarios.Path, typed here:
    p(theta) = origin + theta d + A sin(omega theta) n (n the left unit normal of d),
    psi = atan2(p'), psi' = (x' y'' - y' x'') / |p'|^2."""

    def __init__(self, origin, direction, amplitude=0.0, omega=0.0):
        self.o, self.d = np.array(origin, float), np.array(direction, float)
        self.A, self.w = amplitude, omega
        self.n = np.array([-self.d[1], self.d[0]]) / np.linalg.norm(self.d)

    def eta0(self, th):
        p = self.o + th * self.d + self.A * math.sin(self.w * th) * self.n
        dp = self.d + self.A * self.w * math.cos(self.w * th) * self.n
        return np.array([p[0], p[1], math.atan2(dp[1], dp[0])])

    def eta0_theta(self, th):
        dp = self.d + self.A * self.w * math.cos(self.w * th) * self.n
        ddp = -self.A * self.w**2 * math.sin(self.w * th) * self.n
        return np.array([dp[0], dp[1], (dp[0] * ddp[1] - dp[1] * ddp[0]) / (dp @ dp)])


def spec_law(spec, eta, t, theta, u_s, A, a0, path, base, a, a_dot, obstacles, radii, params, nu_hat, zeta_hat,
             nu_cd_hat):
    """Spec section 4 for every vessel: returns z1, z3, q, nu_c, tau, a_s and the active-band counts."""
    n = len(eta)
    R, Rb, Rm, Rbm, margin = radii
    K1, K2 = np.diag(params.K1), np.diag(params.K2)
    eta_id, eta_id_dot = a * base, a_dot * base
    e0, e0t = path.eta0(theta), path.eta0_theta(theta)
    Rs = [spec.R(psi) for psi in eta[:, 2]]
    z1, z3, q, nu_c, tau = (np.zeros((n, 3)) for _ in range(5))
    a_s = A.sum(axis=1) + a0
    active = {"collision": 0, "connectivity": 0, "obstacle": 0}
    for i in range(n):
        s = a0[i] * (eta[i] - e0 - eta_id[i])
        for j in range(n):
            s = s + A[i, j] * (eta[i] - eta[j] - (eta_id[i] - eta_id[j]))
        z1[i] = Rs[i].T @ s
        g = np.zeros(2)
        for j in range(n):
            if j != i:
                gc = spec.grad_rep(eta[i, :2] - eta[j, :2], R, Rb)
                active["collision"] += bool(np.any(gc))
                g += gc
                if A[i, j]:
                    gm = spec.grad_con(eta[i, :2] - eta[j, :2], Rm, Rbm)
                    active["connectivity"] += bool(np.any(gm))
                    g += gm
        for ox, oy, rad in obstacles:
            go = spec.grad_rep(eta[i, :2] - np.array([ox, oy]), rad, rad + margin)
            active["obstacle"] += bool(np.any(go))
            g += 2 * go
        z3[i, :2] = g
        q[i] = z1[i] + Rs[i].T @ z3[i]
        v = -K1 @ q[i] / math.sqrt(q[i] @ q[i] + params.Delta1**2)
        for j in range(n):
            v = v + A[i, j] * Rs[i].T @ Rs[j] @ nu_hat[j]
            v = v + A[i, j] * Rs[i].T @ (eta_id_dot[i] - eta_id_dot[j])
        v = v + a0[i] * Rs[i].T @ e0t * u_s + a0[i] * Rs[i].T @ eta_id_dot[i]
        nu_c[i] = v / a_s[i]
        z2 = nu_hat[i] - nu_c[i]
        tau[i] = spec.M @ (-K2 @ z2 / math.sqrt(z2 @ z2 + params.Delta2**2) - a_s[i] * q[i] - zeta_hat[i] + nu_cd_hat[i])
    return z1, z3, q, nu_c, tau, a_s, active


def spec_observer_td(spec, eta_m, tau, nu_c, eta_hat, nu_hat, zeta_hat, x1, x2, params, dt):
    """One forward-Euler step of eqs. (16) and (31) for every vessel."""
    w, g = params.omega, params.gamma
    out = [np.empty_like(x) for x in (eta_hat, nu_hat, zeta_hat, x1, x2)]
    for i in range(len(eta_m)):
        e = eta_hat[i] - eta_m[i]
        e[2] = spec.wrap(e[2])
        Rt = spec.R(eta_m[i, 2]).T
        out[0][i] = eta_hat[i] + dt * (-3 * w * e + spec.R(eta_m[i, 2]) @ nu_hat[i])
        out[1][i] = nu_hat[i] + dt * (-3 * w**2 * Rt @ e + zeta_hat[i] + spec.Minv @ tau[i])
        out[2][i] = zeta_hat[i] + dt * (-(w**3) * Rt @ e)
        out[3][i] = x1[i] + dt * x2[i]
        out[4][i] = x2[i] + dt * (-(g**2) * (params.k1 * sig(x1[i] - nu_c[i], params.rho1)
                                              + params.k2 * sig(x2[i] / g, params.rho2)))
    return out


# ----------------------------------------------------------------------------- a random 5-vessel instant


def _configuration(rng, curved):
    """5 vessels with a pair in the collision band, an edge in the connectivity band and a ship in an
    obstacle's band; a cyclic graph with two leader-connected ships; heading offsets; random estimates."""
    n = 5
    A = np.zeros((n, n))
    for i, j in [(0, 1), (0, 2), (2, 4), (1, 3), (3, 4)]:
        A[i, j] = A[j, i] = 1.0
    a0 = np.array([1.0, 0.0, 0.0, 1.0, 0.0])
    u = lambda phi: np.array([math.cos(phi), math.sin(phi)])  # noqa: E731
    phi = rng.uniform(-math.pi, math.pi)
    p = np.zeros((n, 2))
    p[0] = np.array([10.0, 12.0]) + rng.uniform(-0.3, 0.3, 2)
    p[1] = p[0] + rng.uniform(1.3, 1.8) * u(phi)  # collision band 1..2 with ship 0
    p[2] = p[0] + rng.uniform(5.2, 5.8) * u(phi + 2.0)  # edge (0, 2) in the connectivity band 5..6
    p[3] = p[1] + rng.uniform(3.0, 4.0) * u(phi - 1.0)
    p[4] = p[2] + rng.uniform(2.5, 3.5) * u(phi + 1.0)
    centre = p[3] + rng.uniform(3.3, 3.8) * u(phi - 2.0)  # obstacle of radius 3, band 3..4 around ship 3
    obstacles = np.array([[centre[0], centre[1], 3.0], [-50.0, -50.0, 4.0]])
    eta = np.c_[p, rng.uniform(-1.0, 1.0, n)]
    base = np.c_[rng.uniform(-2, 2, (n, 2)), rng.uniform(-0.2, 0.2, n)]
    if curved:
        path = Path(origin=(1.0, 2.0), direction=(0.1, 0.05), amplitude=4.0, omega=0.05)
    else:
        path = make_scenario("peng2020").path
    nu_hat, zeta_hat = rng.uniform(-0.5, 0.5, (n, 3)), rng.uniform(-0.3, 0.3, (n, 3))
    x1, x2 = rng.uniform(-0.5, 0.5, (n, 3)), rng.uniform(-0.2, 0.2, (n, 3))
    eta_hat = eta + rng.uniform(-0.05, 0.05, (n, 3))
    return dict(A=A, a0=a0, eta=eta, base=base, path=path, obstacles=obstacles, eta_hat=eta_hat, nu_hat=nu_hat,
                zeta_hat=zeta_hat, x1=x1, x2=x2)


def _kernel_arrays(cfg, params, formation):
    cs = np.zeros((5, 15))
    cs[:, 0:3], cs[:, 3:6], cs[:, 6:9], cs[:, 9:12], cs[:, 12:15] = (
        cfg["eta_hat"], cfg["nu_hat"], cfg["zeta_hat"], cfg["x1"], cfg["x2"])
    return dict(adj=cfg["A"], a0=cfg["a0"], pp=cfg["path"].vector(), base=cfg["base"], fs=formation.vector(),
                obst=cfg["obstacles"], radii=Radii().vector(), gains=params.vector(), cs=cs)



def _bundles(eta_m, t, theta, u_s, k, gains, initialised, obst=None):
    """B = 1 bundles over the test's arrays (views: the kernels write into k["cs"])."""
    n = eta_m.shape[0]
    st = zero_state(1, n)._replace(eta_m=np.array(eta_m, dtype=np.float64)[None], ctrl=k["cs"][None],
                                   ctrl_init=np.array([initialised]), t=np.array([t]), theta=np.array([theta]))
    ob = k["obst"] if obst is None else obst
    z = np.zeros
    task = asv_task(adj=k["adj"][None], a0=k["a0"][None], path=k["pp"][None], offsets=k["base"][None],
                    scale_fn=k["fs"][None], obstacles=np.asarray(ob, dtype=np.float64).reshape(1, -1, 3),
                    radii=k["radii"][None], u_s=np.array([u_s]), path_gains=np.array([[10.0, 10.0]]),
                    limits=np.full((1, 3), np.inf), action_scale=np.ones((1, 3)), dist_kind=z(1, dtype=np.int64),
                    dist_scale=z(1), plant=np.tile(PNOM, (1, n, 1)), meas_every=np.ones(1, dtype=np.int64),
                    duration=np.ones(1))
    return st, task, LawParams(np.asarray(gains, dtype=np.float64), PNOM)


def _law(eta_m, t, theta, u_s, k, initialised):
    """The reference law at one instant: (z1, q, nu_c, tau_ref)."""
    st, task, law = _bundles(eta_m, t, theta, u_s, k, k["gains"], initialised)
    control_law(0, st, task, law, perfect_net())
    return st.z1[0], st.q[0], st.nu_c[0], st.tau_ref[0]


def _update(eta_m, tau, nu_c, cs, gains, dt):
    """control_update on one fleet whose controller state is the (N, 15) array cs (in place)."""
    n = cs.shape[0]
    st = zero_state(1, n)._replace(eta_m=np.asarray(eta_m, dtype=np.float64).reshape(1, n, 3), ctrl=cs[None],
                                   tau=np.asarray(tau, dtype=np.float64).reshape(1, n, 3),
                                   nu_c=np.asarray(nu_c, dtype=np.float64).reshape(1, n, 3))
    control_update(0, st, LawParams(np.asarray(gains, dtype=np.float64), PNOM), dt)

def _independent(spec, cfg, t, theta, u_s, params, formation, nu_cd_hat=None):
    p = cfg["path"]
    path = Path0(p.origin, p.direction, p.amplitude, p.omega)
    a, a_dot = (spec.a(t), spec.a_dot(t)) if formation.scale == "peng2020" else formation.params[:2]
    r = Radii()
    return spec_law(spec, cfg["eta"], t, theta, u_s, cfg["A"], cfg["a0"], path, cfg["base"], a, a_dot,
                    cfg["obstacles"], (r.R, r.R_bar, r.R_m, r.R_bar_m, r.obstacle_margin), params, cfg["nu_hat"],
                    cfg["zeta_hat"], cfg["x2"] if nu_cd_hat is None else nu_cd_hat)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("curved", [False, True], ids=["straight", "curved"])
@pytest.mark.parametrize("gains", list(GAINS), ids=list(GAINS))
def test_control_law_matches_the_spec_formulas(spec, seed, curved, gains):
    rng = np.random.default_rng(seed)
    cfg = _configuration(rng, curved)
    params = GAINS[gains]
    formation = Formation(offsets=cfg["base"], scale="peng2020", params=(0, 0, 0))
    t, theta, u_s = 37.0, 20.0 + seed, 2.0
    k = _kernel_arrays(cfg, params, formation)
    cs_before = k["cs"].copy()
    z1, q, nu_c, tau = _law(cfg["eta"], t, theta, u_s, k, True)
    rz1, rz3, rq, rnu_c, rtau, _, active = _independent(spec, cfg, t, theta, u_s, params, formation)
    # the configuration exercises every term of z3
    assert active["collision"] >= 2 and active["connectivity"] >= 2 and active["obstacle"] >= 1, active
    assert np.abs(rz3).max() > 0.1
    np.testing.assert_allclose(z1, rz1, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(q, rq, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(nu_c, rnu_c, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tau, rtau, rtol=1e-11, atol=1e-10)
    np.testing.assert_array_equal(k["cs"], cs_before)  # the law does not touch an initialised state


def test_control_law_with_a_sinusoidal_formation_scale(spec):
    """Scale a(t) = p0 + p1 sin(p2 t) (kind "sinusoid"): the offset-rate terms use its a_dot."""
    rng = np.random.default_rng(5)
    cfg = _configuration(rng, curved=True)
    params = GAINS["paper"]
    t = 12.3
    p0, p1, p2 = 1.1, 0.3, 0.07
    formation = Formation(offsets=cfg["base"], scale="sinusoid", params=(p0, p1, p2))
    k = _kernel_arrays(cfg, params, formation)
    z1, q, nu_c, tau = _law(cfg["eta"], t, 7.0, 2.0, k, True)
    const = Formation(offsets=cfg["base"], scale="constant",
                      params=(p0 + p1 * math.sin(p2 * t), p1 * p2 * math.cos(p2 * t), 0.0))
    _, _, rq, rnu_c, rtau, _, _ = _independent(spec, cfg, t, 7.0, 2.0, params, const)
    np.testing.assert_allclose(q, rq, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(nu_c, rnu_c, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tau, rtau, rtol=1e-11, atol=1e-10)


def test_uninitialised_law_starts_the_td_at_nu_c(spec):
    rng = np.random.default_rng(11)
    cfg = _configuration(rng, curved=False)
    params = GAINS["paper"]
    formation = Formation(offsets=cfg["base"], scale="peng2020", params=(0, 0, 0))
    k = _kernel_arrays(cfg, params, formation)
    z1, q, nu_c, tau = _law(cfg["eta"], 37.0, 20.0, 2.0, k, False)
    _, _, _, rnu_c, rtau, _, _ = _independent(spec, cfg, 37.0, 20.0, 2.0, params, formation, nu_cd_hat=np.zeros((5, 3)))
    np.testing.assert_allclose(k["cs"][:, 9:12], rnu_c, rtol=1e-12, atol=1e-12)  # nu_c_hat(0) = nu_c(0)
    np.testing.assert_array_equal(k["cs"][:, 12:15], 0.0)  # derivative 0
    np.testing.assert_allclose(tau, rtau, rtol=1e-11, atol=1e-10)


@pytest.mark.parametrize("gains", list(GAINS), ids=list(GAINS))
def test_control_step_clips_and_advances_observer_and_td_as_the_spec(spec, gains):
    rng = np.random.default_rng(21)
    cfg = _configuration(rng, curved=False)
    cfg["eta_hat"][1, 2] = cfg["eta"][1, 2] - 2 * math.pi + 0.01  # a heading estimate one turn off: e is wrapped
    params = GAINS[gains]
    formation = Formation(offsets=cfg["base"], scale="peng2020", params=(0, 0, 0))
    k = _kernel_arrays(cfg, params, formation)
    residual = rng.uniform(-1, 1, (5, 3))
    _, _, _, rnu_c, rtau, _, _ = _independent(spec, cfg, 37.0, 20.0, 2.0, params, formation)
    lim = np.median(np.abs(rtau), axis=0)  # some vessels saturate, some do not
    st, task, law = _bundles(cfg["eta"], 37.0, 20.0, 2.0, k, k["gains"], True)
    # the residual envs' control instant: law, actuate (unit action scale: the action is the residual force), update
    control_law(0, st, task, law, perfect_net())
    actuate_force(residual, st.tau_ref[0], True, np.ones(3), np.ones(3), lim, st.tau[0])
    control_update(0, st, law, DT)
    tau_ref, tau = st.tau_ref[0], st.tau[0]
    np.testing.assert_allclose(tau_ref, rtau, rtol=1e-11, atol=1e-10)
    # the residual acts on the force the law can apply: clip(clip(tau_ref) + residual)
    applied = np.clip(np.clip(rtau, -lim, lim) + residual, -lim, lim)
    assert np.any(np.abs(rtau) > lim) and np.any(np.abs(rtau) < lim)  # both cases occur
    assert np.any(np.abs(applied) < lim - 1e-9) and np.any(np.abs(applied) >= lim)
    np.testing.assert_allclose(tau, applied, rtol=1e-12, atol=1e-12)
    ref = spec_observer_td(spec, cfg["eta"], applied, rnu_c, cfg["eta_hat"], cfg["nu_hat"], cfg["zeta_hat"],
                           cfg["x1"], cfg["x2"], params, DT)
    for (lo, hi), r in zip([(0, 3), (3, 6), (6, 9), (9, 12), (12, 15)], ref):
        np.testing.assert_allclose(k["cs"][:, lo:hi], r, rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------------- observer and TD


def _analytic_trajectory(t, spin):
    """A smooth pose trajectory with analytic first and second derivatives; body velocity nu = R^T eta_dot."""
    x, xd, xdd = 3 * math.sin(0.1 * t) + 0.4 * t, 0.3 * math.cos(0.1 * t) + 0.4, -0.03 * math.sin(0.1 * t)
    y, yd, ydd = 2 * math.cos(0.13 * t), -0.26 * math.sin(0.13 * t), -0.0338 * math.cos(0.13 * t)
    if spin:  # a steady turn through +-pi at t = 11.4 s
        p, pd, pdd = 2.0 + 0.1 * t, 0.1, 0.0
    else:
        p, pd, pdd = 0.5 * math.sin(0.2 * t), 0.1 * math.cos(0.2 * t), -0.02 * math.sin(0.2 * t)
    c, s = math.cos(p), math.sin(p)
    nu = np.array([c * xd + s * yd, -s * xd + c * yd, pd])
    nu_dot = np.array([pd * (-s * xd + c * yd) + c * xdd + s * ydd, pd * (-c * xd - s * yd) - s * xdd + c * ydd, pdd])
    return np.array([x, y, p]), nu, nu_dot


@pytest.mark.parametrize("spin", [False, True], ids=["gentle", "turning-through-pi"])
def test_observer_recovers_velocity_and_lumped_disturbance(spec, spin):
    """Feed eq. (16) the exact poses of a known trajectory and the tau the model needs under w(t).

    With tau = M (nu_dot - zeta), zeta = M^-1 (w - C nu - D nu), the observer error obeys
    (s + omega)^3: zeta_hat is zeta low-passed by omega^3/(s+omega)^3, i.e. zeta(t - 3/omega) at these
    slow frequencies, and nu_hat = nu - 3 zeta_dot / omega^2 (both to second order). Wrong gains
    (e.g. 2 omega for 3 omega) or a missing wrap fail the tight checks."""
    params = ControlParams()
    gains, w_ = params.vector(), params.omega

    def zeta(t):
        _, nu, _ = _analytic_trajectory(t, spin)
        return spec.Minv @ (spec.w(t) - spec.C(nu) @ nu - spec.D(nu) @ nu)

    cs = np.zeros((1, 15))
    cs[0, :3] = _analytic_trajectory(0.0, spin)[0]  # eta_hat(0) = eta(0), nu_hat(0) = zeta_hat(0) = 0
    n_steps = int(30.0 / DT)
    err_nu, err_nu_pred, err_zeta, err_zeta_lag = [], [], [], []
    for k in range(n_steps):
        t = k * DT
        eta, nu, nu_dot = _analytic_trajectory(t, spin)
        z = zeta(t)
        tau = spec.M @ (nu_dot - z)
        if t >= 5.0:
            err_nu.append(cs[0, 3:6] - nu)
            zeta_dot = (zeta(t + 1e-4) - zeta(t - 1e-4)) / 2e-4
            err_nu_pred.append(cs[0, 3:6] - (nu - 3.0 * zeta_dot / w_**2))
            err_zeta.append(cs[0, 6:9] - z)
            err_zeta_lag.append(cs[0, 6:9] - zeta(t - 3.0 / w_))
        eta_m = eta.copy()
        eta_m[2] = spec.wrap(eta_m[2])  # a compass reading in [-pi, pi)
        _update(eta_m[None], tau[None], np.zeros((1, 3)), cs, gains, DT)
    err_nu, err_nu_pred, err_zeta, err_zeta_lag = (
        np.abs(np.array(e)).max() for e in (err_nu, err_nu_pred, err_zeta, err_zeta_lag))
    assert np.linalg.norm(_analytic_trajectory(0.0, spin)[1]) > 0.5  # a real speed to recover, starting from nu_hat = 0
    assert err_nu < 3e-3
    assert err_zeta < 5e-2  # the raw lag 3 zeta_dot / omega
    assert err_nu_pred < 2e-4
    assert err_zeta_lag < 3e-4


def test_observer_estimates_on_the_simulated_plant(spec):
    """Closed over the real plant (RK4) with a known tau(t) and the spec's w(t)."""
    from asv_envs.dynamics import VesselModel

    model = VesselModel.cybership2()
    gains = ControlParams().vector()
    eta, nu = np.array([0.0, 0.0, 0.3]), np.zeros(3)
    cs = np.zeros((1, 15))
    cs[0, :3] = eta
    errs_nu, errs_zeta = [], []
    for k in range(int(25.0 / DT)):
        t = k * DT
        tau = np.array([3 + math.sin(0.2 * t), 0.5 * math.cos(0.15 * t), 0.2 * math.sin(0.1 * t)])
        if t >= 5.0:
            errs_nu.append(cs[0, 3:6] - nu)
            z = spec.Minv @ (spec.w(t) - spec.C(nu) @ nu - spec.D(nu) @ nu)
            errs_zeta.append(cs[0, 6:9] - z)
        _update(eta[None], tau[None], np.zeros((1, 3)), cs, gains, DT)
        eta, nu = model.step(eta, nu, tau, DT, w=spec.w(t))
    assert np.abs(nu).max() > 0.3
    assert np.abs(np.array(errs_nu)).max() < 1e-3
    assert np.abs(np.array(errs_zeta)).max() < 2e-2


@pytest.mark.parametrize("gamma, tol", [(10.0, 0.06), (20.0, 0.025)])
def test_tracking_differentiator_tracks_sin_and_its_derivative(spec, gamma, tol):
    params = ControlParams(gamma=gamma)
    gains = params.vector()
    cs = np.zeros((1, 15))  # nu_c_hat(0) = sin(0) = 0, its derivative 0 (the true one is 1)
    x1, x2 = np.zeros((1, 3)), np.zeros((1, 3))
    eta = np.zeros((1, 3))
    e1, e2 = [], []
    for k in range(int(20.0 / DT)):
        t = k * DT
        nu_c = np.full((1, 3), math.sin(t))
        if t >= 5.0:
            e1.append(cs[0, 9:12] - math.sin(t))
            e2.append(cs[0, 12:15] - math.cos(t))
        _update(eta, np.zeros((1, 3)), nu_c, cs, gains, DT)
        # independent Euler step of eq. (31)
        r = spec_observer_td(spec, eta, np.zeros((1, 3)), nu_c, eta, np.zeros((1, 3)), np.zeros((1, 3)), x1, x2,
                             params, DT)
        x1, x2 = r[3], r[4]
        np.testing.assert_allclose(cs[:, 9:12], x1, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(cs[:, 12:15], x2, rtol=1e-12, atol=1e-14)
    assert np.abs(e1).max() < tol
    assert np.abs(e2).max() < tol
    np.testing.assert_array_equal(cs[:, :9], 0.0)  # a quiet observer stays quiet


# ----------------------------------------------------------------------------- the sampled-data loop


@pytest.mark.parametrize("residual,observer_pose", [(True, False), (False, False), (True, True)],
                         ids=["residual", "pure", "observer-pose"])
def test_one_control_instant_of_the_simulator_is_spec_section_5(spec, residual, observer_pose):
    """Measure, law, clip, Euler observer/TD and path law (eq. 27), RK4 plant with tau and w(t) held.

    observer-pose: `ControlParams(observer_pose=True)`, the law (eqs. 22-29 and 27) on the observer's
    pose estimate eta_hat (1 cm and 0.01 rad off the measurement here), the observer on the measurement."""
    sc = make_scenario("peng2020-saturated")
    sim = FleetSim([sc], SimSettings(dt=DT, control_dt=DT, residual=residual,
                                     control_params=ControlParams(observer_pose=observer_pose)))
    rng = np.random.default_rng(8)
    sim.reset(rng)
    t0, theta0, vt0 = 37.0, 15.0, 0.3
    eta = spec.eta_des(t0, theta0) + np.c_[rng.uniform(-0.5, 0.5, (5, 2)), rng.uniform(-0.3, 0.3, 5)]
    nu = rng.uniform(-0.3, 0.3, (5, 3))
    est = [rng.uniform(-0.3, 0.3, (5, 3)) for _ in range(4)]
    sim.state.eta[0], sim.state.nu[0], sim.state.eta_m[0] = eta, nu, eta
    sim.state.t[0], sim.state.theta[0], sim.state.vartheta[0] = t0, theta0, vt0
    sim.state.ctrl[0, :, 0:3] = eta + 0.01
    for m, x in enumerate(est):
        sim.state.ctrl[0, :, 3 + 3 * m:6 + 3 * m] = x
    sim.state.ctrl_init[0] = True
    cs0 = sim.state.ctrl[0].copy()
    action = rng.uniform(-1, 1, (1, 5, 3))
    sim.step(action, rng)

    lim = np.array(spec.limits)
    A = np.zeros((5, 5))
    for i, j in spec.edges:
        A[i, j] = A[j, i] = 1.0
    a0 = np.array([1.0, 0, 0, 1.0, 0])
    path = Path0((3.0, 3.0), (0.09, 0.09))
    params = ControlParams()
    pose = cs0[:, 0:3] if observer_pose else eta  # what the law reads
    z1, z3, q, nu_c, tau_ref, _, _ = spec_law(
        spec, pose, t0, theta0, 2.0, A, a0, path, spec.offsets_unit, spec.a(t0), spec.a_dot(t0), spec.obstacles,
        (1.0, 2.0, 5.0, 6.0, 1.0), params, est[0], est[1], est[3])
    if residual:
        tau = np.clip(np.clip(tau_ref, -lim, lim) + 0.5 * lim * action[0], -lim, lim)
        ref = spec_observer_td(spec, eta, tau, nu_c, cs0[:, 0:3], *est, params, DT)
        np.testing.assert_allclose(sim.state.ctrl[0], np.concatenate(ref, axis=1), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(sim.state.tau_ref[0], tau_ref, rtol=1e-11, atol=1e-10)
    else:
        tau = np.clip(lim * action[0], -lim, lim)
        np.testing.assert_array_equal(sim.state.ctrl[0], cs0)  # no reference law in pure mode
    np.testing.assert_allclose(sim.state.tau[0], tau, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sim.state.q[0], q, rtol=1e-12, atol=1e-12)
    # eq. (27): vartheta_dot = -lambda (vartheta + mu sum_i a_i0 eta_0^theta^T R_i q_i), theta_dot = u_s - vartheta
    acc = sum(a0[i] * path.eta0_theta(theta0) @ (spec.R(pose[i, 2]) @ q[i]) for i in range(5))
    assert sim.state.vartheta[0] == pytest.approx(vt0 + DT * (-10.0 * (vt0 + 10.0 * acc)), abs=1e-13)
    assert sim.state.theta[0] == pytest.approx(theta0 + DT * (2.0 - vt0), abs=1e-13)
    assert sim.state.t[0] == pytest.approx(t0 + DT, abs=1e-13)
    for i in range(5):
        e1, n1 = spec.rk4(eta[i], nu[i], tau[i] + spec.w(t0), DT)
        np.testing.assert_allclose(sim.state.eta[0, i], e1, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sim.state.nu[0, i], n1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sim.state.eta_m[0], sim.state.eta[0], rtol=0, atol=0)  # noiseless measurement
    np.testing.assert_allclose(sim.state.eta_des[0], spec.eta_des(t0 + DT, sim.state.theta[0]), rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- parameters and policy


def test_control_params_defaults_are_the_papers():
    p = ControlParams()
    assert p.K1 == (0.2, 0.2, 0.2) and p.K2 == (129.0, 169.0, 13.8)
    assert (p.Delta1, p.Delta2, p.omega, p.gamma) == (1.0, 1.0, 20.0, 10.0)
    assert (p.k1, p.k2, p.rho1) == (1.0, 1.0, 0.5)
    assert p.rho2 == pytest.approx(2.0 / 3.0, abs=1e-15)


@pytest.mark.parametrize(
    "kwargs",
    [dict(K1=(0.2, 0.2)), dict(K2=(1.0, 2.0, 3.0, 4.0)), dict(K1=(0.2, -0.2, 0.2)), dict(K2=(129.0, 0.0, 13.8)),
     dict(Delta1=0.0), dict(Delta2=-1.0), dict(omega=math.nan), dict(gamma=math.inf), dict(k1=0.0), dict(k2=-1.0),
     dict(rho1=0.0), dict(rho1=1.0), dict(rho1=1.5)],
    ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()),
)
def test_control_params_validation(kwargs):
    with pytest.raises(ValueError):
        ControlParams(**kwargs)


def test_control_params_reject_a_gain_of_the_wrong_type():
    with pytest.raises(TypeError, match="ControlParams.omega"):
        ControlParams(omega="fast")


def test_observer_backstepping_needs_an_asv_env():
    with pytest.raises(ValueError, match="asv_envs environment"):
        ObserverBackstepping(object())


@pytest.mark.parametrize("env_id, kw, match", [
    ("ASVFormationResidual-v0", {"dt": 0.005}, "residual_mode='force'"),
    ("ASVFormationGainScheduled-v0", {}, "residual_mode='gains'"),
    ("ASVFormation-v0", {"actuators": "cybership2", "action_level": "actuator"}, "actuator commands"),
])
def test_the_force_policies_refuse_an_env_whose_action_is_not_the_force(env_id, kw, match):
    """On a residual env the law would act twice, on a gains env its forces would be read as gain factors, on an
    actuator-level env as commands: refused when built, before any observer step."""
    import warnings

    import gymnasium as gym

    from asv_envs.control.los import LOSFormation

    env = gym.make(env_id, disable_env_checker=True, **kw).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the agent-step warning
        for policy in (ObserverBackstepping, LOSFormation):
            with pytest.raises(ValueError, match=match):
                policy(env)
        ObserverBackstepping(gym.make("ASVFormation-v0", **{k: v for k, v in kw.items() if k != "action_level"}).unwrapped)


def test_observer_backstepping_warns_when_the_agent_step_is_too_long():
    from asv_envs.adapters.envs import ASVFormationEnv

    with pytest.warns(UserWarning, match="0.005"):
        ObserverBackstepping(ASVFormationEnv(dt=0.1))
