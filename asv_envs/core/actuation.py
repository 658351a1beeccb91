"""The actuate stage: from an action (or the law's force) to the force the plant receives.

Scaling and clipping live here and nowhere else. For the force-level actuator box
(`actuators="force"`, the first release's model) with normalised actions a in [-1, 1]:

- pure mode: tau = clip(a * action_scale, limits);
- residual mode: tau = clip(clip(tau_ref, limits) + (a * residual_scale) * action_scale, limits):
  the residual acts on the force the law can actually apply (under saturation the raw
  law output is often hundreds of newtons, and a residual added before the clip would
  have no authority). With a zero action this is exactly the reference law.

`limits` may be inf (no clipping); `action_scale` is the force of a unit action
(the CyberShip II limits by default), separate from the limits.

The actuator layer (env keyword `actuators`, `actuate_layer`; the force box compiles
without it, see `StepConfig.act_params`):

- "underactuated": the force box with the sway force always 0, tau = (X, 0, N); the
  action keeps 3 entries per vessel and its sway entry is ignored (the same layout as
  "force", so a force-level policy or residual transfers);
- "cybership2" / "cybership2-underactuated": the commanded force tau_cmd (the force box's
  output above: the policy's force, or the clipped law plus the residual) is allocated to
  shaft speeds and rudder angles once per control step by the QP of
  `asv_envs.core.actuators.allocate`; the commands pass the shaft lag and the rate limits
  (`actuate_step`) and the plant receives the force the actuators produce at the true
  surge speed (`produced_tau`). That produced force is st.tau, so the reference law's
  observer (which reads st.tau) is fed the force actually produced, and
  tau_cmd - tau is the force that was not produced (allocation residual plus lag).
  The allocator needs the surge speed, which is not measured: in residual mode it uses
  the law observer's estimate nu_hat; without the law (pure mode) the true surge speed,
  standing for the vessel's speed log (it never reaches the observations);
- actuator-level actions (`action_level="actuator"`, cybership2 only): a (5,) per vessel
  in [-1, 1] mapped by `normalized_to_commands` to (n1, n2, n3, delta1, delta2); in
  residual mode the action is a correction on the law's allocated commands in the same
  normalised units, c = map(clip(normalised(allocate(clip(tau_ref))) + residual_scale a)).
  Then tau_cmd is the clipped law's force (residual) or the steady-state force of the
  commands at the true speed (pure), so tau_cmd - tau is again what was not produced.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .actuators import (N_ACT, actuate_step, allocate, commands_to_normalized, normalized_to_commands,
                        produced_tau)
from .state import NU_HAT

# actuator layer modes, StepConfig.act_mode
ACT_UNDERACTUATED = 1  # force box, sway force 0
ACT_ALLOCATE = 2  # force-level action -> QP allocation -> lag and rates -> produced force
ACT_DIRECT = 3  # actuator-level action (normalised shaft speeds and rudder angles) -> lag and rates -> force




@njit(cache=True, inline="always")
def clip(x, lim):
    """x clipped to [-lim, lim]."""
    return min(max(x, -lim), lim)


@njit(cache=True)
def actuate_force(action, tau_ref, residual, residual_scale, action_scale, limits, tau):
    """Applied forces of one fleet through the force box.

    Args:
        action: (N, 3) normalised actions (already clipped to [-1, 1]).
        tau_ref: (N, 3) the reference law's output (read only in residual mode) [N, N, N m].
        residual: True for the residual mode.
        residual_scale: (3,) residual authority per DOF as a fraction of the action scale.
        action_scale: (3,) force of a unit action [N, N, N m].
        limits: (3,) actuator limits [N, N, N m] (inf: none).
        tau: (N, 3) output, the applied forces.
    """
    for i in range(action.shape[0]):
        for d in range(3):
            if residual:
                tau[i, d] = clip(clip(tau_ref[i, d], limits[d]) + action[i, d] * residual_scale[d] * action_scale[d],
                                 limits[d])
            else:
                tau[i, d] = clip(action[i, d] * action_scale[d], limits[d])


@njit(cache=True)
def effort_figures(tau, action_scale, limits, n_inner, stats, effort_col, saturation_col):
    """Add one control step's share of the effort (mean (tau / action_scale)^2) and saturation
    (fraction of DOFs at a limit) to the running per-vessel stats (N, N_STATS)."""
    for i in range(tau.shape[0]):
        for d in range(3):
            e = tau[i, d] / action_scale[d]
            stats[i, effort_col] += e * e / (3.0 * n_inner)
            if abs(tau[i, d]) >= limits[d]:
                stats[i, saturation_col] += 1.0 / (3.0 * n_inner)


@njit(cache=True)
def actuate_layer(b, mode, p, residual, dt, inp, st, task):
    """Stage 2 through the actuator layer (see the module docstring) for fleet b.

    Writes st.tau_cmd[b] (commanded force), st.act_cmd[b] (commands), st.act_x[b]
    (actuator state after dt) and st.tau[b] (the produced force the plant and the
    observer receive).

    Args:
        mode: ACT_* code; p: (N_ACT_PARAMS,) `Actuators.vector()`, or None: nothing
        (numba prunes the body; the caller then runs `actuate_force`);
        residual: the law runs inside; dt: control step [s].
    """
    if p is None:
        return
    a = inp.action[b]
    tau_ref, tau_cmd, tau, x, cmd = st.tau_ref[b], st.tau_cmd[b], st.tau[b], st.act_x[b], st.act_cmd[b]
    lim = task.limits[b]
    n = tau.shape[0]
    if mode != ACT_DIRECT:
        actuate_force(a, tau_ref, residual, inp.residual_scale, task.action_scale[b], lim, tau_cmd)
    if mode == ACT_UNDERACTUATED:
        for i in range(n):
            tau[i, 0] = tau_cmd[i, 0]
            tau[i, 1] = 0.0
            tau[i, 2] = tau_cmd[i, 2]
        return
    nu_a = np.empty(3)
    an = np.empty(N_ACT)
    for i in range(n):
        # speed the allocator knows: the observer's nu_hat with the law, else the speed log (true nu)
        for d in range(3):
            nu_a[d] = st.ctrl[b, i, NU_HAT + d] if residual else st.nu[b, i, d]
        if mode == ACT_ALLOCATE:
            allocate(tau_cmd[i], nu_a, x[i], p, cmd[i])
        else:
            if residual:  # a correction on the law's allocated commands, in normalised units
                for d in range(3):
                    tau_cmd[i, d] = clip(tau_ref[i, d], lim[d])
                allocate(tau_cmd[i], nu_a, x[i], p, cmd[i])
                commands_to_normalized(cmd[i], p, an)
                for j in range(N_ACT):
                    an[j] = clip(an[j] + a[i, j] * inp.residual_scale[0], 1.0)
            else:
                for j in range(N_ACT):
                    an[j] = a[i, j]
            normalized_to_commands(an, p, cmd[i])
            if not residual:  # the commands' steady-state force at the true speed
                X, Y, N = produced_tau(cmd[i], st.nu[b, i], p)
                tau_cmd[i, 0], tau_cmd[i, 1], tau_cmd[i, 2] = X, Y, N
        # shaft lag and rate limits over dt, then the force of the new actuator state at the true nu
        actuate_step(cmd[i], x[i], dt, p)
        X, Y, N = produced_tau(x[i], st.nu[b, i], p)
        tau[i, 0], tau[i, 1], tau[i, 2] = X, Y, N


ACTUATOR_MODELS = ("force", "underactuated", "cybership2", "cybership2-underactuated")  # env keyword `actuators`
ACTION_LEVELS = ("force", "actuator")  # env keyword `action_level`


def actuator_setup(actuators: str = "force", action_level: str = "force"):
    """The step kernel's (act_mode, act_params) and the per-vessel action size for the keywords.

    Args:
        actuators: one of ACTUATOR_MODELS; action_level: "force" (normalised tau, 3 per vessel)
            or "actuator" (normalised n1, n2, n3, delta1, delta2, 5 per vessel; cybership2 only).
    Returns:
        (act_mode, act_params or None, action size per vessel).
    """
    from .actuators import PRESETS

    if not isinstance(actuators, str) or actuators not in ACTUATOR_MODELS:
        raise ValueError(f"actuators must be one of {list(ACTUATOR_MODELS)}, got {actuators!r}")
    if not isinstance(action_level, str) or action_level not in ACTION_LEVELS:
        raise ValueError(f"action_level must be one of {list(ACTION_LEVELS)}, got {action_level!r}")
    if action_level == "actuator" and not actuators.startswith("cybership2"):
        raise ValueError(f"action_level='actuator' needs actuators='cybership2' or 'cybership2-underactuated', "
                         f"got actuators={actuators!r}")
    if actuators == "force":
        return 0, None, 3
    if actuators == "underactuated":
        return ACT_UNDERACTUATED, np.zeros(1), 3
    params = PRESETS["cybership2" if actuators == "cybership2" else "cybership2_underactuated"].vector()
    if action_level == "actuator":
        return ACT_DIRECT, params, N_ACT
    return ACT_ALLOCATE, params, 3
