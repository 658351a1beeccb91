"""Reward of the formation task: the weights of its terms, the reward kernel and its generated table."""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np
from numba import njit

from .. import _validate as V
from ..core.state import R_BAR, R_BAR_M, R_COLLISION, R_M, R_OBSTACLE_MARGIN, ST_EFFORT, ST_MAX_EDGE, ST_MIN_CLEARANCE, ST_MIN_PAIR
from .guidance import formation_scale
from .safety import accumulate_safety, broken_edges, reset_safety


@dataclasses.dataclass(frozen=True)
class RewardWeights:
    """Weights of the per-agent reward terms (see the env docstrings)."""

    formation: float = 1.0  # per metre of position error to eta_des
    path: float = 0.1  # per unit of |theta_dot - u_s| / u_s
    effort: float = 0.01  # per unit of mean (tau / scale)^2
    # terminal penalties: large enough that ending the episode never beats the formation cost it avoids
    collision: float = 500.0  # when closer than R to another vessel
    obstacle: float = 500.0  # when inside an obstacle
    edge: float = 5.0  # per incident graph edge longer than R_bar_m
    divergence: float = 500.0  # when the state diverges numerically (at least the collision penalty)
    # dense shaping inside the bands of the law's own potentials (default off: the first release's reward);
    # each is -w x^2 with x in [0, 1] the depth of the band reached during the agent step
    proximity: float = 0.0  # nearest other vessel inside (R, R_bar): x = (R_bar - d) / (R_bar - R)
    clearance: float = 0.0  # nearest obstacle inside its margin: x = (margin - clearance) / margin
    stretch: float = 0.0  # longest incident edge inside (R_m, R_bar_m): x = (d - R_m) / (R_bar_m - R_m)
    # precision shaping (default off): -w log(1 + e / PRECISION_SCALE), e the formation error; its slope
    # 1 / (PRECISION_SCALE + e) makes centimetres count where the linear formation term hardly sees them
    precision: float = 0.0
    # the same, only while the formation pattern does not move (a_dot = 0: the paper's static line after
    # 210 s, a constant formation), where the formation is feasible exactly and centimetres are what is left
    static_precision: float = 0.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, V.real(f"RewardWeights.{f.name}", getattr(self, f.name), nonneg=True, hi=1e6))


# ----------------------------------------------------------------------------- the reward kernel

# per-agent reward terms, in the kernel's order (RewardOut.terms[k]); the last row is the formation error [m]
REWARD_TERMS = ("formation", "path", "effort", "collision", "obstacle", "edge", "divergence", "proximity", "clearance",
                "stretch", "precision", "static_precision")
T_FORMATION_ERROR = len(REWARD_TERMS)
FORMATION_CAP = 20.0  # [m] the formation term's error is capped here (also the precision term's)
PRECISION_SCALE = 0.01  # [m] the precision term's error scale
PATH_CAP = 10.0  # the path term's relative speed error is capped here
EFFORT_CAP = 10.0  # the effort term's mean (tau / action_scale)^2 is capped here (tau is unbounded without limits)

# what each term means, for the generated tables: (term, weight field, value)
TERM_DOCS = (
    ("formation", "formation", "−w × ‖p_i − p_i,des‖ [m] (error capped at 20 m)"),
    ("path", "path", "−w × \\|theta_dot − u_s\\| / u_s (shared by the fleet, capped at 10)"),
    ("effort", "effort", "−w × mean (tau / action scale)² over the inner steps (capped at 10)"),
    ("collision", "collision", "−w when closer than R to another vessel (terminates)"),
    ("obstacle", "obstacle", "−w when inside an obstacle (terminates)"),
    ("edge", "edge", "−w per incident graph edge longer than R_bar_m"),
    ("divergence", "divergence", "−w when the state diverges numerically (terminates)"),
    ("proximity", "proximity", "−w × x², x = (R_bar − d) / (R_bar − R) clipped to [0, 1], d the nearest other vessel during the step"),
    ("clearance", "clearance", "−w × x², x = (margin − c) / margin clipped to [0, 1], c the clearance to the nearest obstacle"),
    ("stretch", "stretch", "−w × x², x = (l − R_m) / (R_bar_m − R_m) clipped to [0, 1], l the longest incident edge"),
    ("precision", "precision", "−w × log(1 + ‖p_i − p_i,des‖ / 0.01 m) (error capped at 20 m): centimetre-level shaping"),
    ("static_precision", "static_precision", "the same, only while the formation pattern does not move (a_dot = 0)"),
)


class RewardOut(NamedTuple):
    reward: np.ndarray  # (B, N) per-agent reward (0 for inactive fleets)
    terms: np.ndarray  # (len(REWARD_TERMS) + 1, B, N): the terms, then the formation error [m]
    flags: np.ndarray  # (2, B, N) bool: collision, obstacle
    broken: np.ndarray  # (B, N) int64 broken incident edges
    terminated: np.ndarray  # (B,) bool
    truncated: np.ndarray  # (B,) bool


def reward_out(B, N) -> RewardOut:
    return RewardOut(np.empty((B, N)), np.empty((len(REWARD_TERMS) + 1, B, N)), np.empty((2, B, N), dtype=np.bool_),
                     np.empty((B, N), dtype=np.int64), np.empty(B, dtype=np.bool_), np.empty(B, dtype=np.bool_))


def weight_vector(w: RewardWeights) -> np.ndarray:
    """The weights in REWARD_TERMS order, for the kernel."""
    return np.array([getattr(w, name) for name in REWARD_TERMS], dtype=np.float64)


@njit(cache=True)
def formation_error(eta, eta_des, out):
    """out[i] = planar distance of vessel i to its formation target [m]."""
    for i in range(eta.shape[0]):
        dx = eta[i, 0] - eta_des[i, 0]
        dy = eta[i, 1] - eta_des[i, 1]
        out[i] = math.sqrt(dx * dx + dy * dy)


@njit(cache=True)
def band_depth(lo, hi, v):
    """x^2 with x = (v - lo) / (hi - lo) clipped to [0, 1]: how deep v reached into the band from lo to hi."""
    x = (v - lo) / (hi - lo)  # v = inf (no other vessel, no obstacle) gives -inf
    if not x > 0.0:  # also NaN
        return 0.0
    return 1.0 if x > 1.0 else x * x


@njit(cache=True)
def truth_figures(eta, eta_des, adj, obst, stats, err):
    """One fleet's ground-truth figures at poses eta (N, 3), for its info, in one compiled call.

    stats (N, N_STATS): the safety figures of eta alone (`accumulate_safety` from the start
    values of `reset_safety`); err (N,): each vessel's `formation_error` to eta_des [m].
    """
    reset_safety(stats)
    accumulate_safety(eta, adj, obst, stats)
    formation_error(eta, eta_des, err)


@njit(cache=True)
def rewards(st, task, net, agent_dt, theta0, active, w, out, done):
    """Per-vessel reward terms (see `TERM_DOCS`), termination and truncation of every fleet.

    A lost vessel (faults) has no formation, edge or stretch terms (its edges dropped); it still
    collides and keeps its proximity and clearance terms: it stays a physical obstacle.

    Args:
        st, task: the FleetState and FleetTask after the agent step; net: links and faults.
        agent_dt: agent step [s]; theta0: (B,) theta at its start; active: (B,) bool.
        w: (len(REWARD_TERMS),) weights; out: RewardOut to fill; done: (B,) bool, updated.
    """
    fleet_rewards(0, st.eta.shape[0], st, task, net, agent_dt, theta0, active, w, out, done)


@njit(cache=True)
def fleet_rewards(b0, b1, st, task, net, agent_dt, theta0, active, w, out, done):
    """`rewards` of fleets b0 to b1 - 1 only (the parallel step rewards each fleet on its own thread)."""
    n = st.eta.shape[1]
    for b in range(b0, b1):
        err = out.terms[T_FORMATION_ERROR, b]
        formation_error(st.eta[b], st.eta_des[b], err)
        radii = task.radii[b]
        broken_edges(st.eta[b], task.adj[b], radii[R_BAR_M], out.broken[b])
        u_s = task.u_s[b]
        path_err = abs((st.theta[b] - theta0[b]) / agent_dt - u_s) / u_s
        path_err = PATH_CAP if path_err > PATH_CAP else path_err
        div = st.diverged[b] and active[b]
        _, adot = formation_scale(task.scale_fn[b], st.t[b])
        still = 1.0 if adot == 0.0 else 0.0  # the formation pattern does not move
        hit = div
        for i in range(n):
            stats = st.stats[b, i]
            col = stats[ST_MIN_PAIR] < radii[R_COLLISION]
            obs = stats[ST_MIN_CLEARANCE] < 0.0
            # an edge broken during the step but not at its end still counts once
            nb = out.broken[b, i]
            if nb == 0 and stats[ST_MAX_EDGE] > radii[R_BAR_M]:
                nb = 1
            out.broken[b, i] = nb
            e = err[i]
            stretch = band_depth(radii[R_M], radii[R_BAR_M], stats[ST_MAX_EDGE])
            if net is not None:
                if net.faults.lost[b, i]:
                    e = 0.0
                    nb = 0
                    stretch = 0.0
                    out.broken[b, i] = 0
            effort = stats[ST_EFFORT]
            ec = FORMATION_CAP if e > FORMATION_CAP else e
            out.terms[0, b, i] = -w[0] * ec
            out.terms[1, b, i] = -w[1] * path_err
            out.terms[2, b, i] = -w[2] * (EFFORT_CAP if effort > EFFORT_CAP else effort)
            out.terms[3, b, i] = -w[3] * (1.0 if col else 0.0)
            out.terms[4, b, i] = -w[4] * (1.0 if obs else 0.0)
            out.terms[5, b, i] = -w[5] * nb
            out.terms[6, b, i] = -w[6] * (1.0 if div else 0.0)
            out.terms[7, b, i] = -w[7] * band_depth(radii[R_BAR], radii[R_COLLISION], stats[ST_MIN_PAIR])
            out.terms[8, b, i] = -w[8] * band_depth(radii[R_OBSTACLE_MARGIN], 0.0, stats[ST_MIN_CLEARANCE])
            out.terms[9, b, i] = -w[9] * stretch
            prec = math.log1p(ec / PRECISION_SCALE)  # both precision terms' value
            out.terms[10, b, i] = -w[10] * prec
            out.terms[11, b, i] = -w[11] * still * prec
            out.flags[0, b, i] = col
            out.flags[1, b, i] = obs
            hit = hit or col or obs
            r = 0.0
            for k in range(len(REWARD_TERMS)):
                r += out.terms[k, b, i]
            out.reward[b, i] = r if active[b] else 0.0
        out.terminated[b] = active[b] and hit
        out.truncated[b] = active[b] and not out.terminated[b] and st.t[b] >= task.duration[b] - 1e-9
        done[b] = done[b] or out.terminated[b] or out.truncated[b]


def reward_table(w: RewardWeights | None = None) -> str:
    """The Markdown table of the reward terms with their default weights (README, env docstrings)."""
    w = RewardWeights() if w is None else w
    rows = ["| term | weight w | value per agent step |", "|---|---:|---|"]
    for term, field, text in TERM_DOCS:
        rows.append(f"| {term} | {getattr(w, field):g} | {text} |")
    return "\n".join(rows)
