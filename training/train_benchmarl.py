"""Train MAPPO, IPPO or MASAC on an asv-envs formation task with BenchMARL (`pip install asv-envs[benchmarl]`).

One agent per vessel, parameters shared within the fleet (BenchMARL's share_policy_params),
MAPPO's and MASAC's critics see the global state (all observations). Writes to --out:
BenchMARL's own folder (CSV logs, the marl-eval JSON, the final checkpoint) and
summary.json (settings, wall times, per-iteration training statistics, evaluations).

Examples:
    python training/train_benchmarl.py --algo mappo --frames 4000 --out /tmp/bm_mappo       # smoke run
    python training/train_benchmarl.py --algo masac --task random_formation_residual \\
        --frames 2000000 --n-envs 8 --frames-per-batch 8000 --eval-every 80000 --out runs/masac

Frames are agent steps of one env (each moves all N vessels); --frames is the budget.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import shlex
import sys
import time

from benchmarl.experiment.callback import Callback

ALGOS = ("mappo", "ippo", "masac")


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    a = p.add_argument
    a("--algo", choices=ALGOS, default="mappo")
    a("--task", default="formation_residual",
      help="formation, formation_residual, random_formation or random_formation_residual")
    a("--env-kwargs", default=None, help='JSON dict of extra env keyword arguments, e.g. \'{"n_vessels": 4}\'')
    a("--frames", type=int, default=4000, help="budget: total collected frames (env steps)")
    a("--frames-per-batch", type=int, default=1000, help="frames collected per iteration")
    a("--n-envs", type=int, default=2, help="env copies per collector (BenchMARL n_envs_per_worker)")
    a("--max-cycles", type=int, default=200, help="episode length [agent steps] (0: the scenario's duration)")
    a("--all-infos", action="store_true", help="carry every per-agent info (default: DEFAULT_INFO_KEYS; ~40%% slower steps)")
    a("--minibatch-size", type=int, default=250, help="on-policy minibatch size [frames]")
    a("--epochs", type=int, default=4, help="on-policy passes over each batch (on_policy_n_minibatch_iters)")
    a("--sac-steps", type=int, default=50, help="off-policy optimiser steps per iteration")
    a("--sac-batch", type=int, default=256, help="off-policy train batch size [frames]")
    a("--lr", type=float, default=3e-4)
    a("--gamma", type=float, default=0.99)
    a("--hidden", default="64,64", help="MLP hidden sizes, comma separated")
    a("--eval-every", type=int, default=0, help="frames between evaluations (0: only at the first iteration)")
    a("--eval-episodes", type=int, default=1)
    a("--seed", type=int, default=0)
    a("--threads", type=int, default=1, help="torch threads")
    a("--out", required=True, help="output folder (created)")
    args = p.parse_args(argv)
    for name in ("frames", "frames_per_batch", "n_envs", "minibatch_size", "epochs", "sac_steps", "sac_batch",
                 "eval_episodes", "threads"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.max_cycles < 0 or args.eval_every < 0:
        p.error("--max-cycles and --eval-every must be >= 0")
    if args.frames_per_batch % args.n_envs:
        p.error("--frames-per-batch must be a multiple of --n-envs")
    if args.eval_every and args.eval_every % args.frames_per_batch:
        p.error("--eval-every must be a multiple of --frames-per-batch")
    try:
        args.hidden = [int(x) for x in args.hidden.split(",")]
    except ValueError:
        p.error(f"--hidden must be comma-separated integers, got {args.hidden!r}")
    try:
        args.env_kwargs = json.loads(args.env_kwargs) if args.env_kwargs else {}
    except json.JSONDecodeError as e:
        p.error(f"--env-kwargs is not JSON: {e}")
    if not isinstance(args.env_kwargs, dict):
        p.error("--env-kwargs must be a JSON dict")
    return args


def build(args):
    """(Experiment, summary recorder) for parsed args."""
    import torch
    from benchmarl.algorithms import IppoConfig, MappoConfig, MasacConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from asv_envs.adapters.benchmarl_task import AsvTask, default_config

    torch.set_num_threads(args.threads)
    name = args.task.upper()
    if name not in AsvTask.__members__:
        raise SystemExit(f"unknown --task {args.task!r}; known: {[m.lower() for m in AsvTask.__members__]}")
    task_cfg = {**default_config(name), **args.env_kwargs, "max_cycles": args.max_cycles or None}
    if args.all_infos:
        task_cfg["info_keys"] = "all"
    task = AsvTask[name].get_task(config=task_cfg)

    algo = {"mappo": MappoConfig, "ippo": IppoConfig, "masac": MasacConfig}[args.algo].get_from_yaml()
    model = MlpConfig.get_from_yaml()
    model.num_cells = list(args.hidden)
    model.activation_class = torch.nn.Tanh

    out = pathlib.Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames = args.frames
    cfg.max_n_iters = None
    cfg.lr = args.lr
    cfg.gamma = args.gamma
    cfg.on_policy_collected_frames_per_batch = args.frames_per_batch
    cfg.on_policy_n_envs_per_worker = args.n_envs
    cfg.on_policy_n_minibatch_iters = args.epochs
    cfg.on_policy_minibatch_size = args.minibatch_size
    cfg.off_policy_collected_frames_per_batch = args.frames_per_batch
    cfg.off_policy_n_envs_per_worker = args.n_envs
    cfg.off_policy_n_optimizer_steps = args.sac_steps
    cfg.off_policy_train_batch_size = args.sac_batch
    cfg.off_policy_memory_size = max(args.frames, args.frames_per_batch)
    cfg.evaluation = True
    cfg.evaluation_interval = args.eval_every or args.frames * args.frames_per_batch  # 0: the first iteration only
    cfg.evaluation_episodes = args.eval_episodes
    cfg.render = False
    cfg.loggers = ["csv"]
    cfg.create_json = True
    cfg.save_folder = str(out)
    cfg.checkpoint_interval = 0
    cfg.checkpoint_at_end = True

    rec = Recorder(args.threads)
    exp = Experiment(task=task, algorithm_config=algo, model_config=model, seed=args.seed, config=cfg,
                     callbacks=[rec])
    return exp, rec, task_cfg


class Recorder(Callback):
    """Per-iteration and evaluation statistics from BenchMARL callbacks (plain floats; picklable)."""

    def __init__(self, threads: int = 1):
        super().__init__()
        self.threads = threads
        self.iterations, self.evaluations = [], []
        self.t0 = time.perf_counter()
        self.frames = 0

    def on_batch_collected(self, batch):
        import torch

        # TorchRL's SerialEnv.close() (run when the collector has its last batch) raises torch's thread
        # count to threads + n_envs; on a shared 2-core machine that made the last training step ~40x slower
        torch.set_num_threads(self.threads)
        nxt = batch.get("next")
        self.frames += batch.numel()
        err = nxt.get(("asv", "info", "formation_error"))
        done = nxt.get("done").squeeze(-1)
        self.iterations.append({
            "frames": self.frames,
            "wall_s": round(time.perf_counter() - self.t0, 3),
            "reward_per_vessel_step": float(nxt.get(("asv", "reward")).mean()),
            "formation_error_capped_m": float(err.clamp(max=20.0).mean()),  # the reward's 20 m cap
            "episodes_ended": int(done.sum()),
        })

    def on_evaluation_end(self, rollouts):
        eps = []
        for r in rollouts:
            done = r.get(("next", "done")).squeeze(-1)
            end = int(done.nonzero()[0, 0]) + 1 if done.any() else r.batch_size[0]
            r = r[:end]
            err = r.get(("next", "asv", "info", "formation_error"))
            eps.append({
                "length": end,
                "return_per_vessel": float(r.get(("next", "asv", "reward")).sum(0).mean()),
                "formation_error_mean_m": float(err.mean()),
                "formation_error_final_m": float(err[-1].mean()),
                "terminated": bool(r.get(("next", "terminated"))[-1].any()),
            })
        self.evaluations.append({"frames": self.frames, "episodes": eps})


def main(argv=None):
    args = parse_args(argv)
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    t0 = time.perf_counter()
    exp, rec, task_cfg = build(args)
    t_setup = time.perf_counter() - t0
    rec.t0 = time.perf_counter()
    exp.run()
    t_run = time.perf_counter() - rec.t0
    summary = {
        "command": shlex.join([sys.executable, *sys.argv]) if argv is None else shlex.join(["train_benchmarl.py", *argv]),
        "algo": args.algo,
        "task": args.task,
        "task_config": task_cfg,
        "settings": {k: v for k, v in vars(args).items() if k not in ("out",)},
        "versions": _versions(),
        "setup_s": round(t_setup, 3),
        "run_s": round(t_run, 3),
        "frames": rec.frames,
        "wall_s_per_1k_frames": round(1000.0 * t_run / max(rec.frames, 1), 3),
        "benchmarl_folder": str(exp.folder_name),
        "iterations": rec.iterations,
        "evaluations": rec.evaluations,
    }
    path = pathlib.Path(args.out) / "summary.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(summary, indent=1, allow_nan=True))
    os.replace(tmp, path)
    last = rec.iterations[-1] if rec.iterations else {}
    print(f"{args.algo} {args.task}: {rec.frames} frames in {t_run:.1f} s "
          f"({summary['wall_s_per_1k_frames']:.2f} s / 1k frames, setup {t_setup:.1f} s); "
          f"last batch reward/vessel-step {last.get('reward_per_vessel_step', math.nan):.4f}, "
          f"formation error {last.get('formation_error_capped_m', math.nan):.3f} m -> {path}")
    return summary


def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for pkg in ("asv-envs", "torch", "torchrl", "tensordict", "benchmarl", "gymnasium", "pettingzoo", "numpy"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


if __name__ == "__main__":
    main()
