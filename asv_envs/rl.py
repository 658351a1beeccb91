"""Compatibility import path of the first release; the code lives in `asv_envs.adapters.policy_file`."""

from .adapters.policy_file import Policy, load_policy, save_policy  # noqa: F401
from .adapters.switched_policy import SwitchedGainsPolicy, load_switched  # noqa: F401,E402
