"""Scenarios (asv_envs.scenarios): the paper's preset against the spec, random draws, validation."""

import math

import numpy as np
import pytest

from asv_envs.core.disturbances import gauss_markov_step, sinusoid, sinusoid_force
from asv_envs.scenarios import (
    Disturbance,
    Formation,
    Path,
    Radii,
    Scenario,
    Sensor,
    make_scenario,
    peng2020,
    random_scenario,
)

TIMES = [0.0, 10.0, 29.5, 50.0, 100.0, 150.0, 199.0, 199.999, 200.0, 203.0, 207.5, 209.999, 210.0, 230.0, 250.0]


# ----------------------------------------------------------------------------- the paper's scenario


def test_peng2020_graph_leader_and_poses(spec):
    sc = make_scenario("peng2020")
    assert sc.name == "peng2020"
    assert sc.n_vessels == 5
    assert sorted(sc.edges) == spec.edges  # ships 1-2, 1-3, 3-5
    assert sc.leader == spec.leader  # ships 1 and 4
    adj = np.zeros((5, 5))
    for i, j in spec.edges:
        adj[i, j] = adj[j, i] = 1
    np.testing.assert_array_equal(sc.adjacency, adj)
    np.testing.assert_array_equal(sc.leader_weights, [1, 0, 0, 1, 0])
    np.testing.assert_array_equal(sc.initial_eta, spec.initial_eta)
    np.testing.assert_array_equal(sc.initial_nu, np.zeros((5, 3)))


def test_peng2020_obstacles_radii_speed_duration_disturbance(spec):
    sc = make_scenario("peng2020")
    np.testing.assert_array_equal(sc.obstacles, spec.obstacles)
    r = sc.radii
    assert (r.R, r.R_bar, r.R_m, r.R_bar_m) == (spec.R_, spec.R_bar, spec.R_m, spec.R_bar_m)
    # obstacle band R_o = 6 (the disc radius) to R_bar_o = 7
    assert np.all(sc.obstacles[:, 2] == spec.R_o)
    assert np.all(sc.obstacles[:, 2] + r.obstacle_margin == spec.R_bar_o)
    assert sc.u_s == spec.u_s
    assert sc.duration == spec.duration
    assert sc.disturbance.kind == "sinusoid" and sc.disturbance.scale == 1.0
    assert sc.actuator_limits is None
    assert sc.sensor.position_noise == 0 and sc.sensor.heading_noise == 0
    assert sc.mismatch.mass_scale == 1 and sc.mismatch.damping_scale == 1
    assert sc.vessel == "cybership2"
    assert sc.path_gains == (10.0, 10.0)  # lambda, mu


def test_peng2020_saturated_differs_only_in_limits(spec):
    nom, sat = make_scenario("peng2020"), make_scenario("peng2020-saturated")
    assert sat.name == "peng2020-saturated"
    assert sat.actuator_limits == spec.limits == (2.0, 2.0, 1.5)
    assert sat.limits_or_default() == (2.0, 2.0, 1.5)
    for field in ("edges", "leader", "u_s", "duration", "radii", "disturbance", "sensor", "mismatch", "vessel"):
        assert getattr(nom, field) == getattr(sat, field), field
    for field in ("initial_eta", "initial_nu", "obstacles"):
        np.testing.assert_array_equal(getattr(nom, field), getattr(sat, field))
    np.testing.assert_array_equal(nom.formation.offsets, sat.formation.offsets)


@pytest.mark.parametrize("t", TIMES)
def test_peng2020_formation_offsets_and_rates(spec, t):
    f = make_scenario("peng2020").formation
    np.testing.assert_allclose(f.offsets_at(t), spec.eta_id(t), rtol=0, atol=1e-14)
    np.testing.assert_allclose(f.rates_at(t), spec.eta_id_dot(t), rtol=0, atol=1e-14)
    a, a_dot = f.scale_at(t)
    assert a == pytest.approx(spec.a(t), abs=1e-14) and a_dot == pytest.approx(spec.a_dot(t), abs=1e-14)


def test_peng2020_scale_hand_values():
    f = make_scenario("peng2020").formation
    assert f.scale_at(0.0)[0] == pytest.approx(2.8 - 1.8 * math.cos(1.0), abs=1e-15)
    assert f.scale_at(205.0)[0] == pytest.approx(2.76 - 0.003 * 25, abs=1e-15)
    assert f.scale_at(205.0)[1] == pytest.approx(0.03, abs=1e-15)
    assert f.scale_at(210.0) == (2.76, 0.0)
    assert f.scale_at(1e4) == (2.76, 0.0)


@pytest.mark.parametrize("t", [1.0, 25.0, 60.0, 120.0, 180.0, 198.0, 202.0, 206.0, 208.5, 220.0])
def test_peng2020_offset_rate_is_the_time_derivative(t):
    f = make_scenario("peng2020").formation
    h = 1e-5
    fd = (f.offsets_at(t + h) - f.offsets_at(t - h)) / (2 * h)
    np.testing.assert_allclose(f.rates_at(t), fd, rtol=0, atol=1e-9)


@pytest.mark.parametrize("theta", [0.0, 1.0, 37.5, 250.0, 500.0])
def test_peng2020_path(spec, theta):
    eta0, eta0_theta = make_scenario("peng2020").path.eta0(np.array([theta]))
    np.testing.assert_allclose(eta0[0], spec.eta0(theta), rtol=0, atol=1e-13)
    np.testing.assert_allclose(eta0_theta[0], spec.eta0_theta(theta), rtol=0, atol=1e-15)


def test_path_eta0_keeps_the_shape_of_theta():
    path = make_scenario("peng2020").path
    eta0, d = path.eta0(np.zeros((4, 2)))
    assert eta0.shape == (4, 2, 3) and d.shape == (4, 2, 3)


# ----------------------------------------------------------------------------- curved paths

CURVED = [Path(origin=(1.0, -2.0), direction=(0.1, 0.05), amplitude=5.0, omega=0.02),
          Path(origin=(0.0, 0.0), direction=(-0.12, 0.03), amplitude=3.0, omega=0.05)]


@pytest.mark.parametrize("path", CURVED, ids=["curved-a", "curved-b"])
def test_curved_path_position_heading_and_derivative(path):
    theta = np.linspace(0.0, 300.0, 61)
    eta0, d = path.eta0(theta)
    # p(theta) = origin + theta d + A sin(omega theta) n, n the unit left normal of d
    dvec = np.array(path.direction)
    n = np.array([-dvec[1], dvec[0]]) / np.linalg.norm(dvec)
    p = np.array(path.origin) + theta[:, None] * dvec + path.amplitude * np.sin(path.omega * theta)[:, None] * n
    np.testing.assert_allclose(eta0[:, :2], p, rtol=0, atol=1e-12)
    # heading = atan2 of the numerical derivative of the position
    h = 1e-5
    ep, _ = path.eta0(theta + h)
    em, _ = path.eta0(theta - h)
    dp = (ep - em) / (2 * h)
    np.testing.assert_allclose(eta0[:, 2], np.arctan2(dp[:, 1], dp[:, 0]), rtol=0, atol=1e-8)
    np.testing.assert_allclose(d[:, :2], dp[:, :2], rtol=0, atol=1e-8)
    dpsi = np.angle(np.exp(1j * (ep[:, 2] - em[:, 2]))) / (2 * h)
    np.testing.assert_allclose(d[:, 2], dpsi, rtol=0, atol=1e-7)
    assert np.ptp(eta0[:, 2]) > 0.1  # the heading really varies


def test_random_curved_paths_heading_is_the_tangent():
    curved = [s for s in (random_scenario(seed=k) for k in range(30)) if s.path.amplitude > 0]
    assert curved, "no curved path among 30 random draws"
    for sc in curved[:5]:
        theta = np.linspace(0.0, sc.u_s * sc.duration, 41)
        eta0, _ = sc.path.eta0(theta)
        h = 1e-5
        dp = (sc.path.eta0(theta + h)[0] - sc.path.eta0(theta - h)[0]) / (2 * h)
        np.testing.assert_allclose(eta0[:, 2], np.arctan2(dp[:, 1], dp[:, 0]), rtol=0, atol=1e-8)


# ----------------------------------------------------------------------------- random scenarios

SEEDS = range(150)


def _reachable_from_leader(n, edges, leader):
    adj = {i: set() for i in range(n)}
    for i, j in edges:
        adj[i].add(j)
        adj[j].add(i)
    seen, stack = set(leader), list(leader)
    while stack:
        for j in adj[stack.pop()]:
            if j not in seen:
                seen.add(j)
                stack.append(j)
    return seen


def test_random_scenarios_are_feasible():
    for seed in SEEDS:
        sc = random_scenario(seed=seed)
        n = sc.n_vessels
        assert 3 <= n <= 8, seed
        assert len(sc.obstacles) <= 4, seed
        assert sc.leader and all(0 <= i < n for i in sc.leader), seed
        assert _reachable_from_leader(n, sc.edges, sc.leader) == set(range(n)), seed
        p = sc.initial_eta[:, :2]
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)
        assert d[np.triu_indices(n, 1)].min() > sc.radii.R_bar, seed
        assert all(d[i, j] < sc.radii.R_m for i, j in sc.edges), seed
        for ox, oy, rad in sc.obstacles:
            assert rad > 0
            assert np.hypot(p[:, 0] - ox, p[:, 1] - oy).min() > rad, seed
        assert sc.formation.offsets.shape == (n, 3)
        assert np.all(np.isfinite(sc.initial_eta))


def _fields(sc):
    out = {}
    for name in ("name", "edges", "leader", "path", "radii", "u_s", "duration", "disturbance", "sensor",
                 "mismatch", "actuator_limits", "vessel"):
        out[name] = getattr(sc, name)
    out["formation"] = (sc.formation.scale, sc.formation.params, sc.formation.offsets.tolist())
    for name in ("initial_eta", "initial_nu", "obstacles"):
        out[name] = getattr(sc, name).tolist()
    return out


@pytest.mark.parametrize("seed", [0, 1, 7, 123])
def test_random_scenarios_are_deterministic_per_seed(seed):
    a, b = random_scenario(seed=seed), random_scenario(seed=seed)
    assert _fields(a) == _fields(b)
    assert _fields(make_scenario("random", seed=seed)) == _fields(a)
    assert _fields(random_scenario(seed=seed + 1000)) != _fields(a)


@pytest.mark.parametrize("n", [1, 3, 5, 8])
def test_random_scenario_fleet_size(n):
    for seed in range(5):
        sc = make_scenario("random", seed=seed, n_vessels=n)
        assert sc.n_vessels == n
        assert _reachable_from_leader(n, sc.edges, sc.leader) == set(range(n))


def test_random_scenario_rejects_fleet_size():
    with pytest.raises(ValueError, match="n_vessels"):
        random_scenario(seed=0, n_vessels=17)


# ----------------------------------------------------------------------------- validation


def _peng_replace(**kw):
    return peng2020().replace(**kw)


def _eta_with(i, xy):
    eta = peng2020().initial_eta.copy()
    eta[i, :2] = xy
    return eta


@pytest.mark.parametrize(
    "build, message",
    [
        (lambda: _peng_replace(edges=((0, 1), (0, 2))), r"disconnected.*\[4\]"),
        (lambda: _peng_replace(initial_eta=_eta_with(1, (2.5, 2.5))), r"vessels 0 and 1 .*collision radius"),
        (lambda: _peng_replace(initial_eta=_eta_with(4, (20.0, -2.0))), r"edge \(2, 4\).*R_bar_m"),
        (lambda: _peng_replace(initial_eta=_eta_with(3, (23.0, 33.0))), r"vessel 3 starts inside obstacle 0"),
        (lambda: make_scenario("peng2021"), r"unknown scenario 'peng2021'"),
        (lambda: peng2020().replace(speed=3.0), r"no field.*speed"),
        (lambda: make_scenario("peng2020", duraton=10.0), r"no field.*duraton"),
        (lambda: _peng_replace(edges=((0, 1), (0, 2), (2, 5))), r"invalid graph edge \(2, 5\)"),
        (lambda: _peng_replace(edges=((0, 1), (0, 2), (2, 2), (2, 4))), r"invalid graph edge \(2, 2\)"),
        (lambda: _peng_replace(leader=()), r"leader"),
        (lambda: _peng_replace(leader=(7,)), r"leader"),
        (lambda: _peng_replace(formation=Formation(offsets=np.zeros((4, 3)))), r"4 offsets for 5 vessels"),
        (lambda: _peng_replace(obstacles=[[23.0, 35.0, -1.0]]), r"obstacle radii"),
        (lambda: _peng_replace(actuator_limits=(2.0, 2.0)), r"actuator_limits"),
        (lambda: _peng_replace(actuator_limits=(2.0, 0.0, 1.5)), r"actuator_limits"),
        (lambda: _peng_replace(u_s=0.0), r"u_s"),
        (lambda: _peng_replace(vessel="cybership3"), r"unknown vessel preset"),
        (lambda: _peng_replace(initial_eta=np.zeros((5, 2))), r"initial_eta"),
        (lambda: _peng_replace(initial_nu=np.zeros((4, 3))), r"initial_nu"),
        (lambda: Radii(R=2.0, R_bar=1.0), r"Radii"),
        (lambda: Formation(offsets=np.zeros((5, 3)), scale="exponential"), r"unknown formation scale"),
        (lambda: Disturbance(kind="tsunami"), r"unknown disturbance kind"),
        (lambda: Sensor(position_noise=-0.1), r"Sensor"),
        (lambda: Path(direction=(0.0, 0.0)), r"non-zero"),
    ],
    ids=["disconnected", "overlapping", "edge-too-long", "inside-obstacle", "unknown-preset", "unknown-field",
         "unknown-override", "edge-index", "self-loop", "no-leader", "bad-leader", "offset-count", "obstacle-radius",
         "limits-length", "limits-zero", "u_s", "vessel", "eta-shape", "nu-shape", "radii-order", "scale-kind",
         "disturbance-kind", "sensor-noise", "path-direction"],
)
def test_infeasible_or_invalid_scenarios_raise_naming_the_problem(build, message):
    with pytest.raises(ValueError, match=message):
        build()


def test_replace_validates_and_keeps_the_original():
    sc = peng2020()
    short = sc.replace(duration=40.0)
    assert short.duration == 40.0 and sc.duration == 250.0
    assert isinstance(short, Scenario)


def test_scenario_arrays_are_read_only():
    sc = peng2020()
    for arr in (sc.initial_eta, sc.initial_nu, sc.obstacles, sc.formation.offsets):
        with pytest.raises(ValueError):
            arr[0, 0] = 99.0


# ----------------------------------------------------------------------------- disturbances


@pytest.mark.parametrize("t", [0.0, 1.3, 17.0, 52.36, 100.0, 249.9])
def test_sinusoid_disturbance_is_the_spec_formula(spec, t):
    np.testing.assert_allclose(sinusoid(t)[0], spec.w(t), rtol=0, atol=1e-15)
    np.testing.assert_allclose(sinusoid_force(t, 0.5), 0.5 * spec.w(t), rtol=0, atol=1e-15)


def test_sinusoid_disturbance_hand_value_at_zero():
    np.testing.assert_allclose(sinusoid(0.0)[0], [0.13, -0.09 - 0.1, -0.1 * math.sin(math.pi / 3)], atol=1e-15)


def test_gauss_markov_step_is_stationary_with_the_right_correlation():
    rng = np.random.default_rng(3)
    sigma, tau_c, dt = np.array([0.2, 0.2, 0.1]), 20.0, 0.5
    b0 = sigma * rng.standard_normal((200_000, 3))
    b1 = gauss_markov_step(b0, sigma, tau_c, dt, rng)
    np.testing.assert_allclose(b1.std(axis=0), sigma, rtol=0.01)
    phi = math.exp(-dt / tau_c)
    corr = np.mean(b0 * b1, axis=0) / sigma**2
    np.testing.assert_allclose(corr, phi, atol=0.01)
