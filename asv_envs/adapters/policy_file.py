"""Trained policies: one self-contained file, loaded without torch or the training scripts.

A policy file (format version 2) is a zip archive that is at the same time

- a Stable-Baselines3 model archive: ``data``, ``policy.pth``,
  ``policy.optimizer.pth``, ``pytorch_variables.pth``, ``_stable_baselines3_version``
  and ``system_info.txt``, exactly as ``model.save`` writes them, so
  ``stable_baselines3.PPO.load(path)`` works on it (SB3 ignores the other members);
- an asv_envs policy: ``metadata.json`` (env_id, env_kwargs as JSON --
  ``gym.make(env_id, **env_kwargs)`` rebuilds the env the policy is meant for --, algo,
  the training command, seed, timesteps, wall time, package version, the observation
  normalisation constants ``obs_norm = {clip_obs, epsilon, count}`` and the actor's
  layer layout) and ``actor.npz``: the deterministic actor as plain float arrays
  (``W0, b0, W1, b1, ...``, ``log_std`` for PPO) and the observation normaliser's
  statistics (``obs_mean``, ``obs_var``: SB3 VecNormalize's ``obs_rms``).

Format version 1 (the first release) nested the SB3 archive as a member
``sb3_model.zip`` instead; `load_policy` still reads it
(``training/repack_policies.py`` converts it).

What loading trusts. `load_policy` only needs numpy and never executes anything
from the file: it reads only ``metadata.json`` and ``actor.npz`` (sizes and
compression ratios are checked against the zip headers before a byte is
decompressed; arrays are parsed with ``allow_pickle=False`` and validated: float,
finite, 2-D weights chaining from the input size to the action size, variances >= 0
of the input size); ``env_id`` must be an id this package registers (entry point in
``asv_envs``), so ``make_env`` never imports a module named by the file. Any
defect raises `PolicyFileError` (a ValueError). The SB3 members are never read by
it: they hold pickles (SB3's ``data`` entries are cloudpickled, which runs code on
load), so `Policy.sb3_model` and ``PPO.load`` are for files you trust, and
`Policy.sb3_model` insists on ``trust=True``.

Observation conventions of `Policy.predict` (D = the policy's input size):

- ``(D,)`` -> ``(A,)``; ``(M, D)`` -> ``(M, A)`` (a batch);
- a 1-D observation of length ``k * D`` (k > 1), e.g. the joint observation of
  ``ASVFormationEnv`` for a policy trained per vessel (parameter sharing), is split
  into k per-vessel observations -> ``(k * A,)``, vessel-major as the joint action;
  ``(M, k * D)`` -> ``(M, k * A)`` likewise.

(SB3's ``model.predict`` knows nothing of this: the model's observation space is
one vessel's ``(D,)``, so reshape the joint observation to ``(N, D)``, normalise it
with ``obs_mean``/``obs_var`` -- or `Policy.vec_normalize` -- and flatten the
``(N, 3)`` actions.)

Example:
    >>> p = load_policy("baselines/models/residual_ppo_peng2020-saturated_noise.zip")
    >>> env = p.make_env()                       # gym.make(p.env_id, **p.env_kwargs)
    >>> obs, info = env.reset(seed=1000)
    >>> obs, r, term, trunc, info = env.step(p.predict(obs))
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import pathlib
import re
import stat
import zipfile
import zlib

import numpy as np

from .. import _validate as V

FORMAT_VERSION = 2
"""Version written by `save_policy`; `load_policy` reads versions 0 (unversioned), 1 and 2."""

_ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0), "identity": lambda x: x}
SB3_ALGOS = ("ppo", "sac")  # algos whose files may hold an SB3 model (Policy.sb3_model)
# numpy-only exports of other trainers (training/train_benchmarl.py; no SB3 members)
ALGOS = (*SB3_ALGOS, "benchmarl-mappo", "benchmarl-ippo", "benchmarl-masac")

# Limits checked on the zip headers before any member is decompressed.
MAX_MEMBERS = 64  # entries of the outer archive (an SB3 archive has 6)
MAX_METADATA_BYTES = 1 << 20  # metadata.json, uncompressed (the shipped ones are ~2 KB)
MAX_ACTOR_BYTES = 64 << 20  # actor.npz, uncompressed (the shipped ones are ~47 KB)
MAX_RATIO = 100.0  # uncompressed / compressed size of a member above RATIO_FLOOR bytes
RATIO_FLOOR = 1 << 16  # small members may compress well (a zero actor, JSON)
MAX_LAYERS = 32

SB3_MEMBERS = ("data", "policy.pth", "pytorch_variables.pth", "_stable_baselines3_version", "system_info.txt")
OWN_MEMBERS = ("metadata.json", "actor.npz")


def merged_kwargs(own: dict, overrides: dict) -> dict:
    """``{**own, **overrides}``, but a ``scenario_overrides`` dict in both is merged (the overrides' keys win), and
    an overriding None or {} keeps `own`'s; anything else given there is passed on for the env to check."""
    kw = {**own, **overrides}
    if "scenario_overrides" in overrides:
        mine, given = own.get("scenario_overrides"), overrides["scenario_overrides"]
        if isinstance(mine, dict) and (given is None or isinstance(given, dict)):
            kw["scenario_overrides"] = {**mine, **(given or {})} or None
    return kw


class PolicyFileError(ValueError):
    """A policy file that cannot be loaded: not a zip, a member missing, too large or too
    compressed, malformed JSON/UTF-8, an unknown env_id/algo/activation, or malformed arrays
    (wrong rank or shape, non-float, non-finite, negative variance). The message names the
    file and the defect."""


def registered_env_ids() -> frozenset[str]:
    """Gymnasium ids whose entry point lies inside this package (registered in asv_envs/__init__.py).

    These are the only env_id values a policy file may carry: ``gym.make`` of such an id
    imports nothing the file names (an id like ``"module:Env-v0"`` would import ``module``).
    """
    from gymnasium.envs.registration import registry

    out = set()
    for env_id, spec in registry.items():
        ep = spec.entry_point
        mod = ep.split(":", 1)[0] if isinstance(ep, str) else getattr(ep, "__module__", "") or ""
        if (mod == "asv_envs" or mod.startswith("asv_envs.")) and ":" not in env_id:
            out.add(env_id)
    return frozenset(out)


def _env_objects(env_kwargs: dict) -> dict:
    """env_kwargs for gym.make: a JSON dict of control_params becomes a ControlParams."""
    kw = dict(env_kwargs)
    if isinstance(kw.get("control_params"), dict):
        from ..control.params import ControlParams

        kw["control_params"] = ControlParams(**{k: tuple(v) if isinstance(v, list) else v
                                                for k, v in kw["control_params"].items()})
    return kw


MAX_FILE_VESSELS = 1024  # a scenario recorded in a policy file: its checks hold (N, N) and (N, K) arrays
MAX_FILE_OBSTACLES = 1024


def _check_scenario_size(kw: dict) -> None:
    """PolicyFileError if the scenario of a file's env keywords (a scenario dict, or scenario_overrides on a
    preset) names more vessels or obstacles than a file may (a small file could otherwise make its checks
    allocate gigabytes), before anything is built from it."""
    for key in ("scenario", "scenario_overrides"):
        sc = kw.get(key)
        if not isinstance(sc, dict):
            continue
        formation = sc.get("formation") if isinstance(sc.get("formation"), dict) else {}
        for what, value, cap in (("initial_eta", sc.get("initial_eta"), MAX_FILE_VESSELS),
                                 ("initial_nu", sc.get("initial_nu"), MAX_FILE_VESSELS),
                                 ("formation.offsets", formation.get("offsets"), MAX_FILE_VESSELS),
                                 ("obstacles", sc.get("obstacles"), MAX_FILE_OBSTACLES)):
            if isinstance(value, list) and len(value) > cap:
                raise PolicyFileError(f"metadata env_kwargs.{key}.{what} has {len(value)} entries; a policy file's "
                                      f"scenario may have at most {cap}")


def _check_env_kwargs(env_id: str, kw: dict) -> None:
    """The env keywords a policy file records, checked as its env would (EnvConfig) at load, not at make_env."""
    from gymnasium.envs.registration import registry

    from ..config import EnvConfig
    from ..control.params import ControlParams

    _check_scenario_size(kw)
    cp = kw.get("control_params")
    if cp is not None and not isinstance(cp, ControlParams):
        raise PolicyFileError(f"metadata env_kwargs.control_params must be an object of ControlParams fields, got {cp!r}")
    env_only = ("max_cycles",)  # keywords of the env classes that are not EnvConfig's (checked as FleetEpisodes does)
    try:
        if kw.get("max_cycles") is not None:
            V.integer("max_cycles", kw["max_cycles"], 1)
        EnvConfig.from_kwargs(**{k: v for k, v in {**(registry[env_id].kwargs or {}), **kw}.items() if k not in env_only})
    except Exception as err:  # noqa: BLE001  (any defect of a file is a PolicyFileError)
        raise PolicyFileError(f"metadata env_kwargs: {err}"[:500]) from err


def _real(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _check_metadata(meta) -> None:
    """Structure of metadata.json (raises PolicyFileError naming the entry)."""
    if not isinstance(meta, dict):
        raise PolicyFileError(f"metadata.json must hold a JSON object, got {type(meta).__name__}")
    v = meta.get("format_version", 0)
    if not isinstance(v, int) or isinstance(v, bool) or v < 0:
        raise PolicyFileError(f"metadata format_version must be a non-negative integer, got {v!r}")
    if v > FORMAT_VERSION:
        raise PolicyFileError(f"format version {v}; this asv_envs reads <= {FORMAT_VERSION} (upgrade asv_envs)")
    env_id = meta.get("env_id")
    ids = registered_env_ids()
    if not isinstance(env_id, str) or env_id not in ids:
        raise PolicyFileError(f"metadata env_id {env_id!r} is not an asv_envs env id (one of {sorted(ids)})")
    kw = meta.get("env_kwargs", {})
    if not isinstance(kw, dict) or not all(isinstance(k, str) for k in kw):
        raise PolicyFileError("metadata env_kwargs must be a JSON object")
    algo = meta.get("algo")
    if algo is not None and (not isinstance(algo, str) or algo not in ALGOS):
        raise PolicyFileError(f"metadata algo {algo!r} is not one of {ALGOS} (or null)")
    actor = meta.get("actor")
    if not isinstance(actor, dict):
        raise PolicyFileError("metadata actor (the layer layout) is missing or not an object")
    acts = actor.get("activations")
    if (not isinstance(acts, list) or not 1 <= len(acts) <= MAX_LAYERS
            or not all(isinstance(a, str) and a in _ACTIVATIONS for a in acts)):
        raise PolicyFileError(f"metadata actor.activations must be a list of 1..{MAX_LAYERS} of "
                              f"{sorted(_ACTIVATIONS)}, got {acts!r}"[:300])
    if not isinstance(actor.get("squash", False), bool):
        raise PolicyFileError("metadata actor.squash must be true or false")
    norm = meta.get("obs_norm")
    if norm is not None:
        if not isinstance(norm, dict):
            raise PolicyFileError("metadata obs_norm must be null or an object")
        clip, eps = norm.get("clip_obs"), norm.get("epsilon")
        if not _real(clip) or clip <= 0:
            raise PolicyFileError(f"metadata obs_norm.clip_obs must be a finite number > 0, got {clip!r}")
        if not _real(eps) or eps < 0:
            raise PolicyFileError(f"metadata obs_norm.epsilon must be a finite number >= 0, got {eps!r}")
        count = norm.get("count", 1.0)  # VecNormalize's sample count (absent in a hand-written file: 1)
        if not _real(count) or count < 0:
            raise PolicyFileError(f"metadata obs_norm.count must be a finite number >= 0, got {count!r}")


def _array_names(meta) -> set:
    L = len(meta["actor"]["activations"])
    names = {f"W{k}" for k in range(L)} | {f"b{k}" for k in range(L)} | {"log_std"}
    if meta.get("obs_norm") is not None:
        names |= {"obs_mean", "obs_var"}
    return names


def _check_arrays(meta, arrays: dict) -> None:
    """Shapes and values of the actor arrays (raises PolicyFileError naming the array)."""
    allowed = _array_names(meta)
    unknown = sorted(set(arrays) - allowed)
    if unknown:
        raise PolicyFileError(f"actor.npz holds unexpected arrays {unknown} (expected {sorted(allowed)})")
    required = allowed - {"log_std"}
    missing = sorted(required - set(arrays))
    if missing:
        raise PolicyFileError(f"actor.npz lacks arrays {missing}")
    for name, a in arrays.items():
        if not isinstance(a, np.ndarray) or a.dtype.kind != "f":
            raise PolicyFileError(f"array {name} must be a float array, got {getattr(a, 'dtype', type(a))}")
        if not np.all(np.isfinite(a)):
            raise PolicyFileError(f"array {name} has non-finite entries")
    n_in = None
    for k in range(len(meta["actor"]["activations"])):
        W, b = arrays[f"W{k}"], arrays[f"b{k}"]
        if W.ndim != 2 or 0 in W.shape:
            raise PolicyFileError(f"array W{k} must be a non-empty 2-D (out, in) matrix, got shape {W.shape}")
        if n_in is not None and W.shape[1] != n_in:
            raise PolicyFileError(f"array W{k} has shape {W.shape}: its input size must be {n_in} "
                                  f"(the rows of W{k - 1})")
        if b.shape != (W.shape[0],):
            raise PolicyFileError(f"array b{k} must have shape ({W.shape[0]},), got {b.shape}")
        n_in = W.shape[0]
    D, A = arrays["W0"].shape[1], n_in
    if "log_std" in arrays and arrays["log_std"].shape != (A,):
        raise PolicyFileError(f"array log_std must have shape ({A},), got {arrays['log_std'].shape}")
    if meta.get("obs_norm") is not None:
        for name in ("obs_mean", "obs_var"):
            if arrays[name].shape != (D,):
                raise PolicyFileError(f"array {name} must have shape ({D},) (the input size), got {arrays[name].shape}")
        if np.any(arrays["obs_var"] < 0):
            raise PolicyFileError("array obs_var has negative variances")
        if np.any(arrays["obs_var"] + float(meta["obs_norm"]["epsilon"]) <= 0):
            raise PolicyFileError("array obs_var + obs_norm.epsilon must be > 0 (a zero standard deviation)")


class Policy:
    """A loaded policy (see the module docstring for the observation conventions).

    Build one with `load_policy`; ``Policy(metadata, arrays)`` validates like it.

    Attributes:
        env_id: Gymnasium id of the env it acts in (one of `registered_env_ids`).
        env_kwargs: keyword arguments for ``gym.make(env_id, **env_kwargs)``: JSON types,
            except that a stored control_params dict is turned into a ControlParams
            (``metadata["env_kwargs"]`` keeps the JSON form).
        metadata: the full metadata dict of the file.
        format_version: the file's format version.
        obs_dim: input size D; act_dim: output size A (3 for a per-vessel policy).
        obs_mean, obs_var, clip_obs, epsilon: the observation normalisation (None if none),
            ``x = clip((obs - obs_mean) / sqrt(obs_var + epsilon), -clip_obs, clip_obs)``
            as SB3's VecNormalize.
    """

    def __init__(self, metadata: dict, arrays: dict, source=None, sb3_layout: str | None = None):
        _check_metadata(metadata)
        arrays = {k: np.array(v, dtype=np.float64) if isinstance(v, np.ndarray) and v.dtype.kind == "f" else v
                  for k, v in arrays.items()}
        _check_arrays(metadata, arrays)
        try:
            env_kwargs = _env_objects(metadata.get("env_kwargs", {}))
        except (TypeError, ValueError) as err:
            raise PolicyFileError(f"metadata env_kwargs.control_params: {err}") from err
        _check_env_kwargs(metadata["env_id"], env_kwargs)
        self.metadata = metadata
        self.format_version = int(metadata.get("format_version", 0))
        self.env_id = metadata["env_id"]
        self.env_kwargs = env_kwargs
        self.algo = metadata.get("algo")  # None: a hand-written actor without an SB3 model
        actor = metadata["actor"]
        self._acts = [_ACTIVATIONS[a] for a in actor["activations"]]
        self._layers = [(arrays[f"W{k}"], arrays[f"b{k}"]) for k in range(len(self._acts))]
        self._squash = bool(actor.get("squash", False))
        self._log_std = arrays.get("log_std")
        self.obs_dim = int(self._layers[0][0].shape[1])
        self.act_dim = int(self._layers[-1][0].shape[0])
        norm = metadata.get("obs_norm")
        if norm is not None:
            self.obs_mean, self.obs_var = arrays["obs_mean"], arrays["obs_var"]
            self.clip_obs, self.epsilon = float(norm["clip_obs"]), float(norm["epsilon"])
            self._obs_std = np.sqrt(self.obs_var + self.epsilon)
        else:
            self.obs_mean = self.obs_var = self.clip_obs = self.epsilon = None
        self._source = source
        self._sb3_layout = sb3_layout  # "top" (format 2), "nested" (format 1 sb3_model.zip) or None
        self._rng = np.random.default_rng()

    def __repr__(self):
        return (f"Policy({self.algo}, {self.env_id}, obs_dim={self.obs_dim}, act_dim={self.act_dim}, "
                f"trained {self.metadata.get('total_timesteps')} steps)")

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        """The saved observation normalisation, clip included (identity if none was used)."""
        if self.obs_mean is None:
            return obs
        return np.clip((obs - self.obs_mean) / self._obs_std, -self.clip_obs, self.clip_obs)

    def _forward(self, x: np.ndarray, deterministic: bool) -> np.ndarray:
        x = self.normalize_obs(x)
        for (W, b), act in zip(self._layers, self._acts):
            z = x @ W.T + b
            if not np.isfinite(z).all():  # before an activation or the clip could hide it
                raise ValueError("the policy's layers overflow for this observation: its actions would not be finite")
            x = act(z)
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
        x = numeric_observation(obs)
        D = self.obs_dim
        if x.ndim == 0 or x.ndim > 2 or x.shape[-1] % D != 0 or x.shape[-1] == 0:
            raise ValueError(f"observation must have shape ({D},), (M, {D}) or a multiple of {D} in its last "
                             f"axis (joint observation), got {x.shape}")
        k = x.shape[-1] // D
        lead = x.shape[:-1]
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is reported by name (_forward)
            a = self._forward(x.reshape(-1, D), deterministic)
        return a.reshape(*lead, k * self.act_dim).astype(np.float32)

    __call__ = predict

    def make_env(self, **overrides):
        """``gym.make(self.env_id, **self.env_kwargs, **overrides)``; a given ``scenario_overrides`` is merged into
        the file's (`merged_kwargs`: its keys win, None or {} keeps the file's), so a policy trained on narrowed
        radii (`train.py --margins`) keeps them unless the overrides name ``radii`` themselves. The file's
        scenario_overrides apply to any ``scenario`` given, as every env's do."""
        import gymnasium as gym

        if self.env_id not in registered_env_ids():  # checked at load; again in case it was reassigned
            raise ValueError(f"env_id {self.env_id!r} is not an asv_envs env id")
        return gym.make(self.env_id, **merged_kwargs(self.env_kwargs, overrides))

    def vec_normalize(self, venv):
        """SB3 ``VecNormalize(venv)`` with this policy's observation statistics, frozen (needs SB3).

        Built from the validated ``obs_mean``/``obs_var`` arrays (no pickle): ``training=False``,
        ``norm_reward=False``, the saved clip_obs and epsilon. `venv` must have per-vessel
        observations of size obs_dim (e.g. ``asv_envs.vec_env.FleetVecEnv``).
        """
        from stable_baselines3.common.vec_env import VecNormalize

        shape = getattr(venv.observation_space, "shape", None)
        if shape != (self.obs_dim,):
            raise ValueError(f"venv must have observations of shape ({self.obs_dim},) (one vessel), got {shape}")
        if self.obs_mean is None:
            return VecNormalize(venv, training=False, norm_obs=False, norm_reward=False)
        vn = VecNormalize(venv, training=False, norm_obs=True, norm_reward=False, clip_obs=self.clip_obs,
                          epsilon=self.epsilon)
        vn.obs_rms.mean = self.obs_mean.copy()
        vn.obs_rms.var = self.obs_var.copy()
        vn.obs_rms.count = float(self.metadata["obs_norm"].get("count", 1.0) or 1.0)
        return vn

    def sb3_model(self, env=None, *, trust: bool = False):
        """The stored Stable-Baselines3 model (needs SB3 and torch), for further training or inspection.

        SB3's loader unpickles parts of the file (cloudpickled ``data`` entries), which can run
        arbitrary code: pass ``trust=True`` only for a file from a source you trust.
        Without it this raises ValueError and reads nothing.
        """
        if trust is not True:
            raise ValueError("sb3_model() unpickles the file's SB3 part, which can execute code: "
                             "call sb3_model(trust=True) only for a policy file you trust")
        if self._sb3_layout is None or self._source is None or self.algo not in SB3_ALGOS:
            raise ValueError("this policy holds no SB3 model")
        import stable_baselines3

        cls = getattr(stable_baselines3, self.algo.upper())
        src = self._source
        if hasattr(src, "seek"):
            src.seek(0)
        if self._sb3_layout == "nested":
            with zipfile.ZipFile(src) as z:
                src = io.BytesIO(z.read("sb3_model.zip"))
        return cls.load(src, env=env, device="cpu")


def numeric_observation(obs) -> np.ndarray:
    """`obs` as float64; TypeError unless int or float (a bool, string or complex array is refused, not cast),
    ValueError with a NaN or an infinity."""
    x = np.asarray(obs)
    if x.dtype.kind not in "iuf":
        raise TypeError(f"observation must be numeric (int or float), got dtype {x.dtype}")
    x = x.astype(np.float64, copy=False)
    if not np.isfinite(x).all():
        raise ValueError("observation contains NaN or infinite values")
    return x


# ----------------------------------------------------------------------------- loading (numpy only)


def open_regular(path):
    """A binary file object of the regular file at `path` (str, bytes or os.PathLike), checked on the open
    descriptor: a FIFO or a device would block or never end. PolicyFileError otherwise; OSError if it cannot be
    opened."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))  # (a FIFO opens at once, not at a writer)
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise PolicyFileError("not a regular file")
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def _path_name(path) -> str | None:
    """The path as text, None for a file object; TypeError for anything else."""
    if isinstance(path, (str, bytes, os.PathLike)):
        return os.fsdecode(os.fspath(path))
    if all(callable(getattr(path, m, None)) for m in ("read", "seek", "tell")):
        return None
    raise TypeError(f"path must be a path (str, bytes, os.PathLike) or a seekable binary file object, "
                    f"got {type(path).__name__}")


def _read_member(z: zipfile.ZipFile, info: zipfile.ZipInfo, cap: int, what: str) -> bytes:
    """Bytes of one member after checking its header: not encrypted, stored/deflated, size <= cap, ratio."""
    if info.flag_bits & 0x1:
        raise PolicyFileError(f"{what} is encrypted")
    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
        raise PolicyFileError(f"{what} uses compression method {info.compress_type} (stored or deflated only)")
    if info.file_size > cap:
        raise PolicyFileError(f"{what} is {info.file_size} bytes uncompressed (at most {cap})")
    if info.file_size > RATIO_FLOOR and info.file_size > MAX_RATIO * max(info.compress_size, 1):
        raise PolicyFileError(f"{what} compresses {info.file_size / max(info.compress_size, 1):.0f}:1 "
                              f"(at most {MAX_RATIO:.0f}:1): a zip bomb?")
    with z.open(info) as f:  # zipfile stops decompressing at the header's file_size (and checks the CRC)
        data = f.read(info.file_size + 1)
    if len(data) != info.file_size:
        raise PolicyFileError(f"{what} is not {info.file_size} bytes as its header says")
    return data


def _members(z: zipfile.ZipFile, what: str) -> dict:
    infos = z.infolist()
    if len(infos) > MAX_MEMBERS:
        raise PolicyFileError(f"{what} has {len(infos)} members (at most {MAX_MEMBERS})")
    out = {}
    for i in infos:
        if i.filename in out:
            raise PolicyFileError(f"{what} has two members named {i.filename!r}")
        out[i.filename] = i
    return out


def _read_npy(raw: bytes, name: str) -> np.ndarray:
    """A float .npy array without pickles: header checked against the byte count before allocating."""
    fp = io.BytesIO(raw)
    version = np.lib.format.read_magic(fp)
    if version == (1, 0):
        shape, _, dtype = np.lib.format.read_array_header_1_0(fp)
    elif version == (2, 0):
        shape, _, dtype = np.lib.format.read_array_header_2_0(fp)
    else:
        raise PolicyFileError(f"array {name}: unsupported .npy version {version}")
    if dtype.hasobject or dtype.kind != "f" or dtype.itemsize not in (4, 8):
        raise PolicyFileError(f"array {name} must be float32 or float64, got dtype {dtype}")
    if any(not isinstance(n, int) or n < 0 for n in shape):
        raise PolicyFileError(f"array {name} has an invalid shape {shape}")
    if math.prod(shape) * dtype.itemsize != len(raw) - fp.tell():
        raise PolicyFileError(f"array {name}: shape {shape} does not match its {len(raw) - fp.tell()} data bytes")
    fp.seek(0)
    return np.lib.format.read_array(fp, allow_pickle=False)


_ARRAY_NAME = re.compile(r"(W\d+|b\d+|log_std|obs_mean|obs_var)\.npy")


def _read_npz(raw: bytes, allowed: set) -> dict:
    try:
        z = zipfile.ZipFile(io.BytesIO(raw))
    except zipfile.BadZipFile as err:
        raise PolicyFileError(f"actor.npz is not an npz archive ({err})") from err
    with z:
        members = _members(z, "actor.npz")
        for n in members:  # reject before decompressing anything
            m = _ARRAY_NAME.fullmatch(n)
            if m is None or n[:-4] not in allowed:
                raise PolicyFileError(f"actor.npz holds an unexpected member {n[:80]!r} (expected {sorted(allowed)})")
        total = sum(i.file_size for i in members.values())  # each member is then read to exactly its header's size
        if total > MAX_ACTOR_BYTES:
            raise PolicyFileError(f"actor.npz's arrays are {total} bytes uncompressed in all (at most {MAX_ACTOR_BYTES})")
        return {n[:-4]: _read_npy(_read_member(z, i, MAX_ACTOR_BYTES, f"actor.npz/{n}"), n[:-4])
                for n, i in members.items()}


def load_policy(path) -> Policy:
    """Load a policy file written by `save_policy` (numpy only; formats 0-2; never runs code from the file).

    Args:
        path: the file (a path or a seekable binary file object).
    Returns:
        the Policy.
    Raises:
        PolicyFileError: the file is not a valid policy file (the message says why), or not a regular file.
        OSError: the path cannot be read.
        TypeError: path is neither a path nor a file object.
    """
    name = _path_name(path)
    try:
        with contextlib.ExitStack() as stack:
            f = path if name is None else stack.enter_context(open_regular(name))  # (ZipFile leaves it open)
            try:
                z = stack.enter_context(zipfile.ZipFile(f))
            except zipfile.BadZipFile as err:
                raise PolicyFileError(f"not a zip archive ({err})") from err
            members = _members(z, "the archive")
            missing = [m for m in OWN_MEMBERS if m not in members]
            if missing:
                raise PolicyFileError(f"not an asv_envs policy file: no {' and no '.join(missing)}")
            text = _read_member(z, members["metadata.json"], MAX_METADATA_BYTES, "metadata.json").decode("utf-8")
            meta = json.loads(text)
            _check_metadata(meta)
            arrays = _read_npz(_read_member(z, members["actor.npz"], MAX_ACTOR_BYTES, "actor.npz"), _array_names(meta))
            if meta.get("format_version", 0) >= 2:
                layout = "top" if all(m in members for m in ("data", "policy.pth")) else None
            else:
                layout = "nested" if "sb3_model.zip" in members else None
        return Policy(meta, arrays, source=(path if name is None else name) if layout else None, sb3_layout=layout)
    except PolicyFileError as err:
        raise PolicyFileError(f"{name or 'policy file'}: {err}") from err.__cause__
    except (zipfile.BadZipFile, zlib.error, EOFError, UnicodeDecodeError, json.JSONDecodeError, RecursionError,
            NotImplementedError, ValueError, TypeError, KeyError, IndexError, OverflowError) as err:
        raise PolicyFileError(f"{name or 'policy file'}: {type(err).__name__}: {err}"[:500]) from err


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


def write_policy_zip(path, metadata_text: str, actor_npz: bytes, sb3_archive: bytes) -> None:
    """Write a format-2 file: the SB3 archive's members at the top level, then metadata.json and actor.npz.

    Written to ``path + ".tmp"`` and renamed, so a reader never sees half a file.
    """
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(io.BytesIO(sb3_archive)) as src, \
            zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for info in src.infolist():
            if info.filename in OWN_MEMBERS:
                raise ValueError(f"the SB3 archive already has a member {info.filename!r}")
            z.writestr(info.filename, src.read(info))
        z.writestr("metadata.json", metadata_text)
        z.writestr("actor.npz", actor_npz)
    os.replace(tmp, path)


def save_policy(path, model, env_id: str, env_kwargs: dict, obs_rms=None, clip_obs: float = 10.0,
                epsilon: float = 1e-8, **metadata) -> dict:
    """Write a policy file (format 2: an SB3 archive that also holds metadata.json and actor.npz).

    Args:
        path: output .zip path.
        model: SB3 PPO or SAC model.
        env_id, env_kwargs: how to rebuild the env (an asv_envs id; env_kwargs JSON-serialisable).
        obs_rms: VecNormalize's RunningMeanStd of observations, or None.
        clip_obs, epsilon: VecNormalize's observation clip and epsilon.
        metadata: further JSON entries (command, seed, total_timesteps, wall_time_s, ...).
    Returns:
        the metadata dict written.
    """
    from .. import __version__

    if env_id not in registered_env_ids():
        raise ValueError(f"env_id {env_id!r} is not an asv_envs env id ({sorted(registered_env_ids())})")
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
    Policy(json.loads(text), arrays)  # the file must load: same checks as load_policy
    npz = io.BytesIO()
    np.savez(npz, **arrays)
    sb3 = io.BytesIO()
    model.save(sb3)
    write_policy_zip(path, text, npz.getvalue(), sb3.getvalue())
    return meta
