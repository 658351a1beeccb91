"""Neighbour search (asv_envs.core.neighbours) against an all-pairs computation."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from asv_envs.control.potentials import repulsive_factor
from asv_envs.core.neighbours import (
    Cells,
    build_cells,
    make_cells,
    make_fleet_cells,
    min_pair_distance,
    min_pair_within,
    nearest_k_within,
    neighbour_csr,
    neighbour_lists,
    neighbours_of,
    pairs_within,
    sweep_close_pairs,
    table_size,
)


def _s(xy):
    """All-pairs squared distances s_ij = dx*dx + dy*dy with dx = x_i - x_j (the module's predicate)."""
    dx = xy[:, None, 0] - xy[None, :, 0]
    dy = xy[:, None, 1] - xy[None, :, 1]
    return dx * dx + dy * dy


def _brute_rows(xy, cutoff):
    s = _s(xy)
    n = len(xy)
    return [[j for j in range(n) if j != i and s[i, j] < cutoff * cutoff] for i in range(n)]


def _check_all(xy, cutoff, cells=None):
    """Every query of the module equals the all-pairs computation exactly (cell list and scan)."""
    xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
    if cells is None:
        rows = _check_one(xy, cutoff, make_cells(len(xy), brute_max=0))  # always the cell list
        assert _check_one(xy, cutoff, make_cells(len(xy), brute_max=len(xy))) == rows  # always the scan
        return rows
    return _check_one(xy, cutoff, cells)


def _check_one(xy, cutoff, cells):
    n = len(xy)
    rows = _brute_rows(xy, cutoff)
    s = _s(xy)
    # the sweep along x, from a shuffled order (the permutation a caller keeps between calls), then again
    order = np.random.default_rng(n).permutation(n).astype(np.int64)
    cnt, lst = np.zeros(n, np.int64), np.full((n, max(n, 1)), -1, np.int64)
    for _ in range(2):
        npairs = sweep_close_pairs(xy, cutoff, order, cnt, lst)
        assert [lst[i, :cnt[i]].tolist() for i in range(n)] == rows
        assert npairs == sum(len(r) for r in rows) // 2
        assert sorted(order.tolist()) == list(range(n)) and np.all(np.diff(xy[order, 0]) >= 0)
    # CSR (both directions, ascending rows)
    off, idx = neighbour_lists(xy, cutoff)
    assert off.shape == (n + 1,) and off[0] == 0
    assert [idx[off[i]:off[i + 1]].tolist() for i in range(n)] == rows
    # pairs i < j in (i, j) order
    want = [(i, j) for i in range(n) for j in rows[i] if j > i]
    oi, oj = np.full(len(want) + 3, -1, np.int64), np.full(len(want) + 3, -1, np.int64)
    assert pairs_within(xy, cutoff, cells, oi, oj) == len(want)
    assert list(zip(oi[:len(want)].tolist(), oj[:len(want)].tolist())) == want
    assert np.all(oi[len(want):] == -1)
    # per-point queries on the built cells
    nbr = np.zeros(max(n, 1), np.int64)
    out_idx, out_s = np.zeros(4, np.int64), np.zeros(4)
    for i in range(n):
        m = neighbours_of(xy, cells, i, cutoff, nbr)
        assert nbr[:m].tolist() == rows[i]
        # nearest 3 within cutoff: sorted by (s, j)
        ref = sorted(rows[i], key=lambda j: (s[i, j], j))[:3]
        c = nearest_k_within(xy, cells, i, cutoff, 3, nbr, out_idx, out_s)
        assert out_idx[:c].tolist() == ref
        np.testing.assert_array_equal(out_s[:c], s[i, ref])
    # min pair within the cutoff, inf when no pair is inside
    close = [s[i, j] for i, j in want]
    got = min_pair_within(xy, cells)
    assert got == (math.sqrt(min(close)) if close else math.inf)
    true_min = math.sqrt(s[np.triu_indices(n, 1)].min()) if n > 1 else math.inf
    assert min_pair_distance(xy) == true_min
    if not close:
        assert true_min >= cutoff
    return rows


@pytest.mark.parametrize("n", [0, 1, 2, 3, 17, 200])
@pytest.mark.parametrize("cutoff", [0.05, 1.0, 2.0, 7.5, 100.0])
def test_random_points_equal_all_pairs(n, cutoff):
    rng = np.random.default_rng(n * 31 + int(cutoff * 10))
    xy = rng.uniform(-20.0, 20.0, size=(n, 2))
    _check_all(xy, cutoff)


def test_counts_are_independent_hand_values():
    # unit square corners plus centre; cutoff 1.2: the 4 sides and 4 half-diagonals (0.707), not the diagonals
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]])
    rows = _check_all(xy, 1.2)
    assert rows == [[1, 3, 4], [0, 2, 4], [1, 3, 4], [0, 2, 4], [0, 1, 2, 3]]
    assert _check_all(xy, 0.8) == [[4], [4], [4], [4], [0, 1, 2, 3]]
    assert min_pair_distance(xy) == math.sqrt(0.5)


def test_duplicates_and_a_single_cell():
    xy = np.array([[3.0, -2.0]] * 6 + [[3.0, -1.0], [3.0, -2.0 + 1e-300]])
    rows = _check_all(xy, 0.5)
    assert rows[0] == [1, 2, 3, 4, 5, 7]
    assert min_pair_within(xy, _built(xy, 0.5)) == 0.0


def _built(xy, cutoff):
    c = make_cells(len(xy), brute_max=0)
    build_cells(np.asarray(xy, dtype=np.float64), cutoff, c)
    return c


def test_points_exactly_at_the_cutoff_are_excluded():
    # integer lattice, spacing 1 = cutoff: axis neighbours at s = 1 exactly, diagonals at 2
    g = np.array([(x, y) for x in range(-3, 4) for y in range(-3, 4)], dtype=np.float64)
    assert _check_all(g, 1.0) == [[] for _ in g]
    rows = _check_all(g, np.nextafter(1.0, 2.0))  # one ulp more: the 4 axis neighbours
    assert sorted(len(r) for r in rows)[-1] == 4
    assert min_pair_within(g, _built(g, 1.0)) == math.inf and min_pair_distance(g) == 1.0
    # spacing 0.5 and cutoff 1: pairs at exactly 1.0 out, 0.5 and 0.707 in
    _check_all(g * 0.5, 1.0)


def test_very_spread_negative_and_huge_coordinates():
    rng = np.random.default_rng(4)
    clusters = [rng.normal(c, 1.5, size=(40, 2)) for c in ([-1e6, 5e5], [1e6, -1e6], [0.0, 0.0], [-3.0, 1e6])]
    xy = np.concatenate(clusters)
    rows = _check_all(xy, 2.0)
    assert sum(map(len, rows)) > 0
    # far apart in memory cost: the table has 2N buckets however spread the points are
    assert make_cells(len(xy)).start.shape == (table_size(len(xy)) + 1,) == (512 + 1,)


def test_huge_coordinates_with_pairs_at_the_cutoff_to_the_ulp():
    # pairs p_j = p_i + cutoff * u (u a random unit vector) near (1e6, -1e6): s lands within a few ulp
    # of cutoff^2 on both sides; the cell list must agree with the predicate exactly
    rng = np.random.default_rng(9)
    for cutoff in (0.1, 2.0, 10.0):
        base = np.array([1e6, -1e6]) + rng.uniform(-50, 50, size=(60, 2))
        ang = rng.uniform(0, 2 * np.pi, size=60)
        other = base + cutoff * np.c_[np.cos(ang), np.sin(ang)] * (1 + rng.choice([-1, 0, 1], 60)[:, None] * 1e-15)
        xy = np.concatenate([base, other])
        s = _s(xy)
        near = np.abs(np.sqrt(s[np.arange(60), np.arange(60) + 60]) - cutoff)
        assert near.max() < 1e-8  # really on the boundary
        _check_all(xy, cutoff)


def test_line_along_one_axis_and_cutoff_inf():
    xy = np.c_[np.zeros(50), 1.5 * np.arange(50)]
    rows = _check_all(xy, 2.0)
    assert rows[0] == [1] and rows[10] == [9, 11]
    rows = _check_all(xy[:12], math.inf)
    assert all(len(r) == 11 for r in rows)


def test_tiny_hash_table_still_exact():
    # 2 buckets for 150 points: nearly every cell collides; stored cell coordinates reject strangers
    rng = np.random.default_rng(2)
    xy = rng.uniform(-30, 30, size=(150, 2))
    tiny = Cells(np.zeros((150, 2), np.int64), np.zeros(3, np.int64), np.zeros(150, np.int64), np.zeros(6))
    _check_all(xy, 3.0, cells=tiny)


def test_workspace_reuse_smaller_query_cutoff_and_errors():
    rng = np.random.default_rng(6)
    cells = make_cells(300)  # builds of 40, 0, 1 points scan; 300 and 120 use the cells
    nbr = np.zeros(300, np.int64)
    for n in (300, 40, 0, 1, 120):
        xy = rng.uniform(-15, 15, size=(n, 2))
        build_cells(xy, 10.0, cells)  # built with the detection radius ...
        rows = _brute_rows(xy, 2.0)
        for i in range(n):  # ... queried with R_bar
            m = neighbours_of(xy, cells, i, 2.0, nbr)
            assert nbr[:m].tolist() == rows[i]
    # a query above the build cutoff scans (still exact)
    big = _brute_rows(xy, 25.0)
    for i in range(len(xy)):
        m = neighbours_of(xy, cells, i, 25.0, nbr)
        assert nbr[:m].tolist() == big[i]
    with pytest.raises(ValueError, match="cutoff must be > 0"):
        build_cells(xy, 0.0, cells)
    with pytest.raises(ValueError, match="more points than the workspace"):
        build_cells(np.zeros((301, 2)), 1.0, cells)
    with pytest.raises(ValueError, match="cutoff must be > 0"):
        neighbour_lists(xy, -1.0)
    with pytest.raises(ValueError, match="finite"):
        neighbour_lists(np.array([[0.0, np.nan]]), 1.0)
    with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
        neighbour_lists(np.zeros((3, 3)), 1.0)


def test_output_overflow_counts_and_retries():
    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 10, size=(80, 2))
    rows = _brute_rows(xy, 3.0)
    cells = make_cells(80, brute_max=0)
    pairs = sum(len(r) for r in rows) // 2
    oi, oj = np.zeros(5, np.int64), np.zeros(5, np.int64)
    assert pairs_within(xy, 3.0, cells, oi, oj) == pairs > 5
    off, idx = np.zeros(81, np.int64), np.zeros(7, np.int64)
    assert neighbour_csr(xy, 3.0, cells, off, idx) == 2 * pairs
    np.testing.assert_array_equal(np.diff(off), [len(r) for r in rows])  # offsets right even when truncated
    assert idx.tolist() == [j for r in rows for j in r][:7]


def test_nearest_k_edge_cases():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 2.0], [3.0, 3.0], [0.0, -1.0]])
    cells = _built(xy, 5.0)
    scr, oi, os_ = np.zeros(6, np.int64), np.zeros(6, np.int64), np.zeros(6)
    assert nearest_k_within(xy, cells, 0, 5.0, 0, scr, oi, os_) == 0
    c = nearest_k_within(xy, cells, 0, 5.0, 2, scr, oi, os_)
    assert (c, oi[:2].tolist(), os_[:2].tolist()) == (2, [1, 2], [1.0, 1.0])  # three at s = 1: lower indices
    c = nearest_k_within(xy, cells, 0, 5.0, 6, scr, oi, os_)
    assert oi[:c].tolist() == [1, 2, 5, 3, 4]
    c = nearest_k_within(xy, cells, 0, 1.5, 6, scr, oi, os_)
    assert oi[:c].tolist() == [1, 2, 5]


@njit(cache=True)
def _repulsive_sums_all_pairs(xy, R, R_bar, out):
    n = xy.shape[0]
    for i in range(n):
        zx = 0.0
        zy = 0.0
        for j in range(n):
            if j == i:
                continue
            dx = xy[i, 0] - xy[j, 0]
            dy = xy[i, 1] - xy[j, 1]
            k = repulsive_factor(dx * dx + dy * dy, R, R_bar)
            zx += k * dx
            zy += k * dy
        out[i, 0] = zx
        out[i, 1] = zy


@njit(cache=True)
def _repulsive_sums_cells(xy, R, R_bar, cells, nbr, out):
    build_cells(xy, R_bar, cells)
    for i in range(xy.shape[0]):
        zx = 0.0
        zy = 0.0
        m = neighbours_of(xy, cells, i, R_bar, nbr)
        for t in range(m):
            j = nbr[t]
            dx = xy[i, 0] - xy[j, 0]
            dy = xy[i, 1] - xy[j, 1]
            k = repulsive_factor(dx * dx + dy * dy, R, R_bar)
            zx += k * dx
            zy += k * dy
        out[i, 0] = zx
        out[i, 1] = zy


def test_collision_sums_inside_a_kernel_are_bit_identical_to_all_pairs():
    rng = np.random.default_rng(12)
    for n in (1, 5, 16, 64, 128):
        xy = rng.uniform(-1, 1, size=(n, 2)) * 2.2 * math.sqrt(n)
        a, b = np.zeros((n, 2)), np.zeros((n, 2))
        _repulsive_sums_all_pairs(xy, 1.0, 2.0, a)
        for brute_max in (0, 32):
            b[:] = np.nan
            _repulsive_sums_cells(xy, 1.0, 2.0, make_cells(n, brute_max), np.zeros(n, np.int64), b)
            assert a.tobytes() == b.tobytes()
        assert n < 16 or np.count_nonzero(a) > 0  # the band R < |p| < R_bar is populated


coord = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(coord, coord), min_size=0, max_size=40),
       st.floats(min_value=1e-3, max_value=1e4), st.booleans())
def test_property_equal_to_all_pairs(points, cutoff, lattice):
    xy = np.array(points, dtype=np.float64).reshape(-1, 2)
    if lattice:  # snap to a lattice of the cutoff's size: many exact-boundary pairs and duplicates
        xy = np.round(xy / cutoff / 1e5) * cutoff
    _check_all(xy, cutoff)


@pytest.mark.parametrize("cutoff, xi, xj", [(0.1, 999700.4, 999700.4999999999), (0.3, 999100.9999999998, 999101.2999999997),
                                              (1.3, 996101.9, 996103.2), (2.0 / 3, 998001.3333333331, 998001.9999999998)])
def test_cell_size_margin_catches_rounding_at_cell_edges(cutoff, xi, xj):
    # found by search: with cells of exactly the cutoff, (x - x_min) / h rounds x_i and x_j (closer than
    # the cutoff) into cells two apart; the module's cells are larger by a relative 1e-6 + 4 ulp
    xy = np.array([[-1e6, 0.0], [xi, 0.0], [xj, 0.0]])
    assert (xj - xi) ** 2 < cutoff**2 and math.floor((xj + 1e6) / cutoff) - math.floor((xi + 1e6) / cutoff) == 2
    assert _check_all(xy, cutoff) == [[], [2], [1]]


def test_make_cells_validates():
    with pytest.raises(ValueError, match="n_max"):
        make_cells(-1)
    with pytest.raises(ValueError, match="brute_max"):
        make_cells(4, brute_max=2.5)
    assert make_cells(0).start.shape == (3,) and make_cells(5).start.shape == (17,)


@njit(cache=True)
def _fleet_counts(xy, cutoff, ws, nbr, out):
    for f in range(xy.shape[0]):
        cells = Cells(ws.cell[f], ws.start[f], ws.items[f], ws.geom[f])
        build_cells(xy[f], cutoff, cells)
        for i in range(xy.shape[1]):
            out[f, i] = neighbours_of(xy[f], cells, i, cutoff, nbr[f])


@pytest.mark.parametrize("n", [5, 100])
def test_fleet_workspaces_inside_a_kernel(n):
    rng = np.random.default_rng(n)
    xy = rng.uniform(0, 30, (3, n, 2))
    ws = make_fleet_cells(3, n)
    assert ws.geom.shape == (3, 6) and np.all(ws.geom[:, 5] == 32) and ws.start.shape == (3, table_size(n) + 1)
    out = np.zeros((3, n), np.int64)
    _fleet_counts(xy, 3.0, ws, np.zeros((3, n), np.int64), out)
    for f in range(3):
        assert out[f].tolist() == [len(r) for r in _brute_rows(xy[f], 3.0)]
