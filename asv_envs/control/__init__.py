"""Control layer: the observer-backstepping law of Peng et al. (2020), its potentials and the policy wrapper.

`asv_envs.control.ObserverBackstepping` and `asv_envs.control.ControlParams` are
the public names; the kernels live in `asv_envs.control.law`.
"""

from ..core.kinematics import wrap
from .law import STATE_LEN, ControlParams, control_law, control_step, control_update, formation_errors
from .policy import ObserverBackstepping

__all__ = ["ControlParams", "ObserverBackstepping", "STATE_LEN", "control_law", "control_step", "control_update",
           "formation_errors", "wrap"]
