"""The env docstrings, assembled from generated tables (observation layout, reward terms, keyword arguments)."""

from __future__ import annotations

from ..config import kwargs_table
from ..task.observation import observation_table
from ..task.reward import reward_table


def _indent(text: str, n: int = 4) -> str:
    return "\n".join((" " * n + line) if line else line for line in text.splitlines())


SPACES_DOC = f"""
    ## Observation Space (per vessel, float32, every entry clipped to [-10, 10])

    Functions of *measured* poses only (output feedback): never true velocities,
    disturbances or simulator internals. `env.obs_layout` gives the blocks
    programmatically (`asv_envs.task.observation.observation_layout`). All vectors are
    in the vessel's body frame. Rows 88-99 exist only in residual mode.

{_indent(observation_table())}

    ## Rewards (per vessel, each term also in info["reward_terms"])

{_indent(reward_table())}

    ## Starting State

    The scenario's initial poses (peng2020: the spec's), zero velocities,
    theta = vartheta = 0; `reset(options={{"eta": (N,3), "nu": (N,3)}})` overrides
    them (checked for feasibility), `options={{"scenario": Scenario}}` swaps the
    scenario. For scenario="random" a new scenario is drawn from the reset seed.

    ## Episode End

    - termination: any vessel closer than R to another, or inside an obstacle;
      or a numerically diverging state (info["diverged"] is True, the last finite
      state, the start of the step, is kept);
    - truncation: t reaches the scenario's duration (250 s for peng2020), or
      `max_cycles` agent steps (when given).
"""

ARGS_DOC = _indent(kwargs_table() + "\n| max_cycles | None | truncate after this many agent steps (the PettingZoo convention) |")

VERSION_DOC = """
    ## Version History

    - v0 (0.2.0): the action scale is its own setting (`action_scale`, default the
      CyberShip II limits) and actions are clipped only to the scenario's actuator
      limits, so `peng2020` is unsaturated and `peng2020-saturated` saturated in the
      envs too (0.1.0 clipped both to the CyberShip II limits). Every reward term is
      bounded and divergence costs as much as a collision. Fleets of any size
      (nearest-first observation slots). `max_cycles`.
    - v0 (0.1.0): initial release.
"""
