"""Regression tests: the planted bugs of the review and the defects of issue 10.

Each test checks numbers against an independent computation (numpy, the conftest `spec`
transcription) or checks that a bad input is refused with a clear error and changes
nothing. Every one of them fails on the first release or on the planted mutant it names.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import asv_envs  # noqa: F401  (registers the env ids)
from asv_envs.adapters.gymnasium_env import ASVFormationEnv
from asv_envs.adapters.pettingzoo_env import ASVFormationParallelEnv
from asv_envs.config import EnvConfig
from asv_envs.sim.fleet_sim import FleetSim, SimSettings
from asv_envs.task.presets import make_scenario
from asv_envs.task.reward import EFFORT_CAP, FORMATION_CAP, PATH_CAP, RewardWeights
from asv_envs.task.scenario import Disturbance, Mismatch, Path
from asv_envs.tools.reproduce import metrics

# ------------------------------------------------------------------------------------------ helpers


def lower_bound(w: RewardWeights, n_vessels: int) -> float:
    """The documented least per-vessel reward: every term at its cap, every incident edge broken."""
    return -(w.formation * FORMATION_CAP + w.path * PATH_CAP + w.effort * EFFORT_CAP + w.collision + w.obstacle
             + w.edge * (n_vessels - 1) + w.divergence + w.proximity + w.clearance + w.stretch)


def snapshot(sim: FleetSim) -> dict:
    return sim.arrays()


def assert_same(a: dict, b: dict):
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def rk4_scaled(spec, eta, nu, f, dt, ms, ds):
    """RK4 of the plant with M scaled by ms (C follows M) and D by ds, typed from spec section 1."""
    M = spec.M * ms
    Minv = np.linalg.inv(M)

    def C(n):
        u, v, r = n
        c13 = -M[1, 1] * v - M[1, 2] * r
        c23 = M[0, 0] * u
        return np.array([[0, 0, c13], [0, 0, c23], [-c13, -c23, 0]])

    def deriv(x):
        n = x[3:]
        return np.concatenate([spec.R(x[2]) @ n, Minv @ (f - C(n) @ n - ds * spec.D(n) @ n)])

    x = np.concatenate([eta, nu])
    k1 = deriv(x)
    k2 = deriv(x + 0.5 * dt * k1)
    k3 = deriv(x + 0.5 * dt * k2)
    k4 = deriv(x + dt * k3)
    x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[:3], x[3:]


# ------------------------------------------------------------------------- planted bugs of the review


@pytest.mark.parametrize("ms, ds", [(1.2, 0.8), (0.7, 1.5)])
def test_mismatched_plant_uses_scaled_mass_and_damping(spec, ms, ds):
    """One control step of FleetSim under a mismatch equals an independent RK4 with M*ms, C(M*ms), D*ds."""
    sc = make_scenario("peng2020", disturbance=Disturbance(kind="none"), mismatch=Mismatch(ms, ds))
    sim = FleetSim([sc], SimSettings(dt=0.005, control_dt=0.005, actuator_limits="none"), parallel=False)
    nu0 = np.array([[0.5, -0.2, 0.3], [0.1, 0.4, -0.5], [-0.3, 0.1, 0.2], [0.8, 0.0, 0.1], [0.2, -0.6, -0.3]])
    sim.reset(np.random.default_rng(0), nu=nu0)
    a = np.array([[0.5, -0.3, 0.8], [-1, 1, 0.2], [0.1, 0.1, -1], [1, 0, 0], [0.3, 0.7, -0.4]])
    sim.step(a[None], np.random.default_rng(0))
    tau = a * np.array([2.0, 2.0, 1.5])
    for i in range(5):
        eta1, nu1 = rk4_scaled(spec, sc.initial_eta[i], nu0[i], tau[i], 0.005, ms, ds)
        np.testing.assert_allclose(sim.state.nu[0, i], nu1, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(sim.state.eta[0, i], eta1, rtol=1e-10, atol=1e-13)
        # and it is not the nominal plant
        _, nu_nom = spec.rk4(sc.initial_eta[i], nu0[i], tau[i], 0.005)
        assert np.abs(nu_nom - nu1).max() > 1e-6


def test_saturation_counts_forces_exactly_at_the_limit():
    """tau = limit exactly (action 1, action_scale = limits) is saturated: the statistic uses >=, not >."""
    env = ASVFormationEnv(scenario="peng2020-saturated")
    env.reset(seed=0)
    n = env.n_vessels
    a = np.tile([1.0, 0.5, -1.0], (n, 1))  # tau = (2, 1, -1.5): two of three DOFs at the limit
    _, r, _, _, info = env.step(a.reshape(-1))
    np.testing.assert_allclose(info["saturation"], np.full(n, 2.0 / 3.0), rtol=1e-12)
    np.testing.assert_allclose(np.abs(info["tau"]), np.tile([2.0, 1.0, 1.5], (n, 1)), rtol=0, atol=0)
    # effort: mean (tau / scale)^2 = (1 + 0.25 + 1) / 3
    np.testing.assert_allclose(info["reward_terms"]["effort"], -0.01 * 0.75, rtol=1e-12)
    env.step(np.zeros(3 * n))
    assert np.all(env.unwrapped.sim.fleet_info(0)["saturation"] == 0.0)


def _synthetic_traj(t, err):
    """A trajectory dict for metrics(): vessel 0 off its target by err(t) along x, the others on it."""
    T, N = len(t), 3
    eta = np.zeros((T, N, 3))
    eta[:, 0, 0] = err
    z = np.zeros((T, N, 3))
    return {"t": t, "theta": t.copy(), "eta": eta, "eta_des": z.copy(), "nu": z.copy(), "nu_hat": z.copy(),
            "zeta": z.copy(), "zeta_hat": z.copy(), "tau": z.copy(), "obstacles": np.zeros((0, 3)),
            "edges": np.zeros((0, 2), dtype=np.int64), "min_pair": np.full(T, 3.0), "max_edge": np.full(T, 4.0),
            "min_obstacle_clearance": np.full(T, np.inf), "diverged": np.array(False)}


def test_metrics_max_after_210s_is_a_maximum():
    t = np.arange(0, 250.0 + 1e-9, 0.05)
    err = np.where(t >= 210.0, 0.5, 2.0)
    err[np.searchsorted(t, 220.0)] = 3.0  # one spike after 210 s
    err[np.searchsorted(t, 30.0)] = 1.25
    sc = make_scenario("peng2020")
    m = metrics(_synthetic_traj(t, err), sc, 1.0)
    assert m["formation_error_max_after_210s_m"] == pytest.approx(3.0, abs=1e-12)
    assert m["formation_error_at_30s_m"] == pytest.approx(1.25, abs=1e-12)
    late = m["formation_error_by_phase"]["static line"]
    assert late["max_m"] == pytest.approx(3.0) and late["rms_m"] == pytest.approx(
        math.sqrt(np.mean(err[t >= 210] ** 2)), rel=1e-12)
    assert m["completed"] and m["closest_pair_m"] == 3.0 and m["longest_edge_m"] == 4.0


def test_policy_normalize_obs_clips(tmp_path):
    """The clip of Policy.normalize_obs (tests/test_rl.py::test_observation_clip_is_applied covers it too)."""
    pf = pytest.importorskip("asv_envs.adapters.policy_file")
    p = pf.Policy.__new__(pf.Policy)
    p.obs_mean, p.obs_var, p.clip_obs, p.epsilon = np.zeros(3), np.ones(3), 2.0, 0.0
    p._obs_std = np.ones(3)
    np.testing.assert_array_equal(p.normalize_obs(np.array([5.0, -7.0, 1.5])), [2.0, -2.0, 1.5])


# --------------------------------------------------------------------------- issue 10, one test each


@pytest.mark.parametrize("value", [-10, -1])
def test_negative_max_obstacles_rejected(value):
    with pytest.raises(ValueError, match="max_obstacles"):
        gym.make("ASVFormation-v0", max_obstacles=value)
    with pytest.raises(ValueError, match="max_obstacles"):
        EnvConfig.from_kwargs(max_obstacles=value)


@pytest.mark.parametrize("n", [9, 12, 16, 128])
def test_random_fleets_of_any_size_reset_and_step(n):
    env = ASVFormationEnv(scenario="random", n_vessels=n)
    obs, info = env.reset(seed=1)
    assert obs.shape == (n * env.obs_dim,) and info["eta"].shape == (n, 3)
    obs, r, term, trunc, info = env.step(np.zeros(3 * n))
    assert np.all(np.isfinite(obs)) and np.isfinite(r) and np.abs(obs).max() <= 10.0
    # the observed "others" slots hold the nearest vessels: slot 0 of vessel 0 is its nearest graph neighbour or vessel
    lay = env.obs_layout
    a = lay["others"][0]
    d = np.linalg.norm(info["eta_meas"][:, :2] - info["eta_meas"][0, :2], axis=1)
    d[0] = np.inf
    rel = env.unwrapped.sim.obs[0, 0, a + 2:a + 4] * 10.0
    assert np.hypot(*rel) == pytest.approx(d.min(), rel=1e-9)


def test_rejected_reset_scenario_changes_nothing():
    env = ASVFormationEnv()
    env.reset(seed=0)
    env.step(np.full(15, 0.3))
    sim = env.unwrapped.sim
    before = snapshot(sim)
    state = env.unwrapped.np_random.bit_generator.state
    bad = make_scenario("peng2020", vessel="cybership2_2004", obstacles=[[10, 40, 1.0]])
    with pytest.raises(ValueError, match="nominal vessel model|vessel"):
        env.reset(options={"scenario": bad})
    assert_same(before, snapshot(sim))
    assert env.unwrapped.np_random.bit_generator.state == state
    assert env.unwrapped.scenario.vessel == "cybership2"


def test_random_scenario_with_infeasible_override_redraws_or_fails_clearly():
    env = ASVFormationEnv(scenario="random", scenario_overrides={"obstacles": [[0.0, 0.0, 2.0]]})
    starts = []
    for seed in range(6):
        try:
            env.reset(seed=seed)
        except ValueError as e:
            assert "obstacles" in str(e) and "scenario_overrides" in str(e)
            continue
        sc = env.unwrapped.scenario
        np.testing.assert_array_equal(sc.obstacles, [[0.0, 0.0, 2.0]])
        assert np.all(np.hypot(*sc.initial_eta[:, :2].T) > 2.0)  # the start avoids the override's obstacle
        starts.append(sc.initial_eta.tobytes())
    assert len(set(starts)) == len(starts)  # never the same draw again


def test_vec_env_action_shape_step_before_reset_and_seed():
    from asv_envs.adapters.sb3_vec_env import FleetVecEnv

    venv = FleetVecEnv(n_fleets=2, seed=0)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((venv.num_envs, 3), np.float32))
    venv.reset()
    before = snapshot(venv.sim)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, venv.num_envs), np.float32))
    assert_same(before, snapshot(venv.sim))
    for s in (-5, -1):
        with pytest.raises(ValueError, match="seed"):
            venv.seed(s)
    with pytest.raises(ValueError, match="seed"):
        FleetVecEnv(n_fleets=1, seed=-5)


@pytest.mark.parametrize("kwargs, name", [
    ({"sensor_noise": (float("nan"), 0.0)}, "sensor_noise"),
    ({"sensor_noise": (0.0, float("inf"))}, "sensor_noise"),
    ({"scenario_overrides": {"u_s": float("inf")}}, "u_s"),
    ({"scenario_overrides": {"path_gains": (float("nan"), 1.0)}}, "path_gains"),
    ({"scenario_overrides": {"path_gains": "ab"}}, "path_gains"),
    ({"scenario_overrides": {"path_gains": (1.0,)}}, "path_gains"),
    ({"scenario_overrides": {"path_gains": (-10.0, 10.0)}}, "path_gains"),
    ({"scenario_overrides": {"path": Path(origin=(0, 0), direction=(1.0, 0.0))}}, None),  # a good one
])
def test_non_finite_and_malformed_task_values_rejected(kwargs, name):
    if name is None:
        ASVFormationEnv(**kwargs).reset(seed=0)
        return
    with pytest.raises((ValueError, TypeError), match=name):
        ASVFormationEnv(**kwargs)


def test_degenerate_path_direction_rejected():
    with pytest.raises(ValueError, match="direction"):
        Path(direction=(1e-300, 0.0))


def test_effort_term_bounded_without_limits_near_collision():
    """Two vessels 1.01 m apart, no actuator limits, residual (the law's force is huge near R)."""
    w = RewardWeights()
    env = ASVFormationParallelEnv(residual=True, actuator_limits="none")
    eta = make_scenario("peng2020").initial_eta.copy()
    eta[1, :2] = eta[0, :2] + [1.01, 0.0]
    env.reset(seed=0, options={"eta": eta})
    for _ in range(3):
        if not env.agents:
            break
        _, rew, _, _, infos = env.step({a: np.zeros(3, np.float32) for a in env.agents})
        for a, r in rew.items():
            assert np.isfinite(r) and r >= lower_bound(w, 5) - 1e-9
            assert infos[a]["reward_effort"] >= -w.effort * EFFORT_CAP - 1e-12


def _diverging_sim(**kw):
    sc = make_scenario("peng2020", disturbance=Disturbance(kind="none"))
    sim = FleetSim([sc], SimSettings(dt=0.1, control_dt=0.005, actuator_limits="none", action_scale=(1e9, 1e9, 1e9),
                                     **kw), parallel=False)
    sim.reset(np.random.default_rng(0))
    return sim


def test_divergence_penalised_at_least_as_much_as_collision():
    w = RewardWeights()
    assert w.divergence >= w.collision
    sim = _diverging_sim()
    _, r, term, trunc, terms = sim.step(np.ones((1, 5, 3)), np.random.default_rng(0))
    assert sim.state.diverged[0] and term[0] and not trunc[0]
    np.testing.assert_array_equal(terms["divergence"][0], -w.divergence)
    assert np.all(r[0] <= -w.collision)


def test_diverged_step_reports_the_last_finite_time_and_targets():
    env = ASVFormationEnv(actuator_limits="none", action_scale=(1e9, 1e9, 1e9),
                          disturbance="none")
    env.reset(seed=0)
    _, _, _, _, info0 = env.step(np.zeros(15))
    t0, theta0 = info0["t"], info0["theta"]
    _, r, term, trunc, info = env.step(np.ones(15))
    assert info["diverged"] and term
    assert info["t"] == pytest.approx(t0) and info["theta"] == pytest.approx(theta0)
    sc = env.unwrapped.scenario
    a = sc.formation.scale_at(info["t"])[0]
    eta0, _ = sc.path.eta0(np.array([info["theta"]]))
    np.testing.assert_allclose(info["eta_des"], eta0[0][None] + a * sc.formation.offsets, atol=1e-9)
    assert np.all(np.isfinite(info["eta"])) and np.all(np.isfinite(info["nu"]))


@pytest.mark.parametrize("env_id, kw", [
    ("ASVFormationResidual-v0", {"control_params": {"omega": 1e300}}),  # finite gains the validators accept
    ("ASVFormationGainScheduled-v0", {"gain_range": ((0.5, 1e300), (0.25, 4.0), (0.125, 4.0))}),
    ("ASVFormationResidual-v0", {"control_params": {"omega": 1e300}, "actuators": "cybership2"}),
])
def test_a_diverged_step_keeps_the_forces_of_its_start(env_id, kw):
    """The rollback covers what the observation and info report of the law: tau_ref (observed), tau (the gains
    block, info) and the actuator layer's tau_cmd and commands are those of the step's start, and every entry is
    finite (they were NaN: a review's finding); the gain factors are the step's action's, as commanded (clipped
    in the observation)."""
    from asv_envs.control.params import ControlParams

    kw = {**kw, "control_params": ControlParams(**kw["control_params"])} if "control_params" in kw else kw
    env = gym.make(env_id, disable_env_checker=True, **kw).unwrapped
    obs0, info0 = env.reset(seed=0)
    tau0, ref0 = info0["tau"].copy(), env.sim.state.tau_ref[0].copy()
    obs, _, term, _, info = env.step(np.ones(env.action_space.shape))
    assert info["diverged"] and term and np.isfinite(obs).all()
    for k in ("tau_cmd", "tau_unproduced", "actuator_commands"):
        if k in info0:
            np.testing.assert_array_equal(info[k], info0[k])
    assert all(np.isfinite(v).all() for v in info.values() if isinstance(v, np.ndarray) and v.dtype.kind == "f")
    np.testing.assert_array_equal(info["tau"], tau0)
    np.testing.assert_array_equal(env.sim.state.tau_ref[0], ref0)
    assert np.isfinite(env.sim.state.gain_scale[0]).all()
    col = env.obs_layout["reference"][0] + env.obs_layout["reference"][2].index("tau_ref_u")
    np.testing.assert_array_equal(obs.reshape(env.n_vessels, -1)[:, col:col + 3],
                                  obs0.reshape(env.n_vessels, -1)[:, col:col + 3])  # as observed at the start


def test_render_after_reset_to_a_new_random_scenario_draws_its_path():
    env = ASVFormationEnv(scenario="random", render_mode="rgb_array")
    env.reset(seed=0)
    f0 = env.render()
    task = env.unwrapped.task
    p0 = task._path_xy.copy()
    env.reset(seed=1)
    sc = env.unwrapped.scenario
    f1 = env.render()
    th = np.linspace(0.0, sc.u_s * sc.duration, 200)
    expected = sc.path.eta0(th)[0][:, :2]
    np.testing.assert_allclose(task._path_xy, expected, atol=1e-9)
    assert not np.allclose(p0, task._path_xy) and not np.array_equal(f0, f1)
    env.close()


BAD_DTYPES = {"str": np.array(["a"] * 15), "datetime64": np.zeros(15, dtype="datetime64[s]"),
              "complex": np.zeros(15, dtype=complex), "bool": np.zeros(15, dtype=bool)}


@pytest.mark.parametrize("kind", sorted(BAD_DTYPES))
def test_actions_of_non_real_dtype_rejected(kind):
    from asv_envs.adapters.sb3_vec_env import FleetVecEnv

    bad = BAD_DTYPES[kind]
    env = ASVFormationEnv()
    env.reset(seed=0)
    before = snapshot(env.unwrapped.sim)
    with pytest.raises(TypeError):
        env.step(bad)
    assert_same(before, snapshot(env.unwrapped.sim))
    penv = ASVFormationParallelEnv()
    penv.reset(seed=0)
    with pytest.raises(TypeError):
        penv.step({a: bad[:3] for a in penv.agents})
    venv = FleetVecEnv(n_fleets=1, seed=0)
    venv.reset()
    with pytest.raises(TypeError):
        venv.step(bad.reshape(5, 3))


@pytest.mark.parametrize("kwargs, exc, name", [
    ({"dt": True}, TypeError, "dt"),
    ({"scenario": "random", "n_vessels": 2.7}, TypeError, "n_vessels"),
    ({"scenario_overrides": {"duration": float("inf")}}, ValueError, "duration"),
    ({"sensor_period": float("inf")}, ValueError, "sensor_period"),
    ({"sensor_noise": 0.01}, (ValueError, TypeError), "sensor_noise"),
    ({"mismatch": 0}, (ValueError, TypeError), "mismatch"),
    ({"mismatch": (0.0, 1.0)}, ValueError, "mismatch"),
])
def test_bad_scalar_kwargs_raise_clear_errors(kwargs, exc, name):
    with pytest.raises(exc, match=name):
        ASVFormationEnv(**kwargs)


def test_numpy_scalars_accepted():
    env = ASVFormationEnv(dt=np.float64(0.1), max_vessels=np.int64(6), max_obstacles=np.int64(3), residual=True,
                          residual_scale=np.float32(0.5), mismatch=(np.float32(1.25), np.int64(1)))
    env.reset(seed=0)  # (gymnasium itself wants a Python int seed)
    env.step(np.zeros(15, np.float32))
    assert env.obs_dim == EnvConfig.from_kwargs(max_vessels=6, max_obstacles=3, residual=True).build_sim().obs_dim
    env2 = ASVFormationEnv(scenario="random", n_vessels=np.int64(6))
    assert env2.n_vessels == 6


def test_float32_agent_step_accepted():
    """dt given as np.float32(0.1) (the float32 nearest 0.1, not a multiple of 0.005 to 1e-9) is accepted."""
    env = ASVFormationEnv(dt=np.float32(0.1))
    env.reset(seed=0)
    env.step(np.zeros(15))
    assert env.unwrapped.sim.n_inner == 20


def test_reset_poses_far_away_rejected():
    env = ASVFormationEnv()
    env.reset(seed=0)
    before = snapshot(env.unwrapped.sim)
    eta = make_scenario("peng2020").initial_eta + [1e7, 0.0, 0.0]
    with pytest.raises(ValueError, match="eta"):
        env.reset(options={"eta": eta})
    assert_same(before, snapshot(env.unwrapped.sim))


def test_scenario_start_far_away_rejected():
    eta = make_scenario("peng2020").initial_eta + [1e7, 0.0, 0.0]
    with pytest.raises(ValueError, match="initial_eta|eta"):
        ASVFormationEnv(scenario_overrides={"initial_eta": eta})


@pytest.mark.parametrize("where", ["option", "scenario"])
def test_huge_reset_heading_rejected_or_harmless(where):
    eta = make_scenario("peng2020").initial_eta.copy()
    eta[:, 2] = 1e300
    try:
        if where == "option":
            env = ASVFormationEnv()
            env.reset(seed=0, options={"eta": eta})
        else:
            env = ASVFormationEnv(scenario_overrides={"initial_eta": eta})
            env.reset(seed=0)
    except ValueError as e:
        assert "eta" in str(e)
        return
    *_, info = env.step(np.zeros(15))
    assert not info["diverged"]


# ------------------------------------------------------------- tests added for mutation-test survivors


def test_path_term_is_the_relative_speed_error():
    """path term = -w_path min(|theta_dot - u_s| / u_s, 10), theta_dot over the agent step (u_s = 2 here)."""
    env = ASVFormationEnv()
    _, info = env.reset(seed=0)
    sc = env.unwrapped.scenario
    assert sc.u_s == 2.0
    th0 = info["theta"]
    for _ in range(5):
        _, _, _, _, info = env.step(np.full(15, 0.2))
        rel = min(abs((info["theta"] - th0) / 0.1 - sc.u_s) / sc.u_s, PATH_CAP)
        assert rel > 1e-3  # the leader is not at its nominal speed: the term is non-zero
        np.testing.assert_allclose(info["reward_terms"]["path"], -0.1 * rel, rtol=1e-9)
        th0 = info["theta"]


def _longest_incident_edge(eta, edges, n):
    out = np.zeros(n)
    for i, j in edges:
        d = math.hypot(*(eta[i, :2] - eta[j, :2]))
        out[i], out[j] = max(out[i], d), max(out[j], d)
    return out


def test_longest_edge_counts_graph_edges_only():
    """peng2020 starts with vessels 3 and 4 about 10 m apart but not linked: no edge figure or penalty from them."""
    env = ASVFormationEnv()
    _, info = env.reset(seed=0)
    sc = env.unwrapped.scenario
    ref = _longest_incident_edge(info["eta"], sc.edges, 5)
    np.testing.assert_allclose(info["longest_edge_each"], ref, rtol=1e-12)
    np.testing.assert_allclose(info["max_edge_step"], ref, rtol=1e-12)
    assert ref.max() < sc.radii.R_bar_m < np.linalg.norm(info["eta"][3, :2] - info["eta"][4, :2])
    _, _, _, _, info = env.step(np.zeros(15))
    assert np.all(info["max_edge_step"] >= _longest_incident_edge(info["eta"], sc.edges, 5) - 1e-12)
    np.testing.assert_array_equal(info["reward_terms"]["edge"], 0.0)


def test_residual_acts_on_the_clipped_reference_force():
    """tau = clip(clip(tau_ref) + residual_scale * action_scale * a): the residual keeps its authority under saturation."""
    env = ASVFormationEnv(scenario="peng2020-saturated", residual=True)
    env.reset(seed=0)
    lim, scale, rs = np.array([2.0, 2.0, 1.5]), np.array([2.0, 2.0, 1.5]), 0.5
    rng = np.random.default_rng(1)
    far = 0
    for _ in range(3):
        a = rng.uniform(-1, 1, (5, 3))
        env.step(a.reshape(-1))
        st = env.unwrapped.sim.state
        tau_ref, tau = st.tau_ref[0], st.tau[0]  # the last control instant's law output and applied force
        expected = np.clip(np.clip(tau_ref, -lim, lim) + rs * scale * a, -lim, lim)
        np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-12)
        far += int(np.sum((np.abs(tau_ref) > lim + rs * scale) & (np.sign(a) == -np.sign(tau_ref))))
    assert far > 0  # some residual pushes against a saturated law: the order of clip and sum matters there


def test_a_reset_with_a_larger_scenario_and_poses_of_the_current_fleet_is_refused_by_name():
    """Found by the property test under two workers: a 6-vessel scenario option with 5 poses made
    check_pose_feasible index an edge past the poses (IndexError) instead of refusing the reset."""
    env = ASVFormationEnv(scenario="peng2020")
    env.reset(seed=11)
    before = env.unwrapped.sim.state.eta.copy()
    big = make_scenario("random", seed=3, n_vessels=6)
    eta = env.unwrapped.scenario.initial_eta.copy()
    with pytest.raises(ValueError, match=r"initial poses must be \(6, 3\).*got shape \(5, 3\)"):
        env.reset(seed=1, options={"scenario": big, "eta": eta})
    np.testing.assert_array_equal(env.unwrapped.sim.state.eta, before)
    with pytest.raises(ValueError, match=r"must be \(6, 3\)"):
        big.check_pose_feasible(big.initial_eta[:, :2])
    big.check_pose_feasible(big.initial_eta)  # its own poses are feasible


def test_a_vector_reset_refused_for_one_fleet_changes_no_fleet_and_no_generator():
    """A pose feasible for fleet 0's drawn random scenario but not for fleet 1's: the reset used to reset
    fleet 0 (and reseed the step generator) before fleet 1's check raised."""
    from asv_envs.adapters.episodes import new_rng

    cfg = EnvConfig.from_kwargs(scenario="random")
    drawn = [cfg.draw_scenario(new_rng(s)) for s in range(2)]  # what reset(seed=0) draws for sub-envs 0 and 1
    eta = drawn[0].initial_eta
    drawn[0].check_pose_feasible(eta)
    with pytest.raises(ValueError):
        drawn[1].check_pose_feasible(eta)

    def run(reject):
        envs = gym.make_vec("ASVFormation-v0", num_envs=2, scenario="random", sensor_noise=(0.01, 0.005))
        envs.reset(seed=100)
        envs.step(np.zeros((2, 15)))
        before = (envs.unwrapped.sim.state.t.copy(), list(envs.unwrapped.sim.scenarios))
        if reject:
            with pytest.raises(ValueError, match="edge|apart|obstacle"):
                envs.reset(seed=0, options={"eta": eta})
            assert np.array_equal(envs.unwrapped.sim.state.t, before[0])
            assert all(a is b for a, b in zip(envs.unwrapped.sim.scenarios, before[1]))
        return [envs.step(np.zeros((2, 15)))[0] for _ in range(3)][-1]  # noisy: the step generator shows

    assert np.array_equal(run(False), run(True))


def test_observer_backstepping_refuses_bad_measurements_and_keeps_its_state():
    """A NaN pose used to poison the observer for good (every later action NaN), and a missing key raised KeyError."""
    from asv_envs.control import ObserverBackstepping

    env = gym.make("ASVFormation-v0", dt=0.005)
    obs, info = env.reset(seed=0)
    pi, ref = ObserverBackstepping(env.unwrapped), ObserverBackstepping(env.unwrapped)
    a0 = pi(obs, info)
    assert np.array_equal(a0, ref(obs, info))
    cs = pi.cs.copy()
    nan = {**info, "eta_meas": np.where(np.arange(15).reshape(5, 3) == 0, np.nan, info["eta_meas"])}
    for bad, err, match in ((nan, ValueError, "NaN"), ({k: v for k, v in info.items() if k != "t"}, ValueError, "'t'"),
                            ({**info, "eta_meas": info["eta_meas"][:4]}, ValueError, r"\(5, 3\)"),
                            ({**info, "theta": float("inf")}, ValueError, "theta"), ({}, ValueError, "eta_meas"),
                            ([], TypeError, "info")):
        with pytest.raises(err, match=match):
            pi(obs, bad)
        assert np.array_equal(pi.cs, cs)
    obs, *_, info = env.step(a0)
    assert np.array_equal(pi(obs, info), ref(obs, info))  # the refused calls changed nothing


def test_observer_backstepping_carries_on_in_pettingzoo_after_a_vessel_is_lost():
    """The lost agent's info is gone; the law reads the env's measurement of it, so the live agents' actions
    are the Gymnasium env's (which has every vessel's eta_meas in one info) step for step."""
    from asv_envs.control import ObserverBackstepping

    faults = [{"kind": "vessel_lost", "vessel": 1, "start": 0.02}]
    penv = asv_envs.parallel_env(dt=0.005, scenario="peng2020-saturated", faults=faults)
    genv = gym.make("ASVFormation-v0", dt=0.005, scenario="peng2020-saturated", faults=faults)
    pobs, pinfos = penv.reset(seed=0)
    gobs, ginfo = genv.reset(seed=0)
    pp, gp = ObserverBackstepping(penv), ObserverBackstepping(genv.unwrapped)
    for _ in range(20):
        pa, ga = pp(pobs, pinfos), gp(gobs, ginfo).reshape(5, 3)
        assert set(penv.agents) <= set(pa) == set(pobs)  # an action per observed agent
        for ag, act in pa.items():
            assert np.array_equal(act, ga[int(ag.split("_")[1])])
        pobs, _, _, _, pinfos = penv.step(pa)
        gobs, _, _, _, ginfo = genv.step(ga.reshape(-1))
    assert "asv_1" not in penv.agents


def test_an_ended_agents_action_is_ignored_unchecked():
    """After a vessel is lost its agent has ended: an action for it (even NaN) changes nothing and is not blamed;
    an unknown agent is still refused, naming every possible agent."""
    faults = [{"kind": "vessel_lost", "vessel": 2, "start": 0.0}]
    envs = [asv_envs.parallel_env(scenario="peng2020-saturated", faults=faults) for _ in range(2)]
    for e in envs:
        e.reset(seed=0)
        e.step({a: np.zeros(3) for a in e.agents})
    assert "asv_2" not in envs[0].agents
    live = {a: np.full(3, 0.5) for a in envs[0].agents}
    a_obs, a_rew, *_ = envs[0].step({**live, "asv_2": np.full(3, np.nan)})
    b_obs, b_rew, *_ = envs[1].step(live)
    assert a_rew == b_rew and all(np.array_equal(a_obs[k], b_obs[k]) for k in b_obs)
    with pytest.raises(ValueError, match=r"unknown agent\(s\) \['asv_9'\]; agents are \['asv_0'.*'asv_4'\]"):
        envs[0].step({**live, "asv_9": np.zeros(3)})


def _hand_policy(env_kwargs, env_id="ASVFormationGainScheduled-v0"):
    from asv_envs.adapters.policy_file import Policy

    meta = {"format_version": 2, "env_id": env_id, "env_kwargs": env_kwargs, "algo": None,
            "actor": {"activations": ["identity"], "squash": False}, "obs_norm": None}
    return Policy(meta, {"W0": np.zeros((3, 106)), "b0": np.zeros(3)})


@pytest.mark.parametrize("kw, match", [({"control_params": "x"}, "control_params must be an object"),
                                       ({"control_params": 0}, "control_params must be an object"),
                                       ({"control_params": [0.5]}, "control_params must be an object"),
                                       ({"dt": "x"}, "dt"), ({"no_such_keyword": 1}, "no_such_keyword"),
                                       ({"residual_mode": "nope"}, "residual_mode")])
def test_a_policy_files_env_keywords_are_checked_at_load(kw, match):
    """They used to load and fail only at make_env (or, for control_params 0, load as the paper's gains)."""
    from asv_envs.adapters.policy_file import PolicyFileError

    with pytest.raises(PolicyFileError, match=match):
        _hand_policy({"residual_mode": "gains", **kw})
    assert _hand_policy({"residual_mode": "gains", "dt": 0.1}).env_kwargs["dt"] == 0.1


def test_policy_predict_refuses_nan_and_non_numeric_observations():
    p = _hand_policy({"residual_mode": "gains"})
    assert np.array_equal(p.predict(np.zeros(106)), np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match="NaN"):
        p.predict(np.full(106, np.nan))
    with pytest.raises(TypeError, match="numeric"):
        p.predict(["1"] * 106)


@pytest.mark.parametrize("change, match", [({"clean": {"law": "garbage"}}, "law must be an object"),
                                           ({"clean": {"law": None}}, "law must be an object"),
                                           ({"version": True}, "version 1"),
                                           ({"gate_time": 1e308}, "gate_time")])
def test_a_switch_spec_with_a_bad_law_version_or_gate_is_refused(tmp_path, change, match):
    """A non-object law loaded as the paper's gains, version true as version 1, a huge gate as OverflowError."""
    import json

    from asv_envs.adapters.policy_file import PolicyFileError
    from asv_envs.rl import load_switched

    spec = {"format": "asv-envs-switched-gains", "version": 1, "threshold": 0.1, "rough": {"law": {"omega": 0.75}},
            "clean": {"law": {}}, **change}
    p = tmp_path / "x.switch.json"
    p.write_text(json.dumps(spec))
    with pytest.raises(PolicyFileError, match=match):
        load_switched(p)


@pytest.mark.parametrize("kw", [{"delay": 1e9}, {"jitter": 1e9}, {"period": 1e-9, "delay": 0.1}])
def test_a_comm_model_with_too_many_packets_in_flight_is_refused_by_name(kw):
    """The link buffer holds max_delay / period packets per link: 1e9 s of delay asked for 279 GiB."""
    from asv_envs.core.comm import MAX_IN_FLIGHT, Comm

    with pytest.raises(ValueError, match="packets in flight"):
        Comm(**kw)
    assert Comm(period=0.1, delay=0.1 * (MAX_IN_FLIGHT - 3)).capacity <= MAX_IN_FLIGHT


def _twin_first_step(seed):
    penv = asv_envs.parallel_env()
    penv.reset(seed=seed)
    return penv.step({a: np.zeros(3) for a in penv.agents})[0]["asv_0"]


def test_reset_options_that_are_not_a_dict_and_a_fault_kind_that_is_not_a_string_are_named():
    """They raised "dictionary update sequence element #0 ..." and "unhashable type: 'list'"."""
    from asv_envs.task.faults import validate_faults

    env = gym.make("ASVFormation-v0")
    env.reset(seed=0)
    t = env.unwrapped.sim.state.t.copy()
    with pytest.raises(TypeError, match="reset options must be a dict"):
        env.reset(options=["eta"])
    assert np.array_equal(env.unwrapped.sim.state.t, t)
    venv = gym.make_vec("ASVFormation-v0", num_envs=2)
    with pytest.raises(TypeError, match="reset options must be a dict"):
        venv.reset(seed=0, options=[("eta", None)])
    penv = asv_envs.parallel_env()  # PettingZoo too (it warned and went on)
    obs, _ = penv.reset(seed=0)
    with pytest.raises(TypeError, match="reset options must be a dict"):
        penv.reset(seed=1, options=[1])
    np.testing.assert_array_equal(penv.step({a: np.zeros(3) for a in penv.agents})[0]["asv_0"],
                                  _twin_first_step(0))
    with pytest.raises(ValueError, match="unknown kind"):
        validate_faults([{"kind": ["actuator"], "vessel": 0, "start": 1.0}], 5, [(0, 1)])


def test_a_0d_array_residual_scale_is_a_number():
    """np.array(0.5) has __len__ as an attribute but no length: it was refused as a bad vector."""
    assert EnvConfig(residual=True, residual_scale=np.array(0.25)).residual_scale == 0.25
    with pytest.raises(TypeError, match="residual_scale"):
        EnvConfig(residual=True, residual_scale="0.5")


@pytest.mark.parametrize("make", [lambda **k: ASVFormationEnv(**k), lambda **k: EnvConfig(**k)])
def test_a_residual_scale_without_a_residual_is_refused_not_ignored(make):
    """A pure-RL action is the force itself: a residual_scale there did nothing and was silently dropped. It is
    refused by name; without one the residual envs keep the default authority 0.5 (sim.residual_scale)."""
    for rs in (0.5, 0.3, (0.1, 0.2, 0.3)):
        with pytest.raises(ValueError, match="residual_scale.*only to residual=True"):
            make(residual_scale=rs)
    assert EnvConfig().residual_scale is None and EnvConfig().effective_residual_scale == 0.5
    # the default given is the default: equal configs, the same JSON, and replace() back to a pure env works
    given = EnvConfig(residual=True, residual_scale=(0.5, 0.5, 0.5))
    assert given == EnvConfig(residual=True) and "residual_scale" not in given.to_json()
    assert given.replace(residual=False) == EnvConfig()
    np.testing.assert_array_equal(EnvConfig(residual=True).build_sim().residual_scale, [0.5] * 3)
    np.testing.assert_array_equal(EnvConfig(residual=True, residual_scale=0.3).build_sim().residual_scale, [0.3] * 3)


def test_random_fault_draws_beyond_the_first_tables_rows_reset_every_fleet():
    """The fault table had the first draws' rows; a later fleet's larger draw was refused after earlier fleets
    were reset. It now grows (empty rows for the others), and each fleet keeps its own events."""
    envs = gym.make_vec("ASVFormation-v0", num_envs=3, scenario="random", fault_rate=0.05)
    envs.reset(seed=0)
    sim = envs.unwrapped.sim
    counts = [len(s.faults) for s in sim.scenarios]
    assert len(set(counts)) > 1 and sim._fault_rows >= max(counts)
    for b, n in enumerate(counts):
        assert (sim.net.table.kind[b] >= 0).sum() == n and (sim.net.table.kind[b, n:] == -1).all()
    envs.step(np.zeros((3, 15)))


def test_a_reset_refused_by_the_simulator_leaves_the_generator_as_it_was():
    """A scenario option the simulator refuses (6 vessels for a 5-vessel env) raised after the draw advanced
    np_random; prepare_fleet now asks the simulator first, inside its restore-on-error block."""
    env = gym.make("ASVFormation-v0", scenario="random")
    env.reset(seed=0)
    state = env.unwrapped.np_random.bit_generator.state
    from asv_envs.adapters.episodes import new_rng

    six = EnvConfig.from_kwargs(scenario="random", n_vessels=6).draw_scenario(new_rng(1))
    with pytest.raises(ValueError, match="6 vessels"):
        env.reset(options={"scenario": six})
    assert env.unwrapped.np_random.bit_generator.state == state


def test_review_round_17_env_messages_name_the_problem_and_change_nothing():
    """Found by a review: a ragged action, a text pose option, step before the first reset and a rendering
    FleetVecEnv each gave numpy's message, a wrong one, or nothing."""
    from asv_envs.adapters.episodes import EpisodeEndedError
    from asv_envs.vec_env import FleetVecEnv

    env = gym.make("ASVFormation-v0").unwrapped
    with pytest.raises(EpisodeEndedError, match=r"before reset\(\)"):
        env.step(np.zeros(15))
    env.reset(seed=0)
    twin = gym.make("ASVFormation-v0").unwrapped
    twin.reset(seed=0)
    with pytest.raises(ValueError, match="action must be an array of shape .* a sequence numpy cannot"):
        env.step([[0.0, 0.0, 0.0]] * 4 + [[0.0, 0.0]])
    with pytest.raises(ValueError, match=r"options\['eta'\] must be a finite real array of shape \(5, 3\)"):
        env.reset(seed=1, options={"eta": [["a"] * 3] * 5})
    np.testing.assert_array_equal(env.step(np.zeros(15))[0], twin.step(np.zeros(15))[0])  # neither call left a trace
    penv = asv_envs.parallel_env()
    with pytest.raises(EpisodeEndedError, match=r"before reset\(\)"):
        penv.step({})
    penv.reset(seed=0)
    penv.step({a: np.zeros(3) for a in penv.agents})
    with pytest.raises(ValueError, match="does not render"):
        FleetVecEnv(n_fleets=1, render_mode="rgb_array")


def test_closest_obstacle_is_at_the_current_poses_in_every_adapter():
    """It was the step's least clearance in the Gymnasium and vector envs and the current one in PettingZoo (0.33 m
    apart on this seed with dt = 1 s); now the current one everywhere, as closest_vessel, with the step's least in
    min_obstacle_clearance_step. Checked against a direct computation from the true poses."""
    env = gym.make("ASVFormation-v0", scenario="random", dt=1.0)
    env.reset(seed=4)
    info = env.step(np.zeros(env.action_space.shape))[-1]
    obst = env.unwrapped.scenario.obstacles
    eta = info["eta"]
    direct = min(math.hypot(x - ox, y - oy) - r for x, y, _ in eta for ox, oy, r in obst)
    assert info["closest_obstacle"] == pytest.approx(direct, abs=1e-9)
    assert info["min_obstacle_clearance_step"].min() < info["closest_obstacle"]  # (the step's least is another figure)
    venv = gym.make_vec("ASVFormation-v0", num_envs=1, vectorization_mode="vector_entry_point", scenario="random", dt=1.0)
    venv.reset(seed=4)
    vinfo = venv.step(np.zeros(venv.action_space.shape))[-1]  # (its pose noise is drawn otherwise: its own poses)
    vdirect = min(math.hypot(x - ox, y - oy) - r for x, y, _ in vinfo["eta"][0] for ox, oy, r in obst)
    assert vinfo["closest_obstacle"][0] == pytest.approx(vdirect, abs=1e-9)
    penv = asv_envs.parallel_env(scenario="random", dt=1.0)
    penv.reset(seed=4)
    pinfo = penv.step({a: np.zeros(3) for a in penv.agents})[-1]
    assert min(v["closest_obstacle"] for v in pinfo.values()) == pytest.approx(direct, abs=1e-9)


@pytest.mark.parametrize("kw", [{}, {"comm": {"period": 0.1}}])
def test_an_env_pickles_after_reset_and_its_copy_steps_as_it_does(kw):
    """pickle.dumps failed after the first step ("cannot pickle '_dynfunc._Closure'": the simulator's cache of
    compiled entry points); the copy drops the cache and continues bit for bit."""
    import pickle

    env = gym.make("ASVFormationResidual-v0", **kw)
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape)
    env.step(a)
    twin = pickle.loads(pickle.dumps(env))
    for _ in range(3):
        np.testing.assert_array_equal(env.step(a)[0], twin.step(a)[0])
    assert env.unwrapped.sim._entry  # the original keeps its cache


def test_the_config_copies_the_fault_events_and_overrides_it_was_given():
    """A caller's later edit of the dicts and lists it passed changes neither the validated config nor the next
    episode (the config kept references to them: fails without the copies in EnvConfig)."""
    fault = {"kind": "actuator", "vessel": 1, "start": 0.0, "effectiveness": [0.5, 0.5, 0.5]}
    env = gym.make("ASVFormation-v0", scenario="random", n_vessels=3, faults=[fault]).unwrapped
    before = env.config.to_json()
    fault["vessel"], fault["effectiveness"][0] = 99, 0.0
    assert env.config.to_json() == before
    env.reset(seed=1)  # vessel 99 would make every draw infeasible
    assert env.unwrapped.scenario.faults[0]["vessel"] == 1
    obstacles = [[5.0, 5.0, 0.5]]
    env = gym.make("ASVFormation-v0", scenario="peng2020", scenario_overrides={"obstacles": obstacles}).unwrapped
    before = env.config.to_json()
    obstacles[0][0] = 50.0
    assert env.config.to_json() == before and env.unwrapped.scenario.obstacles[0, 0] == 5.0
