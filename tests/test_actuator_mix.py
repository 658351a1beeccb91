"""`train.py --actuator-mix`: several FleetVecEnvs (one per actuator layer) trained as one VecEnv."""

import pathlib
import sys

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "training"))
import train as train_script  # noqa: E402
from mixed_vec_env import ConcatVecEnv  # noqa: E402

from asv_envs.rl import load_policy  # noqa: E402
from asv_envs.task.observation import observation_layout  # noqa: E402
from asv_envs.vec_env import FleetVecEnv  # noqa: E402

KW = dict(scenario="peng2020-saturated", residual=True, residual_mode="gains")


def _roll(venv, steps=12):
    rng = np.random.default_rng(0)
    out = [venv.reset()]
    for _ in range(steps):
        venv.step_async(rng.uniform(-1, 1, size=(venv.num_envs, 3)).astype(np.float32))
        obs, rew, done, _ = venv.step_wait()
        out.append((obs, rew, done))
    return out


def test_two_parts_are_the_fleets_of_one_env():
    """Fleets 0 and 1 of a 2-fleet FleetVecEnv (seeds s, s + 1) against two 1-fleet parts seeded s and s + 1:
    identical observations, rewards and dones, in the same order (without sensor noise, random forces or
    links: those come from each part's own step generator)."""
    whole = _roll(FleetVecEnv(n_fleets=2, seed=7, **KW))
    parts = _roll(ConcatVecEnv([FleetVecEnv(n_fleets=1, seed=7, **KW), FleetVecEnv(n_fleets=1, seed=8, **KW)]))
    np.testing.assert_array_equal(whole[0], parts[0])
    for a, b in zip(whole[1:], parts[1:]):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


def test_seed_counts_fleets_over_the_parts():
    """seed(100) then reset: fleet b of the stack starts as fleet b of FleetVecEnv(n_fleets=3, seed=100)."""
    kw = {**KW, "scenario": "random"}  # the scenario itself is drawn from the fleet's seed
    v = ConcatVecEnv([FleetVecEnv(n_fleets=2, seed=0, **kw), FleetVecEnv(n_fleets=1, seed=5, **kw)])
    n = v.parts[0].n_vessels
    assert v.seed(100) == [100 + b for b in range(3) for _ in range(n)]
    np.testing.assert_array_equal(v.reset(), FleetVecEnv(n_fleets=3, seed=100, **kw).reset())
    assert len(set(v.seed(None)[::n])) == 3  # a random seed: still consecutive over the fleets


def test_attributes_and_methods_go_to_the_parts_once():
    v = ConcatVecEnv([FleetVecEnv(n_fleets=1, seed=0, **KW), FleetVecEnv(n_fleets=2, seed=1, **KW)])
    n = v.parts[0].n_vessels
    v.reset()
    assert v.get_attr("n_fleets") == [1] * n + [2] * 2 * n
    assert v.get_attr("n_fleets", np.int64(n)) == [2]  # a numpy index
    v.set_attr("marker", 7)
    assert [p.marker for p in v.parts] == [7, 7]
    with pytest.raises(ValueError, match="needs all indices"):  # the parts share their attributes
        v.set_attr("marker", 8, indices=[0])
    calls = []
    for p in v.parts:
        p.count_call = lambda p=p: calls.append(p) or p.n_fleets
    assert v.env_method("count_call") == [1] * n + [2] * 2 * n
    assert len(calls) == 2  # once per part, as FleetVecEnv runs a shared method once
    assert v.env_method("fleet_info", indices=[0, 2 * n])[1]["t"] == v.parts[1].sim.fleet_info(0)["t"]
    with pytest.raises(IndexError, match="out of range"):
        v.get_attr("n_fleets", [3 * n])


def test_the_mix_builds_an_underactuated_part_that_applies_no_sway_force():
    cfg = {**train_script.DEFAULTS, "residual": True, "residual_mode": "gains", "n_fleets": 3,
           "actuator_mix": {"underactuated": 1}}
    venv = train_script.fleet_vec_env(cfg, train_script.env_kwargs_for(cfg, training=True))
    assert isinstance(venv, ConcatVecEnv) and [p.n_fleets for p in venv.parts] == [2, 1]
    assert [p.config.actuators for p in venv.parts] == ["force", "underactuated"]
    assert venv.parts[1]._base_seed == cfg["seed"] + 2
    lay = observation_layout(residual=True, gains=True)
    col = lay["gains"][0] + 1  # the applied sway force tau_y / scale
    n = venv.parts[0].n_vessels
    obs = _roll(venv, 5)[-1][0]
    assert np.all(obs[2 * n:, col] == 0.0)  # the underactuated fleet
    assert np.abs(obs[:2 * n, col]).max() > 1e-3  # the others


@pytest.mark.parametrize("mix, msg", [({"underactuated": 3}, "leave at least one"), ({"underactuated": 0}, ">= 1"),
                                      ([1], "JSON object"), ({"underactuated": True}, ">= 1")])
def test_bad_mixes_are_named(mix, msg):
    cfg = {**train_script.DEFAULTS, "residual": True, "n_fleets": 3, "actuator_mix": mix}
    with pytest.raises(SystemExit, match=msg):
        train_script.actuator_mix(cfg)


def test_training_cli_with_a_mix_records_it(tmp_path):
    out = tmp_path / "m.zip"
    cfg = train_script.resolve(["--residual", "--residual-mode", "gains", "--distribution", "suite", "--n-fleets", "2",
                                "--actuator-mix", '{"underactuated": 1}', "--n-steps", "32", "--batch-size", "320",
                                "--n-epochs", "1", "--total-timesteps", "320", "--quiet", "--out", str(out)])
    train_script.train(cfg, command="test")
    p = load_policy(out)
    assert p.metadata["settings"]["actuator_mix"] == {"underactuated": 1}
    assert "actuators" not in p.env_kwargs  # the policy's env is the fully actuated one; the case sets the layer


def test_a_mix_with_the_centralised_env_is_refused_before_anything_is_built():
    cfg = {**train_script.DEFAULTS, "residual": True, "centralised": True, "actuator_mix": {"underactuated": 1}}
    with pytest.raises(SystemExit, match="parameter sharing"):
        train_script.make_training_env(cfg)
