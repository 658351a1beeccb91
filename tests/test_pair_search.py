"""Large fleets' pair search (`PairSearch`): the same formation errors and safety figures as every pair.

Fleets of more than PAIR_SEARCH_MIN vessels visit only graph neighbours and vessels within a cutoff
(a sweep along x); the all-pairs loops are the independent reference, compared bit for bit.
"""

import numpy as np
import pytest

from asv_envs.config import EnvConfig
from asv_envs.control.law import error_terms, fleet_pairs
from asv_envs.core.state import N_STATS, PAIR_SEARCH_MIN, ST_MAX_EDGE, ST_MIN_PAIR, FleetGraph, Guidance, pair_search
from asv_envs.sim.fleet_sim import FleetSim, SimSettings
from asv_envs.task.safety import accumulate_safety, accumulate_safety_near, reset_safety

N = 48


def _fleet(seed, spread):
    """N vessels in a square of side `spread` [m] (many pairs inside the collision radii), a random
    sparse graph, the radii, a path and a formation pattern of the random scenario."""
    rng = np.random.default_rng(seed)
    sc = EnvConfig(scenario="random", n_vessels=N).draw_scenario(rng)
    sim = FleetSim([sc])
    task = sim.task
    eta = np.column_stack([rng.uniform(0, spread, (N, 2)), rng.uniform(-np.pi, np.pi, N)])
    adj = np.zeros((N, N))
    for _ in range(2 * N):  # random symmetric edges, some of them long
        i, j = rng.integers(0, N, 2)
        if i != j:
            adj[i, j] = adj[j, i] = 1.0
    return eta, adj, task


@pytest.mark.parametrize("seed,spread", [(0, 8.0), (1, 20.0), (2, 60.0)])
def test_error_terms_with_the_pair_search_equal_every_pair(seed, spread):
    eta, adj, task = _fleet(seed, spread)
    R_bar = task.radii[0, 1]
    d = np.hypot(*(eta[:, None, :2] - eta[None, :, :2]).transpose(2, 0, 1))
    assert ((d > 0) & (d < R_bar)).sum() > 0  # the collision terms are exercised
    graph = FleetGraph(adj, task.a0[0], task.offsets[0])
    guide = Guidance(task.path[0], task.scale_fn[0])
    ws = pair_search(1, N)
    held = np.random.default_rng(seed).normal(size=(N, N + 1, 16))  # received poses differ from the measured ones
    for h in (None, held):
        out = []
        for pairs in (None, fleet_pairs(0, ws, adj)):
            z1, q = np.zeros((N, 3)), np.zeros((N, 3))
            error_terms(eta, graph, task.obstacles[0], task.radii[0], guide, 3.0, 1.5, h, z1, q, pairs)
            out.append((z1, q))
        assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])
        assert np.abs(out[0][1] - out[0][0]).max() > 0  # q != z1: the potentials contribute


@pytest.mark.parametrize("seed,spread", [(3, 10.0), (4, 40.0), (5, 300.0)])
def test_safety_near_equals_every_pair_from_a_reset_and_a_running_state(seed, spread):
    eta, adj, task = _fleet(seed, spread)
    cutoff = task.radii[0, 3]
    ws = pair_search(1, N)
    fp = fleet_pairs(0, ws, adj)
    a, b = np.zeros((N, N_STATS)), np.zeros((N, N_STATS))
    reset_safety(a)
    reset_safety(b)
    rng = np.random.default_rng(seed)
    for k in range(4):  # a few control steps of small moves: from inf, then running minima
        if k:
            eta[:, :2] += rng.normal(scale=0.3, size=(N, 2))
        accumulate_safety(eta, adj, task.obstacles[0], a)
        accumulate_safety_near(eta, adj, task.obstacles[0], b, fp, cutoff)
        assert np.array_equal(a, b)
    brute = np.hypot(*(eta[:, None, :2] - eta[None, :, :2]).transpose(2, 0, 1))
    np.fill_diagonal(brute, np.inf)
    assert np.all(b[:, ST_MIN_PAIR] <= brute.min(axis=1))  # independent: at most the last poses' nearest
    assert np.all(b[:, ST_MAX_EDGE] >= np.where(adj > 0, brute, 0).max(axis=1))
    if spread <= 40.0:
        assert (b[:, ST_MIN_PAIR] <= cutoff).any()  # the sweep branch was taken


@pytest.mark.parametrize("residual,comm", [(False, None), (True, {"loss": 0.3, "delay": 0.05})])
def test_a_large_fleet_steps_the_same_with_and_without_the_pair_search(residual, comm):
    n = PAIR_SEARCH_MIN + 8
    cfg = EnvConfig(scenario="random", n_vessels=n, residual=residual, comm=comm, fault_rate=0.02 if comm else None)
    sc = cfg.draw_scenario(np.random.default_rng(1))
    out = []
    for use in (True, False):
        sim = FleetSim([sc] * 2, SimSettings(residual=residual), parallel=residual)
        assert sim._pairs is not None
        if not use:
            sim._pairs = None
        rng, act = np.random.default_rng(0), np.random.default_rng(5)
        sim.reset(rng)
        for _ in range(15):
            obs, reward, *_ = sim.step(act.uniform(-1, 1, (2, n, 3)), rng)
        out.append(({k: v.copy() for k, v in sim.state._asdict().items()}, obs.copy(), reward.copy()))
    for k in out[0][0]:
        assert np.array_equal(out[0][0][k], out[1][0][k], equal_nan=True), k
    assert np.array_equal(out[0][1], out[1][1]) and np.array_equal(out[0][2], out[1][2])


def test_small_fleets_keep_the_all_pairs_loops():
    sc = EnvConfig(scenario="random", n_vessels=PAIR_SEARCH_MIN).draw_scenario(np.random.default_rng(0))
    assert FleetSim([sc])._pairs is None
