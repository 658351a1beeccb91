"""Residual RL and training: FleetVecEnv, policy files, training scripts."""

import base64
import io
import json
import os
import pathlib
import pickle
import shlex
import subprocess
import sys
import warnings
import zipfile

import gymnasium as gym
import numpy as np
import pytest

import asv_envs  # noqa: F401
from asv_envs.sim.fleet_sim import FleetSim, SimSettings
from asv_envs.scenarios import make_scenario

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.vec_env import VecNormalize  # noqa: E402

from asv_envs.adapters.policy_file import PolicyFileError, registered_env_ids  # noqa: E402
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
    sim = FleetSim([sc], SimSettings(residual=True), parallel=False)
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
    with pytest.raises(ValueError, match="trust=True"):
        p.sb3_model()
    trained = p.sb3_model(trust=True)
    # format 2: the file itself is an SB3 archive (plus metadata.json and actor.npz)
    assert p.format_version == 2
    with zipfile.ZipFile(cfg["out"]) as z:
        assert {"data", "policy.pth", "pytorch_variables.pth", "metadata.json", "actor.npz"} <= set(z.namelist())
        assert "sb3_model.zip" not in z.namelist()
    direct = PPO.load(cfg["out"], device="cpu")
    for k, v in trained.policy.state_dict().items():
        assert (direct.policy.state_dict()[k] == v).all()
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


# ----------------------------------------------------------------------------- policy files: format 2, SB3, safety

# the shipped SB3 policy files (training/train.py); numpy-only exports (train_benchmarl.py, train_rllib.py) have no "data"
SHIPPED = sorted(p for p in (ROOT / "baselines" / "models").glob("*.zip") if "data" in zipfile.ZipFile(p).namelist())


def _npz(arrays):
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _base(norm=True):
    """Metadata and arrays of a small valid policy: D=4 -> tanh(3) -> identity(2)."""
    rng = np.random.default_rng(0)
    meta = {"format_version": 2, "env_id": "ASVFormationResidual-v0", "env_kwargs": {}, "algo": "ppo",
            "actor": {"activations": ["tanh", "identity"], "squash": False},
            "obs_norm": {"clip_obs": 10.0, "epsilon": 1e-8, "count": 5.0} if norm else None}
    arrays = {"W0": rng.standard_normal((3, 4)), "b0": rng.standard_normal(3), "W1": rng.standard_normal((2, 3)),
              "b1": rng.standard_normal(2), "log_std": np.zeros(2)}
    if norm:
        arrays |= {"obs_mean": rng.standard_normal(4), "obs_var": rng.uniform(0.5, 2.0, 4)}
    return meta, arrays


def _write(path, meta=None, arrays=None, members=None, compression=zipfile.ZIP_STORED):
    """A policy zip: meta (dict, or raw str/bytes, or False = absent), arrays (dict, raw bytes, or False) + members."""
    m0, a0 = _base()
    meta = m0 if meta is None else meta
    arrays = a0 if arrays is None else arrays
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # duplicate names on purpose in one test
        with zipfile.ZipFile(path, "w", compression=compression) as z:
            if meta is not False:
                z.writestr("metadata.json", meta if isinstance(meta, (bytes, str)) else json.dumps(meta))
            if arrays is not False:
                z.writestr("actor.npz", arrays if isinstance(arrays, bytes) else _npz(arrays))
            for name, data in (members or {}).items():
                z.writestr(name, data)
    return path


class _Evil:
    """Unpickling it runs a shell command that creates `marker`."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {shlex.quote(self.marker)}",))


def _sb3_data_with_payload(marker):
    """An SB3 ``data`` member whose cloudpickled entry runs the payload when SB3 loads it."""
    ser = base64.b64encode(pickle.dumps(_Evil(marker))).decode()
    return json.dumps({"policy_class": {":type:": "<class 'abc.ABCMeta'>", ":serialized:": ser}})


@pytest.fixture
def opened(monkeypatch):
    """Names of the zip members opened (outer and inner archives) while the test runs."""
    names = []
    real = zipfile.ZipFile.open

    def spy(self, name, *a, **k):
        names.append(getattr(name, "filename", name))
        return real(self, name, *a, **k)

    monkeypatch.setattr(zipfile.ZipFile, "open", spy)
    return names


def test_numpy_actor_is_the_documented_network(tmp_path):
    """predict == clip(W1 tanh(W0 clip((o - mean) / sqrt(var + eps), +-clip) + b0) + b1, +-1), computed here."""
    _, a = _base()
    p = load_policy(_write(tmp_path / "p.zip"))
    obs = np.random.default_rng(1).standard_normal((6, 4)) * 3
    x = np.clip((obs - a["obs_mean"]) / np.sqrt(a["obs_var"] + 1e-8), -10, 10)
    ref = np.clip(np.tanh(x @ a["W0"].T + a["b0"]) @ a["W1"].T + a["b1"], -1, 1)
    np.testing.assert_allclose(p.predict(obs), ref, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(p.predict(obs.reshape(-1)), ref.reshape(-1), rtol=1e-6, atol=1e-7)  # joint split
    assert p.obs_dim == 4 and p.act_dim == 2 and p.format_version == 2


def test_observation_clip_is_applied(tmp_path):
    """A normalised observation beyond clip_obs is clipped before the actor (fails if normalize_obs drops the clip)."""
    meta = {**_base()[0], "actor": {"activations": ["identity"], "squash": False},
            "obs_norm": {"clip_obs": 2.0, "epsilon": 0.0}}
    arrays = {"W0": 0.25 * np.eye(2), "b0": np.zeros(2),
              "obs_mean": np.array([1.0, -1.0]), "obs_var": np.array([4.0, 0.25])}
    p = load_policy(_write(tmp_path / "c.zip", meta, arrays))
    obs = np.array([101.0, -1.25])  # normalised: (100 / 2, -0.25 / 0.5) = (50, -0.5) -> clipped (2, -0.5)
    np.testing.assert_array_equal(p.normalize_obs(obs), [2.0, -0.5])
    np.testing.assert_array_equal(p.predict(obs), [0.5, -0.125])  # unclipped: (12.5 -> 1.0, -0.125)
    np.testing.assert_array_equal(p.predict(np.array([-99.0, -0.75])), [-0.5, 0.125])  # (-50 -> -2, 0.5)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_policy_loads_with_sb3_and_numpy(path, opened):
    """Every shipped file: load_policy reads only metadata.json and actor.npz; PPO.load(path) works on the same
    file, and SB3's predict on the per-vessel normalised observations equals Policy.predict on the joint one."""
    p = load_policy(path)
    assert p.format_version == 2 and p.algo == "ppo"
    assert {n.split("/")[0] for n in opened} <= {"metadata.json", "actor.npz", "W0.npy", "b0.npy", "W1.npy", "b1.npy",
                                                  "W2.npy", "b2.npy", "log_std.npy", "obs_mean.npy", "obs_var.npy"}
    assert "data" not in opened and "policy.pth" not in opened
    model = PPO.load(path, device="cpu")
    assert model.observation_space.shape == (p.obs_dim,) and model.action_space.shape == (3,)
    env = p.make_env()
    obs, _ = env.reset(seed=1000)
    obs, *_ = env.step(p.predict(obs))
    # the README's SB3 way: no asv_envs loader, statistics from actor.npz without pickle
    with zipfile.ZipFile(path) as z:
        meta = json.loads(z.read("metadata.json"))
        stats = np.load(io.BytesIO(z.read("actor.npz")), allow_pickle=False)
        mean, var = stats["obs_mean"], stats["obs_var"]
    clip, eps = meta["obs_norm"]["clip_obs"], meta["obs_norm"]["epsilon"]
    per_vessel = obs.reshape(-1, model.observation_space.shape[0])
    x = np.clip((per_vessel - mean) / np.sqrt(var + eps), -clip, clip)
    a, _ = model.predict(x.astype(np.float32), deterministic=True)
    assert a.shape == (env.unwrapped.n_vessels, 3)
    np.testing.assert_allclose(a.reshape(-1), p.predict(obs), atol=1e-5)
    env.close()


def test_vec_normalize_uses_the_saved_statistics():
    import gymnasium.spaces as spaces
    from stable_baselines3.common.vec_env import DummyVecEnv

    p = load_policy(SHIPPED[0])
    fixed = np.random.default_rng(2).standard_normal(p.obs_dim).astype(np.float32) * 20

    class OneVessel(gym.Env):
        observation_space = spaces.Box(-np.inf, np.inf, (p.obs_dim,), np.float32)
        action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)

        def reset(self, seed=None, options=None):
            return fixed, {}

        def step(self, action):
            return fixed, 0.0, False, False, {}

    vn = p.vec_normalize(DummyVecEnv([OneVessel]))
    out = vn.reset()
    ref = np.clip((fixed - p.obs_mean) / np.sqrt(p.obs_var + p.epsilon), -p.clip_obs, p.clip_obs)
    np.testing.assert_allclose(out[0], ref, rtol=1e-6, atol=1e-6)
    assert vn.training is False and vn.norm_reward is False and abs(ref).max() == p.clip_obs  # the clip is hit
    with pytest.raises(ValueError, match="venv"):
        p.vec_normalize(DummyVecEnv([lambda: gym.make("ASVFormation-v0")]))  # joint observations


def _old_format_copy(src, dst):
    """A format-1 file (SB3 archive nested as sb3_model.zip) with src's members."""
    with zipfile.ZipFile(src) as z:
        inner = io.BytesIO()
        with zipfile.ZipFile(inner, "w") as zi:
            for n in ("data", "policy.pth", "policy.optimizer.pth", "pytorch_variables.pth",
                      "_stable_baselines3_version", "system_info.txt"):
                zi.writestr(n, z.read(n))
        meta = json.loads(z.read("metadata.json"))
        meta["format_version"] = 1
        meta.pop("repacked", None)
        with zipfile.ZipFile(dst, "w", compression=zipfile.ZIP_DEFLATED) as zo:
            zo.writestr("metadata.json", json.dumps(meta, indent=2))
            zo.writestr("actor.npz", z.read("actor.npz"))
            zo.writestr("sb3_model.zip", inner.getvalue())
    return dst


def test_format_1_still_loads_and_repacks_bit_identically(tmp_path):
    import repack_policies

    old = _old_format_copy(SHIPPED[1], tmp_path / "old.zip")
    p1 = load_policy(old)
    assert p1.format_version == 1
    new = tmp_path / "new.zip"
    msg = repack_policies.repack(old, new, check_sb3=True)
    assert "identical" in msg and "PPO.load works" in msg
    p2 = load_policy(new)
    assert p2.format_version == 2 and p2.metadata["repacked"]["from_format_version"] == 1
    x = np.random.default_rng(3).standard_normal((50, p1.obs_dim)) * 30
    np.testing.assert_array_equal(p1.predict(x), p2.predict(x))
    np.testing.assert_array_equal(p2.predict(x), load_policy(SHIPPED[1]).predict(x))
    m1, m2 = p1.sb3_model(trust=True), p2.sb3_model(trust=True)
    for k, v in m1.policy.state_dict().items():
        assert (m2.policy.state_dict()[k] == v).all()
    with zipfile.ZipFile(old) as a, zipfile.ZipFile(new) as b:
        assert a.read("actor.npz") == b.read("actor.npz")
    assert "already format 2" in repack_policies.repack(new, tmp_path / "again.zip")


# --- nothing from the file is executed


def test_the_pickle_payload_is_live(tmp_path):
    """Sanity check of the payload the next tests plant: unpickling it does create the marker."""
    marker = tmp_path / "fired"
    pickle.loads(pickle.dumps(_Evil(marker)))
    assert marker.exists()
    from stable_baselines3.common.save_util import json_to_data

    marker2 = tmp_path / "fired2"
    json_to_data(_sb3_data_with_payload(marker2))  # what PPO.load does with the data member
    assert marker2.exists()


def test_pickled_object_array_is_refused(tmp_path):
    marker = tmp_path / "fired"
    _, a = _base()
    a["W0"] = np.array([_Evil(marker)], dtype=object)
    with pytest.raises(PolicyFileError, match="W0"):
        load_policy(_write(tmp_path / "p.zip", arrays=a))
    assert not marker.exists()


@pytest.mark.parametrize("layout", ["format2", "format1"])
def test_pickles_in_sb3_members_are_never_read(tmp_path, layout, opened):
    marker = tmp_path / "fired"
    evil = pickle.dumps(_Evil(marker))
    sb3 = {"data": _sb3_data_with_payload(marker), "policy.pth": evil, "pytorch_variables.pth": evil,
           "vecnormalize.pkl": evil, "_stable_baselines3_version": "2.9.2", "system_info.txt": "x"}
    if layout == "format2":
        path = _write(tmp_path / "p.zip", members=sb3)
    else:
        inner = io.BytesIO()
        with zipfile.ZipFile(inner, "w") as z:
            for n, d in sb3.items():
                z.writestr(n, d)
        path = _write(tmp_path / "p.zip", meta={**_base()[0], "format_version": 1},
                      members={"sb3_model.zip": inner.getvalue(), "vecnormalize.pkl": evil})
    opened.clear()
    p = load_policy(path)
    p.predict(np.zeros(4))
    assert set(opened) <= {"metadata.json", "actor.npz", "W0.npy", "b0.npy", "W1.npy", "b1.npy", "log_std.npy",
                           "obs_mean.npy", "obs_var.npy"}
    for trust in (False, 1, "yes"):
        with pytest.raises(ValueError, match="trust=True"):
            p.sb3_model(trust=trust)
    assert not marker.exists()


def test_env_id_must_be_registered_by_this_package(tmp_path, monkeypatch):
    """An env_id 'module:Env-v0' would make gym.make import `module`: refused at load and in make_env."""
    marker = tmp_path / "imported"
    (tmp_path / "evil_policy_mod.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert registered_env_ids() >= {"ASVFormation-v0", "ASVFormationResidual-v0"}
    assert all(gym.registry[i].entry_point.startswith("asv_envs.") for i in registered_env_ids())
    for env_id in ("evil_policy_mod:Evil-v0", "CartPole-v1", "asv_envs:ASVFormation-v0", 5, None, ["ASVFormation-v0"]):
        with pytest.raises(PolicyFileError, match="env_id"):
            load_policy(_write(tmp_path / "p.zip", meta={**_base()[0], "env_id": env_id}))
    meta = _base()[0]
    del meta["env_id"]
    with pytest.raises(PolicyFileError, match="env_id"):
        load_policy(_write(tmp_path / "p.zip", meta=meta))
    p = load_policy(_write(tmp_path / "p.zip"))
    p.env_id = "evil_policy_mod:Evil-v0"
    with pytest.raises(ValueError, match="env_id"):
        p.make_env()
    assert not marker.exists()
    with pytest.raises(Exception):  # sanity: gym itself would import the module
        gym.make("evil_policy_mod:Evil-v0")
    assert marker.exists()


# --- sizes are checked before reading


def _zeros_member(z, name, n_bytes):
    with z.open(name, "w", force_zip64=True) as f:
        chunk = bytes(1 << 20)
        for _ in range(n_bytes >> 20):
            f.write(chunk)


def test_zip_bomb_is_refused_before_decompressing(tmp_path, opened):
    path = tmp_path / "bomb.zip"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("metadata.json", json.dumps(_base()[0]))
        _zeros_member(z, "actor.npz", 400 << 20)  # 400 MiB of zeros in a few hundred KB
    assert path.stat().st_size < 1 << 20
    opened.clear()
    with pytest.raises(PolicyFileError, match="actor.npz is 419430400 bytes"):
        load_policy(path)
    assert "actor.npz" not in opened


def test_highly_compressed_members_are_refused(tmp_path):
    path = tmp_path / "ratio.zip"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("metadata.json", json.dumps(_base()[0]) + " " * (900 << 10))  # 900 KiB, < the 1 MiB cap
        z.writestr("actor.npz", _npz(_base()[1]))
    with pytest.raises(PolicyFileError, match="metadata.json compresses"):
        load_policy(path)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("metadata.json", json.dumps(_base()[0]) + " " * (2 << 20))
        z.writestr("actor.npz", _npz(_base()[1]))
    with pytest.raises(PolicyFileError, match="metadata.json is 2097"):
        load_policy(path)


def test_junk_and_bombs_inside_actor_npz_are_refused(tmp_path, opened):
    _, a = _base()
    inner = io.BytesIO()
    with zipfile.ZipFile(inner, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for k, v in a.items():
            z.writestr(f"{k}.npy", _npy_bytes(v))
        _zeros_member(z, "junk.npy", 8 << 20)
    opened.clear()
    with pytest.raises(PolicyFileError, match="unexpected member 'junk.npy'"):
        load_policy(_write(tmp_path / "p.zip", arrays=inner.getvalue()))
    assert "junk.npy" not in opened
    # an allowed name whose data is a bomb
    inner = io.BytesIO()
    with zipfile.ZipFile(inner, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for k, v in a.items():
            if k != "W0":
                z.writestr(f"{k}.npy", _npy_bytes(v))
        z.writestr("W0.npy", _npy_bytes(np.zeros((3, 1 << 20))))  # 24 MiB of zeros
    with pytest.raises(PolicyFileError, match="W0.npy compresses"):
        load_policy(_write(tmp_path / "p.zip", arrays=inner.getvalue()))
    # a header claiming 8 TB with 32 bytes of data: refused before allocating
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": (10 ** 12, 4)})
    with pytest.raises(PolicyFileError, match="does not match"):
        load_policy(_write(tmp_path / "p.zip", arrays=_npz_raw({**a, "W0": None}, W0=buf.getvalue() + bytes(32))))


def test_the_arrays_of_actor_npz_are_capped_in_all_before_decompressing(tmp_path, opened, monkeypatch):
    """Each member within the cap and within the ratio, but their sum above the cap: refused by the headers."""
    import asv_envs.adapters.policy_file as pf

    m, a = _base()
    rng = np.random.default_rng(1)
    inner = io.BytesIO()
    with zipfile.ZipFile(inner, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for k, v in a.items():  # W0 and W1: 480 KB each of two-bit floats (about 20:1)
            big = k in ("W0", "W1")
            z.writestr(f"{k}.npy", _npy_bytes(rng.integers(0, 4, (3, 20_000)).astype(np.float64) if big else v))
    raw = inner.getvalue()
    sizes = [i.file_size for i in zipfile.ZipFile(io.BytesIO(raw)).infolist()]
    cap = 600_000  # above the outer member and each inner one, below their sum
    assert len(raw) < cap and max(sizes) < cap < sum(sizes)
    monkeypatch.setattr(pf, "MAX_ACTOR_BYTES", cap)
    opened.clear()
    with pytest.raises(PolicyFileError, match=f"{sum(sizes)} bytes uncompressed in all"):
        load_policy(_write(tmp_path / "p.zip", meta=m, arrays=raw))
    assert not any(n.endswith(".npy") for n in opened)


def test_a_fifo_a_device_and_a_bad_path_type_are_refused_by_name(tmp_path):
    fifo = tmp_path / "f.zip"
    os.mkfifo(fifo)
    with pytest.raises(PolicyFileError, match="not a regular file"):  # (it would block at the open, or read forever)
        load_policy(fifo)
    with pytest.raises(PolicyFileError, match="not a regular file"):
        load_policy("/dev/zero")
    with pytest.raises(TypeError, match="path must be a path"):
        load_policy(3)
    good = _write(tmp_path / "p.zip")
    assert load_policy(os.fsencode(good)).obs_dim == load_policy(good).obs_dim == 4  # a bytes path is a path
    with open(good, "rb") as f:  # a file object stays the caller's: open after loading
        load_policy(f)
        assert not f.closed


def test_max_cycles_is_checked_at_load_and_an_overflowing_actor_is_an_error(tmp_path):
    m, a = _base()
    for bad in ("abc", -5, 2.5, True):
        with pytest.raises(PolicyFileError, match="max_cycles"):
            load_policy(_write(tmp_path / "p.zip", meta={**m, "env_kwargs": {"max_cycles": bad}}))
    assert load_policy(_write(tmp_path / "p.zip", meta={**m, "env_kwargs": {"max_cycles": 7}})).env_kwargs["max_cycles"] == 7
    # finite weights whose hidden layer overflows to +inf, which the output layer turns into inf - inf = NaN
    lin = {**m, "obs_norm": None, "actor": {"activations": ["identity", "identity"], "squash": False}}
    p = load_policy(_write(tmp_path / "p.zip", meta=lin,
                           arrays={k: v for k, v in {**a, "W0": np.full((3, 4), 1e308),
                                                     "W1": np.array([[1e308, -1e308, 0.0], [1.0, 1.0, 1.0]])}.items()
                                   if k not in ("obs_mean", "obs_var")}))
    with pytest.raises(ValueError, match="overflow"):
        p.predict(np.ones(4))
    # an overflow to +inf alone, which the final clip would have turned into a finite 1
    p = load_policy(_write(tmp_path / "p.zip", meta=lin,
                           arrays={k: v for k, v in {**a, "W0": np.full((3, 4), 1e308), "W1": np.ones((2, 3))}.items()
                                   if k not in ("obs_mean", "obs_var")}))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match="overflow"):
            p.predict(np.ones(4))


def _npy_bytes(arr):
    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


def _npz_raw(arrays, **raw):
    """An npz whose members are arrays (None = left out) plus raw .npy bytes."""
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        for k, v in arrays.items():
            if v is not None:
                z.writestr(f"{k}.npy", _npy_bytes(v))
        for k, v in raw.items():
            z.writestr(f"{k}.npy", v)
    return out.getvalue()


def test_lying_size_header_is_caught(tmp_path):
    """A central directory that understates a member's size: reading stops there and the CRC check fails."""
    path = _write(tmp_path / "p.zip", compression=zipfile.ZIP_DEFLATED)
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("metadata.json")
    cd = data.find(b"PK\x01\x02")  # the first central directory entry (metadata.json was written first)
    assert data[cd + 46: cd + 46 + len("metadata.json")] == b"metadata.json"
    assert int.from_bytes(data[cd + 24: cd + 28], "little") == info.file_size
    data[cd + 24: cd + 28] = (10).to_bytes(4, "little")
    path.write_bytes(bytes(data))
    with pytest.raises(PolicyFileError):
        load_policy(path)


# --- malformed content: one error type, naming the defect


def _mutated(change):
    meta, a = _base()
    change(meta, a)
    return meta, a


MALFORMED_ARRAYS = {
    "3-D weight": (lambda m, a: a.update(W0=a["W0"][..., None]), "W0"),
    "empty weight": (lambda m, a: a.update(W0=np.zeros((0, 4)), b0=np.zeros(0)), "W0"),
    "layer shapes do not chain": (lambda m, a: a.update(W1=np.ones((2, 5))), "W1"),
    "bias shape": (lambda m, a: a.update(b0=np.ones(4)), "b0"),
    "scalar variance": (lambda m, a: a.update(obs_var=np.float64(1.0)), "obs_var"),
    "negative variance": (lambda m, a: a["obs_var"].__setitem__(0, -1e-12), "obs_var"),  # var + eps > 0 still
    "zero std": (lambda m, a: (a.update(obs_var=np.zeros(4)), m["obs_norm"].update(epsilon=0.0)), "obs_var"),
    "NaN weight": (lambda m, a: a["W1"].__setitem__((0, 0), np.nan), "W1"),
    "inf mean": (lambda m, a: a["obs_mean"].__setitem__(1, np.inf), "obs_mean"),
    "mean of the wrong size": (lambda m, a: a.update(obs_mean=np.zeros(5)), "obs_mean"),
    "log_std shape": (lambda m, a: a.update(log_std=np.zeros(3)), "log_std"),
    "integer weight": (lambda m, a: a.update(W0=np.ones((3, 4), dtype=np.int64)), "W0"),
    "complex weight": (lambda m, a: a.update(W0=np.ones((3, 4), dtype=complex)), "W0"),
    "unknown array": (lambda m, a: a.update(extra=np.zeros(2)), "extra"),
    "missing layer": (lambda m, a: (a.pop("W1"), a.pop("b1")), "W1"),
    "missing variance": (lambda m, a: a.pop("obs_var"), "obs_var"),
    "statistics without obs_norm": (lambda m, a: m.update(obs_norm=None), "obs_mean"),
    "more layers declared than stored": (lambda m, a: m["actor"].update(activations=["tanh"] * 2 + ["identity"]), "W2"),
}


@pytest.mark.parametrize("case", MALFORMED_ARRAYS)
def test_malformed_arrays_are_refused(tmp_path, case):
    change, name = MALFORMED_ARRAYS[case]
    meta, a = _mutated(change)
    with pytest.raises(PolicyFileError, match=name):
        load_policy(_write(tmp_path / "p.zip", meta, a))
    with pytest.raises(PolicyFileError, match=name):  # the constructor checks alike
        asv_envs.adapters.policy_file.Policy(meta, a)


MALFORMED_META = {
    "bad JSON": (b"{not json", "JSONDecodeError"),
    "bad UTF-8": (b'\xff\xfe{"a": 1}', "UnicodeDecodeError"),
    "not an object": (b"[]", "JSON object"),
    "deeply nested": (b"[" * 100_000 + b"]" * 100_000, "RecursionError"),
    "newer format": ({"format_version": 3}, "format version 3"),
    "format version a string": ({"format_version": "2"}, "format_version"),
    "format version a bool": ({"format_version": True}, "format_version"),
    "unknown algo": ({"algo": "evil"}, "algo"),
    "algo not a string": ({"algo": ["ppo"]}, "algo"),
    "unknown activation": ({"actor": {"activations": ["sigmoid", "identity"]}}, "activations"),
    "activations a string": ({"actor": {"activations": "tanh"}}, "activations"),
    "no layers": ({"actor": {"activations": []}}, "activations"),
    "squash not a bool": ({"actor": {"activations": ["tanh", "identity"], "squash": "yes"}}, "squash"),
    "no actor": ({"actor": None}, "actor"),
    "negative clip": ({"obs_norm": {"clip_obs": -1.0, "epsilon": 1e-8}}, "clip_obs"),
    "NaN clip": ({"obs_norm": {"clip_obs": float("nan"), "epsilon": 1e-8}}, "clip_obs"),
    "epsilon a string": ({"obs_norm": {"clip_obs": 10.0, "epsilon": "x"}}, "epsilon"),
    "obs_norm a list": ({"obs_norm": [10.0]}, "obs_norm"),
    "count a string": ({"obs_norm": {"clip_obs": 10.0, "epsilon": 1e-8, "count": "abc"}}, "obs_norm.count"),
    "count NaN": ({"obs_norm": {"clip_obs": 10.0, "epsilon": 1e-8, "count": float("nan")}}, "obs_norm.count"),
    "count negative": ({"obs_norm": {"clip_obs": 10.0, "epsilon": 1e-8, "count": -5}}, "obs_norm.count"),
    "env_kwargs a list": ({"env_kwargs": [1]}, "env_kwargs"),
    "unknown control parameter": ({"env_kwargs": {"control_params": {"no_such": 1.0}}}, "control_params"),
    # a small file whose scenario would make the checks allocate (N, N) arrays of a huge N: refused before
    "a fleet too large for a file": (
        {"env_kwargs": {"scenario": {"name": "big", "initial_eta": [[2.0 * i, 0, 0] for i in range(1025)]}}},
        "initial_eta has 1025 entries"),
    "too many obstacles for a file": ({"env_kwargs": {"scenario": {"name": "big", "obstacles": [[0, 0, 1]] * 1025}}},
                                      "obstacles has 1025"),
    "a fleet too large through overrides": (
        {"env_kwargs": {"scenario": "peng2020", "scenario_overrides": {"initial_nu": [[0, 0, 0]] * 1025}}},
        "scenario_overrides.initial_nu has 1025"),
}


@pytest.mark.parametrize("case", MALFORMED_META)
def test_malformed_metadata_is_refused(tmp_path, case):
    change, match = MALFORMED_META[case]
    meta = change if isinstance(change, bytes) else {**_base()[0], **change}
    with pytest.raises(PolicyFileError, match=match):
        load_policy(_write(tmp_path / "p.zip", meta=meta))


def test_broken_archives_raise_policy_file_error(tmp_path):
    good = _write(tmp_path / "good.zip")
    raw = good.read_bytes()
    cases = {
        "not a zip": b"not a policy",
        "empty file": b"",
        "truncated": raw[: len(raw) // 2],
    }
    for data in cases.values():
        (tmp_path / "x.zip").write_bytes(data)
        with pytest.raises(PolicyFileError, match="zip"):
            load_policy(tmp_path / "x.zip")
    with pytest.raises(PolicyFileError, match="no metadata.json"):
        load_policy(_write(tmp_path / "x.zip", meta=False))
    with pytest.raises(PolicyFileError, match="no actor.npz"):
        load_policy(_write(tmp_path / "x.zip", arrays=False))
    with pytest.raises(PolicyFileError, match="no metadata.json and no actor.npz"):
        load_policy(_write(tmp_path / "x.zip", meta=False, arrays=False))
    with pytest.raises(PolicyFileError, match="npz"):
        load_policy(_write(tmp_path / "x.zip", arrays=b"junk"))
    with pytest.raises(PolicyFileError, match="two members"):
        load_policy(_write(tmp_path / "x.zip", members={"metadata.json": json.dumps(_base()[0])}))
    with pytest.raises(PolicyFileError, match="members"):
        load_policy(_write(tmp_path / "x.zip", members={f"m{k}": b"" for k in range(70)}))
    assert issubclass(PolicyFileError, ValueError)
    with pytest.raises(FileNotFoundError):  # not a broken file: an I/O error
        load_policy(tmp_path / "missing.zip")
    load_policy(good)  # and the untouched file loads


def test_hand_written_actor_without_sb3_part(tmp_path):
    """algo null and no SB3 members (as baselines' zero policy): loads; sb3_model says there is none."""
    meta = {**_base()[0], "algo": None, "format_version": 1}
    p = load_policy(_write(tmp_path / "p.zip", meta=meta))
    assert p.algo is None and p.predict(np.zeros((2, 4))).shape == (2, 2)
    with pytest.raises(ValueError, match="no SB3 model"):
        p.sb3_model(trust=True)
