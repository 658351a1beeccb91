"""The shared part of the switch diagnoses (`stretch_check.py`, `lost_vessel_fallback.py`): a switch
whose chosen vessels take the paper's law's gains at a step, in the same host env and interface."""

from __future__ import annotations

import numpy as np

from asv_envs.adapters.switched_policy import Expert, base_log_ratio, slot_columns
from asv_envs.control import ControlParams
from asv_envs.sim.fleet_sim import gain_action


class PaperOverride:
    """`switched` (a `SwitchedGainsPolicy`) and the paper's law on its host's base; a subclass's `predict`
    picks the vessels and calls `with_paper`."""

    def __init__(self, switched, name: str):
        self.switched = switched
        kw = switched.env_kwargs
        self._slots = kw.get("max_vessels", 8), kw.get("max_obstacles", 4)
        self.paper = Expert(name, ControlParams())
        self.ratio = base_log_ratio(self.paper.base, kw["control_params"])
        self.env_id, self.env_kwargs, self.obs_dim, self.act_dim = switched.env_id, kw, None, 3

    def slot_columns(self, field: str) -> list:
        """The host observation's columns of every other-vessel slot's `field` (`switched_policy.slot_columns`)."""
        return slot_columns(field, *self._slots)

    def with_paper(self, x: np.ndarray, act: np.ndarray, sel: np.ndarray) -> np.ndarray:
        """`act` (the switch's actions on observations x) with the vessels of mask `sel` on the paper's gains,
        clipped to the switch's gain range as the switch clips its own."""
        if not sel.any():
            return act
        rng = self.switched.gain_range
        f = np.clip(self.paper.factors(x[sel], self.ratio, self.switched.cols), rng[:, 0], rng[:, 1])
        act = act.copy()
        act[sel] = gain_action(f, rng)
        return act
