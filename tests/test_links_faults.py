"""Communication links and faults wired through the simulator (issue: communication and faults).

The link and fault kernels have their own tests (test_comm.py, test_faults.py); these check
what the law, the plant, the sensor and the envs do with them, against independent computations.
"""

import hashlib
import json
import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import asv_envs
from asv_envs.core.dynamics import VesselModel

DT = 0.1


def run(steps=100, seed=0, action=None, **kw):
    env = gym.make("ASVFormationResidual-v0", disable_env_checker=True, **kw)
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    for _ in range(steps):
        a = np.zeros(env.action_space.shape, np.float32) if action is None else action
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, info))
        if term or trunc:
            break
    return env, out


def test_an_instant_lossless_link_every_control_step_is_the_perfect_exchange():
    """A packet every control step with no delay or loss delivers exactly what comm=None reads."""
    _, ref = run(200, scenario="peng2020-saturated")
    _, got = run(200, scenario="peng2020-saturated", comm={"period": 0.005})
    d = ref[0][0].size // 5
    for (o1, i1), (o2, i2) in zip(ref, got):
        np.testing.assert_allclose(i2["eta"], i1["eta"], rtol=0, atol=1e-12)
        # per vessel the same observation, then the links block (ages: 0 for an instant link); a received
        # pose is the one sent at the last control instant, one 5 ms step before the observation's measurement
        np.testing.assert_allclose(o2.reshape(5, -1)[:, :d], o1.reshape(5, d), rtol=0, atol=5e-3)
        np.testing.assert_array_equal(o2.reshape(5, -1)[:, d:], 0.0)
    assert np.abs(got[-1][1]["eta"] - got[0][1]["eta"]).max() > 0.5  # the fleet moved


def test_a_slow_lossy_link_changes_the_trajectory_and_reports_its_delivery():
    _, ref = run(100, scenario="peng2020-saturated")
    env, got = run(100, scenario="peng2020-saturated", comm={"period": 0.5, "delay": 0.3})
    assert np.abs(got[-1][1]["eta"] - ref[-1][1]["eta"]).max() > 1e-3
    ages = got[-1][1]["link_age"]
    topo = env.unwrapped.sim.net.links.topo[0]
    # every held packet is at least the delay old and at most delay + period + one control step old
    assert np.all(ages[topo] >= 0.3 - 1e-9) and np.all(ages[topo] <= 0.8 + 0.005 + 1e-9)


def test_delivered_fraction_over_a_long_run_equals_one_minus_the_loss():
    p = 0.3
    env, got = run(2000, scenario="peng2020-saturated", comm={"period": 0.1, "loss": p})
    links = env.unwrapped.sim.net.links
    sent, dlv = links.sent[0].sum(), links.delivered[0].sum()
    assert sent > 10000
    sd = math.sqrt(sent * p * (1 - p))
    assert abs((sent - dlv) - p * sent) < 4.5 * sd  # binomial, independent loss
    assert got[-1][1]["delivered_ratio"] == pytest.approx(dlv / sent)


def test_during_a_link_outage_the_law_uses_the_value_held_from_before():
    ev = [{"kind": "link_down", "edge": [0, 2], "start": 1.0, "end": 3.0}]
    env, got = run(40, scenario="peng2020-saturated", comm={"period": 0.05}, faults=ev)
    sim = env.unwrapped.sim
    links = sim.net.links
    # at t = 2.5 s vessel 0 still holds vessel 2's packet sent just before 1.0 s; its age grew linearly
    env2, got2 = run(25, scenario="peng2020-saturated", comm={"period": 0.05}, faults=ev)
    info = got2[-1][1]
    assert info["t"] == pytest.approx(2.5)
    assert info["faults_active"][asv_envs.task.faults.KINDS.index("link_down")]
    age = env2.unwrapped.sim.net.links.age[0, 0, 2]
    assert 1.5 <= age <= 1.5 + 0.05 + 1e-9
    # the held pose is vessel 2's measured pose at its send time just before the outage
    env3, got3 = run(10, scenario="peng2020-saturated", comm={"period": 0.05}, faults=ev)
    held = env2.unwrapped.sim.net.links.held[0, 0, 2, :3]
    stamp = env2.unwrapped.sim.net.links.stamp[0, 0, 2]
    assert stamp < 1.0 and stamp == pytest.approx(0.95, abs=1e-9)
    assert np.abs(held - got3[-1][1]["eta_meas"][2]).max() < 0.03  # at 1.0 s, within 5 ms of motion
    # other links kept delivering
    assert links.age[0, 2, 4] < 0.05 + 1e-9


def test_sensor_dropout_freezes_the_measurement():
    ev = [{"kind": "sensor_dropout", "vessel": 1, "start": 1.0, "end": 2.0}]
    _, got = run(25, scenario="peng2020-saturated", faults=ev)
    at = {round(i["t"], 3): i for _, i in got}
    np.testing.assert_array_equal(at[1.5]["eta_meas"][1], at[1.0]["eta_meas"][1])
    assert np.abs(at[1.5]["eta"][1] - at[1.0]["eta"][1]).max() > 1e-3  # the vessel moved meanwhile
    np.testing.assert_array_equal(at[2.5]["eta_meas"][1], at[2.5]["eta"][1])  # measuring again, noise-free
    assert at[1.5]["sensor_dropout"][1] and not at[2.5]["sensor_dropout"][1]


def test_actuator_loss_scales_the_force_the_plant_receives():
    ev = [{"kind": "actuator", "vessel": 2, "start": 0.0, "effectiveness": [0.5, 0.25, 0.0]}]
    env, _ = run(5, scenario="peng2020-saturated", faults=ev)
    st = env.unwrapped.sim.state
    np.testing.assert_allclose(st.tau_plant[0, 2], st.tau[0, 2] * [0.5, 0.25, 0.0], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(st.tau_plant[0, [0, 1, 3, 4]], st.tau[0, [0, 1, 3, 4]])


def test_info_reports_the_force_the_plant_got_after_each_actuator_fault():
    """info["tau_plant"]: a scaled DOF is effectiveness x tau, a stuck actuator its value, a lost vessel zero, a
    healthy vessel tau itself (info["tau"] stays the actuators' force before the fault)."""
    ev = [{"kind": "actuator", "vessel": 1, "start": 0.0, "effectiveness": [0.5, 0.25, 0.0]},
          {"kind": "actuator_stuck", "vessel": 2, "start": 0.0, "value": [0.5, -0.25, 0.125]},
          {"kind": "vessel_lost", "vessel": 3, "start": 0.0}]
    env, got = run(6, scenario="peng2020-saturated", faults=ev)
    for _, info in got[1:]:
        tau, plant = info["tau"], info["tau_plant"]
        np.testing.assert_array_equal(plant[1], tau[1] * np.array([0.5, 0.25, 0.0]))
        np.testing.assert_array_equal(plant[2], [0.5, -0.25, 0.125])
        np.testing.assert_array_equal(plant[3], 0.0)
        np.testing.assert_array_equal(plant[[0, 4]], tau[[0, 4]])
        assert np.abs(tau[1]).min() > 0 and np.abs(tau[2] - [0.5, -0.25, 0.125]).min() > 0  # the faults changed it
    _, info = env.reset(seed=1)  # a new episode starts with no force, as info["tau"]
    np.testing.assert_array_equal(info["tau_plant"], 0.0)
    np.testing.assert_array_equal(info["tau"], 0.0)
    pz = asv_envs.parallel_env(scenario="peng2020-saturated", residual=True, faults=ev)
    pz.reset(seed=0)
    _, _, _, _, infos = pz.step({a: np.zeros(3, np.float32) for a in pz.agents})
    a = pz.possible_agents
    np.testing.assert_array_equal(infos[a[1]]["tau_plant"], infos[a[1]]["tau"] * [0.5, 0.25, 0.0])
    np.testing.assert_array_equal(infos[a[2]]["tau_plant"], [0.5, -0.25, 0.125])
    np.testing.assert_array_equal(infos[a[0]]["tau_plant"], infos[a[0]]["tau"])
    assert np.abs(infos[a[1]]["tau"]).min() > 0 and np.abs(infos[a[0]]["tau"]).max() > 0


def test_a_lost_vessel_drifts_with_the_disturbance_and_stays_an_obstacle():
    """From its loss on, the vessel is the plant with tau = 0 under w: an independent RK4 agrees."""
    bias = (0.3, -0.2, 0.05)
    dist = {"kind": "gauss_markov", "sigma": (0.0, 0.0, 0.0), "bias": bias}
    ev = [{"kind": "vessel_lost", "vessel": 4, "start": 2.0}]
    env, got = run(40, scenario="peng2020-saturated", faults=ev, disturbance=dist)
    at = {round(i["t"], 3): i for _, i in got}
    eta, nu = at[2.0]["eta"][4].copy(), at[2.0]["nu"][4].copy()
    model = VesselModel.cybership2()
    for _ in range(int(round(2.0 / 0.005))):
        eta, nu = model.step(eta, nu, np.zeros(3), 0.005, w=np.array(bias))
    np.testing.assert_allclose(at[4.0]["eta"][4], eta, rtol=0, atol=1e-9)
    np.testing.assert_allclose(at[4.0]["nu"][4], nu, rtol=0, atol=1e-9)
    assert at[4.0]["lost"][4] and not at[1.9]["lost"][4]
    sim = env.unwrapped.sim
    assert not sim.task.adj[0, 4].any() and not sim.task.adj[0, :, 4].any()  # its edges dropped
    assert at[4.0]["reward_terms"]["formation"][4] == 0.0
    # it is still sensed as a vessel by the others within range: safety figures include it
    p = at[4.0]["eta"][:, :2]
    d = np.linalg.norm(p[:4] - p[4], axis=1).min()
    assert at[4.0]["min_pair_step"][4] <= d + 1e-9


def test_pettingzoo_ends_the_agent_of_a_lost_vessel_and_carries_on():
    env = asv_envs.parallel_env(scenario="peng2020-saturated", residual=True,
                                faults=[{"kind": "vessel_lost", "vessel": 3, "start": 0.5}])
    obs, infos = env.reset(seed=0)
    ended = None
    for k in range(20):
        obs, rew, term, trunc, infos = env.step({a: np.zeros(3, np.float32) for a in env.agents})
        if "asv_3" in term and term["asv_3"]:
            ended = k
            assert not any(v for a, v in term.items() if a != "asv_3")
    assert ended is not None and "asv_3" not in env.agents and len(env.agents) == 4
    assert infos["asv_0"]["t"] == pytest.approx(2.0)


def test_current_step_adds_its_force_to_the_disturbance():
    ev = [{"kind": "current_step", "start": 0.0, "force": [0.5, -0.3, 0.0]}]
    env = gym.make("ASVFormation-v0", scenario="peng2020-saturated", faults=ev,
                   disturbance="none", disable_env_checker=True)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(15, np.float32))  # zero force: only the current acts
    model = VesselModel.cybership2()
    sc = env.unwrapped.scenario
    eta, nu = sc.initial_eta.copy(), sc.initial_nu.copy()
    for _ in range(20):
        eta, nu = model.step(eta, nu, np.zeros((5, 3)), 0.005, w=np.array([0.5, -0.3, 0.0]))
    np.testing.assert_allclose(info["eta"], eta, rtol=0, atol=1e-12)


def test_a_fault_case_is_deterministic_across_processes():
    code = ("import gymnasium as gym, numpy as np, hashlib, asv_envs\n"
            "e = gym.make('ASVFormationResidual-v0', scenario='random', n_vessels=6, fault_rate=0.02, "
            "comm={'period': 0.1, 'delay': 0.1, 'jitter': 0.05, 'loss': 0.2, 'burst': 3.0}, disable_env_checker=True)\n"
            "o, i = e.reset(seed=7); h = hashlib.sha256()\n"
            "for _ in range(60):\n"
            "    o, r, te, tr, i = e.step(np.full(e.action_space.shape, 0.1, np.float32)); h.update(o.tobytes()); h.update(i['eta'].tobytes())\n"
            "    assert np.all(np.isfinite(o)) and np.isfinite(r)\n"
            "print(h.hexdigest())\n")
    out = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600) for _ in range(2)]
    for o in out:
        assert o.returncode == 0, o.stderr[-2000:]
    assert out[0].stdout.strip() == out[1].stdout.strip() != ""


def test_bad_fault_events_are_errors_that_name_the_event():
    with pytest.raises((ValueError, TypeError), match=r"faults\[0\]"):
        gym.make("ASVFormation-v0", faults=[{"kind": "meteor", "start": 1.0}])
    with pytest.raises((ValueError, TypeError), match=r"faults\[1\]"):
        gym.make("ASVFormation-v0", faults=[{"kind": "leader_outage", "start": 1.0},
                                            {"kind": "sensor_dropout", "vessel": 9, "start": 1.0}])
    with pytest.raises(ValueError, match="comm"):
        gym.make("ASVFormation-v0", comm={"period": 0.1, "lag": 2})


def test_config_with_comm_and_faults_round_trips_through_json():
    from asv_envs.config import EnvConfig

    cfg = EnvConfig.from_kwargs(scenario="peng2020", comm={"period": 0.1, "loss": 0.3, "burst": 4.0},
                                faults=[{"kind": "vessel_lost", "vessel": 4, "start": 100.0}], residual=True)
    again = EnvConfig.from_json(json.loads(json.dumps(cfg.to_json())))
    assert again == cfg
    assert again.first_scenario.comm == cfg.first_scenario.comm
    assert hashlib.sha256(json.dumps(again.to_json(), sort_keys=True).encode()).hexdigest() == \
        hashlib.sha256(json.dumps(cfg.to_json(), sort_keys=True).encode()).hexdigest()
