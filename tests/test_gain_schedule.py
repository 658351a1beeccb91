"""The gain-scheduling residual mode: actions are factors on the law's omega, K1 and K2.

Checked against independent runs: a constant action must equal the force-residual env with
zero action whose ControlParams carry the scaled gains, and a zero action the law itself.
"""

import gymnasium as gym
import numpy as np
import pytest

import asv_envs  # noqa: F401  (registers the ids)
from asv_envs.config import EnvConfig
from asv_envs.control.params import ControlParams
from asv_envs.sim.fleet_sim import GAIN_RANGE, check_gain_range, gain_factors

NOISY = dict(scenario="peng2020-saturated", sensor_noise=(0.01, 0.005))


def _rollout(env_id, steps, action_fn, seed=3, **kw):
    env = gym.make(env_id, disable_env_checker=True, **kw)
    env.reset(seed=seed)
    sim = env.unwrapped.sim
    etas, taus = [], []
    for k in range(steps):
        env.step(action_fn(k, env.action_space.shape))
        etas.append(sim.state.eta[0].copy())
        taus.append(sim.state.tau[0].copy())
    env.close()
    return np.array(etas), np.array(taus)


def test_factors_are_geometric_and_one_at_zero():
    r = check_gain_range(None)
    a = np.array([[-1.0, 0.0, 1.0], [0.5, -0.5, 0.0]])
    f = gain_factors(a, r)
    lo, hi = np.array(GAIN_RANGE)[:, 0], np.array(GAIN_RANGE)[:, 1]
    assert f[0, 0] == lo[0] and f[0, 1] == 1.0 and f[0, 2] == hi[2]
    np.testing.assert_allclose(f[1], [np.sqrt(hi[0]), np.sqrt(lo[1]), 1.0], rtol=1e-15)
    grid = np.linspace(-1, 1, 41)[:, None] * np.ones(3)
    assert (np.diff(gain_factors(grid, r), axis=0) > 0).all()  # monotone in the action


def test_zero_action_is_the_reference_law():
    zero = lambda k, shape: np.zeros(shape)  # noqa: E731
    e_gain, t_gain = _rollout("ASVFormationGainScheduled-v0", 30, zero, **NOISY)
    e_force, t_force = _rollout("ASVFormationResidual-v0", 30, zero, **NOISY)
    np.testing.assert_array_equal(e_gain, e_force)
    np.testing.assert_array_equal(t_gain, t_force)


@pytest.mark.parametrize("a", [(-1.0, 0.3, 0.6), (0.4, -0.7, -1.0)])
def test_constant_action_equals_the_law_with_scaled_gains(a):
    """Each factor must reach its own gain: a swapped column (omega <-> K2, ...) fails here."""
    a = np.array(a)
    f = gain_factors(a, check_gain_range(None))
    base = ControlParams()
    scaled = ControlParams(omega=base.omega * f[0], K1=tuple(np.array(base.K1) * f[1]),
                           K2=tuple(np.array(base.K2) * f[2]))
    e_gain, t_gain = _rollout("ASVFormationGainScheduled-v0", 40, lambda k, s: np.broadcast_to(a, (5, 3)).ravel(), **NOISY)
    e_ref, t_ref = _rollout("ASVFormationResidual-v0", 40, lambda k, s: np.zeros(s), control_params=scaled, **NOISY)
    np.testing.assert_allclose(e_gain, e_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(t_gain, t_ref, rtol=0, atol=1e-9)
    e_base, _ = _rollout("ASVFormationResidual-v0", 40, lambda k, s: np.zeros(s), **NOISY)
    assert np.abs(e_gain - e_base).max() > 1e-3  # the schedule does move the fleet


def test_factors_are_per_vessel():
    """Vessel 2's factors change vessel 2's first force only (the law's vessels couple later through the poses)."""
    sim = EnvConfig.from_kwargs(residual=True, residual_mode="gains", **NOISY).build_sim(1)
    rng = np.random.default_rng(0)
    sim.reset(np.random.default_rng(1))
    a = np.zeros((1, 5, 3))
    sim.step(a, rng)
    tau_zero = sim.state.tau_ref[0].copy()
    sim.reset(np.random.default_rng(1))
    a[0, 2] = (0.0, 1.0, 1.0)  # K1, K2 of vessel 2
    sim.step(a, np.random.default_rng(0))
    assert np.abs(sim.state.tau_ref[0, 2] - tau_zero[2]).max() > 1e-6
    np.testing.assert_allclose(sim.state.gain_scale[0, 2], gain_factors(a[0, 2], sim.gain_range))
    assert (sim.state.gain_scale[0, [0, 1, 3, 4]] == 1.0).all()
    sim.reset(np.random.default_rng(1))
    assert (sim.state.gain_scale == 1.0).all()  # the reset restores the base gains


@pytest.mark.parametrize("kw, msg", [
    (dict(residual_mode="gains"), "needs residual=True"),
    (dict(residual=True, residual_mode="gain"), "residual_mode"),
    (dict(residual=True, residual_mode="gains", gain_range=((0.5, 2.0), (0.5, 2.0))), "gain_range"),
    (dict(residual=True, residual_mode="gains", gain_range=((1.5, 2.0), (0.5, 2.0), (0.5, 2.0))), "low <= 1"),
    (dict(residual=True, residual_mode="gains", gain_range=((0.0, 2.0), (0.5, 2.0), (0.5, 2.0))), "0 < low"),
    (dict(residual=True, residual_mode="gains", gain_range=(("0.5", "2"), (0.5, 2.0), (0.5, 2.0))), "pairs of numbers"),
    (dict(residual=True, residual_mode="gains", gain_range=((True, 2.0), (0.5, 2.0), (0.5, 2.0))), "pairs of numbers"),
    (dict(residual=True, gain_range=((0.5, 2.0), (0.5, 2.0), (0.5, 2.0))), "gain_range applies only"),
    (dict(residual=True, gain_filter=1.0), "gain_filter applies only"),
])
def test_bad_settings_are_named(kw, msg):
    with pytest.raises(ValueError, match=msg):
        EnvConfig.from_kwargs(**kw)


def test_config_round_trip_records_the_mode():
    cfg = EnvConfig.from_kwargs(residual=True, residual_mode="gains", gain_range=((0.1, 2), (0.5, 2), (0.1, 1.5)))
    j = cfg.to_json()
    assert j["residual_mode"] == "gains" and j["gain_range"] == [[0.1, 2.0], [0.5, 2.0], [0.1, 1.5]]
    back = EnvConfig.from_json(j)
    assert back.residual_mode == "gains" and back.gain_range == cfg.gain_range
    sim = back.build_sim(1)
    np.testing.assert_array_equal(sim.gain_range, np.array(cfg.gain_range))


def test_gain_filter_is_first_order_in_the_log_of_the_factors():
    """Independent recursion: log g_k = log g_{k-1} + (1 - exp(-dt/T)) (log f(a_k) - log g_{k-1}), g_0 = 1."""
    T, dt = 0.7, 0.1
    sim = EnvConfig.from_kwargs(residual=True, residual_mode="gains", gain_filter=T, **NOISY).build_sim(1)
    sim.reset(np.random.default_rng(1))
    rng = np.random.default_rng(5)
    acts = rng.uniform(-1, 1, (6, 5, 3))
    logg = np.zeros((5, 3))
    for a in acts:
        sim.step(a[None], np.random.default_rng(0))
        f = gain_factors(a, sim.gain_range)
        logg = logg + (1 - np.exp(-dt / T)) * (np.log(f) - logg)
        np.testing.assert_allclose(sim.state.gain_scale[0], np.exp(logg), rtol=1e-12)
    sim.reset(np.random.default_rng(1))
    for _ in range(3):
        sim.step(np.zeros((1, 5, 3)), np.random.default_rng(0))
    assert (sim.state.gain_scale == 1.0).all()  # a zero action stays exactly the law with the filter on
    with pytest.raises(ValueError, match="gain_filter applies only"):
        EnvConfig.from_kwargs(residual=True, gain_filter=1.0)


def test_gains_block_of_the_observation():
    """Applied tau / action scale and log(factor) / log 16, placed after the reference block and before links."""
    from asv_envs.task.observation import GAIN_LOG_SCALE, observation_layout

    sim = EnvConfig.from_kwargs(residual=True, residual_mode="gains", comm={"period": 0.1}, **NOISY).build_sim(1)
    lay = sim.obs_layout
    assert list(lay)[-2:] == ["gains", "links"] and lay["gains"][0] == lay["reference"][1]
    assert "gains" not in observation_layout(8, 4, residual=True)  # only in the gains mode
    obs = sim.reset(np.random.default_rng(1))
    c = lay["gains"][0]
    np.testing.assert_array_equal(obs[0, :, c + 3:c + 6], 0.0)  # factors 1 at reset
    a = np.random.default_rng(2).uniform(-1, 1, (1, 5, 3))
    obs = sim.step(a, np.random.default_rng(0))[0]
    np.testing.assert_allclose(obs[0, :, c:c + 3], sim.state.tau[0] / np.array([2.0, 2.0, 1.5]), rtol=1e-12)
    np.testing.assert_allclose(obs[0, :, c + 3:c + 6] * GAIN_LOG_SCALE, np.log(gain_factors(a[0], sim.gain_range)),
                               rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("kw", [dict(gain_range=((0.5, 2.0), (0.5, 2.0), (0.5, 2.0))), dict(gain_filter=1.0),
                                dict(still_gains=(0.7, 3.0, 1.0))])
def test_a_fleet_sim_built_directly_refuses_gains_settings_outside_the_gains_mode(kw):
    from asv_envs.sim.fleet_sim import FleetSim, SimSettings
    from asv_envs.task.presets import make_scenario

    with pytest.raises(ValueError, match=f"{next(iter(kw))} applies only to residual_mode='gains'"):
        FleetSim([make_scenario("peng2020")], SimSettings(residual=True, **kw))
    FleetSim([make_scenario("peng2020")], SimSettings(residual=True, residual_mode="gains", **kw))  # fine in it
