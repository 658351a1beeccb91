"""CyberShip II 3-DOF vessel model (Skjetne, Fossen and Kokotovic 2005).

    eta_dot = R(psi) nu
    M nu_dot + C(nu) nu + D(nu) nu = tau + w

The model is integrated with classic RK4, tau and w held over the step. The
hot loops are numba kernels operating on flattened vessel arrays; the same
scalar kernel (`rk4_vessel`) is used by `VesselModel.step` and by the fleet
simulator (`asv_envs.sim.step`), so there is one implementation of the equations.

Parameters travel to the kernels as a flat float64 vector (see
`VesselParams.vector`): ``[m11, m22, m23, m32, m33, d11_0, d11_1, d11_2,
d22_0, d22_1, d22_2, d23_0, d23_1, d23_2, d32_0, d32_1, d32_2, d33_0, d33_1,
d33_2]`` where, for example, ``d22 = d22_0 + d22_1 |v| + d22_2 |r|``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit

from .kinematics import P_M11, P_M22, P_M23, minv, to_earth

N_PARAMS = 20


@dataclasses.dataclass(frozen=True)
class VesselParams:
    """Rigid-body, added-mass and damping parameters of a 3-DOF surface vessel.

    Hydrodynamic derivatives follow Fossen's notation; damping terms are the
    derivatives themselves (negative for dissipation), e.g. ``d11 = -X_u -
    X_uu |u| - X_uuu u^2``.
    """

    m: float = 23.8  # [kg]
    Iz: float = 1.76  # [kg m^2]
    xg: float = 0.046  # [m]
    X_udot: float = -2.0
    Y_vdot: float = -10.0
    Y_rdot: float = 0.0
    N_vdot: float = 0.0
    N_rdot: float = -1.0
    X_u: float = -0.7225
    X_uu: float = -1.3274  # X_|u|u
    X_uuu: float = -5.8664
    Y_v: float = -0.8612
    Y_vv: float = -36.2823  # Y_|v|v
    Y_rv: float = -0.805  # Y_|r|v
    Y_r: float = 0.1079
    Y_vr: float = -0.845  # Y_|v|r
    Y_rr: float = -3.45  # Y_|r|r
    N_v: float = 0.1052
    N_vv: float = 5.0437  # N_|v|v
    N_rv: float = 0.130  # N_|r|v
    N_r: float = -1.900
    N_vr: float = 0.080  # N_|v|r
    N_rr: float = -0.75  # N_|r|r

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"VesselParams.{f.name} must be a finite number, got {v!r}")
        if self.m <= 0 or self.Iz <= 0:
            raise ValueError("VesselParams: mass m and inertia Iz must be positive")
        M = self.M
        if M[0, 0] <= 0 or np.linalg.det(M[1:, 1:]) <= 0:
            raise ValueError("VesselParams: the mass matrix M is not positive definite")

    @property
    def M(self) -> np.ndarray:
        """Mass matrix including added mass, (3, 3)."""
        return np.array(
            [
                [self.m - self.X_udot, 0.0, 0.0],
                [0.0, self.m - self.Y_vdot, self.m * self.xg - self.Y_rdot],
                [0.0, self.m * self.xg - self.N_vdot, self.Iz - self.N_rdot],
            ]
        )

    def vector(self, mass_scale: float = 1.0, damping_scale: float = 1.0) -> np.ndarray:
        """Flat parameter vector for the kernels, optionally with M and D scaled.

        Args:
            mass_scale: factor applied to every entry of M (plant mismatch).
            damping_scale: factor applied to every damping coefficient.
        Returns:
            (N_PARAMS,) float64.
        """
        M = self.M * mass_scale
        d = -np.array(
            [
                self.X_u, self.X_uu, self.X_uuu,
                self.Y_v, self.Y_vv, self.Y_rv,
                self.Y_r, self.Y_vr, self.Y_rr,
                self.N_v, self.N_vv, self.N_rv,
                self.N_r, self.N_vr, self.N_rr,
            ]
        ) * damping_scale
        return np.concatenate([[M[0, 0], M[1, 1], M[1, 2], M[2, 1], M[2, 2]], d]).astype(np.float64)


PRESETS = {
    # Coefficients used by the Dalian Maritime University papers (Peng et al. 2020), spec section 1.
    "cybership2": VesselParams(),
    # Skjetne, Smogeli and Fossen (2004), "A nonlinear ship manoeuvering model: identification
    # and adaptive control with experiments for a model ship", MIC 25(1).
    "cybership2_2004": VesselParams(
        X_u=-0.72253, X_uu=-1.32742, X_uuu=-5.86643,
        Y_v=-0.88965, Y_vv=-36.47287, Y_rv=-0.805, Y_r=-7.250, Y_vr=-0.845, Y_rr=-3.450,
        N_v=0.03130, N_vv=3.95645, N_rv=0.130, N_r=-1.900, N_vr=0.080, N_rr=-0.750,
    ),
}

CYBERSHIP2_LIMITS = (2.0, 2.0, 1.5)  # [N, N, N m] actuator limits of the real model ship


@njit(cache=True, inline="always")
def body_accel(u, v, r, f0, f1, f2, p):
    """nu_dot = M^-1 (f - C(nu) nu - D(nu) nu) for one vessel, f = tau + w."""
    m11 = p[P_M11]
    m22 = p[P_M22]
    m23 = p[P_M23]
    au = abs(u)
    av = abs(v)
    ar = abs(r)
    c13 = -m22 * v - m23 * r
    c23 = m11 * u
    d11 = p[5] + p[6] * au + p[7] * u * u
    d22 = p[8] + p[9] * av + p[10] * ar
    d23 = p[11] + p[12] * av + p[13] * ar
    d32 = p[14] + p[15] * av + p[16] * ar
    d33 = p[17] + p[18] * av + p[19] * ar
    g0 = f0 - c13 * r - d11 * u
    g1 = f1 - c23 * r - (d22 * v + d23 * r)
    g2 = f2 + c13 * u + c23 * v - (d32 * v + d33 * r)
    return minv(p, g0, g1, g2)


@njit(cache=True)
def accel_batch(nu, f, p, out):
    """out[i] = body_accel(nu[i], f[i]) with parameters p[i] (or p[0] when p has one row)."""
    for i in range(nu.shape[0]):
        pi = p[i] if p.shape[0] > 1 else p[0]
        out[i, 0], out[i, 1], out[i, 2] = body_accel(nu[i, 0], nu[i, 1], nu[i, 2], f[i, 0], f[i, 1], f[i, 2], pi)


@njit(cache=True, inline="always")
def _deriv(psi, u, v, r, f0, f1, f2, p):
    c = math.cos(psi)
    s = math.sin(psi)
    du, dv, dr = body_accel(u, v, r, f0, f1, f2, p)
    xd, yd = to_earth(c, s, u, v)  # eta_dot = R(psi) nu
    return xd, yd, r, du, dv, dr


@njit(cache=True)
def rk4_vessel(eta, nu, f0, f1, f2, dt, p):
    """One classic RK4 step of one vessel in place; eta, nu are length-3 views."""
    x, y, psi = eta[0], eta[1], eta[2]
    u, v, r = nu[0], nu[1], nu[2]
    k1 = _deriv(psi, u, v, r, f0, f1, f2, p)
    h = 0.5 * dt
    k2 = _deriv(psi + h * k1[2], u + h * k1[3], v + h * k1[4], r + h * k1[5], f0, f1, f2, p)
    k3 = _deriv(psi + h * k2[2], u + h * k2[3], v + h * k2[4], r + h * k2[5], f0, f1, f2, p)
    k4 = _deriv(psi + dt * k3[2], u + dt * k3[3], v + dt * k3[4], r + dt * k3[5], f0, f1, f2, p)
    s = dt / 6.0
    eta[0] = x + s * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    eta[1] = y + s * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    eta[2] = psi + s * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
    nu[0] = u + s * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
    nu[1] = v + s * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
    nu[2] = r + s * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])


@njit(cache=True)
def _rk4_batch(eta, nu, tau, w, dt, p):
    for i in range(eta.shape[0]):
        rk4_vessel(eta[i], nu[i], tau[i, 0] + w[i, 0], tau[i, 1] + w[i, 1], tau[i, 2] + w[i, 2], dt, p)


@njit(cache=True)
def _rk4_batch_now(eta, nu, tau, dt, p):
    for i in range(eta.shape[0]):
        rk4_vessel(eta[i], nu[i], tau[i, 0], tau[i, 1], tau[i, 2], dt, p)


class VesselModel:
    """CyberShip II dynamics, vectorised over any leading batch shape.

    Example:
        >>> model = VesselModel.cybership2()
        >>> eta1, nu1 = model.step(np.zeros((4, 5, 3)), np.zeros((4, 5, 3)), np.ones((4, 5, 3)), 0.01)
    """

    def __init__(self, params: VesselParams | None = None):
        self.params = params if params is not None else VesselParams()
        self._p = self.params.vector()
        self.M = self.params.M

    @classmethod
    def cybership2(cls) -> "VesselModel":
        """The spec's (Peng et al. 2020) CyberShip II parameter set."""
        return cls(PRESETS["cybership2"])

    @classmethod
    def preset(cls, name: str) -> "VesselModel":
        """A named parameter set: one of `PRESETS` ("cybership2", "cybership2_2004")."""
        if name not in PRESETS:
            raise ValueError(f"unknown vessel preset {name!r}; known: {sorted(PRESETS)}")
        return cls(PRESETS[name])

    def accel(self, nu, tau, w=None):
        """Body-frame acceleration nu_dot = M^-1 (tau + w - C nu - D nu).

        Args:
            nu, tau, w: (..., 3) arrays [m/s, m/s, rad/s], [N, N, N m], [N, N, N m].
        Returns:
            (..., 3) float64 [m/s^2, m/s^2, rad/s^2].
        """
        nu = np.asarray(nu, dtype=np.float64)
        f = np.asarray(tau, dtype=np.float64) + (0.0 if w is None else np.asarray(w, dtype=np.float64))
        f = np.ascontiguousarray(np.broadcast_to(f, nu.shape))
        out = np.empty(nu.shape)
        accel_batch(np.ascontiguousarray(nu).reshape(-1, 3), f.reshape(-1, 3), self._p[None, :], out.reshape(-1, 3))
        return out

    def step(self, eta, nu, tau, dt, w=None):
        """One classic RK4 step of length dt with tau and w held.

        Args:
            eta: (..., 3) poses [m, m, rad] in the earth frame.
            nu: (..., 3) body velocities [m/s, m/s, rad/s].
            tau: (..., 3) control forces [N, N, N m].
            dt: step length [s], positive.
            w: optional (..., 3) environmental forces [N, N, N m].
        Returns:
            (eta1, nu1), new float64 arrays of the same shape.
        """
        eta1 = np.array(eta, dtype=np.float64)
        nu1 = np.array(nu, dtype=np.float64)
        if eta1.shape[-1:] != (3,) or nu1.shape != eta1.shape:
            raise ValueError(f"eta and nu must have the same shape (..., 3); got {eta1.shape} and {nu1.shape}")
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
        tau = np.asarray(tau, dtype=np.float64)
        if tau.shape != eta1.shape:
            tau = np.broadcast_to(tau, eta1.shape)
        shape = eta1.shape
        e, n = eta1.reshape(-1, 3), nu1.reshape(-1, 3)
        t = np.ascontiguousarray(tau).reshape(-1, 3)
        if w is None:
            _rk4_batch_now(e, n, t, float(dt), self._p)
        else:
            ww = np.ascontiguousarray(np.broadcast_to(np.asarray(w, dtype=np.float64), shape)).reshape(-1, 3)
            _rk4_batch(e, n, t, ww, float(dt), self._p)
        return eta1, nu1
