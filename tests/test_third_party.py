"""Every third-party checker over every env x its main kwargs (as PettingZoo's MPE2 tests do).

Checkers: Gymnasium check_env, SB3 check_env, PettingZoo parallel_api_test, parallel_seed_test,
state_test and max_cycles_test, TorchRL check_env_specs on the PettingZoo env (with and without
the global state) and on the Gymnasium env (with its infos). A checker whose library is missing
is skipped (the default venv has no torchrl). The TorchRL cases also compare the tensordicts
with the env they wrap, step by step, so a wrong agent order or a dropped info fails.
"""

import itertools
import pathlib
import types
import warnings

import gymnasium as gym
import numpy as np
import pytest

import asv_envs

ENV_IDS = {False: "ASVFormation-v0", True: "ASVFormationResidual-v0"}
SCENARIOS = ("peng2020", "random")
NOISY = {"sensor_noise": (0.01, 0.005), "disturbance": "gauss_markov"}  # so the seed test covers the step noise


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*ignoring unknown reset option.*")
        warnings.filterwarnings("ignore", message=".*render_mode='human' needs a display.*")
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        warnings.filterwarnings("ignore", category=UserWarning, module="torchrl")
        yield


def _aec(**kwargs):
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(asv_envs.parallel_env(**kwargs))


# ----------------------------------------------------------------------------- checkers

def gymnasium_check_env(residual, scenario):
    from gymnasium.utils.env_checker import check_env

    check_env(gym.make(ENV_IDS[residual], scenario=scenario).unwrapped)


def sb3_check_env(residual, scenario):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    check_env(gym.make(ENV_IDS[residual], scenario=scenario).unwrapped, warn=True)


def pettingzoo_parallel_api_test(residual, scenario):
    from pettingzoo.test import parallel_api_test

    parallel_api_test(asv_envs.parallel_env(residual=residual, scenario=scenario), num_cycles=1000)


def pettingzoo_seed_test(residual, scenario):
    from pettingzoo.test import parallel_seed_test

    parallel_seed_test(lambda: asv_envs.parallel_env(residual=residual, scenario=scenario, **NOISY), num_cycles=200)


def pettingzoo_state_test(residual, scenario):
    from pettingzoo.test import state_test

    kw = {"residual": residual, "scenario": scenario}
    state_test(_aec(**kw), asv_envs.parallel_env(**kw), num_cycles=10)
    env = asv_envs.parallel_env(**kw)  # the state is the agents' observations, concatenated in agent order
    obs, _ = env.reset(seed=1)
    for _ in range(3):
        np.testing.assert_array_equal(env.state(), np.concatenate([obs[a] for a in env.possible_agents]))
        assert env.state_space.shape == env.state().shape
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})


def pettingzoo_max_cycles_test(residual, scenario):
    from pettingzoo.test import max_cycles_test

    kw = {"residual": residual, "scenario": scenario}
    max_cycles_test(types.SimpleNamespace(parallel_env=lambda max_cycles: asv_envs.parallel_env(max_cycles=max_cycles, **kw),
                                          env=lambda max_cycles: _aec(max_cycles=max_cycles, **kw)))


def _zero_policy(key, shape):
    import torch

    def policy(td):
        td.set(key, torch.zeros(shape))
        return td

    return policy


def _torchrl_pettingzoo(residual, scenario, return_state):
    pytest.importorskip("torchrl")
    from torchrl.envs.utils import check_env_specs

    from asv_envs.adapters.torchrl_env import GROUP, pettingzoo_env

    env = pettingzoo_env(return_state=return_state, seed=0, residual=residual, scenario=scenario)
    check_env_specs(env, seed=0)
    ref = asv_envs.parallel_env(residual=residual, scenario=scenario)
    n = ref.n_vessels
    assert env.group_map == {GROUP: ref.possible_agents}
    td = env.rollout(4, policy=_zero_policy((GROUP, "action"), (n, 3)), auto_reset=False,
                     tensordict=env.reset(seed=5))
    obs, infos = ref.reset(seed=5)
    zero = {a: np.zeros(3, np.float32) for a in ref.possible_agents}
    for k in range(4):
        step = td[k]
        np.testing.assert_array_equal(step[GROUP, "observation"].numpy(), np.stack([obs[a] for a in ref.possible_agents]))
        info_td = step[GROUP, "info"]
        assert set(info_td.keys()) == set(infos["asv_0"])  # every info key, numeric, from reset on
        if return_state:
            np.testing.assert_array_equal(step["state"].numpy(), ref.state())
        obs, rew, term, trunc, infos = ref.step(zero)
        nxt = step["next"]
        np.testing.assert_allclose(nxt[GROUP, "reward"].numpy()[:, 0], [rew[a] for a in ref.possible_agents], rtol=1e-6)
        for key in ("formation_error", "reward_formation", "closest_vessel", "t"):
            np.testing.assert_allclose(nxt[GROUP, "info", key].numpy(), [infos[a][key] for a in ref.possible_agents],
                                       rtol=1e-6, err_msg=key)
        assert bool(nxt["done"]) == (any(term.values()) or any(trunc.values()))


def torchrl_pettingzoo(residual, scenario):
    _torchrl_pettingzoo(residual, scenario, return_state=False)


def torchrl_pettingzoo_state(residual, scenario):
    _torchrl_pettingzoo(residual, scenario, return_state=True)


def torchrl_gym(residual, scenario):
    pytest.importorskip("torchrl")
    from torchrl.envs.utils import check_env_specs

    from asv_envs.adapters.torchrl_env import gym_env

    env = gym_env(ENV_IDS[residual], seed=0, scenario=scenario)
    check_env_specs(env, seed=0)
    ref = gym.make(ENV_IDS[residual], scenario=scenario)
    n = ref.unwrapped.n_vessels
    td = env.rollout(4, policy=_zero_policy("action", (3 * n,)), auto_reset=False, tensordict=env.reset(seed=5))
    obs, info = ref.reset(seed=5)
    for k in range(4):
        step = td[k]
        np.testing.assert_array_equal(step["observation"].numpy(), obs)
        np.testing.assert_allclose(step["closest_vessel"].numpy(), info["closest_vessel"], rtol=1e-6)
        obs, rew, _, _, info = ref.step(np.zeros(3 * n, np.float32))
        nxt = step["next"]
        np.testing.assert_allclose(float(nxt["reward"]), rew, rtol=1e-6)
        np.testing.assert_allclose(nxt["eta"].numpy(), info["eta"], rtol=1e-6)
        for term_name, value in info["reward_terms"].items():
            if term_name != "formation_error":
                np.testing.assert_allclose(nxt[f"reward_{term_name}"].numpy(), value, rtol=1e-6, err_msg=term_name)
        np.testing.assert_allclose(nxt["formation_error"].numpy(), info["formation_error"], rtol=1e-6)


CHECKERS = [gymnasium_check_env, sb3_check_env, pettingzoo_parallel_api_test, pettingzoo_seed_test,
            pettingzoo_state_test, pettingzoo_max_cycles_test, torchrl_pettingzoo, torchrl_pettingzoo_state,
            torchrl_gym]
CASES = list(itertools.product(CHECKERS, (False, True), SCENARIOS))


@pytest.mark.parametrize("checker, residual, scenario", CASES,
                         ids=[f"{c.__name__}-{'residual' if r else 'pure'}-{s}" for c, r, s in CASES])
def test_third_party_checker(checker, residual, scenario):
    checker(residual, scenario)


# ----------------------------------------------------------------------------- the BenchMARL task

def test_benchmarl_task_specs_and_config():
    pytest.importorskip("benchmarl")
    from torchrl.envs.utils import check_env_specs

    from asv_envs.adapters.benchmarl_task import DEFAULT_INFO_KEYS, AsvTask

    task = AsvTask.RANDOM_FORMATION_RESIDUAL.get_task(config={"scenario": "random", "residual": True, "max_cycles": 30,
                                                              "n_vessels": 3})
    make = task.get_env_fun(num_envs=2, continuous_actions=True, seed=4, device="cpu")
    env0, env1 = make(), make()
    assert (env0.seed, env1.seed) == (4, 5)  # copy k of one get_env_fun is seeded seed + k
    check_env_specs(env0, seed=0)
    assert task.group_map(env0) == {"asv": ["asv_0", "asv_1", "asv_2"]}
    assert task.max_steps(env0) == 30
    assert task.observation_spec(env0)["asv", "observation"].shape == (3, 100)  # residual observation, 3 vessels
    assert task.state_spec(env0)["state"].shape == (300,)
    assert list(task.info_spec(env0)["asv", "info"].keys()) == list(DEFAULT_INFO_KEYS)
    assert task.action_spec(env0)["asv", "action"].shape == (3, 3)
    # copy 0 is the env reset with seed 4
    ref = asv_envs.parallel_env(scenario="random", residual=True, n_vessels=3)
    ref.reset(seed=4)
    np.testing.assert_array_equal(env0.reset(seed=4)["state"].numpy(), ref.state())
    # episodes are truncated at max_cycles
    td = env1.rollout(100, break_when_any_done=True)
    assert td.batch_size[0] <= 30 and bool(td[-1]["next", "done"])
    from_yaml = AsvTask.FORMATION_RESIDUAL.get_from_yaml(pathlib.Path(__file__).parents[1] / "training" / "benchmarl_task.yaml")
    assert from_yaml.config["scenario"] == "peng2020-saturated" and from_yaml.config["info_keys"] == list(DEFAULT_INFO_KEYS)
    assert from_yaml.max_steps(None) == 500
    with pytest.raises(TypeError, match="bogus"):
        AsvTask.FORMATION.get_task(config={"bogus": 1})
    with pytest.raises(ValueError, match="max_cycles"):
        AsvTask.FORMATION.get_task(config={"max_cycles": 0})
    with pytest.raises(ValueError, match="continuous"):
        task.get_env_fun(num_envs=1, continuous_actions=False, seed=0, device="cpu")


@pytest.mark.parametrize("algo", ["mappo", "ippo", "masac"])
def test_benchmarl_trains_a_few_frames(algo, tmp_path):
    pytest.importorskip("benchmarl")
    import json
    import sys

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "training"))
    try:
        import train_benchmarl
    finally:
        sys.path.pop(0)
    summary = train_benchmarl.main(["--algo", algo, "--frames", "200", "--frames-per-batch", "100", "--n-envs", "2",
                                    "--max-cycles", "40", "--minibatch-size", "50", "--epochs", "1", "--sac-steps", "2",
                                    "--sac-batch", "32", "--hidden", "16", "--out", str(tmp_path)])
    assert summary["frames"] == 200 and [i["frames"] for i in summary["iterations"]] == [100, 200]
    # 2 envs x 50 steps per batch, episodes of 40 steps: each batch ends at least 2 episodes
    assert all(i["episodes_ended"] >= 2 for i in summary["iterations"])
    ev = summary["evaluations"][0]["episodes"][0]
    assert ev["length"] == 40 and np.isfinite(ev["return_per_vessel"])
    assert json.loads((tmp_path / "summary.json").read_text())["algo"] == algo
