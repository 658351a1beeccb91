"""The observation, block by block, against an independent numpy computation from measured poses.

The reference here is typed from the observation table (`asv_envs.task.observation`'s
module docstring and BLOCK_DOCS) and the spec (eq. 22, section 3's potentials, eqs. 25 and
29 for the residual block at reset), not from the kernel: per vessel R(psi)^T of measured
poses, neighbours sorted nearest first with the is-neighbour flag, obstacles in range
sorted by clearance, every entry clipped to [-10, 10]. Only the layout (block offsets and
feature names) is taken from the package, via `observation_layout`.

The scenario is built so that a wrong sign, index, slot count, swap or missing wrap shows:
six vessels on a chain (some beyond the detection radius of others, some non-neighbours
within it), headings on both sides of +-pi, a leader path heading near pi, a sinusoidal
formation scale (non-zero offset rates), heading offsets, and four or five obstacles
in range of vessel 0 in an order that is not the nearest-first order.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from asv_envs.control.params import ControlParams
from asv_envs.sim.fleet_sim import FleetSim, SimSettings
from asv_envs.task.observation import observation_layout
from asv_envs.task.scenario import Formation, Path, Scenario

CLIP = 10.0
POS = 10.0  # [m] relative positions / 10
RATE = 0.5  # [m/s] rates / 0.5

ETA = np.array([[0.0, 0.0, 3.0], [4.0, 1.0, -3.0], [-4.0, 1.5, 3.1], [8.0, -1.0, -3.1], [-8.0, 0.0, 2.9],
                [12.0, 2.0, -2.95]])
EDGES = ((0, 1), (0, 2), (1, 3), (2, 4), (3, 5))
OFFSETS = np.array([[0, 0, 0.1], [1, 0.5, 0], [-1, 0.5, -0.1], [2, -0.5, 0], [-2, 0.5, 0.05], [3, 1, 0]], float)
OBST5 = np.array([[0.0, 6.0, 1.0], [3.0, -5.0, 1.5], [-3.0, -6.0, 1.0], [6.0, 5.0, 0.8], [-1.0, -3.5, 0.6]])
FORM_PARAMS = (1.5, 0.3, 0.2)  # a(t) = 1.5 + 0.3 sin(0.2 t)


def make_scenario(obstacles=OBST5, eta=ETA, leader=(0, 5)):
    return Scenario(name="obs-test", edges=EDGES, leader=leader,
                    path=Path(origin=(1.0, -2.0), direction=(-1.0, 0.05), amplitude=0.1, omega=0.3),
                    formation=Formation(offsets=OFFSETS, scale="sinusoid", params=FORM_PARAMS),
                    initial_eta=eta, obstacles=obstacles, u_s=2.0, duration=50.0)


# ---------------------------------------------------------------- independent reference
def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def RT(psi, v):
    """R(psi)^T v for a planar v."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]])


def scale(t):
    p0, p1, p2 = FORM_PARAMS
    return p0 + p1 * math.sin(p2 * t), p1 * p2 * math.cos(p2 * t)


def leader(sc, theta):
    """eta_0(theta) and eta_0^theta of Path (origin + theta d + A sin(w theta) n), typed from its docstring."""
    o, d = np.array(sc.path.origin), np.array(sc.path.direction)
    A, w = sc.path.amplitude, sc.path.omega
    n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    p = o + theta * d + A * math.sin(w * theta) * n
    tan = d + A * w * math.cos(w * theta) * n
    dd = -A * w * w * math.sin(w * theta) * n
    psi_theta = (tan[0] * dd[1] - tan[1] * dd[0]) / (tan @ tan)
    return np.array([p[0], p[1], math.atan2(tan[1], tan[0])]), np.array([tan[0], tan[1], psi_theta])


def z1_ref(sc, eta_m, t, theta):
    """eq. (22) from measured poses; heading differences wrapped."""
    a, _ = scale(t)
    eta0, _ = leader(sc, theta)
    adj, a0, d = sc.adjacency, sc.leader_weights, sc.formation.offsets * a
    out = np.zeros((len(eta_m), 3))
    for i in range(len(eta_m)):
        e = np.zeros(3)
        for j in range(len(eta_m)):
            if adj[i, j]:
                e[:2] += adj[i, j] * (eta_m[i, :2] - eta_m[j, :2] - (d[i, :2] - d[j, :2]))
        e[2] = sum(adj[i, j] * wrap(eta_m[i, 2] - eta_m[j, 2] - (d[i, 2] - d[j, 2])) for j in range(len(eta_m)) if adj[i, j])
        if a0[i]:
            e[:2] += a0[i] * (eta_m[i, :2] - eta0[:2] - d[i, :2])
            e[2] += a0[i] * wrap(eta_m[i, 2] - eta0[2] - d[i, 2])
        out[i, :2] = RT(eta_m[i, 2], e[:2])
        out[i, 2] = e[2]
    return out


def q_ref(spec, sc, eta_m, z1):
    """q = z1 + R^T z3, z3 from section 3's gradients (collision, 2 x obstacle, connectivity on edges)."""
    r = sc.radii
    q = z1.copy()
    for i in range(len(eta_m)):
        z3 = np.zeros(2)
        for j in range(len(eta_m)):
            if j == i:
                continue
            p = eta_m[i, :2] - eta_m[j, :2]
            z3 += spec.grad_rep(p, r.R, r.R_bar)
            if sc.adjacency[i, j]:
                z3 += spec.grad_con(p, r.R_m, r.R_bar_m)
        for ox, oy, rad in sc.obstacles:
            z3 += 2.0 * spec.grad_rep(eta_m[i, :2] - np.array([ox, oy]), rad, rad + r.obstacle_margin)
        q[i, :2] += RT(eta_m[i, 2], z3)
    return q


def tau_ref_at_reset(spec, sc, eta_m, q, t, theta, cp, M):
    """eqs. (25) and (29) with nu_hat = zeta_hat = 0 and the TD started at nu_c (nu_cd_hat = 0)."""
    _, adot = scale(t)
    _, eta0_th = leader(sc, theta)
    adj, a0, base = sc.adjacency, sc.leader_weights, sc.formation.offsets
    K1, K2 = np.array(cp.K1), np.array(cp.K2)
    out = np.zeros((len(eta_m), 3))
    for i in range(len(eta_m)):
        a_s = a0[i] + adj[i].sum()
        s = np.zeros(3)
        for j in range(len(eta_m)):
            if adj[i, j]:
                s += adj[i, j] * (base[i] - base[j]) * adot  # R_j nu_hat_j = 0
        s += a0[i] * (eta0_th * sc.u_s + base[i] * adot)
        body = np.array([*RT(eta_m[i, 2], s[:2]), s[2]])
        nu_c = (-K1 * q[i] / math.sqrt(q[i] @ q[i] + cp.Delta1 ** 2) + body) / a_s
        z2 = -nu_c
        out[i] = M @ (-K2 * z2 / math.sqrt(z2 @ z2 + cp.Delta2 ** 2) - a_s * q[i])
    return out


def observation_ref(sc, eta_m, eta_prev, t, theta, dt, max_vessels, max_obstacles, z1):
    """Every block except "reference", (N, D) before the residual block, clipped."""
    lay = observation_layout(max_vessels, max_obstacles, False)
    D = lay["obstacles"][1]
    n = len(eta_m)
    a, adot = scale(t)
    eta0, eta0_th = leader(sc, theta)
    adj, a0, base = sc.adjacency, sc.leader_weights, sc.formation.offsets
    det = sc.radii.detection
    out = np.zeros((n, D))
    for i in range(n):
        o = out[i]
        p, psi = eta_m[i, :2], eta_m[i, 2]
        s0 = lay["self"][0]
        o[s0:s0 + 3] = [z1[i, 0] / 5.0, z1[i, 1] / 5.0, z1[i, 2]]
        o[s0 + 3], o[s0 + 4] = math.sin(psi), math.cos(psi)
        o[s0 + 5:s0 + 7] = RT(psi, base[i, :2] * adot) / RATE
        o[s0 + 7:s0 + 9] = RT(psi, p - eta_prev[i, :2]) / dt / RATE
        o[s0 + 9] = wrap(psi - eta_prev[i, 2]) / dt
        if a0[i]:
            g = lay["leader"][0]
            o[g] = 1.0
            o[g + 1:g + 3] = RT(psi, eta0[:2] + base[i, :2] * a - p) / POS
            o[g + 3] = wrap(eta0[2] + base[i, 2] * a - psi)
            o[g + 4:g + 6] = RT(psi, eta0_th[:2]) / np.linalg.norm(eta0_th[:2])
        cand = [(np.linalg.norm(eta_m[j, :2] - p), j) for j in range(n)
                if j != i and (adj[i, j] or np.linalg.norm(eta_m[j, :2] - p) < det)]
        cand.sort()
        off = lay["others"][0]
        for _, j in cand[:max_vessels - 1]:
            dp = eta_m[j, 2] - psi
            o[off:off + 8] = [1.0, adj[i, j], *(RT(psi, eta_m[j, :2] - p) / POS), math.sin(dp), math.cos(dp),
                              *(RT(psi, (base[j, :2] - base[i, :2]) * a) / POS)]
            off += 8
        obs = [(np.linalg.norm(c[:2] - p) - c[2], k) for k, c in enumerate(sc.obstacles)]
        obs = sorted((cl, k) for cl, k in obs if cl < det)
        off = lay["obstacles"][0]
        for cl, k in obs[:max_obstacles]:
            o[off:off + 4] = [1.0, *(RT(psi, sc.obstacles[k, :2] - p) / POS), cl / POS]
            off += 4
    return np.clip(out, -CLIP, CLIP)


def sim_for(sc, residual=False, max_vessels=8, max_obstacles=4, **kw):
    sim = FleetSim([sc], SimSettings(dt=0.1, control_dt=0.005, residual=residual, max_vessels=max_vessels,
                                     max_obstacles=max_obstacles, **kw), parallel=False)
    sim.reset(np.random.default_rng(0))
    return sim


def assert_blocks(obs, ref, lay, blocks=("self", "leader", "others", "obstacles"), atol=1e-9):
    for name in blocks:
        a, b, feats = lay[name]
        for i in range(obs.shape[0]):
            bad = np.flatnonzero(~np.isclose(obs[i, a:b], ref[i, a:b], atol=atol, rtol=1e-9))
            assert not len(bad), (f"block {name!r} of vessel {i}: " +
                                  ", ".join(f"{feats[k]} = {obs[i, a + k]:.6g}, expected {ref[i, a + k]:.6g}"
                                            for k in bad[:6]))


# ---------------------------------------------------------------- tests
@pytest.mark.parametrize("max_vessels, max_obstacles", [(8, 4), (4, 4), (3, 2), (8, 5), (2, 0)])
def test_reset_observation_block_by_block(spec, max_vessels, max_obstacles):
    sc = make_scenario()
    sim = sim_for(sc, max_vessels=max_vessels, max_obstacles=max_obstacles)
    eta_m = sim.state.eta_m[0]
    np.testing.assert_array_equal(eta_m, ETA)  # no noise: measured = true at reset
    z1 = z1_ref(sc, eta_m, 0.0, 0.0)
    np.testing.assert_allclose(sim.state.z1[0], z1, atol=1e-12)
    ref = observation_ref(sc, eta_m, eta_m, 0.0, 0.0, 0.1, max_vessels, max_obstacles, z1)
    assert_blocks(sim.obs[0], ref, sim.obs_layout)
    assert sim.obs.shape[-1] == ref.shape[-1]


def test_scenario_exercises_every_branch():
    """The fixture is what the tests rely on: headings across +-pi, non-neighbours in and out of range,
    truncated vessel slots, five obstacles in range of vessel 0 (not listed nearest first)."""
    sc = make_scenario()
    p = ETA[:, :2]
    d0 = np.linalg.norm(p - p[0], axis=1)
    assert d0[5] > sc.radii.detection and not sc.adjacency[0, 5]  # out of range, not a neighbour: unseen
    assert d0[3] < sc.radii.detection and not sc.adjacency[0, 3]  # in range, not a neighbour: seen
    cl = np.linalg.norm(OBST5[:, :2] - p[0], axis=1) - OBST5[:, 2]
    assert np.all(cl < sc.radii.detection) and np.argmin(cl) == 4 and not np.all(np.diff(cl) > 0)
    heading_err = leader(sc, 0.0)[0][2] - ETA[0, 2]
    assert abs(heading_err) < math.pi and abs(leader(sc, 0.0)[0][2] - ETA[5, 2]) > math.pi  # wrap needed for 5


def test_four_obstacles_in_range_fill_every_slot():
    sc = make_scenario(obstacles=OBST5[:4])
    sim = sim_for(sc, max_obstacles=4)
    a, b, _ = sim.obs_layout["obstacles"]
    slots = sim.obs[0, 0, a:b].reshape(4, 4)
    np.testing.assert_array_equal(slots[:, 0], 1.0)  # all four valid
    cl = np.sort(np.linalg.norm(OBST5[:4, :2] - ETA[0, :2], axis=1) - OBST5[:4, 2])
    np.testing.assert_allclose(slots[:, 3], cl / POS, atol=1e-12)  # nearest first, none lost


def test_leader_heading_error_is_wrapped():
    sc = make_scenario()
    sim = sim_for(sc)
    g = sim.obs_layout["leader"][0]
    psi0 = leader(sc, 0.0)[0][2]
    for i in (0, 5):
        expected = wrap(psi0 + OFFSETS[i, 2] * scale(0.0)[0] - ETA[i, 2])
        assert abs(sim.obs[0, i, g + 3] - expected) < 1e-12
    assert abs(sim.obs[0, 5, g + 3]) < 1.0  # unwrapped it would be ~ 6.1 rad
    # and eq. (22)'s leader term: z1_psi of vessel 5 (one neighbour, vessel 3) is wrapped too
    z1 = z1_ref(sc, ETA, 0.0, 0.0)
    assert abs(sim.state.z1[0, 5, 2] - z1[5, 2]) < 1e-12 and abs(z1[5, 2]) < math.pi


def test_own_heading_sin_cos_not_swapped():
    sc = make_scenario()
    sim = sim_for(sc)
    s0 = sim.obs_layout["self"][0]
    feats = sim.obs_layout["self"][2]
    k_sin, k_cos = feats.index("sin_psi"), feats.index("cos_psi")
    np.testing.assert_allclose(sim.obs[0, :, s0 + k_sin], np.sin(ETA[:, 2]), atol=1e-15)
    np.testing.assert_allclose(sim.obs[0, :, s0 + k_cos], np.cos(ETA[:, 2]), atol=1e-15)


def test_other_vessel_slots_nearest_first_with_neighbour_flag():
    sc = make_scenario()
    sim = sim_for(sc, max_vessels=8)
    a, b, _ = sim.obs_layout["others"]
    slots = sim.obs[0, 0, a:b].reshape(7, 8)
    # vessel 0 sees 1 (neighbour), 2 (neighbour), 4 and 3 (in range), not 5
    d = np.linalg.norm(ETA[:, :2] - ETA[0, :2], axis=1)
    seen = sorted((d[j], j) for j in (1, 2, 3, 4))
    np.testing.assert_array_equal(slots[:, 0], [1, 1, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(slots[:4, 1], [sc.adjacency[0, j] for _, j in seen])
    np.testing.assert_allclose(np.hypot(slots[:4, 2], slots[:4, 3]) * POS, [x for x, _ in seen], atol=1e-12)


def test_residual_block_at_reset(spec):
    sc = make_scenario()
    cp = ControlParams(K2=(1.0, 1.5, 0.4))  # small gains: tau_ref / scale stays inside the clip
    scl = np.array([60.0, 60.0, 20.0])  # [N, N, N m] a large action scale keeps tau_ref / scale inside the clip
    sim = sim_for(sc, residual=True, control_params=cp, action_scale=scl)
    eta_m = sim.state.eta_m[0]
    z1 = z1_ref(sc, eta_m, 0.0, 0.0)
    q = q_ref(spec, sc, eta_m, z1)
    np.testing.assert_allclose(sim.state.q[0], q, atol=1e-9)
    tau = tau_ref_at_reset(spec, sc, eta_m, q, 0.0, 0.0, cp, spec.M)
    a, b, feats = sim.obs_layout["reference"]
    ref = np.zeros((sc.n_vessels, b - a))
    ref[:, 6:9] = tau / scl
    ref[:, 9:12] = q / 5.0  # m / 5 (the heading component too, as the kernel scales it)
    assert (np.abs(ref[:, 6:]) < CLIP).sum() >= 33  # nearly all values below the clip: they are checked
    ref = np.clip(ref, -CLIP, CLIP)
    assert feats[6:9] == ("tau_ref_u", "tau_ref_v", "tau_ref_r") and feats[9:] == ("q_x", "q_y", "q_psi")
    np.testing.assert_allclose(sim.obs[0, :, a:b], ref, atol=1e-9)
    # the other blocks are those of the pure env
    full = observation_ref(sc, eta_m, eta_m, 0.0, 0.0, 0.1, 8, 4, z1)
    assert_blocks(sim.obs[0], full, sim.obs_layout)


def test_observation_after_steps_block_by_block():
    """After steps (eta_prev != eta_m, theta and t advanced): every block except z1 from the final poses."""
    sc = make_scenario()
    sim = sim_for(sc)
    rng = np.random.default_rng(3)
    for _ in range(3):
        sim.step(rng.uniform(-1, 1, (1, sc.n_vessels, 3)), rng)
    st = sim.state
    eta_m, eta_prev = st.eta_m[0].copy(), st.eta_prev[0].copy()
    assert np.abs(eta_m - eta_prev).max() > 1e-3
    ref = observation_ref(sc, eta_m, eta_prev, float(st.t[0]), float(st.theta[0]), 0.1, 8, 4, st.z1[0])
    assert_blocks(sim.obs[0], ref, sim.obs_layout, atol=1e-9)


@pytest.mark.xfail(strict=True, reason="known, kept in 0.2.0: after a step the observed z1 (and q) are those the law "
                   "used at the last control instant, one control_dt older than the other entries; recomputing them "
                   "would change what the shipped policies observe (see the README)")
def test_observed_z1_matches_the_observed_poses_after_a_step():
    sc = make_scenario()
    sim = sim_for(sc)
    rng = np.random.default_rng(3)
    sim.step(rng.uniform(-1, 1, (1, sc.n_vessels, 3)), rng)
    st = sim.state
    z1 = z1_ref(sc, st.eta_m[0], float(st.t[0]), float(st.theta[0]))
    np.testing.assert_allclose(st.z1[0], z1, atol=1e-9)


def test_observation_clipped_to_ten():
    """A vessel far from its formation target: z1 / 5 beyond 10 is clipped, entries stay within [-10, 10]."""
    sc = make_scenario()
    sim = sim_for(sc)
    sim.reset(np.random.default_rng(0), eta=ETA + np.array([80.0, 0.0, 0.0]))
    z1 = z1_ref(sc, sim.state.eta_m[0], 0.0, 0.0)
    assert np.abs(z1[:, :2]).max() / 5.0 > CLIP  # the clip binds
    ref = observation_ref(sc, sim.state.eta_m[0], sim.state.eta_m[0], 0.0, 0.0, 0.1, 8, 4, z1)
    assert_blocks(sim.obs[0], ref, sim.obs_layout)
    assert np.abs(sim.obs).max() <= CLIP


def test_pose_rate_heading_wrapped_for_a_compass_reading():
    """A heading measured one turn off (a compass reading in [-pi, pi)) gives the wrapped rate, not ~ 2 pi / dt."""
    sc = make_scenario()
    sim = sim_for(sc)
    st = sim.state
    st.eta_prev[0] = st.eta_m[0]
    st.eta_prev[0, :, 2] = st.eta_m[0, :, 2] - 2 * math.pi * np.sign(st.eta_m[0, :, 2]) + 0.01  # 0.01 rad behind
    st.eta_prev[0, :, 0] -= 0.02  # and 2 cm behind in x
    sim._observe()
    ref = observation_ref(sc, st.eta_m[0], st.eta_prev[0], 0.0, 0.0, 0.1, 8, 4, st.z1[0])
    assert_blocks(sim.obs[0], ref, sim.obs_layout, blocks=("self",))
    k = sim.obs_layout["self"][2].index("pose_rate_psi")
    np.testing.assert_allclose(sim.obs[0, :, k], -0.01 / 0.1, atol=1e-9)
