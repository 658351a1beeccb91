"""Control layer: the observer-backstepping law of Peng et al. (2020), its potentials and the policy wrapper.

`asv_envs.control.ObserverBackstepping` and `asv_envs.control.ControlParams` are
the public names; the kernels live in `asv_envs.control.law`.
"""

from .law import STATE_LEN, control_law, control_update, formation_errors, path_update
from .params import ControlParams
from .policy import ObserverBackstepping

__all__ = ["ControlParams", "ObserverBackstepping", "STATE_LEN", "control_law", "control_update", "formation_errors",
           "path_update"]
