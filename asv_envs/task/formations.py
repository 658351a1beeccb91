"""Formation patterns for any fleet size: unit-spaced planar points of a family.

Each family is a set of points whose nearest-neighbour graph (pairs at the family's minimum
spacing) is connected, so a spanning tree that prefers short links never needs an edge much
longer than the closest pair (this keeps `random_scenario`'s scale bounds feasible for any N).

For n <= 8 and the first four families the points are bit-identical to the first release's
`_family_offsets` (the random scenarios, shipped policies and benchmarks depend on them).
"""

from __future__ import annotations

import math

import numpy as np

FAMILIES = ("line", "wedge", "diamond", "circle")  # drawn by random_scenario for n <= 8 (unchanged)
ALL_FAMILIES = FAMILIES + ("grid",)  # drawn for n > 8


def _diamond(n: int) -> list:
    """First n points (rows front to back) of the checkerboard-lattice diamond of L1 radius r.

    Lattice points (x, y), x = u - r, with |u| + |y| <= r and u + y = r (mod 2); r is the
    smallest radius with (r + 1)^2 >= n points. Rows run from the front (x = 0) backwards,
    within a row by |y|, +y first. For r = 2 (n = 5..9) the first 8 points are the first
    release's list (0,0), (-1,1), (-1,-1), (-2,0), (-2,2), (-2,-2), (-3,1), (-3,-1); every
    radius starts with that same prefix.
    """
    r = math.isqrt(n - 1)  # ceil(sqrt(n)) - 1
    pts = []
    for x in range(0, -2 * r - 1, -1):
        u = x + r
        half = r - abs(u)
        ys = sorted(range(-half, half + 1, 2), key=lambda y: (abs(y), -y))
        pts.extend((x, y) for y in ys)
    return pts[:n]


def formation_offsets(family: str, n: int) -> np.ndarray:
    """Unit-spaced formation points of a family, slot 0 at the front.

    Args:
        family: one of `ALL_FAMILIES`:
            "line"    -- n points abreast, spacing 1, centred on the origin;
            "wedge"   -- slot 0 at the apex, then alternate arms at (-0.8 k, +-0.8 k);
            "diamond" -- the checkerboard lattice (spacing 0.8 sqrt 2) filling a diamond, rows
                         front to back (see `_diamond`); the first 8 points are the first
                         release's 8-point diamond;
            "circle"  -- n points on a circle with chord 1 between neighbours;
            "grid"    -- a square lattice of spacing 1, ceil(sqrt n) columns centred on y = 0,
                         filled row by row from the front (a partial last row from -y).
        n: number of points, >= 1.
    Returns:
        (n, 2) float64 array of (x, y) in formation units (x forward, y left); the caller
        scales, rotates and translates it.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise TypeError(f"formation_offsets: n must be an integer, got {n!r}")
    n = int(n)
    if n < 1:
        raise ValueError(f"formation_offsets: n must be >= 1, got {n}")
    if family == "line":
        pts = [(0.0, k - (n - 1) / 2) for k in range(n)]
    elif family == "wedge":
        pts = [(0.0, 0.0)]
        for k in range(1, n):
            side = 1 if k % 2 else -1
            rank = (k + 1) // 2
            pts.append((-rank * 0.8, side * rank * 0.8))
    elif family == "diamond":
        pts = [(0.8 * x, 0.8 * y) for x, y in _diamond(n)]
    elif family == "circle":
        rad = 0.5 / math.sin(math.pi / n) if n > 1 else 0.0
        pts = [(rad * math.cos(2 * math.pi * k / n), rad * math.sin(2 * math.pi * k / n)) for k in range(n)]
    elif family == "grid":
        cols = math.isqrt(n - 1) + 1  # ceil(sqrt(n))
        pts = [(float(-(k // cols)), (k % cols) - (cols - 1) / 2) for k in range(n)]
    else:
        raise ValueError(f"unknown formation family {family!r}; known: {ALL_FAMILIES}")
    return np.array(pts, dtype=np.float64).reshape(n, 2)
