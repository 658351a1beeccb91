"""Reward of the formation task: the weights of its terms."""

from __future__ import annotations

import dataclasses

from .. import _validate as V


@dataclasses.dataclass(frozen=True)
class RewardWeights:
    """Weights of the per-agent reward terms (see the env docstrings)."""

    formation: float = 1.0  # per metre of position error to eta_des
    path: float = 0.1  # per unit of |theta_dot - u_s| / u_s
    effort: float = 0.01  # per unit of mean (tau / scale)^2
    # terminal penalties: large enough that ending the episode never beats the formation cost it avoids
    collision: float = 500.0  # when closer than R to another vessel
    obstacle: float = 500.0  # when inside an obstacle
    edge: float = 5.0  # per incident graph edge longer than R_bar_m

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, V.real(f"RewardWeights.{f.name}", getattr(self, f.name), nonneg=True))
