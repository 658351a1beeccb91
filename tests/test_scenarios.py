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
    # the first release refused n_vessels > 16; fleets of any size up to MAX_VESSELS are served now
    from asv_envs.task.random_scenario import MAX_VESSELS

    for bad in (0, -3, MAX_VESSELS + 1):
        with pytest.raises(ValueError, match="n_vessels"):
            random_scenario(seed=0, n_vessels=bad)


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


# ----------------------------------------------------------------------------- fleets of any size

import hashlib  # noqa: E402

from asv_envs.core.dynamics import CYBERSHIP2_LIMITS  # noqa: E402
from asv_envs.task import random_scenario as rs_module  # noqa: E402
from asv_envs.task.formations import ALL_FAMILIES, FAMILIES, formation_offsets  # noqa: E402
from asv_envs.task.guidance import path_eval  # noqa: E402


def _reference_family_offsets(family, n):
    """The first release's `_family_offsets`, copied verbatim (the reference of bit-identity)."""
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
    return np.array(pts, dtype=np.float64)


def _reference_random_scenario(seed=None, n_vessels=None, rng=None):
    """The first release's `random_scenario` (n <= 8), copied verbatim but for the error type."""
    rng = np.random.default_rng(seed) if rng is None else rng
    radii = Radii()
    for _ in range(1000):
        n = int(rng.integers(3, 9)) if n_vessels is None else int(n_vessels)
        family = FAMILIES[int(rng.integers(len(FAMILIES)))]
        heading = rng.uniform(-math.pi, math.pi)
        c, s = math.cos(heading), math.sin(heading)
        local = _reference_family_offsets(family, n)
        local = local[rng.permutation(n)] if n > 1 else local
        pts = np.stack([c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1]], axis=1)
        pts -= pts[0]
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
        speed = rng.uniform(0.2, 0.32)
        u_s = 2.0
        dvec = (speed / u_s) * np.array([c, s])
        if rng.random() < 0.5:
            amplitude, omega = 0.0, 0.0
        else:
            wavelength = rng.uniform(50.0, 100.0)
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
        dist = Disturbance(kind=kind, scale=float(rng.uniform(0.5, 1.5)),
                           sigma=tuple(float(x) for x in rng.uniform(0.05, 0.25) * np.array([1.0, 1.0, 0.5])))
        level = int(rng.integers(3))
        sensor = Sensor(position_noise=(0.0, 0.005, 0.01)[level], heading_noise=(0.0, 0.0025, 0.005)[level])
        return Scenario(name="random", edges=tuple(edges), leader=leader, path=path, formation=formation,
                        initial_eta=eta_init, obstacles=obstacles, radii=radii, u_s=u_s, duration=duration,
                        disturbance=dist, sensor=sensor, actuator_limits=CYBERSHIP2_LIMITS)
    raise ValueError("no feasible draw")


def _q(v: float) -> str:
    """v to 10 significant digits, or to 1e-9 below 1 (no sign on a zero): robust to last-bit differences between
    CPUs, where numpy's vectorised sin, cos and exp may take different code paths."""
    return f"{v:.9e}" if abs(v) >= 1.0 else f"{round(v, 9) + 0.0:.9f}"


def _draw_bytes(sc, exact: bool = True):
    """Every drawn number of a scenario: exactly (float64 bytes), or with `exact` False rounded by `_q`."""
    if exact:
        f = lambda xs: np.asarray(xs, dtype=np.float64).tobytes().hex()  # noqa: E731
    else:
        f = lambda xs: ",".join(_q(float(v)) for v in np.asarray(xs, dtype=np.float64).ravel())  # noqa: E731
    p, dist, sen = sc.path, sc.disturbance, sc.sensor
    parts = [repr([list(e) for e in sc.edges]), repr(list(sc.leader)), f([*p.origin, *p.direction, p.amplitude, p.omega]),
             sc.formation.scale, f(sc.formation.params), f(sc.formation.offsets), f(sc.initial_eta), f(sc.obstacles),
             dist.kind, f([dist.scale, *dist.sigma]), f([sen.position_noise, sen.heading_noise]), f([sc.u_s, sc.duration])]
    return "|".join(parts)


@pytest.mark.parametrize("family", FAMILIES)
def test_formation_offsets_bit_identical_to_the_first_release_for_n_up_to_8(family):
    for n in range(1, 9):
        ref = _reference_family_offsets(family, n)
        got = formation_offsets(family, n)
        assert got.shape == ref.shape == (n, 2)
        assert got.tobytes() == ref.tobytes(), (family, n)


@pytest.mark.parametrize("n", [None, 1, 2, 3, 4, 5, 6, 7, 8])
def test_random_scenario_bit_identical_to_the_first_release(n):
    for seed in range(40):
        assert _draw_bytes(random_scenario(seed=seed, n_vessels=n)) == _draw_bytes(_reference_random_scenario(seed, n)), seed
    # successive draws from one Generator (the envs' resets) consume the same numbers
    rng_a, rng_b = np.random.default_rng(77), np.random.default_rng(77)
    for _ in range(8):
        assert _draw_bytes(random_scenario(n_vessels=n, rng=rng_a)) == _draw_bytes(_reference_random_scenario(None, n, rng_b))
    assert rng_a.bit_generator.state == rng_b.bit_generator.state


# sha256 of seeds 0..59 and ten draws from default_rng(2024), every number rounded by `_q`. The exact-byte hashes
# were computed from the first release's code before formations.py existed (independent of the reference copy
# above, which shares path_eval etc.), and the code matched them on the earlier rounds' machines and CI up to
# 2de5ca2; on a machine with AVX2 and no AVX-512 six of them failed with that code (numpy's vectorised sin and cos
# differing in the last bit, our reading), so these rounded hashes were computed from that code on that machine.
FIRST_RELEASE_HASHES = {None: "bfbd2847becb83b2", 1: "dcc150c0276396f6", 2: "bd6dc03b11ffbee0", 3: "1497ee3a7513f21a",
                        4: "0ffca6112e3fcf1e", 5: "da78dbc2ca67d75a", 6: "3b4223e0a144a5b9", 7: "105c6cf5d6136fd1",
                        8: "0767ef5b31a5d58c"}


@pytest.mark.parametrize("n", list(FIRST_RELEASE_HASHES))
def test_random_scenario_matches_stored_first_release_hashes(n):
    h = hashlib.sha256()
    for seed in range(60):
        h.update(hashlib.sha256(_draw_bytes(random_scenario(seed=seed, n_vessels=n), exact=False).encode()).hexdigest().encode())
    rng = np.random.default_rng(2024)
    for _ in range(10):
        h.update(hashlib.sha256(_draw_bytes(random_scenario(n_vessels=n, rng=rng), exact=False).encode()).hexdigest().encode())
    h.update(repr(int(rng.integers(2**62))).encode())
    assert h.hexdigest()[:16] == FIRST_RELEASE_HASHES[n]


def _min_spacing_graph_connected(pts, tol=1e-9):
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    n = len(pts)
    if n == 1:
        return True
    m = d[np.triu_indices(n, 1)].min()
    adj = d <= m + tol
    seen, stack = {0}, [0]
    while stack:
        for j in np.flatnonzero(adj[stack.pop()]):
            if int(j) not in seen:
                seen.add(int(j))
                stack.append(int(j))
    return len(seen) == n


SPACING = {"line": 1.0, "wedge": 0.8 * math.sqrt(2), "diamond": 0.8 * math.sqrt(2), "circle": 1.0, "grid": 1.0}


@pytest.mark.parametrize("family", ALL_FAMILIES)
def test_formation_offsets_any_size_spacing_and_connectivity(family):
    for n in [1, 2, 3, 7, 9, 10, 15, 16, 17, 50, 64, 100, 257]:
        pts = formation_offsets(family, n)
        assert pts.shape == (n, 2) and pts.dtype == np.float64
        if n > 1:
            d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
            assert d[np.triu_indices(n, 1)].min() == pytest.approx(SPACING[family], rel=1e-9), (family, n)
        # the min-spacing graph is connected: a short-link spanning tree never needs a long edge
        assert _min_spacing_graph_connected(pts), (family, n)


@pytest.mark.parametrize("r", [1, 2, 3, 4, 7])
def test_diamond_fills_the_l1_diamond_at_square_sizes(r):
    pts = formation_offsets("diamond", (r + 1) ** 2) / 0.8
    x, y = np.round(pts[:, 0]).astype(int), np.round(pts[:, 1]).astype(int)
    np.testing.assert_allclose(pts, np.c_[x, y], atol=1e-12)
    want = {(u - r, v) for u in range(-r, r + 1) for v in range(-r, r + 1) if abs(u) + abs(v) <= r and (u + v - r) % 2 == 0}
    assert set(zip(x.tolist(), y.tolist())) == want and len(want) == (r + 1) ** 2
    # rows front to back; a larger diamond keeps the first release's 8-point prefix
    assert np.all(np.diff(x) <= 0)
    np.testing.assert_array_equal(formation_offsets("diamond", 40)[:8], _reference_family_offsets("diamond", 8))


def test_grid_hand_values():
    np.testing.assert_array_equal(formation_offsets("grid", 5),
                                  [[0, -1], [0, 0], [0, 1], [-1, -1], [-1, 0]])
    np.testing.assert_array_equal(formation_offsets("grid", 4), [[0, -0.5], [0, 0.5], [-1, -0.5], [-1, 0.5]])


def test_formation_offsets_rejects_bad_input():
    with pytest.raises(ValueError, match="unknown formation family 'star'"):
        formation_offsets("star", 4)
    with pytest.raises(ValueError, match="n must be >= 1"):
        formation_offsets("line", 0)
    with pytest.raises(TypeError, match="n must be an integer"):
        formation_offsets("line", 2.0)


def _old_prim(w):
    n = len(w)
    in_tree, edges = {0}, []
    while len(in_tree) < n:
        best = min(((w[i, j], i, j) for i in in_tree for j in range(n) if j not in in_tree))
        edges.append((best[1], best[2]))
        in_tree.add(best[2])
    return edges


def test_spanning_tree_equals_the_first_release_loop_including_ties():
    rng = np.random.default_rng(5)
    for trial in range(300):
        n = int(rng.integers(1, 14))
        if trial % 2:  # heavy ties: small integer weights
            w = rng.integers(0, 3, size=(n, n)).astype(float)
        else:
            w = rng.uniform(0, 10, size=(n, n))
        w = np.minimum(w, w.T)
        assert rs_module.spanning_tree(w) == _old_prim(w), trial


def test_spanning_tree_is_minimal():
    # total weight equals scipy-free Kruskal on random points
    rng = np.random.default_rng(8)
    for _ in range(20):
        n = int(rng.integers(2, 60))
        x = rng.normal(size=(n, 2))
        w = np.linalg.norm(x[:, None] - x[None], axis=-1)
        edges = rs_module.spanning_tree(w)
        parent = list(range(n))

        def find(a):
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            return a

        total = 0.0
        for k in np.argsort(w[np.triu_indices(n, 1)], kind="stable"):
            i, j = np.triu_indices(n, 1)[0][k], np.triu_indices(n, 1)[1][k]
            if find(i) != find(j):
                parent[find(i)] = find(j)
                total += w[i, j]
        assert len(edges) == n - 1
        assert sum(w[i, j] for i, j in edges) == pytest.approx(total, rel=1e-12)


def _assert_feasible(sc, n):
    assert sc.n_vessels == n
    assert len(sc.edges) == n - 1
    assert _reachable_from_leader(n, sc.edges, sc.leader) == set(range(n))
    p = sc.initial_eta[:, :2]
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    if n > 1:
        assert d[np.triu_indices(n, 1)].min() > sc.radii.R_bar
    assert all(d[i, j] < sc.radii.R_m for i, j in sc.edges)
    for ox, oy, rad in sc.obstacles:
        assert np.hypot(p[:, 0] - ox, p[:, 1] - oy).min() - rad > sc.radii.obstacle_margin + 1
    assert len(sc.obstacles) <= 4
    assert sc.formation.offsets.shape == (n, 3)
    # the formation at t = 0 is the jittered start's centre: each start within the 1.5 m jitter box
    a0 = sc.formation.offsets_at(0.0)[:, :2]
    x0, y0 = path_eval(sc.path.vector(), 0.0)[:2]
    assert np.abs(p - a0 - [x0, y0]).max() <= 1.5


@pytest.mark.parametrize("n", [9, 12, 16, 17, 33, 64, 128, 256])
def test_random_scenario_large_fleets_are_feasible(n):
    draws = []
    for seed in range(6 if n <= 64 else 2):
        sc = make_scenario("random", seed=seed, n_vessels=n)
        _assert_feasible(sc, n)
        assert _fields(random_scenario(seed=seed, n_vessels=n)) == _fields(sc)  # deterministic
        draws.append(sc.initial_eta.tobytes())
    assert len(set(draws)) == len(draws)  # seeds differ


def test_random_scenario_scale_bounds_hold_for_every_family_at_large_n():
    # scale bounds a_lo = 2.4 / min pair <= a_hi = 4.5 / max edge for every family at large N:
    # the formation's scaled closest pair is >= 2.4 m and its longest tree edge <= 4.5 m
    rng = np.random.default_rng(11)
    for family in ALL_FAMILIES:
        for n in [9, 40, 200]:
            pts = formation_offsets(family, n)
            d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
            for _ in range(3):
                w = d * rng.uniform(1.0, 1.6, size=d.shape)
                edges = rs_module.spanning_tree(np.minimum(w, w.T))
                ratio = max(d[i, j] for i, j in edges) / d[np.triu_indices(n, 1)].min()
                assert ratio <= 1.6 + 1e-9 < 4.5 / 2.4, (family, n)


@pytest.mark.parametrize("n", [np.int64(12), np.int32(5), 1])
def test_random_scenario_accepts_numpy_integers(n):
    assert random_scenario(seed=3, n_vessels=n).n_vessels == int(n)


@pytest.mark.parametrize("bad, exc", [(True, TypeError), (2.7, TypeError), (5.0, TypeError), ("5", TypeError),
                                      (np.float64(4), TypeError), (0, ValueError), (-1, ValueError)])
def test_random_scenario_validates_n_vessels(bad, exc):
    with pytest.raises(exc, match="n_vessels"):
        random_scenario(seed=0, n_vessels=bad)
    with pytest.raises(exc, match="n_vessels"):
        make_scenario("random", seed=0, n_vessels=bad)


def test_random_scenario_bounded_redraws_raise_naming_the_reason(monkeypatch):
    monkeypatch.setattr(rs_module, "MAX_ATTEMPTS", 15)
    monkeypatch.setattr(rs_module, "_JITTER", 40.0)  # starts scattered over 80 m: edges break
    with pytest.raises(ValueError, match=r"n_vessels=5 in 15 attempts.*R_"):
        random_scenario(seed=0, n_vessels=5)
    monkeypatch.setattr(rs_module, "_VESSEL_TRIES", 2)
    with pytest.raises(ValueError, match=r"n_vessels=40 in 15 attempts.*not placeable in 2 jitter draws"):
        random_scenario(seed=0, n_vessels=40)


def test_waves_disturbance_json_round_trip_and_defaults():
    import json

    from asv_envs.core.waves import Waves

    d = Disturbance(kind="waves", hs=0.05, tp=1.2, direction=-2.0, gamma=1.0, n_components=64, wf_gain=0.5,
                    drift_coeff=0.3, currents=True, sigma=(0.1, 0.1, 0.02), tau_c=8.0, bias=(0.1, 0.0, 0.0))
    sc = make_scenario("peng2020-saturated", disturbance=d)
    back = Scenario.from_dict(json.loads(json.dumps(sc.to_dict(), allow_nan=False)))
    assert back.disturbance == d and isinstance(back.disturbance.n_components, int)
    assert back.disturbance.currents is True and back.disturbance.gauss_markov
    assert sc.to_dict()["disturbance"]["hs"] == 0.05
    # the sea it describes, for the standalone model
    assert d.waves() == Waves(hs=0.05, tp=1.2, direction=-2.0, gamma=1.0, n_components=64, wf_gain=0.5, drift_coeff=0.3)
    assert Disturbance(kind="gauss_markov").waves() is None and not Disturbance(kind="waves").gauss_markov
    # defaults: a moderate model-scale sea (Hs 2.1 m, Tp 8.4 s at 1:70), JONSWAP gamma 3.3
    w = Disturbance(kind="waves")
    assert (w.hs, w.tp, w.direction, w.gamma, w.n_components, w.currents) == (0.03, 1.0, 0.0, 3.3, 100, False)
    # the wave fields are validated with every kind, and old dicts (without them) still load
    with pytest.raises(ValueError, match=r"Disturbance\.tp"):
        Disturbance(kind="none", tp=-1.0)
    old = {"kind": "gauss_markov", "scale": 1.0, "sigma": [0.2, 0.2, 0.1], "tau_c": 20.0, "bias": [0.0, 0.0, 0.0]}
    assert Scenario.from_dict({**sc.to_dict(), "disturbance": old}).disturbance == Disturbance(kind="gauss_markov")
