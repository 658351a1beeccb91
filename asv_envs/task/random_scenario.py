"""Seeded random scenarios, always feasible at the start."""

from __future__ import annotations

import math

import numpy as np

from ..core.dynamics import CYBERSHIP2_LIMITS
from .guidance import path_eval
from .scenario import Disturbance, Formation, Path, Radii, Scenario, Sensor

FAMILIES = ("line", "wedge", "diamond", "circle")


def _family_offsets(family: str, n: int) -> np.ndarray:
    """Unit-spaced formation points (N, 2) of a family, centred on vessel 0's slot."""
    if family == "line":
        pts = [(0.0, k - (n - 1) / 2) for k in range(n)]
    elif family == "wedge":
        pts = [(0.0, 0.0)]
        for k in range(1, n):
            side = 1 if k % 2 else -1
            rank = (k + 1) // 2
            pts.append((-rank * 0.8, side * rank * 0.8))
    elif family == "diamond":
        base = [(0, 0), (-1, 1), (-1, -1), (-2, 0), (-2, 2), (-2, -2), (-3, 1), (-3, -1)]
        pts = [(0.8 * x, 0.8 * y) for x, y in base[:n]]
    elif family == "circle":
        rad = 0.5 / math.sin(math.pi / n) if n > 1 else 0.0
        pts = [(rad * math.cos(2 * math.pi * k / n), rad * math.sin(2 * math.pi * k / n)) for k in range(n)]
    else:
        raise ValueError(f"unknown formation family {family!r}; known: {FAMILIES}")
    return np.array(pts, dtype=np.float64)


def random_scenario(seed: int | None = None, n_vessels: int | None = None, rng=None) -> Scenario:
    """A feasible random scenario.

    Args:
        seed: seed of the draw (ignored when `rng` is given).
        n_vessels: fleet size; drawn from 3-8 when None.
        rng: optional numpy Generator to draw from.
    Returns:
        Scenario named "random".
    """
    rng = np.random.default_rng(seed) if rng is None else rng
    radii = Radii()
    for _ in range(1000):
        n = int(rng.integers(3, 9)) if n_vessels is None else int(n_vessels)
        if not 1 <= n <= 16:
            raise ValueError(f"n_vessels must be in 1..16, got {n}")
        family = FAMILIES[int(rng.integers(len(FAMILIES)))]
        heading = rng.uniform(-math.pi, math.pi)
        c, s = math.cos(heading), math.sin(heading)
        local = _family_offsets(family, n)
        local = local[rng.permutation(n)] if n > 1 else local
        # formation points in the earth frame, oriented with the initial path direction
        pts = np.stack([c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1]], axis=1)
        pts -= pts[0]
        # random spanning tree preferring short links: MST of jittered distances
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) if n > 1 else np.zeros((1, 1))
        w = d * rng.uniform(1.0, 1.6, size=d.shape)
        w = np.minimum(w, w.T)
        in_tree, edges = {0}, []
        while len(in_tree) < n:
            best = min(((w[i, j], i, j) for i in in_tree for j in range(n) if j not in in_tree))
            edges.append((best[1], best[2]))
            in_tree.add(best[2])
        min_pair = d[np.triu_indices(n, 1)].min() if n > 1 else 1.0
        max_edge = max((d[i, j] for i, j in edges), default=1.0)
        a_lo, a_hi = 2.4 / min_pair, 4.5 / max_edge
        if a_lo > a_hi:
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
        eta_init = np.c_[a0[:, :2] + [x0, y0] + rng.uniform(-1.5, 1.5, size=(n, 2)), psi0 + rng.uniform(-0.8, 0.8, size=n)]
        p = eta_init[:, :2]
        dd = np.linalg.norm(p[:, None] - p[None], axis=-1)
        if n > 1 and dd[np.triu_indices(n, 1)].min() <= radii.R_bar:
            continue
        if any(dd[i, j] >= radii.R_m for i, j in edges):
            continue
        obstacles = []
        for _k in range(int(rng.integers(0, 5))):
            th = rng.uniform(0.25, 0.85) * duration * u_s
            ox, oy, _, xt, yt, _ = path_eval(pp, th)
            nrm = np.array([-yt, xt]) / math.hypot(xt, yt)
            rad = rng.uniform(2.0, 4.5)
            off = rng.choice([-1.0, 1.0]) * rng.uniform(rad + 3.0, rad + 8.0)
            obstacles.append([ox + off * nrm[0], oy + off * nrm[1], rad])
        obstacles = np.array(obstacles).reshape(-1, 3)
        if len(obstacles) and np.min(np.hypot(p[:, None, 0] - obstacles[None, :, 0], p[:, None, 1] - obstacles[None, :, 1]) - obstacles[None, :, 2]) <= radii.obstacle_margin + 1:
            continue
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
    raise RuntimeError("could not draw a feasible random scenario in 1000 attempts")

