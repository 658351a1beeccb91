"""Large fleets through the public interfaces: PettingZoo checkers with 64 agents, legible rendering of 128."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import asv_envs
from asv_envs.tools import render as R

N_BIG = 64


@pytest.mark.parametrize("residual", [False, True])
def test_pettingzoo_api_and_seed_tests_with_64_agents(residual):
    kw = dict(scenario="random", n_vessels=N_BIG, sensor_noise=(0.01, 0.005), residual=residual)
    env = asv_envs.parallel_env(**kw)
    assert len(env.possible_agents) == N_BIG
    obs, _ = env.reset(seed=0)
    dims = {o.shape for o in obs.values()}
    assert dims == {env.observation_space(env.possible_agents[0]).shape}  # one per-vessel size for every agent
    parallel_api_test(env, num_cycles=20)
    parallel_seed_test(lambda: asv_envs.parallel_env(**kw), num_cycles=10)


def test_large_fleet_frames_keep_hulls_apart():
    import gymnasium as gym

    env = gym.make("ASVFormationResidual-v0", scenario="random", n_vessels=128, render_mode="rgb_array",
                   disable_env_checker=True)
    env.reset(seed=3)
    for _ in range(50):
        env.step(np.zeros(env.action_space.shape))
    frame = env.render()
    assert frame.shape == (640, 640, 3) and frame.std() > 5  # a drawn frame, not a blank one
    eta = env.unwrapped.sim.state.eta[0]
    # independent nearest-neighbour spacing (loop) against the renderer's
    nn = [min(np.hypot(*(eta[i, :2] - eta[j, :2])) for j in range(len(eta)) if j != i) for i in range(len(eta))]
    assert R._typical_spacing(eta) == pytest.approx(float(np.median(nn)), rel=1e-12)
    assert env.unwrapped.task._renderer._labels == []  # no ship numbers above MAX_LABELLED vessels
    env.close()
