"""Evaluate a policy file against the reference law alone on held-out seeds.

For every seed the env the policy was trained for is rebuilt with
``gym.make(p.env_id, **p.env_kwargs)`` (the full scenario, not a shortened
training duration) and run twice from ``reset(seed=seed)``: once with the
policy, once with the reference law alone (``ASVFormationResidual-v0`` with the
same kwargs and a zero residual). Same seed, same scenario draw and the same
sensor-noise stream at reset.

Reported per controller:

- formation error RMS after the first 20 s [m] (`asv_envs.metrics.TRANSIENT`): sqrt of
  the mean of |p_i - p_i,des|^2 over vessels, agent steps with t > 20 s and seeds (true
  poses; lost vessels left out), from `asv_envs.metrics.episode_metrics`;
- per-seed mean and std of that RMS, and how many seeds the policy improved;
- safety: episodes with a collision (pair closer than R), an obstacle entry,
  a broken edge (graph edge longer than R_bar_m at any inner step), the number
  of agent steps with a broken edge, diverged and unfinished episodes;
- mean actuator saturation (fraction of inner steps at a limit).

    python training/evaluate.py baselines/models/residual_ppo_peng2020-saturated_noise.zip
    python training/evaluate.py POLICY.zip --seeds 1000-1019 --json out.json
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import shlex
import sys
import time

import numpy as np



def seed_list(text):
    """Seeds from "1000-1019" or "5,7,9" (argparse type): non-negative, ascending ranges, no repeats."""
    out = []
    try:
        for part in text.split(","):
            if "-" in part:
                a, b = (int(x) for x in part.split("-"))
                if b < a:
                    raise ValueError(f"range {part!r} runs backwards")
                out.extend(range(a, b + 1))
            elif part.strip():
                out.append(int(part))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"seeds must look like 1000-1019 or 5,7,9 (non-negative integers): {err}") from None
    if not out:
        raise argparse.ArgumentTypeError(f"no seeds in {text!r}")
    if min(out) < 0 or len(set(out)) != len(out):
        raise argparse.ArgumentTypeError(f"seeds must be non-negative and each given once, got {text!r}")
    return out


def run_episode(env, act, seed):
    """Roll one episode; act(obs) -> action or None for the zero residual. Returns per-episode figures.

    The figures are `asv_envs.metrics.episode_metrics` of the episode's ground truth
    (formation RMS over vessels and agent steps with t > TRANSIENT, lost vessels left
    out; safety from the inner-step extrema); err2_sum / err2_n carry the RMS's sum of
    squares and sample count, so `summarise` pools the seeds by their samples.
    """
    from asv_envs.metrics import episode_metrics, stack, step_record

    obs, info = env.reset(seed=seed)
    sc = env.unwrapped.scenario
    w_effort = env.unwrapped.sim.reward_weights.effort
    zero = np.zeros(env.action_space.shape, np.float32)
    steps = [step_record(info, None, w_effort, env)]
    term = trunc = False
    while not (term or trunc):
        obs, r, term, trunc, info = env.step(zero if act is None else act(obs))
        steps.append(step_record(info, info.get("reward_terms"), w_effort, env))
    m = episode_metrics(stack(steps), sc, env.unwrapped.dt, terminated=term)
    reasons = m["failure"].split("+")
    n = m["formation_n"]
    return {
        "seed": seed,
        "err2_sum": m["formation_rms"] ** 2 * n if n else 0.0,
        "err2_n": n,
        "rms_after_20s": m["formation_rms"] if n else float("nan"),
        "rms_mid": m["formation_rms_mid"],
        "rms_static": m["formation_rms_static"],
        "collision": "collision" in reasons,
        "obstacle": "obstacle" in reasons,
        "broken_edge_steps": m["broken_edge_steps"],
        "diverged": "diverged" in reasons,
        "completed": bool(trunc and not term),
        "t_end": m["duration"],
        "saturation": m["saturation"] if len(steps) > 1 else 0.0,
        "effort": m["effort"],
        "path_speed_error": m["path_speed_error"],
        "scenario_duration": float(sc.duration),
        "n_steps": len(steps) - 1,
    }


def summarise(eps):
    n = sum(e["err2_n"] for e in eps)
    rms = [e["rms_after_20s"] for e in eps]
    return {
        "episodes": len(eps),
        "rms_after_20s": math.sqrt(sum(e["err2_sum"] for e in eps) / n) if n else float("nan"),
        "rms_per_seed_mean": float(np.nanmean(rms)),
        "rms_per_seed_std": float(np.nanstd(rms)),
        "rms_per_seed_median": float(np.nanmedian(rms)),
        "collision_episodes": sum(e["collision"] for e in eps),
        "obstacle_episodes": sum(e["obstacle"] for e in eps),
        "broken_edge_episodes": sum(e["broken_edge_steps"] > 0 for e in eps),
        "broken_edge_steps": sum(e["broken_edge_steps"] for e in eps),
        "diverged_episodes": sum(e["diverged"] for e in eps),
        "unfinished_episodes": sum(not e["completed"] for e in eps),
        "saturation": float(np.mean([e["saturation"] for e in eps])),
    }


def evaluate(path, seeds, progress=True, env_overrides=None):
    """Reference vs policy on the given seeds. Returns a dict (per-episode rows and summaries)."""
    import gymnasium as gym

    import asv_envs  # noqa: F401
    from asv_envs.rl import load_policy

    p = load_policy(path)
    kw = {**p.env_kwargs, **(env_overrides or {})}
    env = gym.make(p.env_id, **kw)
    ref_kw = {k: v for k, v in kw.items() if k not in ("residual", "control_params")}
    ref_env = gym.make("ASVFormationResidual-v0", **ref_kw)  # the paper's gains
    envs = {"reference": (ref_env, None)}
    if kw.get("control_params") is not None:  # the policy's own inner law, retuned, without the residual
        envs["retuned law alone"] = (gym.make("ASVFormationResidual-v0", **{**ref_kw, "control_params": kw["control_params"]}), None)
    envs["policy"] = (env, lambda o: p.predict(o, deterministic=True))
    rows = {k: [] for k in envs}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(envs) * len(seeds), unit="episode", file=sys.stderr, leave=False)
    t0 = time.time()
    for s in seeds:
        for name, (e, act) in envs.items():
            rows[name].append(run_episode(e, act, s))
            if bar:
                bar.update(1)
    if bar:
        bar.close()
    summ = {k: summarise(v) for k, v in rows.items()}
    better = sum(b["rms_after_20s"] < a["rms_after_20s"] for a, b in zip(rows["reference"], rows["policy"]))
    ref, pol = summ["reference"]["rms_after_20s"], summ["policy"]["rms_after_20s"]
    safety_keys = ("collision_episodes", "obstacle_episodes", "broken_edge_episodes", "broken_edge_steps",
                   "diverged_episodes")
    return {
        "policy_file": str(path),
        "env_id": p.env_id,
        "env_kwargs": p.metadata["env_kwargs"],
        "seeds": list(seeds),
        "summary": summ,
        "rms_reduction": (ref - pol) / ref if ref > 0 else float("nan"),
        "seeds_improved": better,
        "no_more_violations": all(summ["policy"][k] <= summ["reference"][k] for k in safety_keys),
        "episodes": rows,
        "wall_time_s": round(time.time() - t0, 1),
        "policy_metadata": {k: p.metadata.get(k) for k in ("algo", "command", "seed", "total_timesteps", "wall_time_s")},
    }


def format_table(res) -> str:
    summ = res["summary"]
    cols = list(summ)
    spec = [
        ("formation error RMS after 20 s [m]", lambda r: f"{r['rms_after_20s']:.4f}"),
        ("  per-seed mean +- std [m]", lambda r: f"{r['rms_per_seed_mean']:.4f} +- {r['rms_per_seed_std']:.4f}"),
        ("  per-seed median [m]", lambda r: f"{r['rms_per_seed_median']:.4f}"),
        ("episodes with a collision", lambda r: r["collision_episodes"]),
        ("episodes with an obstacle entry", lambda r: r["obstacle_episodes"]),
        ("episodes with a broken edge", lambda r: r["broken_edge_episodes"]),
        ("agent steps with a broken edge", lambda r: r["broken_edge_steps"]),
        ("diverged episodes", lambda r: r["diverged_episodes"]),
        ("unfinished episodes (terminated)", lambda r: r["unfinished_episodes"]),
        ("mean actuator saturation", lambda r: f"{r['saturation']:.3f}"),
    ]
    w = max(len(a) for a, _ in spec)
    out = [f"{'':{w}s}" + "".join(f"  {c:>20s}" for c in cols)]
    out += [f"{a:{w}s}" + "".join(f"  {str(f(summ[c])):>20s}" for c in cols) for a, f in spec]
    out.append(f"RMS reduction vs reference (the paper's law alone): {100 * res['rms_reduction']:.1f} %  "
               f"(policy better on {res['seeds_improved']}/{len(res['seeds'])} seeds); "
               f"no more safety violations: {res['no_more_violations']}")
    if "retuned law alone" in summ:
        rt = summ["retuned law alone"]["rms_after_20s"]
        out.append(f"RMS reduction vs the retuned law alone: {100 * (rt - summ['policy']['rms_after_20s']) / rt:.1f} %")
    return "\n".join(out)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("policy", help="policy file (.zip) written by training/train.py")
    ap.add_argument("--seeds", type=seed_list, default=seed_list("1000-1019"),
                    help="held-out seeds, e.g. 1000-1019 or 5,7,9 (default 1000-1019; training uses 0..n_fleets-1)")
    ap.add_argument("--json", default=None, help="also write the full results here")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if not pathlib.Path(args.policy).is_file():
        ap.error(f"policy file {args.policy} not found")
    if args.json and not pathlib.Path(args.json).absolute().parent.is_dir():
        ap.error(f"--json {args.json}: its directory does not exist")
    from asv_envs.adapters.policy_file import PolicyFileError

    try:
        res = evaluate(args.policy, args.seeds, progress=not args.quiet)
    except PolicyFileError as err:
        ap.error(f"policy file {args.policy}: {err}")
    cmd = "python " + " ".join(shlex.quote(x) for x in ["training/evaluate.py", *argv])
    res["command"] = cmd
    print(f"policy {args.policy}: {res['policy_metadata']['algo']} on {res['env_id']} {json.dumps(res['env_kwargs'])}")
    print(f"seeds {args.seeds[0]}..{args.seeds[-1]} ({len(args.seeds)}), wall time {res['wall_time_s']} s")
    print(format_table(res))
    print(f"command: {cmd}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
