"""The filter-controller: `ControlParams(observer_pose=True)`, the law on its observer's pose estimates.

The law's stages against the spec are in tests/test_control.py (one control instant with the
law on eta_hat, the observer on the measurement) and the policy's equality with the residual env in
tests/test_envs.py; here: validation, the config, what a vessel sends, and that noise reaches
the law only through the observer.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import asv_envs  # noqa: F401  (registers the envs)
from asv_envs.control.law import G_OBS_POSE, law_poses
from asv_envs.control.params import ControlParams
from asv_envs.core.state import ETA_HAT, PK_POSE


def test_flag_is_validated_and_in_the_gains_vector():
    assert ControlParams().vector()[G_OBS_POSE] == 0.0
    assert ControlParams(observer_pose=True).vector()[G_OBS_POSE] == 1.0
    for bad in (1, "yes", None):
        with pytest.raises(TypeError, match="ControlParams.observer_pose"):
            ControlParams(observer_pose=bad)


def test_law_poses_copies_eta_hat_only_with_the_flag():
    rng = np.random.default_rng(0)
    eta_m, cs = rng.normal(size=(4, 3)), rng.normal(size=(4, 20))
    buf = np.zeros((4, 3))
    assert law_poses(eta_m, cs, ControlParams().vector(), buf) is eta_m
    out = law_poses(eta_m, cs, ControlParams(observer_pose=True).vector(), buf)
    np.testing.assert_array_equal(out, cs[:, ETA_HAT:ETA_HAT + 3])


@pytest.mark.parametrize("kw", [dict(env_id="ASVFormation-v0"),
                                dict(env_id="ASVFormationResidual-v0", reference="los", actuators="underactuated")],
                         ids=["pure", "los"])
def test_needs_the_papers_law_with_its_observer(kw):
    kw = dict(kw)
    with pytest.raises(ValueError, match="observer_pose"):
        gym.make(kw.pop("env_id"), control_params=ControlParams(observer_pose=True), **kw)


def test_round_trips_through_the_config():
    from asv_envs.config import EnvConfig
    cfg = EnvConfig.from_kwargs(scenario="peng2020-saturated", residual=True, control_params={"observer_pose": True})
    back = EnvConfig.from_json(cfg.to_json())
    assert back.control_params.observer_pose is True and back == cfg


def test_vessels_send_their_estimate():
    """With a comm model each packet carries the sender's eta_hat of its send time, not its measurement."""
    env = gym.make("ASVFormationResidual-v0", scenario="peng2020-saturated", comm={"period": 0.1, "delay": 0.2},
                   sensor_noise=(0.01, 0.005), control_params=ControlParams(observer_pose=True))
    env.reset(seed=3)
    sim = env.unwrapped.sim
    st, links, n = sim.state, sim.net.links, sim.N
    est, meas = {}, {}  # at the end of each agent step = at the first control instant of the next
    for _ in range(30):
        key = round(float(st.t[0]), 6)
        est[key], meas[key] = st.ctrl[0, :, ETA_HAT:ETA_HAT + 3].copy(), st.eta_m[0].copy()
        env.step(np.zeros(env.action_space.shape))
    checked = 0
    for i in range(n):
        for j in range(n):
            if links.topo[0, i, j]:
                key = round(float(links.stamp[0, i, j]), 6)
                np.testing.assert_allclose(links.held[0, i, j, PK_POSE:PK_POSE + 3], est[key][j], rtol=0, atol=1e-12)
                assert np.abs(est[key][j] - meas[key][j]).max() > 1e-4  # and that is not the noisy measurement
                checked += 1
    assert checked >= 4


def test_noise_reaches_the_law_only_through_the_observer():
    """Same eta_hat, different measurements: the law's output at that instant must not change (z1, tau_ref)."""
    env = gym.make("ASVFormationResidual-v0", scenario="peng2020-saturated", sensor_noise=(0.01, 0.005), dt=0.005,
                   control_dt=0.005, control_params=ControlParams(observer_pose=True))
    env.reset(seed=4)
    for _ in range(50):
        env.step(np.zeros(env.action_space.shape))
    sim = env.unwrapped.sim
    st = sim.state
    snap = {f: getattr(st, f).copy() for f in st._fields if isinstance(getattr(st, f), np.ndarray)}

    def one_step(eta_m_shift):
        for f, v in snap.items():
            getattr(st, f)[...] = v
        st.eta_m[0] += eta_m_shift
        env.unwrapped.sim.step(np.zeros((1, sim.N, 3)), np.random.default_rng(0))
        return st.tau_ref[0].copy(), st.z1[0].copy(), st.ctrl[0].copy()

    tau0, z0, c0 = one_step(0.0)
    tau1, z1, c1 = one_step(0.05)
    np.testing.assert_array_equal(tau1, tau0)  # the law read eta_hat, the same in both
    np.testing.assert_array_equal(z1, z0)
    assert not np.array_equal(c1, c0)  # the observer read the measurement


def test_policy_refuses_links_with_observer_pose():
    """On the pure env the packets and the path update are the env's, on measured poses: refused, and clearly."""
    from asv_envs.control.policy import ObserverBackstepping
    env = gym.make("ASVFormation-v0", scenario="peng2020-saturated", comm={"period": 0.1}, dt=0.005)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="perfect exchange"):
        ObserverBackstepping(env.unwrapped, ControlParams(observer_pose=True))
    ObserverBackstepping(env.unwrapped, ControlParams())  # the measured-pose law is fine with links
