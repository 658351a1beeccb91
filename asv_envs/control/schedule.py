"""`StillFormationSchedule`: a rule-based gain schedule for the gain-scheduling env (`residual_mode="gains"`)."""

from __future__ import annotations

import numpy as np

from ..task.observation import observation_layout

RATE_FEATURES = ("offset_rate_x", "offset_rate_y")


class StillFormationSchedule:
    """Fixed gain factors where a vessel's own formation offset is still, the base law elsewhere.

    A memoryless policy for the gain-scheduling residual env: per vessel, the action whose
    `gain_factors` on (omega, K1, K2) are `factors` (`gain_action`) wherever both entries of its
    observed formation-offset rate d eta_id / dt (`offset_rate_x`, `offset_rate_y`, a function of
    the formation pattern only) are at most `tol` in magnitude, else 0, the base law itself. In
    peng2020 the pattern is still after 210 s (the static line) and always at a vessel whose
    offset is 0. It reads nothing else: no pose, no time, no state of the env.

    `obs_dim` is the prefix of the observation it reads (the "self" block leads every layout),
    so one schedule serves any fleet size, slot count and block set.

    Example:
        >>> env = gym.make("ASVFormationGainScheduled-v0", gain_range=[[0.5, 2], [0.25, 4], [0.125, 4]])
        >>> pi = StillFormationSchedule(env.unwrapped.sim.gain_range, factors=(0.7, 3.0, 1.0))
        >>> obs, info = env.reset(seed=0)
        >>> action, _ = pi.predict(obs.reshape(env.unwrapped.n_vessels, -1))
    """

    def __init__(self, gain_range, factors=(0.7, 3.0, 1.0), tol: float = 0.0):
        from ..sim.fleet_sim import check_gain_range, gain_action  # (the sim imports this package's law)

        self.gain_range = check_gain_range(gain_range)
        self.factors = tuple(float(f) for f in np.asarray(factors, dtype=np.float64).reshape(-1))
        self.action = gain_action(self.factors, self.gain_range).astype(np.float32)  # raises on bad factors
        if isinstance(tol, bool) or not isinstance(tol, (int, float, np.floating, np.integer)):
            raise TypeError(f"tol must be a real number, got {tol!r}")
        if not (np.isfinite(tol) and tol >= 0.0):
            raise ValueError(f"tol must be finite and >= 0, got {tol!r}")
        self.tol = float(tol)
        start, _, names = observation_layout(1, 0)["self"]
        self._rate = np.array([start + names.index(f) for f in RATE_FEATURES])
        self.obs_dim = int(self._rate.max()) + 1

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        """(actions (n, 3) float32, None) for observations (n, d) or (d,) with d >= obs_dim, like SB3's predict."""
        o = np.asarray(obs)
        if o.ndim not in (1, 2) or o.shape[-1] < self.obs_dim:
            raise ValueError(f"observations must be (n, d) or (d,) with d >= {self.obs_dim}, got shape {o.shape}")
        still = np.all(np.abs(o[..., self._rate]) <= self.tol, axis=-1)
        act = np.where(still[..., None], self.action, np.float32(0.0)).astype(np.float32)
        return act, None
