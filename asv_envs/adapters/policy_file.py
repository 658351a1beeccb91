"""Trained policies: one self-contained file, loaded without torch or the training scripts.

A policy file is a zip archive with

- ``metadata.json``: env_id, env_kwargs (JSON; ``gym.make(env_id, **env_kwargs)``
  rebuilds the env the policy is meant for), algo, the training command, seed,
  timesteps, wall time, package version, the observation normalisation and the
  actor's layer layout;
- ``actor.npz``: the deterministic actor as plain arrays (``W0, b0, W1, b1, ...``,
  ``log_std`` for PPO) and the observation normaliser (``obs_mean``, ``obs_var``);
- ``sb3_model.zip``: the full Stable-Baselines3 model (for further training or
  inspection with ``Policy.sb3_model()``, which needs SB3).

`load_policy` only needs numpy: the actor is evaluated with numpy.

Observation conventions of `Policy.predict` (D = the policy's input size):

- ``(D,)`` -> ``(A,)``; ``(M, D)`` -> ``(M, A)`` (a batch);
- a 1-D observation of length ``k * D`` (k > 1), e.g. the joint observation of
  ``ASVFormationEnv`` for a policy trained per vessel (parameter sharing), is split
  into k per-vessel observations -> ``(k * A,)``, vessel-major as the joint action;
  ``(M, k * D)`` -> ``(M, k * A)`` likewise.

Example:
    >>> p = load_policy("baselines/models/residual_ppo_peng2020-saturated_noise.zip")
    >>> env = gym.make(p.env_id, **p.env_kwargs)
    >>> obs, info = env.reset(seed=1000)
    >>> obs, r, term, trunc, info = env.step(p.predict(obs))
"""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np

FORMAT_VERSION = 1
_ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0), "identity": lambda x: x}


def _env_objects(env_kwargs: dict) -> dict:
    """env_kwargs for gym.make: a JSON dict of control_params becomes a ControlParams.

    (The envs take control_params only as a ControlParams object.)
    """
    kw = dict(env_kwargs)
    if isinstance(kw.get("control_params"), dict):
        from ..control.law import ControlParams

        kw["control_params"] = ControlParams(**{k: tuple(v) if isinstance(v, list) else v
                                                for k, v in kw["control_params"].items()})
    return kw


class Policy:
    """A loaded policy (see the module docstring for the observation conventions).

    Attributes:
        env_id: Gymnasium id of the env it acts in.
        env_kwargs: keyword arguments for ``gym.make(env_id, **env_kwargs)``: JSON types,
            except that a stored control_params dict is turned into a ControlParams
            (``metadata["env_kwargs"]`` keeps the JSON form).
        metadata: the full metadata dict of the file.
        obs_dim: input size D; act_dim: output size A (3 for a per-vessel policy).
    """

    def __init__(self, metadata: dict, arrays: dict, sb3_bytes: bytes | None = None):
        self.metadata = metadata
        self.env_id = metadata["env_id"]
        self.env_kwargs = _env_objects(metadata["env_kwargs"])
        self.algo = metadata.get("algo")
        actor = metadata["actor"]
        self._acts = [_ACTIVATIONS[a] for a in actor["activations"]]
        self._layers = [(arrays[f"W{k}"].astype(np.float64), arrays[f"b{k}"].astype(np.float64))
                        for k in range(len(actor["activations"]))]
        self._squash = bool(actor.get("squash", False))
        self._log_std = arrays["log_std"].astype(np.float64) if "log_std" in arrays else None
        self.obs_dim = int(self._layers[0][0].shape[1])
        self.act_dim = int(self._layers[-1][0].shape[0])
        norm = metadata.get("obs_norm")
        if norm:
            self._obs_mean = arrays["obs_mean"].astype(np.float64)
            self._obs_std = np.sqrt(arrays["obs_var"].astype(np.float64) + float(norm["epsilon"]))
            self._obs_clip = float(norm["clip_obs"])
        else:
            self._obs_mean = None
        self._sb3_bytes = sb3_bytes
        self._rng = np.random.default_rng()

    def __repr__(self):
        return (f"Policy({self.algo}, {self.env_id}, obs_dim={self.obs_dim}, act_dim={self.act_dim}, "
                f"trained {self.metadata.get('total_timesteps')} steps)")

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        """Apply the saved observation normalisation (identity if none was used)."""
        if self._obs_mean is None:
            return obs
        return np.clip((obs - self._obs_mean) / self._obs_std, -self._obs_clip, self._obs_clip)

    def _forward(self, x: np.ndarray, deterministic: bool) -> np.ndarray:
        x = self.normalize_obs(x)
        for (W, b), act in zip(self._layers, self._acts):
            x = act(x @ W.T + b)
        if not deterministic:
            if self._log_std is None:
                raise ValueError("this policy file has no log_std; use deterministic=True")
            x = x + np.exp(self._log_std) * self._rng.standard_normal(x.shape)
        if self._squash:
            x = np.tanh(x)
        return np.clip(x, -1.0, 1.0)

    def predict(self, obs, deterministic: bool = True) -> np.ndarray:
        """Actions for observations (shapes in the module docstring); float32.

        Args:
            obs: (D,), (M, D), (k*D,) joint or (M, k*D) joint observations.
            deterministic: the mean action (True) or a sample of the Gaussian (PPO only).
        Returns:
            actions in [-1, 1], float32.
        """
        x = np.asarray(obs, dtype=np.float64)
        D = self.obs_dim
        if x.ndim == 0 or x.ndim > 2 or x.shape[-1] % D != 0 or x.shape[-1] == 0:
            raise ValueError(f"observation must have shape ({D},), (M, {D}) or a multiple of {D} in its last "
                             f"axis (joint observation), got {x.shape}")
        k = x.shape[-1] // D
        lead = x.shape[:-1]
        a = self._forward(x.reshape(-1, D), deterministic)
        return a.reshape(*lead, k * self.act_dim).astype(np.float32)

    __call__ = predict

    def make_env(self, **overrides):
        """``gym.make(self.env_id, **self.env_kwargs, **overrides)``."""
        import gymnasium as gym

        import asv_envs  # noqa: F401  (registers the ids)

        return gym.make(self.env_id, **{**self.env_kwargs, **overrides})

    def sb3_model(self, env=None):
        """The stored Stable-Baselines3 model (needs SB3 and torch)."""
        if self._sb3_bytes is None:
            raise ValueError("this policy file holds no SB3 model")
        import stable_baselines3

        cls = getattr(stable_baselines3, self.algo.upper())
        return cls.load(io.BytesIO(self._sb3_bytes), env=env, device="cpu")


def load_policy(path) -> Policy:
    """Load a policy file written by `save_policy` (numpy only)."""
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        if "metadata.json" not in names or "actor.npz" not in names:
            raise ValueError(f"{path} is not an asv_envs policy file (needs metadata.json and actor.npz)")
        metadata = json.loads(z.read("metadata.json"))
        with np.load(io.BytesIO(z.read("actor.npz"))) as f:
            arrays = {k: f[k] for k in f.files}
        sb3 = z.read("sb3_model.zip") if "sb3_model.zip" in names else None
    if metadata.get("format_version", 0) > FORMAT_VERSION:
        raise ValueError(f"{path} has format version {metadata['format_version']}; this asv_envs reads <= {FORMAT_VERSION}")
    return Policy(metadata, arrays, sb3)


# ----------------------------------------------------------------------------- saving (needs SB3)


def _linear_stack(modules):
    """(weights, biases, activation names) of a torch Linear/activation sequence."""
    import torch.nn as nn

    Ws, bs, acts = [], [], []
    for m in modules:
        if isinstance(m, nn.Linear):
            Ws.append(m.weight.detach().cpu().numpy().copy())
            bs.append(m.bias.detach().cpu().numpy().copy())
            acts.append("identity")
        elif isinstance(m, nn.Tanh):
            acts[-1] = "tanh"
        elif isinstance(m, nn.ReLU):
            acts[-1] = "relu"
        elif isinstance(m, (nn.Flatten, nn.Identity)):
            continue
        else:
            raise ValueError(f"unsupported layer {type(m).__name__} in the actor")
    return Ws, bs, acts


def actor_arrays(model) -> tuple[dict, dict]:
    """Numpy actor of an SB3 PPO or SAC model: (arrays, layout metadata)."""
    from stable_baselines3 import PPO, SAC

    pol = model.policy
    if isinstance(model, PPO):
        if getattr(pol, "use_sde", False):
            raise ValueError("gSDE policies are not supported")
        mods = list(pol.mlp_extractor.policy_net) + [pol.action_net]
        Ws, bs, acts = _linear_stack(mods)
        extra = {"log_std": pol.log_std.detach().cpu().numpy().copy()}
        squash = False
    elif isinstance(model, SAC):
        mods = list(pol.actor.latent_pi) + [pol.actor.mu]
        Ws, bs, acts = _linear_stack(mods)
        extra = {}
        squash = True
    else:
        raise ValueError(f"unsupported algorithm {type(model).__name__}; PPO or SAC")
    arrays = {**{f"W{k}": W for k, W in enumerate(Ws)}, **{f"b{k}": b for k, b in enumerate(bs)}, **extra}
    return arrays, {"activations": acts, "squash": squash}


def save_policy(path, model, env_id: str, env_kwargs: dict, obs_rms=None, clip_obs: float = 10.0,
                epsilon: float = 1e-8, **metadata) -> dict:
    """Write a policy file.

    Args:
        path: output .zip path.
        model: SB3 PPO or SAC model.
        env_id, env_kwargs: how to rebuild the env (env_kwargs must be JSON-serialisable).
        obs_rms: VecNormalize's RunningMeanStd of observations, or None.
        clip_obs, epsilon: VecNormalize's observation clip and epsilon.
        metadata: further JSON entries (command, seed, total_timesteps, wall_time_s, ...).
    Returns:
        the metadata dict written.
    """
    import pathlib

    from .. import __version__

    arrays, layout = actor_arrays(model)
    meta = {
        "format_version": FORMAT_VERSION,
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "algo": type(model).__name__.lower(),
        "package_version": __version__,
        "actor": layout,
        "obs_norm": None,
        **metadata,
    }
    if obs_rms is not None:
        arrays["obs_mean"] = np.asarray(obs_rms.mean, dtype=np.float64)
        arrays["obs_var"] = np.asarray(obs_rms.var, dtype=np.float64)
        meta["obs_norm"] = {"clip_obs": float(clip_obs), "epsilon": float(epsilon), "count": float(obs_rms.count)}
    text = json.dumps(meta, indent=2)  # raises TypeError if anything is not JSON-serialisable
    npz = io.BytesIO()
    np.savez(npz, **arrays)
    sb3 = io.BytesIO()
    model.save(sb3)
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("metadata.json", text)
        z.writestr("actor.npz", npz.getvalue())
        z.writestr("sb3_model.zip", sb3.getvalue())
    return meta
