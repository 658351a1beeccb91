"""The Gymnasium native vector env (`asv_envs.adapters.gym_vector_env`) against SyncVectorEnv of single envs.

Gymnasium ships no vector env checker (gymnasium.utils.env_checker checks single envs
only), so the checks here are Gymnasium's documented vector contract: batched spaces,
return types and dtypes, next-step autoreset, the info convention with "_key" masks,
seeding seed + k, render, close; and step-by-step equality with
SyncVectorEnv([gym.make(id)] * K) (Gymnasium's reference implementation of that contract)
compared by gymnasium.utils.env_checker.data_equivalence(exact=True).
"""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv
from gymnasium.vector.utils import batch_space

import asv_envs  # noqa: F401  (registers the ids)
from asv_envs.adapters.gym_vector_env import ASVFormationVectorEnv
from asv_envs.task.reward import REWARD_TERMS

IDS = ("ASVFormation-v0", "ASVFormationResidual-v0")
SHORT = {"scenario_overrides": {"duration": 1.0}}  # 10 agent steps per episode
K = 3


def make_pair(env_id, k=K, **kwargs):
    vec = gym.make_vec(env_id, num_envs=k, vectorization_mode="vector_entry_point", **kwargs)
    sync = gym.make_vec(env_id, num_envs=k, vectorization_mode="sync", **kwargs)
    assert isinstance(sync, SyncVectorEnv)
    return vec, sync


def assert_same(a, b, what):
    assert data_equivalence(a, b, exact=True), what


def assert_same_step(out_v, out_s, step):
    names = ("observations", "rewards", "terminations", "truncations", "infos")
    for name, x, y in zip(names, out_v, out_s):
        assert_same(x, y, f"{name} differ at step {step}")


def actions(env, n, seed=7):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, (n, *env.action_space.shape)).astype(np.float32)


# ---------------------------------------------------------------------------------- construction


@pytest.mark.parametrize("env_id", IDS)
def test_make_vec_builds_the_native_vector_env_with_batched_spaces(env_id):
    venv = gym.make_vec(env_id, num_envs=4, vectorization_mode="vector_entry_point")
    default = gym.make_vec(env_id, num_envs=2)  # the vector entry point is the default mode for these ids
    single = gym.make(env_id)
    for e in (venv, default):
        assert isinstance(e, ASVFormationVectorEnv) and isinstance(e, VectorEnv)
        assert e.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert venv.num_envs == 4 and venv.spec.id == env_id
    assert venv.single_observation_space == single.observation_space
    assert venv.single_action_space == single.action_space
    assert venv.observation_space == batch_space(single.observation_space, 4)
    assert venv.action_space == batch_space(single.action_space, 4)
    n, d = single.unwrapped.n_vessels, single.unwrapped.obs_dim
    assert venv.observation_space.shape == (4, n * d) and venv.action_space.shape == (4, 3 * n)
    assert (d == 100) == (env_id == "ASVFormationResidual-v0")
    assert venv.metadata is not ASVFormationVectorEnv.metadata  # an own dict per env
    obs, infos = venv.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (4, n * d) and venv.observation_space.contains(obs)
    assert isinstance(infos, dict)
    obs, rew, term, trunc, infos = venv.step(venv.action_space.sample())
    assert venv.observation_space.contains(obs)
    assert rew.shape == (4,) and rew.dtype == np.float64
    assert term.shape == trunc.shape == (4,) and term.dtype == trunc.dtype == np.bool_
    assert infos["eta"].shape == (4, n, 3) and infos["_eta"].dtype == np.bool_ and infos["_eta"].all()
    assert infos["reward_terms"]["formation"].shape == (4, n) and infos["reward_terms"]["_formation"].all()
    venv.close()
    assert venv.closed
    venv.close()  # twice is fine


def test_the_reward_is_the_mean_over_the_vessels_of_the_summed_terms():
    venv = gym.make_vec("ASVFormation-v0", num_envs=2, scenario="random", n_vessels=7)
    venv.reset(seed=1)
    _, rew, _, _, infos = venv.step(actions(venv, 1)[0])
    terms = infos["reward_terms"]
    per_vessel = sum(terms[k] for k in REWARD_TERMS)
    assert per_vessel.shape == (2, 7)
    np.testing.assert_allclose(rew, per_vessel.mean(axis=1), rtol=1e-12, atol=1e-12)
    assert not np.allclose(rew, per_vessel.sum(axis=1))


# ---------------------------------------------------------------------------------- equality with SyncVectorEnv


@pytest.mark.parametrize("env_id", IDS)
def test_sub_env_k_is_the_single_env_seeded_seed_plus_k_bit_for_bit(env_id):
    venv = gym.make_vec(env_id, num_envs=K)
    obs, _ = venv.reset(seed=40)
    zero = np.zeros(venv.action_space.shape, np.float32)
    steps = [venv.step(zero)[0] for _ in range(3)]
    for k in range(K):
        env = gym.make(env_id)
        o, _ = env.reset(seed=40 + k)
        assert np.array_equal(o, obs[k])
        for s in range(3):
            o = env.step(np.zeros(env.action_space.shape, np.float32))[0]
            assert o.dtype == steps[s].dtype and np.array_equal(o, steps[s][k]), (k, s)


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("kwargs", [SHORT, {**SHORT, "scenario": "random", "n_vessels": 4, "sensor_noise": (0.0, 0.0),
                                            "disturbance": "sinusoid"}], ids=["peng2020", "random"])
def test_equal_to_sync_vector_env_step_by_step_over_episode_ends(env_id, kwargs):
    """Two episode ends of every sub-env (next-step autoreset, random redraws from each sub-env's generator)."""
    vec, sync = make_pair(env_id, **kwargs)
    assert_same(vec.reset(seed=11), sync.reset(seed=11), "reset")
    acts = actions(vec, 24)
    ends = 0
    for s, a in enumerate(acts):
        out_v, out_s = vec.step(a), sync.step(a)
        assert_same_step(out_v, out_s, s)
        ends += int(out_v[3].sum())
        if s in (9, 20):  # duration 1.0 s = 10 steps: truncated at steps 9 and 20 (step 10 is the autoreset)
            assert out_v[3].all() and not out_v[2].any()
        if s in (10, 21):  # the autoreset step: reset observation, reward 0, no end, reset info (t = 0)
            assert not out_v[3].any() and np.all(out_v[1] == 0.0) and np.all(out_v[4]["t"] == 0.0)
    assert ends == 2 * K
    if kwargs.get("scenario") == "random":  # the redraws really gave new scenarios
        starts = {sc.initial_eta.tobytes() for sc in vec.unwrapped.sim.scenarios}
        assert len(starts) == K
    vec.close()
    sync.close()


def _collision_options(single):
    """Reset poses where vessels 0 and 1 close at 3 m/s from 1.05 m apart (collision radius 1 m)."""
    sc = single.unwrapped.scenario
    eta = sc.initial_eta.copy()
    eta[1] = (eta[0, 0] - 1.05, eta[0, 1], 0.0)
    nu = np.zeros_like(eta)
    nu[0, 0], nu[1, 0] = -1.5, 1.5
    return {"eta": eta, "nu": nu}


@pytest.mark.parametrize("env_id", IDS)
def test_masked_reset_termination_and_staggered_ends_equal_sync(env_id):
    vec, sync = make_pair(env_id, **SHORT)
    assert_same(vec.reset(seed=3), sync.reset(seed=3), "reset")
    acts = actions(vec, 16, seed=2)
    for s in range(4):
        assert_same_step(vec.step(acts[s]), sync.step(acts[s]), s)
    # restart sub-env 1 alone with a collision course: it terminates, the others truncate later
    opts = {"reset_mask": np.array([False, True, False]), **_collision_options(gym.make(env_id, **SHORT))}
    out_v = vec.reset(seed=[None, 90, None], options=dict(opts))
    out_s = sync.reset(seed=[None, 90, None], options=dict(opts))
    assert_same(out_v, out_s, "masked reset")
    info = out_v[1]
    assert info["_t"].tolist() == [False, True, False] and info["reward_terms"]["_formation"].tolist() == [False, True, False]
    terminated = False
    for s in range(4, 16):
        out_v, out_s = vec.step(acts[s]), sync.step(acts[s])
        assert_same_step(out_v, out_s, s)
        if out_v[2][1]:
            terminated = True
            assert not out_v[3][1] and infos_collision(out_v[4], 1)
    assert terminated


def infos_collision(infos, k):
    """A collision (pure RL), or the state diverged (the residual's reference law pushes apart without limits)."""
    rt = infos["reward_terms"]
    if infos["diverged"][k]:
        return rt["divergence"][k].min() < 0.0
    return rt["collision"][k].min() < 0.0 and infos["min_pair_step"][k].min() < 1.0


@pytest.mark.parametrize("limit", ["max_episode_steps", "max_cycles"])
def test_step_limits_equal_sync(limit):
    vec, sync = make_pair("ASVFormation-v0", **{limit: 4})
    assert_same(vec.reset(seed=5), sync.reset(seed=5), "reset")
    for s, a in enumerate(actions(vec, 11)):
        out_v, out_s = vec.step(a)[:4], sync.step(a)[:4]
        assert_same(out_v, out_s, f"step {s}")
        assert out_v[3].all() == (s % 5 == 3)


def test_with_sensor_noise_resets_match_but_steps_share_one_generator():
    """Documented difference: reset noise comes from each sub-env's generator, step noise from one shared one."""
    vec, sync = make_pair("ASVFormation-v0", sensor_noise=(0.05, 0.01))
    assert_same(vec.reset(seed=8), sync.reset(seed=8), "reset")
    zero = np.zeros(vec.action_space.shape, np.float32)
    out_v, out_s = vec.step(zero), sync.step(zero)
    assert not np.array_equal(out_v[4]["eta_meas"], out_s[4]["eta_meas"])
    assert np.array_equal(out_v[4]["eta"], out_s[4]["eta"])  # pure RL, zero actions: the plant ignores measurements


# ---------------------------------------------------------------------------------- render, seeding, errors


def test_render_gives_every_sub_env_frame_equal_to_the_single_env():
    vec, sync = make_pair("ASVFormation-v0", k=2, render_mode="rgb_array")
    vec.reset(seed=0)
    sync.reset(seed=0)
    a = actions(vec, 2)
    for x in a:
        vec.step(x)
        sync.step(x)
    frames, ref = vec.render(), sync.render()
    assert isinstance(frames, tuple) and len(frames) == 2
    assert frames[0].dtype == np.uint8 and frames[0].ndim == 3 and frames[0].shape[2] == 3
    assert np.array_equal(frames[0], ref[0]) and np.array_equal(frames[1], ref[1])
    assert np.array_equal(vec.unwrapped.render_fleet(1), ref[1])
    vec.close()
    sync.close()
    with pytest.raises(ValueError, match="render_mode"):
        ASVFormationVectorEnv(num_envs=2, render_mode="human")


def test_seed_none_continues_each_generator_and_seeds_repeat():
    venv = ASVFormationVectorEnv(num_envs=2, scenario="random")
    a, _ = venv.reset(seed=4)
    b, _ = venv.reset()  # continues: new draws
    c, _ = venv.reset(seed=4)
    assert np.array_equal(a, c) and not np.array_equal(a, b)
    assert not np.array_equal(a[0], a[1])  # seeds 4 and 5 draw different scenarios


def test_bad_arguments_raise_naming_them():
    venv = ASVFormationVectorEnv(num_envs=2)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 15), np.float32))
    with pytest.raises(ValueError, match="num_envs"):
        ASVFormationVectorEnv(num_envs=0)
    with pytest.raises(TypeError, match="unknown keyword"):
        ASVFormationVectorEnv(num_envs=2, n_vesels=3)
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.array([True, False])})  # the first reset must reset all
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.array([False, False])})
    with pytest.raises(ValueError, match="actions must have shape"):
        venv.step(np.zeros((2, 14), np.float32))
    with pytest.raises(TypeError, match="real numbers"):
        venv.step(np.full((2, 15), "a"))
    with pytest.raises(ValueError, match="NaN"):
        venv.step(np.full((2, 15), np.nan))
    with pytest.raises(ValueError, match="eta"):
        venv.reset(options={"eta": np.zeros((4, 3))})
    obs, *_ = venv.step(np.zeros((2, 5, 3)))  # (K, N, 3) is accepted too
    assert obs.shape == (2, venv.single_observation_space.shape[0])
