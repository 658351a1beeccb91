"""Gymnasium adapter: the whole fleet as one agent (`ASVFormation-v0`, `ASVFormationResidual-v0`)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..config import RENDER_MODES, EnvConfig
from ..task.observation import OBS_CLIP
from ..task.reward import REWARD_TERMS
from .docs import ARGS_DOC, SPACES_DOC, VERSION_DOC
from .episodes import EpisodeEndedError, FleetEpisodes, new_rng


def check_action_array(action, shapes, what="action") -> np.ndarray:
    """The action as a float64 array of one of the accepted shapes (the caller's own array when it
    is one already; never written to); TypeError for a non-real dtype."""
    try:
        a = np.asarray(action)
    except ValueError as err:  # a ragged sequence
        raise ValueError(f"{what} must be an array of shape {' or '.join(str(s) for s in shapes)}, got a sequence "
                         f"numpy cannot make one array of ({err})") from None
    if a.dtype.kind not in "fiu":
        raise TypeError(f"{what} must be an array of real numbers, got dtype {a.dtype}")
    if a.shape not in shapes:
        raise ValueError(f"{what} must have shape {' or '.join(str(s) for s in shapes)}, got {a.shape}")
    return a.astype(np.float64, copy=False)


def reward_terms_info(terms, b, index=slice(None)) -> dict:
    """The reward terms of fleet b (all vessels, or one) as numeric values.

    No copies: `FleetSim.step` returns fresh term arrays every step, which the simulator keeps no reference to.
    """
    return {k: np.asarray(terms[k][b][index]) for k in (*REWARD_TERMS, "formation_error")}


class ASVFormationEnv(gym.Env):
    __doc__ = (
        """Cooperative formation maneuvering of a CyberShip II fleet, the whole fleet as one agent.

    ## Description

    N surface vessels (3-DOF CyberShip II model, RK4 at control_dt) must follow a
    virtual leader along a path in a time-varying formation while avoiding each
    other and obstacles and keeping the communication graph's edges short
    (Peng et al., IEEE T-Cybernetics 2020). The virtual leader's path variable
    theta follows the paper's path update law (eq. 27).

    ## Action Space

    Box(-1, 1, (3N,), float32): per vessel (tau_u, tau_v, tau_r) divided by the
    action scale, vessel-major; also accepted as (N, 3). Held over the agent
    step. Finite out-of-range values are clipped; NaN/inf raise ValueError, a
    non-real dtype TypeError. tau = clip(action_scale * a, actuator limits). In
    residual mode (`ASVFormationResidual-v0`) the action is a correction: tau =
    clip(clip(tau_ref) + residual_scale * action_scale * a), with tau_ref the
    reference law run at control_dt inside the step (the residual acts on the
    force the law can apply, so it keeps its authority when the law saturates).
    With `action_level="actuator"` (cybership2 actuators) the action is Box(-1, 1, (5N,))
    instead, per vessel (n1, n2, n3, delta1, delta2) normalised (shaft speeds by their
    forward/reverse limits, rudders by +-35 deg; residual mode: a correction on the law's
    allocated commands); with `actuators="underactuated"` the sway entry is ignored.

    The joint observation is the N per-vessel vectors below, concatenated.
    """
        + SPACES_DOC
        + """
    ## Info (ground truth for evaluation, never observed)

    t, theta (floats); eta, nu, tau (applied by the actuators, before an actuator fault),
    eta_meas, eta_des (N, 3); with links or faults also faults_active, lost, sensor_dropout,
    actuator_effectiveness, link_age, delivered_ratio and tau_plant (N, 3), the force the plant
    got (actuator_effectiveness x tau, a stuck actuator's value, zero when lost);
    with `actuators` other than "force" also tau_cmd (commanded) and tau_unproduced
    (tau_cmd - tau) (N, 3), and with the cybership2 actuators actuator_commands and
    actuator_state (N, 5) (n1, n2, n3 [rps], delta1, delta2 [rad]);
    formation_error (N,); closest_vessel, closest_obstacle (clearance to the
    nearest disc), longest_edge [m] at the current poses; per-step extrema
    (min_pair_step, min_obstacle_clearance_step, max_edge_step); diverged; reward_terms
    (every term, (N,) each, from reset on).

    ## Arguments

"""
        + ARGS_DOC
        + "\n"
        + VERSION_DOC
    )

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10}

    def __init__(self, max_cycles=None, **kwargs):
        self.config = EnvConfig.from_kwargs(**kwargs)
        self.task = FleetEpisodes(self.config, 1, max_cycles=max_cycles)
        self.render_mode = self.config.render_mode
        self.metadata = {"render_modes": list(RENDER_MODES), "render_fps": max(1, round(1.0 / self.config.dt))}
        self.n_vessels = self.config.fleet_size
        self.obs_layout = self.sim.obs_layout
        self.obs_dim = self.sim.obs_dim
        n, d = self.n_vessels, self.obs_dim
        self.observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (n * d,), np.float32)
        self.act_dim = self.sim.act_dim  # action entries per vessel: 3 (force level) or 5 (actuator level)
        self.action_space = spaces.Box(-1.0, 1.0, (self.act_dim * n,), np.float32)
        self._np_random = None
        self._terms = None
        self._ended = True
        self._never_reset = True  # (step before the first reset: say so)

    # -- the task object's parts, by the names users reach today --------------------------
    @property
    def sim(self):
        return self.task.sim

    @property
    def scenario(self):
        return self.task.scenario

    @property
    def dt(self) -> float:
        return self.sim.dt

    @property
    def control_dt(self) -> float:
        return self.sim.control_dt

    @property
    def np_random(self):
        if self._np_random is None:
            self._np_random = new_rng()
        return self._np_random

    @np_random.setter
    def np_random(self, value):
        self._np_random = value

    # -- API ----------------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        self.task.warn_unknown_options(options)
        rng = new_rng(seed) if seed is not None else self.np_random
        self.task.reset_fleet(0, rng, options)  # a rejected reset changes nothing, the generator included
        self._np_random = rng
        if seed is not None:
            self._np_random_seed = seed
        self._terms = None
        self._ended = False
        self._never_reset = False
        return self._obs(), self._info()

    def step(self, action):
        if self._ended:
            raise EpisodeEndedError("step() called before reset()" if self._never_reset else
                                    "step() called after the episode ended (terminated or truncated); call reset()")
        n = self.n_vessels
        m = self.act_dim
        a = check_action_array(action, [(m * n,), (n, m)]).reshape(n, m)
        _, reward, term, trunc, self._terms = self.task.step(a[None], self.np_random)
        self._ended = bool(term[0] or trunc[0])
        info = self._info()
        if self.render_mode == "human":
            self.render()
        return self._obs(), float(reward[0].sum() / n), bool(term[0]), bool(trunc[0]), info  # the vessels' mean

    def _obs(self):
        return self.sim.obs[0].reshape(-1).astype(np.float32)

    def _info(self) -> dict:
        info = self.sim.fleet_info(0)
        n = self.n_vessels
        info["reward_terms"] = (reward_terms_info(self._terms, 0) if self._terms is not None else
                                {k: np.zeros(n) for k in (*REWARD_TERMS, "formation_error")})
        if self._terms is None:
            info["reward_terms"]["formation_error"] = info["formation_error"].copy()
        return info

    def render(self):
        return self.task.render(0)

    def close(self):
        self.task.close()
