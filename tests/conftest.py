"""Shared test fixtures.

`spec` is an independent, plain-numpy transcription of /work/shared/docs/peng2020-spec.md
(sections 1-3): the CyberShip II model, RK4, the paper's scenario functions and the
potentials. It is typed from the spec, not from the package, so that tests compare the
package against a second implementation rather than against itself.
"""

from __future__ import annotations

import math
import types

import numpy as np
import pytest


def _make_spec():
    s = types.SimpleNamespace()

    # ---- section 1: CyberShip II, coefficients of the 2005 set (Peng et al. 2020)
    m, Iz, xg = 23.8, 1.76, 0.046
    X_udot, Y_vdot, Y_rdot, N_vdot, N_rdot = -2.0, -10.0, 0.0, 0.0, -1.0
    M = np.array([
        [m - X_udot, 0.0, 0.0],
        [0.0, m - Y_vdot, m * xg - Y_rdot],
        [0.0, m * xg - N_vdot, Iz - N_rdot],
    ])
    s.M = M
    s.Minv = np.linalg.inv(M)

    def C(nu):
        u, v, r = nu
        c13 = -M[1, 1] * v - M[1, 2] * r
        c23 = M[0, 0] * u
        return np.array([[0.0, 0.0, c13], [0.0, 0.0, c23], [-c13, -c23, 0.0]])

    def D(nu):
        u, v, r = nu
        au, av, ar = abs(u), abs(v), abs(r)
        return np.array([
            [0.7225 + 1.3274 * au + 5.8664 * u * u, 0.0, 0.0],
            [0.0, 0.8612 + 36.2823 * av + 0.805 * ar, -0.1079 + 0.845 * av + 3.45 * ar],
            [0.0, -0.1052 - 5.0437 * av - 0.130 * ar, 1.900 - 0.080 * av + 0.75 * ar],
        ])

    def D2004(nu):
        # Skjetne, Smogeli and Fossen (2004): Y_v = -0.88965, Y_|v|v = -36.47287, Y_r = -7.250,
        # N_v = 0.03130, N_|v|v = 3.95645; surge set of the same paper (X_u = -0.72253,
        # X_|u|u = -1.32742, X_uuu = -5.86643); the remaining terms as in the 2005 set.
        u, v, r = nu
        au, av, ar = abs(u), abs(v), abs(r)
        return np.array([
            [0.72253 + 1.32742 * au + 5.86643 * u * u, 0.0, 0.0],
            [0.0, 0.88965 + 36.47287 * av + 0.805 * ar, 7.250 + 0.845 * av + 3.45 * ar],
            [0.0, -0.03130 - 3.95645 * av - 0.130 * ar, 1.900 - 0.080 * av + 0.75 * ar],
        ])

    s.C, s.D, s.D2004 = C, D, D2004

    def accel(nu, f, Dfun=D):
        """nu_dot = M^-1 (f - C(nu) nu - D(nu) nu), one vessel."""
        nu = np.asarray(nu, dtype=float)
        return s.Minv @ (np.asarray(f, dtype=float) - C(nu) @ nu - Dfun(nu) @ nu)

    s.accel = accel

    def Rot(psi):
        c, sn = math.cos(psi), math.sin(psi)
        return np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])

    s.R = Rot

    def rk4(eta, nu, f, dt, Dfun=D):
        """Classic RK4 of eta_dot = R(psi) nu, nu_dot = accel, f held; one vessel."""
        x = np.concatenate([eta, nu]).astype(float)

        def deriv(x):
            return np.concatenate([Rot(x[2]) @ x[3:], accel(x[3:], f, Dfun)])

        k1 = deriv(x)
        k2 = deriv(x + 0.5 * dt * k1)
        k3 = deriv(x + 0.5 * dt * k2)
        k4 = deriv(x + dt * k3)
        x1 = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x1[:3], x1[3:]

    s.rk4 = rk4
    s.limits = (2.0, 2.0, 1.5)

    # ---- section 2: the paper's scenario
    def a(t):
        if t < 200:
            return 2.8 - 1.8 * math.cos((t + 30) / 30)
        if t < 210:
            return 2.76 - 0.003 * (t - 210) ** 2
        return 2.76

    def a_dot(t):
        if t < 200:
            return (1.8 / 30) * math.sin((t + 30) / 30)
        if t < 210:
            return -0.006 * (t - 210)
        return 0.0

    s.a, s.a_dot = a, a_dot
    s.offsets_unit = np.array([[0, 0, 0], [-1, -1, 0], [1, -1, 0], [-2, 2, 0], [2, -2, 0]], dtype=float)
    s.eta_id = lambda t: a(t) * s.offsets_unit
    s.eta_id_dot = lambda t: a_dot(t) * s.offsets_unit
    s.eta0 = lambda theta: np.array([0.09 * theta + 3, 0.09 * theta + 3, math.pi / 4])
    s.eta0_theta = lambda theta: np.array([0.09, 0.09, 0.0])
    s.edges = [(0, 1), (0, 2), (2, 4)]
    s.leader = (0, 3)
    s.initial_eta = np.array([[2, 2.5, 0], [0, 0.5, 0], [5, 0, 0], [-1, 5, 0], [7, -2, 0]], dtype=float)
    s.obstacles = np.array([[23.0, 35.0, 6.0], [35.0, 23.0, 6.0]])
    s.R_, s.R_bar, s.R_m, s.R_bar_m, s.R_o, s.R_bar_o = 1.0, 2.0, 5.0, 6.0, 6.0, 7.0
    s.u_s, s.duration = 2.0, 250.0

    def w(t):
        return np.array([
            0.13 + 0.2 * math.sin(0.02 * t) + 0.15 * math.sin(0.1 * t),
            -0.09 + 0.2 * math.sin(0.02 * t - math.pi / 6) + 0.15 * math.sin(0.3 * t),
            -0.1 * math.sin(0.09 * t + math.pi / 3) - 0.4 * math.sin(0.01 * t),
        ])

    s.w = w
    s.eta_des = lambda t, theta: s.eta0(theta)[None, :] + s.eta_id(t)

    # ---- section 3: potentials (planar p, scalar R's)
    def V_rep(p, R, Rb):
        sq = float(np.dot(p, p))
        if not (R < math.sqrt(sq) < Rb):
            return 0.0
        return ((Rb**2 - sq) / (sq - R**2)) ** 2

    def grad_rep(p, R, Rb):
        p = np.asarray(p, dtype=float)
        sq = float(np.dot(p, p))
        if not (R < math.sqrt(sq) < Rb):
            return np.zeros(2)
        return 4 * (Rb**2 - R**2) * (sq - Rb**2) / (sq - R**2) ** 3 * p

    def V_con(p, Rm, Rbm):
        sq = float(np.dot(p, p))
        if not (Rm < math.sqrt(sq) < Rbm):
            return 0.0
        return 1.0 / (2 * (Rbm**2 - sq))

    def grad_con(p, Rm, Rbm):
        p = np.asarray(p, dtype=float)
        sq = float(np.dot(p, p))
        if not (Rm < math.sqrt(sq) < Rbm):
            return np.zeros(2)
        return p / (Rbm**2 - sq) ** 2

    s.V_rep, s.grad_rep, s.V_con, s.grad_con = V_rep, grad_rep, V_con, grad_con

    def wrap(a):
        return (a + math.pi) % (2 * math.pi) - math.pi

    s.wrap = wrap
    return s


@pytest.fixture(scope="session")
def spec():
    """Independent transcription of the spec (see module docstring)."""
    return _make_spec()


@pytest.fixture
def rng():
    return np.random.default_rng(20200601)
