"""Gymnasium and PettingZoo adapters over the batched fleet simulator (B = 1).

`ASVFormationEnv` (Gymnasium, the whole fleet as one agent) and
`ASVFormationParallelEnv` (PettingZoo parallel API, one agent per vessel)
share `_FleetTask`, which resolves the keyword arguments, builds the
`FleetSim` and assembles the ground-truth infos. Neither contains physics.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from ..control.law import ControlParams
from ..sim.fleet_sim import OBS_CLIP, FleetSim, observation_layout
from ..task.guidance import path_eval
from ..task.presets import PRESET_NAMES, make_scenario
from ..task.random_scenario import random_scenario
from ..task.scenario import Disturbance, Mismatch, Scenario, Sensor

RENDER_MODES = ("human", "rgb_array")


class EpisodeEndedError(ValueError):
    """step() was called after the episode ended; call reset() first."""


def _json_overrides(sensor_noise, sensor_period, disturbance, mismatch) -> dict:
    """Scenario overrides from plain (JSON-serialisable) keyword arguments."""
    out = {}
    if sensor_noise is not None or sensor_period is not None:
        pos, head = (0.0, 0.0) if sensor_noise is None else sensor_noise
        out["sensor"] = Sensor(position_noise=float(pos), heading_noise=float(head), period=sensor_period)
    if disturbance is not None:
        if isinstance(disturbance, str):
            out["disturbance"] = Disturbance(kind=disturbance)
        elif isinstance(disturbance, dict):
            out["disturbance"] = Disturbance(**disturbance)
        elif isinstance(disturbance, Disturbance):
            out["disturbance"] = disturbance
        else:
            raise ValueError(f"disturbance must be a kind name, a dict of Disturbance fields or a Disturbance, got {disturbance!r}")
    if mismatch is not None:
        ms, ds = mismatch
        out["mismatch"] = Mismatch(mass_scale=float(ms), damping_scale=float(ds))
    return out


def resolve_scenario(scenario, n_vessels, overrides):
    """The envs' `scenario` / `n_vessels` kwargs -> (first Scenario, is_random, n_vessels).

    For "random" the returned scenario only fixes the spaces; a new one is drawn at every reset.
    """
    if isinstance(scenario, str) and scenario == "random":
        n = 5 if n_vessels is None else int(n_vessels)
        return make_scenario("random", seed=0, n_vessels=n, **overrides), True, n
    if n_vessels is not None:
        raise ValueError("n_vessels applies only to scenario='random'")
    if isinstance(scenario, str) and scenario not in PRESET_NAMES:
        raise ValueError(f"unknown scenario {scenario!r}; known: {list(PRESET_NAMES)} or a Scenario object")
    if not isinstance(scenario, (str, Scenario)):
        raise ValueError(f"scenario must be a preset name or a Scenario, got {type(scenario).__name__}")
    sc = make_scenario(scenario, **overrides)
    return sc, False, sc.n_vessels


class _FleetTask:
    """Keyword handling, reset and infos shared by the Gymnasium and PettingZoo envs."""

    def _setup(self, scenario="peng2020", dt=0.1, control_dt=0.005, actuator_limits=None, render_mode=None,
               residual=False, residual_scale=0.5, control_params=None, max_vessels=8, max_obstacles=4,
               reward_weights=None, n_vessels=None, scenario_overrides=None, sensor_noise=None, sensor_period=None,
               disturbance=None, mismatch=None):
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES} or None, got {render_mode!r}")
        self.render_mode = render_mode
        overrides = dict(scenario_overrides or {})
        overrides.update(_json_overrides(sensor_noise, sensor_period, disturbance, mismatch))
        sc, self._random, self._n_vessels = resolve_scenario(scenario, n_vessels, overrides)
        self._overrides = overrides
        self.scenario = sc
        if isinstance(control_params, dict):  # JSON form, e.g. from a saved policy's env_kwargs
            control_params = ControlParams(**{k: tuple(v) if isinstance(v, list) else v for k, v in control_params.items()})
        self.sim = FleetSim([sc], dt=dt, control_dt=control_dt,
                            actuator_limits="scenario" if actuator_limits is None else actuator_limits,
                            residual=residual, residual_scale=residual_scale, control_params=control_params,
                            max_vessels=max_vessels, max_obstacles=max_obstacles, reward_weights=reward_weights,
                            parallel=False)
        self.n_vessels = sc.n_vessels
        self.obs_layout = observation_layout(max_vessels, max_obstacles, residual)
        self.obs_dim = self.sim.obs_dim
        self._np_random = None
        self._renderer = None
        self._terms = None
        self._ended = True

    @property
    def dt(self) -> float:
        return self.sim.dt

    @property
    def control_dt(self) -> float:
        return self.sim.control_dt

    def _rng(self):
        if self._np_random is None:
            self._np_random, _ = seeding.np_random()
        return self._np_random

    def _reset_task(self, seed, options):
        """Reset; a rejected reset (ValueError) leaves the state and the RNG stream untouched."""
        old_rng = self._np_random
        old_state = None if old_rng is None else old_rng.bit_generator.state
        try:
            self._reset_checked(seed, options)
        except Exception:
            self._np_random = old_rng
            if old_rng is not None:
                old_rng.bit_generator.state = old_state
            raise

    def _reset_checked(self, seed, options):
        rng = seeding.np_random(seed)[0] if seed is not None else self._rng()
        options = dict(options or {})
        unknown = set(options) - {"eta", "nu", "scenario"}
        if unknown:  # a warning, not an error: PettingZoo's parallel_api_test passes {"options": 1}
            gym.logger.warn(f"ignoring unknown reset option(s) {sorted(unknown)}; known: eta, nu, scenario")
        n = self.n_vessels
        eta = options.get("eta")
        nu = options.get("nu")
        if eta is not None:
            eta = np.array(eta, dtype=np.float64)
            if eta.shape != (n, 3) or not np.all(np.isfinite(eta)):
                raise ValueError(f"options['eta'] must be a finite array of shape ({n}, 3), got shape {eta.shape}")
        if nu is not None:
            nu = np.array(nu, dtype=np.float64)
            if nu.shape != (n, 3) or not np.all(np.isfinite(nu)):
                raise ValueError(f"options['nu'] must be a finite array of shape ({n}, 3), got shape {nu.shape}")
        sc = options.get("scenario")
        if sc is not None and not isinstance(sc, Scenario):
            raise ValueError("options['scenario'] must be a Scenario")
        if sc is None and self._random:
            sc = random_scenario(n_vessels=self._n_vessels, rng=rng)
            if self._overrides:
                sc = sc.replace(**self._overrides)
        sc = sc if sc is not None else self.scenario
        if eta is not None:
            sc.check_pose_feasible(eta)
        if sc is not self.sim.scenarios[0]:
            self.sim.set_scenario(0, sc)
            self.scenario = sc
        self._np_random = rng
        self.sim.reset(rng, eta=eta, nu=nu)
        self._terms = None
        self._ended = False

    def _step_task(self, action):
        if self._ended:
            raise EpisodeEndedError("step() called after the episode ended (terminated or truncated); call reset()")
        obs, reward, term, trunc, terms = self.sim.step(action[None], self._rng())  # validates the action
        self._terms = terms
        self._ended = bool(term[0] or trunc[0])
        return obs[0], reward[0], bool(term[0]), bool(trunc[0])

    def _fleet_info(self) -> dict:
        info = self.sim.fleet_info(0)
        if self._terms is not None:
            info["reward_terms"] = {k: np.asarray(v[0]).copy() for k, v in self._terms.items()}
        return info

    # -- rendering ----------------------------------------------------------------
    def _path_polyline(self):
        sc = self.scenario
        th = np.linspace(0.0, sc.u_s * sc.duration, 200)
        pp = sc.path.vector()
        return np.array([path_eval(pp, float(x))[:2] for x in th])

    def _render_frame(self):
        from ..tools.render import FrameRenderer

        if self._renderer is None:
            self._renderer = FrameRenderer()
            self._path_xy = self._path_polyline()
        s = self.sim.state
        frame = self._renderer.draw(
            eta=s.eta[0], eta_des=s.eta_des[0], path_xy=self._path_xy, obstacles=self.scenario.obstacles,
            edges=np.array(self.scenario.edges, dtype=int).reshape(-1, 2), t=float(s.t[0]), theta=float(s.theta[0]),
            leader=self.scenario.leader_weights > 0, title=self.scenario.name,
        )
        if self.render_mode == "human":
            from ..tools.render import show_human

            try:
                show_human(frame)
            except RuntimeError as err:  # headless machine: keep running, say why nothing is shown
                if not getattr(self, "_warned_headless", False):
                    gym.logger.warn(str(err))
                    self._warned_headless = True
            return None
        return frame

    def _close_renderer(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self.render_mode == "human":
            from ..tools.render import close_human

            close_human()


_ARGS_DOC = """
    | argument | default | meaning |
    |---|---|---|
    | scenario | "peng2020" | preset name ("peng2020", "peng2020-saturated", "random") or a `Scenario` |
    | dt | 0.1 | agent step [s] |
    | control_dt | 0.005 | inner control and physics step [s]; dt must be a multiple |
    | actuator_limits | None | None: the scenario's limits, else CyberShip II's (2 N, 2 N, 1.5 N m); "none": no clipping (actions still scaled by the CyberShip II limits); or three numbers |
    | render_mode | None | "rgb_array" or "human" |
    | residual | False | act as a correction on top of the reference law (see Action Space) |
    | residual_scale | 0.5 | per-DOF residual authority as a fraction of the actuator limits (one or three numbers) |
    | control_params | paper's | `asv_envs.control.ControlParams` (or a dict of its fields) of the internal reference law |
    | max_vessels, max_obstacles | 8, 4 | observation slots (fleet sizes up to 8 share one policy) |
    | reward_weights | defaults | `asv_envs.fleet.RewardWeights` |
    | n_vessels | 5 | fleet size for scenario="random" (a new scenario is drawn at every reset) |
    | scenario_overrides | None | dict of Scenario fields to replace, e.g. {"sensor": Sensor(position_noise=0.01)} |
    | sensor_noise | None | (position std [m], heading std [rad]) of the pose measurements |
    | sensor_period | None | seconds between pose measurements (sample and hold); None: every control_dt |
    | disturbance | None | "none", "sinusoid", "gauss_markov" or a dict of `Disturbance` fields |
    | mismatch | None | (mass scale, damping scale) of the plant; controllers keep the nominal model |
"""

_SPACES_DOC = """
    ## Observation Space (per vessel, float32, every entry clipped to [-10, 10])

    Functions of *measured* poses only (output feedback): never true velocities,
    disturbances or simulator internals. `env.obs_layout` gives the blocks
    programmatically (`asv_envs.fleet.observation_layout`). All vectors are in
    the vessel's body frame; positions are divided by 10 m, rates by 0.5 m/s.

    | index | quantity | unit |
    |---|---|---|
    | 0-2 | own consensus error z1_i (eq. 22), x/y scaled by 1/5 | m, rad |
    | 3-4 | sin, cos of own measured heading | - |
    | 5-6 | rate of own formation offset eta_id_dot | m/s |
    | 7-9 | measured-pose difference over the last agent step / dt (velocity proxy) | m/s, rad/s |
    | 10 | a_i0 (receives the leader) | - |
    | 11-15 | leader only (else 0): vector to own target eta_0(theta)+eta_id, heading error, path tangent | m, rad, - |
    | 16-71 | 7 slots for other vessels (graph neighbours always, others within 10 m), nearest first: valid, is-neighbour, relative position, sin/cos relative heading, desired relative offset | m, - |
    | 72-87 | 4 slots for obstacles within 10 m, nearest first: valid, relative centre, clearance to the disc | m |
    | 88-99 | residual mode only: the reference law's nu_hat, zeta_hat, tau_ref / limits, q | m/s, m/s^2, -, m |

    ## Rewards (per vessel, each term also in info["reward_terms"])

    | term | value |
    |---|---|
    | formation | -1.0 x position error to eta_des [m] (capped at 20) |
    | path | -0.1 x abs(theta_dot - u_s) / u_s (shared by the fleet) |
    | effort | -0.01 x mean (tau / limits)^2 over the inner steps |
    | collision | -10 when closer than R to another vessel |
    | obstacle | -10 when inside an obstacle disc |
    | edge | -5 per incident graph edge longer than R_bar_m |

    ## Starting State

    The scenario's initial poses (peng2020: the spec's), zero velocities,
    theta = vartheta = 0; `reset(options={"eta": (N,3), "nu": (N,3)})` overrides
    them (checked for feasibility). For scenario="random" a new scenario is
    drawn from the reset seed.

    ## Episode End

    - termination: any vessel closer than R to another, or inside an obstacle;
      or a numerically diverging state (info["diverged"] is True, the last finite
      state is kept);
    - truncation: t reaches the scenario's duration (250 s for peng2020).
"""


class ASVFormationEnv(gym.Env, _FleetTask):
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
    actuator limits, vessel-major; also accepted as (N, 3). Held over the agent
    step. Finite out-of-range values are clipped; NaN/inf raise ValueError. In
    residual mode (`ASVFormationResidual-v0`) the action is a correction: tau =
    clip(clip(tau_ref) + residual_scale * limits * a), clipped to the limits,
    with tau_ref the reference law run at control_dt inside the step (the
    residual acts on the force the law can apply, so it keeps its authority
    when the law saturates).

    The joint observation is the N per-vessel vectors below, concatenated.
    """
        + _SPACES_DOC
        + """
    ## Info (ground truth for evaluation, never observed)

    t, theta (floats); eta, nu, tau (applied), eta_meas, eta_des (N, 3);
    formation_error (N,); closest_vessel, closest_obstacle (clearance to the
    nearest disc), longest_edge [m]; per-step extrema; diverged; reward_terms.

    ## Arguments
"""
        + _ARGS_DOC
        + """
    ## Version History

    - v0: initial release.
    """
    )

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10}

    def __init__(self, **kwargs):
        self._setup(**kwargs)
        self.metadata = {"render_modes": list(RENDER_MODES), "render_fps": max(1, round(1.0 / self.dt))}
        n, d = self.n_vessels, self.obs_dim
        self.observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (n * d,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (3 * n,), np.float32)

    def reset(self, *, seed=None, options=None):
        self._reset_task(seed=seed, options=options)
        if seed is not None:
            self._np_random_seed = seed
        return self._obs(), self._fleet_info()

    @property
    def np_random(self):
        return self._rng()

    @np_random.setter
    def np_random(self, value):
        self._np_random = value

    def _obs(self):
        return self.sim.obs[0].reshape(-1).astype(np.float32)

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        n = self.n_vessels
        if a.shape == (3 * n,):
            a = a.reshape(n, 3)
        elif a.shape != (n, 3):
            raise ValueError(f"action must have shape ({3 * n},) or ({n}, 3), got {a.shape}")
        _, reward, term, trunc = self._step_task(a)
        info = self._fleet_info()
        if self.render_mode == "human":
            self.render()
        return self._obs(), float(np.mean(reward)), term, trunc, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array' or 'human'")
            return None
        return self._render_frame()

    def close(self):
        self._close_renderer()


class ASVFormationParallelEnv(ParallelEnv, _FleetTask):
    __doc__ = (
        """Cooperative formation maneuvering of a CyberShip II fleet, one PettingZoo agent per vessel.

    ## Description

    As `ASVFormationEnv`, with agents "asv_0" ... "asv_{N-1}" acting
    simultaneously (PettingZoo parallel API).

    ## Action Space

    Per agent Box(-1, 1, (3,), float32): (tau_u, tau_v, tau_r) / actuator limits
    (in residual mode a correction on top of the reference law). Every live agent
    must act; unknown agents raise ValueError.
    """
        + _SPACES_DOC
        + """
    ## Info (per agent, ground truth)

    t, theta; the agent's own eta, nu, tau (applied), eta_meas, eta_des (3,);
    formation_error, closest_vessel (its nearest), closest_obstacle, longest_edge
    (its longest incident edge); diverged; reward_terms.

    ## Arguments
"""
        + _ARGS_DOC
        + """
    ## Version History

    - v0: initial release.
    """
    )

    metadata = {"render_modes": list(RENDER_MODES), "name": "asv_formation_v0", "is_parallelizable": True,
                "render_fps": 10}

    def __init__(self, **kwargs):
        self._setup(**kwargs)
        self.metadata = {"render_modes": list(RENDER_MODES), "name": "asv_formation_v0",
                         "is_parallelizable": True, "render_fps": max(1, round(1.0 / self.dt))}
        self.possible_agents = [f"asv_{i}" for i in range(self.n_vessels)]
        self.agents = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._obs_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (self.obs_dim,), np.float32)
        self._act_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.observation_spaces = {a: self._obs_space for a in self.possible_agents}
        self.action_spaces = {a: self._act_space for a in self.possible_agents}

    def observation_space(self, agent):
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return self._obs_space

    def action_space(self, agent):
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return self._act_space

    def reset(self, seed=None, options=None):
        self._reset_task(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        return self._obs_dict(), self._infos()

    def _obs_dict(self):
        obs = self.sim.obs[0].astype(np.float32)
        return {a: obs[i] for i, a in enumerate(self.agents)}

    def _infos(self):
        fi = self._fleet_info()
        out = {}
        p = fi["eta"][:, :2]
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        adj = self.scenario.adjacency
        for a in self.agents:
            i = self._index[a]
            inc = d[i][adj[i] > 0]
            info = {"t": fi["t"], "theta": fi["theta"], "diverged": fi["diverged"]}
            for k in ("eta", "nu", "tau", "eta_meas", "eta_des", "formation_error", "min_pair_step",
                      "min_obstacle_clearance_step", "max_edge_step", "saturation"):
                info[k] = fi[k][i].copy()
            info["closest_vessel"] = float(d[i].min()) if self.n_vessels > 1 else math.inf
            obst = self.scenario.obstacles
            info["closest_obstacle"] = (float(np.min(np.hypot(*(fi["eta"][i, :2] - obst[:, :2]).T) - obst[:, 2]))
                                        if len(obst) else math.inf)
            info["longest_edge"] = float(inc.max()) if inc.size else 0.0
            if "reward_terms" in fi:
                info["reward_terms"] = {k: v[i] for k, v in fi["reward_terms"].items()}
            out[a] = info
        return out

    def step(self, actions):
        if self._ended or not self.agents:
            raise EpisodeEndedError("step() called after the episode ended; call reset()")
        if not isinstance(actions, dict):
            raise ValueError("actions must be a dict {agent: action}")
        unknown = [a for a in actions if a not in self._index]
        if unknown:
            raise ValueError(f"unknown agent(s) {unknown}; agents are {self.agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"missing actions for agent(s) {missing}")
        joint = np.zeros((self.n_vessels, 3))
        for a, act in actions.items():
            act = np.asarray(act, dtype=np.float64)
            if act.shape != (3,):
                raise ValueError(f"action of {a} must have shape (3,), got {act.shape}")
            joint[self._index[a]] = act
        _, reward, term, trunc = self._step_task(joint)
        obs = self._obs_dict()
        infos = self._infos()
        rewards = {a: float(reward[self._index[a]]) for a in self.agents}
        terminations = {a: term for a in self.agents}
        truncations = {a: trunc for a in self.agents}
        if term or trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None")
            return None
        return self._render_frame()

    def close(self):
        self._close_renderer()

    def state(self):
        """Global state for centralised critics: the concatenated agent observations."""
        return self.sim.obs[0].reshape(-1).astype(np.float32)


def parallel_env(**kwargs) -> ASVFormationParallelEnv:
    """PettingZoo parallel env; keyword arguments as `ASVFormationEnv` (plus residual=True)."""
    return ASVFormationParallelEnv(**kwargs)
