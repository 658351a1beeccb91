"""Potential functions of Peng et al. (2020), eqs. (1)-(6), and their gradients.

With s = |p|^2:

- collision / obstacle: V = ((R_bar^2 - s) / (s - R^2))^2 for R < |p| < R_bar, else 0;
- connectivity: V_m = 1 / (2 (R_bar_m^2 - s)) for R_m < |p| < R_bar_m, else 0
  (minus its value at R_m, so the potential is continuous; the gradient is unchanged).

The scalar kernels return the gradient *factor* k such that dV/dp = k * p, so
callers scale the planar relative position themselves. The vectorised wrappers
are for analysis and tests; the controller and the environments call the
kernels.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def repulsive_factor(s, R, R_bar):
    """dV/dp = k p for the collision (eqs. 1-2) and obstacle (eqs. 3-4) potential; s = |p|^2."""
    R2 = R * R
    Rb2 = R_bar * R_bar
    if s <= R2 or s >= Rb2:
        return 0.0
    d = s - R2
    return 4.0 * (Rb2 - R2) * (s - Rb2) / (d * d * d)


@njit(cache=True, inline="always")
def connectivity_factor(s, R_m, R_bar_m):
    """dV_m/dp = k p for the connectivity potential (eqs. 5-6); s = |p|^2."""
    if s <= R_m * R_m or s >= R_bar_m * R_bar_m:
        return 0.0
    d = R_bar_m * R_bar_m - s
    return 1.0 / (d * d)


def _as_planar(p):
    p = np.asarray(p, dtype=np.float64)
    if p.shape[-1] != 2:
        raise ValueError(f"relative positions must have shape (..., 2), got {p.shape}")
    return p, np.sum(p * p, axis=-1)


def repulsive_potential(p, R, R_bar):
    """V_c (or V_o) for relative positions p of shape (..., 2). Returns (...)."""
    p, s = _as_planar(p)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = ((R_bar**2 - s) / (s - R**2)) ** 2
    return np.where((s > R**2) & (s < R_bar**2), v, 0.0)


def repulsive_gradient(p, R, R_bar):
    """dV_c/dp for p of shape (..., 2). Returns (..., 2)."""
    p, s = _as_planar(p)
    k = np.vectorize(repulsive_factor)(s, R, R_bar)
    return k[..., None] * p


def connectivity_potential(p, R_m, R_bar_m):
    """Continuous V_m for p of shape (..., 2). Returns (...)."""
    p, s = _as_planar(p)
    with np.errstate(divide="ignore"):
        v = 1.0 / (2.0 * (R_bar_m**2 - s)) - 1.0 / (2.0 * (R_bar_m**2 - R_m**2))
    return np.where((s > R_m**2) & (s < R_bar_m**2), v, 0.0)


def connectivity_gradient(p, R_m, R_bar_m):
    """dV_m/dp for p of shape (..., 2). Returns (..., 2)."""
    p, s = _as_planar(p)
    k = np.vectorize(connectivity_factor)(s, R_m, R_bar_m)
    return k[..., None] * p
