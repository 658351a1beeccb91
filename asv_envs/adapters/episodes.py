"""`FleetEpisodes`: the task object every adapter owns (episodes of B fleets over one FleetSim).

It holds the validated `EnvConfig`, the `FleetSim`, the per-fleet random generators and
episode bookkeeping: redraw-on-reset for random scenarios (bounded redraws), reset
options (poses, velocities, a scenario) validated before anything is written, the
PettingZoo-style `max_cycles` limit, ground-truth infos and rendering. The Gymnasium
and PettingZoo envs use one fleet; the SB3 and Gymnasium vector envs use many.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding

from ..config import EnvConfig
from ..task.guidance import path_eval
from ..task.scenario import Scenario

RESET_OPTIONS = ("eta", "nu", "scenario")


def check_options_type(options) -> None:
    """TypeError unless reset options are a dict or None (every adapter's reset checks this first)."""
    if options is not None and not isinstance(options, dict):
        raise TypeError(f"reset options must be a dict (keys {', '.join(RESET_OPTIONS)}) or None, "
                        f"got {type(options).__name__}")


class EpisodeEndedError(ValueError):
    """step() was called after the episode ended; call reset() first."""


class FleetEpisodes:
    """Episodes of n_fleets fleets under one EnvConfig.

    Args:
        config: the EnvConfig.
        n_fleets: number of fleets B.
        parallel: FleetSim's threaded kernel (default: n_fleets >= 16).
        scenario_fn: optional callable rng -> Scenario used at every reset in place of the
            config's scenario (a training distribution).
    """

    def __init__(self, config: EnvConfig, n_fleets: int = 1, parallel=None, max_cycles=None, scenario_fn=None):
        if not isinstance(config, EnvConfig):
            raise TypeError(f"config must be an EnvConfig, got {type(config).__name__}")
        if scenario_fn is not None and not callable(scenario_fn):
            raise TypeError(f"scenario_fn must be a callable rng -> Scenario, got {type(scenario_fn).__name__}")
        self.config = config
        self.scenario_fn = scenario_fn
        self.sim = config.build_sim(n_fleets, parallel=False if n_fleets == 1 and parallel is None else parallel)
        from .. import _validate as V

        self.max_cycles = None if max_cycles is None else V.integer("max_cycles", max_cycles, 1)
        self.steps = np.zeros(self.sim.B, dtype=np.int64)
        self._renderer, self._path_xy, self._path_of = None, None, None
        self._warned_headless = False

    @property
    def scenario(self) -> Scenario:
        return self.sim.scenarios[0]

    # -- reset ------------------------------------------------------------------------
    @staticmethod
    def warn_unknown_options(options):
        """A warning, not an error, for reset options other than RESET_OPTIONS (checkers pass odd ones)."""
        check_options_type(options)
        unknown = set(options or {}) - set(RESET_OPTIONS)
        if unknown:
            gym.logger.warn(f"ignoring unknown reset option(s) {sorted(unknown)}; known: {', '.join(RESET_OPTIONS)}")

    def check_options(self, options) -> dict:
        """Validated reset options {"eta", "nu", "scenario"} (unknown keys are ignored with a warning by callers)."""
        check_options_type(options)
        options = dict(options or {})
        out = {}
        for k in ("eta", "nu"):
            if options.get(k) is not None:
                out[k] = self.sim.check_reset_pose(k, options[k])
        sc = options.get("scenario")
        if sc is not None and not isinstance(sc, Scenario):
            raise ValueError("options['scenario'] must be a Scenario")
        out["scenario"] = sc
        return out

    def reset_fleet(self, b: int, rng, options=None):
        """Reset fleet b: draw its scenario (random) or take options['scenario'], check it, then write.

        A rejected reset raises before any array or the generator's state changed.
        """
        self.commit_fleet(b, self.prepare_fleet(b, rng, options), rng, options)

    def prepare_fleet(self, b: int, rng, options=None) -> Scenario:
        """The checked scenario of fleet b's next reset (drawn from `rng`, or options['scenario']); nothing is
        written. A rejected one raises with `rng` as it was; an accepted one has advanced `rng` past the draw."""
        opts = self.check_options(options)
        state = rng.bit_generator.state
        try:
            sc = opts["scenario"]
            if sc is None:
                sc = self.config.draw_scenario(rng) if self.scenario_fn is None else self.scenario_fn(rng)
                if not isinstance(sc, Scenario):
                    raise TypeError(f"scenario_fn must return a Scenario, got {type(sc).__name__}")
            if "eta" in opts:
                sc.check_pose_feasible(opts["eta"])
            if sc is not self.sim.scenarios[b]:
                self.sim.check_scenario(sc)  # what set_scenario would refuse, before anything is written
        except Exception:
            rng.bit_generator.state = state
            raise
        return sc

    def commit_fleet(self, b: int, sc: Scenario, rng, options=None):
        """Reset fleet b on `sc` from `prepare_fleet` (`rng` as that call left it)."""
        opts = self.check_options(options)
        if sc is not self.sim.scenarios[b]:
            self.sim.set_scenario(b, sc)  # validates everything before writing
        self.sim.reset(rng, fleets=[b], eta=opts.get("eta"), nu=opts.get("nu"))
        self.steps[b] = 0

    # -- stepping -----------------------------------------------------------------------
    def step(self, action, rng):
        """One FleetSim step; adds the max_cycles truncation. Returns (obs, reward, term, trunc, terms)."""
        active = ~self.sim.done
        obs, reward, term, trunc, terms = self.sim.step(action, rng)
        self.steps[active] += 1
        if self.max_cycles is not None:
            cap = (self.steps >= self.max_cycles) & ~term & ~trunc & ~self.sim.done
            if cap.any():
                trunc = trunc | cap
                self.sim.done[cap] = True
        return obs, reward, term, trunc, terms

    # -- rendering ------------------------------------------------------------------------
    def render_frame(self, b: int = 0, title=None):
        """An RGB frame of fleet b (the path polyline follows the fleet's current scenario)."""
        from ..tools.render import FrameRenderer

        sc = self.sim.scenarios[b]
        if self._renderer is None:
            self._renderer = FrameRenderer()
        if self._path_of is not sc:
            th = np.linspace(0.0, sc.u_s * sc.duration, 200)
            pp = sc.path.vector()
            self._path_xy = np.array([path_eval(pp, float(x))[:2] for x in th])
            self._path_of = sc
        s = self.sim.state
        return self._renderer.draw(
            eta=s.eta[b], eta_des=s.eta_des[b], path_xy=self._path_xy, obstacles=sc.obstacles,
            edges=np.array(sc.edges, dtype=int).reshape(-1, 2), t=float(s.t[b]), theta=float(s.theta[b]),
            leader=sc.leader_weights > 0, title=title or sc.name,
        )

    def render(self, b: int = 0):
        """The env's render(): an RGB frame (rgb_array), or shown in a window (human, returns None).

        On a headless machine "human" keeps running and says once why nothing is shown.
        """
        mode = self.config.render_mode
        if mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array' or 'human'")
            return None
        frame = self.render_frame(b)
        if mode != "human":
            return frame
        from ..tools.render import show_human

        try:
            show_human(frame)
        except RuntimeError as err:
            if not self._warned_headless:
                gym.logger.warn(str(err))
                self._warned_headless = True
        return None

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self.config.render_mode == "human":
            from ..tools.render import close_human

            close_human()


def new_rng(seed=None):
    return seeding.np_random(seed)[0]
