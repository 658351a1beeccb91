"""Seeded random scenarios for fleets of any size, always feasible at the start.

For n <= 8 vessels (and the default draw of 3-8) the draw sequence is the first release's, bit
for bit: the same formation families, the same spanning tree (now found by an O(N^2) Prim), the
same joint rejection of starts and obstacles. Shipped policies and benchmark results depend on it
(tests/test_scenarios.py compares against a copy of that implementation and stored hashes).

For n > 8 three things change so that large fleets are drawn in bounded time:
- the "grid" family is offered as well (`formations.ALL_FAMILIES`);
- starts are placed one vessel at a time in tree order, each vessel's jitter redrawn until it
  keeps clear of every placed vessel (> R_bar) and within R_m of its tree parent;
- each obstacle is redrawn until it keeps clear of the starts, and dropped after a few tries.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.dynamics import CYBERSHIP2_LIMITS
from .formations import ALL_FAMILIES, FAMILIES, formation_offsets
from .guidance import path_eval
from .scenario import Disturbance, Formation, Path, Radii, Scenario, Sensor

LEGACY_MAX_VESSELS = 8  # n <= this: the first release's draw sequence
MAX_VESSELS = 1024  # the draw holds (N, N) distance matrices
MAX_ATTEMPTS = 1000  # whole-scenario redraws before giving up
MAX_RANDOM_OBSTACLES = 4  # a draw has 0-4 obstacles
_VESSEL_TRIES = 50  # n > 8: jitter redraws of one vessel's start before the attempt is redrawn
_OBSTACLE_TRIES = 20  # n > 8: redraws of one obstacle before it is dropped
_JITTER = 1.5  # start position jitter per axis [m]

# compatibility name of the first release
_family_offsets = formation_offsets


def check_n_vessels(n_vessels) -> int:
    """Validate a fleet size: an integer (Python or numpy, not bool) in 1..MAX_VESSELS."""
    if isinstance(n_vessels, (bool, np.bool_)) or not isinstance(n_vessels, (int, np.integer)):
        raise TypeError(f"n_vessels must be an integer, got {n_vessels!r} ({type(n_vessels).__name__})")
    n = int(n_vessels)
    if not 1 <= n <= MAX_VESSELS:
        raise ValueError(f"n_vessels must be in 1..{MAX_VESSELS}, got {n}")
    return n


def spanning_tree(w: np.ndarray) -> list:
    """Minimum spanning tree of a symmetric weight matrix by Prim's algorithm, O(N^2).

    Grown from vertex 0; each step adds the cut edge (i in tree, j not) minimising the tuple
    (w[i, j], i, j) -- the first release's rule, so ties break alike.

    Args:
        w: (N, N) symmetric weights.
    Returns:
        list of N - 1 edges (i, j), i already in the tree, in the order added.
    """
    n = w.shape[0]
    in_tree = np.zeros(n, dtype=bool)
    in_tree[0] = True
    best = w[0].astype(np.float64, copy=True)  # lightest link of each vertex into the tree
    parent = np.zeros(n, dtype=np.int64)  # smallest tree vertex attaining `best`
    edges = []
    for _ in range(n - 1):
        cand_w = np.where(in_tree, np.inf, best)
        m = cand_w.min()
        cand = np.flatnonzero(cand_w == m)
        if len(cand) > 1:  # tie on w: smallest i, then smallest j
            cand = cand[np.lexsort((cand, parent[cand]))]
        j = int(cand[0])
        edges.append((int(parent[j]), j))
        in_tree[j] = True
        wj = w[j]
        better = ~in_tree & ((wj < best) | ((wj == best) & (j < parent)))
        best[better] = wj[better]
        parent[better] = j
    return edges


def _place_starts(base, edges, radii, rng):
    """n > 8: jittered start positions (N, 2), one vessel at a time in tree order, or None."""
    n = len(base)
    p = np.empty((n, 2))
    parent = {j: i for i, j in edges}
    order = [0] + [j for _, j in edges]
    for k, v in enumerate(order):
        placed = p[order[:k]]
        for _ in range(_VESSEL_TRIES):
            q = base[v] + rng.uniform(-_JITTER, _JITTER, size=2)
            if k and np.min(np.hypot(placed[:, 0] - q[0], placed[:, 1] - q[1])) <= radii.R_bar:
                continue
            if k and math.hypot(*(q - p[parent[v]])) >= radii.R_m:
                continue
            p[v] = q
            break
        else:
            return None
    return p


def _obstacle(pp, duration, u_s, rng):
    """One obstacle [x, y, radius] beside the path, ahead of the start (the first release's draw)."""
    th = rng.uniform(0.25, 0.85) * duration * u_s
    ox, oy, _, xt, yt, _ = path_eval(pp, th)
    nrm = np.array([-yt, xt]) / math.hypot(xt, yt)
    rad = rng.uniform(2.0, 4.5)
    off = rng.choice([-1.0, 1.0]) * rng.uniform(rad + 3.0, rad + 8.0)
    return [ox + off * nrm[0], oy + off * nrm[1], rad]


def _clearance(p, obstacles):
    """Smallest distance from a start to an obstacle's rim [m] (inf without obstacles)."""
    if not len(obstacles):
        return math.inf
    return float(np.min(np.hypot(p[:, None, 0] - obstacles[None, :, 0], p[:, None, 1] - obstacles[None, :, 1]) - obstacles[None, :, 2]))


def random_scenario(seed: int | None = None, n_vessels: int | None = None, rng=None) -> Scenario:
    """A feasible random scenario.

    Args:
        seed: seed of the draw (ignored when `rng` is given).
        n_vessels: fleet size, an integer in 1..MAX_VESSELS; drawn from 3-8 when None.
        rng: optional numpy Generator to draw from.
    Returns:
        Scenario named "random": connected tree graph, no start pair within R_bar, every edge
        shorter than R_m at the start, no start within obstacle_margin + 1 of an obstacle.
    Raises:
        TypeError / ValueError: `n_vessels` not an integer / out of range.
        ValueError: no feasible draw in MAX_ATTEMPTS attempts (the message counts the reasons).
    """
    n_fixed = None if n_vessels is None else check_n_vessels(n_vessels)
    rng = np.random.default_rng(seed) if rng is None else rng
    radii = Radii()
    rejected = {}

    def reject(why):
        rejected[why] = rejected.get(why, 0) + 1

    for _ in range(MAX_ATTEMPTS):
        n = int(rng.integers(3, 9)) if n_fixed is None else n_fixed
        legacy = n <= LEGACY_MAX_VESSELS
        families = FAMILIES if legacy else ALL_FAMILIES
        family = families[int(rng.integers(len(families)))]
        heading = rng.uniform(-math.pi, math.pi)
        c, s = math.cos(heading), math.sin(heading)
        local = formation_offsets(family, n)
        local = local[rng.permutation(n)] if n > 1 else local
        # formation points in the earth frame, oriented with the initial path direction
        pts = np.stack([c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1]], axis=1)
        pts -= pts[0]
        # random spanning tree preferring short links: MST of jittered distances
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) if n > 1 else np.zeros((1, 1))
        w = d * rng.uniform(1.0, 1.6, size=d.shape)
        w = np.minimum(w, w.T)
        edges = spanning_tree(w)
        min_pair = d[np.triu_indices(n, 1)].min() if n > 1 else 1.0
        max_edge = max((d[i, j] for i, j in edges), default=1.0)
        # scale a: closest pair >= 2.4 m, longest edge <= 4.5 m. Every family's min-spacing graph
        # is connected, so max_edge <= 1.6 min_pair (< 4.5 / 2.4) and this never rejects.
        a_lo, a_hi = 2.4 / min_pair, 4.5 / max_edge
        if a_lo > a_hi:
            reject("scale bounds a_lo > a_hi")
            continue
        if rng.random() < 0.5:
            scale, params = "constant", (float(rng.uniform(a_lo, a_hi)), 0.0, 0.0)
        else:
            mid, amp = 0.5 * (a_lo + a_hi), 0.5 * (a_hi - a_lo) * rng.uniform(0.3, 1.0)
            scale, params = "sinusoid", (mid, amp, float(rng.uniform(0.02, 0.08)))
        formation = Formation(offsets=np.c_[pts, np.zeros(n)], scale=scale, params=params)
        speed = rng.uniform(0.2, 0.32)  # leader speed [m/s]
        u_s = 2.0
        dvec = (speed / u_s) * np.array([c, s])
        if rng.random() < 0.5:
            amplitude, omega = 0.0, 0.0
        else:
            wavelength = rng.uniform(50.0, 100.0)  # [m]
            amplitude = float(rng.uniform(3.0, 8.0))
            omega = float(2 * math.pi * (speed / u_s) / wavelength)
        path = Path(origin=tuple(rng.uniform(-5, 5, size=2)), direction=tuple(dvec), amplitude=amplitude, omega=omega)
        duration = 150.0
        n_lead = 1 if n < 4 else int(rng.integers(1, 3))
        leader = tuple(int(i) for i in rng.choice(n, size=n_lead, replace=False))
        pp = path.vector()
        a0 = formation.offsets_at(0.0)
        x0, y0, psi0 = path_eval(pp, 0.0)[:3]
        if legacy:
            eta_init = np.c_[a0[:, :2] + [x0, y0] + rng.uniform(-_JITTER, _JITTER, size=(n, 2)), psi0 + rng.uniform(-0.8, 0.8, size=n)]
            p = eta_init[:, :2]
            dd = np.linalg.norm(p[:, None] - p[None], axis=-1)
            if n > 1 and dd[np.triu_indices(n, 1)].min() <= radii.R_bar:
                reject("start pair within R_bar")
                continue
            if any(dd[i, j] >= radii.R_m for i, j in edges):
                reject("start edge not shorter than R_m")
                continue
            obstacles = np.array([_obstacle(pp, duration, u_s, rng) for _k in range(int(rng.integers(0, MAX_RANDOM_OBSTACLES + 1)))]).reshape(-1, 3)
            if _clearance(p, obstacles) <= radii.obstacle_margin + 1:
                reject("start within obstacle_margin + 1 of an obstacle")
                continue
        else:
            p = _place_starts(a0[:, :2] + [x0, y0], edges, radii, rng)
            if p is None:
                reject(f"a vessel's start not placeable in {_VESSEL_TRIES} jitter draws")
                continue
            eta_init = np.c_[p, psi0 + rng.uniform(-0.8, 0.8, size=n)]
            obstacles = []
            for _k in range(int(rng.integers(0, MAX_RANDOM_OBSTACLES + 1))):
                for _t in range(_OBSTACLE_TRIES):
                    ob = _obstacle(pp, duration, u_s, rng)
                    if _clearance(p, np.array([ob])) > radii.obstacle_margin + 1:
                        obstacles.append(ob)
                        break
            obstacles = np.array(obstacles).reshape(-1, 3)
        kind = ("none", "sinusoid", "gauss_markov")[int(rng.integers(3))]
        dist = Disturbance(
            kind=kind,
            scale=float(rng.uniform(0.5, 1.5)),
            sigma=tuple(float(x) for x in rng.uniform(0.05, 0.25) * np.array([1.0, 1.0, 0.5])),
        )
        level = int(rng.integers(3))
        sensor = Sensor(position_noise=(0.0, 0.005, 0.01)[level], heading_noise=(0.0, 0.0025, 0.005)[level])
        return Scenario(
            name="random",
            edges=tuple(edges),
            leader=leader,
            path=path,
            formation=formation,
            initial_eta=eta_init,
            obstacles=obstacles,
            radii=radii,
            u_s=u_s,
            duration=duration,
            disturbance=dist,
            sensor=sensor,
            actuator_limits=CYBERSHIP2_LIMITS,
        )
    size = "3-8 (drawn)" if n_fixed is None else n_fixed
    raise ValueError(f"random_scenario: no feasible draw for n_vessels={size} in {MAX_ATTEMPTS} attempts; rejections: {rejected}")
