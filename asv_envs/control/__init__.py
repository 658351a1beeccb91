"""Control layer: the observer-backstepping law of Peng et al. (2020), its potentials and the policy wrapper.

`asv_envs.control.ObserverBackstepping` and `asv_envs.control.ControlParams` are
the public names; the kernels live in `asv_envs.control.law`. The underactuated
variant's reference controller (sway unactuated) is `LOSFormation` with gains
`LOSParams`; its kernels live in `asv_envs.control.los`.
"""

from .law import STATE_LEN, control_law, control_update, formation_errors, path_update
from .los import LOSFormation, LOSParams
from .params import ControlParams
from .policy import ObserverBackstepping

__all__ = [
           "STATE_LEN",
           "ControlParams",
           "LOSFormation",
           "LOSParams",
           "ObserverBackstepping",
           "control_law",
           "control_update",
           "formation_errors",
           "path_update",
]
