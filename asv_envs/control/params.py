"""Gains of the reference law (`ControlParams`), defaults the paper's."""

from __future__ import annotations

import dataclasses
import math

import numpy as np


@dataclasses.dataclass(frozen=True)
class ControlParams:
    """Gains of the reference law; defaults are the paper's (section V, spec section 2)."""

    K1: tuple = (0.2, 0.2, 0.2)
    Delta1: float = 1.0
    Delta2: float = 1.0
    K2: tuple = (129.0, 169.0, 13.8)
    omega: float = 20.0  # observer bandwidth [rad/s]
    gamma: float = 10.0  # TD gain
    k1: float = 1.0
    k2: float = 1.0
    rho1: float = 0.5

    def __post_init__(self):
        vals = (*self.K1, *self.K2, self.Delta1, self.Delta2, self.omega, self.gamma, self.k1, self.k2, self.rho1)
        if len(self.K1) != 3 or len(self.K2) != 3:
            raise ValueError("ControlParams.K1 and K2 are 3-vectors (diagonals)")
        if not all(isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in vals):
            raise ValueError(f"ControlParams gains must be positive finite numbers, got {self}")
        if not 0 < self.rho1 < 1:
            raise ValueError("ControlParams.rho1 must be in (0, 1)")

    @property
    def rho2(self) -> float:
        return 2 * self.rho1 / (1 + self.rho1)

    def vector(self) -> np.ndarray:
        return np.array(
            [*self.K1, self.Delta1, self.Delta2, *self.K2, self.omega, self.gamma, self.k1, self.k2, self.rho1, self.rho2],
            dtype=np.float64,
        )
