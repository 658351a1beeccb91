"""Compatibility import path of the first release; the code lives in `asv_envs.adapters`."""

from .adapters.envs import ASVFormationEnv, ASVFormationParallelEnv, EpisodeEndedError, parallel_env  # noqa: F401
