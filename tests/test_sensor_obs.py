"""The "sensor" observation block (sensor_obs=True): the own receiver's period and fix status, and the age of
the latest lost fix in the fleet relayed to the vessel over the links."""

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
    assert (obs[:, :, lay["sensor"][0] + 2] == 10.0).all()  # no lost fix known


def test_a_period_beyond_the_clip_is_clipped_like_every_entry():
    """A 20 s receiver period reads 10 (OBS_CLIP), so the observation stays in the space (it read 20)."""
    env, obs = _run(2, sensor_obs=True, sensor_period=20.0)
    assert obs[:, :, env.unwrapped.obs_layout["sensor"][0]].max() == 10.0
    assert all(env.observation_space.contains(o.reshape(-1)) for o in obs)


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


def _age(obs, env):
    return obs[:, :, env.unwrapped.obs_layout["sensor"][0] + 2]


def _adjacency():
    return np.asarray(gym.make("ASVFormation-v0", scenario="peng2020-saturated").unwrapped.sim.scenarios[0].adjacency)


def _hops(adj, v, cut=()):
    """Graph distance of every vessel from v (BFS; cut: edges left out), -1 where unreachable."""
    n = adj.shape[0]
    d = [-1] * n
    d[v], todo = 0, [v]
    while todo:
        i = todo.pop(0)
        for j in range(n):
            if adj[i, j] != 0 and d[j] < 0 and frozenset((i, j)) not in cut:
                d[j] = d[i] + 1
                todo.append(j)
    return np.array(d)


@pytest.mark.parametrize("start", [1.0, 0.0])
def test_the_latest_lost_fix_spreads_hop_by_hop_with_the_links_delay(start):
    """Vessel v loses its fix over [start, start + 1) s. Its own age is 0 while it lasts and then counts the
    seconds since; a vessel h hops away learns of it within h hops of 0.3 s delay plus a 0.1 s period (and the
    0.005 s control step), and what it knows after the outage is no older than the outage's end minus that."""
    adj = _adjacency()
    v = 1
    faults = [{"kind": "sensor_dropout", "vessel": v, "start": start, "end": start + 1.0}]
    env, obs = _run(40, sensor_obs=True, faults=faults, comm=Comm(period=0.1, delay=0.3))
    age = _age(obs, env)
    t = np.arange(41) * 0.1
    hops = _hops(adj, v)
    assert hops.max() >= 3 and (hops < 0).any()  # the paper's graph: a chain 1-0-2-4, vessel 3 without an edge
    end = start + 1.0
    assert np.allclose(age[:, hops < 0], 10.0)  # no link reaches it: it never hears
    for i in np.flatnonzero(hops >= 0):
        lag = hops[i] * (0.3 + 0.1 + 0.005) + 0.005 + 1e-6  # the longest a hop can take; the last instant without a fix
        before = t < start + hops[i] * 0.3 - 1e-6  # no news can have arrived yet (the reset's handshake carries none)
        assert np.allclose(age[before, i], 10.0), i
        late = t > end + lag + 0.05  # the outage's last news has arrived
        # it knows of a lost fix no later than the outage's end and no earlier than its end minus the lag
        assert np.all(age[late, i] >= t[late] - end - 1e-4) and np.all(age[late, i] <= t[late] - end + lag + 1e-4), i
    inside = (t > start + 0.05) & (t < end - 0.05)
    assert (age[inside, v] == 0.0).all()


def test_the_resets_handshake_carries_no_news_over_a_link_that_is_down():
    """A dropout from t = 0 with the only edge of its vessel down all along: no other vessel ever hears of it."""
    faults = [{"kind": "sensor_dropout", "vessel": 1, "start": 0.0, "end": 2.0},
              {"kind": "link_down", "edge": [0, 1], "start": 0.0, "end": 5.0}]
    env, obs = _run(30, sensor_obs=True, faults=faults)
    age = _age(obs, env)
    assert np.allclose(age[:, [0, 2, 3, 4]], 10.0) and (age[:20, 1] == 0.0).all()


def test_the_news_does_not_cross_a_link_that_is_down():
    """With the edge 0-2 down, vessels 2 and 4 (behind it) never hear of vessel 1's lost fix; 1 and 0 do."""
    adj = _adjacency()
    faults = [{"kind": "sensor_dropout", "vessel": 1, "start": 1.0, "end": 2.0},
              {"kind": "link_down", "edge": [0, 2], "start": 0.0, "end": 5.0}]
    env, obs = _run(30, sensor_obs=True, faults=faults)
    age = _age(obs, env)
    hops = _hops(adj, 1, cut={frozenset((0, 2))})
    assert list(np.flatnonzero(hops >= 0)) == [0, 1]
    assert np.allclose(age[:, hops < 0], 10.0)
    assert np.allclose(age[25, hops >= 0], 0.5, atol=0.01)  # t = 2.5 s; without a comm model the links are instant


def test_the_layout_puts_the_block_last_after_links():
    lay = observation_layout(residual=True, links=True, gains=True, sensor=True)
    assert list(lay) == ["self", "leader", "others", "obstacles", "reference", "gains", "links", "sensor"]
    assert lay["sensor"][0] == lay["links"][1] and lay["sensor"][2] == ("fix_period", "no_fix", "fix_loss_age")


def test_sensor_obs_must_be_a_flag():
    with pytest.raises((TypeError, ValueError), match="sensor_obs"):
        gym.make("ASVFormation-v0", sensor_obs="yes")
