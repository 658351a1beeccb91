"""The law's link prediction (ControlParams.link_prediction, asv_envs.control.law.predict_packets).

Checked against an independent numpy computation of the extrapolation, and in closed loop
against the steady state the graph predicts: with delayed links and no prediction, each
consensus edge carries a bias of (path velocity) x (age), and the formation settles where
(L + A0) e = -(bias summed over each vessel's edges); with the prediction, that bias is gone.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import asv_envs  # noqa: F401  (registers the envs)
from asv_envs.control.law import predict_packets
from asv_envs.control.params import ControlParams
from asv_envs.core.state import PK_NU_HAT, PK_POSE, PK_THETA, PK_THETA_RATE, PACKET_LEN


def _reference(held, age, topo, horizon):
    out = held.copy()
    if horizon <= 0:
        return out
    n = held.shape[0]
    a = np.minimum(age, horizon)
    for i in range(n):
        for j in range(n):
            if topo[i, j]:
                psi = held[i, j, PK_POSE + 2]
                rot = np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]])
                out[i, j, PK_POSE:PK_POSE + 2] += a[i, j] * rot @ held[i, j, PK_NU_HAT:PK_NU_HAT + 2]
        if topo[i, n]:
            out[i, n, PK_THETA] += a[i, n] * held[i, n, PK_THETA_RATE]
    return out


@pytest.mark.parametrize("horizon", [0.0, 0.15, 1.0])
def test_predict_packets_matches_numpy(horizon):
    rng = np.random.default_rng(3)
    n = 4
    held = rng.normal(size=(n, n + 1, PACKET_LEN))
    age = rng.uniform(0.0, 0.4, size=(n, n + 1))
    topo = rng.random((n, n + 1)) < 0.6
    out = np.full_like(held, np.nan)
    predict_packets(held, age, topo, horizon, out)
    np.testing.assert_allclose(out, _reference(held, age, topo, horizon), rtol=0, atol=1e-13)
    if horizon == 0.0:
        assert np.array_equal(out, held)  # the packet as received, bit for bit
    else:
        moved = np.any(out != held, axis=2)
        assert not moved[~topo].any()  # only existing links are predicted
        assert moved[topo & (age > 0)].all()


def test_prediction_horizon_caps_the_age():
    held = np.zeros((1, 2, PACKET_LEN))
    held[0, 0, PK_NU_HAT] = 2.0  # u = 2 m/s at heading 0 (topo[0, 0] is set here only to exercise the arithmetic)
    held[0, 1, PK_THETA_RATE] = 3.0
    age = np.array([[5.0, 5.0]])
    out = np.zeros_like(held)
    predict_packets(held, age, np.ones((1, 2), bool), 0.5, out)
    assert out[0, 0, PK_POSE] == pytest.approx(1.0) and out[0, 1, PK_THETA] == pytest.approx(1.5)


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf, "1"])
def test_link_prediction_rejects_bad_values(bad):
    with pytest.raises((ValueError, TypeError), match="link_prediction"):
        ControlParams(link_prediction=bad)


def _static_offsets(link_prediction):
    """Mean eta - eta_des (x, y) per vessel over t > 215 s, the paper's law with 0.2 s delayed links at 200 Hz
    (the leader's theta perfect), and the path velocity there."""
    comm = {"period": 0.005, "delay": 0.2, "loss": 0.0, "leader": False}
    env = gym.make("ASVFormationResidual-v0", scenario="peng2020-saturated", comm=comm,
                   control_params=ControlParams(link_prediction=link_prediction))
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape)
    off, vel, t_prev, des_prev = [], [], None, None
    while True:
        _, _, term, trunc, info = env.step(a)
        if info["t"] > 215.0:
            off.append(info["eta"][:, :2] - info["eta_des"][:, :2])
            if des_prev is not None:
                vel.append((info["eta_des"][0, :2] - des_prev) / (info["t"] - t_prev))
            t_prev, des_prev = info["t"], info["eta_des"][0, :2].copy()
        if term or trunc:
            break
    return np.mean(off, axis=0), np.mean(vel, axis=0), env


@pytest.mark.slow
def test_delay_bias_is_the_graph_steady_state_and_prediction_removes_it():
    off, vel, env = _static_offsets(0.0)
    task = env.unwrapped.sim.task
    adj, a0 = task.adj[0], task.a0[0]
    lap = np.diag(adj.sum(1)) - adj + np.diag(a0)
    age = 0.2 + 0.005  # the delay, and the control step the packet waits for
    # each edge sees the neighbour where it was `age` ago: sum_j a_ij (e_i - e_j + U age) + a_i0 e_i = 0
    expected = -np.linalg.solve(lap, adj.sum(1))[:, None] * (vel * age)[None, :]
    np.testing.assert_allclose(off, expected, atol=0.02)
    assert np.abs(off).max() > 0.3  # the bias is large: vessel 4, the far end of the tree, is 0.37 m behind in each axis
    off_p, *_ = _static_offsets(1.0)
    # what is left (2-4 cm across the path, none along it) is not the delay's: 5x smaller at least
    assert np.abs(off_p).max() < 0.05 and np.abs(off_p).mean() < np.abs(off).mean() / 5


def test_link_prediction_round_trips_through_the_config():
    from asv_envs.config import EnvConfig
    cfg = EnvConfig.from_kwargs(scenario="peng2020-saturated", residual=True, comm={"period": 0.1, "delay": 0.2},
                                control_params={"link_prediction": 0.5})
    back = EnvConfig.from_json(cfg.to_json())
    assert back.control_params.link_prediction == 0.5 and back == cfg


def test_observation_shows_the_packets_as_received():
    """The law reads the predicted packets; the observation is built from what was received (held, age)."""
    env = gym.make("ASVFormationResidual-v0", scenario="peng2020-saturated", comm={"period": 0.1, "delay": 0.2},
                   control_params=ControlParams(link_prediction=1.0))
    env.reset(seed=1)
    for _ in range(10):  # 1 s: the held packets are no longer the handshake's (nu_hat = 0)
        env.step(np.zeros(env.action_space.shape))
    sim = env.unwrapped.sim
    links = sim.net.links
    topo = links.topo[0]
    assert np.any(links.predicted[0] != links.held[0], axis=2)[topo].all()  # every link's packet is predicted
    sim._observe()
    before = sim.obs.copy()
    links.predicted[0] = 1e6  # the law's view, spoiled: the observation must not change
    sim._observe()
    np.testing.assert_array_equal(sim.obs, before)
    links.held[0, :, :, PK_POSE] += 1.0  # what was received, moved by 1 m: the observation must change
    sim._observe()
    assert not np.array_equal(sim.obs, before)


def _comm_env(h, seed=1, steps=10, **kw):
    env = gym.make("ASVFormationResidual-v0", scenario="peng2020-saturated", comm={"period": 0.1, "delay": 0.2},
                   control_params=ControlParams(link_prediction=h), **kw)
    env.reset(seed=seed)
    for _ in range(steps):
        env.step(np.zeros(env.action_space.shape))
    return env


def test_the_law_reads_the_prediction_not_the_held_packets():
    from asv_envs.control.law import control_law
    env = _comm_env(1.0)
    sim = env.unwrapped.sim
    st, links = sim.state, sim.net.links
    saved = {k: getattr(st, k)[0].copy() for k in ("ctrl", "z1", "q", "nu_c", "tau_ref")}

    def law_output():
        for k, v in saved.items():
            getattr(st, k)[0] = v
        control_law(0, st, sim.task, sim.law, sim.net)
        return st.tau_ref[0].copy()

    ref = law_output()
    held = links.held[0].copy()
    links.held[0, :, :, PK_POSE] += 1.0  # the held packets moved: the law must not notice
    np.testing.assert_array_equal(law_output(), ref)
    links.held[0] = held
    links.predicted[0, :, :, PK_POSE] += 1.0  # the prediction moved: the law must
    assert not np.array_equal(law_output(), ref)


def test_leader_packet_carries_theta_dot_and_the_prediction_tracks_theta():
    env = _comm_env(1.0, steps=0)
    sim = env.unwrapped.sim
    st, links, n = sim.state, sim.net.links, sim.N
    record = {}  # the path state at the end of each agent step = at the first control instant of the next
    for _ in range(40):  # 4 s: theta_dot = u_s - vartheta is well away from 0 and from u_s
        record[round(float(st.t[0]), 6)] = (float(st.theta[0]), float(sim.task.u_s[0] - st.vartheta[0]))
        env.step(np.zeros(env.action_space.shape))
    informed = np.flatnonzero(links.topo[0, :, n])
    assert informed.size
    for i in informed:
        theta_sent, rate_sent = record[round(float(links.stamp[0, i, n]), 6)]  # the leader sends at 10 Hz
        assert links.held[0, i, n, PK_THETA] == pytest.approx(theta_sent, abs=1e-12)
        assert links.held[0, i, n, PK_THETA_RATE] == pytest.approx(rate_sent, abs=1e-12)
        assert 0.2 < rate_sent < 1.8
        age = links.age[0, i, n]
        assert links.predicted[0, i, n, PK_THETA] == pytest.approx(theta_sent + age * rate_sent, abs=1e-12)
        # and the prediction is far closer to the leader's theta now than the packet as received
        assert abs(links.predicted[0, i, n, PK_THETA] - st.theta[0]) < abs(theta_sent - st.theta[0]) / 4


def test_observer_backstepping_uses_its_own_horizon():
    """The policy predicts the held packets with its own ControlParams, not with the env's law's horizon."""
    import copy

    from asv_envs.control.policy import ObserverBackstepping
    env = gym.make("ASVFormation-v0", scenario="peng2020-saturated", comm={"period": 0.1, "delay": 0.2},
                   dt=0.005, control_params=ControlParams(link_prediction=1.0))
    obs, info = env.reset(seed=2)
    pols = {h: ObserverBackstepping(env.unwrapped, ControlParams(link_prediction=h)) for h in (0.0, 1.0)}
    for _ in range(200):  # 1 s, the paper's law driving the pure-RL env
        a = pols[0.0](obs, info)
        pols[1.0].tau(info)
        obs, _, _, _, info = env.step(a)
    links = env.unwrapped.sim.net.links
    states = {h: copy.deepcopy(p._st) for h, p in pols.items()}

    def tau(h):
        pols[h]._st = copy.deepcopy(states[h])
        return pols[h].tau(info)

    t0, t1 = tau(0.0), tau(1.0)
    assert not np.allclose(t0, t1)  # its own horizon matters
    links.predicted[0] += 1.0  # the env's prediction (h = 1) spoiled: neither policy reads it
    np.testing.assert_array_equal(tau(0.0), t0)
    np.testing.assert_array_equal(tau(1.0), t1)
