"""PettingZoo adapter: one agent per vessel (`asv_envs.parallel_env()`)."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ..config import RENDER_MODES, EnvConfig
from ..task.observation import OBS_CLIP
from ..task.reward import REWARD_TERMS
from .docs import ARGS_DOC, SPACES_DOC, VERSION_DOC
from .episodes import EpisodeEndedError, FleetEpisodes, check_options_type, new_rng
from .gymnasium_env import check_action_array

INFO_ARRAYS = ("eta", "nu", "tau", "eta_meas", "eta_des")
# present with an actuator layer (the first four) or with links or faults (tau_plant)
OPTIONAL_INFO = ("tau_cmd", "tau_unproduced", "actuator_commands", "actuator_state", "tau_plant")
INFO_SCALARS = ("formation_error", "min_pair_step", "min_obstacle_clearance_step", "max_edge_step", "saturation")


class ASVFormationParallelEnv(ParallelEnv):
    __doc__ = (
        """Cooperative formation maneuvering of a CyberShip II fleet, one PettingZoo agent per vessel.

    ## Description

    As `ASVFormationEnv`, with agents "asv_0" ... "asv_{N-1}" acting
    simultaneously (PettingZoo parallel API). `state()` (and `state_space`) is
    the concatenated agent observations, for centralised critics.

    ## Action Space

    Per agent Box(-1, 1, (3,), float32): (tau_u, tau_v, tau_r) / action scale
    (in residual mode a correction on top of the reference law). Every live agent
    must act; unknown agents raise ValueError; the actions of agents that have ended
    (a lost vessel's) are ignored, unchecked. With `action_level="actuator"`
    (cybership2 actuators) Box(-1, 1, (5,)): the normalised (n1, n2, n3, delta1,
    delta2) of the agent's own actuators.
    """
        + SPACES_DOC
        + """
    ## Info (per agent, ground truth; every key present, numeric and fixed-shape from reset on)

    t, theta, diverged; the agent's own eta, nu, tau (applied), eta_meas, eta_des (3,);
    with an actuator layer also tau_cmd, tau_unproduced (3,) and (cybership2)
    actuator_commands, actuator_state (5,); with links or faults also tau_plant (3,), the
    force the plant got (after an actuator fault's effectiveness or stuck value; zero when lost);
    formation_error, closest_vessel (its nearest), closest_obstacle, longest_edge
    (its longest incident edge), per-step extrema, saturation; reward_<term> for
    every reward term.

    ## Arguments

"""
        + ARGS_DOC
        + "\n"
        + VERSION_DOC
    )

    metadata = {"render_modes": list(RENDER_MODES), "name": "asv_formation_v0", "is_parallelizable": True,
                "render_fps": 10}

    def __init__(self, max_cycles=None, **kwargs):
        self.config = EnvConfig.from_kwargs(**kwargs)
        self.task = FleetEpisodes(self.config, 1, max_cycles=max_cycles)
        self.render_mode = self.config.render_mode
        self.metadata = {"render_modes": list(RENDER_MODES), "name": "asv_formation_v0",
                         "is_parallelizable": True, "render_fps": max(1, round(1.0 / self.config.dt))}
        self.n_vessels = self.config.fleet_size
        self.obs_layout = self.sim.obs_layout
        self.obs_dim = self.sim.obs_dim
        self.possible_agents = [f"asv_{i}" for i in range(self.n_vessels)]
        self.agents = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._obs_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (self.obs_dim,), np.float32)
        self.act_dim = self.sim.act_dim  # 3 (force level) or 5 (actuator level)
        self._act_space = spaces.Box(-1.0, 1.0, (self.act_dim,), np.float32)
        self.observation_spaces = {a: self._obs_space for a in self.possible_agents}
        self.action_spaces = {a: self._act_space for a in self.possible_agents}
        self.state_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (self.n_vessels * self.obs_dim,), np.float32)
        self._np_random = None
        self._terms = None
        self._ended = True
        self._never_reset = True  # (step before the first reset: say so)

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

    def _rng(self):
        if self._np_random is None:
            self._np_random = new_rng()
        return self._np_random

    def observation_space(self, agent):
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return self._obs_space

    def action_space(self, agent):
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return self._act_space

    def reset(self, seed=None, options=None):
        check_options_type(options)  # as every adapter: a TypeError, not a warning
        self.task.warn_unknown_options(options)
        rng = new_rng(seed) if seed is not None else self._rng()
        self.task.reset_fleet(0, rng, options)
        self._np_random = rng
        self._terms = None
        self._ended = False
        self._never_reset = False
        self.agents = list(self.possible_agents)
        return self._obs_dict(), self._infos()

    def _obs_dict(self):
        obs = self.sim.obs[0].astype(np.float32)
        return {a: obs[i] for i, a in enumerate(self.agents)}

    def _infos(self):
        fi = self.sim.fleet_info(0)
        out = {}
        for a in self.agents:
            i = self._index[a]
            info = {"t": fi["t"], "theta": fi["theta"], "diverged": fi["diverged"]}
            for k in INFO_ARRAYS:
                info[k] = fi[k][i].copy()
            for k in OPTIONAL_INFO:
                if k in fi:
                    info[k] = fi[k][i].copy()
            for k in INFO_SCALARS:
                info[k] = float(fi[k][i])
            info["closest_vessel"] = float(fi["closest_vessel_each"][i])
            info["closest_obstacle"] = float(fi["closest_obstacle_each"][i])
            info["longest_edge"] = float(fi["longest_edge_each"][i])
            for k in REWARD_TERMS:
                info[f"reward_{k}"] = float(self._terms[k][0, i]) if self._terms is not None else 0.0
            out[a] = info
        return out

    def step(self, actions):
        if self._ended or not self.agents:
            raise EpisodeEndedError("step() called before reset()" if self._never_reset else
                                    "step() called after the episode ended; call reset()")
        if not isinstance(actions, dict):
            raise ValueError("actions must be a dict {agent: action}")
        unknown = [a for a in actions if a not in self._index]
        if unknown:
            raise ValueError(f"unknown agent(s) {unknown}; agents are {self.possible_agents} (live: {self.agents})")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"missing actions for agent(s) {missing}")
        joint = np.zeros((self.n_vessels, self.act_dim))
        for a in self.agents:  # an ended agent's action acts on nothing: not read, not checked
            joint[self._index[a]] = check_action_array(actions[a], [(self.act_dim,)], f"action of {a}")
        _, reward, term, trunc, self._terms = self.task.step(joint[None], self._rng())
        term, trunc = bool(term[0]), bool(trunc[0])
        self._ended = term or trunc
        obs = self._obs_dict()
        infos = self._infos()
        rewards = {a: float(reward[0, self._index[a]]) for a in self.agents}
        lost = self.sim.net.faults.lost[0] if self.sim.links_on else np.zeros(self.n_vessels, dtype=bool)
        terminations = {a: term or bool(lost[self._index[a]]) for a in self.agents}  # a lost vessel's agent ends
        truncations = {a: trunc for a in self.agents}
        if term or trunc:
            self.agents = []
        else:
            self.agents = [a for a in self.agents if not terminations[a]]
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def render(self):
        return self.task.render(0)

    def close(self):
        self.task.close()

    def state(self):
        """Global state for centralised critics: the concatenated agent observations."""
        return self.sim.obs[0].reshape(-1).astype(np.float32)


def parallel_env(**kwargs) -> ASVFormationParallelEnv:
    """PettingZoo parallel env; keyword arguments as `ASVFormationEnv` (plus max_cycles)."""
    return ASVFormationParallelEnv(**kwargs)


