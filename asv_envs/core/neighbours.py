"""Neighbour search with a cutoff for planar points: a hashed cell list, usable inside njit kernels.

Points are bucketed into square cells a little larger than the cutoff; a pair closer than the
cutoff always lies in the same or adjacent cells, so a query visits the 3 x 3 cells around a
point. Cells are hashed into a table of 2N (a power of two) buckets, so memory and build time are
O(N) however spread the points are (two clusters 1e6 m apart cost the same as one); hash
collisions only add candidates, which are rejected on their stored cell coordinates. Fleets of at
most `brute_max` points (default 32, where visiting 9 hashed cells costs more than a scan) skip
the cells: queries scan all points, with the same results.

The predicate, everywhere in this module: j is a neighbour of i (j != i) when

    s = dx * dx + dy * dy < cutoff * cutoff,  dx = x_i - x_j, dy = y_i - y_j  [m^2]

computed exactly so (the same expression `potentials.repulsive_factor` gets as `s`), hence
symmetric, and a pair exactly at the cutoff is excluded. Neighbour lists come out in ascending
index order, so a sum over them adds the same non-zero terms in the same order as an all-pairs
loop `for j in range(n)` (whose out-of-range terms are exact zeros): bit-identical results.

Typical use inside a kernel (one workspace per fleet / per thread; see `make_cells`):

    build_cells(xy, R_bar, cells)               # O(N), xy (N, 2) [m]
    for i in range(n):
        m = neighbours_of(xy, cells, i, R_bar, nbr)   # nbr (N,) int64 scratch
        for t in range(m):
            j = nbr[t]
            ...

A query may use a smaller cutoff than the one the cells were built with (build once with the
detection radius, query collisions with R_bar); a larger one is answered by scanning all points.
Coordinates must be finite (NaN/inf points are not detected).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit


class Cells(NamedTuple):
    """Workspace of a hashed cell list for up to `len(items)` points (make it with `make_cells`).

    cell: (N_max, 2) int64 -- cell coordinates of each point (>= 0)
    start: (M + 1,) int64 -- bucket b holds items[start[b]:start[b + 1]]; M a power of two >= 2 N_max
    items: (N_max,) int64 -- point indices grouped by bucket, ascending within a bucket
    geom: (6,) float64 -- cell size h [m], x_min, y_min [m], build cutoff [m], number of points N,
        brute_max: with N <= brute_max the build only records N and queries scan all j (cheaper
        than 9 hashed cells for small fleets; same results)
    """

    cell: np.ndarray
    start: np.ndarray
    items: np.ndarray
    geom: np.ndarray


def table_size(n_max: int) -> int:
    """Number of hash buckets M for up to n_max points: the power of two >= max(2, 2 n_max)."""
    return 1 << max(1, (2 * max(1, int(n_max)) - 1).bit_length())


BRUTE_MAX = 32  # default: fleets up to this size are scanned, not hashed (see the module docstring)


def make_cells(n_max: int, brute_max: int = BRUTE_MAX) -> Cells:
    """Allocate a `Cells` workspace for up to n_max points (reusable across builds).

    Args:
        n_max: largest number of points a build will hold.
        brute_max: builds of at most this many points skip the cells and queries scan every
            point (0 forces the cell list, n_max forces the scan).
    """
    for name, v in (("n_max", n_max), ("brute_max", brute_max)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ValueError(f"make_cells: {name} must be a non-negative integer, got {v!r}")
    n = int(n_max)
    geom = np.zeros(6)
    geom[5] = brute_max
    return Cells(np.zeros((n, 2), np.int64), np.zeros(table_size(n) + 1, np.int64), np.zeros(n, np.int64), geom)


def make_fleet_cells(n_fleets: int, n_max: int, brute_max: int = BRUTE_MAX) -> Cells:
    """`make_cells` with a leading fleet axis: each field (F, ...); fleet f's workspace inside a
    kernel is ``Cells(ws.cell[f], ws.start[f], ws.items[f], ws.geom[f])`` (safe under prange)."""
    one = make_cells(n_max, brute_max)
    if isinstance(n_fleets, bool) or not isinstance(n_fleets, (int, np.integer)) or n_fleets < 0:
        raise ValueError(f"make_fleet_cells: n_fleets must be a non-negative integer, got {n_fleets!r}")
    return Cells(*(np.repeat(a[None], int(n_fleets), axis=0) for a in one))


# cells per axis are capped at 2^30 (the cell grows instead) so floor((x - x_min) / h) is exact to
# ~2^-22 cell; h exceeds the cutoff by a relative 1e-6 plus 4 ulp of the coordinates, more than
# these roundings, so a pair passing the predicate is never two cells apart.
_MAX_CELLS_PER_AXIS = float(2**30)


@njit(cache=True, inline="always")
def _bucket(cx, cy, mask):
    """Hash of cell (cx, cy), cx, cy >= -1, into 0..mask (splitmix-style mixing, uint64 wrap)."""
    k = np.uint64(cx + 1) * np.uint64(0x9E3779B97F4A7C15) ^ np.uint64(cy + 1)
    k = k * np.uint64(0xBF58476D1CE4E5B9)
    k = k ^ (k >> np.uint64(31))
    return np.int64(k & np.uint64(mask))


@njit(cache=True)
def build_cells(xy, cutoff, cells):
    """Bucket the points of xy into `cells` for queries with a cutoff <= `cutoff`. O(N + M).

    Args:
        xy: (N, 2) float64 planar positions [m], finite; N <= len(cells.items).
        cutoff: search radius [m], > 0 (inf: every pair).
        cells: a `Cells` workspace (filled in place).
    """
    n = xy.shape[0]
    if not cutoff > 0.0:
        raise ValueError("build_cells: cutoff must be > 0")
    if n > cells.items.shape[0]:
        raise ValueError("build_cells: more points than the workspace holds (make_cells(n_max))")
    cells.geom[3] = cutoff
    cells.geom[4] = n
    if n <= cells.geom[5]:
        return  # small fleet: queries scan all points
    mask = cells.start.shape[0] - 2  # M - 1
    x_min = math.inf
    y_min = math.inf
    x_max = -math.inf
    y_max = -math.inf
    big = 0.0
    for i in range(n):
        x, y = xy[i, 0], xy[i, 1]
        x_min = min(x_min, x)
        y_min = min(y_min, y)
        x_max = max(x_max, x)
        y_max = max(y_max, y)
        big = max(big, abs(x), abs(y))
    span = max(x_max - x_min, y_max - y_min) if n > 0 else 0.0
    h = max(cutoff * (1.0 + 1e-6) + 4.0 * 2.220446049250313e-16 * big, span / _MAX_CELLS_PER_AXIS)
    cells.geom[0] = h
    cells.geom[1] = x_min if n > 0 else 0.0
    cells.geom[2] = y_min if n > 0 else 0.0
    for b in range(mask + 2):
        cells.start[b] = 0
    for i in range(n):
        cx = np.int64(math.floor((xy[i, 0] - x_min) / h))
        cy = np.int64(math.floor((xy[i, 1] - y_min) / h))
        cells.cell[i, 0] = cx
        cells.cell[i, 1] = cy
        cells.start[_bucket(cx, cy, mask) + 1] += 1
    for b in range(mask + 1):
        cells.start[b + 1] += cells.start[b]
    # stable counting sort: points ascending within a bucket; start[b] is used as a cursor ...
    for i in range(n):
        b = _bucket(cells.cell[i, 0], cells.cell[i, 1], mask)
        cells.items[cells.start[b]] = i
        cells.start[b] += 1
    # ... and shifted back afterwards
    for b in range(mask, 0, -1):
        cells.start[b] = cells.start[b - 1]
    cells.start[0] = 0


@njit(cache=True, inline="always")
def _insert_ascending(out, count, j):
    """Insert j into out[:count] (ascending) and return the new count."""
    k = count
    while k > 0 and out[k - 1] > j:
        out[k] = out[k - 1]
        k -= 1
    out[k] = j
    return count + 1


# The queries are inlined into the caller's loop and never raise (a `raise` there measured much
# slower); a cutoff above the build cutoff is answered by the scan instead.
@njit(cache=True, inline="always")
def _gather(xy, cells, i, cutoff, j_min, out):
    """Indices j >= j_min, j != i, with s_ij < cutoff^2 into out[:count], ascending; returns count."""
    c2 = cutoff * cutoff
    xi, yi = xy[i, 0], xy[i, 1]
    count = 0
    n = np.int64(cells.geom[4])
    if n <= cells.geom[5] or cutoff > cells.geom[3]:  # scan: ascending by construction
        for j in range(j_min, n):
            if j == i:
                continue
            dx = xi - xy[j, 0]
            dy = yi - xy[j, 1]
            if dx * dx + dy * dy < c2:
                out[count] = j
                count += 1
        return count
    mask = cells.start.shape[0] - 2
    cx, cy = cells.cell[i, 0], cells.cell[i, 1]
    for ox in range(-1, 2):
        for oy in range(-1, 2):
            qx, qy = cx + ox, cy + oy
            b = _bucket(qx, qy, mask)
            for t in range(cells.start[b], cells.start[b + 1]):
                j = cells.items[t]
                if j < j_min or j == i or cells.cell[j, 0] != qx or cells.cell[j, 1] != qy:
                    continue
                dx = xi - xy[j, 0]
                dy = yi - xy[j, 1]
                if dx * dx + dy * dy < c2:
                    count = _insert_ascending(out, count, j)  # keeps out[:count] ascending (lists are short)
    return count


@njit(cache=True, inline="always")
def neighbours_of(xy, cells, i, cutoff, out):
    """Neighbours of point i: every j != i with |p_i - p_j| < cutoff, ascending.

    Args:
        xy: (N, 2) positions [m] the cells were built from; cells: built `Cells`.
        i: point index; cutoff: radius [m]; above the build cutoff the query scans all points
            (correct, O(N)).
        out: (>= N - 1,) int64 scratch; out[:count] receives the indices.
    Returns:
        count.
    """
    return _gather(xy, cells, i, cutoff, 0, out)


@njit(cache=True)
def pairs_within(xy, cutoff, cells, out_i, out_j):
    """All pairs i < j with |p_i - p_j| < cutoff, ordered by (i, j). Builds `cells` first.

    Args:
        xy: (N, 2) positions [m]; cutoff [m] > 0; cells: a `Cells` workspace for >= N points.
        out_i, out_j: (P,) int64 outputs; pairs beyond P are counted but not written.
    Returns:
        the number of pairs (if it exceeds P, enlarge the outputs and call again).
    """
    build_cells(xy, cutoff, cells)
    n = xy.shape[0]
    scratch = np.empty(max(n, 1), np.int64)
    total = 0
    for i in range(n):
        m = _gather(xy, cells, i, cutoff, i + 1, scratch)
        for t in range(m):
            if total < out_i.shape[0]:
                out_i[total] = i
                out_j[total] = scratch[t]
            total += 1
    return total


@njit(cache=True)
def neighbour_csr(xy, cutoff, cells, offsets, indices):
    """CSR neighbour lists (both directions): row i is indices[offsets[i]:offsets[i + 1]], ascending.

    Builds `cells` first. O(N + pairs) expected.

    Args:
        xy: (N, 2) positions [m]; cutoff [m] > 0; cells: a `Cells` workspace for >= N points.
        offsets: (N + 1,) int64 output.
        indices: (P,) int64 output; entries beyond P are counted, not written (offsets stay right).
    Returns:
        total number of entries offsets[N] (= 2 x pairs); if > P, enlarge indices and call again.
    """
    build_cells(xy, cutoff, cells)
    n = xy.shape[0]
    scratch = np.empty(max(n, 1), np.int64)
    offsets[0] = 0
    for i in range(n):
        m = _gather(xy, cells, i, cutoff, 0, scratch)
        base = offsets[i]
        for t in range(m):
            if base + t < indices.shape[0]:
                indices[base + t] = scratch[t]
        offsets[i + 1] = base + m
    return offsets[n]


@njit(cache=True, inline="always")
def nearest_k_within(xy, cells, i, cutoff, k, scratch, out_idx, out_s):
    """The (at most) k nearest j != i with |p_i - p_j| < cutoff, nearest first (ties: lower index).

    Args:
        xy: (N, 2) positions [m]; cells: built `Cells`; i: point; cutoff [m] (as `neighbours_of`); k >= 0.
        scratch: (>= N - 1,) int64 workspace.
        out_idx: (>= k,) int64 indices; out_s: (>= k,) float64 squared distances s [m^2].
    Returns:
        count = min(k, number of neighbours within cutoff).
    """
    m = _gather(xy, cells, i, cutoff, 0, scratch)
    count = 0
    xi, yi = xy[i, 0], xy[i, 1]
    for t in range(m):  # scratch is ascending, so '<' keeps the lower index first on equal s
        j = scratch[t]
        dx = xi - xy[j, 0]
        dy = yi - xy[j, 1]
        s = dx * dx + dy * dy
        if count == k and (k == 0 or s >= out_s[k - 1]):
            continue
        p = count if count < k else k - 1
        while p > 0 and out_s[p - 1] > s:
            out_s[p] = out_s[p - 1]
            out_idx[p] = out_idx[p - 1]
            p -= 1
        out_s[p] = s
        out_idx[p] = j
        if count < k:
            count += 1
    return count


@njit(cache=True)
def sweep_close_pairs(xy, cutoff, order, cnt, lst):
    """Every pair closer than cutoff [m] (the module's predicate), by a sweep along x.

    A cell list's alternative for points that move little between calls: `order` (N,), a
    permutation kept from the last call, is insertion-sorted by x (O(N) when nearly sorted),
    then each point is compared with the following ones until their x is a cutoff ahead. Point
    i's neighbours come out in lst[i, :cnt[i]], ascending (as `neighbours_of`).

    Args:
        xy: (N, >= 2) positions [m] (columns 0 and 1), finite; cutoff: > 0 [m].
        order: (N,) int64 permutation of 0..N-1 (arange at first), updated in place.
        cnt: (N,) int64 output; lst: (N, >= N - 1) int64 output.
    Returns:
        the number of pairs found.
    """
    n = xy.shape[0]
    for k in range(1, n):  # insertion sort by x
        p = order[k]
        x = xy[p, 0]
        m = k - 1
        while m >= 0 and xy[order[m], 0] > x:
            order[m + 1] = order[m]
            m -= 1
        order[m + 1] = p
    for i in range(n):
        cnt[i] = 0
    c2 = cutoff * cutoff
    pairs = 0
    for k in range(n):
        i = order[k]
        xi, yi = xy[i, 0], xy[i, 1]
        for k2 in range(k + 1, n):
            j = order[k2]
            if xy[j, 0] - xi >= cutoff:  # so are all later ones: |dx| >= cutoff gives s >= cutoff^2
                break
            dx = xi - xy[j, 0]
            dy = yi - xy[j, 1]
            if dx * dx + dy * dy < c2:
                cnt[i] = _insert_ascending(lst[i], cnt[i], j)
                cnt[j] = _insert_ascending(lst[j], cnt[j], i)
                pairs += 1
    return pairs


@njit(cache=True)
def min_pair_within(xy, cells):
    """Smallest pair distance [m] among pairs closer than the build cutoff; inf when there is none.

    With no pair inside the cutoff the true minimum is >= the cutoff (use `min_pair_distance`
    for the exact value); N < 2 gives inf.

    Args:
        xy: (N, 2) positions [m] the cells were built from; cells: built `Cells`.
    """
    n = xy.shape[0]
    cutoff = cells.geom[3]
    scratch = np.empty(max(n, 1), np.int64)
    best = math.inf
    for i in range(n):
        m = _gather(xy, cells, i, cutoff, i + 1, scratch)
        for t in range(m):
            j = scratch[t]
            dx = xy[i, 0] - xy[j, 0]
            dy = xy[i, 1] - xy[j, 1]
            best = min(best, dx * dx + dy * dy)
    return math.sqrt(best)


@njit(cache=True)
def min_pair_distance(xy):
    """Exact smallest pair distance [m] of (N, 2) points, inf for N < 2, needing no cutoff.

    A sweep along the axis of larger spread, pruned by the best distance so far (expected
    O(N log N) for formations; O(N^2) only when every point is close to all others).
    """
    n = xy.shape[0]
    if n < 2:
        return math.inf
    ax = 0 if np.ptp(xy[:, 0]) >= np.ptp(xy[:, 1]) else 1
    order = np.argsort(xy[:, ax], kind="mergesort")
    best = math.inf
    for a in range(n):
        i = order[a]
        for b in range(a + 1, n):
            j = order[b]
            g = xy[j, ax] - xy[i, ax]
            if g * g >= best:
                break
            dx = xy[i, 0] - xy[j, 0]
            dy = xy[i, 1] - xy[j, 1]
            best = min(best, dx * dx + dy * dy)
    return math.sqrt(best)


def neighbour_lists(xy, cutoff: float):
    """Convenience (Python): CSR neighbour lists of (N, 2) points within cutoff.

    Args:
        xy: (N, 2) positions [m]; cutoff: radius [m] > 0.
    Returns:
        (offsets (N + 1,) int64, indices (offsets[N],) int64); row i ascending.
    """
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"neighbour_lists: xy must have shape (N, 2), got {xy.shape}")
    if not np.all(np.isfinite(xy)):
        raise ValueError("neighbour_lists: xy must be finite")
    cutoff = float(cutoff)
    if not cutoff > 0:
        raise ValueError(f"neighbour_lists: cutoff must be > 0, got {cutoff}")
    n = xy.shape[0]
    cells = make_cells(n)
    offsets = np.zeros(n + 1, np.int64)
    indices = np.zeros(8 * n, np.int64)
    total = neighbour_csr(xy, cutoff, cells, offsets, indices)
    if total > len(indices):
        indices = np.zeros(total, np.int64)
        neighbour_csr(xy, cutoff, cells, offsets, indices)
    return offsets, indices[:total].copy()
