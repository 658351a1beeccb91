"""asv-envs: multi-vessel CyberShip II formation control for RL and marine control.

    import gymnasium as gym, asv_envs
    env = gym.make("ASVFormation-v0")            # whole fleet, joint action
    penv = asv_envs.parallel_env(residual=True)   # PettingZoo, one agent per vessel
"""

from gymnasium.envs.registration import register, registry

from . import _kernels

_kernels.check_cache()  # before any compiled kernel is loaded: never run stale machine code

__version__ = "0.2.0"

_IDS = (("ASVFormation-v0", {}), ("ASVFormationResidual-v0", {"residual": True}),
        ("ASVFormationGainScheduled-v0", {"residual": True, "residual_mode": "gains"}),
        # underactuated variant (sway force 0): pure, and residual on the LOS reference law (asv_envs.control.los)
        ("ASVFormationUnderactuated-v0", {"actuators": "underactuated"}),
        ("ASVFormationUnderactuatedResidual-v0", {"residual": True, "actuators": "underactuated", "reference": "los"}))
for _id, _kwargs in _IDS:
    if _id not in registry:
        register(id=_id, entry_point="asv_envs.adapters.gymnasium_env:ASVFormationEnv", kwargs=_kwargs, disable_env_checker=False,
                 vector_entry_point="asv_envs.adapters.gym_vector_env:ASVFormationVectorEnv")


def parallel_env(**kwargs):
    """PettingZoo ParallelEnv of the formation task (see `asv_envs.adapters.pettingzoo_env.ASVFormationParallelEnv`)."""
    from .adapters.pettingzoo_env import ASVFormationParallelEnv

    return ASVFormationParallelEnv(**kwargs)


__all__ = ["parallel_env", "__version__"]
