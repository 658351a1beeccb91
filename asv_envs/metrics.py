"""Episode metrics of the formation task, from per-step ground truth (one implementation).

`step_record(info, ...)` turns an env's info of one agent step into the numbers the
metrics need; `stack(steps)` stacks them; `episode_metrics(...)` computes success,
failure reasons, formation RMS and maximum after the transient, formation RMS by
phase (transient to STATIC_PHASE, static line after it), path-speed error, safety
minima, broken-edge steps, effort and saturation. Used by the controller benchmark and
`training/evaluate.py`; the formation statistics of the SB3 vec env's infos use the
same TRANSIENT. Lost vessels (faults) are left out of the formation figures.
"""

from __future__ import annotations

import math

import numpy as np

from .config import STATIC_PHASE, TRANSIENT
from .core.state import ST_EFFORT

__all__ = ["STATIC_PHASE", "TIME_EPS", "TRANSIENT", "episode_metrics", "stack", "step_record"]

TIME_EPS = 1e-6  # [s] "strictly after X" is t > X + TIME_EPS (t accumulates control_dt: 20 s may read 20.000000000004)


def step_record(info, terms, w_effort, env):
    if terms is None:
        effort = np.zeros(len(info["formation_error"]))
    elif w_effort > 0:
        effort = -np.asarray(terms["effort"], dtype=np.float64) / w_effort
    else:  # weight 0: the kernel's figure is not in the reward; read it where the reward reads it
        effort = env.unwrapped.sim.state.stats[0, :, ST_EFFORT].copy()
    err = np.asarray(info["formation_error"], dtype=np.float64).copy()
    if "lost" in info:  # a lost vessel has no formation target any more
        err[np.asarray(info["lost"], dtype=bool)] = np.nan
    return {
        "t": info["t"], "theta": info["theta"], "formation_error": err,
        "min_pair": float(np.min(info["min_pair_step"])), "min_clear": float(np.min(info["min_obstacle_clearance_step"])),
        "max_edge": float(np.max(info["max_edge_step"])), "saturation": float(np.mean(info["saturation"])),
        "effort": float(np.mean(effort)), "diverged": bool(info["diverged"]), "first": terms is None,
    }


def stack(steps):
    return {k: np.array([s[k] for s in steps]) for k in steps[0]}


def episode_metrics(st: dict, sc, dt: float, terminated: bool) -> dict:
    """Metrics of one episode from per-step ground truth.

    Args:
        st: per agent step (index 0 = the reset): t, theta, formation_error (T, N)
            [m], min_pair, min_clear, max_edge (extrema over the step's inner
            control steps, on the true state) [m], saturation and effort (fleet
            mean over the step), diverged.
        sc: the episode's Scenario (radii, u_s, obstacles, edges).
        dt: agent step [s].
    Returns:
        dict: success (no collision: pair < R; no obstacle entry: clearance < 0; no
        broken edge: edge > R_bar_m; no divergence; i.e. the episode ran to its
        end without ever breaking a constraint), failure (reasons), formation_rms,
        formation_max (over vessels and steps with t > TRANSIENT; NaN if the
        episode ended before), formation_n (the number of finite error samples,
        vessel x step, behind formation_rms: a pooled RMS over episodes is
        sqrt(sum(n * rms^2) / sum(n))), formation_rms_mid (TRANSIENT < t <=
        STATIC_PHASE), formation_rms_static (t > STATIC_PHASE; both NaN without a
        finite sample in the window), path_speed_error (mean over steps of
        |theta_dot - u_s|, theta_dot the step's finite difference), closest_pair,
        closest_obstacle (min clearance to the discs; inf without obstacles),
        longest_edge, broken_edge_steps (agent steps after the reset whose longest
        edge exceeds R_bar_m), effort (time and fleet mean of mean_d (tau_d / limit_d)^2,
        over inner control steps), saturation (time mean fraction of saturated
        DOF), duration reached, terminated.
    """
    t = st["t"]
    after = t > TRANSIENT + TIME_EPS  # strictly after
    static = t > STATIC_PHASE + TIME_EPS
    err = st["formation_error"]  # (T, N) [m]; NaN: a lost vessel
    closest_pair = float(np.min(st["min_pair"]))
    closest_obst = float(np.min(st["min_clear"])) if len(sc.obstacles) else math.inf
    longest = float(np.max(st["max_edge"])) if sc.edges else 0.0
    diverged = bool(np.any(st["diverged"]))
    reasons = []
    if closest_pair < sc.radii.R:
        reasons.append("collision")
    if len(sc.obstacles) and closest_obst < 0.0:
        reasons.append("obstacle")
    if sc.edges and longest > sc.radii.R_bar_m:
        reasons.append("edge")
    if diverged:
        reasons.append("diverged")
    if terminated and not reasons:
        reasons.append("terminated")
    theta_dot = np.diff(st["theta"]) / dt
    later = ~st["first"]
    return {
        "success": int(not reasons),
        "failure": "+".join(reasons),
        "duration": float(t[-1]),
        "terminated": int(bool(terminated)),
        "formation_rms": float(np.sqrt(np.nanmean(err[after] ** 2))) if after.any() else math.nan,
        "formation_max": float(np.nanmax(err[after])) if after.any() else math.nan,
        "formation_n": int(np.count_nonzero(np.isfinite(err[after]))),
        "formation_rms_mid": _rms(err[after & ~static]),
        "formation_rms_static": _rms(err[static]),
        "path_speed_error": float(np.mean(np.abs(theta_dot - sc.u_s))) if len(theta_dot) else math.nan,
        "closest_pair": closest_pair,
        "closest_obstacle": closest_obst,
        "longest_edge": longest,
        "broken_edge_steps": int(np.count_nonzero(st["max_edge"][later] > sc.radii.R_bar_m)) if sc.edges else 0,
        "effort": float(np.mean(st["effort"][later])) if later.any() else math.nan,
        "saturation": float(np.mean(st["saturation"][later])) if later.any() else math.nan,
    }


def _rms(e) -> float:
    """RMS of the finite entries of e [m]; NaN if there is none."""
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e**2))) if e.size else math.nan
