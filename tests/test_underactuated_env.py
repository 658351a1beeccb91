"""The underactuated env ids and the LOS law as the residual env's internal reference law.

`ASVFormationUnderactuatedResidual-v0` runs `asv_envs.control.los` inside the step kernel
(reference="los"): stage 1 `formation_target_rates` + `los_law` into tau_ref, stage 2 the force box with sway 0,
stage 3 `eso_update` with the applied tau. It is checked against an independent loop
outside the kernel: the pure underactuated env, single control steps (dt = control_dt),
driven by `formation_target_rates` + `los_law` + `eso_update` called from Python on the env's own measured poses,
theta and vartheta (theta_dot = u_s - vartheta, eq. 27), with its own observer array.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import asv_envs  # noqa: F401
from asv_envs.config import EnvConfig
from asv_envs.control.los import (LG_OMEGA, LOS_STATE_LEN, LOSParams, connectivity_scale_cap, eso_init, eso_update,
                                  formation_target_rates, los_law)
from asv_envs.core.state import NU_HAT, ZETA_HAT
from asv_envs.sim.fleet_sim import FleetSim, SimSettings
from asv_envs.task.observation import R_NU_HAT, R_TAU_REF, R_ZETA_HAT, RATE_SCALE
from asv_envs.task.presets import make_scenario

SC = make_scenario("peng2020-saturated")
DT = 0.005
LOS_KW = dict(residual=True, actuators="underactuated", reference="los")


def independent_los_run(n_steps, seed, noise=None, params=LOSParams()):
    """The pure underactuated env at dt = control_dt driven by the LOS kernels called from Python.

    Returns (eta (n, N, 3), tau (n, N, 3)) after each step."""
    sc = SC if noise is None else SC.replace(sensor=SC.sensor.__class__(position_noise=noise[0], heading_noise=noise[1]))
    sim = FleetSim([sc], SimSettings(dt=DT, control_dt=DT, actuators="underactuated"))
    rng = np.random.default_rng(seed)
    sim.reset(rng)
    st, tk = sim.state, sim.task
    gains = params.vector()
    pnom = sim.law.plant_nominal
    obs_state = np.zeros((sim.N, LOS_STATE_LEN))
    eso_init(st.eta_m[0], obs_state)
    lim = np.minimum(tk.limits[0], sim.action_scale)
    cap = connectivity_scale_cap(sc.formation.offsets, sc.adjacency, sc.radii.vector(), params.cap_frac)
    targets, tau = np.zeros((sim.N, 6)), np.zeros((sim.N, 3))
    etas, taus = [], []
    for _ in range(n_steps):
        eta_m = st.eta_m[0].copy()
        formation_target_rates(sc.path.vector(), float(st.theta[0]), float(tk.u_s[0] - st.vartheta[0]),
                               sc.formation.vector(), float(st.t[0]), np.ascontiguousarray(sc.formation.offsets), cap,
                               targets)
        los_law(eta_m, targets, sc.adjacency, sc.leader_weights, tk.obstacles[0], sc.radii.vector(), gains, pnom, lim,
                obs_state, tau)
        sim.step((tau / sim.action_scale)[None], rng)
        applied = st.tau[0].copy()
        eso_update(eta_m, applied, pnom, gains[LG_OMEGA], DT, obs_state)
        etas.append(st.eta[0].copy())
        taus.append(applied)
    return np.array(etas), np.array(taus), obs_state


def kernel_los_run(n_steps, seed, noise=None, params=None):
    sc = SC if noise is None else SC.replace(sensor=SC.sensor.__class__(position_noise=noise[0], heading_noise=noise[1]))
    sim = FleetSim([sc], SimSettings(dt=DT, control_dt=DT, los_params=params, **LOS_KW))
    rng = np.random.default_rng(seed)
    sim.reset(rng)
    etas, taus, refs = [], [], []
    zero = np.zeros((1, sim.N, 3))
    for _ in range(n_steps):
        refs.append(sim.obs[0].copy())  # the observation before the step: the law's output at this instant
        sim.step(zero, rng)
        etas.append(sim.state.eta[0].copy())
        taus.append(sim.state.tau[0].copy())
    return np.array(etas), np.array(taus), np.array(refs), sim


@pytest.mark.parametrize("noise", [None, (0.01, 0.005)])
def test_zero_residual_is_the_los_law_run_outside_the_kernel(noise):
    n = 1500  # 7.5 s of single control steps
    eta_k, tau_k, refs, sim = kernel_los_run(n, seed=3, noise=noise)
    eta_i, tau_i, obs_state = independent_los_run(n, seed=3, noise=noise)
    assert np.abs(tau_i).max() > 0.5  # the law acts (it saturates at the start)
    np.testing.assert_allclose(tau_k, tau_i, rtol=0, atol=1e-9)
    np.testing.assert_allclose(eta_k, eta_i, rtol=0, atol=1e-9)
    # the LOS observer is the controller state the observation shows (nu_hat, zeta_hat of eq. 16)
    np.testing.assert_allclose(sim.state.ctrl[0, :, :LOS_STATE_LEN], obs_state, rtol=0, atol=1e-9)
    # the residual observation's reference block: the LOS law's last tau_ref (= the tau applied in the step
    # before, with a zero residual and X, N within the limits) and the LOS observer's nu_hat, zeta_hat
    off = sim._lay.reference
    scale = sim.action_scale
    np.testing.assert_allclose(refs[1:, :, off + R_TAU_REF:off + R_TAU_REF + 3] * scale, tau_k[:-1], rtol=0, atol=1e-9)
    obs_now = sim.obs[0]
    np.testing.assert_allclose(obs_now[:, off + R_NU_HAT:off + R_NU_HAT + 3] * RATE_SCALE,
                               np.clip(obs_state[:, NU_HAT:NU_HAT + 3], -10 * RATE_SCALE, 10 * RATE_SCALE), atol=1e-6)
    np.testing.assert_allclose(obs_now[:, off + R_ZETA_HAT:off + R_ZETA_HAT + 3] * RATE_SCALE,
                               obs_state[:, ZETA_HAT:ZETA_HAT + 3], atol=1e-6)


def test_reset_observation_shows_the_los_law_first_output():
    sim = FleetSim([SC], SimSettings(**LOS_KW))
    sim.reset(np.random.default_rng(0))
    st, tk = sim.state, sim.task
    p = LOSParams()
    state = np.zeros((sim.N, LOS_STATE_LEN))
    eso_init(st.eta_m[0], state)
    tau, targets = np.zeros((sim.N, 3)), np.zeros((sim.N, 6))
    cap = connectivity_scale_cap(SC.formation.offsets, SC.adjacency, SC.radii.vector(), p.cap_frac)
    assert tk.scale_cap[0] == pytest.approx(cap) and cap == pytest.approx(5.5 / math.sqrt(2.0))
    formation_target_rates(SC.path.vector(), 0.0, float(SC.u_s), SC.formation.vector(), 0.0,
                           np.ascontiguousarray(SC.formation.offsets), cap, targets)
    los_law(st.eta_m[0], targets, SC.adjacency, SC.leader_weights, tk.obstacles[0], SC.radii.vector(), p.vector(),
            sim.law.plant_nominal, np.array([2.0, 2.0, 1.5]), state, tau)
    off = sim._lay.reference
    np.testing.assert_allclose(sim.obs[0, :, off + R_TAU_REF:off + R_TAU_REF + 3] * sim.action_scale, tau, atol=1e-12)
    assert np.all(tau[:, 1] == 0.0) and np.abs(tau).max() > 0.1
    # the observer was started at the measured pose (eso_init), the rest 0
    np.testing.assert_array_equal(st.ctrl[0, :, :LOS_STATE_LEN], state)


def test_los_params_reach_the_kernel():
    """A different observer bandwidth changes the trajectory exactly as the independent loop says."""
    p = LOSParams(omega=2.0, U_a=0.3)
    eta_k, tau_k, _, _ = kernel_los_run(400, seed=1, params=p)
    eta_i, tau_i, _ = independent_los_run(400, seed=1, params=p)
    eta_d, _, _ = independent_los_run(400, seed=1)
    np.testing.assert_allclose(eta_k, eta_i, rtol=0, atol=1e-9)
    assert np.abs(eta_d - eta_i).max() > 1e-4


def test_residual_zero_action_completes_the_saturated_scenario_safely():
    """250 s of peng2020-saturated (dt = 0.1 s): no collision, obstacle entry or broken edge; sway force 0."""
    env = gym.make("ASVFormationUnderactuatedResidual-v0", scenario="peng2020-saturated")
    obs, info = env.reset(seed=0)
    a = np.zeros(env.action_space.shape, np.float32)
    errs, times = [], []
    min_pair, max_edge, min_clear = math.inf, 0.0, math.inf
    while True:
        obs, r, term, trunc, info = env.step(a)
        assert np.all(info["tau"][:, 1] == 0.0)  # no sway force, every step
        assert np.all(info["tau_cmd"][:, 1] == 0.0)  # the LOS law asks for none either
        errs.append(info["formation_error"])
        times.append(info["t"])
        min_pair = min(min_pair, info["min_pair_step"].min())
        max_edge = max(max_edge, info["max_edge_step"].max())
        min_clear = min(min_clear, info["min_obstacle_clearance_step"].min())
        if term or trunc:
            break
    assert not term and trunc and info["t"] == pytest.approx(250.0)
    assert min_pair > 1.0  # R: no collision
    assert max_edge < 6.0  # R_bar_m: no broken edge
    assert min_clear > 0.0  # outside every obstacle
    errs, times = np.array(errs), np.array(times)
    rms20 = float(np.sqrt(np.mean(errs[times > 20.0] ** 2)))
    rms210 = float(np.sqrt(np.mean(errs[times > 210.0] ** 2)))
    print(f"LOS residual zero action, peng2020-saturated: RMS t>20 s {rms20:.3f} m, t>210 s {rms210:.3f} m, "
          f"closest pair {min_pair:.3f} m, longest edge {max_edge:.3f} m, clearance {min_clear:.3f} m")
    # measured 2.73 m and 4.25 m (docs/underactuated.md); far from the fully actuated law, but bounded
    assert 1.0 < rms20 < 3.5 and rms210 < 5.5


@pytest.mark.parametrize("env_id", ["ASVFormationUnderactuated-v0", "ASVFormationUnderactuatedResidual-v0"])
def test_env_ids_pass_the_gymnasium_checker(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    u = env.unwrapped
    assert u.sim.actuators == "underactuated"
    assert u.sim.reference == ("los" if env_id.endswith("Residual-v0") else "backstepping")
    assert u.sim.residual == env_id.endswith("Residual-v0")


def test_pure_underactuated_id_drops_the_sway_action():
    env = gym.make("ASVFormationUnderactuated-v0", scenario="peng2020-saturated")
    env.reset(seed=0)
    a = np.tile(np.array([0.5, 1.0, -0.25], np.float32), env.unwrapped.sim.N)
    _, _, _, _, info = env.step(a)
    np.testing.assert_allclose(info["tau"], np.tile([1.0, 0.0, -0.375], (env.unwrapped.sim.N, 1)), atol=1e-12)


def test_pettingzoo_env_takes_the_same_keywords_and_matches_gymnasium():
    penv = asv_envs.parallel_env(scenario="peng2020-saturated", **LOS_KW)
    obs, infos = penv.reset(seed=4)
    genv = gym.make("ASVFormationUnderactuatedResidual-v0", scenario="peng2020-saturated")
    gobs, ginfo = genv.reset(seed=4)
    assert penv.sim.reference == "los"
    for _ in range(30):
        obs, _, _, _, infos = penv.step({ag: np.zeros(3, np.float32) for ag in penv.agents})
        gobs, _, _, _, ginfo = genv.step(np.zeros(genv.action_space.shape, np.float32))
    eta = np.array([infos[ag]["eta"] for ag in penv.possible_agents])
    np.testing.assert_array_equal(eta, ginfo["eta"])


@pytest.mark.parametrize("kw, word", [
    (dict(reference="los"), "residual=True"),  # pure mode: no law runs inside
    (dict(reference="los", residual=True), "actuators"),  # fully actuated
    (dict(reference="los", residual=True, actuators="cybership2"), "actuators"),
    (dict(reference="los", residual=True, actuators="underactuated", residual_mode="gains"), "residual_mode"),
    (dict(reference="los", residual=True, actuators="underactuated", comm={"period": 0.1}), "comm"),
    (dict(reference="los", residual=True, actuators="underactuated",
          faults=[{"kind": "actuator", "vessel": 1, "start": 5.0, "effectiveness": [0.5, 0.5, 0.5]}]), "faults"),
    (dict(reference="pid", residual=True, actuators="underactuated"), "reference"),
    (dict(los_params={"U_a": 0.3}), "los_params"),  # gains of a law that does not run
    (dict(reference="los", residual=True, actuators="underactuated", los_params={"U_aa": 0.3}), "los_params"),
    (dict(reference="los", residual=True, actuators="underactuated", los_params={"omega": -1.0}), "omega"),
])
def test_bad_keyword_combinations_are_refused(kw, word):
    with pytest.raises(ValueError, match=word):
        EnvConfig.from_kwargs(**kw)
    with pytest.raises(ValueError, match="reference|los_params|omega"):
        EnvConfig.from_kwargs(**kw)
    fkw = {k: v for k, v in kw.items() if k not in ("comm", "faults")}
    if "comm" in kw or "faults" in kw:  # the simulator refuses scenarios with links too
        sc = SC.replace(**({"comm": EnvConfig.from_kwargs(comm=kw["comm"]).comm} if "comm" in kw else
                           {"faults": tuple(kw["faults"])}))
        with pytest.raises(ValueError, match="reference"):
            FleetSim([sc], SimSettings(**fkw))
    else:
        with pytest.raises(ValueError, match=word):
            FleetSim([SC], SimSettings(**fkw))


def test_a_refused_keyword_leaves_the_registered_ids_as_they_were():
    with pytest.raises(ValueError, match="reference"):
        gym.make("ASVFormationUnderactuatedResidual-v0", actuators="force")
    spec = gym.spec("ASVFormationUnderactuatedResidual-v0")
    assert spec.kwargs == LOS_KW
    assert gym.spec("ASVFormationResidual-v0").kwargs == {"residual": True}


def test_config_round_trip_and_default_path():
    cfg = EnvConfig.from_kwargs(los_params={"U_a": 0.3}, **LOS_KW)
    assert cfg.los_params == LOSParams(U_a=0.3)
    assert EnvConfig.from_json(cfg.to_json()) == cfg
    assert EnvConfig.from_kwargs(los_params=LOSParams(), **LOS_KW).to_json() == EnvConfig.from_kwargs(**LOS_KW).to_json()
    # the default: the paper's law, and the kernel compiled without the LOS stage (los_gains None)
    d = EnvConfig()
    assert d.reference == "backstepping" and "reference" not in d.to_json()
    sim = EnvConfig.from_kwargs(residual=True).build_sim()
    assert sim._cfg.los_gains is None
    sim_los = EnvConfig.from_kwargs(**LOS_KW).build_sim()
    np.testing.assert_array_equal(sim_los._cfg.los_gains, LOSParams().vector())


def test_explicit_backstepping_is_the_default_residual_env():
    a = FleetSim([SC], SimSettings(residual=True, actuators="underactuated"))
    b = FleetSim([SC], SimSettings(residual=True, actuators="underactuated", reference="backstepping"))
    for s in (a, b):
        s.reset(np.random.default_rng(2))
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    act = np.zeros((1, a.N, 3))
    for _ in range(50):
        a.step(act, rng_a)
        b.step(act, rng_b)
    np.testing.assert_array_equal(a.state.eta, b.state.eta)
    assert np.all(a.state.tau[0, :, 1] == 0.0)  # the paper's law on the underactuated case just loses sway


def test_the_los_residual_env_does_not_depend_on_the_agent_step():
    """The law runs at control_dt inside: without noise, agent steps of 0.1 s and 0.05 s give the same run."""
    runs = []
    for dt in (0.1, 0.05):
        sim = FleetSim([SC], SimSettings(dt=dt, **LOS_KW))
        rng = np.random.default_rng(0)
        sim.reset(rng)
        for _ in range(round(3.0 / dt)):
            sim.step(np.zeros((1, sim.N, 3)), rng)
        runs.append((sim.state.eta[0].copy(), sim.state.ctrl[0].copy(), float(sim.state.theta[0])))
    np.testing.assert_allclose(runs[0][0], runs[1][0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(runs[0][1], runs[1][1], rtol=0, atol=1e-9)
    assert runs[0][2] == pytest.approx(runs[1][2], abs=1e-12)
