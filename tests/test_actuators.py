"""CyberShip II actuators: forward model, allocation, lag/rate limits, normalised actions.

The reference forward model below is typed from the equations of Skjetne, Smogeli and Fossen
(2004) as listed in the module docstring, independently of the kernels; allocation results
are compared with a multi-start bounded optimisation over the actuator commands (scipy).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from asv_envs.core import actuators as A

scipy_optimize = pytest.importorskip("scipy.optimize")

CS2 = A.Actuators()
P = CS2.vector()
PU = A.PRESETS["cybership2_underactuated"].vector()


def ref_forces(n, delta, u, bow=True):
    """Plain-Python transcription of the model (coefficients typed from the paper's table)."""
    Tnn_p, Tnu_p, Tnn_m, Tnu_m, Tn3 = 3.65034e-3, 1.52468e-4, 5.10256e-3, 4.55822e-2, 1.56822e-4
    Ld_p, Ldd_p, Ld_m, Ldd_m = 6.43306, 5.83594, 3.19573, 2.34356
    rho, d, ku = 1014.0, 0.06, 0.5

    def thrust(ni):
        if ni >= max(0.0, Tnu_p / Tnn_p * u):
            return Tnn_p * abs(ni) * ni - Tnu_p * abs(ni) * u
        if ni <= min(0.0, Tnu_m / Tnn_m * u):
            return Tnn_m * abs(ni) * ni - Tnu_m * abs(ni) * u
        return 0.0

    def lift(di, T):
        ur = u + ku * (math.sqrt(max(0.0, 8 * T / (math.pi * rho * d * d) + u * u)) - u) if u >= 0 else u
        if ur >= 0:
            return (Ld_p * di - Ldd_p * abs(di) * di) * abs(ur) * ur
        return (Ld_m * di - Ldd_m * abs(di) * di) * abs(ur) * ur

    T1, T2 = thrust(n[0]), thrust(n[1])
    T3 = Tn3 * abs(n[2]) * n[2] if bow else 0.0
    L1, L2 = lift(delta[0], T1), lift(delta[1], T2)
    # positions: T1 (-0.499, -0.078), T2 (-0.499, +0.078), T3 (0.466, 0), rudders x = -0.549
    X = T1 + T2
    Y = T3 + L1 + L2
    N = 0.078 * T1 - 0.078 * T2 + 0.466 * T3 - 0.549 * (L1 + L2)
    return np.array([X, Y, N])


def forces(c, u, p=P):
    return np.array(A.actuator_forces(np.asarray(c[:3], float), np.asarray(c[3:], float), np.array([u, 0.0, 0.0]), p))


@pytest.mark.parametrize(
    "c,u",
    [
        ((20.0, -10.0, 50.0, 0.2, -0.3), 0.4),
        ((33.1, 33.1, 0.0, 0.0, 0.0), 0.0),
        ((-19.8, 5.0, -80.0, -0.5, 0.6), 0.0),
        ((10.0, 12.0, 30.0, 0.3, 0.3), -0.3),
        ((-15.0, -15.0, 0.0, 0.4, -0.4), 0.8),
        ((0.01, -0.01, 0.0, 0.2, 0.2), 0.5),  # both in the dead band
    ],
)
def test_forward_model_matches_transcription(c, u):
    np.testing.assert_allclose(forces(c, u), ref_forces(c[:3], c[3:], u), rtol=1e-12, atol=1e-12)
    x = np.array(c, dtype=float)
    np.testing.assert_allclose(A.produced_tau(x, np.array([u, 0.1, -0.2]), P), forces(c, u), rtol=0, atol=0)


def test_forward_model_hand_values():
    # bollard pull, both propellers at 33.1 rps: 2 x 3.65034e-3 x 33.1^2 = 7.99869... N, no yaw
    X, Y, N = forces((33.1, 33.1, 0, 0, 0), 0.0)
    assert X == pytest.approx(2 * 3.65034e-3 * 33.1**2, rel=1e-12) and abs(Y) < 1e-15 and abs(N) < 1e-15
    assert X == pytest.approx(7.99870, abs=1e-5)
    # reverse, 19.8 rps: -2 x 5.10256e-3 x 19.8^2 = -4.00082 N (asymmetric: 1.398 x forward coefficient)
    assert forces((-19.8, -19.8, 0, 0, 0), 0.0)[0] == pytest.approx(-4.000815, abs=1e-6)
    # port propeller alone (y = -0.078) turns the bow to starboard: N = +0.078 T
    T = 3.65034e-3 * 20.0**2
    np.testing.assert_allclose(forces((20, 0, 0, 0, 0), 0.0), (T, 0, 0.078 * T), atol=1e-14)
    # bow thruster, 100 rps: 1.56822 N at x = 0.466
    np.testing.assert_allclose(forces((0, 0, 100, 0, 0), 0.0), (0, 1.56822, 0.466 * 1.56822), rtol=1e-12)
    # rudder at bollard: u_rud = 0.5 sqrt(8 T / (pi rho d^2)) with T = 3.65034e-3 * 30^2 = 3.285306 N
    ur = 0.5 * math.sqrt(8 * 3.285306 / (math.pi * 1014 * 0.0036))
    L = (6.43306 * 0.3 - 5.83594 * 0.09) * ur**2
    np.testing.assert_allclose(forces((30, 30, 0, 0.3, 0.0), 0.0), (2 * 3.285306, L, -0.549 * L), rtol=1e-6)
    assert L > 0  # positive rudder angle: positive sway force, negative yaw (rudder aft)


def test_dead_band_and_speed_loss():
    u = 0.5
    nbar = 1.52468e-4 / 3.65034e-3 * u  # 0.0209 rps
    assert forces((0.9 * nbar, 0, 0, 0, 0), u)[0] == 0.0
    assert forces((1.1 * nbar, 0, 0, 0, 0), u)[0] > 0.0
    # thrust falls with advance speed, more steeply in reverse
    assert forces((20, 20, 0, 0, 0), 0.5)[0] < forces((20, 20, 0, 0, 0), 0.0)[0]
    assert forces((-15, -15, 0, 0, 0), 0.5)[0] < forces((-15, -15, 0, 0, 0), 0.0)[0] < 0


def test_envelope_reaches_issue_targets():
    assert forces((CS2.n_max, CS2.n_max, 0, 0, 0), 0.0)[0] == pytest.approx(8.0, abs=0.01)
    assert forces((CS2.n_min, CS2.n_min, 0, 0, 0), 0.0)[0] == pytest.approx(-4.0, abs=0.01)
    stall = 6.43306 / (2 * 5.83594)
    Y = forces((CS2.n_max, CS2.n_max, CS2.n3_max, stall, stall), 0.0)[1]
    assert 3.8 < Y < 4.3


# ---------------------------------------------------------------- allocation


def brute_force_residual(tau, u, p, lo, hi, rng, starts=15, seed_cmd=None):
    """Smallest |tau - tau(c)|^2 over commands c in [lo, hi] (multi-start L-BFGS-B)."""
    nu = np.array([u, 0.0, 0.0])

    def obj(c):
        r = tau - np.array(A.actuator_forces(c[:3], c[3:], nu, p))
        return r @ r

    best = np.inf
    for s in range(starts):
        c0 = seed_cmd.copy() if (s == 0 and seed_cmd is not None) else rng.uniform(lo, hi)
        sol = scipy_optimize.minimize(obj, c0, bounds=list(zip(lo, hi)), method="L-BFGS-B",
                                      options=dict(ftol=1e-15, gtol=1e-11, maxiter=3000))
        best = min(best, sol.fun)
    return best


def cmd_bounds(act):
    n3 = act.n3_max if act.bow_thruster else 0.0
    lo = np.array([act.n_min, act.n_min, -n3, -act.delta_max, -act.delta_max])
    hi = np.array([act.n_max, act.n_max, n3, act.delta_max, act.delta_max])
    return lo, hi


@pytest.mark.parametrize("u", [0.0, 0.25, 0.6, -0.2])
def test_allocation_reproduces_feasible_tau(u, rng):
    nu = np.array([u, 0.05, -0.1])
    out = np.empty(5)
    stall = 6.43306 / (2 * 5.83594)
    for _ in range(40):
        c = np.array([rng.uniform(CS2.n_min, CS2.n_max), rng.uniform(CS2.n_min, CS2.n_max),
                      rng.uniform(-CS2.n3_max, CS2.n3_max), rng.uniform(-stall, stall), rng.uniform(-stall, stall)])
        tau = forces(c, u)
        x = rng.uniform(*cmd_bounds(CS2))
        r = A.allocate(tau, nu, x, P, out)
        assert np.max(np.abs(r)) < 1e-6, (c, tau, r)
        # the report is the truth: the commands produce tau - r
        np.testing.assert_allclose(forces(out, u), tau - np.array(r), atol=1e-12)
        lo, hi = cmd_bounds(CS2)
        assert np.all(out >= lo - 1e-12) and np.all(out <= hi + 1e-12)


def test_allocation_saturated_surge_exact():
    out = np.empty(5)
    r = A.allocate(np.array([12.0, 0.0, 0.0]), np.zeros(3), np.zeros(5), P, out)
    np.testing.assert_allclose(out[:2], CS2.n_max)
    np.testing.assert_allclose(r, (12.0 - 2 * 3.65034e-3 * 33.1**2, 0.0, 0.0), atol=1e-9)
    r = A.allocate(np.array([-7.0, 0.0, 0.0]), np.zeros(3), np.zeros(5), P, out)
    np.testing.assert_allclose(out[:2], CS2.n_min)
    np.testing.assert_allclose(r, (-7.0 + 2 * 5.10256e-3 * 19.8**2, 0.0, 0.0), atol=1e-9)


@pytest.mark.parametrize("preset", ["cybership2", "cybership2_underactuated"])
@pytest.mark.parametrize("u", [0.0, 0.3, -0.2])
def test_allocation_infeasible_matches_brute_force(preset, u, rng):
    act = A.PRESETS[preset]
    p = act.vector()
    lo, hi = cmd_bounds(act)
    out = np.empty(5)
    cases = [(0, 5, 0), (0, 0, 3), (4, 3, -2), (0, -2, 1), (-5, 2, 2), (10, 4, 2.5), (2, -1.5, 0.8)]
    for tau in cases:
        tau = np.array(tau, dtype=float)
        r = np.array(A.allocate(tau, np.array([u, 0.0, 0.0]), np.zeros(5), p, out))
        np.testing.assert_allclose(forces(out, u, p), tau - r, atol=1e-12)
        ref = brute_force_residual(tau, u, p, lo, hi, rng, seed_cmd=out)
        assert r @ r <= ref * (1 + 1e-3) + 1e-8, (tau, r @ r, ref)


def test_qp_active_set_against_slsqp(rng):
    for _ in range(40):
        Bm = rng.normal(size=(3, 5))
        H = Bm.T @ Bm + 1e-3 * np.eye(5)
        g = rng.normal(size=5) * 3
        Ac = rng.normal(size=(8, 5))
        b = rng.uniform(0.1, 1.0, 8)  # x = 0 strictly feasible
        x = np.zeros(5)
        assert A.qp_active_set(H, g, Ac, b, x) > 0
        assert np.all(Ac @ x <= b + 1e-9)
        ref = scipy_optimize.minimize(lambda z: 0.5 * z @ H @ z - g @ z, np.zeros(5), jac=lambda z: H @ z - g,
                                      constraints=[{"type": "ineq", "fun": lambda z: b - Ac @ z, "jac": lambda z: -Ac}],
                                      method="SLSQP", options=dict(ftol=1e-14, maxiter=500))
        assert 0.5 * x @ H @ x - g @ x <= ref.fun + 1e-9


@pytest.mark.parametrize("u", [0.0, 0.3, -0.2])
def test_qp_on_allocation_constraints_against_slsqp(u, rng):
    # the allocation's own constraint sets, every sign branch; at u = 0 all tangents coincide
    Bm = np.array([[1, 1, 0, 0, 0], [0, 0, 1, 1, 1], [0.078, -0.078, 0.466, -0.549, -0.549]])
    H = Bm.T @ Bm + 1e-8 * np.eye(5)
    t_lo = A.prop_thrust(P[A.A_NMIN], u, P)
    t_hi = A.prop_thrust(P[A.A_NMAX], u, P)
    a_rev = max(A._lift_cap_reverse(t_lo, u, P), 1e-9)
    Ac = np.zeros((A.N_ROWS, 5))
    b = np.ones(A.N_ROWS)
    rb = 2 * A.ROWS_PER_PAIR
    Ac[rb, 2], b[rb], Ac[rb + 1, 2], b[rb + 1] = 1.0, 1.56822, -1.0, 1.56822
    for k in range(25):
        g = Bm.T @ (rng.normal(size=3) * 3)
        for br in range(4):
            r1, r2 = (rng.uniform(0, 3), rng.uniform(0, 3)) if k % 2 else (0.0, t_hi)
            A._pair_rows(Ac, b, 0, 0, 3, (br & 1) == 0, t_lo, t_hi, r1, a_rev, u, P)
            A._pair_rows(Ac, b, A.ROWS_PER_PAIR, 1, 4, (br & 2) == 0, t_lo, t_hi, r2, a_rev, u, P)
            x = np.zeros(5)
            assert A.qp_active_set(H, g, Ac, b, x) > 0
            assert np.all(Ac @ x <= b + 1e-9)
            ref = scipy_optimize.minimize(
                lambda z: 0.5 * z @ H @ z - g @ z, np.zeros(5), jac=lambda z: H @ z - g,
                constraints=[{"type": "ineq", "fun": lambda z: b - Ac @ z, "jac": lambda z: -Ac}],
                method="SLSQP", options=dict(ftol=1e-15, maxiter=1000))
            assert 0.5 * x @ H @ x - g @ x <= ref.fun + 1e-7


def test_underactuated_has_no_bow_thrust():
    out = np.empty(5)
    for tau in ((0.0, 1.0, 0.0), (1.0, 0.5, -0.3), (3.0, -1.0, 0.5)):
        A.allocate(np.array(tau), np.array([0.4, 0.0, 0.0]), np.zeros(5), PU, out)
        assert out[2] == 0.0
    # at speed, a moderate sway/yaw demand is met by the rudders alone
    r = A.allocate(np.array([1.0, 0.3, -0.2]), np.array([0.4, 0.0, 0.0]), np.zeros(5), PU, out)
    assert np.max(np.abs(r)) < 1e-6 and out[2] == 0.0
    # and the state can never spin the bow thruster
    x = np.zeros(5)
    A.actuate_step(np.array([0.0, 0.0, 80.0, 0.0, 0.0]), x, 0.1, PU)
    assert x[2] == 0.0
    # without thrust, no sway force at all at zero speed
    r = A.allocate(np.array([0.0, 1.0, 0.0]), np.zeros(3), np.zeros(5), PU, out)
    assert r[1] == pytest.approx(1.0 - forces(out, 0.0, PU)[1]) and forces(out, 0.0, PU)[1] < 1.0


# ---------------------------------------------------------------- dynamics


def test_shaft_lag_step_response():
    act = A.Actuators(n_rate_max=1e6, n3_rate_max=1e6, T_shaft=0.15, T_bow=0.3)
    p = act.vector()
    x = np.zeros(5)
    cmd = np.array([30.0, -10.0, 50.0, 0.0, 0.0])
    dt = 0.01
    for k in range(1, 200):
        A.actuate_step(cmd, x, dt, p)
        t = k * dt
        np.testing.assert_allclose(x[:2], cmd[:2] * (1 - math.exp(-t / 0.15)), rtol=1e-12, atol=1e-12)
        assert x[2] == pytest.approx(50.0 * (1 - math.exp(-t / 0.3)), rel=1e-12)


def test_rate_limits_respected():
    p = P
    x = np.zeros(5)
    dt = 0.02
    # rudder with no lag: a ramp at exactly the rate limit until it reaches the command
    for k in range(1, 60):
        A.actuate_step(np.array([0.0, 0.0, 0.0, 0.5, -0.5]), x, dt, p)
        assert x[3] == pytest.approx(min(k * dt * CS2.delta_rate_max, 0.5), abs=1e-12)
        assert x[4] == pytest.approx(-min(k * dt * CS2.delta_rate_max, 0.5), abs=1e-12)
    rng = np.random.default_rng(1)
    x = np.zeros(5)
    lo, hi = cmd_bounds(CS2)
    for _ in range(500):
        prev = x.copy()
        A.actuate_step(rng.uniform(2 * lo, 2 * hi), x, dt, p)
        d = np.abs(x - prev)
        assert np.all(d[:2] <= CS2.n_rate_max * dt + 1e-12)
        assert d[2] <= CS2.n3_rate_max * dt + 1e-12
        assert np.all(d[3:] <= CS2.delta_rate_max * dt + 1e-12)
        assert np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12)


def test_saturation_is_asymmetric():
    x = np.zeros(5)
    for _ in range(300):
        A.actuate_step(np.array([50.0, -50.0, 500.0, 2.0, -2.0]), x, 0.02, P)
    np.testing.assert_allclose(x, [33.1, -19.8, 100.0, math.radians(35), -math.radians(35)])


def test_normalised_actions():
    out = np.empty(5)
    A.normalized_to_commands(np.array([1.0, -1.0, 0.5, -0.5, 2.0]), P, out)
    np.testing.assert_allclose(out, [33.1, -19.8, 50.0, -0.5 * math.radians(35), math.radians(35)])
    A.normalized_to_commands(np.array([-0.5, 0.5, -1.0, 0.0, 1.0]), P, out)
    np.testing.assert_allclose(out, [-9.9, 16.55, -100.0, 0.0, math.radians(35)])
    back = np.empty(5)
    A.commands_to_normalized(out, P, back)
    np.testing.assert_allclose(back, [-0.5, 0.5, -1.0, 0.0, 1.0])
    A.normalized_to_commands(np.array([0.3, 0.3, 1.0, 0.1, 0.1]), PU, out)
    assert out[2] == 0.0


def test_validation():
    with pytest.raises(ValueError, match="n_min"):
        A.Actuators(n_min=5.0)
    with pytest.raises(ValueError, match="T_nn_pos"):
        A.Actuators(T_nn_pos=float("nan"))
    with pytest.raises(ValueError, match="delta_max"):
        A.Actuators(delta_max=0.0)
    with pytest.raises(TypeError, match="bow_thruster"):
        A.Actuators(bow_thruster=1)
    with pytest.raises(ValueError, match="weights"):
        A.Actuators(weights=(1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match="nmax"):
        A.Actuators.from_dict({"nmax": 3.0})
    a = A.Actuators(bow_thruster=False, weights=(1.0, 2.0, 4.0))
    assert A.Actuators.from_dict(a.to_dict()) == a
    assert A.Actuators().vector().shape == (A.N_ACT_PARAMS,)


def test_callable_from_a_numba_kernel_and_pure_python():
    from numba import njit

    @njit
    def control_step(tau_cmd, nu, x, p, dt, cmds, unproduced, tau):
        # what the step kernel does per vessel: allocate -> lag/rate -> produced tau
        for i in range(x.shape[0]):
            r = A.allocate(tau_cmd[i], nu[i], x[i], p, cmds[i])
            unproduced[i, 0], unproduced[i, 1], unproduced[i, 2] = r
            A.actuate_step(cmds[i], x[i], dt, p)
            tau[i, 0], tau[i, 1], tau[i, 2] = A.produced_tau(x[i], nu[i], p)

    rng = np.random.default_rng(3)
    nv = 4
    tau_cmd = rng.normal(size=(nv, 3)) * np.array([2.0, 1.0, 0.5])
    nu = np.column_stack([rng.uniform(-0.2, 0.8, nv), rng.normal(size=nv) * 0.05, rng.normal(size=nv) * 0.1])
    x = np.zeros((nv, 5))
    cmds, unp, tau = np.empty((nv, 5)), np.empty((nv, 3)), np.empty((nv, 3))
    for _ in range(100):
        control_step(tau_cmd, nu, x, P, 0.05, cmds, unp, tau)
    # after the lag has settled the produced force is the allocated one
    np.testing.assert_allclose(tau, tau_cmd - unp, atol=1e-9)
    # the pure-Python versions give the same answer (the package's pure-Python test mode)
    out_py, out_nb = np.empty(5), np.empty(5)
    for i in range(nv):
        r_nb = A.allocate(tau_cmd[i], nu[i], np.zeros(5), P, out_nb)
        r_py = A.allocate.py_func(tau_cmd[i], nu[i], np.zeros(5), P, out_py)
        np.testing.assert_allclose(out_py, out_nb, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(r_py, r_nb, rtol=1e-9, atol=1e-9)
