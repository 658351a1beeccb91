"""The actuator layer inside the simulator (env keywords `actuators`, `action_level`).

Every figure is recomputed outside the step kernel: the produced force from the reported
actuator state with the standalone forward model (`produced_tau`, itself checked against a
plain transcription of the paper's model in test_actuators.py), the lag and rate limits in
numpy, the normalised-action map from the limits, the observer's velocity update (eq. 16)
from the nominal mass matrix. Single control steps (dt = control_dt) make the velocity at
the actuation instant the one before the step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from asv_envs.config import EnvConfig
from asv_envs.control.law import G_OMEGA
from asv_envs.core import actuators as A
from asv_envs.core.dynamics import PRESETS as VESSELS
from asv_envs.core.state import ETA_HAT, NU_HAT, ZETA_HAT
from asv_envs.sim.fleet_sim import FleetSim, SimSettings
from asv_envs.task.presets import make_scenario

SC = make_scenario("peng2020-saturated")
P = A.PRESETS["cybership2"].vector()
DT = 0.005


def one_step_sim(**kw):
    sim = FleetSim([SC], SimSettings(dt=DT, control_dt=DT, **kw))
    sim.reset(np.random.default_rng(0))
    return sim


def lag_rate_ref(x, c, lo, hi, T, rate, dt):
    """Exact first-order lag towards the clipped command, then the rate limit (numpy)."""
    c = np.clip(c, lo, hi)
    xn = c + (x - c) * math.exp(-dt / T) if T > 0 else c
    return np.clip(x + np.clip(xn - x, -rate * dt, rate * dt), lo, hi)


def actuator_step_ref(x, c):
    cs = A.PRESETS["cybership2"]
    out = np.empty(5)
    out[:2] = lag_rate_ref(x[:2], c[:2], cs.n_min, cs.n_max, cs.T_shaft, cs.n_rate_max, DT)
    out[2] = lag_rate_ref(x[2], c[2], -cs.n3_max, cs.n3_max, cs.T_bow, cs.n3_rate_max, DT)
    out[3:] = lag_rate_ref(x[3:], c[3:], -cs.delta_max, cs.delta_max, cs.T_rudder, cs.delta_rate_max, DT)
    return out


def produced(x, nu):
    return np.array(A.produced_tau(np.ascontiguousarray(x), np.ascontiguousarray(nu), P))


def test_cybership2_zero_residual_runs_the_saturated_scenario_for_60_s():
    sim = FleetSim([SC], SimSettings(residual=True, actuators="cybership2"))
    rng = np.random.default_rng(1)
    sim.reset(rng)
    a = np.zeros((1, sim.N, 3))
    err = []
    for _ in range(600):
        sim.step(a, rng)
        assert not sim.state.diverged[0]
        err.append(np.max(sim.fleet_info(0)["formation_error"]))
    info = sim.fleet_info(0)
    assert info["t"] == pytest.approx(60.0)
    assert np.all(np.isfinite(info["eta"])) and np.all(np.isfinite(info["actuator_state"]))
    # the formation is kept: the last 10 s stay within the force box's steady error (about 1.4 m here)
    assert max(err[-100:]) < 2.0
    # what was not produced is reported exactly: tau_cmd - tau
    np.testing.assert_array_equal(info["tau_unproduced"], info["tau_cmd"] - info["tau"])
    # actuators stay inside their limits
    x = info["actuator_state"]
    assert np.all(x[:, :2] <= 33.1) and np.all(x[:, :2] >= -19.8) and np.all(np.abs(x[:, 2]) <= 100.0)
    assert np.all(np.abs(x[:, 3:]) <= math.radians(35.0) + 1e-15)


@pytest.mark.parametrize("residual", [True, False])
def test_produced_force_lag_rate_and_allocation_inputs(residual):
    """Per control step: commands = allocate(tau_cmd, nu the allocator may know, x), x follows the
    lag and rate limits, tau = forward model of the new x at the true nu (the plant's)."""
    sim = one_step_sim(residual=residual, actuators="cybership2")
    st = sim.state
    rng = np.random.default_rng(2)
    act_rng = np.random.default_rng(3)
    saw_rate_limit = False
    for k in range(300):
        x0, nu0, ctrl0 = st.act_x[0].copy(), st.nu[0].copy(), st.ctrl[0].copy()
        a = act_rng.uniform(-1, 1, (1, sim.N, 3)) if k % 50 < 25 else np.zeros((1, sim.N, 3))
        sim.step(a, rng)
        info = sim.fleet_info(0)
        for i in range(sim.N):
            nu_alloc = ctrl0[i, NU_HAT:NU_HAT + 3] if residual else nu0[i]  # nu_hat with the law, else the speed log
            cmd = np.empty(5)
            A.allocate(np.ascontiguousarray(info["tau_cmd"][i]), np.ascontiguousarray(nu_alloc), x0[i].copy(), P, cmd)
            np.testing.assert_allclose(info["actuator_commands"][i], cmd, rtol=0, atol=1e-12)
            x1 = actuator_step_ref(x0[i], cmd)
            np.testing.assert_allclose(info["actuator_state"][i], x1, rtol=0, atol=1e-12)
            # rate limits between control steps
            dx = np.abs(info["actuator_state"][i] - x0[i])
            assert np.all(dx[:2] <= 150.0 * DT + 1e-12) and dx[2] <= 300.0 * DT + 1e-12
            assert np.all(dx[3:] <= 1.0 * DT + 1e-12)
            saw_rate_limit |= bool(np.any(np.isclose(dx[3:], DT, rtol=0, atol=1e-12)))
            np.testing.assert_allclose(info["tau"][i], produced(info["actuator_state"][i], nu0[i]), rtol=0, atol=1e-12)
    assert saw_rate_limit  # the rudder rate limit was active at least once (so the bound above is tested)


def test_observer_is_fed_the_produced_force():
    """eq. (16): nu_hat+ = nu_hat + dt (-3 w^2 R^T (eta_hat - eta_m) + zeta_hat + M^-1 tau) with tau the
    produced force; with the commanded force it would differ (checked to be distinguishable)."""
    sim = one_step_sim(residual=True, actuators="cybership2")
    st = sim.state
    rng = np.random.default_rng(4)
    w = sim.law.gains[G_OMEGA]
    Minv = np.linalg.inv(VESSELS[SC.vessel].M)
    a = np.zeros((1, sim.N, 3))
    gap = 0.0
    for _ in range(40):
        ctrl0, eta_m0 = st.ctrl[0].copy(), st.eta_m[0].copy()
        sim.step(a, rng)
        for i in range(sim.N):
            psi = eta_m0[i, 2]
            R = np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]])
            e = ctrl0[i, ETA_HAT:ETA_HAT + 3] - eta_m0[i]
            e[2] = (e[2] + math.pi) % (2 * math.pi) - math.pi
            be = np.r_[R.T @ e[:2], e[2]]

            def nu_hat(tau):
                return ctrl0[i, NU_HAT:NU_HAT + 3] + DT * (-3 * w * w * be + ctrl0[i, ZETA_HAT:ZETA_HAT + 3] + Minv @ tau)

            np.testing.assert_allclose(st.ctrl[0, i, NU_HAT:NU_HAT + 3], nu_hat(st.tau[0, i]), rtol=0, atol=1e-12)
            gap = max(gap, np.max(np.abs(nu_hat(st.tau_cmd[0, i]) - nu_hat(st.tau[0, i]))))
    assert gap > 1e-6  # commanded and produced forces differ (shaft lag): the check above tells them apart


@pytest.mark.parametrize("residual", [False, True])
def test_underactuated_box_has_no_sway_force(residual):
    sim = one_step_sim(residual=residual, actuators="underactuated")
    rng = np.random.default_rng(5)
    act_rng = np.random.default_rng(6)
    assert sim.act_dim == 3
    for k in range(50):
        a = act_rng.uniform(-1, 1, (1, sim.N, 3))
        sim.step(a, rng)
        tau = sim.state.tau[0]
        assert np.all(tau[:, 1] == 0.0)
        lim, scale = sim.task.limits[0], sim.action_scale
        if residual:  # tau_ref is recomputed inside the step: the box holds; the pure mode is checked exactly
            assert np.all(np.abs(tau[:, [0, 2]]) <= lim[[0, 2]])
        else:
            np.testing.assert_array_equal(tau[:, [0, 2]], np.clip(a[0] * scale, -lim, lim)[:, [0, 2]])
        info = sim.fleet_info(0)
        np.testing.assert_array_equal(info["tau_unproduced"][:, [0, 2]], 0.0)
        np.testing.assert_array_equal(info["tau_unproduced"][:, 1], info["tau_cmd"][:, 1])


def test_actuator_level_actions_map_to_shaft_speeds_and_forward_model_forces():
    sim = one_step_sim(actuators="cybership2", action_level="actuator")
    assert sim.act_dim == 5
    st = sim.state
    rng = np.random.default_rng(7)
    act_rng = np.random.default_rng(8)
    for _ in range(60):
        a = act_rng.uniform(-1.2, 1.2, (1, sim.N, 5))
        x0, nu0 = st.act_x[0].copy(), st.nu[0].copy()
        sim.step(a, rng)
        ac = np.clip(a[0], -1, 1)
        expect = np.empty_like(ac)
        expect[:, :2] = np.where(ac[:, :2] >= 0, ac[:, :2] * 33.1, -ac[:, :2] * -19.8)  # asymmetric shaft limits
        expect[:, 2] = ac[:, 2] * 100.0
        expect[:, 3:] = ac[:, 3:] * math.radians(35.0)
        np.testing.assert_allclose(st.act_cmd[0], expect, rtol=0, atol=1e-12)
        for i in range(sim.N):
            np.testing.assert_allclose(st.act_x[0, i], actuator_step_ref(x0[i], expect[i]), rtol=0, atol=1e-12)
            np.testing.assert_allclose(st.tau[0, i], produced(st.act_x[0, i], nu0[i]), rtol=0, atol=1e-12)
            np.testing.assert_allclose(st.tau_cmd[0, i], produced(expect[i], nu0[i]), rtol=0, atol=1e-12)


def test_underactuated_cybership2_has_no_bow_thrust():
    sim = one_step_sim(actuators="cybership2-underactuated", action_level="actuator")
    rng = np.random.default_rng(9)
    sim.step(np.ones((1, sim.N, 5)), rng)
    assert np.all(sim.state.act_cmd[0, :, 2] == 0.0) and np.all(sim.state.act_x[0, :, 2] == 0.0)
    sim2 = one_step_sim(residual=True, actuators="cybership2-underactuated")
    for _ in range(20):
        sim2.step(np.zeros((1, sim2.N, 3)), rng)
        assert np.all(sim2.state.act_x[0, :, 2] == 0.0)


def test_zero_actuator_level_residual_is_the_law_through_the_allocation():
    """Residual on the allocated commands: a zero action gives the force-level residual env's commands
    (up to the round trip through the normalised units, whose last-bit differences the QP's
    active set amplifies to about 1e-8 over 400 control steps)."""
    f = FleetSim([SC], SimSettings(residual=True, actuators="cybership2"))
    g = FleetSim([SC], SimSettings(residual=True, actuators="cybership2", action_level="actuator"))
    f.reset(np.random.default_rng(0))
    g.reset(np.random.default_rng(0))
    for _ in range(20):
        f.step(np.zeros((1, f.N, 3)), np.random.default_rng(1))
        g.step(np.zeros((1, g.N, 5)), np.random.default_rng(1))
    np.testing.assert_allclose(g.state.act_cmd, f.state.act_cmd, rtol=0, atol=1e-6)
    np.testing.assert_allclose(g.state.eta, f.state.eta, rtol=0, atol=1e-6)
    # a nonzero residual moves the commands by residual_scale * a in normalised units (before the lag)
    g2 = one_step_sim(residual=True, actuators="cybership2", action_level="actuator", residual_scale=0.25)
    st = g2.state
    x0, ctrl0 = st.act_x[0].copy(), st.ctrl[0].copy()
    a = np.full((1, g2.N, 5), 0.4)
    g2.step(a, np.random.default_rng(1))
    for i in range(g2.N):
        base = np.empty(5)
        A.allocate(np.ascontiguousarray(st.tau_cmd[0, i]), ctrl0[i, NU_HAT:NU_HAT + 3].copy(), x0[i].copy(), P, base)
        nb = np.empty(5)
        A.commands_to_normalized(base, P, nb)
        want = np.empty(5)
        A.normalized_to_commands(np.clip(nb + 0.25 * 0.4, -1, 1), P, want)
        np.testing.assert_allclose(st.act_cmd[0, i], want, rtol=0, atol=1e-12)


def test_bad_keywords_raise_naming_them():
    with pytest.raises(ValueError, match="actuators"):
        EnvConfig(actuators="propellers")
    with pytest.raises(ValueError, match="actuators"):
        FleetSim([SC], SimSettings(actuators=3))
    with pytest.raises(ValueError, match="action_level"):
        EnvConfig(action_level="rpm")
    with pytest.raises(ValueError, match="action_level"):
        EnvConfig(actuators="force", action_level="actuator")
    with pytest.raises(ValueError, match="residual_scale"):
        EnvConfig(actuators="cybership2", action_level="actuator", residual=True, residual_scale=(0.5, 0.2, 0.5))
    sim = FleetSim([SC], SimSettings(actuators="cybership2", action_level="actuator"))
    with pytest.raises(ValueError, match=r"\(1, 5, 5\)"):
        sim.step(np.zeros((1, sim.N, 3)), np.random.default_rng(0))


def test_default_is_the_force_box_without_actuator_info():
    cfg = EnvConfig()
    assert cfg.actuators == "force" and cfg.action_level == "force" and "actuators" not in cfg.to_json()
    sim = cfg.build_sim()
    assert sim._cfg.act_params is None and sim.act_dim == 3
    sim.reset(np.random.default_rng(0))
    sim.step(np.full((1, sim.N, 3), 0.3), np.random.default_rng(0))
    info = sim.fleet_info(0)
    assert not {"tau_cmd", "tau_unproduced", "actuator_state", "actuator_commands"} & set(info)
    np.testing.assert_array_equal(sim.state.tau[0], np.full((sim.N, 3), 0.3) * sim.action_scale)
    cfg2 = EnvConfig.from_json(EnvConfig(actuators="cybership2", action_level="actuator").to_json())
    assert cfg2.actuators == "cybership2" and cfg2.action_level == "actuator" and cfg2.action_size == 5


def test_actuator_level_spaces_pass_the_api_checkers():
    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import parallel_api_test

    from asv_envs.adapters.gym_vector_env import ASVFormationVectorEnv
    from asv_envs.adapters.gymnasium_env import ASVFormationEnv
    from asv_envs.adapters.pettingzoo_env import ASVFormationParallelEnv
    from asv_envs.adapters.sb3_vec_env import FleetVecEnv

    kw = dict(scenario="peng2020-saturated", actuators="cybership2", action_level="actuator")
    env = ASVFormationEnv(**kw)
    assert env.action_space.shape == (5 * env.n_vessels,)
    check_env(env, skip_render_check=True)
    _, _, _, _, info = env.step(np.zeros((env.n_vessels, 5), np.float32))
    assert info["actuator_state"].shape == (env.n_vessels, 5)
    pz = ASVFormationParallelEnv(**kw, residual=True)
    assert pz.action_space("asv_0").shape == (5,)
    parallel_api_test(pz, num_cycles=10)
    obs, infos = pz.reset(seed=0)
    assert set(obs["asv_0"].shape) == {pz.obs_dim}
    _, _, _, _, infos = pz.step({a: np.zeros(5, np.float32) for a in pz.agents})
    assert infos["asv_1"]["actuator_commands"].shape == (5,)
    v = FleetVecEnv(n_fleets=2, **kw)
    assert v.action_space.shape == (5,)
    v.reset()
    o, r, d, _ = v.step(np.zeros((v.num_envs, 5), np.float32))
    assert o.shape == (v.num_envs, v.obs_dim) and np.all(np.isfinite(r))
    ve = ASVFormationVectorEnv(num_envs=2, **kw)
    assert ve.single_action_space.shape == (5 * ve.n_vessels,)
    ve.reset(seed=0)
    ve.step(ve.action_space.sample())
    # the underactuated box keeps the force layout (its sway entry is ignored)
    assert ASVFormationEnv(actuators="underactuated").action_space.shape == (3 * 5,)


def test_observations_hold_no_actuator_state():
    """The actuator layer changes no observation entry's meaning: same size, and the same first
    observation as the force box (the layer only acts from the first step on)."""
    f = FleetSim([SC], SimSettings(residual=True))
    g = FleetSim([SC], SimSettings(residual=True, actuators="cybership2", action_level="actuator"))
    assert f.obs_dim == g.obs_dim
    np.testing.assert_array_equal(f.reset(np.random.default_rng(0)), g.reset(np.random.default_rng(0)))


def test_actuator_figure_is_written_and_checks_shapes(tmp_path):
    from asv_envs.tools.plots import write_actuator_figure

    t = np.arange(50) * DT
    x = np.zeros((50, 5))
    x[:, 3] = np.minimum(t, 0.1)  # a rudder ramp at 1 rad/s
    out = write_actuator_figure(t, np.ones((50, 3)), np.zeros((50, 3)), x, x, tmp_path / "a.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="commands and state"):
        write_actuator_figure(t, np.ones((50, 3)), np.zeros((50, 3)), x[:, :3], x, tmp_path / "b.png")
