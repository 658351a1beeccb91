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
"""

from __future__ import annotations

from numba import njit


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
