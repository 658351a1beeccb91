"""Compatibility import path of the first release; the code lives in `asv_envs.adapters.envs`."""

from .adapters.envs import ASVFormationEnv, ASVFormationParallelEnv, EpisodeEndedError, parallel_env, resolve_scenario  # noqa: F401
