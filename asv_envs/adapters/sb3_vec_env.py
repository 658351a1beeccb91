"""Stable-Baselines3 vector env over the batched fleet simulator (parameter sharing).

`FleetVecEnv` runs `n_fleets` fleets of N vessels in one `FleetSim`; every
vessel is one sub-env (num_envs = n_fleets * N), so a single SB3 policy is
shared by all vessels. One `step_wait` is one `FleetSim.step` call for every
fleet; Python loops over sub-envs run only at episode ends.

This module needs stable-baselines3 (`pip install asv-envs[train]`);
`import asv_envs` does not import it.

Example:
    >>> from asv_envs.vec_env import FleetVecEnv
    >>> venv = FleetVecEnv(n_fleets=256, scenario="peng2020-saturated", residual=True, seed=0)
    >>> obs = venv.reset()                       # (1280, 100) float32
    >>> obs, rew, done, infos = venv.step(np.zeros((venv.num_envs, 3), np.float32))
"""

from __future__ import annotations

import time

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from .. import _validate as V
from ..config import TRANSIENT, EnvConfig
from ..control.params import ControlParams
from ..task.observation import OBS_CLIP
from .episodes import FleetEpisodes

FLEET_STAT_START = TRANSIENT  # [s] formation-error statistics in infos count from this time on
ERR_CAP = 20.0  # [m] formation errors are capped at this in the running step statistics (as in the reward)


def control_params_from(value):
    """None, a ControlParams, or a dict of its fields -> None or ControlParams."""
    if value is None or isinstance(value, ControlParams):
        return value
    if isinstance(value, dict):
        return ControlParams(**value)
    raise TypeError(f"control_params must be a ControlParams or a dict of its fields, got {value!r}")


class FleetVecEnv(VecEnv):
    """n_fleets fleets x N vessels as one SB3 VecEnv; sub-env k is vessel k % N of fleet k // N.

    Observation space: per-vessel Box(-10, 10, (D,), float32), the same vector as one
    vessel's slice of `ASVFormationEnv` (D = 88, or 100 with residual=True).
    Action space: Box(-1, 1, (3,), float32) per vessel, as `ASVFormationParallelEnv`
    ((5,) with `action_level="actuator"`).
    Reward: the per-vessel reward of the envs.

    Episodes are per fleet: when a fleet terminates (collision, obstacle,
    divergence) or is truncated (t reaches the scenario's duration, or the
    optional staggered first episode ends), every one of its vessels reports
    done, and the fleet is reset at once. The infos of those vessels carry
    `terminal_observation` (float32, the last observation before the reset),
    `TimeLimit.truncated` (True iff the end was a truncation and not a
    termination, so SB3 bootstraps from the terminal value), `episode`
    ({"r": return, "l": length, "t": wall seconds since construction}, as SB3's
    Monitor writes) and `episode_stats` (mean formation error, its RMS after
    20 s, terminated). All other infos are empty dicts.

    Seeding: fleet b draws its scenario (for "random"), reset noise and
    Gauss-Markov start from its own generator seeded with seed + b, so its
    first reset is identical to `ASVFormationEnv.reset(seed=seed + b)`. Sensor
    noise, Gauss-Markov forces and a link model's loss and jitter draws during
    steps come from one shared generator (one draw for all fleets), so such
    trajectories match the single env only in distribution.

    Args:
        n_fleets: number of fleets B.
        scenario: preset name, "random" (a new scenario per fleet at every reset,
            with n_vessels vessels), or a Scenario.
        n_vessels: fleet size for "random" (default 5).
        dt, control_dt, actuator_limits, residual, residual_scale, max_vessels,
        max_obstacles, scenario_overrides, sensor_noise,
        sensor_period, disturbance, mismatch: as `ASVFormationEnv`.
        control_params: ControlParams of the internal reference law, or a dict of
            its fields (JSON form, e.g. {"omega": 5.0, "K2": [20, 20, 2]}).
        reward_weights: RewardWeights or a dict of its fields.
        seed: base seed (None: fresh entropy).
        stagger: if True, each fleet's first episode is truncated after a uniformly
            drawn number of steps so that fleets do not all reach the same phase of
            their episodes at the same time (useful for PPO rollouts).
        parallel: FleetSim's multi-threaded kernel (default: n_fleets >= 16).
        scenario_fn: optional callable rng -> Scenario drawing each fleet's scenario at every
            reset from the fleet's generator (a training distribution, e.g.
            `training/distribution.py`); the scenarios must have the env's fleet size, and
            comm models or faults need an env built with links (a `comm` keyword).
    """

    render_mode = None

    def __init__(self, n_fleets=16, seed=None, stagger=False, parallel=None, scenario_fn=None, **kwargs):
        n_fleets = V.integer("n_fleets", n_fleets, 1, 1 << 20)
        if kwargs.get("render_mode") is not None:
            raise ValueError(f"FleetVecEnv does not render (render_mode={kwargs['render_mode']!r}); use "
                             "ASVFormationEnv(render_mode='rgb_array')")
        self.config = EnvConfig.from_kwargs(**kwargs)
        self.n_fleets = n_fleets
        self.task = FleetEpisodes(self.config, n_fleets, parallel=parallel, scenario_fn=scenario_fn)
        self.sim = self.task.sim
        self.n_vessels = self.sim.N
        self.obs_dim = self.sim.obs_dim
        self.obs_layout = self.sim.obs_layout
        self.stagger = bool(stagger)
        B, N = self.n_fleets, self.n_vessels
        super().__init__(B * N, spaces.Box(-OBS_CLIP, OBS_CLIP, (self.obs_dim,), np.float32),
                         spaces.Box(-1.0, 1.0, (self.sim.act_dim,), np.float32))
        self._seed_all(seed)
        self._actions = None
        self._ep_return = np.zeros((B, N))
        self._ep_len = np.zeros(B, dtype=np.int64)
        self._ep_err = np.zeros((B, N))
        self._ep_err2_late = np.zeros((B, N))
        self._ep_len_late = np.zeros(B, dtype=np.int64)
        self._limit = np.full(B, np.iinfo(np.int64).max)  # forced truncation step (staggered first episodes)
        self._first = True
        self._was_reset = False
        self._t_start = time.time()
        self.reset_step_stats()

    # -- seeding --------------------------------------------------------------------
    def _seed_all(self, seed):
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % (2**31))
        seed = V.integer("seed", seed, 0, 2**63 - 1 - self.n_fleets)
        self._base_seed = int(seed)
        self._fleet_rngs = [seeding.np_random(self._base_seed + b)[0] for b in range(self.n_fleets)]
        self._step_rng = np.random.default_rng([self._base_seed, 0x5EED])
        self._first = True

    def seed(self, seed=None):
        """Seed for the next reset(); fleet b uses seed + b. Returns the seed of every sub-env (its fleet's)."""
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % (2**31))
        seed = V.integer("seed", seed, 0, 2**63 - 1 - self.n_fleets)
        self._pending_seed = int(seed)
        return [int(seed) + b for b in range(self.n_fleets) for _ in range(self.n_vessels)]

    # -- reset ----------------------------------------------------------------------
    def _reset_fleet(self, b):
        self.task.reset_fleet(b, self._fleet_rngs[b])  # redraws random scenarios (bounded), validated first
        self._ep_return[b] = 0.0
        self._ep_len[b] = 0
        self._ep_err[b] = 0.0
        self._ep_err2_late[b] = 0.0
        self._ep_len_late[b] = 0
        self._limit[b] = np.iinfo(np.int64).max

    def reset(self):
        """Reset every fleet; returns observations (num_envs, D) float32."""
        pending = getattr(self, "_pending_seed", None)
        if pending is not None:
            self._seed_all(pending)
            self._pending_seed = None
        for b in range(self.n_fleets):
            self._reset_fleet(b)
        self._was_reset = True
        if self.stagger and self._first:
            steps = np.round(self.sim.task.duration / self.sim.dt).astype(np.int64)
            self._limit = np.maximum(1, (self._step_rng.random(self.n_fleets) * steps).astype(np.int64))
        self._first = False
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return self._flat_obs()

    def _flat_obs(self):
        return self.sim.obs.reshape(self.num_envs, self.obs_dim).astype(np.float32)

    # -- stepping -------------------------------------------------------------------
    def step_async(self, actions):
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        if not self._was_reset:
            raise RuntimeError("FleetVecEnv.step() called before reset()")
        a = np.asarray(self._actions)
        self._actions = None
        if a.dtype.kind not in "fiu":
            raise TypeError(f"actions must be real numbers, got dtype {a.dtype}")
        m = self.sim.act_dim
        if a.shape != (self.num_envs, m):
            raise ValueError(f"actions must have shape ({self.num_envs}, {m}) (sub-envs, {m}), got {a.shape}")
        a = a.astype(np.float64).reshape(self.n_fleets, self.n_vessels, m)
        if self.sim.done.any():  # a fleet whose reset failed must not sit frozen at its last state
            stuck = np.flatnonzero(self.sim.done).tolist()
            raise RuntimeError(f"fleet(s) {stuck} could not be reset after their episode ended; call reset()")
        sim = self.sim
        obs, reward, term, trunc, terms = sim.step(a, self._step_rng)
        err = terms["formation_error"]
        self._ep_return += reward
        self._ep_len += 1
        self._ep_err += err
        late = sim.state.t >= FLEET_STAT_START - 1e-9
        if late.any():
            self._ep_err2_late[late] += err[late] ** 2
            self._ep_len_late[late] += 1
        self._step_err_sum += float(np.minimum(err, ERR_CAP).sum())
        self._step_rew_sum += float(reward.sum())
        self._step_count += reward.size
        trunc = trunc | (~term & (self._ep_len >= self._limit))
        done = term | trunc
        dones = np.repeat(done, self.n_vessels)
        rewards = reward.reshape(-1).astype(np.float32)
        if not done.any():
            return self._flat_obs(), rewards, dones, [{} for _ in range(self.num_envs)]
        infos = [{} for _ in range(self.num_envs)]
        last = obs.astype(np.float32)  # (B, N, D), before the resets below
        now = round(time.time() - self._t_start, 6)
        for b in np.flatnonzero(done):
            truncated = bool(trunc[b] and not term[b])
            n_late = max(int(self._ep_len_late[b]), 1)
            for i in range(self.n_vessels):
                infos[b * self.n_vessels + i] = {
                    "terminal_observation": last[b, i],
                    "TimeLimit.truncated": truncated,
                    "episode": {"r": float(self._ep_return[b, i]), "l": int(self._ep_len[b]), "t": now},
                    "episode_stats": {
                        "formation_error_mean": float(self._ep_err[b, i] / self._ep_len[b]),
                        "formation_error_rms_after_20s": (float(np.sqrt(self._ep_err2_late[b, i] / n_late))
                                                          if self._ep_len_late[b] else float("nan")),
                        "terminated": bool(term[b]),
                    },
                }
            self._reset_fleet(b)
        return self._flat_obs(), rewards, dones, infos

    # -- running statistics for progress output ---------------------------------------
    def reset_step_stats(self):
        self._step_err_sum = 0.0
        self._step_rew_sum = 0.0
        self._step_count = 0

    def pop_step_stats(self) -> dict:
        """Mean per-vessel step reward and formation error [m, each capped at 20] since the last call; resets them."""
        n = max(self._step_count, 1)
        out = {"reward": self._step_rew_sum / n, "formation_error": self._step_err_sum / n, "count": self._step_count}
        self.reset_step_stats()
        return out

    # -- VecEnv plumbing --------------------------------------------------------------
    def close(self):
        pass

    def _indices(self, indices):
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return [int(i) for i in indices]

    def get_attr(self, attr_name, indices=None):
        """Attributes of sub-envs: "scenario" is per fleet; anything else is shared by all vessels."""
        idx = self._indices(indices)
        if attr_name == "scenario":
            return [self.sim.scenarios[k // self.n_vessels] for k in idx]
        value = getattr(self, attr_name)  # AttributeError if missing, as SB3 expects
        return [value for _ in idx]

    def set_attr(self, attr_name, value, indices=None):
        """Set a shared attribute; the sub-envs share one simulator, so indices must select all of them."""
        idx = self._indices(indices)
        if sorted(idx) != list(range(self.num_envs)):
            raise ValueError("FleetVecEnv sub-envs share their attributes; set_attr needs all indices (or None)")
        setattr(self, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        """Call a method: "fleet_info" is per sub-env (its fleet's ground truth); others run once on the vec env."""
        idx = self._indices(indices)
        if method_name == "fleet_info":
            return [self.sim.fleet_info(k // self.n_vessels) for k in idx]
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._indices(indices)]

    def get_images(self):
        raise NotImplementedError("FleetVecEnv does not render; use ASVFormationEnv(render_mode='rgb_array')")
