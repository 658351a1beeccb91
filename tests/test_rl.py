"""Residual RL and training: FleetVecEnv, policy files, training scripts."""

import json
import pathlib
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import asv_envs  # noqa: F401
from asv_envs.sim.fleet_sim import FleetSim
from asv_envs.scenarios import make_scenario

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.vec_env import VecNormalize  # noqa: E402

from asv_envs.rl import load_policy  # noqa: E402
from asv_envs.vec_env import FleetVecEnv  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "training"))
import train as train_script  # noqa: E402

NOISY = (0.01, 0.005)


def test_import_asv_envs_needs_neither_torch_nor_sb3():
    code = ("import sys, asv_envs, asv_envs.rl, asv_envs.envs; "
            "bad = [m for m in ('torch', 'stable_baselines3') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


# ----------------------------------------------------------------------------- zero residual = reference law


def _gym_rollout(env_id, steps, seed, **kw):
    env = gym.make(env_id, **kw)
    obs, info = env.reset(seed=seed)
    etas, obss = [info["eta"]], [obs]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(np.zeros(env.action_space.shape, np.float32))
        etas.append(info["eta"])
        obss.append(obs)
        assert not (term or trunc)
    return np.array(etas), np.array(obss)


def test_zero_residual_reproduces_reference_law_with_noise():
    """ASVFormationResidual-v0 with zero actions == the reference law (reproduce.simulate and a bare FleetSim)."""
    from asv_envs.tools.reproduce import simulate

    seed, steps = 7, 60
    etas, _ = _gym_rollout("ASVFormationResidual-v0", steps, seed, scenario="peng2020-saturated", sensor_noise=NOISY)
    sc = make_scenario("peng2020-saturated").replace(
        sensor=make_scenario("peng2020-saturated").sensor.__class__(position_noise=NOISY[0], heading_noise=NOISY[1]))
    traj, _, _ = simulate(sc, actuator_limits=(2.0, 2.0, 1.5), duration=steps * 0.1, sample_dt=0.1, progress=False,
                          seed=seed)
    np.testing.assert_allclose(traj["eta"], etas, rtol=0, atol=1e-12)
    # and a bare FleetSim with the same generator
    sim = FleetSim([sc], residual=True, parallel=False)
    rng = np.random.default_rng(seed)
    sim.reset(rng)
    out = [sim.state.eta[0].copy()]
    for _ in range(steps):
        sim.step(np.zeros((1, 5, 3)), rng)
        out.append(sim.state.eta[0].copy())
    np.testing.assert_allclose(np.array(out), etas, rtol=0, atol=1e-12)
    # the noise matters: the trajectory is not the noise-free one
    clean, _ = _gym_rollout("ASVFormationResidual-v0", steps, seed, scenario="peng2020-saturated")
    assert np.abs(clean - etas).max() > 1e-4


def test_zero_residual_vec_env_matches_single_env():
    """FleetVecEnv (residual, zero action): fleet b == ASVFormationResidual-v0 reset with seed + b."""
    seed, steps, B = 11, 40, 3
    kw = dict(scenario="random", n_vessels=4, sensor_noise=(0.0, 0.0), disturbance="sinusoid")
    venv = FleetVecEnv(n_fleets=B, residual=True, seed=seed, **kw)
    obs = venv.reset()
    N, D = 4, venv.obs_dim
    vobs, veta = [obs.reshape(B, N, D)], [venv.sim.state.eta.copy()]
    for _ in range(steps):
        obs, rew, done, infos = venv.step(np.zeros((venv.num_envs, 3), np.float32))
        assert not done.any() and all(i == {} for i in infos)
        vobs.append(obs.reshape(B, N, D))
        veta.append(venv.sim.state.eta.copy())
    vobs, veta = np.array(vobs), np.array(veta)
    for b in range(B):
        etas, obss = _gym_rollout("ASVFormationResidual-v0", steps, seed + b, **kw)
        np.testing.assert_allclose(veta[:, b], etas, rtol=0, atol=1e-12)
        np.testing.assert_allclose(vobs[:, b].reshape(steps + 1, -1), obss, rtol=0, atol=1e-6)
    assert not np.allclose(veta[:, 0], veta[:, 1])  # different random scenarios per fleet


def test_vec_env_reset_obs_equal_single_env_with_noise():
    seed, B = 5, 3
    venv = FleetVecEnv(n_fleets=B, scenario="random", seed=seed, sensor_noise=NOISY)
    obs = venv.reset().reshape(B, 5, -1)
    assert obs.dtype == np.float32 and venv.observation_space.shape == (88,)
    for b in range(B):
        env = gym.make("ASVFormation-v0", scenario="random", sensor_noise=NOISY)
        o, _ = env.reset(seed=seed + b)
        np.testing.assert_array_equal(obs[b].reshape(-1), o)
    # seed() then reset() restarts the generators
    venv.step(np.zeros((venv.num_envs, 3), np.float32))
    assert venv.seed(seed)[: 2 * 5 : 5] == [seed, seed + 1]
    np.testing.assert_array_equal(venv.reset().reshape(B, 5, -1), obs)


# ----------------------------------------------------------------------------- episode ends


def test_time_limit_truncation_infos():
    sc = make_scenario("peng2020-saturated").replace(duration=1.0)
    venv = FleetVecEnv(n_fleets=2, scenario=sc, residual=True, seed=0)
    venv.reset()
    zero = np.zeros((venv.num_envs, 3), np.float32)
    for k in range(9):
        obs, rew, done, infos = venv.step(zero)
        assert not done.any()
    before = venv.sim.obs.reshape(venv.num_envs, -1).astype(np.float32).copy()
    obs, rew, done, infos = venv.step(zero)
    assert done.all() and rew.dtype == np.float32
    for k, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        term_obs = info["terminal_observation"]
        assert term_obs.shape == (100,) and term_obs.dtype == np.float32
        assert not np.array_equal(term_obs, obs[k])  # obs is the next episode's first observation
        assert info["episode"]["l"] == 10 and np.isfinite(info["episode"]["r"])
        assert info["episode_stats"]["terminated"] is False
    assert np.all(venv.sim.state.t == 0.0)
    # the returned observation is the reset one
    fresh = FleetVecEnv(n_fleets=2, scenario=sc, residual=True, seed=0).reset()
    np.testing.assert_allclose(obs, fresh, atol=1e-6)
    assert not np.allclose(before, obs)


def _collision_scenario():
    sc = make_scenario("peng2020")
    eta = np.array(sc.initial_eta)
    eta[1] = [eta[0, 0] - 1.3, eta[0, 1], 0.0]  # vessel 1 just behind vessel 0 ...
    nu = np.zeros((5, 3))
    nu[1, 0] = 1.5  # ... and running into it
    return sc.replace(initial_eta=eta, initial_nu=nu, duration=30.0)


def test_collision_termination_is_not_a_time_limit():
    sc = _collision_scenario()
    venv = FleetVecEnv(n_fleets=2, scenario=sc, seed=0)
    venv.reset()
    for _ in range(50):
        obs, rew, done, infos = venv.step(np.zeros((venv.num_envs, 3), np.float32))
        if done.any():
            break
    assert done.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is False
        assert info["terminal_observation"].shape == (88,)
        assert info["episode_stats"]["terminated"] is True
    # the single env agrees: a termination
    env = gym.make("ASVFormation-v0", scenario=sc)
    env.reset(seed=0)
    for _ in range(50):
        _, _, term, trunc, _ = env.step(np.zeros(15, np.float32))
        if term or trunc:
            break
    assert term and not trunc


def test_stagger_and_vecenv_plumbing():
    venv = FleetVecEnv(n_fleets=4, scenario=make_scenario("peng2020").replace(duration=2.0), seed=0, stagger=True)
    venv.reset()
    ends = np.zeros(4, dtype=int)
    for k in range(20):
        _, _, done, infos = venv.step(np.zeros((venv.num_envs, 3), np.float32))
        for b in np.flatnonzero(done.reshape(4, 5).all(axis=1)):
            if ends[b] == 0:
                ends[b] = k + 1
                assert infos[b * 5]["TimeLimit.truncated"] is True
    assert np.all(ends >= 1) and np.all(ends <= 20) and len(set(ends)) > 1
    assert venv.get_attr("render_mode") == [None] * 20
    assert venv.get_attr("scenario", [0, 19])[0].name == "peng2020"
    assert venv.env_is_wrapped(gym.Wrapper) == [False] * 20
    infos = venv.env_method("fleet_info", indices=[0, 7])
    assert infos[0]["eta"].shape == (5, 3) and infos[1]["t"] >= 0
    venv.set_attr("stagger", False)
    assert venv.stagger is False
    with pytest.raises(ValueError):
        venv.set_attr("stagger", True, indices=[0])
    with pytest.raises(AttributeError):
        venv.get_attr("no_such_attribute")
    with pytest.raises(ValueError):
        FleetVecEnv(n_fleets=0)
    with pytest.raises(ValueError):
        FleetVecEnv(scenario="nope")
    with pytest.raises(ValueError):
        venv.step(np.full((venv.num_envs, 3), np.nan, np.float32))


# ----------------------------------------------------------------------------- training and policy files


def _cfg(tmp_path, **kw):
    return {**train_script.DEFAULTS, **dict(
        residual=True, scenario="peng2020-saturated", sensor_noise=list(NOISY), train_duration=5.0,
        total_timesteps=2560, n_fleets=4, n_steps=64, batch_size=640, n_epochs=2, seed=3, quiet=True,
        out=str(tmp_path / "p.zip")), **kw}


def test_short_training_run_saves_a_loadable_policy(tmp_path):
    cfg = _cfg(tmp_path)
    meta = train_script.train(cfg, command="pytest")
    assert meta["total_timesteps"] >= 2560
    p = load_policy(cfg["out"])
    assert p.env_id == "ASVFormationResidual-v0"
    assert p.env_kwargs == {"scenario": "peng2020-saturated", "dt": 0.1, "control_dt": 0.005,
                            "sensor_noise": [0.01, 0.005], "residual_scale": 0.3}
    json.dumps(p.metadata)
    assert p.metadata["train_env_kwargs"]["scenario_overrides"] == {"duration": 5.0}
    assert p.metadata["obs_norm"] is not None and p.metadata["command"] == "pytest"
    # learning ran: the weights moved away from the (seeded) initial ones
    venv, _ = train_script.make_training_env(cfg)
    init = train_script.make_model(cfg, venv)
    trained = p.sb3_model()
    w0 = init.policy.state_dict()["action_net.weight"]
    w1 = trained.policy.state_dict()["action_net.weight"]
    assert w0.shape == w1.shape and not np.allclose(w0.numpy(), w1.numpy())
    # the numpy actor equals SB3's own deterministic prediction on normalised observations
    obs = venv.reset()[:7]
    ref, _ = trained.predict(p.normalize_obs(obs).astype(np.float32), deterministic=True)
    np.testing.assert_allclose(p.predict(obs), ref, atol=1e-5)
    # shapes: (D,), (M, D), joint (N*D,), batch of joint (M, N*D)
    D = p.obs_dim
    assert D == 100 and p.predict(obs[0]).shape == (3,) and p.predict(obs).shape == (7, 3)
    assert p.predict(np.zeros((2, 5 * D))).shape == (2, 15)
    assert p.predict(obs[0], deterministic=False).shape == (3,)
    with pytest.raises(ValueError):
        p.predict(np.zeros(D + 1))
    # rebuild the env and act in it
    env = gym.make(p.env_id, **p.env_kwargs)
    o, _ = env.reset(seed=1000)
    assert env.unwrapped.scenario.duration == 250.0 and env.unwrapped.scenario.sensor.position_noise == 0.01
    for _ in range(3):
        a = p.predict(o)
        assert a.shape == env.action_space.shape and a.dtype == np.float32 and np.all(np.abs(a) <= 1)
        o, r, term, trunc, info = env.step(a)


def test_control_params_round_trip(tmp_path):
    from asv_envs.control import ControlParams

    cfg = _cfg(tmp_path, control_params={"omega": 5.0, "K2": [20.0, 20.0, 2.0]}, total_timesteps=1280)
    train_script.train(cfg)
    p = load_policy(cfg["out"])
    assert p.metadata["env_kwargs"]["control_params"] == {"omega": 5.0, "K2": [20.0, 20.0, 2.0]}
    assert p.env_kwargs["control_params"] == ControlParams(omega=5.0, K2=(20.0, 20.0, 2.0))
    env = gym.make(p.env_id, **p.env_kwargs)
    assert env.unwrapped.sim.control_params.omega == 5.0


def test_centralised_training_with_sb3_vec_envs(tmp_path):
    """ASVFormation-v0 in SB3's own DummyVecEnv (whole fleet as one agent), through VecNormalize and PPO."""
    kw = dict(scenario="peng2020-saturated", scenario_overrides={"duration": 2.0})
    venv = VecNormalize(make_vec_env("ASVFormation-v0", n_envs=2, seed=0, env_kwargs=kw))
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=128)
    assert model.num_timesteps >= 128 and len(model.ep_info_buffer) >= 2  # 20-step episodes ended (Monitor)
    cfg = _cfg(tmp_path, residual=False, centralised=True, n_fleets=2, n_steps=32, batch_size=64,
               total_timesteps=128, out=str(tmp_path / "c.zip"))
    train_script.train(cfg)
    p = load_policy(cfg["out"])
    assert p.obs_dim == 5 * 88 and p.act_dim == 15 and p.metadata["parameter_sharing"] is False
    env = gym.make(p.env_id, **p.env_kwargs)
    o, _ = env.reset(seed=0)
    assert p.predict(o).shape == (15,)


def test_training_scripts_cli(tmp_path):
    out = tmp_path / "r.zip"
    cfg = tmp_path / "c.json"
    cfg.write_text(json.dumps({"n_fleets": 2, "n_steps": 32, "batch_size": 320, "n_epochs": 1, "train_duration": 3.0}))
    run = subprocess.run([sys.executable, str(ROOT / "training/train_residual.py"), "--config", str(cfg),
                          "--total-timesteps", "320", "--seed", "4", "--out", str(out), "--quiet"],
                         capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    p = load_policy(out)
    assert p.metadata["seed"] == 4 and p.metadata["settings"]["n_fleets"] == 2
    assert p.metadata["command"].startswith("python training/train_residual.py --config")
    assert p.env_kwargs["sensor_noise"] == [0.01, 0.005]
    for script in ("train.py", "train_residual.py", "evaluate.py"):
        h = subprocess.run([sys.executable, str(ROOT / "training" / script), "--help"], capture_output=True, text=True)
        assert h.returncode == 0 and "usage" in h.stdout
    ev = subprocess.run([sys.executable, str(ROOT / "training/evaluate.py"), str(out), "--seeds", "1000", "--quiet"],
                        capture_output=True, text=True, cwd=ROOT, env={**__import__("os").environ})
    assert ev.returncode == 0, ev.stderr
    assert "formation error RMS after 20 s" in ev.stdout and "command: python training/evaluate.py" in ev.stdout
