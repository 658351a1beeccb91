"""Bounded soak: agent-steps of every env with random actions and random scenarios, memory sampled.

    python scripts/soak.py --steps 1000000            # 10^6 agent-steps per env (the README's figures)
    python scripts/soak.py --steps 20000 --json       # a quick run

For each of ASVFormation-v0, ASVFormationResidual-v0 (random scenarios, a new one at every reset),
the PettingZoo env and the SB3 vec env (agent-steps = vessel-steps there), it steps with uniform
random actions, resets at episode ends, checks that every observation and reward is finite and every
observation within [-10, 10], and samples the process's resident memory (VmRSS) ten times. It
reports steps/s, episodes, the memory at the first and last sample and the largest growth between
samples after the first. Exit 1 if a check failed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def rss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def soak_gym(env_id, steps, seed, bar):
    import gymnasium as gym

    import asv_envs  # noqa: F401

    env = gym.make(env_id, scenario="random", n_vessels=5, max_cycles=500, disable_env_checker=True)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    episodes, done_steps, bad = 0, 0, 0
    while done_steps < steps:
        obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        done_steps += 1
        bad += int(not (np.all(np.isfinite(obs)) and np.isfinite(r) and np.abs(obs).max() <= 10.0))
        if term or trunc:
            episodes += 1
            obs, _ = env.reset()
        yield done_steps, episodes, bad


def soak_pettingzoo(steps, seed, bar):
    import asv_envs

    env = asv_envs.parallel_env(scenario="random", n_vessels=5, residual=True, max_cycles=500)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    episodes, done_steps, bad = 0, 0, 0
    while done_steps < steps:
        obs, rew, term, trunc, _ = env.step({a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents})
        done_steps += len(rew)
        bad += int(not all(np.all(np.isfinite(o)) and np.abs(o).max() <= 10.0 for o in obs.values()))
        bad += int(not all(np.isfinite(x) for x in rew.values()))
        if not env.agents:
            episodes += 1
            obs, _ = env.reset()
        yield done_steps, episodes, bad


def soak_vec(steps, seed, bar):
    from asv_envs.vec_env import FleetVecEnv

    env = FleetVecEnv(n_fleets=32, scenario="random", residual=True, seed=seed)
    rng = np.random.default_rng(seed)
    env.reset()
    episodes, done_steps, bad = 0, 0, 0
    while done_steps < steps:
        obs, rew, dones, infos = env.step(rng.uniform(-1, 1, (env.num_envs, 3)).astype(np.float32))
        done_steps += env.num_envs
        bad += int(not (np.all(np.isfinite(obs)) and np.all(np.isfinite(rew)) and np.abs(obs).max() <= 10.0))
        episodes += int(dones.sum()) // env.n_vessels
        yield done_steps, episodes, bad


def run(name, gen, steps):
    from tqdm import tqdm

    samples, t0, last = [], time.perf_counter(), 0
    every = max(1, steps // 10)
    with tqdm(total=steps, desc=name, unit="step", unit_scale=True, file=sys.stderr) as bar:
        for done_steps, episodes, bad in gen:
            bar.update(done_steps - last)
            last = done_steps
            if not samples or done_steps // every > len(samples) - 1:
                samples.append(rss_mib())
    wall = time.perf_counter() - t0
    growth = max((b - a for a, b in zip(samples[1:], samples[2:])), default=0.0)
    return {"env": name, "agent_steps": last, "episodes": episodes, "bad_steps": bad, "wall_s": round(wall, 1),
            "steps_per_s": round(last / wall), "rss_first_mib": round(samples[0], 1),
            "rss_last_mib": round(samples[-1], 1), "max_growth_between_samples_mib": round(growth, 1)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1_000_000, help="agent-steps per env")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    rows = [run("ASVFormation-v0", soak_gym("ASVFormation-v0", a.steps, a.seed, None), a.steps),
            run("ASVFormationResidual-v0", soak_gym("ASVFormationResidual-v0", a.steps, a.seed, None), a.steps),
            run("parallel_env(residual)", soak_pettingzoo(a.steps, a.seed, None), a.steps),
            run("FleetVecEnv 32 fleets (residual)", soak_vec(a.steps, a.seed, None), a.steps)]
    if a.json:
        print(json.dumps(rows, indent=2))
    else:
        print("| env | agent-steps | episodes | non-finite or out-of-range steps | steps/s | RSS first → last [MiB] | max growth between samples [MiB] |")
        print("|---|---:|---:|---:|---:|---|---:|")
        for r in rows:
            print(f"| {r['env']} | {r['agent_steps']:,} | {r['episodes']:,} | {r['bad_steps']} | {r['steps_per_s']:,} | "
                  f"{r['rss_first_mib']} → {r['rss_last_mib']} | {r['max_growth_between_samples_mib']} |")
    return 1 if any(r["bad_steps"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
