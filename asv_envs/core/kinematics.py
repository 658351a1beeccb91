"""Kinematics helpers shared by every layer: angle wrapping, R(psi), M^-1."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def wrap(a):
    """Angle to [-pi, pi)."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))
