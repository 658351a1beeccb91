"""The underactuated LOS formation controller (`asv_envs.control.los`).

Kernels against independent numpy computations typed from the spec (conftest `spec`) and
from the formulas in the module docstring; the policy on the paper's scenario with sway 0.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import asv_envs  # noqa: F401  (registers the env ids)
from asv_envs.control import law
from asv_envs.control.los import (
    LOS_STATE_LEN,
    LOSFormation,
    LOSParams,
    connectivity_scale_cap,
    eso_init,
    eso_update,
    formation_target_rates,
    los_guidance,
    los_law,
    potential_gradient,
)
from asv_envs.core.dynamics import PRESETS
from asv_envs.core.state import LawParams, zero_state

RADII = np.array([1.0, 2.0, 5.0, 6.0, 1.0, 30.0])  # R, R_bar, R_m, R_bar_m, obstacle margin, detection
PNOM = PRESETS["cybership2"].vector()
NO_OBST = np.zeros((0, 3))


def gains(**kw):
    return LOSParams(**kw).vector()


# ---------------------------------------------------------------- formation targets
@pytest.mark.parametrize("t", [0.0, 64.0, 150.0, 205.0, 230.0])
def test_targets_are_the_papers_with_rates(spec, t):
    from asv_envs.task.presets import make_scenario

    env = gym.make("ASVFormation-v0", scenario=make_scenario("peng2020-saturated"))
    task = env.unwrapped.sim.task
    theta, theta_dot = 37.0, 1.7
    out = np.zeros((5, 6))
    formation_target_rates(task.path[0], theta, theta_dot, task.scale_fn[0], t, task.offsets[0], math.inf, out)
    want = spec.eta_des(t, theta)
    np.testing.assert_allclose(out[:, :3], want, atol=1e-12)
    rate = spec.eta0_theta(theta)[None, :] * theta_dot + spec.a_dot(t) * spec.offsets_unit
    np.testing.assert_allclose(out[:, 3:], rate, atol=1e-12)
    # capped scale: a = min(a(t), cap), a_dot = 0 while capped
    cap = 2.0
    formation_target_rates(task.path[0], theta, theta_dot, task.scale_fn[0], t, task.offsets[0], cap, out)
    a = min(spec.a(t), cap)
    np.testing.assert_allclose(out[:, :3], spec.eta0(theta)[None, :] + a * spec.offsets_unit, atol=1e-12)
    a_dot = 0.0 if spec.a(t) > cap else spec.a_dot(t)
    np.testing.assert_allclose(out[:, 3:], spec.eta0_theta(theta)[None, :] * theta_dot + a_dot * spec.offsets_unit,
                               atol=1e-12)


def test_connectivity_scale_cap(spec):
    adj = np.zeros((5, 5))
    for i, j in spec.edges:
        adj[i, j] = adj[j, i] = 1.0
    # every edge of the paper's pattern is a sqrt(2) long at scale a: the cap is 5.5 / sqrt(2)
    assert connectivity_scale_cap(spec.offsets_unit, adj, RADII, 0.5) == pytest.approx(5.5 / math.sqrt(2))
    assert connectivity_scale_cap(spec.offsets_unit, adj, RADII, 0.0) == pytest.approx(5.0 / math.sqrt(2))
    assert connectivity_scale_cap(spec.offsets_unit, np.zeros((5, 5)), RADII, 0.5) == math.inf


# ---------------------------------------------------------------- potentials (eqs. 1-6)
def spec_z3(spec, eta, adj, obst):
    n = len(eta)
    z3 = np.zeros((n, 2))
    for i in range(n):
        for j in range(n):
            if j != i:
                p = eta[i, :2] - eta[j, :2]
                z3[i] += spec.grad_rep(p, spec.R_, spec.R_bar)
                if adj[i, j]:
                    z3[i] += spec.grad_con(p, spec.R_m, spec.R_bar_m)
        for c in obst:
            z3[i] += 2.0 * spec.grad_rep(eta[i, :2] - c[:2], c[2], c[2] + 1.0)
    return z3


def test_potential_gradient_is_the_papers_z3(spec, rng):
    adj = np.zeros((5, 5))
    for i, j in spec.edges:
        adj[i, j] = adj[j, i] = 1.0
    obst = np.array([[10.0, 0.0, 6.0]])
    hits = np.zeros(3, dtype=int)
    for _ in range(200):
        eta = np.column_stack([rng.uniform(0.0, 7.0, 5), rng.uniform(-3.0, 3.0, 5), rng.uniform(-3, 3, 5)])
        want = spec_z3(spec, eta, adj, obst)
        for i in range(5):
            got = potential_gradient(eta, i, adj, obst, RADII, 0.0, 0.0)
            np.testing.assert_allclose(got, want[i], rtol=1e-10, atol=1e-12)
        d = np.hypot(*(eta[:, None, :2] - eta[None, :, :2]).transpose(2, 0, 1))
        hits += [np.any((d > 1) & (d < 2)), np.any((d > 5) & (d < 6) & (adj > 0)),
                 np.any(np.hypot(eta[:, 0] - 10, eta[:, 1]) < 7)]
    assert np.all(hits > 10)  # every band was exercised


def test_potential_gradient_continued_past_the_barriers():
    """eps > 0: an overshoot past a barrier still pushes back with the gradient at the band's edge."""
    adj = np.array([[0.0, 1.0], [1.0, 0.0]])
    eps = 0.1
    edge_at = np.array([[0.0, 0.0, 0.0], [6.0 - eps, 0.0, 0.0]])
    past = np.array([[0.0, 0.0, 0.0], [7.5, 0.0, 0.0]])  # edge broken: the paper's potential is 0
    g_edge = potential_gradient(edge_at, 0, adj, NO_OBST, RADII, eps, 0.0)
    g_past = potential_gradient(past, 0, adj, NO_OBST, RADII, eps, 0.0)
    assert potential_gradient(past, 0, adj, NO_OBST, RADII, 0.0, 0.0) == (0.0, 0.0)
    k = 1.0 / (36.0 - (6.0 - eps) ** 2) ** 2  # factor of eqs. (5)-(6) at R_bar_m - eps
    assert g_edge[0] == pytest.approx(-k * (6.0 - eps))
    assert g_past[0] == pytest.approx(-k * 7.5)  # same factor, along p_ij
    # collision: closer than R + eps, the factor of R + eps
    close = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    s = (1.0 + eps) ** 2
    kc = 4.0 * (4.0 - 1.0) * (s - 4.0) / (s - 1.0) ** 3
    assert potential_gradient(close, 0, np.zeros((2, 2)), NO_OBST, RADII, eps, 0.0)[0] == pytest.approx(kc * -0.5)


# ---------------------------------------------------------------- guidance
def test_guidance_single_vessel_is_constant_bearing(rng):
    """No neighbours, no obstacles: v_d = v_t - U_a e / sqrt(|e|^2 + Delta^2), capped at U_max."""
    g = LOSParams()
    for _ in range(100):
        eta = np.array([[*rng.uniform(-10, 10, 2), rng.uniform(-3, 3)]])
        tgt = np.array([[*rng.uniform(-10, 10, 2), 0.3, *rng.uniform(-0.3, 0.3, 2), 0.0]])
        v = np.zeros((1, 2))
        los_guidance(eta, tgt, np.zeros((1, 1)), np.ones(1), NO_OBST, RADII, g.vector(), v)
        e = eta[0, :2] - tgt[0, :2]
        want = tgt[0, 3:5] - g.U_a * e / math.sqrt(e @ e + g.Delta**2)
        if np.hypot(*want) > g.U_max:
            want *= g.U_max / np.hypot(*want)
        np.testing.assert_allclose(v[0], want, atol=1e-12)
        # heading towards the target when the target does not move
        tgt[0, 3:5] = 0.0
        los_guidance(eta, tgt, np.zeros((1, 1)), np.ones(1), NO_OBST, RADII, g.vector(), v)
        assert math.isclose(math.atan2(v[0, 1], v[0, 0]), math.atan2(-e[1], -e[0]), abs_tol=1e-9)


def pair_setup(d):
    """Two vessels d apart along x, each on its target, targets at rest."""
    eta = np.array([[0.0, 0.0, 0.0], [d, 0.0, 0.0]])
    tgt = np.zeros((2, 6))
    tgt[:, :2] = eta[:, :2]
    return eta, tgt


def test_guidance_collision_term_pushes_apart():
    eta, tgt = pair_setup(1.5)
    g = LOSParams(consensus=0.0, eps=0.0)
    v = np.zeros((2, 2))
    los_guidance(eta, tgt, np.zeros((2, 2)), np.ones(2), NO_OBST, RADII, g.vector(), v)
    z3 = 4 * 3.0 * (2.25 - 4.0) / (2.25 - 1.0) ** 3 * np.array([-1.5, 0.0])  # gradient at vessel 0 (p_01 = -1.5 x)
    q = g.k_pot * z3
    want = -g.U_a * q / math.sqrt(q @ q + g.Delta**2) - g.k_bar * z3
    want *= min(1.0, g.U_max / np.hypot(*want))
    np.testing.assert_allclose(v[0], want, atol=1e-12)
    assert v[0, 0] < -0.1 and v[1, 0] > 0.1  # vessel 0 backs away to -x, vessel 1 to +x


def test_guidance_connectivity_term_pulls_together():
    eta, tgt = pair_setup(5.8)
    adj = np.array([[0.0, 1.0], [1.0, 0.0]])
    v = np.zeros((2, 2))
    los_guidance(eta, tgt, adj, np.ones(2), NO_OBST, RADII, gains(consensus=0.0), v)
    assert v[0, 0] > 0.1 and v[1, 0] < -0.1
    assert abs(v[0, 1]) < 1e-12
    # without the edge there is no pull
    los_guidance(eta, tgt, np.zeros((2, 2)), np.ones(2), NO_OBST, RADII, gains(consensus=0.0), v)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)


def test_guidance_obstacle_term_points_out_and_round():
    """A vessel in an obstacle's band, its target beyond: v_d points out of the disc and, with
    circulation, round it towards the target's side."""
    obst = np.array([[0.0, 0.0, 6.0]])
    eta = np.array([[-6.5, 0.0, 0.0]])
    tgt = np.array([[10.0, 1.0, 0.0, 0.0, 0.0, 0.0]])  # behind the disc, a bit to +y
    v = np.zeros((1, 2))
    los_guidance(eta, tgt, np.zeros((1, 1)), np.ones(1), obst, RADII, gains(k_vort=0.0, inflate=0.0), v)
    assert v[0, 0] < -0.05  # radially out (the target pull alone would be +x)
    los_guidance(eta, tgt, np.zeros((1, 1)), np.ones(1), obst, RADII, gains(k_vort=1.0, inflate=0.0), v)
    assert v[0, 1] > 0.05  # round the disc on the target's side (+y)
    tgt[0, 1] = -1.0
    los_guidance(eta, tgt, np.zeros((1, 1)), np.ones(1), obst, RADII, gains(k_vort=1.0, inflate=0.0), v)
    assert v[0, 1] < -0.05


def test_guidance_consensus_error_is_eq22(rng):
    """consensus = 1, no potentials: q = z1 (eq. 22, earth frame, own errors of the neighbours)."""
    g = LOSParams(consensus=1.0, U_max=100.0)
    adj = np.array([[0, 1, 1], [1, 0, 0], [1, 0, 0]], dtype=float)
    a0 = np.array([1.0, 0.0, 0.0])
    eta = np.array([[0.0, 0.0, 0.0], [-20.0, 3.0, 0.0], [0.0, 20.0, 0.0]])  # far apart: no potential is active
    tgt = np.zeros((3, 6))
    tgt[:, :2] = eta[:, :2] + rng.normal(0, 1, (3, 2))
    e = eta[:, :2] - tgt[:, :2]
    z1 = a0[0] * e[0] + (e[0] - e[1]) + (e[0] - e[2])
    big = RADII.copy()
    big[2:4] = 50.0, 60.0  # connectivity band out of reach
    v = np.zeros((3, 2))
    los_guidance(eta, tgt, adj, a0, NO_OBST, big, g.vector(), v)
    np.testing.assert_allclose(v[0], -g.U_a * z1 / math.sqrt(z1 @ z1 + g.Delta**2), atol=1e-12)


# ---------------------------------------------------------------- law
def test_law_turns_towards_the_target_with_no_sway_force():
    """Vessel at rest heading east (psi = 0), target to the north: chi_d = psi_t + chi_max clipped, N > 0
    as computed from the observer model, X from the surge loop, Y = 0."""
    g = LOSParams()
    eta = np.array([[0.0, 0.0, 0.0]])
    tgt = np.array([[0.0, 20.0, math.pi / 2, 0.0, 0.0, 0.0]])  # target north, heading north
    state = np.zeros((1, LOS_STATE_LEN))
    eso_init(eta, state)
    tau = np.zeros((1, 3))
    lim = np.array([2.0, 2.0, 1.5])
    los_law(eta, tgt, np.zeros((1, 1)), np.ones(1), NO_OBST, RADII, g.vector(), PNOM, lim, state, tau)
    assert tau[0, 1] == 0.0
    # independent: v_d = U_a * (0, 20) / sqrt(400 + 4), chi_d = pi/2, e_psi = -pi/2,
    # r_d = min(k_psi pi/2, r_max), N = k_r r_d / (M^-1)_33 clipped; u_d = v_d . (1, 0) = 0: X = 0
    M = np.array([[PNOM[0], 0, 0], [0, PNOM[1], PNOM[2]], [0, PNOM[3], PNOM[4]]])
    minv33 = np.linalg.inv(M)[2, 2]
    r_d = min(g.k_psi * math.pi / 2, g.r_max)
    assert tau[0, 2] == pytest.approx(min(g.k_r * r_d / minv33, 1.5))
    assert tau[0, 2] > 0.0  # counter-clockwise, towards +y
    assert tau[0, 0] == pytest.approx(0.0, abs=1e-12)
    # pointing at the target: surge ahead, no moment
    eta[0, 2] = math.pi / 2
    eso_init(eta, state)
    los_law(eta, tgt, np.zeros((1, 1)), np.ones(1), NO_OBST, RADII, g.vector(), PNOM, lim, state, tau)
    u_d = g.U_a * 20 / math.sqrt(404)
    assert tau[0, 0] == pytest.approx(min(PNOM[0] * g.k_u * u_d, 2.0))
    assert tau[0, 2] == pytest.approx(0.0, abs=1e-9)


def test_law_ahead_of_target_brakes_instead_of_turning_round():
    g = LOSParams()
    eta = np.array([[5.0, 0.0, 0.0]])  # 5 m ahead of a target heading east, moving at 0.1 m/s
    tgt = np.array([[0.0, 0.0, 0.0, 0.1, 0.0, 0.0]])
    state = np.zeros((1, LOS_STATE_LEN))
    eso_init(eta, state)
    state[0, 3] = 0.3  # nu_hat: going ahead at 0.3 m/s
    tau = np.zeros((1, 3))
    los_law(eta, tgt, np.zeros((1, 1)), np.ones(1), NO_OBST, RADII, g.vector(), PNOM, np.array([2.0, 2.0, 1.5]),
            state, tau)
    assert tau[0, 0] < -1.0  # reverse thrust
    assert abs(tau[0, 2]) < 1e-9  # keeps its heading


def test_eso_is_eq16_as_in_the_reference_law(rng):
    """eso_update advances eta_hat, nu_hat, zeta_hat exactly as law.control_update (eq. 16)."""
    n = 4
    st = zero_state(1, n)
    st.eta_m[0] = rng.normal(0, 3, (n, 3))
    st.ctrl[0, :, :9] = rng.normal(0, 1, (n, 9))
    st.tau[0] = rng.normal(0, 1, (n, 3))
    lp = LawParams(law.ControlParams(omega=3.0).vector(), PNOM)
    state = st.ctrl[0, :, :9].copy()
    eso_update(st.eta_m[0].copy(), st.tau[0].copy(), PNOM, 3.0, 0.1, state)
    law.control_update(0, st, lp, 0.1)
    np.testing.assert_allclose(state, st.ctrl[0, :, :9], rtol=1e-13, atol=1e-13)


def test_params_validation():
    with pytest.raises(ValueError, match="LOSParams.U_a"):
        LOSParams(U_a=-1.0)
    with pytest.raises(ValueError, match="LOSParams.consensus"):
        LOSParams(consensus=1.5)
    with pytest.raises(ValueError, match="LOSFormation needs"):
        LOSFormation(object())


# ---------------------------------------------------------------- the paper's scenario, sway unactuated
def run_episode(seed=0, **env_kwargs):
    env = gym.make("ASVFormation-v0", scenario="peng2020-saturated", **env_kwargs)
    obs, info = env.reset(seed=seed)
    pi = LOSFormation(env.unwrapped)
    rec = {k: [] for k in ("t", "err", "pair", "edge", "clear", "tau", "action", "collision", "obstacle", "broken")}
    term = trunc = False
    while not (term or trunc):
        a = pi(obs, info)
        obs, _, term, trunc, info = env.step(a)
        rec["t"].append(info["t"])
        rec["err"].append(info["formation_error"])
        rec["pair"].append(info["min_pair_step"].min())
        rec["edge"].append(info["max_edge_step"].max())
        rec["clear"].append(info["min_obstacle_clearance_step"].min())
        rec["tau"].append(info["tau"])
        rec["action"].append(np.asarray(a).reshape(-1, 3))
        rt = info["reward_terms"]  # the env's own penalties: nonzero on a collision, entry or broken edge
        rec["collision"].append(np.any(rt["collision"] != 0.0))
        rec["obstacle"].append(np.any(rt["obstacle"] != 0.0))
        rec["broken"].append(np.any(rt["edge"] != 0.0))
    out = {k: np.array(v) for k, v in rec.items()}
    out["terminated"], out["truncated"] = term, trunc
    return out


def rms(rec, t0):
    m = rec["t"] > t0
    return float(np.sqrt(np.mean(rec["err"][m] ** 2)))


@pytest.fixture(scope="module")
def paper_run():
    return run_episode()


def test_completes_the_papers_scenario_safely(paper_run, spec):
    r = paper_run
    assert not r["terminated"] and r["truncated"]
    assert r["t"][-1] == pytest.approx(spec.duration)
    assert r["pair"].min() > spec.R_  # no collision (measured 1.43 m)
    assert r["clear"].min() > 0.0  # no obstacle entry (measured 0.33 m)
    assert r["edge"].max() < spec.R_bar_m  # no broken edge (measured 5.58 m)
    assert not r["collision"].any() and not r["obstacle"].any() and not r["broken"].any()
    # formation error [m]: measured RMS 2.25 over t > 20 s, 2.97 over t > 210 s, 2.21 over t > 240 s
    assert rms(r, 20.0) < 3.0
    assert rms(r, 210.0) < 4.0
    # after the connectivity phase and before the obstacles the fleet holds its formation closely
    m = (r["t"] > 100.0) & (r["t"] < 130.0)
    assert np.sqrt(np.mean(r["err"][m] ** 2)) < 1.0


def test_sway_force_is_zero_every_step(paper_run):
    assert np.all(paper_run["tau"][:, :, 1] == 0.0)
    assert np.all(paper_run["action"][:, :, 1] == 0.0)
    assert np.any(np.abs(paper_run["tau"][:, :, 0]) > 0.1) and np.any(np.abs(paper_run["tau"][:, :, 2]) > 0.1)


def test_output_feedback_only():
    """The action depends only on eta_meas, t and theta: corrupting the true state (eta, nu) the
    policy could read through the env, or dropping every other info key, changes nothing."""
    env = gym.make("ASVFormation-v0", scenario="peng2020-saturated")
    obs, info = env.reset(seed=0)
    pi = LOSFormation(env.unwrapped)
    twin = LOSFormation(env.unwrapped)
    st = env.unwrapped.sim.state
    for _ in range(300):
        saved = st.eta.copy(), st.nu.copy()
        st.eta[:] = np.nan
        st.nu[:] = 1e3
        a = pi(obs, info)
        st.eta[:], st.nu[:] = saved
        b = twin(None, {"eta_meas": info["eta_meas"], "t": info["t"], "theta": info["theta"]})
        assert np.all(np.isfinite(a))
        np.testing.assert_array_equal(a, b)
        obs, _, _, _, info = env.step(a)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_completes_with_sensor_noise(seed, spec):
    """1 cm position and 0.005 rad heading noise: still safe (measured RMS over t > 210 s: 3.3-3.9 m)."""
    r = run_episode(seed, sensor_noise=(0.01, 0.005))
    assert not r["terminated"]
    assert r["pair"].min() > spec.R_ and r["clear"].min() > 0.0 and r["edge"].max() < spec.R_bar_m
    assert rms(r, 20.0) < 3.5


def test_policy_restarts_on_a_new_episode():
    """A second episode (with or without reset()) gives exactly the first one's actions."""
    env = gym.make("ASVFormation-v0", scenario="peng2020-saturated")
    pi = LOSFormation(env.unwrapped)
    runs = []
    for k in range(3):
        obs, info = env.reset(seed=0)
        if k == 2:
            pi.reset()
        acts = []
        for _ in range(50):
            a = pi(obs, info)
            acts.append(a)
            obs, _, _, _, info = env.step(a)
        runs.append(np.array(acts))
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])


def test_doc_example_runs():
    """docs/underactuated.md's example runs as written and completes the scenario."""
    import pathlib
    import re

    doc = pathlib.Path(__file__).resolve().parents[1] / "docs" / "underactuated.md"
    (block,) = re.findall(r"```python\n(.*?)```", doc.read_text(), re.DOTALL)
    namespace = {}
    exec(compile(block, str(doc), "exec"), namespace)
    assert namespace["info"]["t"] == pytest.approx(250.0)
    assert np.all(namespace["action"].reshape(-1, 3)[:, 1] == 0.0)


def test_pettingzoo_env_gets_the_same_actions():
    from asv_envs import parallel_env

    genv = gym.make("ASVFormation-v0", scenario="peng2020-saturated")
    penv = parallel_env(scenario="peng2020-saturated")
    gobs, ginfo = genv.reset(seed=0)
    pobs, pinfo = penv.reset(seed=0)
    gpi, ppi = LOSFormation(genv.unwrapped), LOSFormation(penv)
    for _ in range(100):
        ga, pa = gpi(gobs, ginfo), ppi(pobs, pinfo)
        np.testing.assert_allclose(np.stack([pa[ag] for ag in penv.possible_agents]), ga.reshape(-1, 3), atol=1e-6)
        assert all(a[1] == 0.0 for a in pa.values())
        gobs, _, _, _, ginfo = genv.step(ga)
        pobs, _, _, _, pinfo = penv.step(pa)
