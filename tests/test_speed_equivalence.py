"""The speed work keeps every result: array workers, the pruned safety scan, the kernel's start-state copy.

Each test compares against an independent computation (plain Python / numpy loops), exactly
(bit-identical) where the code claims it.
"""

import math

import numpy as np
import pytest

from asv_envs.core.disturbances import sinusoid_force
from asv_envs.core.plant import measure_fleet, plant_force
from asv_envs.core.state import N_STATS, ST_MAX_EDGE, ST_MIN_CLEARANCE, ST_MIN_PAIR
from asv_envs.sim.fleet_sim import FleetSim, SimSettings
from asv_envs.task.presets import make_scenario
from asv_envs.task.safety import accumulate_safety, reset_safety, safety_figures


def brute_safety(eta, adj, obst, stats):
    """All-pairs reference of accumulate_safety (every distance evaluated)."""
    out = stats.copy()
    n = len(eta)
    for i in range(n):
        for j in range(n):
            if j == i:
                continue
            d = float(np.hypot(eta[i, 0] - eta[j, 0], eta[i, 1] - eta[j, 1]))  # the C hypot, as numba (not CPython's own)
            out[i, ST_MIN_PAIR] = min(out[i, ST_MIN_PAIR], d)
            if adj[i, j] != 0.0:
                out[i, ST_MAX_EDGE] = max(out[i, ST_MAX_EDGE], d)
        for k in range(len(obst)):
            if obst[k, 2] > 0.0:
                c = float(np.hypot(eta[i, 0] - obst[k, 0], eta[i, 1] - obst[k, 1])) - obst[k, 2]
                out[i, ST_MIN_CLEARANCE] = min(out[i, ST_MIN_CLEARANCE], c)
    return out


@pytest.mark.parametrize("n", [1, 2, 5, 40, 130])
@pytest.mark.parametrize("layout", ["spread", "clusters", "grid_ties"])
def test_pruned_safety_scan_equals_all_pairs_exactly(n, layout):
    rng = np.random.default_rng(n)
    if layout == "spread":
        xy = rng.uniform(-200.0, 200.0, (n, 2))
    elif layout == "clusters":  # two tight clusters far apart: nearest distances tiny, many far pairs
        xy = rng.normal(0.0, 0.3, (n, 2)) + np.where(rng.random((n, 1)) < 0.5, 0.0, 5e4)
    else:  # a unit grid: many equal nearest distances (ties at exactly 1.0)
        side = int(math.ceil(math.sqrt(n)))
        xy = np.array([[i % side, i // side] for i in range(n)], dtype=float)
    eta = np.column_stack([xy, rng.uniform(-3, 3, n)])
    adj = (rng.random((n, n)) < 0.05).astype(float)
    adj = np.maximum(adj, adj.T)
    np.fill_diagonal(adj, 0.0)
    obst = np.array([[10.0, 5.0, 3.0], [0.0, 0.0, 0.0], [-30.0, 40.0, 8.0]])
    stats = np.zeros((n, N_STATS))
    reset_safety(stats)
    ref = stats.copy()
    for step in range(3):  # running figures: later folds start from earlier minima
        eta = eta + np.column_stack([rng.normal(0, 0.5, (n, 2)), np.zeros(n)])
        ref = brute_safety(eta, adj, obst, ref)
        accumulate_safety(eta, adj, obst, stats)
        np.testing.assert_array_equal(stats, ref)


def test_fleet_info_figures_equal_safety_figures():
    sim = FleetSim([make_scenario("random", seed=3, n_vessels=12)], parallel=False)
    rng = np.random.default_rng(0)
    sim.reset(rng)
    for _ in range(3):
        sim.step(rng.uniform(-1, 1, (1, 12, 3)), rng)
    info = sim.fleet_info(0)
    fig = safety_figures(sim.state.eta[0], sim.task.adj[0], sim.task.obstacles[0])
    np.testing.assert_array_equal(info["closest_vessel_each"], fig["closest_vessel"])
    np.testing.assert_array_equal(info["longest_edge_each"], fig["longest_edge"])
    np.testing.assert_array_equal(info["closest_obstacle_each"], fig["closest_obstacle"])
    assert info["closest_vessel"] == fig["min_pair"] and info["longest_edge"] == fig["max_edge"]
    d = np.linalg.norm(sim.state.eta[0, :, :2] - sim.state.eta_des[0, :, :2], axis=1)
    np.testing.assert_allclose(info["formation_error"], d, rtol=1e-15, atol=0)


def test_plant_force_is_the_sinusoid_plus_the_current():
    for t in (0.0, 1.3, 77.0):
        ref = sinusoid_force(t, 0.7)
        assert plant_force(t, 1, 0.7, None) == ref
        assert plant_force(t, 0, 0.7, None) == (0.0, 0.0, 0.0)
        cur = np.array([0.5, -0.25, 0.125])
        got = plant_force(t, 1, 0.7, cur)
        assert got == (ref[0] + 0.5, ref[1] - 0.25, ref[2] + 0.125)


def test_measure_fleet_samples_every_few_steps_with_dropout_and_outliers():
    rng = np.random.default_rng(1)
    n = 4
    eta = rng.normal(size=(n, 3))
    noise = rng.normal(size=(2, 3, n, 3))  # (n_inner, B, N, 3); fleet b = 1, step k = 1
    eta_m = np.zeros((n, 3))
    assert measure_fleet(eta, eta_m, noise, 1, 1, 0, 3, None, None) == 1  # not due: held
    assert measure_fleet(eta, eta_m, noise, 1, 1, 1, 3, None, None) == 2
    np.testing.assert_array_equal(eta_m, 0.0)
    assert measure_fleet(eta, eta_m, noise, 1, 1, 2, 3, None, None) == 0  # due: sampled
    np.testing.assert_array_equal(eta_m, eta + noise[1, 1])
    held = np.full((n, 3), 9.0)
    dropout = np.array([False, True, False, False])
    outlier = np.zeros((n, 3))
    outlier[2] = (1.5, -2.0, 0.0)
    assert measure_fleet(eta, held, np.zeros((0, 3, n, 3)), 0, 1, 0, 1, dropout, outlier) == 0
    np.testing.assert_array_equal(held[1], 9.0)  # dropout keeps the last measurement
    np.testing.assert_array_equal(held[[0, 3]], eta[[0, 3]])
    np.testing.assert_array_equal(held[2], eta[2] + outlier[2])


def test_a_diverging_fleet_keeps_its_start_state_while_the_others_advance():
    sc = make_scenario("peng2020")
    sim = FleetSim([sc, sc], SimSettings(action_scale=(1e7, 1e7, 1e7), actuator_limits="none"), parallel=False)
    rng = np.random.default_rng(0)
    sim.reset(rng)
    st = sim.state
    before = {k: getattr(st, k).copy() for k in ("eta", "nu", "t", "theta", "vartheta", "ctrl")}
    a = np.zeros((2, 5, 3))
    a[0] = 1.0  # 1e7 N: fleet 0 diverges within the step; fleet 1 gets no force
    _, reward, term, _, terms = sim.step(a, rng)
    assert st.diverged[0] and not st.diverged[1] and term[0] and not term[1]
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(st, k)[0], v[0], err_msg=k)
    assert st.t[1] == pytest.approx(sim.dt) and not np.array_equal(st.eta[1], before["eta"][1])
    assert np.all(terms["divergence"][0] == -sim.reward_weights.divergence)
    # the path term of the restored fleet: theta is back at its start value, so |0 - u_s| / u_s = 1
    np.testing.assert_allclose(terms["path"][0], -sim.reward_weights.path * 1.0)
