"""A probe: what gain scheduling on the filter-controller can do for the static line (training seeds only).

    python baselines/static_schedule.py          # about 1 min on 1 core

The noise case of the suite (peng2020-saturated, pose noise 1 cm / 0.005 rad) on training seeds 0-2, in
the gain-scheduling env on the filter-controller (`benchmark.FILTERED_GAINS`, the specialists' gain range),
driven by hand-made schedules: a zero action (the law itself) until t = T, then fixed factors on
(omega, K1, K2) for every vessel. The formation becomes a static line at 210 s. A schedule that knows
the scenario's timing is not a controller of the benchmark; it shows what the interface can reach.
The last row is the benchmark's `reference-filtered-still`, which needs no timing: the last factors
wherever a vessel's own observed formation-offset rate is 0 (the env keyword `still_gains` at a zero
action, with the benchmark's gain filter of 1 s). Prints the 20-210 s and static-line (t > 210 s) RMS, mean over the seeds.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import benchmark as bm  # noqa: E402
import suite as suite_mod  # noqa: E402
from asv_envs.adapters.envs import ASVFormationEnv  # noqa: E402
from asv_envs.metrics import episode_metrics, stack, step_record  # noqa: E402
from asv_envs.sim.fleet_sim import gain_action  # noqa: E402

GAIN_RANGE = np.array(bm.SPECIALIST_GAIN_RANGE)  # the specialists' (omega, K1, K2) factor range
SEEDS = (0, 1, 2)
# (switch time [s], factors on omega, K1, K2)
SCHEDULES = ((None, (1.0, 1.0, 1.0)), (200.0, (1.0, 2.0, 1.0)), (200.0, (1.0, 3.0, 1.0)), (200.0, (0.7, 3.0, 1.0)),
             (200.0, (0.7, 3.0, 1.32)))


def run(case, seed, t_switch, factors):
    kw, options = case.episode(seed)
    kw.update(residual=True, residual_mode="gains", gain_range=GAIN_RANGE.tolist(), control_params=bm.filtered_params())
    env = ASVFormationEnv(**kw)
    _, info = env.reset(seed=seed, options=options)
    n = env.unwrapped.n_vessels
    on = np.tile(gain_action(factors, GAIN_RANGE).astype(np.float32), (n, 1)).reshape(env.action_space.shape)
    off = np.zeros(env.action_space.shape, np.float32)
    w_effort = env.unwrapped.sim.reward_weights.effort
    steps = [step_record(info, None, w_effort, env)]  # the benchmark's metrics, phase windows included
    term = trunc = False
    while not (term or trunc):
        act = on if t_switch is not None and info["t"] >= t_switch else off
        _, _, term, trunc, info = env.step(act)
        steps.append(step_record(info, info.get("reward_terms"), w_effort, env))
    m = episode_metrics(stack(steps), env.unwrapped.scenario, env.unwrapped.dt, terminated=term)
    env.close()
    return m["formation_rms_mid"], m["formation_rms_static"]


def main():
    case = suite_mod.make_suite("default", episodes=len(SEEDS), seed=SEEDS[0], cases=["noise"], allow_training_seeds=True)[0]
    case = dataclasses.replace(case, seeds=SEEDS)
    print("| from t [s] (no gain filter unless said) | factors on omega, K1, K2 | RMS 20-210 s [m] | RMS t > 210 s [m] |\n"
          "|---|---|---|---|")
    for t_switch, factors in SCHEDULES:
        mid, static = np.mean([run(case, s, t_switch, factors) for s in SEEDS], axis=0)
        when = "never" if t_switch is None else f"{t_switch:g}"
        print(f"| {when} | {', '.join(f'{x:g}' for x in factors)} | {mid:.4f} | {static:.4f} |", flush=True)
    still = next(c for c in bm.builtin_controllers() if c.name == "reference-filtered-still")
    ms = [bm.run_episode(case, s, still)["metrics"] for s in SEEDS]
    mid, static = (float(np.mean([m[k] for m in ms])) for k in ("formation_rms_mid", "formation_rms_static"))
    print(f"| where the own offset is still (1 s gain filter; benchmark harness) | "
          f"{', '.join(f'{x:g}' for x in still.interface['still_gains'])} | {mid:.4f} | {static:.4f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
