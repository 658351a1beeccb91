"""TorchRL environments of the formation task (`pip install asv-envs[torchrl]`).

    from asv_envs.adapters.torchrl_env import pettingzoo_env, gym_env
    env = pettingzoo_env(residual=True, seed=0)   # PettingZooWrapper, group "asv", with "state"
    env = gym_env("ASVFormation-v0", seed=0)      # GymWrapper with the numeric infos registered

Both pass `torchrl.envs.utils.check_env_specs`. `import asv_envs` does not import torch.

The PettingZoo env is wrapped as it is: TorchRL stacks the agents "asv_0" ... "asv_{N-1}"
into one group "asv" (observation (N, D), action (N, 3), reward (N, 1), and the per-agent
infos under ("asv", "info"), every value float32). All agents end together (the fleet
terminates or is truncated as a whole), so no agent mask is needed (use_mask=False).
closest_obstacle is +inf in a scenario without obstacles (no clearance to measure);
TorchRL carries it as it is. TorchRL writes each info value of each agent as its own tensor
at every step; `info_keys=[...]` keeps only those infos (`InfoSubset`) for faster steps.

TorchRL's default Gym info reader needs every info value to be a numpy array and fails on
the Gym env's Python floats and its nested reward_terms dict; `GymInfoReader` reads the
Gym info instead: every value as float32 of a fixed shape, reward_terms flattened into
reward_<term> keys (the PettingZoo names).
"""

from __future__ import annotations

import numpy as np
import torch
from pettingzoo.utils import BaseParallelWrapper
from torchrl.data import Composite, Unbounded
from torchrl.envs import GymWrapper, PettingZooWrapper
from torchrl.envs.gym_like import BaseInfoDictReader

GROUP = "asv"  # TorchRL's group of the agents asv_0 ... asv_{N-1} (the name before the last "_")


def flat_info(info: dict) -> dict:
    """A Gym info with nested dicts flattened: reward_terms[k] -> reward_<k>, others -> <key>_<k>.

    Entries of a nested dict whose name is also a top-level key (reward_terms["formation_error"])
    are left out: they repeat that key.
    """
    out = {}
    for k, v in info.items():
        if isinstance(v, dict):
            for kk, vv in v.items():
                if kk not in info:
                    out[f"reward_{kk}" if k == "reward_terms" else f"{k}_{kk}"] = vv
        else:
            out[k] = v
    return out


class GymInfoReader(BaseInfoDictReader):
    """Writes the numeric Gym info of an asv-envs env into the tensordict (float32, fixed shapes).

    Args:
        example: an info dict of the env (e.g. the one reset() returned); its keys and
            shapes fix the spec. A later info that lacks a key is a KeyError naming it.
    """

    def __init__(self, example: dict, device="cpu"):
        flat = flat_info(example)
        self.keys = list(flat)
        self._spec = Composite(
            {k: Unbounded(shape=np.shape(v), dtype=torch.float32, device=device) for k, v in flat.items()}, shape=()
        )

    def __call__(self, info_dict, tensordict):
        flat = flat_info(info_dict)
        for k in self.keys:
            if k not in flat:
                raise KeyError(f"the env's info lacks {k!r}, present at reset; infos must keep every key")
            tensordict.set(k, torch.as_tensor(np.asarray(flat[k], dtype=np.float32), device=tensordict.device))
        return tensordict

    @property
    def info_spec(self):
        return self._spec


class InfoSubset(BaseParallelWrapper):
    """A PettingZoo parallel env whose per-agent infos keep only `keys` (in that order).

    TorchRL's PettingZooWrapper writes every info value of every agent as its own tensor at
    every step; with all ~23 keys that is about 40 % of a TorchRL step. Keys are checked
    against the env's infos at the first reset (an unknown key is a ValueError naming it).
    """

    def __init__(self, env, keys):
        super().__init__(env)
        self.keys = tuple(keys)
        self._checked = False

    def _filter(self, infos):
        if not self._checked and infos:
            have = next(iter(infos.values()))
            bad = [k for k in self.keys if k not in have]
            if bad:
                raise ValueError(f"info_keys {bad} are not infos of the env; infos: {sorted(have)}")
            self._checked = True
        return {a: {k: info[k] for k in self.keys} for a, info in infos.items()}

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        return obs, self._filter(infos)

    def step(self, actions):
        obs, rew, term, trunc, infos = self.env.step(actions)
        return obs, rew, term, trunc, self._filter(infos)


def pettingzoo_env(*, return_state: bool = True, seed=None, device="cpu", max_cycles=None, info_keys=None,
                   **kwargs) -> PettingZooWrapper:
    """`asv_envs.parallel_env(max_cycles=max_cycles, **kwargs)` as a TorchRL env (agents grouped as "asv").

    Args:
        return_state: add the global state (the concatenated observations) as "state".
        seed: seed of the first reset (later resets continue the generator).
        device: torch device of the tensordicts.
        max_cycles: truncate episodes after this many steps (None: the scenario's duration).
        info_keys: None (every info) or the per-agent info keys to keep (faster steps; see `InfoSubset`).
        **kwargs: env keyword arguments (`EnvConfig`).
    """
    from . import pettingzoo_env as pz

    env = pz.ASVFormationParallelEnv(max_cycles=max_cycles, **kwargs)
    if info_keys is not None:
        if isinstance(info_keys, str) or not all(isinstance(k, str) for k in info_keys):
            raise TypeError(f"info_keys must be None or a list of info key names, got {info_keys!r}")
        env = InfoSubset(env, info_keys)
    return PettingZooWrapper(env, return_state=return_state, use_mask=False, seed=seed, device=device)


def gym_env(env_id: str = "ASVFormation-v0", *, infos: bool = True, seed=None, device="cpu", **kwargs) -> GymWrapper:
    """`gymnasium.make(env_id, **kwargs)` as a TorchRL GymWrapper, with `GymInfoReader` if infos."""
    import gymnasium as gym

    import asv_envs  # noqa: F401  (registers the ids)

    env = gym.make(env_id, **kwargs)
    wrapped = GymWrapper(env, device=device)
    if infos:
        _, example = env.reset(seed=0)
        wrapped.set_info_dict_reader(GymInfoReader(example, device=device))
    if seed is not None:
        wrapped.set_seed(seed)
    return wrapped
