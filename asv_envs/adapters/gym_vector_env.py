"""Gymnasium native vector env over the batched fleet simulator (one fleet = one sub-env).

    envs = gym.make_vec("ASVFormation-v0", num_envs=256, vectorization_mode="vector_entry_point")
    obs, infos = envs.reset(seed=0)                          # (256, N*D) float32
    obs, rew, term, trunc, infos = envs.step(envs.action_space.sample())

`ASVFormationVectorEnv` runs `num_envs` fleets in one `FleetSim` (via the `FleetEpisodes`
task object), so one `step` is one compiled call for every fleet, where
`SyncVectorEnv(gym.make x K)` makes K calls of batch size 1. Sub-env k is exactly
`gym.make(id, **kwargs)` reset with seed + k: same spaces, observations, rewards,
terminations, truncations and infos (see the class docstring for the one exception,
sensor noise and Gauss-Markov forces).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit

from .. import _validate as V
from ..config import EnvConfig
from ..core.state import N_STATS, ST_MAX_EDGE, ST_MIN_CLEARANCE, ST_MIN_PAIR, ST_SATURATION
from ..task.observation import OBS_CLIP
from ..task.reward import REWARD_TERMS, formation_error
from ..task.safety import accumulate_safety, reset_safety
from .episodes import RESET_OPTIONS, FleetEpisodes, check_options_type, new_rng
from .gymnasium_env import check_action_array

INFO_TERMS = (*REWARD_TERMS, "formation_error")  # the keys of info["reward_terms"], as the single env


@njit(cache=True)
def fleet_figures(eta, eta_des, adj, obstacles, figs, err):
    """Safety figures and formation errors of every fleet at its current poses.

    The same kernels the single env's `FleetSim.fleet_info` calls (`safety_figures`,
    `formation_error`), in one call for all fleets, so the values are bit-identical.

    Args:
        eta, eta_des: (B, N, 3) true and desired poses [m, m, rad].
        adj: (B, N, N) adjacency; obstacles: (B, K, 3) discs (radius 0: empty slot).
        figs: (B, N, N_STATS) output; columns ST_MIN_PAIR, ST_MAX_EDGE, ST_MIN_CLEARANCE [m].
        err: (B, N) output, planar distance to the formation target [m].
    """
    for b in range(eta.shape[0]):
        reset_safety(figs[b])
        accumulate_safety(eta[b], adj[b], obstacles[b], figs[b])
        formation_error(eta[b], eta_des[b], err[b])


class ASVFormationVectorEnv(VectorEnv):
    """`num_envs` fleets stepped as one batch; a Gymnasium `VectorEnv` (next-step autoreset).

    Made by `gym.make_vec("ASVFormation-v0" or "ASVFormationResidual-v0", num_envs=K,
    vectorization_mode="vector_entry_point", **kwargs)` (the default mode for these ids)
    or directly. Every keyword of `ASVFormationEnv` is accepted and means the same.

    Spaces: single_observation_space Box(-10, 10, (N*D,), float32) and single_action_space
    Box(-1, 1, (3N,), float32), the single env's; observation_space and action_space are
    their `batch_space` of K: observations (K, N*D) float32, actions (K, 3N) (also accepted
    as (K, N, 3)). Rewards (K,) float64, each the mean over the fleet's vessels (as the
    single env); terminations, truncations (K,) bool.

    Autoreset (metadata["autoreset_mode"] = AutoresetMode.NEXT_STEP, Gymnasium's default):
    a sub-env that terminated or truncated is reset by the next `step`, whose action for it
    is ignored; that step returns its first observation, reward 0, terminated = truncated =
    False and its reset info, exactly as `SyncVectorEnv`. `reset(options={"reset_mask": m})`
    resets only the sub-envs where the (K,) bool array m is True.

    Infos: the single env's base info of every sub-env (t, theta, eta, nu, tau, eta_meas,
    eta_des, formation_error, the safety figures, saturation, diverged) in Gymnasium's vector
    convention, each key a batched array (K, ...) with a bool mask "_key" saying which
    sub-envs carry it (all of them after a step; the reset ones after a masked reset);
    "reward_terms" is a nested dict of (K, N) arrays with its own masks. The link and fault,
    actuator-layer and wave keys are not batched here: `env.sim.fleet_info(k)` gives sub-env
    k's single-env info with them (reward_terms aside).

    Seeding: reset(seed=s) seeds sub-env k with s + k (a list of K seeds, entries None
    allowed, is used as given), so with the same actions sub-env k equals
    `gym.make(id).reset(seed=s + k)` bit for bit, its random scenario draws (scenario=
    "random") and later autoresets included. One exception: sensor noise, Gauss-Markov
    forces and a link model's loss and jitter draws during steps come from one generator
    shared by all fleets (one draw per step for the whole batch, as the SB3 vec env), so
    with noise, those forces or lossy or jittered links sub-envs match the single env only
    in distribution. reset(seed=None) continues each sub-env's generator (fresh
    entropy on the first reset).

    Rendering: render_mode "rgb_array" only; render() returns a tuple of the K frames
    (Gymnasium's convention, as SyncVectorEnv.render), `render_fleet(k)` one frame.

    Args:
        num_envs: number of fleets K (sub-envs).
        max_cycles: as `ASVFormationEnv` (truncation after this many steps; not on a
            terminating step).
        max_episode_steps: as gym.make's TimeLimit wrapper (truncated = True once the
            episode reached this many steps, on a terminating step too).
        parallel: FleetSim's multi-threaded kernel (default: num_envs >= 16).
        **kwargs: the keyword arguments of `ASVFormationEnv` (see `asv_envs.config.EnvConfig`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs=1, max_cycles=None, max_episode_steps=None, parallel=None, **kwargs):
        self.num_envs = V.integer("num_envs", num_envs, 1, 1 << 20)
        self.config = EnvConfig.from_kwargs(**kwargs)
        if self.config.render_mode == "human":
            raise ValueError("render_mode='human' is not supported by the vector env; use 'rgb_array' "
                             "(render() returns every sub-env's frame) or gym.make for one env")
        self.max_episode_steps = None if max_episode_steps is None else V.integer("max_episode_steps",
                                                                                  max_episode_steps, 1)
        self.task = FleetEpisodes(self.config, self.num_envs, parallel=parallel, max_cycles=max_cycles)
        self.render_mode = self.config.render_mode
        self.metadata = {"render_modes": ["rgb_array"], "render_fps": max(1, round(1.0 / self.config.dt)),
                         "autoreset_mode": AutoresetMode.NEXT_STEP}  # an own dict: never mutate the class's
        self.n_vessels = self.sim.N
        self.obs_dim = self.sim.obs_dim
        self.obs_layout = self.sim.obs_layout
        n, d = self.n_vessels, self.obs_dim
        self.single_observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (n * d,), np.float32)
        self.act_dim = self.sim.act_dim  # 3 (force level) or 5 (actuator level) per vessel
        self.single_action_space = spaces.Box(-1.0, 1.0, (self.act_dim * n,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        K = self.num_envs
        self._fleet_rngs = [None] * K
        self._step_rng = None
        self._autoreset = np.zeros(K, dtype=bool)
        self._was_reset = False
        self._terms = {k: np.zeros((K, n)) for k in INFO_TERMS}  # reward terms of the last step (0 after a reset)
        self._figs = np.zeros((K, n, N_STATS))
        self._err = np.zeros((K, n))

    @property
    def sim(self):
        return self.task.sim

    # -- reset ------------------------------------------------------------------------
    def _seeds(self, seed) -> list:
        K = self.num_envs
        if seed is None:
            return [None] * K
        if isinstance(seed, (list, tuple)):
            if len(seed) != K:
                raise ValueError(f"seed as a list must have num_envs = {K} entries, got {len(seed)}")
            return [None if s is None else V.integer("seed", s, 0) for s in seed]
        return [s + k for k, s in enumerate([V.integer("seed", seed, 0)] * K)]

    def reset(self, *, seed=None, options=None):
        """Reset every sub-env (or those of options["reset_mask"]); sub-env k gets seed + k.

        Returns:
            observations (K, N*D) float32 and the infos of the reset sub-envs (vector dict).
        """
        K = self.num_envs
        seeds = self._seeds(seed)
        check_options_type(options)
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is not None:
            if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (K,):
                raise ValueError(f"options['reset_mask'] must be a numpy bool array of shape ({K},)")
            if not mask.any():
                raise ValueError("options['reset_mask'] must select at least one sub-env")
            if not self._was_reset and not mask.all():
                raise ValueError("the first reset must reset every sub-env (no options['reset_mask'])")
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            gym.logger.warn(f"ignoring unknown reset option(s) {sorted(unknown)}; known: {', '.join(RESET_OPTIONS)}, "
                            "reset_mask")
            options = {k: v for k, v in options.items() if k in RESET_OPTIONS}
        self.task.check_options(options)  # bad poses raise before any sub-env is reset
        fleets = np.arange(K) if mask is None else np.flatnonzero(mask)
        rngs = {int(k): new_rng(seeds[k]) if seeds[k] is not None or self._fleet_rngs[k] is None else self._fleet_rngs[k]
                for k in fleets}
        states = {k: r.bit_generator.state for k, r in rngs.items()}
        scenarios = {}
        try:  # every fleet's scenario drawn and checked (a pose against each one) before any fleet is written
            for k, r in rngs.items():
                scenarios[k] = self.task.prepare_fleet(k, r, options)
        except Exception:
            for k, r in rngs.items():
                r.bit_generator.state = states[k]
            raise
        given = [s for s in seeds if s is not None]
        for k, r in rngs.items():
            self.task.commit_fleet(k, scenarios[k], r, options)
            self._fleet_rngs[k] = r
        if given or self._step_rng is None:  # the shared step generator (sensor noise, Gauss-Markov forces)
            self._step_rng = np.random.default_rng([*given, 0x5EED]) if given else np.random.default_rng()
        if isinstance(seed, int) and not isinstance(seed, bool):
            self._np_random_seed = seed
        self._autoreset[fleets] = False
        self._was_reset = True
        for v in self._terms.values():
            v[fleets] = 0.0
        return self._obs(), self._infos(fleets)

    # -- step -------------------------------------------------------------------------
    def step(self, actions):
        """Step every sub-env; those that ended on the previous step are reset instead (next-step autoreset).

        Args:
            actions: (K, 3N) (or (K, N, 3)) normalised actions in [-1, 1] ((K, 5N) or (K, N, 5)
                with action_level="actuator"); the rows of sub-envs being reset are ignored.
        Returns:
            observations (K, N*D) float32, rewards (K,) float64, terminations (K,) bool,
            truncations (K,) bool, infos (vector dict).
        """
        if not self._was_reset:
            raise RuntimeError("step() called before reset()")
        K, n = self.num_envs, self.n_vessels
        m = self.act_dim
        a = check_action_array(actions, [(K, m * n), (K, n, m)], "actions").reshape(K, n, m)
        ar = self._autoreset.copy()
        a = np.where(ar[:, None, None], 0.0, a)  # ignored (those fleets are done and not advanced); zeros pass the checks
        active = ~self.sim.done
        _, reward, term, trunc, terms = self.task.step(a, self._step_rng)
        reward = np.mean(reward, axis=1)  # the single env's mean over vessels (sum / N: the same bits), per fleet
        term = term & active
        trunc = trunc & active
        if self.max_episode_steps is not None:  # TimeLimit: truncated once the episode has this many steps
            cap = active & (self.task.steps >= self.max_episode_steps)
            trunc = trunc | cap
            self.sim.done[cap] = True
        for k in INFO_TERMS:
            self._terms[k][active] = terms[k][active]
        for k in np.flatnonzero(ar):
            self.task.reset_fleet(int(k), self._fleet_rngs[k])
        if ar.any():
            reward[ar] = 0.0
            term[ar] = False
            trunc[ar] = False
            for v in self._terms.values():
                v[ar] = 0.0
        self._autoreset = term | trunc
        return self._obs(), reward, term, trunc, self._infos(None, fresh=ar)

    # -- observations and infos -------------------------------------------------------
    def _obs(self):
        return self.sim.obs.reshape(self.num_envs, -1).astype(np.float32)

    def _infos(self, fleets, fresh=None) -> dict:
        """The single env's infos of `fleets` (None: all) in the vector convention.

        fresh: (K,) bool of sub-envs just reset, whose reward_terms are zeros and whose
        formation_error term is the reset state's (as the single env's reset info).
        """
        K, sim = self.num_envs, self.sim
        st, tk = sim.state, sim.task
        fleet_figures(st.eta, st.eta_des, tk.adj, tk.obstacles, self._figs, self._err)
        figs, err, stats = self._figs, self._err, st.stats
        has_obst = np.array([len(sc.obstacles) > 0 for sc in sim.scenarios])
        closest_obstacle = np.where(has_obst, figs[:, :, ST_MIN_CLEARANCE].min(axis=1), np.inf)  # now, as closest_vessel
        info = {
            "t": st.t, "theta": st.theta, "eta": st.eta, "nu": st.nu, "tau": st.tau, "eta_meas": st.eta_m,
            "eta_des": st.eta_des, "formation_error": err,
            "closest_vessel": figs[:, :, ST_MIN_PAIR].min(axis=1), "closest_obstacle": closest_obstacle,
            "longest_edge": figs[:, :, ST_MAX_EDGE].max(axis=1),
            "closest_vessel_each": figs[:, :, ST_MIN_PAIR], "longest_edge_each": figs[:, :, ST_MAX_EDGE],
            "closest_obstacle_each": figs[:, :, ST_MIN_CLEARANCE],
            "min_pair_step": stats[:, :, ST_MIN_PAIR], "min_obstacle_clearance_step": stats[:, :, ST_MIN_CLEARANCE],
            "max_edge_step": stats[:, :, ST_MAX_EDGE], "saturation": stats[:, :, ST_SATURATION],
            "diverged": st.diverged,
        }
        terms = {k: v.copy() for k, v in self._terms.items()}
        reset_now = np.ones(K, dtype=bool) if fleets is not None else fresh
        terms["formation_error"][reset_now] = err[reset_now]
        if fleets is None:  # every sub-env
            out = {k: np.array(v, copy=True) for k, v in info.items()}
            mask = np.ones(K, dtype=bool)
            out["reward_terms"] = terms
        else:  # only the reset ones carry values (zeros elsewhere), as SyncVectorEnv._add_info
            mask = np.zeros(K, dtype=bool)
            mask[fleets] = True
            out = {}
            for k, v in info.items():
                arr = np.zeros_like(v)
                arr[fleets] = v[fleets]
                out[k] = arr
            out["reward_terms"] = {k: np.where(mask[:, None], v, 0.0) for k, v in terms.items()}
        for k in list(out):
            out[f"_{k}"] = mask.copy()
        for k in INFO_TERMS:
            out["reward_terms"][f"_{k}"] = mask.copy()
        return out

    # -- rendering and closing --------------------------------------------------------
    def render_fleet(self, k: int = 0):
        """The RGB frame (H, W, 3) uint8 of sub-env k (as the single env's render())."""
        k = V.integer("k", k, 0, self.num_envs - 1)
        return self.task.render_frame(k)

    def render(self):
        """A tuple of every sub-env's RGB frame (render_mode 'rgb_array'), or None with a warning."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        return tuple(self.task.render_frame(k) for k in range(self.num_envs))

    def close_extras(self, **kwargs):
        self.task.close()
