"""Multi-agent PPO with Ray RLlib (new API stack) on the PettingZoo env, exported to a policy file.

One agent per vessel (`asv_envs.parallel_env` in RLlib's `ParallelPettingZooEnv`); by
default every vessel maps to one shared RLModule (parameter sharing, as training/train.py),
with --per-vessel each vessel "asv_i" has its own. The trained module's actor (its policy
MLP: encoder + pi head, the mean of the Gaussian) is written in the package's policy-file
format (metadata.json + actor.npz, no observation normalisation), so

    from asv_envs.rl import load_policy
    p = load_policy("runs/rllib_ppo.zip"); env = p.make_env(); obs, info = env.reset(seed=0)
    obs, r, term, trunc, info = env.step(p.predict(obs))     # numpy only, no ray/torch

reproduces the module's deterministic actions (checked to 1e-5 on export).

Examples (in a venv with ``pip install torch "ray[rllib]"`` and this package):
    python training/train_rllib.py --iterations 2 --train-batch-size 400 --max-cycles 100   # smoke run
    python training/train_rllib.py --residual --scenario peng2020-saturated --iterations 200 \\
        --num-env-runners 4 --checkpoint-dir runs/rllib_ck --out runs/rllib_residual.zip
    python training/train_rllib.py --per-vessel --iterations 50               # one module per vessel
    ray start --head   # then, on other machines: ray start --address=HEAD_IP:6379
    python training/train_rllib.py --address auto --num-env-runners 16 --iterations 500
    python training/train_rllib.py --resume runs/rllib_ck/iter_000050 --iterations 50      # continue

Every node of a Ray cluster needs this package importable (the env runners build the env).
Arguments are parsed before ray is imported, so ``--help`` works without ray.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import pathlib
import shlex
import sys
import time
import zipfile

import numpy as np

ENV_NAME = "asv_formation_parallel"
SHARED = "shared"


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",")]
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from err


def _ints(text: str) -> list[int]:
    try:
        vals = [int(x) for x in text.split(",")]
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from err
    if not vals or min(vals) < 1:
        raise argparse.ArgumentTypeError(f"layer sizes must be >= 1, got {text!r}")
    return vals


def _positive(kind):
    def parse(text):
        v = kind(text)
        if v <= 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
        return v
    return parse


def _nonneg_int(text):
    v = int(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return v


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    a = p.add_argument
    a("--iterations", type=_positive(int), default=10, help="training iterations (algo.train() calls)")
    a("--scenario", default="peng2020-saturated", help='preset name ("peng2020", "peng2020-saturated", "random")')
    a("--n-vessels", type=_positive(int), default=None, help='fleet size for --scenario random (default 5)')
    a("--residual", action="store_true", help="learn a correction on top of the reference law")
    a("--residual-scale", type=float, default=None, help="residual authority (fraction of the action scale)")
    a("--sensor-noise", type=_floats, default=None, help="position std [m], heading std [rad], e.g. 0.01,0.005")
    a("--env-kwargs", type=json.loads, default=None,
      help="JSON dict of further env keyword arguments (asv_envs.config.EnvConfig fields)")
    a("--max-cycles", type=_positive(int), default=None,
      help="truncate training episodes after this many agent steps (default: the scenario's duration)")
    a("--per-vessel", action="store_true", help="one module per vessel instead of one shared module")
    a("--num-env-runners", type=_nonneg_int, default=0,
      help="remote env runners (0: sample in the driver process)")
    a("--num-envs-per-env-runner", type=_positive(int), default=1, help="envs per env runner")
    a("--address", default=None, help='Ray cluster to join (ray.init(address=...)), e.g. "auto" or HOST:6379; '
                                      "default: start a local Ray instance")
    a("--num-cpus", type=_positive(int), default=None, help="CPUs of the local Ray instance (not with --address)")
    a("--train-batch-size", type=_positive(int), default=4000, help="env steps per learner per iteration")
    a("--minibatch-size", type=_positive(int), default=None, help="SGD minibatch (default min(128, batch))")
    a("--num-epochs", type=_positive(int), default=10, help="SGD epochs per iteration")
    a("--lr", type=_positive(float), default=3e-4)
    a("--gamma", type=float, default=0.99)
    a("--hidden", type=_ints, default=[64, 64], help="actor and critic hidden layers, e.g. 64,64")
    a("--activation", choices=("tanh", "relu"), default="tanh")
    a("--seed", type=int, default=0)
    a("--checkpoint-dir", default=None, help="write an RLlib checkpoint here every --checkpoint-every "
                                             "iterations and at the end")
    a("--checkpoint-every", type=_positive(int), default=10)
    a("--resume", default=None, help="restore this RLlib checkpoint directory before training")
    a("--out", default="runs/rllib_ppo.zip",
      help="policy file of the trained module (--per-vessel: one file per vessel, suffix _asv_i)")
    a("--no-export", action="store_true", help="skip the policy-file export")
    a("--quiet", action="store_true", help="print only the final summary")
    return p


def env_kwargs_for(args) -> dict:
    """JSON kwargs of the env (for asv_envs.parallel_env and gym.make): validated by EnvConfig."""
    from asv_envs.config import EnvConfig

    kw = {"scenario": args.scenario}
    if args.n_vessels is not None:
        kw["n_vessels"] = args.n_vessels
    if args.residual_scale is not None:
        kw["residual_scale"] = args.residual_scale
    if args.sensor_noise is not None:
        kw["sensor_noise"] = list(args.sensor_noise)
    if args.env_kwargs:
        if not isinstance(args.env_kwargs, dict):
            raise ValueError("--env-kwargs must be a JSON object")
        for k in ("residual", "render_mode"):
            if k in args.env_kwargs:
                raise ValueError(f"--env-kwargs may not set {k!r} (use --residual; rendering is off in training)")
        kw.update(args.env_kwargs)
    EnvConfig.from_kwargs(residual=args.residual, **kw)  # every keyword checked here, before ray starts
    return kw


def env_id_for(args) -> str:
    return "ASVFormationResidual-v0" if args.residual else "ASVFormation-v0"


def make_env(env_config: dict):
    """RLlib env creator: the PettingZoo parallel env wrapped as an RLlib MultiAgentEnv."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    import asv_envs

    return ParallelPettingZooEnv(asv_envs.parallel_env(**env_config))


def shared_mapping(agent_id, episode=None, **kwargs):
    return SHARED


def per_vessel_mapping(agent_id, episode=None, **kwargs):
    return agent_id


def build_config(args, env_config: dict, agents: list[str]):
    """PPOConfig on the new API stack (RLModule + Learner, EnvRunners)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    policies = set(agents) if args.per_vessel else {SHARED}
    mapping = per_vessel_mapping if args.per_vessel else shared_mapping
    model = DefaultModelConfig(fcnet_hiddens=list(args.hidden), fcnet_activation=args.activation,
                               head_fcnet_hiddens=[], vf_share_layers=False, free_log_std=True)
    minibatch = args.minibatch_size or min(128, args.train_batch_size)
    return (
        PPOConfig()
        .api_stack(enable_rl_module_and_learner=True, enable_env_runner_and_connector_v2=True)
        .environment(ENV_NAME, env_config=env_config)
        .multi_agent(policies=policies, policy_mapping_fn=mapping)
        .rl_module(model_config=model)
        .env_runners(num_env_runners=args.num_env_runners, num_envs_per_env_runner=args.num_envs_per_env_runner,
                     rollout_fragment_length="auto")
        .learners(num_learners=0)
        .training(train_batch_size_per_learner=args.train_batch_size, minibatch_size=minibatch,
                  num_epochs=args.num_epochs, lr=args.lr, gamma=args.gamma)
        .debugging(seed=args.seed, log_level="ERROR")
    )


# ----------------------------------------------------------------------------- export to a policy file


def _torch_layers(module) -> tuple[list, list, list]:
    """(weights, biases, activation names) of the actor path of a default PPO RLModule.

    The actor is the encoder's actor MLP followed by the pi head's MLP (torch.nn.Linear
    and activation modules in registration order = forward order in nn.Sequential).
    """
    import torch.nn as nn

    enc = module.encoder
    actor_enc = getattr(enc, "actor_encoder", None) or getattr(enc, "encoder", None)
    if actor_enc is None:
        raise ValueError(f"unsupported encoder {type(enc).__name__}: no actor_encoder/encoder")
    Ws, bs, acts = [], [], []
    for part in (actor_enc, module.pi):
        for m in part.modules():
            if isinstance(m, nn.Linear):
                Ws.append(m.weight.detach().cpu().numpy().astype(np.float64))
                b = m.bias.detach().cpu().numpy() if m.bias is not None else np.zeros(m.out_features)
                bs.append(b.astype(np.float64))
                acts.append("identity")
            elif isinstance(m, nn.Tanh):
                acts[-1] = "tanh"
            elif isinstance(m, nn.ReLU):
                acts[-1] = "relu"
            elif list(m.children()) or isinstance(m, (nn.Identity, nn.Flatten)):
                continue  # a container (TorchMLP, nn.Sequential, the head): its leaves are visited
            else:
                raise ValueError(f"unsupported layer {type(m).__name__} in the actor (Linear, Tanh, ReLU only)")
    return Ws, bs, acts


def actor_arrays(module, act_dim: int) -> tuple[dict, dict]:
    """Numpy actor of an RLlib default PPO torch RLModule: (arrays, layout metadata).

    The last layer may output 2 * act_dim (mean, log_std) when free_log_std is off: only
    the mean rows are kept. With free_log_std the head's log_std parameter is exported.
    """
    Ws, bs, acts = _torch_layers(module)
    if not Ws:
        raise ValueError("the module's actor has no linear layers")
    out = Ws[-1].shape[0]
    if out == 2 * act_dim:
        Ws[-1], bs[-1] = Ws[-1][:act_dim], bs[-1][:act_dim]
    elif out != act_dim:
        raise ValueError(f"the actor outputs {out} values; expected {act_dim} or {2 * act_dim}")
    arrays = {**{f"W{k}": W for k, W in enumerate(Ws)}, **{f"b{k}": b for k, b in enumerate(bs)}}
    log_std = getattr(module.pi, "log_std", None)
    if log_std is not None:
        arrays["log_std"] = log_std.detach().cpu().numpy().astype(np.float64).reshape(act_dim)
    return arrays, {"activations": acts, "squash": False}


def module_actions(module, obs: np.ndarray, act_dim: int) -> np.ndarray:
    """The module's deterministic actions (the Gaussian's mean, clipped to [-1, 1] as RLlib's
    action unsquashing does for a [-1, 1] Box) for a batch of observations (M, D) -> (M, A)."""
    import torch
    from ray.rllib.core.columns import Columns

    with torch.no_grad():
        out = module.forward_inference({Columns.OBS: torch.as_tensor(obs, dtype=torch.float32)})
    mean = out[Columns.ACTION_DIST_INPUTS][:, :act_dim].cpu().numpy().astype(np.float64)
    return np.clip(mean, -1.0, 1.0)


def write_policy_file(path, module, env_id: str, env_kwargs: dict, obs_dim: int, act_dim: int,
                      **metadata) -> dict:
    """Write `module`'s actor as an asv_envs policy file (format 2 without an SB3 part).

    metadata.json + actor.npz as documented in `asv_envs.adapters.policy_file`; the file is
    validated by `Policy` before it is written and written atomically (write_policy_zip).
    Returns the metadata written.
    """
    from asv_envs import __version__
    from asv_envs.adapters.policy_file import FORMAT_VERSION, Policy, registered_env_ids, write_policy_zip

    if env_id not in registered_env_ids():
        raise ValueError(f"env_id {env_id!r} is not an asv_envs env id")
    arrays, layout = actor_arrays(module, act_dim)
    if arrays["W0"].shape[1] != obs_dim:
        raise ValueError(f"the actor's input size {arrays['W0'].shape[1]} is not the observation size {obs_dim}")
    meta = {"format_version": FORMAT_VERSION, "env_id": env_id, "env_kwargs": env_kwargs, "algo": "ppo",
            "package_version": __version__, "actor": layout, "obs_norm": None, "trainer": "rllib", **metadata}
    text = json.dumps(meta, indent=2)
    Policy(json.loads(text), arrays)  # the same checks as load_policy
    npz = io.BytesIO()
    np.savez(npz, **arrays)
    empty = io.BytesIO()
    zipfile.ZipFile(empty, "w").close()  # no SB3 members: Policy.sb3_model() says "no SB3 model"
    write_policy_zip(path, text, npz.getvalue(), empty.getvalue())
    return meta


def check_policy_file(path, module, obs_dim: int, act_dim: int, n: int = 512, seed: int = 0) -> float:
    """Max |load_policy(path).predict(obs) - module's deterministic action| over n random observations."""
    from asv_envs.rl import load_policy
    from asv_envs.task.observation import OBS_CLIP

    rng = np.random.default_rng(seed)
    obs = rng.uniform(-OBS_CLIP, OBS_CLIP, (n, obs_dim)).astype(np.float32)
    obs[: n // 2] *= 0.1  # also the typical range near 0, where tanh layers are not saturated
    ref = module_actions(module, obs, act_dim)
    got = load_policy(path).predict(obs).astype(np.float64)
    return float(np.max(np.abs(got - ref)))


# ----------------------------------------------------------------------------- training


def _learner_module(algo, pid: str):
    """The RLModule `pid` with the learner's current weights (the env runners' copy may lag)."""
    module = algo.get_module(pid)
    try:
        weights = algo.learner_group.get_weights(module_ids=[pid])
        module.set_state(weights[pid])
    except (AttributeError, KeyError, TypeError):  # older/newer RLlib: get_module's copy was synced after train()
        pass
    return module


def _summary(result: dict) -> dict:
    """A few numbers of one algo.train() result (keys of RLlib's new API stack)."""
    env = result.get("env_runners", {})
    lrn = result.get("learners", {})
    out = {"episode_return_mean": env.get("episode_return_mean"), "episode_len_mean": env.get("episode_len_mean"),
           "env_steps": result.get("num_env_steps_sampled_lifetime", env.get("num_env_steps_sampled_lifetime"))}
    for pid, stats in lrn.items():
        if isinstance(stats, dict) and "policy_loss" in stats:
            out[f"{pid}/policy_loss"] = stats["policy_loss"]
            out[f"{pid}/vf_loss"] = stats.get("vf_loss")
    return out


def main(argv=None) -> dict:
    """Train, checkpoint and export; returns a summary dict (used by tests/test_rllib_smoke.py)."""
    args = parser().parse_args(argv)
    if args.address is not None and args.num_cpus is not None:
        parser().error("--num-cpus applies to a local Ray instance only (not with --address)")
    try:
        env_kwargs = env_kwargs_for(args)
    except (TypeError, ValueError) as err:
        parser().error(str(err))
    env_config = {**env_kwargs, "residual": args.residual, "max_cycles": args.max_cycles}

    import ray
    from ray.tune.registry import register_env

    import asv_envs

    probe = asv_envs.parallel_env(**env_config)
    agents, obs_dim, act_dim = list(probe.possible_agents), probe.obs_dim, 3
    probe.close()

    t0 = time.perf_counter()
    init = {"include_dashboard": False, "ignore_reinit_error": True, "log_to_driver": not args.quiet}
    if args.address is not None:
        init["address"] = args.address
    elif args.num_cpus is not None:
        init["num_cpus"] = args.num_cpus
    started_here = not ray.is_initialized()
    ray.init(**init)
    register_env(ENV_NAME, make_env)
    algo = build_config(args, env_config, agents).build_algo()
    if args.resume:
        algo.restore_from_path(os.path.abspath(args.resume))
    t_built = time.perf_counter()
    ck_dir = pathlib.Path(args.checkpoint_dir).resolve() if args.checkpoint_dir else None
    checkpoints, history = [], []
    try:
        for it in range(1, args.iterations + 1):
            result = algo.train()
            s = _summary(result)
            history.append(s)
            if not args.quiet:
                print(f"iter {it:4d}  " + "  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                                   for k, v in s.items()), flush=True)
            if ck_dir is not None and (it % args.checkpoint_every == 0 or it == args.iterations):
                path = ck_dir / f"iter_{it:06d}"
                algo.save_to_path(str(path))
                checkpoints.append(str(path))
        t_trained = time.perf_counter()
        pids = agents if args.per_vessel else [SHARED]
        files, max_err = {}, 0.0
        if not args.no_export:
            out = pathlib.Path(args.out)
            for pid in pids:
                module = _learner_module(algo, pid)
                path = out if not args.per_vessel else out.with_name(f"{out.stem}_{pid}{out.suffix}")
                write_policy_file(
                    path, module, env_id_for(args), env_kwargs, obs_dim, act_dim,
                    command=shlex.join([sys.executable, *sys.argv]) if argv is None else
                    shlex.join(["training/train_rllib.py", *argv]),
                    seed=args.seed, iterations=args.iterations, module_id=pid,
                    total_timesteps=history[-1]["env_steps"] if history else None,
                    wall_time_s=round(t_trained - t0, 1), ray_version=ray.__version__,
                    hidden=list(args.hidden), train_max_cycles=args.max_cycles)
                err = check_policy_file(path, module, obs_dim, act_dim, seed=args.seed)
                if err > 1e-5:
                    raise RuntimeError(f"exported policy {path} differs from the RLModule by {err:.3g} (> 1e-5)")
                files[pid] = str(path)
                max_err = max(max_err, err)
    finally:
        algo.stop()
        if started_here and args.address is None:
            ray.shutdown()
    t_end = time.perf_counter()
    summary = {"iterations": args.iterations, "agents": agents, "modules": pids, "policy_files": files,
               "export_max_abs_err": max_err, "checkpoints": checkpoints, "history": history,
               "time_build_s": t_built - t0, "time_train_s": t_trained - t_built, "time_total_s": t_end - t0}
    print(f"trained {args.iterations} iterations of {len(pids)} module(s) for {len(agents)} vessels in "
          f"{summary['time_train_s']:.1f} s (setup {summary['time_build_s']:.1f} s); "
          f"policy files {list(files.values())} (max |numpy - RLModule| = {max_err:.2g}); "
          f"checkpoints {checkpoints[-1:] or 'none'}", flush=True)
    return summary


if __name__ == "__main__":
    main()
