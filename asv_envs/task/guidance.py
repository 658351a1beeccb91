"""Guidance of the formation task: the leader's path eta_0(theta) and the formation scale a(t).

The kernels here are the single implementation used by the simulator, the law,
the observations and the Python helpers (spec section 2).
"""

from __future__ import annotations

import math

from numba import njit

PATH_LEN = 8  # [x0, y0, dx, dy, amplitude, omega, nx, ny]
SCALE_LEN = 4  # [kind, s0, s1, s2]
SCALE_KINDS = {"constant": 0, "peng2020": 1, "sinusoid": 2}


@njit(cache=True)
def path_eval(pp, theta):
    """Leader pose eta_0(theta) and its derivative eta_0^theta (spec section 2).

    The path is p(theta) = p0 + theta d + A sin(omega theta) n; the heading is the
    path tangent's direction.

    Returns:
        (x, y, psi, x_theta, y_theta, psi_theta).
    """
    sn = math.sin(pp[5] * theta)
    cs = math.cos(pp[5] * theta)
    a = pp[4]
    x = pp[0] + pp[2] * theta + a * sn * pp[6]
    y = pp[1] + pp[3] * theta + a * sn * pp[7]
    xp = pp[2] + a * pp[5] * cs * pp[6]
    yp = pp[3] + a * pp[5] * cs * pp[7]
    xpp = -a * pp[5] * pp[5] * sn * pp[6]
    ypp = -a * pp[5] * pp[5] * sn * pp[7]
    return x, y, math.atan2(yp, xp), xp, yp, (xp * ypp - yp * xpp) / (xp * xp + yp * yp)


@njit(cache=True)
def formation_scale(fs, t):
    """Scale a(t) of the formation pattern and its analytic derivative a_dot(t)."""
    kind = int(fs[0])
    if kind == 0:
        return fs[1], 0.0
    if kind == 1:  # spec section 2
        if t < 200.0:
            return 2.8 - 1.8 * math.cos((t + 30.0) / 30.0), (1.8 / 30.0) * math.sin((t + 30.0) / 30.0)
        if t < 210.0:
            return 2.76 - 0.003 * (t - 210.0) ** 2, -0.006 * (t - 210.0)
        return 2.76, 0.0
    return fs[1] + fs[2] * math.sin(fs[3] * t), fs[2] * fs[3] * math.cos(fs[3] * t)



@njit(cache=True, inline="always")
def formation_targets(b, st, task):
    """Formation targets of fleet b: st.eta_des[b] = eta_0(theta) + a(t) * offsets (N, 3)."""
    a, _ = formation_scale(task.scale_fn[b], st.t[b])
    x0, y0, psi0, _, _, _ = path_eval(task.path[b], st.theta[b])
    base, eta_des = task.offsets[b], st.eta_des[b]
    for i in range(base.shape[0]):
        eta_des[i, 0] = x0 + base[i, 0] * a
        eta_des[i, 1] = y0 + base[i, 1] * a
        eta_des[i, 2] = psi0 + base[i, 2] * a
