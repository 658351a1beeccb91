"""Environmental disturbance models (forces on the plant only)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def sinusoid_force(t, scale):
    """The spec's w(t) [N, N, N m] (Peng et al. 2020, section V), times `scale`."""
    return (
        scale * (0.13 + 0.2 * math.sin(0.02 * t) + 0.15 * math.sin(0.1 * t)),
        scale * (-0.09 + 0.2 * math.sin(0.02 * t - math.pi / 6) + 0.15 * math.sin(0.3 * t)),
        scale * (-0.1 * math.sin(0.09 * t + math.pi / 3) - 0.4 * math.sin(0.01 * t)),
    )


def sinusoid(t, scale=1.0) -> np.ndarray:
    """Vectorised `sinusoid_force`: t of shape (T,) -> (T, 3)."""
    t = np.atleast_1d(np.asarray(t, dtype=np.float64))
    return np.array([sinusoid_force(float(x), scale) for x in t])


def gauss_markov_step(b, sigma, tau_c, dt, rng) -> np.ndarray:
    """Exact discretisation of a first-order Gauss-Markov process, stationary std `sigma`.

    b_{k+1} = phi b_k + sigma sqrt(1 - phi^2) n_k, phi = exp(-dt / tau_c).

    Args:
        b: (..., 3) current state [N, N, N m]; sigma: (..., 3) or (3,); tau_c [s]; dt [s].
    Returns:
        (..., 3) new state.
    """
    phi = np.exp(-dt / np.asarray(tau_c))[..., None] if np.ndim(tau_c) else math.exp(-dt / tau_c)
    return phi * b + np.asarray(sigma) * np.sqrt(1.0 - phi * phi) * rng.standard_normal(b.shape)
