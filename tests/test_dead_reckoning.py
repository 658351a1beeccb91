"""Dead reckoning through a GNSS outage: `ControlParams(dead_reckoning=True)`.

A vessel without a pose fix (the `sensor_dropout` fault) runs its observer on its own prediction
and the law reads and sends that estimate; where every fix is present nothing changes. Checked here:
validation, the kernel against a by-hand Euler prediction, bit-identity without a dropout, the
estimate against the true pose during an outage, the restart when the fix returns, and what the
vessel sends.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import asv_envs  # noqa: F401  (registers the envs)
from asv_envs.control.law import G_DEAD_RECKON, dead_reckoned, observer_td_step, restart_on_fix
from asv_envs.control.params import ControlParams
from asv_envs.core.kinematics import P_M11, P_M22, P_M23, P_M32, P_M33
from asv_envs.core.state import CTRL_LEN, ETA_HAT, NU_HAT, PK_POSE, ZETA_HAT
from asv_envs.core.dynamics import PRESETS

OUTAGE = [{"kind": "sensor_dropout", "vessel": 1, "start": 5.0, "end": 25.0}]
DR = ControlParams(dead_reckoning=True)


def test_flag_is_validated_and_in_the_gains_vector():
    assert ControlParams().vector()[G_DEAD_RECKON] == 0.0
    assert DR.vector()[G_DEAD_RECKON] == 1.0
    for bad in (1, "yes", None):
        with pytest.raises(TypeError, match="ControlParams.dead_reckoning"):
            ControlParams(dead_reckoning=bad)


def test_dead_reckoned_takes_the_estimate_only_where_the_fix_is_missing():
    rng = np.random.default_rng(0)
    eta_m, cs = rng.normal(size=(4, 3)), rng.normal(size=(4, CTRL_LEN))
    out = dead_reckoned(eta_m, cs, np.array([False, True, False, True]), np.zeros((4, 3)))
    np.testing.assert_array_equal(out[[0, 2]], eta_m[[0, 2]])
    np.testing.assert_array_equal(out[[1, 3]], cs[[1, 3], ETA_HAT:ETA_HAT + 3])
    assert dead_reckoned(eta_m, cs, None, np.zeros((4, 3))) is eta_m  # no faults: the measurements themselves


def test_observer_without_a_fix_is_the_euler_prediction():
    """On the dead-reckoned pose the observer of eq. (16) has no innovation: eta_hat advances by R(psi_hat) nu_hat,
    nu_hat by zeta_hat + M^-1 tau, zeta_hat stays. Independent: numpy's solve with the model's mass matrix."""
    rng = np.random.default_rng(1)
    n, dt = 3, 0.005
    cs = rng.normal(scale=0.5, size=(n, CTRL_LEN))
    eta_m, tau = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    pnom = PRESETS["cybership2"].vector()
    gains = ControlParams().vector()
    before = cs.copy()
    meas = dead_reckoned(eta_m, cs, np.array([False, True, False]), np.zeros((n, 3)))
    observer_td_step(meas, tau, np.zeros((n, 3)), np.ones((n, 3)), gains, pnom, dt, cs)
    x, y, psi = before[1, ETA_HAT:ETA_HAT + 3]
    u, v, r = before[1, NU_HAT:NU_HAT + 3]
    c, s = math.cos(psi), math.sin(psi)
    mass = np.array([[pnom[P_M11], 0, 0], [0, pnom[P_M22], pnom[P_M23]], [0, pnom[P_M32], pnom[P_M33]]])
    np.testing.assert_allclose(cs[1, ETA_HAT:ETA_HAT + 3], [x + dt * (c * u - s * v), y + dt * (s * u + c * v), psi + dt * r],
                               rtol=0, atol=1e-14)
    np.testing.assert_allclose(cs[1, NU_HAT:NU_HAT + 3],
                               before[1, NU_HAT:NU_HAT + 3] + dt * (before[1, ZETA_HAT:ZETA_HAT + 3]
                                                                    + np.linalg.solve(mass, tau[1])), rtol=0, atol=1e-13)
    np.testing.assert_array_equal(cs[1, ZETA_HAT:ZETA_HAT + 3], before[1, ZETA_HAT:ZETA_HAT + 3])
    assert np.abs(cs[0, ZETA_HAT:ZETA_HAT + 3] - before[0, ZETA_HAT:ZETA_HAT + 3]).max() > 1e-3  # (a fix: corrected)


def test_restart_on_fix_only_where_the_fix_just_returned():
    rng = np.random.default_rng(2)
    eta_m, cs = rng.normal(size=(3, 3)), rng.normal(size=(3, CTRL_LEN))
    before = cs.copy()
    restart_on_fix(eta_m, cs, np.array([True, True, False]), np.array([False, True, False]))
    np.testing.assert_array_equal(cs[0, ETA_HAT:ETA_HAT + 3], eta_m[0])  # back: the pose restarts at the fix
    np.testing.assert_array_equal(np.delete(cs, ETA_HAT + np.arange(3), axis=1), np.delete(before, ETA_HAT + np.arange(3), axis=1))
    np.testing.assert_array_equal(cs[1:], before[1:])  # still without a fix; never without one
    restart_on_fix(eta_m, cs, np.array([True, True, True]), None)  # no faults: nothing
    np.testing.assert_array_equal(cs[1:], before[1:])


def test_the_returning_fix_restarts_the_pose_without_a_peak():
    """At the end of a 20 s outage the estimate is over a metre off; the first fresh fix restarts the observer's
    pose, so its disturbance estimate stays at the size it had (an innovation step of that size would make the
    20 rad/s observer's zeta_hat peak at tens of N per kg)."""
    env = gym.make("ASVFormationResidual-v0", scenario="peng2020-saturated", faults=OUTAGE, control_params=DR)
    env.reset(seed=0)
    st = env.unwrapped.sim.state
    err, peak = [], 0.0
    for _ in range(256):
        env.step(np.zeros(env.action_space.shape))
        t = float(st.t[0])
        err.append((t, np.linalg.norm(st.ctrl[0, 1, ETA_HAT:ETA_HAT + 2] - st.eta[0, 1, :2])))
        if t > 25.0:
            peak = max(peak, float(np.abs(st.ctrl[0, 1, ZETA_HAT:ZETA_HAT + 3]).max()))
    assert dict((round(t, 6), e) for t, e in err)[25.0] > 1.0  # the drift when the fix returns
    assert all(e < 1e-3 for t, e in err if t > 25.05)  # restarted at the fix (the observer then tracks it)
    assert peak < 1.0


def test_refuses_a_sensor_period_longer_than_the_control_step():
    """Between samples the held pose would pass for a fresh fix after an outage: refused, naming the period."""
    with pytest.raises(ValueError, match="sensor period 0.1"):
        gym.make("ASVFormationResidual-v0", scenario="peng2020-saturated", sensor_period=0.1, faults=OUTAGE,
                 control_params=DR)
    gym.make("ASVFormationResidual-v0", scenario="peng2020-saturated", sensor_period=0.005, faults=OUTAGE,
             control_params=DR).reset(seed=0)  # one sample per control step: fine


def _run(faults, params, steps, seed=0):
    env = gym.make("ASVFormationResidual-v0", scenario="peng2020-saturated", faults=faults, control_params=params)
    env.reset(seed=seed)
    sim = env.unwrapped.sim
    out = []
    for _ in range(steps):
        env.step(np.zeros(env.action_space.shape))
        st = sim.state
        out.append((float(st.t[0]), st.eta[0].copy(), st.eta_m[0].copy(), st.ctrl[0, :, ETA_HAT:ETA_HAT + 3].copy()))
    return out


@pytest.mark.parametrize("faults", [[{"kind": "actuator", "vessel": 2, "start": 2.0, "effectiveness": [0.5, 0.5, 0.5]}],
                                    None], ids=["other-fault", "no-faults"])
def test_changes_nothing_where_every_fix_is_present(faults):
    for a, b in zip(_run(faults, ControlParams(), 60), _run(faults, DR, 60)):
        np.testing.assert_array_equal(a[1], b[1])
        np.testing.assert_array_equal(a[3], b[3])


def test_outage_estimate_follows_the_vessel_not_the_held_fix():
    """Into an outage of vessel 1 from 5 s, by the true pose: the dead-reckoned estimate stays within centimetres
    after 5 s while the held measurement is most of a metre behind, and after 10 s it is still several times
    closer; the paper's observer follows the held fix. Before the outage both runs are identical."""
    base, dr = _run(OUTAGE, ControlParams(), 150), _run(OUTAGE, DR, 150)
    for (t, eta_a, _, _), (_, eta_b, _, _) in zip(base, dr):
        if t < 5.0 - 1e-9:
            np.testing.assert_array_equal(eta_a, eta_b)

    def errors(run, k):
        t, eta, eta_m, eta_hat = run[k]
        return t, np.linalg.norm(eta_hat[1, :2] - eta[1, :2]), np.linalg.norm(eta_m[1, :2] - eta[1, :2])

    t, est, held = errors(dr, 99)
    assert abs(t - 10.0) < 1e-9 and held > 0.5 and est < 0.1
    t, est, held = errors(dr, 149)
    assert abs(t - 15.0) < 1e-9 and est < held / 4
    _, est, held = errors(base, 99)
    assert est > 0.5 and np.linalg.norm(base[99][3][1, :2] - base[99][2][1, :2]) < 0.01  # pulled to the held fix


def test_a_vessel_without_a_fix_sends_its_estimate():
    env = gym.make("ASVFormationResidual-v0", scenario="peng2020-saturated", comm={"period": 0.1, "delay": 0.2},
                   faults=[{"kind": "sensor_dropout", "vessel": 1, "start": 0.5, "end": 50.0}], control_params=DR)
    env.reset(seed=3)
    sim = env.unwrapped.sim
    st, links, n = sim.state, sim.net.links, sim.N
    est = {}  # vessel 1's eta_hat at the end of each agent step = at the first control instant of the next
    for _ in range(40):
        est[round(float(st.t[0]), 6)] = st.ctrl[0, 1, ETA_HAT:ETA_HAT + 3].copy()
        env.step(np.zeros(env.action_space.shape))
    checked = 0
    for i in range(n):
        if links.topo[0, i, 1]:
            key = round(float(links.stamp[0, i, 1]), 6)
            assert key > 1.0
            np.testing.assert_allclose(links.held[0, i, 1, PK_POSE:PK_POSE + 3], est[key], rtol=0, atol=1e-12)
            assert np.abs(est[key] - st.eta_m[0, 1]).max() > 1e-3  # not the held fix
            checked += 1
    assert checked >= 1


@pytest.mark.parametrize("kw", [dict(env_id="ASVFormation-v0"),
                                dict(env_id="ASVFormationResidual-v0", reference="los", actuators="underactuated")],
                         ids=["pure", "los"])
def test_needs_the_papers_law_with_its_observer(kw):
    kw = dict(kw)
    with pytest.raises(ValueError, match="dead_reckoning"):
        gym.make(kw.pop("env_id"), control_params=DR, **kw)


def test_observer_backstepping_refuses_it():
    from asv_envs.control.policy import ObserverBackstepping

    env = gym.make("ASVFormation-v0", dt=0.005)
    with pytest.raises(ValueError, match="dead_reckoning"):
        ObserverBackstepping(env, DR)
