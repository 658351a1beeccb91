"""A per-vessel switch between two gain schedules on how rough the vessel's pose measurements are.

The observer's bandwidth trades disturbance rejection against measurement noise: the paper's
omega = 20 rad/s wins under currents and without sway, the tuned omega = 0.75 rad/s under pose noise,
slow sampling and waves, and a gain-scheduling policy trained on one base law does not learn to
cross between the two regimes (baselines/models/README.md, recipes v5 and v7). `SwitchedGainsPolicy`
crosses by construction: each vessel runs the *rough* expert for the first `gate_time` seconds while
it measures the root mean square of the step-to-step change of its own pose-rate proxy (observation
entries pose_rate_x, pose_rate_y: measured-pose differences over an agent step, so the statistic
sees noise, sample-and-hold and wave motion, and nothing of the true state), then latches: above
`threshold` it keeps the rough expert, otherwise it moves to the *clean* one for the rest of the
episode (the env's gain filter smooths the step). A vessel whose pose receiver delivers fixes less often
than every `period_threshold` seconds keeps the rough expert too: a slow receiver whose fixes come once
per agent step leaves the agent-rate statistic as smooth as a fast one, so the switch reads the period
from the host env's "sensor" block (`sensor_obs=True`: the time between the vessel's own fixes). Each
expert is a gain-scheduling policy file or a law (its base gains at factor 1).

The host env is the rough expert's (`env_id`, `env_kwargs`) with a `gain_range` wide enough for both
experts' factors, each converted to the host's base: factor_host = factor_expert x base_expert /
base_host per gain, and an expert's observation gets its own base back (the log-gain entries shifted
by log(base_host / base_expert) / log 16). The host's law settings other than omega, K1, K2 (link
prediction, ...) are the rough expert's; a clean expert's other settings are not carried over.
K1 and K2 are scaled by one factor each, so an expert's base must be the host's times one number per
gain (within 1e-4).

A spec file (``*.switch.json``) holds numbers and file names only (experts in the spec's own
directory, no paths), so loading one runs nothing from it:

    {"format": "asv-envs-switched-gains", "version": 1, "gate_time": 5.0, "threshold": 0.05,
     "period_threshold": 0.05 (null: any period), "rough": {"policy": "gains_suite_v9.zip"}, "clean": {"policy": "gains_currents.zip"},
     "fit": {...how the threshold was fitted, recorded, not read...}}

An expert may instead be ``{"law": {control_params fields}}`` (for instance the paper's gains, ``{}``).
The policy keeps per-episode state: call `reset()` at every episode start (the benchmark does).

Example:
    >>> from asv_envs.rl import load_switched
    >>> p = load_switched("baselines/models/switched_v9_currents.switch.json")
    >>> env = p.make_env(scenario="peng2020-saturated")
    >>> obs, info = env.reset(seed=1000); p.reset()
    >>> obs, r, term, trunc, info = env.step(p.predict(obs))
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib

import numpy as np

from ..control import ControlParams
from ..sim.fleet_sim import check_gain_range, gain_action, gain_factors
from ..task.observation import GAIN_LOG_SCALE, RATE_SCALE, SENSOR_FEATURES, observation_layout, observation_size
from .policy_file import PolicyFileError, _env_objects, load_policy

SPEC_FORMAT = "asv-envs-switched-gains"
SPEC_VERSION = 1
GAINS_ENV_ID = "ASVFormationGainScheduled-v0"
MAX_SPEC_BYTES = 1 << 16
RATIO_TOL = 1e-4  # relative spread allowed among the components of K1 (K2) between two bases

_LAYOUT = observation_layout(residual=True, gains=True)
_RATE = [_LAYOUT["self"][0] + _LAYOUT["self"][2].index(f) for f in ("pose_rate_x", "pose_rate_y")]
_LOG_GAINS = [_LAYOUT["gains"][0] + _LAYOUT["gains"][2].index(f)
              for f in ("log_gain_omega", "log_gain_K1", "log_gain_K2")]
_MIN_OBS = _LAYOUT["gains"][1]  # every expert reads at least the gains block


def base_log_ratio(expert: ControlParams, host: ControlParams, what: str = "expert") -> np.ndarray:
    """log(base_expert / base_host) of (omega, K1, K2), (3,); ValueError unless each of K1 and K2 is
    the host's times one number (within `RATIO_TOL`)."""
    out = [math.log(expert.omega / host.omega)]
    for name in ("K1", "K2"):
        r = np.log(np.asarray(getattr(expert, name), dtype=np.float64) / np.asarray(getattr(host, name), dtype=np.float64))
        if np.ptp(r) > RATIO_TOL:
            raise ValueError(f"{what}'s {name} {getattr(expert, name)} is not the host's {getattr(host, name)} times one "
                             f"factor (ratios {np.exp(r).tolist()}): the gains mode scales {name} by one number")
        out.append(float(r.mean()))
    return np.array(out)


class RoughnessMeter:
    """Per-vessel RMS [m/s] of the step-to-step change of the measured pose-rate proxy.

    `update(obs)` takes one agent step's (N, D) observations; the first change counted is between the
    observations after the first and the second step (the reset observation has no rate yet).
    """

    def __init__(self):
        self.reset()

    def reset(self):
        self.steps = 0
        self._prev = None
        self._sum = None
        self.count = 0

    def update(self, obs: np.ndarray) -> None:
        rate = np.asarray(obs, dtype=np.float64)[:, _RATE] * RATE_SCALE
        if self.steps >= 2:
            d = rate - self._prev
            self._sum = self._sum + (d * d).sum(axis=1)
            self.count += 1
        elif self.steps == 1:
            self._sum = np.zeros(rate.shape[0])
        self._prev = rate
        self.steps += 1

    @property
    def value(self) -> np.ndarray:
        """(N,) the RMS so far (NaN before two changes are counted)."""
        if not self.count:
            return np.full(0 if self._prev is None else self._prev.shape[0], np.nan)
        return np.sqrt(self._sum / self.count)


@dataclasses.dataclass
class Expert:
    """One side of the switch: a gain-scheduling policy (`policy`) on its base gains, or the law at
    factor 1 on `base` (`policy` None)."""

    name: str
    base: ControlParams
    policy: object = None
    gain_range: np.ndarray | None = None
    source: str | None = None  # the policy's file

    @classmethod
    def of_policy(cls, name: str, policy, source=None) -> Expert:
        if policy.env_id != GAINS_ENV_ID:
            raise ValueError(f"expert {name!r} acts in {policy.env_id}, not {GAINS_ENV_ID}: only gain-scheduling "
                             "policies can be switched")
        if policy.obs_dim < _MIN_OBS or policy.act_dim != 3:
            raise ValueError(f"expert {name!r} reads {policy.obs_dim} entries and writes {policy.act_dim}: a per-vessel "
                             f"gains policy reads at least {_MIN_OBS} and writes 3")
        kw = policy.env_kwargs
        base = kw.get("control_params") or ControlParams()
        return cls(name, base, policy, check_gain_range(kw.get("gain_range")), source)  # gain_range None: the default

    def factors(self, obs: np.ndarray, log_ratio: np.ndarray) -> np.ndarray:
        """(N, 3) factors on the host's base gains of this expert's choice on host observations (N, D)."""
        n = obs.shape[0]
        if self.policy is None:
            return np.broadcast_to(np.exp(log_ratio), (n, 3)).copy()
        x = obs[:, :self.policy.obs_dim].copy()
        x[:, _LOG_GAINS] -= log_ratio / GAIN_LOG_SCALE  # the gains block relative to this expert's base
        a = np.asarray(self.policy.predict(x, deterministic=True), dtype=np.float64).reshape(n, 3)
        return gain_factors(np.clip(a, -1.0, 1.0), self.gain_range) * np.exp(log_ratio)

    def factor_bounds(self, log_ratio: np.ndarray) -> np.ndarray:
        """(3, 2) the lowest and highest host factors this expert can ask for."""
        if self.policy is None:
            f = np.exp(log_ratio)
            return np.stack([f, f], axis=1)
        return self.gain_range * np.exp(log_ratio)[:, None]


class SwitchedGainsPolicy:
    """See the module docstring. `predict((N, D) observations)` -> (N, 3) host actions in [-1, 1].

    Attributes:
        env_id, env_kwargs: the host env (``gym.make(env_id, **env_kwargs, **task)``).
        obs_dim: None (it reads the whole per-vessel observation, the "sensor" block last); choice: (N,) 1 where a vessel latched to the clean
            expert, 0 to the rough one, -1 before the gate; roughness: the (N,) statistic at the gate.
    """

    def __init__(self, rough: Expert, clean: Expert, threshold: float, gate_time: float = 5.0,
                 period_threshold: float = math.inf, host_kwargs: dict | None = None, gain_filter: float = 1.0,
                 source=None):
        if not (isinstance(threshold, (int, float)) and not isinstance(threshold, bool) and math.isfinite(threshold)
                and threshold >= 0):
            raise ValueError(f"threshold must be a finite number >= 0 [m/s], got {threshold!r}")
        if not (isinstance(period_threshold, (int, float)) and not isinstance(period_threshold, bool)
                and period_threshold > 0):
            raise ValueError(f"period_threshold must be a number > 0 [s] (inf: any period), got {period_threshold!r}")
        if not (isinstance(gate_time, (int, float)) and not isinstance(gate_time, bool) and gate_time > 0
                and math.isfinite(gate_time)):
            raise ValueError(f"gate_time must be a finite number > 0 [s], got {gate_time!r}")
        self.rough, self.clean = rough, clean
        self.threshold, self.gate_time, self.period_threshold = float(threshold), float(gate_time), float(period_threshold)
        host = dict(host_kwargs if host_kwargs is not None else getattr(rough.policy, "env_kwargs", {}) or {})
        for k in ("dt", "control_dt", "residual_scale", "gain_filter"):
            for e in (rough, clean):
                if e.policy is not None and k in e.policy.env_kwargs and k in host and e.policy.env_kwargs[k] != host[k]:
                    raise ValueError(f"expert {e.name!r} was trained with {k}={e.policy.env_kwargs[k]!r}, the host env "
                                     f"has {host[k]!r}: the experts must share the agent step and the gain filter")
        host.setdefault("gain_filter", gain_filter)
        host_cp = host.get("control_params") or ControlParams()
        host["control_params"] = dataclasses.replace(host_cp, omega=rough.base.omega, K1=rough.base.K1, K2=rough.base.K2)
        self._ratio = {e.name: base_log_ratio(e.base, host["control_params"], f"expert {e.name!r}") for e in (rough, clean)}
        if rough.name == clean.name:
            raise ValueError(f"the two experts need different names, got {rough.name!r} twice")
        b = np.stack([e.factor_bounds(self._ratio[e.name]) for e in (rough, clean)])
        lo, hi = np.minimum(b[..., 0].min(axis=0), 1.0), np.maximum(b[..., 1].max(axis=0), 1.0)
        self.gain_range = np.stack([lo, hi], axis=1)
        host["gain_range"] = self.gain_range.tolist()
        host["residual_mode"] = "gains"
        host["sensor_obs"] = True  # the receiver's period, last in every observation
        mv, mo = host.get("max_vessels", 8), host.get("max_obstacles", 4)
        self._widths = {observation_size(mv, mo, True, links, True, True) for links in (False, True)}
        self.env_id = GAINS_ENV_ID
        self.env_kwargs = host
        self.obs_dim = None
        self.act_dim = 3
        self.source = source
        self.dt = float(host.get("dt", 0.1))
        self.gate_steps = max(2, int(round(self.gate_time / self.dt)))
        self.meter = RoughnessMeter()
        self.reset()

    def __repr__(self):
        return (f"SwitchedGainsPolicy(rough={self.rough.name}, clean={self.clean.name}, threshold={self.threshold:g} m/s, "
                f"period_threshold={self.period_threshold:g} s, gate_time={self.gate_time:g} s)")

    def reset(self) -> None:
        """Forget the episode: the next `predict` is its first step."""
        self.meter.reset()
        self.choice = None
        self.roughness = None
        self.fix_period = None

    def predict(self, obs, deterministic: bool = True) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] not in self._widths:
            raise ValueError(f"observation must be (N, D) per-vessel observations of the host env (make_env(): "
                             f"sensor_obs=True, D in {sorted(self._widths)}), got {x.shape}")
        if self.choice is not None and self.choice.shape[0] != x.shape[0]:
            raise ValueError(f"{x.shape[0]} vessels, {self.choice.shape[0]} at the episode start: call reset() between episodes")
        self.meter.update(x)
        if self.choice is None:
            self.choice = np.full(x.shape[0], -1)
        if self.meter.steps > self.gate_steps and (self.choice < 0).all():
            self.roughness = self.meter.value
            self.fix_period = x[:, -len(SENSOR_FEATURES)].copy()  # the "sensor" block is last
            self.choice = np.where((self.roughness > self.threshold) | (self.fix_period > self.period_threshold), 0, 1)
        f = self.rough.factors(x, self._ratio[self.rough.name])
        if (self.choice == 1).any():
            c = self.choice == 1
            f[c] = self.clean.factors(x[c], self._ratio[self.clean.name])
        lo, hi = self.gain_range[:, 0], self.gain_range[:, 1]
        return gain_action(np.clip(f, lo, hi), self.gain_range)

    __call__ = predict

    def make_env(self, **overrides):
        """``gym.make(env_id, **env_kwargs, **overrides)``, the host env."""
        import gymnasium as gym

        return gym.make(self.env_id, **{**self.env_kwargs, **overrides})


def _expert(spec, side: str, folder: pathlib.Path) -> Expert:
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in ("policy", "law"):
        raise PolicyFileError(f"{side!r} must be {{'policy': file name}} or {{'law': control_params}}, got {spec!r}")
    if "policy" in spec:
        name = spec["policy"]
        if not isinstance(name, str) or not name or pathlib.PurePath(name).name != name or name.startswith("."):
            raise PolicyFileError(f"{side!r} policy must be a file name in the spec's folder (no path), got {name!r}")
        return Expert.of_policy(pathlib.PurePath(name).stem, load_policy(folder / name), str(folder / name))
    try:
        cp = _env_objects({"control_params": spec["law"]})["control_params"]
    except (TypeError, ValueError) as err:
        raise PolicyFileError(f"{side!r} law: {err}") from err
    return Expert(f"law:{side}", cp if isinstance(cp, ControlParams) else ControlParams())


def load_switched(path) -> SwitchedGainsPolicy:
    """Load a ``*.switch.json`` spec (see the module docstring); PolicyFileError on any defect."""
    p = pathlib.Path(os.fspath(path))
    try:
        if p.stat().st_size > MAX_SPEC_BYTES:
            raise PolicyFileError(f"larger than {MAX_SPEC_BYTES} bytes")
        spec = json.loads(p.read_text(encoding="utf-8"))
        if not isinstance(spec, dict) or spec.get("format") != SPEC_FORMAT or spec.get("version") != SPEC_VERSION:
            raise PolicyFileError(f"not a {SPEC_FORMAT} spec of version {SPEC_VERSION}")
        rough, clean = (_expert(spec.get(k), k, p.parent) for k in ("rough", "clean"))
        host = None
        if rough.policy is None:
            host = {"control_params": rough.base, "gain_filter": float(spec.get("gain_filter", 1.0)),
                    **{k: v for k, v in (spec.get("host") or {}).items() if k in ("dt", "control_dt", "residual_scale")}}
        return SwitchedGainsPolicy(rough, clean, spec.get("threshold"), spec.get("gate_time", 5.0),
                                   math.inf if spec.get("period_threshold") is None else spec["period_threshold"],
                                   host_kwargs=host, source=str(p))
    except PolicyFileError as err:
        raise PolicyFileError(f"{p}: {err}") from err.__cause__
    except (ValueError, TypeError, KeyError, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise PolicyFileError(f"{p}: {type(err).__name__}: {err}"[:500]) from err
