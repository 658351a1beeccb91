"""Train a formation-control policy with Stable-Baselines3 and write a self-contained policy file.

Parameter sharing by default: every vessel of every fleet is one sub-env of
`asv_envs.vec_env.FleetVecEnv` and one policy acts for all of them. With
--centralised the whole fleet is one agent (Gymnasium `ASVFormation-v0` in
SB3's DummyVecEnv).

Examples:
    python training/train.py --algo ppo --residual --scenario peng2020-saturated \\
        --sensor-noise 0.01,0.005 --total-timesteps 2000000 --out baselines/models/x.zip
    python training/train.py --config my.json --seed 3      # flags override the file
    python training/train_residual.py --total-timesteps 8000000 --checkpoint-every 500000 \\
        --checkpoint-dir /tmp/ck --out /tmp/final.zip          # also a policy file every 0.5 M steps

Settings are merged in this order (later wins): built-in defaults, the preset of
a wrapper script (train_residual.py), --config JSON, command-line flags. The
policy file records the merged settings and the exact command.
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

import numpy as np

TRAIN_RESIDUAL_SCALE = 0.3  # the residual authority of a --residual run without --residual-scale

DEFAULTS = {
    "algo": "ppo",
    "residual": False,
    "centralised": False,
    "scenario": "peng2020-saturated",
    "n_vessels": None,
    "sensor_noise": None,  # [pos m, heading rad]
    "actuator_limits": None,  # None: the scenario's; "none"; or [u, v, r]
    "residual_scale": None,  # None: TRAIN_RESIDUAL_SCALE with --residual; refused without it
    "residual_mode": "force",  # "force" (a force correction) or "gains" (gain scheduling of the law), residual only
    "gain_range": None,  # (low, high) factors of omega, K1, K2 in the "gains" mode (None: the env's default)
    "gain_filter": 0.0,  # [s] filter time constant of the gain factors in the "gains" mode
    "still_gains": None,  # factors on omega, K1, K2 where a vessel's offset is still (the env's rule), "gains" mode
    "distribution": None,  # "suite": train on training/distribution.py's mixture of the suite's kinds of case
    "kind_weights": None,  # with --distribution suite: {kind: whole-number weight >= 0} (default: every kind once, opt-in kinds never)
    "actuator_mix": None,  # {actuators: fleets}: that many of the n_fleets with that actuator layer (parameter sharing)
    "dt": 0.1,
    "control_dt": 0.005,
    "control_params": None,  # dict of ControlParams fields for the internal reference law (residual mode)
    "margins": None,  # (pair, conn, obstacle) factors of Radii.narrowed: the law's design bands, training and saved env
    "reward_weights": None,  # dict of RewardWeights fields for the training env only (e.g. {"collision": 500})
    "train_duration": None,  # [s] shorter training episodes; evaluation env keeps the scenario's
    "total_timesteps": 1_000_000,
    "n_fleets": 32,
    "seed": 0,
    "out": None,
    # algorithm
    "learning_rate": 3e-4,
    "n_steps": 256,
    "batch_size": 4096,
    "n_epochs": 5,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "clip_range": 0.2,
    "ent_coef": 0.0,
    "log_std_init": -1.0,
    "net_arch": [64, 64],
    "normalize": True,
    "buffer_size": 200_000,  # SAC
    "learning_starts": 5_000,  # SAC
    "log_interval": 5,  # rollouts between summary lines
    "checkpoint_every": None,  # vessel steps between checkpoints (None: only the final model)
    "checkpoint_dir": None,  # where checkpoints go (default: <out without .zip>_checkpoints/)
    "quiet": False,
    "numba_layer": "omp",  # numba threading layer of this process: "omp" (faster here, see README) or "workqueue"
}


def actual_total(cfg, n_envs: int) -> int:
    """The vessel steps SB3 actually trains: PPO rounds the budget up to whole rollouts of n_steps x n_envs."""
    total = int(cfg["total_timesteps"])
    if cfg.get("algo", "ppo") == "ppo":
        per = int(cfg["n_steps"]) * int(n_envs)
        total = -(-total // per) * per
    return total


def _pair(text):
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected POS,HEAD like 0.01,0.005, got {text!r}") from None
    if len(vals) != 2 or min(vals) < 0:
        raise argparse.ArgumentTypeError(f"expected two non-negative numbers POS,HEAD, got {text!r}")
    return vals


def _limits(text):
    if text.lower() in ("none", "scenario"):
        return None if text.lower() == "scenario" else "none"
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected U,V,R like 2,2,1.5, 'none' or 'scenario', got {text!r}") from None
    if len(vals) != 3 or min(vals) <= 0:
        raise argparse.ArgumentTypeError(f"expected three positive numbers U,V,R, got {text!r}")
    return vals


def _factors(text):
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected PAIR,CONN,OBST like 0.5,1,1, got {text!r}") from None
    if len(vals) != 3:
        raise argparse.ArgumentTypeError(f"expected three factors PAIR,CONN,OBST, got {text!r}")
    return vals


def margin_radii(margins) -> dict:
    """The JSON radii of `--margins` (`asv_envs.task.scenario.margin_radii`); ValueError/TypeError if bad."""
    import dataclasses

    from asv_envs.task.scenario import margin_radii as radii

    return dataclasses.asdict(radii(margins))


def _ints(text):
    return [int(x) for x in text.split(",") if x]


def build_parser(description=None, preset=None) -> argparse.ArgumentParser:
    preset = preset or {}
    d = {**DEFAULTS, **preset}
    p = argparse.ArgumentParser(description=description or __doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    a = p.add_argument
    S = argparse.SUPPRESS  # unset flags stay out of the namespace, so --config values are not overridden
    a("--config", type=pathlib.Path, default=None, help="JSON file of settings (keys as the flags, with underscores)")
    a("--algo", choices=["ppo", "sac"], default=S, help=f"algorithm (default {d['algo']})")
    a("--residual", action=argparse.BooleanOptionalAction, default=S,
      help=f"residual on top of the reference law (default {d['residual']})")
    a("--centralised", action=argparse.BooleanOptionalAction, default=S,
      help="one agent for the whole fleet (ASVFormation-v0 in DummyVecEnv) instead of parameter sharing")
    a("--scenario", default=S, help=f"peng2020, peng2020-saturated or random (default {d['scenario']})")
    a("--n-vessels", type=int, default=S, help="fleet size for --scenario random (default 5)")
    a("--sensor-noise", type=_pair, default=S, metavar="POS,HEAD",
      help=f"pose-measurement noise std [m, rad] (default {d['sensor_noise']}: the scenario's)")
    a("--actuator-limits", type=_limits, default=S, metavar="U,V,R",
      help="actuator limits [N,N,N m], 'none' or 'scenario' (default: the scenario's)")
    a("--residual-scale", type=float, default=S, help="residual authority / limits, with --residual (default "
      f"{TRAIN_RESIDUAL_SCALE if d['residual_scale'] is None else d['residual_scale']})")
    a("--residual-mode", choices=["force", "gains"], default=S,
      help=f"residual action: force correction or gain scheduling of the law (default {d['residual_mode']})")
    a("--gain-range", type=_json_arg, default=S, metavar="JSON",
      help="gain-scheduling factors, [[lo, hi] of omega, [lo, hi] of K1, [lo, hi] of K2] (default: the env's)")
    a("--gain-filter", type=float, default=S, help="time constant [s] of the gain-factor filter (default 0: none)")
    a("--still-gains", type=_json_arg, default=S, metavar="JSON",
      help="the env's rule-based schedule, [omega, K1, K2] factors where a vessel's formation offset is still "
           "(a zero action is then that rule; default: none)")
    a("--distribution", choices=["suite"], default=S,
      help="train on a mixture of the benchmark suite's kinds of case (training/distribution.py) instead of "
           "one scenario; the saved env stays --scenario")
    a("--kind-weights", type=_json_arg, default=S, metavar="JSON",
      help='with --distribution suite: whole-number weights of the kinds, e.g. \'{"nominal": 3}\' (default: all 1 but the '
           'opt-in kinds, e.g. "waves", 0; 0 leaves a kind out)')
    a("--control-params", type=_json_arg, default=S, metavar="JSON",
      help='gains of the internal reference law as JSON, e.g. \'{"omega": 5, "K2": [20, 20, 2]}\' (default: the paper\'s)')
    a("--margins", type=_factors, default=S, metavar="PAIR,CONN,OBST",
      help="the law's design bands narrowed by these factors in (0, 1] (`Radii.narrowed` of the default radii) in "
           "training and in the saved env, e.g. 0.5,1,1 (default: the scenario's radii)")
    a("--reward-weights", type=_json_arg, default=S, metavar="JSON",
      help="training-env reward weights as JSON, e.g. '{\"collision\": 500, \"obstacle\": 500}' (default: the env's)")
    a("--dt", type=float, default=S, help=f"agent step [s] (default {d['dt']})")
    a("--control-dt", type=float, default=S, help=f"inner control step [s] (default {d['control_dt']})")
    a("--train-duration", type=float, default=S,
      help="training episode length [s] (default: the scenario's); the saved env keeps the scenario's")
    a("--total-timesteps", type=int, default=S, help=f"vessel steps (default {d['total_timesteps']})")
    a("--n-fleets", type=int, default=S, help=f"fleets simulated in parallel (default {d['n_fleets']})")
    a("--actuator-mix", type=_json_arg, default=S, metavar="JSON",
      help="train on several actuator layers at once, e.g. '{\"underactuated\": 4}': that many of the --n-fleets "
           "fleets with that actuator layer (one simulator each), the rest with the env's (default: none)")
    a("--seed", type=int, default=S, help=f"seed (default {d['seed']}); fleet b uses seed + b")
    a("--out", type=pathlib.Path, default=S, help="policy file to write (.zip)")
    a("--learning-rate", type=float, default=S)
    a("--n-steps", type=int, default=S, help="PPO rollout length per sub-env")
    a("--batch-size", type=int, default=S)
    a("--n-epochs", type=int, default=S)
    a("--gamma", type=float, default=S)
    a("--gae-lambda", type=float, default=S)
    a("--clip-range", type=float, default=S)
    a("--ent-coef", type=float, default=S)
    a("--log-std-init", type=float, default=S)
    a("--net-arch", type=_ints, default=S, metavar="64,64")
    a("--normalize", action=argparse.BooleanOptionalAction, default=S, help="VecNormalize observations and rewards")
    a("--buffer-size", type=int, default=S, help="SAC replay buffer")
    a("--learning-starts", type=int, default=S, help="SAC")
    a("--log-interval", type=int, default=S, help="rollouts (PPO) between summary lines")
    a("--quiet", action=argparse.BooleanOptionalAction, default=S, help="no progress bar or summaries")
    a("--numba-layer", choices=["omp", "workqueue"], default=S,
      help="numba threading layer of the training process (default omp: faster next to torch, measured)")
    a("--checkpoint-every", type=int, default=S, metavar="STEPS",
      help="also write a full policy file (same format as --out) every STEPS vessel steps, at the first "
           "update boundary at or after each multiple (default: only the final model)")
    a("--checkpoint-dir", type=pathlib.Path, default=S, metavar="DIR",
      help="directory of the checkpoints, named <out stem>_step<N>.zip (default: <out without .zip>_checkpoints)")
    return p


def _json_arg(text: str):
    """An argparse type: a JSON value, or an error that says the text is not JSON."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise argparse.ArgumentTypeError(f"not valid JSON ({err.msg} at character {err.pos}): {text!r}") from None


def _check_settings(cfg: dict) -> None:
    """Everything checkable before a run, as SystemExit naming the setting (nothing is written before)."""
    from asv_envs.config import EnvConfig
    from asv_envs.tools.reproduce import nearest_existing, writable_dir

    for key in ("total_timesteps", "buffer_size", "learning_starts"):  # a JSON config may write 2e6
        if isinstance(cfg[key], float) and cfg[key].is_integer():
            cfg[key] = int(cfg[key])
    for key, lo in (("total_timesteps", 1), ("n_fleets", 1), ("n_steps", 1), ("batch_size", 1), ("n_epochs", 1),
                    ("log_interval", 1), ("buffer_size", 1), ("learning_starts", 0)):
        v = cfg[key]
        if not isinstance(v, int) or isinstance(v, bool) or v < lo:
            raise SystemExit(f"--{key.replace('_', '-')} must be an integer >= {lo}, got {v!r}")
    for key, hi in (("learning_rate", math.inf), ("gamma", 1.0), ("gae_lambda", 1.0), ("clip_range", math.inf)):
        v = cfg[key]
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and (v >= 0.0 if key == "gae_lambda" else v > 0.0)
        if not (ok and v <= hi and v < math.inf):
            lo = "[0" if key == "gae_lambda" else "(0"
            raise SystemExit(f"--{key.replace('_', '-')} must be a number in {lo}, {hi:g}], got {v!r}")
    for key in ("control_params", "reward_weights", "kind_weights", "actuator_mix"):
        if cfg[key] is not None and not isinstance(cfg[key], dict):
            raise SystemExit(f"--{key.replace('_', '-')} must be a JSON object, got {cfg[key]!r}")
    if cfg["margins"] is not None:
        try:
            margin_radii(cfg["margins"])
        except (TypeError, ValueError) as err:
            raise SystemExit(f"--margins: {err}") from None
    arch = cfg["net_arch"]
    if not isinstance(arch, (list, tuple)) or not arch or not all(isinstance(w, int) and w > 0 for w in arch):
        raise SystemExit(f"--net-arch must be positive layer widths, got {arch!r}")
    if cfg["distribution"] is not None and cfg["centralised"]:
        raise SystemExit("--distribution suite draws per-fleet scenarios for parameter sharing (FleetVecEnv), "
                         "not --centralised")
    if cfg["distribution"] is not None and cfg["train_duration"] is not None:
        raise SystemExit("--train-duration does not apply to --distribution suite: its draws set their own durations")
    if cfg["n_vessels"] is not None and cfg["scenario"] != "random" and cfg["distribution"] is None:
        raise SystemExit("--n-vessels applies only to --scenario random")
    out = pathlib.Path(cfg["out"])
    if out.is_dir():
        raise SystemExit(f"--out {out} is a directory; give the policy file to write (.zip)")
    parent = nearest_existing(out.absolute().parent)
    if not writable_dir(parent):
        raise SystemExit(f"--out {out}: cannot write under {parent}")
    for training in (True, False):
        kw = env_kwargs_for(cfg, training)
        if cfg["residual"]:
            kw["residual"] = True
        try:
            EnvConfig.from_kwargs(**kw)
        except (TypeError, ValueError) as err:
            raise SystemExit(f"bad env settings: {err}") from None


def resolve(argv=None, preset=None, description=None) -> dict:
    """Merged settings: DEFAULTS < preset < --config < flags."""
    args = vars(build_parser(description, preset).parse_args(argv))
    cfg = {**DEFAULTS, **(preset or {})}
    path = args.pop("config", None)
    if path is not None:
        try:
            loaded = json.loads(pathlib.Path(path).read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise SystemExit(f"--config {path}: {err}") from None
        if not isinstance(loaded, dict):
            raise SystemExit(f"--config {path} must hold a JSON object of settings, got {type(loaded).__name__}")
        unknown = sorted(set(loaded) - set(DEFAULTS))
        if unknown:
            raise SystemExit(f"unknown key(s) in {path}: {unknown}; known: {sorted(DEFAULTS)}")
        cfg.update(loaded)
    cfg.update(args)
    if cfg["residual_scale"] is not None and not cfg["residual"]:
        raise SystemExit("--residual-scale (or a --config residual_scale) applies only with --residual: a pure-RL "
                         "action is the force itself (settings recorded before 0.2.0 hold an unused 0.3 there: drop "
                         "the key or set it to null)")
    if cfg["out"] is None:
        raise SystemExit("--out is required (the policy file to write)")
    if cfg["checkpoint_every"] is not None and cfg["checkpoint_every"] <= 0:
        raise SystemExit("--checkpoint-every must be positive")
    _check_settings(cfg)
    if cfg["algo"] == "sac" and not cfg["centralised"] and cfg["n_fleets"] > 16:
        print(f"note: SAC with {cfg['n_fleets']} fleets is slow; consider --n-fleets 4", file=sys.stderr)
    return cfg


def env_kwargs_for(cfg: dict, training: bool) -> dict:
    """JSON kwargs of the env (for gym.make and FleetVecEnv); training=True adds the training duration."""
    kw = {"scenario": cfg["scenario"], "dt": cfg["dt"], "control_dt": cfg["control_dt"]}
    if cfg["scenario"] == "random":
        kw["n_vessels"] = 5 if cfg["n_vessels"] is None else int(cfg["n_vessels"])
    if cfg["actuator_limits"] is not None:
        kw["actuator_limits"] = cfg["actuator_limits"]
    if cfg["sensor_noise"] is not None:
        kw["sensor_noise"] = list(cfg["sensor_noise"])
    if cfg["residual"]:
        kw["residual_scale"] = TRAIN_RESIDUAL_SCALE if cfg["residual_scale"] is None else cfg["residual_scale"]
    # the gains-mode keywords as given (JSON), with or without --residual: the env config validates them and
    # refuses them outside residual_mode="gains", so a flag is never silently dropped
    if cfg["residual_mode"] != "force":
        kw["residual_mode"] = cfg["residual_mode"]
    for key in ("gain_filter", "gain_range", "still_gains"):
        if cfg[key] is not None and cfg[key] != 0:
            kw[key] = cfg[key]
    if cfg["control_params"]:
        kw["control_params"] = dict(cfg["control_params"])
    over = {}
    if cfg.get("margins") is not None:  # (absent from settings recorded before it existed)
        over["radii"] = margin_radii(cfg["margins"])
    if training and cfg["train_duration"] is not None:
        over["duration"] = float(cfg["train_duration"])
    if over:
        kw["scenario_overrides"] = over
    if training and cfg["reward_weights"]:
        kw["reward_weights"] = dict(cfg["reward_weights"])
    return kw


def env_id_for(cfg) -> str:
    if cfg["residual"]:
        return "ASVFormationGainScheduled-v0" if cfg["residual_mode"] == "gains" else "ASVFormationResidual-v0"
    return "ASVFormation-v0"


def prefix_obs(venv, dim: int):
    """venv with each observation cut to its first `dim` entries (drops the appended "links" block)."""
    from stable_baselines3.common.vec_env import VecEnvWrapper
    from gymnasium import spaces

    class PrefixObs(VecEnvWrapper):
        def __init__(self, v):
            box = v.observation_space
            super().__init__(v, observation_space=spaces.Box(box.low[:dim], box.high[:dim], dtype=box.dtype))

        def reset(self):
            return self.venv.reset()[:, :dim]

        def step_wait(self):
            obs, rew, done, infos = self.venv.step_wait()
            for info in infos:  # SB3 bootstraps from the terminal observation: cut it too
                if "terminal_observation" in info:
                    info["terminal_observation"] = info["terminal_observation"][:dim]
            return obs[:, :dim], rew, done, infos

    return PrefixObs(venv)


def actuator_mix(cfg) -> list:
    """[(actuators or None for the env's, fleets), ...] of `--actuator-mix`, the env's own first; SystemExit if bad."""
    mix = cfg.get("actuator_mix")
    if mix is None:
        return [(None, cfg["n_fleets"])]
    if cfg["centralised"]:
        raise SystemExit("--actuator-mix needs parameter sharing (FleetVecEnv), not --centralised")
    if not isinstance(mix, dict) or not mix:
        raise SystemExit(f"--actuator-mix must be a JSON object {{actuators: fleets}}, got {mix!r}")
    for name, k in mix.items():
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise SystemExit(f"--actuator-mix: the fleets of {name!r} must be a whole number >= 1, got {k!r}")
    rest = cfg["n_fleets"] - sum(mix.values())
    if rest < 1:
        raise SystemExit(f"--actuator-mix takes {sum(mix.values())} of the {cfg['n_fleets']} fleets (--n-fleets): "
                         "leave at least one to the env's actuators")
    return [(None, rest), *mix.items()]


def fleet_vec_env(cfg, kw, **extra):
    """FleetVecEnv of cfg's fleets; with --actuator-mix one per actuator layer, stacked (`ConcatVecEnv`), fleet b
    of the whole drawing its scenarios and initial states from seed + b as in one FleetVecEnv (each part has its
    own step generator for noise, random forces and packet loss)."""
    from asv_envs.vec_env import FleetVecEnv

    parts, offset = [], 0
    for actuators, n in actuator_mix(cfg):
        pkw = dict(kw) if actuators is None else {**kw, "actuators": actuators}
        parts.append(FleetVecEnv(n_fleets=n, residual=cfg["residual"], seed=cfg["seed"] + offset, stagger=True,
                                 **extra, **pkw))
        offset += n
    if len(parts) == 1:
        return parts[0]
    from mixed_vec_env import ConcatVecEnv

    return ConcatVecEnv(parts)


def make_training_env(cfg):
    """(VecEnv possibly wrapped in VecNormalize, the unwrapped env)."""
    actuator_mix(cfg)  # validated first: a mix the chosen env cannot build is an error, not silently dropped
    if cfg.get("kind_weights") and (cfg["distribution"] != "suite" or cfg["centralised"]):
        raise SystemExit("--kind-weights weighs the kinds of --distribution suite (parameter sharing only)")
    kw = env_kwargs_for(cfg, training=True)
    if cfg["centralised"]:
        import asv_envs  # noqa: F401
        from stable_baselines3.common.env_util import make_vec_env

        from asv_envs.adapters.sb3_vec_env import control_params_from

        if "control_params" in kw:
            kw["control_params"] = control_params_from(kw["control_params"])
        if "reward_weights" in kw:
            from asv_envs.sim.fleet_sim import RewardWeights

            kw["reward_weights"] = RewardWeights(**kw["reward_weights"])
        venv = make_vec_env(env_id_for(cfg), n_envs=cfg["n_fleets"], seed=cfg["seed"], env_kwargs=kw)
    else:
        if cfg["distribution"] == "suite":  # every reset draws a case kind; links on for the comm and fault kinds
            from distribution import LINKS_COMM, N_VESSELS, SuiteDistribution, weighted_kinds

            from asv_envs.task.observation import observation_size

            if cfg["scenario"] == "random" or (cfg["n_vessels"] not in (None, N_VESSELS)):
                raise SystemExit(f"--distribution suite draws fleets of {N_VESSELS}; use a peng2020 --scenario")
            from asv_envs.task.scenario import margin_radii as radii

            kw.update(comm=LINKS_COMM, scenario_overrides=None)  # the draws carry --margins' radii themselves
            kw = {k: v for k, v in kw.items() if v is not None}
            dist = SuiteDistribution(weighted_kinds(cfg["kind_weights"]),
                                     radii=None if cfg.get("margins") is None else radii(cfg["margins"]))
            venv = fleet_vec_env(cfg, kw, scenario_fn=dist)
            base = venv
            venv = prefix_obs(venv, observation_size(base.sim.max_vessels, base.sim.max_obstacles, cfg["residual"],
                                                     gains=cfg["residual"] and cfg["residual_mode"] == "gains"))
        else:
            venv = fleet_vec_env(cfg, kw)
            base = venv
    if cfg["centralised"]:
        base = venv
    if cfg["normalize"]:
        from stable_baselines3.common.vec_env import VecNormalize

        venv = VecNormalize(venv, norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=cfg["gamma"])
    return venv, base


def make_model(cfg, venv):
    import torch

    if cfg["algo"] == "ppo":
        from stable_baselines3 import PPO

        n_envs = venv.num_envs
        batch = min(cfg["batch_size"], cfg["n_steps"] * n_envs)
        return PPO("MlpPolicy", venv, learning_rate=cfg["learning_rate"], n_steps=cfg["n_steps"], batch_size=batch,
                   n_epochs=cfg["n_epochs"], gamma=cfg["gamma"], gae_lambda=cfg["gae_lambda"],
                   clip_range=cfg["clip_range"], ent_coef=cfg["ent_coef"], seed=cfg["seed"], device="cpu", verbose=0,
                   policy_kwargs={"net_arch": dict(pi=list(cfg["net_arch"]), vf=list(cfg["net_arch"])),
                                  "log_std_init": cfg["log_std_init"], "activation_fn": torch.nn.Tanh})
    from stable_baselines3 import SAC

    return SAC("MlpPolicy", venv, learning_rate=cfg["learning_rate"], buffer_size=cfg["buffer_size"],
               learning_starts=cfg["learning_starts"], batch_size=min(cfg["batch_size"], 1024), gamma=cfg["gamma"],
               train_freq=1, gradient_steps=1, seed=cfg["seed"], device="cpu", verbose=0,
               policy_kwargs={"net_arch": list(cfg["net_arch"])})


def checkpoint_path(cfg, steps: int) -> pathlib.Path:
    out = pathlib.Path(cfg["out"])
    d = cfg["checkpoint_dir"]
    d = pathlib.Path(d) if d is not None else out.with_name(out.stem + "_checkpoints")
    return d / f"{out.stem}_step{int(steps):09d}.zip"


def checkpoint_callback(cfg, save):
    """Calls save(path) every cfg["checkpoint_every"] vessel steps.

    PPO: at the start of a rollout, i.e. right after the policy update of the previous one, so a
    checkpoint at N steps is the model a run with --total-timesteps N would have saved as final.
    SAC (no rollouts of its own length): at the first step at or after each multiple.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    every = int(cfg["checkpoint_every"])

    class Checkpoint(BaseCallback):
        def __init__(self):
            super().__init__()
            self.next = every

        def _maybe_save(self):
            if self.num_timesteps >= self.next:
                save(checkpoint_path(cfg, self.num_timesteps))
                while self.next <= self.num_timesteps:
                    self.next += every

        def _on_rollout_start(self):
            if cfg["algo"] == "ppo":
                self._maybe_save()

        def _on_step(self):
            if cfg["algo"] != "ppo":
                self._maybe_save()
            return True

    return Checkpoint()


def progress_callback(cfg, base_env):
    """tqdm bar over timesteps and one summary line every log_interval rollouts (no TensorBoard)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Progress(BaseCallback):
        def __init__(self):
            super().__init__()
            self.bar = None
            self.rollouts = 0
            self.ep_fe = []
            self.err_sum = 0.0
            self.err_n = 0
            self.t0 = time.time()

        def _on_training_start(self):
            if not cfg["quiet"]:
                from tqdm import tqdm

                self.bar = tqdm(total=actual_total(cfg, self.training_env.num_envs), unit="step", unit_scale=True,
                                smoothing=0.05, dynamic_ncols=True, file=sys.stderr)

        def _on_step(self):
            if self.bar is not None:
                self.bar.update(self.training_env.num_envs)
            infos = self.locals.get("infos", ())
            dones = self.locals.get("dones")
            if dones is not None and np.any(dones):
                for k in np.flatnonzero(dones):
                    st = infos[k].get("episode_stats")
                    if st is not None and not math.isnan(st["formation_error_rms_after_20s"]):
                        self.ep_fe.append(st["formation_error_rms_after_20s"])
            if cfg["centralised"]:  # Gymnasium infos carry the per-vessel errors
                for info in infos:
                    if "formation_error" in info:
                        self.err_sum += float(np.mean(info["formation_error"]))
                        self.err_n += 1
            return True

        def _on_rollout_end(self):
            self.rollouts += 1
            if cfg["quiet"] or self.rollouts % cfg["log_interval"]:
                return
            if hasattr(base_env, "pop_step_stats"):
                st = base_env.pop_step_stats()
                fe, rew = st["formation_error"], st["reward"]
            else:
                fe, rew = self.err_sum / max(self.err_n, 1), float("nan")
                self.err_sum, self.err_n = 0.0, 0
            buf = self.model.ep_info_buffer
            ep_r = np.mean([e["r"] for e in buf]) if buf else float("nan")
            ep_fe = np.mean(self.ep_fe[-200:]) if self.ep_fe else float("nan")
            msg = (f"[{time.time() - self.t0:7.1f} s] steps {self.num_timesteps:>10,d}  step reward {rew:8.4f}  "
                   f"formation error {fe:6.3f} m  episodes: return {ep_r:9.2f}, error RMS after 20 s {ep_fe:6.3f} m")
            (self.bar.write if self.bar is not None else print)(msg)

        def _on_training_end(self):
            if self.bar is not None:
                self.bar.close()

    return Progress()


def choose_numba_layer(layer: str) -> str:
    """Use numba threading layer `layer` in this process unless NUMBA_THREADING_LAYER chose one or a
    parallel kernel already ran; returns the layer that will run.

    The package prefers OpenMP where it loads (`asv_envs.sim.step`); in a training process OpenMP made the
    env step 1.7x and the whole PPO run 1.4x faster, measured over 2 M vessel steps
    (`scripts/threading_layers.py`), with `FleetSim.step` restoring torch's thread count after each
    OpenMP launch.
    """
    import numba

    from asv_envs.sim.step import fixed_threading_layer  # (importing it sets the package's default first)

    if layer not in ("omp", "workqueue"):
        raise SystemExit(f"--numba-layer must be omp or workqueue, got {layer!r}")
    fixed = fixed_threading_layer()
    if fixed is not None:
        return fixed
    if layer == "omp":
        try:  # a named layer does not fall back: without an OpenMP runtime keep workqueue
            from numba.np.ufunc import omppool  # noqa: F401
        except ImportError as err:
            print(f"numba's OpenMP layer is not available ({err}); using workqueue", flush=True)
            layer = "workqueue"
    numba.config.THREADING_LAYER = layer
    return layer


def train(cfg: dict, command: str | None = None) -> dict:
    """Train with the merged settings and write cfg["out"]; returns the saved metadata.

    With cfg["checkpoint_every"], also writes checkpoints (same format, see `checkpoint_callback`).
    """
    import torch

    torch.set_num_threads(1)
    import stable_baselines3

    from asv_envs.rl import save_policy

    t0 = time.time()
    venv, base = make_training_env(cfg)
    model = make_model(cfg, venv)
    settings = {k: (str(v) if isinstance(v, pathlib.Path) else v) for k, v in cfg.items()}

    def save(path, wall, **extra):
        obs_rms = venv.obs_rms if cfg["normalize"] else None
        return save_policy(
            path, model, env_id=env_id_for(cfg), env_kwargs=env_kwargs_for(cfg, training=False), obs_rms=obs_rms,
            clip_obs=10.0, epsilon=1e-8,
            train_env_kwargs=env_kwargs_for(cfg, training=True),
            parameter_sharing=not cfg["centralised"],
            command=command,
            seed=cfg["seed"],
            total_timesteps=int(model.num_timesteps),
            wall_time_s=round(wall, 1),
            settings=settings,
            versions={"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
                      "numpy": np.__version__},
            **extra,
        )

    callbacks = [progress_callback(cfg, base)]
    if cfg["checkpoint_every"]:
        from stable_baselines3.common.callbacks import CallbackList

        def save_checkpoint(path):
            save(path, time.time() - t0, checkpoint=True)
            if not cfg["quiet"]:
                print(f"checkpoint {path} ({model.num_timesteps:,} steps)", file=sys.stderr)

        callbacks.append(checkpoint_callback(cfg, save_checkpoint))
        callbacks = CallbackList(callbacks)
    else:
        callbacks = callbacks[0]
    total = actual_total(cfg, venv.num_envs)
    if total != cfg["total_timesteps"] and not cfg["quiet"]:
        print(f"PPO collects whole rollouts of {cfg['n_steps']} x {venv.num_envs} vessel steps: "
              f"--total-timesteps {cfg['total_timesteps']:,} trains {total:,} steps", file=sys.stderr)
    model.learn(total_timesteps=cfg["total_timesteps"], callback=callbacks)
    wall = time.time() - t0
    meta = save(cfg["out"], wall)
    if cfg["checkpoint_every"]:  # the final model is the last checkpoint too
        final = checkpoint_path(cfg, model.num_timesteps)
        if not final.exists():
            save(final, wall, checkpoint=True)
    venv.close()
    size = os.path.getsize(cfg["out"])
    print(f"wrote {cfg['out']} ({size / 1024:.0f} kB): {meta['algo']} on {meta['env_id']} {json.dumps(meta['env_kwargs'])}, "
          f"{meta['total_timesteps']:,} steps in {wall:.0f} s")
    return meta


def command_line(script: str, argv) -> str:
    return "python " + " ".join(shlex.quote(x) for x in [script, *argv])


def main(argv=None, preset=None, description=None, script="training/train.py", own_process=False):
    """The CLI. own_process: this process is the training run (the script's entry point), so it may
    choose numba's threading layer (`--numba-layer`); a caller in its own process (a test) keeps its layer."""
    argv = sys.argv[1:] if argv is None else list(argv)
    cfg = resolve(argv, preset, description)
    if own_process:
        layer = choose_numba_layer(cfg["numba_layer"])
        if not cfg["quiet"]:
            print(f"numba threading layer: {layer}", flush=True)
    train(cfg, command=command_line(script, argv))
    return 0


if __name__ == "__main__":
    sys.exit(main(own_process=True))
