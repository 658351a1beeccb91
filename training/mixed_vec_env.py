"""Several `FleetVecEnv`s as one Stable-Baselines3 VecEnv, for `train.py --actuator-mix`.

A `FleetSim` has one actuator layer for all its fleets (`actuators` is a simulator-wide setting), so a
training distribution over actuator layers (fully actuated fleets and fleets without a sway force, say)
needs one simulator per layer. `ConcatVecEnv` stacks their sub-envs (vessels) in order: part 0's
first, then part 1's, ...; actions are split the same way. Every part must have the same observation
and action spaces (the layout does not depend on the actuators). Seeds: fleet b of the whole, counted
over the parts in order, draws its scenarios and initial states from seed `seed + b`, as in one
FleetVecEnv; each part keeps its own step generator (sensor noise, Gauss-Markov forces, packet loss,
the staggered first episodes), so with those the stack is not step for step one FleetVecEnv.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import VecEnv


class ConcatVecEnv(VecEnv):
    def __init__(self, parts):
        parts = list(parts)
        if not parts:
            raise ValueError("ConcatVecEnv needs at least one part")
        first = parts[0]
        for k, p in enumerate(parts[1:], 1):
            if p.observation_space != first.observation_space or p.action_space != first.action_space:
                raise ValueError(f"part {k} has observation space {p.observation_space} and action space "
                                 f"{p.action_space}; part 0 has {first.observation_space} and {first.action_space}")
        self.parts = parts
        self._stops = np.cumsum([p.num_envs for p in parts])
        self._starts = self._stops - np.array([p.num_envs for p in parts])
        self._fleet_offsets = np.cumsum([0] + [p.n_fleets for p in parts[:-1]])
        self.sim = first.sim  # the observation layout (the same in every part)
        self.n_fleets = int(sum(p.n_fleets for p in parts))
        super().__init__(int(self._stops[-1]), first.observation_space, first.action_space)

    def _slices(self):
        return [slice(int(a), int(b)) for a, b in zip(self._starts, self._stops)]

    def seed(self, seed=None):
        """Seed for the next reset: fleet b (over all parts, in order) has seed + b (None: a random seed)."""
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % (2**31))
        return [s for p, off in zip(self.parts, self._fleet_offsets) for s in p.seed(int(seed) + int(off))]

    def reset(self):
        obs = np.concatenate([p.reset() for p in self.parts])
        self.reset_infos = [i for p in self.parts for i in getattr(p, "reset_infos", [{}] * p.num_envs)]
        return obs

    def step_async(self, actions):
        for p, sl in zip(self.parts, self._slices()):
            p.step_async(actions[sl])

    def step_wait(self):
        out = [p.step_wait() for p in self.parts]
        return (np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out]),
                np.concatenate([o[2] for o in out]), [i for o in out for i in o[3]])

    def pop_step_stats(self) -> dict:
        """`FleetVecEnv.pop_step_stats` over every part: means weighted by their step counts."""
        stats = [p.pop_step_stats() for p in self.parts]
        n = sum(s["count"] for s in stats)
        w = [s["count"] / max(n, 1) for s in stats]
        return {"reward": sum(wi * s["reward"] for wi, s in zip(w, stats)),
                "formation_error": sum(wi * s["formation_error"] for wi, s in zip(w, stats)), "count": n}

    def close(self):
        for p in self.parts:
            p.close()

    def _by_part(self, indices):
        """[(part, its local indices)] for global sub-env indices (None: all), in order; parts without any left out."""
        if indices is None:
            idx = range(self.num_envs)
        elif isinstance(indices, (int, np.integer)):
            idx = [int(indices)]
        else:
            idx = [int(i) for i in indices]
        out = {}
        for i in idx:
            if not 0 <= i < self.num_envs:
                raise IndexError(f"sub-env index {i} out of range 0..{self.num_envs - 1}")
            k = int(np.searchsorted(self._stops, i, side="right"))
            out.setdefault(k, []).append(i - int(self._starts[k]))
        return [(self.parts[k], local) for k, local in sorted(out.items())]

    def get_attr(self, attr_name, indices=None):
        return [v for p, local in self._by_part(indices) for v in p.get_attr(attr_name, local)]

    def set_attr(self, attr_name, value, indices=None):
        for p, local in self._by_part(indices):
            p.set_attr(attr_name, value, local if len(local) < p.num_envs else None)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        return [v for p, local in self._by_part(indices)
                for v in p.env_method(method_name, *method_args, indices=local, **method_kwargs)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [v for p, local in self._by_part(indices) for v in p.env_is_wrapped(wrapper_class, local)]
