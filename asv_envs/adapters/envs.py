"""The single-fleet environments (import path of the first release): Gymnasium and PettingZoo adapters."""

from .episodes import EpisodeEndedError, FleetEpisodes
from .gymnasium_env import ASVFormationEnv
from .pettingzoo_env import ASVFormationParallelEnv, parallel_env

__all__ = ["ASVFormationEnv", "ASVFormationParallelEnv", "EpisodeEndedError", "FleetEpisodes", "parallel_env"]
