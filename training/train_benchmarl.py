"""Train MAPPO, IPPO or MASAC on an asv-envs formation task with BenchMARL (`pip install asv-envs[benchmarl]`).

One agent per vessel, parameters shared within the fleet (BenchMARL's share_policy_params),
MAPPO's and MASAC's critics see the global state (all observations). Writes to --out:
BenchMARL's own folder (CSV logs, the marl-eval JSON, the final checkpoint) and
summary.json (settings, wall times, per-iteration training statistics, evaluations) and,
with --export (default OUT/policy.zip), the trained shared actor as a package policy file
(numpy only: `asv_envs.rl.load_policy`, the controller benchmark's baselines/models):
BenchMARL's actor MLP outputs (loc, scale) of a TanhNormal on the [-1, 1] action box, its
deterministic action is tanh(loc), so the file holds the loc rows with squash=True
(checked against the torch actor to 1e-5 on export).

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
    a("--export", default=None, help="policy file written at the end (default: OUT/policy.zip)")
    a("--no-export", action="store_true", help="skip the policy-file export")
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


# ----------------------------------------------------------------------------- export to a policy file

ENV_IDS = {False: "ASVFormation-v0", True: "ASVFormationResidual-v0"}


def _rllib_exporter():
    """training/train_rllib.py as a module: its `write_policy_file` is the one numpy-actor exporter."""
    if "train_rllib" not in sys.modules:
        import importlib.util

        spec = importlib.util.spec_from_file_location("train_rllib", pathlib.Path(__file__).with_name("train_rllib.py"))
        mod = importlib.util.module_from_spec(spec)
        sys.modules["train_rllib"] = mod
        spec.loader.exec_module(mod)
    return sys.modules["train_rllib"]


def actor_net(exp, group: str = "asv"):
    """The shared actor MLP of `group` as a plain torch module: per-agent observation (..., D) -> (..., 2A).

    The rows [:A] are the loc, [A:] the (pre-mapping) scale of BenchMARL's NormalParamExtractor.
    """
    from torchrl.modules.models.multiagent import MultiAgentNetBase

    policy = exp.algorithm.get_policy_for_loss(group)
    nets = [m for m in policy.modules() if isinstance(m, MultiAgentNetBase)]
    if len(nets) != 1 or not nets[0].share_params or nets[0].centralized:
        raise ValueError(f"expected one shared, decentralised actor network in the {group!r} policy, "
                         f"found {[(type(m).__name__, m.share_params, m.centralized) for m in nets]}")
    return nets[0].get_stateful_net(copy=True)


def torch_actions(exp, obs, group: str = "asv"):
    """The BenchMARL policy's deterministic actions for per-agent observations (M, N, D) -> (M, N, A)."""
    import numpy as np
    import torch
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    policy = exp.algorithm.get_policy_for_loss(group)
    obs = torch.as_tensor(np.asarray(obs), dtype=torch.float32)
    td = TensorDict({group: TensorDict({"observation": obs}, batch_size=obs.shape[:2])}, batch_size=obs.shape[:1])
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        return policy(td).get((group, "action")).cpu().numpy().astype(np.float64)


def export_policy(path, exp, args, task_cfg: dict, **metadata) -> dict:
    """Write the trained shared actor of `exp` as a policy file (train_rllib.write_policy_file); returns its metadata.

    env_id: ASVFormationResidual-v0 for a residual task, else ASVFormation-v0; env_kwargs: the task's
    env keywords (max_cycles and info_keys are training-only: stored as train_max_cycles, info_keys dropped).
    """
    import types

    import torch.nn as nn
    from torchrl.modules import TanhNormal

    group = "asv"
    policy = exp.algorithm.get_policy_for_loss(group)
    dist = getattr(policy, "distribution_class", None) or policy.module[-1].distribution_class
    spec = exp.algorithm.action_spec[group, "action"]
    low, high = spec.space.low, spec.space.high
    if dist is not TanhNormal or not (bool((low == -1).all()) and bool((high == 1).all())):
        raise ValueError(f"export needs a TanhNormal actor on a [-1, 1] action box, got {getattr(dist, '__name__', dist)} "
                         f"on [{low.min().item()}, {high.max().item()}] (use_tanh_normal=True)")
    net = actor_net(exp, group)
    act_dim, obs_dim = int(spec.shape[-1]), int(exp.algorithm.observation_spec[group, "observation"].shape[-1])
    env_kwargs = {k: v for k, v in task_cfg.items() if k not in ("max_cycles", "info_keys")}
    residual = bool(env_kwargs.get("residual", False))
    rl = _rllib_exporter()
    # train_rllib's exporter reads an RLlib-shaped module: its encoder's actor MLP, then the pi head
    shaped = types.SimpleNamespace(encoder=types.SimpleNamespace(actor_encoder=net), pi=nn.Identity())
    _, layout = rl.actor_arrays(shaped, act_dim)  # keeps the loc rows [:A] of the (loc, scale) output
    return rl.write_policy_file(
        path, shaped, ENV_IDS[residual], env_kwargs, obs_dim, act_dim,
        algo=f"benchmarl-{args.algo}", trainer="benchmarl",
        actor={**layout, "squash": True},  # TanhNormal's deterministic sample: tanh(loc) on [-1, 1]
        seed=args.seed, hidden=list(args.hidden), train_max_cycles=args.max_cycles or None,
        benchmarl_task=args.task, **metadata)


def check_export(path, exp, n: int = 512, seed: int = 0) -> float:
    """Max |load_policy(path).predict(obs) - the torch policy's deterministic action| over n random observations."""
    import numpy as np

    from asv_envs.rl import load_policy
    from asv_envs.task.observation import OBS_CLIP

    group = "asv"
    n_agents, obs_dim = exp.algorithm.observation_spec[group, "observation"].shape[-2:]
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-OBS_CLIP, OBS_CLIP, (n, n_agents, obs_dim)).astype(np.float32)
    obs[: n // 2] *= 0.1  # the typical range near 0 too, where the tanh layers are not saturated
    ref = torch_actions(exp, obs, group)
    got = load_policy(path).predict(obs.reshape(n * n_agents, obs_dim)).reshape(ref.shape).astype(np.float64)
    return float(np.max(np.abs(got - ref)))


def main(argv=None):
    args = parse_args(argv)
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    t0 = time.perf_counter()
    exp, rec, task_cfg = build(args)
    t_setup = time.perf_counter() - t0
    rec.t0 = time.perf_counter()
    exp.run()
    t_run = time.perf_counter() - rec.t0
    command = shlex.join([sys.executable, *sys.argv]) if argv is None else shlex.join(["training/train_benchmarl.py", *argv])
    export = None
    if not args.no_export:
        path = pathlib.Path(args.export) if args.export else pathlib.Path(args.out) / "policy.zip"
        export_policy(path, exp, args, task_cfg, command=command, total_timesteps=rec.frames,
                      frames=rec.frames, wall_time_s=round(t_run, 1), setup_s=round(t_setup, 1),
                      versions=_versions())
        err = check_export(path, exp, seed=args.seed)
        if not err <= 1e-5:
            raise RuntimeError(f"exported policy {path} differs from the BenchMARL actor by {err:.3g} (> 1e-5)")
        export = {"path": str(path), "max_abs_err": err}
    summary = {
        "command": command,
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
        "export": export,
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
          f"formation error {last.get('formation_error_capped_m', math.nan):.3f} m -> {path}"
          + (f"; policy {export['path']} (max |numpy - torch| = {export['max_abs_err']:.2g})" if export else ""))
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
