"""The policy-file export of training/train_benchmarl.py (skipped without benchmarl).

The exported numpy actor (asv_envs.rl.load_policy, no torch) must give the BenchMARL torch
policy's deterministic action (TanhNormal: tanh of the actor's loc output) to 1e-5, on
random observations and on the observations of the env the file names.
"""

from __future__ import annotations

import json
import pathlib
import sys
import zipfile

import numpy as np
import pytest

pytest.importorskip("benchmarl")

TRAINING = pathlib.Path(__file__).resolve().parents[1] / "training"


@pytest.fixture(scope="module")
def tb():
    sys.path.insert(0, str(TRAINING))
    try:
        import train_benchmarl
    finally:
        sys.path.pop(0)
    return train_benchmarl


def _torch_policy_out(exp, obs):
    """(action, loc) of the BenchMARL loss policy in deterministic mode for per-agent observations (M, N, D)."""
    import torch
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    pol = exp.algorithm.get_policy_for_loss("asv")
    o = torch.as_tensor(obs, dtype=torch.float32)
    td = TensorDict({"asv": TensorDict({"observation": o}, batch_size=o.shape[:2])}, batch_size=o.shape[:1])
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        out = pol(td)
    return out.get(("asv", "action")).numpy().astype(np.float64), out.get(("asv", "loc")).numpy().astype(np.float64)


@pytest.mark.parametrize("algo,task,env_id", [("mappo", "formation_residual", "ASVFormationResidual-v0"),
                                              ("ippo", "formation", "ASVFormation-v0"),
                                              ("masac", "formation_residual", "ASVFormationResidual-v0")])
def test_exported_actor_matches_torch_policy(tb, algo, task, env_id, tmp_path):
    from asv_envs.rl import load_policy

    argv = ["--algo", algo, "--task", task, "--frames", "200", "--frames-per-batch", "100", "--n-envs", "2",
            "--max-cycles", "20", "--env-kwargs", '{"sensor_noise": [0.01, 0.005]}', "--out", str(tmp_path / "run"), "--no-export"]
    args = tb.parse_args(argv)
    exp, rec, task_cfg = tb.build(args)
    exp.run()  # a few updates, so the weights are not the initial ones
    path = tmp_path / f"{algo}.zip"
    meta = tb.export_policy(path, exp, args, task_cfg, command="test", total_timesteps=rec.frames)

    with zipfile.ZipFile(path) as z:
        assert sorted(z.namelist()) == ["actor.npz", "metadata.json"]  # numpy only, no SB3 members
        stored = json.loads(z.read("metadata.json"))
    assert stored == json.loads(json.dumps(meta))
    assert stored["algo"] == f"benchmarl-{algo}" and stored["env_id"] == env_id and stored["actor"]["squash"] is True
    assert stored["env_kwargs"]["sensor_noise"] == [0.01, 0.005] and stored["env_kwargs"]["scenario"] == "peng2020"
    assert "max_cycles" not in stored["env_kwargs"] and "info_keys" not in stored["env_kwargs"]
    assert stored["env_kwargs"].get("residual", False) is (env_id == "ASVFormationResidual-v0")
    assert stored["train_max_cycles"] == 20 and stored["total_timesteps"] == 200

    p = load_policy(path)
    N = 5  # vessels of peng2020
    assert p.act_dim == 3 and p.obs_mean is None
    with pytest.raises(ValueError, match="no SB3 model"):
        p.sb3_model(trust=True)

    # random observations, also near 0 where the tanh layers are not saturated
    rng = np.random.default_rng(1)
    obs = rng.uniform(-10.0, 10.0, (64, N, p.obs_dim)).astype(np.float32)
    obs[:32] *= 0.05
    act, loc = _torch_policy_out(exp, obs)
    np.testing.assert_allclose(act, np.tanh(loc), atol=1e-6)  # TanhNormal on [-1, 1]: deterministic = tanh(loc)
    got = p.predict(obs.reshape(-1, p.obs_dim)).reshape(act.shape)
    np.testing.assert_allclose(got, act, atol=1e-5, rtol=0)
    assert np.ptp(act) > 1e-3  # the actions differ between observations: the comparison is not vacuous

    # the env the file names: its joint observation (N * D,) -> the joint action, vessel-major
    env = p.make_env()
    ob, _ = env.reset(seed=3)
    joint = p.predict(ob)
    ref, _ = _torch_policy_out(exp, ob.reshape(1, N, p.obs_dim))
    np.testing.assert_allclose(joint, ref.reshape(-1), atol=1e-5, rtol=0)
    env.close()


def test_policy_file_algo_names_stay_strict():
    from asv_envs.adapters.policy_file import ALGOS, PolicyFileError, _check_metadata

    assert {"benchmarl-mappo", "benchmarl-ippo", "benchmarl-masac"} <= set(ALGOS)
    meta = {"format_version": 2, "env_id": "ASVFormation-v0", "env_kwargs": {}, "actor": {"activations": ["identity"]}}
    _check_metadata({**meta, "algo": "benchmarl-mappo"})
    for bad in ("benchmarl-qmix", "BENCHMARL-MAPPO", "mappo"):
        with pytest.raises(PolicyFileError, match="algo"):
            _check_metadata({**meta, "algo": bad})
