"""Safety figures of the formation task: pair, edge and obstacle distances, in one place.

The step kernel accumulates them over every control step (minimum pair distance,
maximum incident edge, minimum obstacle clearance per vessel), the envs report
them in `info`, the reproduction and the metrics record them, and scenarios check
their start poses with them. Distances are planar and true (never measured).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..core.neighbours import sweep_close_pairs
from ..core.state import N_STATS, ST_MAX_EDGE, ST_MIN_CLEARANCE, ST_MIN_PAIR


@njit(cache=True, inline="always")
def pair_distance(eta, i, j):
    """Planar distance between vessels i and j of an (N, 3) pose array [m]."""
    return math.hypot(eta[i, 0] - eta[j, 0], eta[i, 1] - eta[j, 1])


@njit(cache=True, inline="always")
def obstacle_clearance(eta, i, obst, k):
    """Clearance of vessel i to the disc of obstacle k (negative inside) [m]."""
    return math.hypot(eta[i, 0] - obst[k, 0], eta[i, 1] - obst[k, 1]) - obst[k, 2]


# relative margin of the cheap test in `accumulate_safety`: a pair with dx^2 + dy^2 > m^2 (1 + margin)
# is farther than m even after the roundings of dx^2 + dy^2, m^2 and hypot (each < 1e-15 relative)
_SKIP_MARGIN = 1e-9


@njit(cache=True, inline="always")
def _fold_pairs_all(eta, adj, stats, i):
    """Vessel i's pair and edge figures over every other vessel (see `accumulate_safety`)."""
    n = eta.shape[0]
    for j in range(n):
        if j != i:
            m = stats[i, ST_MIN_PAIR]
            dx = eta[i, 0] - eta[j, 0]
            dy = eta[i, 1] - eta[j, 1]
            if adj[i, j] == 0.0 and dx * dx + dy * dy > m * m * (1.0 + _SKIP_MARGIN):
                continue  # farther than the running minimum, and no edge
            dd = pair_distance(eta, i, j)
            stats[i, ST_MIN_PAIR] = min(m, dd)
            if adj[i, j] != 0.0:
                stats[i, ST_MAX_EDGE] = max(stats[i, ST_MAX_EDGE], dd)


@njit(cache=True, inline="always")
def _fold_obstacles(eta, obst, stats, i):
    for k in range(obst.shape[0]):
        if obst[k, 2] > 0.0:
            stats[i, ST_MIN_CLEARANCE] = min(stats[i, ST_MIN_CLEARANCE], obstacle_clearance(eta, i, obst, k))


@njit(cache=True)
def accumulate_safety(eta, adj, obst, stats):
    """Fold the figures of poses eta (N, 3) into the running per-vessel stats (N, N_STATS).

    stats[i, ST_MIN_PAIR] becomes min(itself, distance to the nearest other vessel),
    stats[i, ST_MAX_EDGE] max(itself, longest incident graph edge), stats[i,
    ST_MIN_CLEARANCE] min(itself, clearance to the nearest obstacle). obst is (K, 3)
    with radius 0 marking an empty slot.

    The distance of a pair that is neither a graph edge nor able to lower the running
    minimum (its squared distance beyond the minimum's square with a margin) is not
    evaluated: the minimum is the same as over every pair, at a fraction of the cost
    for large fleets (a vessel's nearest neighbour is usually known from the last step).
    """
    for i in range(eta.shape[0]):
        _fold_pairs_all(eta, adj, stats, i)
        _fold_obstacles(eta, obst, stats, i)


@njit(cache=True)
def accumulate_safety_near(eta, adj, obst, stats, pairs, cutoff):
    """`accumulate_safety` for large fleets, with the same figures: a sweep finds the pairs closer
    than cutoff [m] (`asv_envs.core.neighbours.sweep_close_pairs`, into the `FleetPairs` pairs);
    a vessel whose running minimum is within the cutoff takes its pair figure from those and its
    edge figure from its adjacency list (pairs.adjl, a superset of the current edges), any other
    vessel (e.g. at the first control step of an agent step, whose minimum starts at inf) scans
    every vessel. Minima and maxima do not depend on the order, so the results are identical.
    """
    # the sweep's cutoff has a margin over the gate below: a pair with hypot < cutoff always has
    # dx^2 + dy^2 < (cutoff (1 + 1e-9))^2 despite its roundings
    sweep_close_pairs(eta, cutoff * (1.0 + _SKIP_MARGIN), pairs.order, pairs.cnt, pairs.close)
    for i in range(eta.shape[0]):
        if stats[i, ST_MIN_PAIR] <= cutoff:  # every pair that can lower it is in the sweep's list
            m = stats[i, ST_MIN_PAIR]
            for v in range(pairs.cnt[i]):
                m = min(m, pair_distance(eta, i, pairs.close[i, v]))
            for u in range(pairs.deg[i]):
                j = pairs.adjl[i, u]
                if adj[i, j] != 0.0:
                    dd = pair_distance(eta, i, j)
                    m = min(m, dd)
                    stats[i, ST_MAX_EDGE] = max(stats[i, ST_MAX_EDGE], dd)
            stats[i, ST_MIN_PAIR] = m
        else:
            _fold_pairs_all(eta, adj, stats, i)
        _fold_obstacles(eta, obst, stats, i)


@njit(cache=True, inline="always")
def reset_safety(stats):
    """Start values of the running figures: no vessel, no edge, no obstacle seen yet."""
    for i in range(stats.shape[0]):
        stats[i, ST_MIN_PAIR] = np.inf
        stats[i, ST_MIN_CLEARANCE] = np.inf
        stats[i, ST_MAX_EDGE] = 0.0


@njit(cache=True)
def broken_edges(eta, adj, r_bar_m, out):
    """out[i] = number of graph edges incident to vessel i longer than r_bar_m [m]."""
    n = eta.shape[0]
    for i in range(n):
        nb = 0
        for j in range(n):
            if j != i and adj[i, j] > 0.0 and pair_distance(eta, i, j) > r_bar_m:
                nb += 1
        out[i] = nb


def safety_figures(eta, adj, obstacles) -> dict:
    """Figures of one fleet at poses eta (N, 3), for infos, metrics and scenario checks.

    Returns:
        dict of per-vessel arrays (N,) "closest_vessel" (inf for a single vessel),
        "longest_edge" (0 without incident edges), "closest_obstacle" (clearance, inf
        without obstacles), and fleet scalars "min_pair", "max_edge", "min_clearance".
    """
    eta = np.ascontiguousarray(eta, dtype=np.float64)
    obst = np.ascontiguousarray(np.asarray(obstacles, dtype=np.float64).reshape(-1, 3))
    stats = np.zeros((eta.shape[0], N_STATS))
    reset_safety(stats)
    accumulate_safety(eta, np.ascontiguousarray(adj, dtype=np.float64), obst, stats)
    out = {"closest_vessel": stats[:, ST_MIN_PAIR].copy(), "longest_edge": stats[:, ST_MAX_EDGE].copy(),
           "closest_obstacle": stats[:, ST_MIN_CLEARANCE].copy()}
    out["min_pair"] = float(out["closest_vessel"].min()) if len(eta) else math.inf
    out["max_edge"] = float(out["longest_edge"].max()) if len(eta) else 0.0
    out["min_clearance"] = float(out["closest_obstacle"].min()) if len(eta) else math.inf
    return out
