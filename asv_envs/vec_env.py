"""Compatibility import path of the first release; the code lives in `asv_envs.adapters.sb3_vec_env (needs stable-baselines3)`."""

from .adapters.sb3_vec_env import FleetVecEnv  # noqa: F401
