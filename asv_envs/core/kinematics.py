"""Kinematics helpers shared by every layer: angle wrapping, R(psi) and M^-1.

One implementation each (Fossen's `gnc.py` plays this role in PythonVehicleSimulator):

- `wrap(a)`: angle to [-pi, pi);
- `to_earth(c, s, x, y)`: the planar part of R(psi) [x, y], with c = cos psi, s = sin psi;
- `to_body(c, s, x, y)`: the planar part of R(psi)^T [x, y];
- `minv(p, f0, f1, f2)`: M^-1 f for the 3-DOF mass matrix stored in the first five entries
  of a vessel parameter vector (`asv_envs.core.dynamics.VesselParams.vector`): m11, m22, m23,
  m32, m33 (M = [[m11, 0, 0], [0, m22, m23], [0, m32, m33]]).
"""

from __future__ import annotations

import math

from numba import njit

# first entries of a vessel parameter vector (VesselParams.vector)
P_M11, P_M22, P_M23, P_M32, P_M33 = 0, 1, 2, 3, 4


@njit(cache=True, inline="always")
def wrap(a):
    """Angle to [-pi, pi)."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@njit(cache=True, inline="always")
def to_earth(c, s, x, y):
    """R(psi) [x, y]: body-frame planar vector to the earth frame (c = cos psi, s = sin psi)."""
    return c * x - s * y, s * x + c * y


@njit(cache=True, inline="always")
def to_body(c, s, x, y):
    """R(psi)^T [x, y]: earth-frame planar vector to the body frame (c = cos psi, s = sin psi)."""
    return c * x + s * y, -s * x + c * y


@njit(cache=True, inline="always")
def minv(p, f0, f1, f2):
    """M^-1 f for the mass matrix in p[0:5] (m11, m22, m23, m32, m33)."""
    m11 = p[P_M11]
    m22 = p[P_M22]
    m23 = p[P_M23]
    m32 = p[P_M32]
    m33 = p[P_M33]
    det = m22 * m33 - m23 * m32
    return f0 / m11, (m33 * f1 - m23 * f2) / det, (m22 * f2 - m32 * f1) / det
