"""The "sensor" observation block (sensor_obs=True): the own receiver's period and fix status, and the fix
status its graph neighbours send over the links."""

import gymnasium as gym
import numpy as np
import pytest

import asv_envs  # noqa: F401
from asv_envs.core.comm import Comm
from asv_envs.task.observation import observation_layout

DROPOUT = [{"kind": "sensor_dropout", "vessel": 1, "start": 1.0, "end": 2.0}]


def _run(steps, **kw):
    env = gym.make("ASVFormationGainScheduled-v0", scenario="peng2020-saturated", **kw)
    obs, _ = env.reset(seed=3)
    n = env.unwrapped.n_vessels
    out = [obs.reshape(n, -1)]
    for _ in range(steps):
        obs, *_ = env.step(np.zeros(env.action_space.shape))
        out.append(obs.reshape(n, -1))
    return env, np.array(out)


@pytest.mark.parametrize("kw, period", [({}, 0.005), ({"sensor_period": 0.1}, 0.1), ({"sensor_period": 0.2}, 0.2)])
def test_the_block_holds_the_receivers_period(kw, period):
    env, obs = _run(3, sensor_obs=True, **kw)
    lay = env.unwrapped.obs_layout
    assert list(lay)[-1] == "sensor" and lay["sensor"][1] == obs.shape[2]
    assert np.allclose(obs[:, :, lay["sensor"][0]], period, rtol=1e-6)  # float32 observations
    assert (obs[:, :, lay["sensor"][0] + 1] == 0.0).all()


def test_no_fix_is_1_exactly_while_the_vessel_is_in_dropout():
    env, obs = _run(30, sensor_obs=True, faults=DROPOUT)
    flag = obs[:, :, env.unwrapped.obs_layout["sensor"][0] + 1]  # (steps + 1, N) at t = 0, 0.1, ..., 3 s
    t = np.arange(31) * 0.1
    inside = (t >= 1.0 + 1e-9) & (t < 2.0 - 1e-9)
    assert (flag[inside, 1] == 1.0).all() and (flag[(t < 0.95) | (t > 2.05), 1] == 0.0).all()
    assert (flag[:, [0, 2, 3, 4]] == 0.0).all()


def test_the_block_leaves_the_rest_of_the_observation_and_the_dynamics_unchanged():
    for kw in ({}, {"faults": DROPOUT}):
        env_a, a = _run(40, sensor_obs=True, **kw)
        env_b, b = _run(40, **kw)
        assert np.array_equal(a[:, :, :b.shape[2]], b)
        assert np.array_equal(env_a.unwrapped.sim.state.eta, env_b.unwrapped.sim.state.eta)
        assert a.shape[2] == b.shape[2] + 3


def test_a_lost_vessels_block_is_zero():
    env, obs = _run(12, sensor_obs=True, faults=[{"kind": "vessel_lost", "vessel": 2, "start": 0.5}])
    c = env.unwrapped.obs_layout["sensor"][0]
    assert (obs[-1, 2, c:c + 3] == 0.0).all() and (obs[-1, 0, c] > 0)


def _heard(obs, env):
    return obs[:, :, env.unwrapped.obs_layout["sensor"][0] + 2]


def _adjacency():
    return np.asarray(gym.make("ASVFormation-v0", scenario="peng2020-saturated").unwrapped.sim.scenarios[0].adjacency)


@pytest.mark.parametrize("start, delay", [(1.0, 0.0), (1.0, 0.3), (0.0, 0.3)])
def test_neighbours_hear_the_no_fix_flag_after_the_links_delay(start, delay):
    """A dropout of the vessel with the most graph neighbours: exactly they hear it, a link delay later (from the
    reset's handshake when it starts at t = 0); non-neighbours never, whatever their links last held."""
    adj = _adjacency()
    v = int(np.argmax((adj != 0).sum(axis=0)))
    faults = [{"kind": "sensor_dropout", "vessel": v, "start": start, "end": start + 1.0}]
    env, obs = _run(30, sensor_obs=True, faults=faults, comm=Comm(period=0.1, delay=delay))
    heard = _heard(obs, env)
    t = np.arange(31) * 0.1
    on = start + (delay if start > 0 else 0.0)  # the handshake holds each vessel's status at t = 0
    inside = (t >= on + 0.05) & (t < start + 1.0 + delay - 0.05)
    outside = (t < on - 0.05) | (t > start + 1.0 + delay + 0.05)
    nbrs = [i for i in range(5) if i != v and adj[i, v] != 0]
    others = [i for i in range(5) if i not in nbrs]  # v itself among them: none of its neighbours lost a fix
    assert len(nbrs) >= 2 and (heard[np.ix_(inside, nbrs)] == 1.0).all() and (heard[np.ix_(outside, nbrs)] == 0.0).all()
    assert (heard[:, others] == 0.0).all()
    if start == 0.0:
        assert (heard[0, nbrs] == 1.0).all()


def test_the_flag_does_not_cross_a_link_that_is_down():
    adj = _adjacency()
    v = int(np.argmax((adj != 0).sum(axis=0)))
    k, *rest = [i for i in range(5) if i != v and adj[i, v] != 0]
    faults = [{"kind": "sensor_dropout", "vessel": v, "start": 1.0, "end": 2.0},
              {"kind": "link_down", "edge": [v, k], "start": 0.5, "end": 3.0}]
    env, obs = _run(30, sensor_obs=True, faults=faults)
    heard = _heard(obs, env)
    assert (heard[:, k] == 0.0).all()
    assert rest and (heard[15, rest] == 1.0).all()


def test_the_layout_puts_the_block_last_after_links():
    lay = observation_layout(residual=True, links=True, gains=True, sensor=True)
    assert list(lay) == ["self", "leader", "others", "obstacles", "reference", "gains", "links", "sensor"]
    assert lay["sensor"][0] == lay["links"][1] and lay["sensor"][2] == ("fix_period", "no_fix", "neighbour_no_fix")


def test_sensor_obs_must_be_a_flag():
    with pytest.raises((TypeError, ValueError), match="sensor_obs"):
        gym.make("ASVFormation-v0", sensor_obs="yes")
