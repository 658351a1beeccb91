"""Figure of the CyberShip II actuator layer: the reference law through the thrust allocation.

    python docs/make_actuator_figure.py        # writes docs/img/actuators.png

The residual env with a zero action (the reference law) on peng2020-saturated with
actuators="cybership2": the law's clipped force is allocated to two propellers, two rudders
and the bow thruster (QP, `asv_envs.core.actuators.allocate`), passes the shaft lag and the
rate limits, and the plant and the law's observer receive the force produced. Sampled at
every control step (dt = control_dt = 0.005 s) so that the rates are the kernel's own;
vessel 0 over the first 60 s.
"""

from __future__ import annotations

import pathlib

import gymnasium as gym
import numpy as np

import asv_envs  # noqa: F401
from asv_envs.tools.plots import write_actuator_figure

OUT = pathlib.Path(__file__).resolve().parent / "img" / "actuators.png"
DURATION = 60.0
VESSEL = 0


def main():
    env = gym.make("ASVFormationResidual-v0", scenario="peng2020-saturated", actuators="cybership2", dt=0.005,
                   control_dt=0.005, disable_env_checker=True, scenario_overrides={"duration": DURATION})
    obs, info = env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, np.float32)
    rec = {k: [] for k in ("t", "tau_cmd", "tau", "actuator_commands", "actuator_state")}
    done = False
    while not done:
        obs, r, term, trunc, info = env.step(zero)
        done = term or trunc
        for k in rec:
            rec[k].append(info[k] if k == "t" else info[k][VESSEL])
    arr = {k: np.array(v) for k, v in rec.items()}
    un = np.abs(arr["tau_cmd"] - arr["tau"])
    print(f"vessel {VESSEL}: max |tau_cmd - tau| = {un.max(axis=0)} (X, Y, N), mean {un.mean(axis=0)}")
    write_actuator_figure(arr["t"], arr["tau_cmd"], arr["tau"], arr["actuator_commands"], arr["actuator_state"], OUT,
                          title=f"peng2020-saturated, reference law through the CyberShip II actuators, vessel {VESSEL}")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
