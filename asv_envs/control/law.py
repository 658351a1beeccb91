"""Observer-backstepping formation law of Peng, Wang, Li and Han (2020).

One place where the math lives, readable against the paper (equation numbers
in comments, spec sections 3-4):

- `formation_errors`: z1 (eq. 22), the potential term z3 and q = z1 + R^T z3;
- `control_law`: virtual control nu_c (eqs. 25-26) and kinetic law tau (eq. 29),
  using the observer's estimates and the tracking differentiator's output;
- `control_update`: forward-Euler advance of the extended-state observer
  (eq. 16) and the finite-time tracking differentiator (eq. 31) over one control
  period, driven by the tau that was actually *applied* (after the actuator
  limits; feeding the unclipped command winds zeta_hat up under saturation).

All kernels work on one fleet (arrays (N, 3)); the batched simulator in
`asv_envs.fleet` loops them over fleets. Controller state per vessel is a row of
15 numbers: eta_hat (0:3), nu_hat (3:6), zeta_hat (6:9), nu_c_hat (9:12),
nu_cd_hat (12:15).

`ObserverBackstepping` is the stateful reference policy that drives the
environments from their measured poses.
"""

from __future__ import annotations

import math

from numba import njit

from ..core.kinematics import wrap
from ..task.guidance import formation_scale, path_eval
from .params import ControlParams  # noqa: F401  (re-exported: the law's gains)
from .potentials import connectivity_factor, repulsive_factor

STATE_LEN = 15
GAINS_LEN = 14


@njit(cache=True, inline="always")
def _sig(x, a):
    return math.copysign(abs(x) ** a, x)


@njit(cache=True)
def formation_errors(eta_m, t, theta, adj, a0, pp, base, fs, obst, radii, z1, q):
    """z1_i (eq. 22) and q_i = z1_i + R_i^T z3_i (spec section 4) from measured poses.

    Args:
        eta_m: (N, 3) measured poses; t [s]; theta path variable.
        adj: (N, N) a_ij; a0: (N,) a_i0; pp: path vector; base: (N, 3) formation
            offsets at unit scale; fs: formation-scale vector; obst: (K, 3) x, y,
            radius (radius 0 = empty slot); radii: Radii.vector().
        z1, q: (N, 3) outputs (body frame of each vessel).
    """
    n = eta_m.shape[0]
    a, _ = formation_scale(fs, t)
    x0, y0, psi0, _, _, _ = path_eval(pp, theta)
    R, Rb, Rm, Rbm, margin = radii[0], radii[1], radii[2], radii[3], radii[4]
    for i in range(n):
        ex = 0.0
        ey = 0.0
        ep = 0.0
        zx = 0.0
        zy = 0.0
        xi, yi, pi_ = eta_m[i, 0], eta_m[i, 1], eta_m[i, 2]
        for j in range(n):
            if j == i:
                continue
            dx = xi - eta_m[j, 0]
            dy = yi - eta_m[j, 1]
            if adj[i, j] != 0.0:  # consensus term of eq. (22)
                ex += adj[i, j] * (dx - (base[i, 0] - base[j, 0]) * a)
                ey += adj[i, j] * (dy - (base[i, 1] - base[j, 1]) * a)
                ep += adj[i, j] * wrap(pi_ - eta_m[j, 2] - (base[i, 2] - base[j, 2]) * a)
                k = connectivity_factor(dx * dx + dy * dy, Rm, Rbm)  # eqs. (3)-(4)
                zx += k * dx
                zy += k * dy
            k = repulsive_factor(dx * dx + dy * dy, R, Rb)  # eqs. (1)-(2)
            zx += k * dx
            zy += k * dy
        if a0[i] != 0.0:
            ex += a0[i] * (xi - x0 - base[i, 0] * a)
            ey += a0[i] * (yi - y0 - base[i, 1] * a)
            ep += a0[i] * wrap(pi_ - psi0 - base[i, 2] * a)
        for k_ in range(obst.shape[0]):
            rad = obst[k_, 2]
            if rad <= 0.0:
                continue
            dx = xi - obst[k_, 0]
            dy = yi - obst[k_, 1]
            k = 2.0 * repulsive_factor(dx * dx + dy * dy, rad, rad + margin)  # eqs. (5)-(6), weight 2
            zx += k * dx
            zy += k * dy
        c = math.cos(pi_)
        s = math.sin(pi_)
        z1[i, 0] = c * ex + s * ey
        z1[i, 1] = -s * ex + c * ey
        z1[i, 2] = ep
        q[i, 0] = z1[i, 0] + c * zx + s * zy
        q[i, 1] = z1[i, 1] - s * zx + c * zy
        q[i, 2] = z1[i, 2]


@njit(cache=True)
def control_law(eta_m, t, theta, u_s, adj, a0, pp, base, fs, obst, radii, gains, pnom, cs, initialised, z1, q, nu_c, tau):
    """Reference law at one control instant: fills z1, q, nu_c and tau (unclipped) [N, N, N m].

    cs is the (N, 15) controller state; when `initialised` is False the TD is
    started at nu_c_hat = nu_c, nu_cd_hat = 0 (spec section 2) in place.
    """
    n = eta_m.shape[0]
    formation_errors(eta_m, t, theta, adj, a0, pp, base, fs, obst, radii, z1, q)
    _, adot = formation_scale(fs, t)
    _, _, _, xt, yt, _pt = path_eval(pp, theta)
    m11, m22, m23, m32, m33 = pnom[0], pnom[1], pnom[2], pnom[3], pnom[4]
    for i in range(n):
        c = math.cos(eta_m[i, 2])
        s = math.sin(eta_m[i, 2])
        a_s = a0[i]
        # earth-frame sums of eq. (25): neighbours' velocities R_j nu_hat_j and offset rates
        sx = 0.0
        sy = 0.0
        sp = 0.0
        for j in range(n):
            if j == i or adj[i, j] == 0.0:
                continue
            a_s += adj[i, j]
            cj = math.cos(eta_m[j, 2])
            sj = math.sin(eta_m[j, 2])
            uj, vj, rj = cs[j, 3], cs[j, 4], cs[j, 5]
            sx += adj[i, j] * (cj * uj - sj * vj + (base[i, 0] - base[j, 0]) * adot)
            sy += adj[i, j] * (sj * uj + cj * vj + (base[i, 1] - base[j, 1]) * adot)
            sp += adj[i, j] * (rj + (base[i, 2] - base[j, 2]) * adot)
        if a0[i] != 0.0:  # leader terms: eta_0^theta u_s and eta_0d_dot = 0
            sx += a0[i] * (xt * u_s + base[i, 0] * adot)
            sy += a0[i] * (yt * u_s + base[i, 1] * adot)
            sp += a0[i] * (_pt * u_s + base[i, 2] * adot)
        nq = math.sqrt(q[i, 0] ** 2 + q[i, 1] ** 2 + q[i, 2] ** 2 + gains[3] ** 2)
        nu_c[i, 0] = (-gains[0] * q[i, 0] / nq + c * sx + s * sy) / a_s  # eq. (25)
        nu_c[i, 1] = (-gains[1] * q[i, 1] / nq - s * sx + c * sy) / a_s
        nu_c[i, 2] = (-gains[2] * q[i, 2] / nq + sp) / a_s
        if not initialised:
            for d in range(3):
                cs[i, 9 + d] = nu_c[i, d]
                cs[i, 12 + d] = 0.0
        z2x = cs[i, 3] - nu_c[i, 0]  # z2 = nu_hat - nu_c
        z2y = cs[i, 4] - nu_c[i, 1]
        z2r = cs[i, 5] - nu_c[i, 2]
        nz = math.sqrt(z2x * z2x + z2y * z2y + z2r * z2r + gains[4] ** 2)
        # eq. (29): tau = M (-K2 z2 / sqrt(|z2|^2 + Delta2^2) - a_s q - zeta_hat + nu_cd_hat)
        g0 = -gains[5] * z2x / nz - a_s * q[i, 0] - cs[i, 6] + cs[i, 12]
        g1 = -gains[6] * z2y / nz - a_s * q[i, 1] - cs[i, 7] + cs[i, 13]
        g2 = -gains[7] * z2r / nz - a_s * q[i, 2] - cs[i, 8] + cs[i, 14]
        tau[i, 0] = m11 * g0
        tau[i, 1] = m22 * g1 + m23 * g2
        tau[i, 2] = m32 * g1 + m33 * g2


@njit(cache=True)
def control_update(eta_m, tau, nu_c, cs, gains, pnom, dt):
    """Forward-Euler advance of observer (eq. 16) and TD (eq. 31) over dt [s], in place.

    Args:
        eta_m: (N, 3) measured poses; tau: (N, 3) *applied* forces; nu_c: (N, 3)
            the virtual control of this instant; cs: (N, 15) state.
    """
    w = gains[8]
    gam = gains[9]
    k1, k2, rho1, rho2 = gains[10], gains[11], gains[12], gains[13]
    m11, m22, m23, m32, m33 = pnom[0], pnom[1], pnom[2], pnom[3], pnom[4]
    det = m22 * m33 - m23 * m32
    for i in range(eta_m.shape[0]):
        c = math.cos(eta_m[i, 2])
        s = math.sin(eta_m[i, 2])
        ex = cs[i, 0] - eta_m[i, 0]  # e = eta_hat - eta
        ey = cs[i, 1] - eta_m[i, 1]
        ep = wrap(cs[i, 2] - eta_m[i, 2])
        bx = c * ex + s * ey  # R^T e
        by = -s * ex + c * ey
        u, v, r = cs[i, 3], cs[i, 4], cs[i, 5]
        mt0 = tau[i, 0] / m11  # M^-1 tau
        mt1 = (m33 * tau[i, 1] - m23 * tau[i, 2]) / det
        mt2 = (m22 * tau[i, 2] - m32 * tau[i, 1]) / det
        # eq. (16)
        cs[i, 0] += dt * (-3.0 * w * ex + c * u - s * v)
        cs[i, 1] += dt * (-3.0 * w * ey + s * u + c * v)
        cs[i, 2] += dt * (-3.0 * w * ep + r)
        cs[i, 3] += dt * (-3.0 * w * w * bx + cs[i, 6] + mt0)
        cs[i, 4] += dt * (-3.0 * w * w * by + cs[i, 7] + mt1)
        cs[i, 5] += dt * (-3.0 * w * w * ep + cs[i, 8] + mt2)
        cs[i, 6] += dt * (-w * w * w * bx)
        cs[i, 7] += dt * (-w * w * w * by)
        cs[i, 8] += dt * (-w * w * w * ep)
        # eq. (31), finite-time tracking differentiator per component
        for d in range(3):
            x1 = cs[i, 9 + d]
            x2 = cs[i, 12 + d]
            cs[i, 9 + d] = x1 + dt * x2
            cs[i, 12 + d] = x2 + dt * (-gam * gam * (k1 * _sig(x1 - nu_c[i, d], rho1) + k2 * _sig(x2 / gam, rho2)))


@njit(cache=True)
def control_step(eta_m, t, theta, u_s, adj, a0, pp, base, fs, obst, radii, gains, pnom, cs, initialised,
                 residual, lim, dt, z1, q, nu_c, tau_ref, tau):
    """One sampled-data control instant for one fleet: law, clip, observer/TD update.

    tau = clip(clip(tau_ref) + residual) within +-lim is the applied force (N, 3);
    the observer is advanced with it. The residual acts on the force the law
    can actually apply: under saturation the raw law output is often hundreds of
    newtons, and a residual added before the clip would have no authority at all.
    With a zero residual this is exactly the reference law.
    """
    control_law(eta_m, t, theta, u_s, adj, a0, pp, base, fs, obst, radii, gains, pnom, cs, initialised, z1, q, nu_c, tau_ref)
    for i in range(eta_m.shape[0]):
        for d in range(3):
            ref = min(max(tau_ref[i, d], -lim[d]), lim[d])
            tau[i, d] = min(max(ref + residual[i, d], -lim[d]), lim[d])
    control_update(eta_m, tau, nu_c, cs, gains, pnom, dt)
