"""BenchMARL tasks of the formation task (`pip install asv-envs[benchmarl]`).

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from asv_envs.adapters.benchmarl_task import AsvTask

    task = AsvTask.FORMATION_RESIDUAL.get_task()              # or .get_task(config={...}), .get_from_yaml(path)
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
               seed=0, config=ExperimentConfig.get_from_yaml()).run()

Tasks (one agent per vessel, one group "asv", continuous actions, the global state for
centralised critics such as MAPPO's and MASAC's):

    FORMATION                   scenario="peng2020"
    FORMATION_RESIDUAL          scenario="peng2020", residual=True
    RANDOM_FORMATION            scenario="random" (a new scenario at every reset)
    RANDOM_FORMATION_RESIDUAL   scenario="random", residual=True

A task config is a flat dict: max_cycles (episode length in agent steps; None: the
scenario's duration), info_keys (the per-agent infos carried into the tensordicts, default
DEFAULT_INFO_KEYS; "all" for every info: about 40 % slower TorchRL steps) and any env keyword argument (`EnvConfig`, e.g. n_vessels,
disturbance, reward_weights); unknown keys are errors naming the key. The env is not
vectorised: BenchMARL runs n_envs_per_worker copies in a SerialEnv (or ParallelEnv).
Copy k made by one `get_env_fun` is seeded with seed + k, so copies do not repeat each
other's episodes. Every info value is logged by BenchMARL as its batch mean
(collection/asv/info/<key>); closest_obstacle is +inf without obstacles.
"""

from __future__ import annotations

import copy
import itertools
import math

from benchmarl.environments.common import Task, TaskClass
from torchrl.data import Composite

from ..config import EnvConfig
from ..task.reward import REWARD_TERMS
from .torchrl_env import GROUP, pettingzoo_env

ENV_NAME = "asv_envs"
DEFAULT_MAX_CYCLES = 500  # [agent steps] 50 s at dt = 0.1 s: past the formation transient of peng2020

_DEFAULTS = {
    "FORMATION": {"scenario": "peng2020"},
    "FORMATION_RESIDUAL": {"scenario": "peng2020", "residual": True},
    "RANDOM_FORMATION": {"scenario": "random"},
    "RANDOM_FORMATION_RESIDUAL": {"scenario": "random", "residual": True},
}
TASK_KEYS = ("max_cycles", "info_keys")  # task-level keys; every other key is an env keyword argument
# per-agent infos BenchMARL carries (and logs as batch means): the safety figures and every reward term
DEFAULT_INFO_KEYS = ("formation_error", "closest_vessel", "closest_obstacle", "longest_edge", "saturation",
                     *(f"reward_{k}" for k in REWARD_TERMS))


def default_config(name: str) -> dict:
    """The default config of task `name` (an AsvTask member name, case-insensitive)."""
    key = str(name).upper()
    if key not in _DEFAULTS:
        raise ValueError(f"unknown asv-envs task {name!r}; known: {sorted(_DEFAULTS)}")
    return {"max_cycles": DEFAULT_MAX_CYCLES, "info_keys": list(DEFAULT_INFO_KEYS), **_DEFAULTS[key]}


def split_config(config: dict) -> tuple[int | None, list | None, EnvConfig]:
    """(max_cycles, info_keys, EnvConfig) of a task config; unknown env keys raise TypeError naming them."""
    if not isinstance(config, dict):
        raise TypeError(f"an asv-envs task config must be a dict, got {type(config).__name__}")
    cfg = dict(config)
    max_cycles = cfg.pop("max_cycles", DEFAULT_MAX_CYCLES)
    info_keys = cfg.pop("info_keys", list(DEFAULT_INFO_KEYS))
    if info_keys == "all":
        info_keys = None
    elif isinstance(info_keys, str) or not isinstance(info_keys, (list, tuple)) or not all(isinstance(k, str) for k in info_keys):
        raise TypeError(f"info_keys must be 'all' or a list of info key names, got {info_keys!r}")
    else:
        info_keys = list(info_keys)
    if max_cycles is not None and (isinstance(max_cycles, bool) or not isinstance(max_cycles, int) or max_cycles < 1):
        raise ValueError(f"max_cycles must be a positive integer or None, got {max_cycles!r}")
    if cfg.get("render_mode") is not None:
        raise ValueError("render_mode is not supported in BenchMARL tasks (has_render is False)")
    return max_cycles, info_keys, EnvConfig.from_kwargs(**cfg)


class AsvTaskClass(TaskClass):
    """A BenchMARL TaskClass over `asv_envs.parallel_env` wrapped by TorchRL's PettingZooWrapper."""

    def __init__(self, name: str, config):
        config = default_config(name) if config is None else copy.deepcopy(dict(config))
        split_config(config)  # validate now, not inside the experiment
        super().__init__(name=name, config=config)

    def get_env_fun(self, num_envs, continuous_actions, seed, device):
        if not continuous_actions:
            raise ValueError("asv-envs tasks have continuous actions only")
        max_cycles, info_keys, env_cfg = split_config(self.config)
        kwargs = env_cfg.to_json()
        copies = itertools.count()

        def make():
            k = next(copies)
            return pettingzoo_env(return_state=True, seed=None if seed is None else seed + k, device=device,
                                  max_cycles=max_cycles, info_keys=info_keys, **kwargs)

        return make

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env) -> bool:
        return False

    def max_steps(self, env) -> int:
        max_cycles, _, env_cfg = split_config(self.config)
        steps = math.ceil(env_cfg.first_scenario.duration / env_cfg.dt - 1e-9)
        return steps if max_cycles is None else min(max_cycles, steps)

    def group_map(self, env):
        return env.group_map

    def _group_part(self, env, keep: str) -> Composite:
        spec = env.observation_spec.clone()
        for group in self.group_map(env):
            part = spec[group]
            for key in list(part.keys()):
                if key != keep:
                    del part[key]
        if "state" in spec:
            del spec["state"]
        return spec

    def observation_spec(self, env) -> Composite:
        return self._group_part(env, "observation")

    def info_spec(self, env) -> Composite:
        return self._group_part(env, "info")

    def state_spec(self, env) -> Composite:
        return Composite({"state": env.observation_spec["state"].clone()})

    def action_spec(self, env) -> Composite:
        return env.full_action_spec

    def action_mask_spec(self, env):
        return None

    @staticmethod
    def env_name() -> str:
        return ENV_NAME

    @staticmethod
    def log_info(batch) -> dict:
        """Formation error [m] of the collected batch, capped at 20 m as in the reward (mean over agents and steps)."""
        err = batch.get(("next", GROUP, "info", "formation_error"), None)
        return {} if err is None else {"collection/asv/formation_error_capped": float(err.clamp(max=20.0).mean())}


class AsvTask(Task):
    """The asv-envs BenchMARL tasks; `get_task()` without a config takes `default_config(name)`."""

    FORMATION = None
    FORMATION_RESIDUAL = None
    RANDOM_FORMATION = None
    RANDOM_FORMATION_RESIDUAL = None

    @staticmethod
    def associated_class():
        return AsvTaskClass

    def get_task(self, config=None) -> AsvTaskClass:
        return AsvTaskClass(name=self.name, config=default_config(self.name) if config is None else config)

    def get_from_yaml(self, path=None) -> AsvTaskClass:
        """The task with the config of a YAML file (flat keys as `default_config`); no path: the defaults."""
        if path is None:
            return self.get_task()
        from benchmarl.utils import _read_yaml_config

        return self.get_task(config={**default_config(self.name), **_read_yaml_config(str(path))})
