"""Smoke test of training/train_rllib.py (RLlib multi-agent PPO), skipped unless ray[rllib] is importable.

Runs in the separate RLlib venv (ray pins its own gymnasium):
    /work/venv-rllib/bin/python -m pytest -q tests/test_rllib_smoke.py

What it checks beyond "it runs": the exported numpy policy file reproduces the
deterministic actions of the RLModule *restored from the RLlib checkpoint* (an object
independent of the one the exporter read) to 1e-5; the actor's layout is the configured
MLP; per-vessel training gives one module (and one file) per vessel, with different weights.
"""

import importlib.util
import pathlib
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("ray") is None or importlib.util.find_spec("ray.rllib") is None,
    reason="ray[rllib] is not installed (the RLlib venv runs this test)")

ROOT = pathlib.Path(__file__).resolve().parents[1]
SMOKE = ["--iterations", "2", "--train-batch-size", "200", "--minibatch-size", "100", "--num-epochs", "2",
         "--max-cycles", "50", "--hidden", "16,16", "--quiet"]


@pytest.fixture(scope="module")
def train_rllib():
    import ray

    sys.path.insert(0, str(ROOT / "training"))
    import train_rllib

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)  # one Ray instance for both tests
    yield train_rllib
    ray.shutdown()
    sys.path.remove(str(ROOT / "training"))


def _restored_actions(ck: str, module_id: str, obs: np.ndarray) -> np.ndarray:
    import torch
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.rl_module import RLModule

    module = RLModule.from_checkpoint(str(pathlib.Path(ck) / "learner_group" / "learner" / "rl_module" / module_id))
    with torch.no_grad():
        out = module.forward_inference({Columns.OBS: torch.as_tensor(obs)})
    return np.clip(out[Columns.ACTION_DIST_INPUTS][:, :3].numpy().astype(np.float64), -1.0, 1.0)


def test_shared_policy_trains_checkpoints_and_exports(train_rllib, tmp_path):
    from asv_envs.rl import load_policy

    out = tmp_path / "shared.zip"
    s = train_rllib.main([*SMOKE, "--residual", "--scenario", "peng2020", "--out", str(out),
                          "--checkpoint-dir", str(tmp_path / "ck")])
    assert s["modules"] == ["shared"] and s["agents"] == [f"asv_{i}" for i in range(5)]
    assert len(s["history"]) == 2 and s["history"][-1]["env_steps"] >= 400
    assert s["export_max_abs_err"] < 1e-5
    p = load_policy(out)
    assert p.env_id == "ASVFormationResidual-v0" and p.env_kwargs == {"scenario": "peng2020"}
    assert p.obs_dim == 100 and p.act_dim == 3 and p.obs_mean is None
    assert p.metadata["actor"]["activations"] == ["tanh", "tanh", "identity"]
    assert p.metadata["trainer"] == "rllib" and p.metadata["module_id"] == "shared"
    # the policy file acts like the module restored from the last checkpoint (not the in-memory one)
    rng = np.random.default_rng(7)
    obs = rng.uniform(-1.0, 1.0, (64, 100)).astype(np.float32)
    ref = _restored_actions(s["checkpoints"][-1], "shared", obs)
    np.testing.assert_allclose(p.predict(obs), ref, atol=1e-5, rtol=0)
    assert np.ptp(ref) > 1e-3  # a non-trivial actor (a constant output would hide a layer mix-up)
    # and drives the Gymnasium env it names: joint observation (5*100,) -> joint action (15,)
    env = p.make_env()
    o, _ = env.reset(seed=0)
    a = p.predict(o)
    assert a.shape == (15,)
    np.testing.assert_allclose(a.reshape(5, 3), p.predict(o.reshape(5, 100)), atol=0)
    env.step(a)
    env.close()


def test_per_vessel_policies(train_rllib, tmp_path):
    from asv_envs.rl import load_policy

    out = tmp_path / "pv.zip"
    s = train_rllib.main([*SMOKE, "--iterations", "1", "--per-vessel", "--scenario", "random", "--n-vessels", "3",
                          "--out", str(out)])
    assert s["modules"] == ["asv_0", "asv_1", "asv_2"] and s["export_max_abs_err"] < 1e-5
    pols = [load_policy(tmp_path / f"pv_asv_{i}.zip") for i in range(3)]
    assert [q.metadata["module_id"] for q in pols] == ["asv_0", "asv_1", "asv_2"]
    assert pols[0].env_id == "ASVFormation-v0" and pols[0].env_kwargs == {"scenario": "random", "n_vessels": 3}
    obs = np.random.default_rng(1).uniform(-1, 1, (8, pols[0].obs_dim))
    assert not np.allclose(pols[0].predict(obs), pols[1].predict(obs))  # separate modules, separate weights
