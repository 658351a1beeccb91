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
from the host env's "sensor" block (`sensor_obs=True`: the time between the vessel's own fixes). A
vessel whose applied force (the actuators' own feedback in the gains block) is far from its law's demand
in surge and yaw (`mismatch_threshold`: allocated propellers and rudders, not a force box) keeps the
rough expert as well. An optional third expert, *unswayed*, takes every vessel whose applied sway force
stays below 1 % of its law's sway demand (`SWAY_RATIO`, fixed: a vessel without a sway actuator). An
optional fourth, *mid*, splits the rough side on the roughness: a vessel between `threshold` and
`rough_threshold` takes it, one above `rough_threshold` the rough expert (wave motion is rougher than
clean fixes and far smoother than 1 cm of pose noise). Each expert is a gain-scheduling policy file or
a law (its base gains at factor 1).

The host env is the rough expert's (`env_id`, `env_kwargs`) with a `gain_range` wide enough for every
expert's factors, each converted to the host's base: factor_host = factor_expert x base_expert /
base_host per gain, and an expert's observation gets its own base back (the log-gain entries shifted
by log(base_host / base_expert) / log 16). The host's law settings other than omega, K1, K2 (link
prediction, ...) are the rough expert's; the other experts' own settings are not carried over.
K1 and K2 are scaled by one factor each, so an expert's base must be the host's times one number per
gain (within 1e-4).

A spec file (``*.switch.json``) holds numbers and file names only (experts in the spec's own
directory, no paths), so loading one runs nothing from it:

    {"format": "asv-envs-switched-gains", "version": 1, "gate_time": 5.0, "threshold": 0.05,
     "period_threshold": 0.05, "mismatch_threshold": 0.1,      (null: no such test)
     "rough": {"policy": "gains_suite_v9.zip"}, "clean": {"policy": "gains_currents.zip"},
     "unswayed": {"law": {}},                                  (optional)
     "mid": {"policy": "gains_suite_v8.zip"}, "rough_threshold": 0.1,   (optional, both or neither)
     "stretch": {"lower": 5.0, "fix_hold": "episode", "not_expanding": true},   (optional: `StretchRule`)
     "guard": 0.8,   (optional [m]: a vessel whose observation shows an obstacle closer than this takes the paper's gains,
     "guard_gains": "host",   or, with "host", the host's base gains: the rough expert's law at factor 1; with
                              "floor", its own side's factors, each raised to at least the host's (1))
     "guard_sides": ["rough", "mid"],   (optional: the guard acts only on vessels of these sides; before the gate
                                        every vessel is on the rough side; default every side)
     "margins": [0.5, 1, 1],   (optional: the host law's design bands, `Radii.narrowed(pair, conn, obstacle)` of
                               the default radii, which every built-in scenario uses; carried in the host env's
                               scenario_overrides, so the constraints R, R_bar_m and the obstacle discs are kept)
     "fit": {...how the thresholds were fitted, recorded, not read...}}

An expert may instead be ``{"law": {control_params fields}}`` (for instance the paper's gains, ``{}``).
The policy keeps per-episode state: call `reset()` at every episode start (the benchmark does).

Example:
    >>> from asv_envs.rl import load_switched
    >>> p = load_switched("baselines/models/switched_suite.switch.json")
    >>> env = p.make_env(scenario="peng2020-saturated")
    >>> obs, info = env.reset(seed=1000); p.reset()
    >>> obs, r, term, trunc, info = env.step(p.predict(obs))
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import pathlib
from typing import NamedTuple

import numpy as np

from ..control import ControlParams
from ..sim.fleet_sim import check_gain_range, gain_action, gain_factors
from .. import _validate as V
from ..config import EnvConfig, effective_residual_scale
from ..core.dynamics import CYBERSHIP2_LIMITS
from ..task.scenario import Radii, Scenario, margin_radii
from ..task.observation import (AGE_SCALE, GAIN_LOG_SCALE, OBS_CLIP, POS_SCALE, RATE_SCALE, SENSOR_FEATURES,
                                observation_layout, observation_size)
from .policy_file import PolicyFileError, _env_objects, merged_kwargs, load_policy, numeric_observation, open_regular

SPEC_FORMAT = "asv-envs-switched-gains"
SPEC_VERSION = 1
GAINS_ENV_ID = "ASVFormationGainScheduled-v0"
MAX_SPEC_BYTES = 1 << 16
SPEC_KEYS = ("format", "version", "gate_time", "threshold", "period_threshold", "mismatch_threshold", "rough", "clean",
             "unswayed", "mid", "rough_threshold", "gain_filter", "force", "stretch", "guard", "guard_gains", "guard_sides", "margins", "fit")
# the guard's gains: the paper's; the host's base (the rough expert's law); or the side's own, none below the host's
GUARD_GAINS = ("paper", "host", "floor")
STRETCH_KEYS = ("lower", "upper", "fix_hold", "not_expanding")
RATIO_TOL = 1e-4  # relative spread allowed among the components of K1 (K2) between two bases


class Columns(NamedTuple):
    """Where the switch reads, in the host's per-vessel observation (`columns`)."""

    rate: list  # pose_rate_x, pose_rate_y
    log_gains: list  # log_gain_omega, log_gain_K1, log_gain_K2
    tau: list  # the applied force
    tau_ref: list  # the law's demand
    gains_end: int  # an expert's input size: everything up to the gains block's end


def columns(max_vessels: int = 8, max_obstacles: int = 4) -> Columns:
    """The `Columns` of a host env with these slots (`observation_layout`, residual and gains blocks)."""
    lay = observation_layout(max_vessels, max_obstacles, residual=True, gains=True)

    def at(block, names):
        return [lay[block][0] + lay[block][2].index(f) for f in names]

    return Columns(at("self", ("pose_rate_x", "pose_rate_y")), at("gains", ("log_gain_omega", "log_gain_K1", "log_gain_K2")),
                   at("gains", ("tau_x", "tau_y", "tau_n")), at("reference", ("tau_ref_u", "tau_ref_v", "tau_ref_r")),
                   lay["gains"][1])


_DEFAULT_COLS = columns()
SWAY_RATIO = 0.01  # fixed, not fitted: applied sway below 1 % of the demanded is a vessel without a sway actuator
SIDES = ("rough", "clean", "unswayed", "mid")  # the choice codes 0, 1, 2, 3
# [m] a desired offset that lengthens by more than this over an agent step grows (`StretchRule`): float32
# observations of a rotated constant offset jitter by about 3e-7 m; the paper's pattern grows by 1e-3 m or more
GROW_TOL = 1e-4


def latch(roughness, fix_period, mismatch, sway_ratio, threshold, period_threshold=math.inf,
          mismatch_threshold=math.inf, unswayed: bool = False, rough_threshold=None) -> np.ndarray:
    """The side codes of `SIDES` the switch's rule gives, elementwise (numpy broadcasting): unswayed (2)
    where `unswayed` and the sway ratio is below `SWAY_RATIO`, else rough (0) above the period or the
    mismatch threshold or, with a mid band (`rough_threshold` not None), above `rough_threshold`, else mid
    (3) above `threshold`, else clean (1); without a mid band rough above `threshold`, else clean.
    `SwitchedGainsPolicy` and `training/fit_switch.py` apply it to each vessel's statistics."""
    other = (fix_period > period_threshold) | (mismatch > mismatch_threshold)
    if rough_threshold is None:
        choice = np.where(other | (roughness > threshold), 0, 1)
    else:
        choice = np.where(other | (roughness > rough_threshold), 0, np.where(roughness > threshold, 3, 1))
    return np.where(np.asarray(sway_ratio) < SWAY_RATIO, 2, choice) if unswayed else choice


def slot_columns(field: str, max_vessels: int = 8, max_obstacles: int = 4, block: str = "others") -> list:
    """The host observation's columns of every slot's `field` in `block` ("others": e.g. "neighbour", "rel_x";
    "obstacles": e.g. "valid", "clearance"), in slot order, for a host with these slots (`observation_layout`,
    residual and gains blocks)."""
    start, _, names = observation_layout(max_vessels, max_obstacles, residual=True, gains=True)[block]
    return [start + i for i, f in enumerate(names) if f.endswith(f".{field}")]


def farthest_neighbour(obs: np.ndarray, neighbour: list, rel_x: list, rel_y: list) -> np.ndarray:
    """(N,) length [m] of the longest of a pair of other-vessel slot columns (relative or desired position) among
    each vessel's graph neighbours in its observation (N, D), 0 without one; the column lists name every slot's
    neighbour flag and the pair."""
    d = np.hypot(obs[:, rel_x], obs[:, rel_y]) * POS_SCALE
    return np.where(obs[:, neighbour] > 0.5, d, 0.0).max(axis=1, initial=0.0)


def nearest_clearance(obs: np.ndarray, valid: list, clearance: list) -> np.ndarray:
    """(N,) the least clearance [m] to the obstacles each vessel's observation shows (its detection radius), inf
    with none."""
    c = obs[:, clearance] * POS_SCALE
    return np.where(obs[:, valid] > 0.5, c, np.inf).min(axis=1, initial=np.inf)


class StretchRule:
    """The *stretch* rule: the paper's gains for a clean-side vessel while its farthest graph neighbour, as its
    own observation has it (measured or received, stale packets included), is more than `lower` metres away
    (and less than `upper`), the connectivity manoeuvre where the paper's law beats the clean expert
    (baselines/models/README.md, the switch's section).

    fix_hold [s]: None, or the rule is off for a vessel from the first step at which it knows of a lost pose
        fix in its fleet (the "sensor" block's `fix_loss_age` below 10 s: its own, or relayed hop by hop over
        the links) until `fix_hold` seconds after that fix was lost (math.inf: for the rest of the episode).
    not_expanding: the rule is also off at a step where the formation pattern grows: the longest desired
        offset to a graph neighbour in the observation (`desired_rel_x`, `desired_rel_y`) is longer than at the
        step before by more than `GROW_TOL` (the paper's pattern a(t) grows until about 64 s and again over
        about 158-210 s; a pattern of constant size never grows).
    fleet: an oracle for diagnoses, not an observation (refused in a spec file): every vessel goes by the
        fleet's latest known lost fix at once.
    `bind(max_vessels, max_obstacles)` sets the host layout's columns (`SwitchedGainsPolicy` binds its rule);
    `step(obs, clean, dt)` takes one agent step's (N, D) host observations and the (N,) clean-side mask and
    returns the (N,) mask of the vessels that take the paper's gains now; `reset()` at every episode start.
    """

    def __init__(self, lower: float = 5.0, upper: float = math.inf, fix_hold: float | None = None,
                 not_expanding: bool = False, fleet: bool = False):
        self.lower = V.real("stretch lower [m]", lower, positive=True)
        self.upper = V.real("stretch upper [m] (inf: none)", upper, lo=self.lower, finite=False)
        if not self.upper > self.lower:
            raise ValueError(f"stretch upper must be above lower ({self.lower:g} m), got {upper!r}")
        self.fix_hold = None if fix_hold is None else V.real("stretch fix_hold [s] (inf: the episode)", fix_hold,
                                                             lo=0.0, finite=False)
        for name, v in (("not_expanding", not_expanding), ("fleet", fleet)):
            if not isinstance(v, (bool, np.bool_)):
                raise TypeError(f"stretch {name} must be true or false, got {v!r}")
        self.not_expanding, self.fleet = bool(not_expanding), bool(fleet)
        if self.fleet and self.fix_hold is None:
            raise ValueError("the stretch rule's fleet oracle needs a fix_hold")
        self.bind()
        self.reset()

    def bind(self, max_vessels: int = 8, max_obstacles: int = 4) -> None:
        """Read the columns of a host layout with these slots."""
        self.rel = [slot_columns(f, max_vessels, max_obstacles) for f in ("neighbour", "rel_x", "rel_y")]
        self.desired_cols = [slot_columns(f, max_vessels, max_obstacles) for f in ("neighbour", "desired_rel_x",
                                                                                    "desired_rel_y")]
        self.age_col = SENSOR_FEATURES.index("fix_loss_age") - len(SENSOR_FEATURES)  # the "sensor" block is last

    def spec(self) -> dict:
        """The spec file's "stretch" object of this rule (JSON: "episode" for an infinite fix_hold)."""
        hold = "episode" if self.fix_hold is not None and math.isinf(self.fix_hold) else self.fix_hold
        return {"lower": self.lower, "upper": None if math.isinf(self.upper) else self.upper, "fix_hold": hold,
                "not_expanding": self.not_expanding}

    def reset(self) -> None:
        self.since = self.desired = None

    def step(self, x: np.ndarray, clean: np.ndarray, dt: float) -> np.ndarray:
        """The (N,) mask of the vessels on the paper's gains at this step (x (N, D), clean (N,) bool, dt [s])."""
        far = farthest_neighbour(x, *self.rel)
        out = clean & (far > self.lower) & (far < self.upper)
        if self.not_expanding:
            desired = farthest_neighbour(x, *self.desired_cols)
            if self.desired is not None:
                out &= ~(desired > self.desired + GROW_TOL)
            self.desired = desired
        if self.fix_hold is not None:  # seconds since the latest lost fix a vessel knows of
            age = x[:, self.age_col] * AGE_SCALE
            if self.since is None:
                self.since = np.full(x.shape[0], math.inf)
            self.since = np.where(age < OBS_CLIP * AGE_SCALE, age, self.since + dt)
            if self.fleet:  # a lost vessel's observation is all zeros: its age 0 is no news
                alive = np.abs(x).sum(axis=1) > 0.0
                self.since[:] = self.since[alive].min(initial=math.inf)
            out &= ~(np.isfinite(self.since) & (self.since <= self.fix_hold))  # inf: none known
        return out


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
    """Per-vessel statistics of the first agent steps of an episode, from the observation only.

    `update(obs)` takes one agent step's (N, D) observations (the host layout). Properties, each (N,):

    - `value` (the roughness): RMS [m/s] of the step-to-step change of the measured pose-rate proxy;
      the first change counted is between the observations after the first and the second step
      (the reset observation has no rate yet);
    - `mismatch`: RMS over surge and yaw of how far the applied force (the gains block's tau, the
      actuators' own feedback) is from the law's demand (its tau_ref, unclipped or clipped to the
      action scale, whichever is nearer), in action-scale units: exactly 0 behind a force box,
      0.25-0.6 behind CyberShip II's allocated propellers and rudders;
    - `sway_ratio`: RMS of the applied sway force over RMS of the (clipped) sway demand: 0 without a
      sway actuator, about 1 or more otherwise (1 where nothing is asked).
    The actuation statistics count every observation after the reset one.
    """

    def __init__(self, cols: Columns = _DEFAULT_COLS):
        self.cols = cols
        self.reset()

    def reset(self):
        self.steps = 0
        self._prev = None
        self._sum = None
        self.count = 0
        self._act = None  # sums of: mismatch^2 (surge + yaw), applied sway^2, demanded sway^2
        self.act_count = 0

    def update(self, obs: np.ndarray) -> None:
        x = np.asarray(obs, dtype=np.float64)
        rate = x[:, self.cols.rate] * RATE_SCALE
        if self.steps >= 2:
            d = rate - self._prev
            self._sum = self._sum + (d * d).sum(axis=1)
            self.count += 1
        elif self.steps == 1:
            self._sum = np.zeros(rate.shape[0])
        if self.steps >= 1:
            tau, ref = x[:, self.cols.tau], x[:, self.cols.tau_ref]
            clipped = np.clip(ref, -1.0, 1.0)
            mis = np.minimum(np.abs(tau - ref), np.abs(tau - clipped))[:, [0, 2]]
            add = np.stack([(mis * mis).sum(axis=1), tau[:, 1] ** 2, clipped[:, 1] ** 2])
            self._act = add if self._act is None else self._act + add
            self.act_count += 1
        self._prev = rate
        self.steps += 1

    def _nan(self):
        return np.full(0 if self._prev is None else self._prev.shape[0], np.nan)

    @property
    def value(self) -> np.ndarray:
        """(N,) the roughness so far (NaN before two changes are counted)."""
        return np.sqrt(self._sum / self.count) if self.count else self._nan()

    @property
    def mismatch(self) -> np.ndarray:
        return np.sqrt(self._act[0] / (2 * self.act_count)) if self.act_count else self._nan()

    @property
    def sway_ratio(self) -> np.ndarray:
        if not self.act_count:
            return self._nan()
        applied, asked = self._act[1], self._act[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(asked > 0, np.sqrt(applied / asked), 1.0)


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
        if policy.act_dim != 3:
            raise ValueError(f"expert {name!r} writes {policy.act_dim} actions per vessel: a gains policy writes 3")
        kw = policy.env_kwargs
        base = kw.get("control_params") or ControlParams()
        return cls(name, base, policy, check_gain_range(kw.get("gain_range")), source)  # gain_range None: the default

    def factors(self, obs: np.ndarray, log_ratio: np.ndarray, cols: Columns = _DEFAULT_COLS) -> np.ndarray:
        """(N, 3) factors on the host's base gains of this expert's choice on host observations (N, D)."""
        n = obs.shape[0]
        if self.policy is None:
            return np.broadcast_to(np.exp(log_ratio), (n, 3)).copy()
        x = obs[:, :self.policy.obs_dim].copy()
        x[:, cols.log_gains] -= log_ratio / GAIN_LOG_SCALE  # the gains block relative to this expert's base
        a = np.asarray(self.policy.predict(x, deterministic=True), dtype=np.float64).reshape(n, 3)
        return gain_factors(np.clip(a, -1.0, 1.0), self.gain_range) * np.exp(log_ratio)

    def factor_bounds(self, log_ratio: np.ndarray) -> np.ndarray:
        """(3, 2) the lowest and highest host factors this expert can ask for."""
        if self.policy is None:
            f = np.exp(log_ratio)
            return np.stack([f, f], axis=1)
        return self.gain_range * np.exp(log_ratio)[:, None]


# the interface keywords a switch fixes, and those an expert must share with the host env (EnvConfig defaults
# where absent)
INTERFACE = ("dt", "control_dt", "residual", "residual_scale", "residual_mode", "gain_range", "gain_filter", "still_gains",
             "sensor_obs", "control_params", "reference", "max_vessels", "max_obstacles", "action_scale", "action_level")
_SHARED = ("dt", "control_dt", "residual_scale", "gain_filter", "still_gains", "reference", "max_vessels", "max_obstacles",
           "action_scale", "action_level")


def _effective(kw: dict, key: str):
    if key == "action_scale" and kw.get(key) is None:
        return CYBERSHIP2_LIMITS  # what EnvConfig's None means
    if key == "residual_scale":
        return effective_residual_scale(kw.get(key))
    return kw[key] if kw.get(key) is not None else getattr(EnvConfig(), key)


def _same(a, b) -> bool:
    if a is None or b is None:
        return a is b
    try:
        x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        return bool(np.allclose(x, y, rtol=1e-9, atol=0.0))  # a scalar residual_scale equals three equal ones
    except (TypeError, ValueError):
        return a == b


def _check_compatible(e: Expert, host: dict) -> None:
    kw = e.policy.env_kwargs
    for k in _SHARED:
        mine, theirs = _effective(kw, k), _effective(host, k)
        if not _same(mine, theirs):
            raise ValueError(f"expert {e.name!r} was trained with {k}={mine!r}, the host env has {theirs!r}: "
                             "a switched expert must share the host's interface")
    if kw.get("sensor_obs"):
        raise ValueError(f"expert {e.name!r} was trained with sensor_obs=True: switched experts read the layout without it")


class SwitchedGainsPolicy:
    """See the module docstring. `predict((N, D) observations)` -> (N, 3) host actions in [-1, 1] (or the
    joint (N*D,) -> (3N,)).

    Args:
        rough, clean: the two `Expert`s; unswayed: an optional third, for vessels whose applied sway
            force stays below `SWAY_RATIO` of their law's demand over the gate (no sway actuator).
        threshold [m/s], period_threshold [s], mismatch_threshold [action-scale units]: a vessel
            above any of them at the gate keeps the rough expert (inf: no such test); with a mid band
            the roughness test is `rough_threshold`'s and `threshold` is the band's bottom.
        mid, rough_threshold [m/s]: an optional fourth expert, both or neither: a vessel whose
            roughness is above `threshold` and at most `rough_threshold` (>= threshold) takes `mid`,
            one above `rough_threshold` the rough expert (the period and mismatch tests unchanged).
        gate_time [s]: how long every vessel runs the rough expert and measures.
        force: None, or one of `SIDES`: every vessel takes that side at the gate (for fitting).
        host_kwargs: the host env's keywords (default: the rough expert's env_kwargs).
        stretch: an optional `StretchRule`; guard [m]: optional, a vessel whose observation shows an obstacle
            clearance below it takes the paper's gains at that step, on every side (`nearest_clearance`), or
            with guard_gains="host" the host's base gains (every factor 1), with "floor" its side's factors raised
            to at least 1 (no gain below the host's base); guard_sides: None (every side) or the `SIDES` whose
            vessels it acts on (a vessel before its latch is on the rough side).
        margins: None, or (pair, conn, obstacle) factors in (0, 1]: the host law runs on `Radii().narrowed(*margins)`
            (the host env's scenario_overrides "radii"; the success constraints are kept).
    Attributes:
        env_id, env_kwargs: the host env (``gym.make(env_id, **env_kwargs, **task)``).
        obs_dim: None (it reads the whole per-vessel observation, the "sensor" block last).
        choice: (N,) the side each vessel latched to (codes of `SIDES`), -1 before the gate;
        roughness, fix_period, mismatch, sway_ratio: the (N,) statistics at the gate;
        stretched, guarded: (N,) the vessels the stretch rule put on the paper's gains and the guard on its gains at
            the last step (None without the rule).
    """

    def __init__(self, rough: Expert, clean: Expert, threshold: float, gate_time: float = 5.0,
                 period_threshold: float = math.inf, host_kwargs: dict | None = None, gain_filter: float = 1.0,
                 source=None, mismatch_threshold: float = math.inf, unswayed: Expert | None = None, force=None,
                 mid: Expert | None = None, rough_threshold: float | None = None, stretch: StretchRule | None = None,
                 guard: float | None = None, guard_gains: str = "paper", guard_sides=None, margins=None):
        if margins is not None:
            radii = margin_radii(margins)  # three factors, each checked by name
            margins = tuple(float(m) for m in margins)
        self.margins = margins
        self.threshold = V.real("threshold [m/s]", threshold, lo=0.0)
        self.guard = None if guard is None else V.real("guard clearance [m]", guard, positive=True)
        self.guard_gains = V.choice("guard_gains", guard_gains, GUARD_GAINS)
        if guard_sides is not None:
            if isinstance(guard_sides, (str, bytes)) or not hasattr(guard_sides, "__iter__"):
                raise TypeError(f"guard_sides must be None or a list of sides of {list(SIDES)}, got {guard_sides!r}")
            guard_sides = tuple(guard_sides)
            bad = [x for x in guard_sides if not isinstance(x, str) or x not in SIDES]
            if bad or not guard_sides or len(set(guard_sides)) != len(guard_sides):
                raise ValueError(f"guard_sides must be distinct sides of {list(SIDES)}, at least one, got {list(guard_sides)}")
            if guard is None:
                raise ValueError("guard_sides needs a guard")
        self.guard_sides = guard_sides
        if stretch is not None and not isinstance(stretch, StretchRule):
            raise TypeError(f"stretch must be None or a StretchRule, got {type(stretch).__name__}")
        if (mid is None) != (rough_threshold is None):
            raise ValueError(f"give a mid expert and its rough_threshold together, got mid="
                             f"{getattr(mid, 'name', mid)!r} and rough_threshold={rough_threshold!r}")
        if rough_threshold is not None:
            rough_threshold = V.real("rough_threshold [m/s] (the threshold or more)", rough_threshold, lo=self.threshold)
        self.rough_threshold = rough_threshold
        self.period_threshold = V.real("period_threshold [s] (inf: no such test)", period_threshold, positive=True,
                                       finite=False)
        self.mismatch_threshold = V.real("mismatch_threshold (inf: no such test)", mismatch_threshold, lo=0.0, finite=False)
        self.gate_time = V.real("gate_time [s]", gate_time, positive=True)
        given = [s for s, e in zip(SIDES, (rough, clean, unswayed, mid)) if e is not None]
        if force is not None and force not in given:
            raise ValueError(f"force must be None or one of the experts {given}, got {force!r}")
        self.force = force
        self.rough, self.clean, self.unswayed, self.mid = rough, clean, unswayed, mid
        absent = [x for x in (self.guard_sides or ()) if x not in given]
        if absent:
            raise ValueError(f"guard_sides {absent} name sides this switch has no expert for (it has {given})")
        experts = [e for e in (rough, clean, unswayed, mid) if e is not None]
        if len({e.name for e in experts}) != len(experts):
            raise ValueError(f"the experts need different names, got {[e.name for e in experts]}")
        host = dict(host_kwargs if host_kwargs is not None else getattr(rough.policy, "env_kwargs", {}) or {})
        if margins is not None:
            over = dict(host.get("scenario_overrides") or {})
            have = over.get("radii")
            if isinstance(have, dict):  # a dict of fields (or some of them), or a Radii
                try:
                    have = Radii(**have)
                except (TypeError, ValueError) as err:
                    raise ValueError(f"the host env's scenario_overrides radii {have!r} are not radii: {err}") from None
            if have is not None and have != radii:  # a rough expert trained on these radii agrees
                raise ValueError(f"margins {margins} set the host's radii {dataclasses.asdict(radii)}; the host env's "
                                 f"scenario_overrides give other radii {over['radii']}")
            host["scenario_overrides"] = {**over, "radii": dataclasses.asdict(radii)}
        if host_kwargs is None and rough.policy is not None:  # the rough policy's own filter (EnvConfig's default if unset)
            host["gain_filter"] = _effective(host, "gain_filter")
        host.setdefault("gain_filter", V.real("gain_filter", gain_filter, nonneg=True))
        if _effective(host, "still_gains") is not None:
            raise ValueError("a switch's host env takes no still_gains: it would multiply every expert's gains")
        for e in experts:
            if e.policy is not None:
                _check_compatible(e, host)
        self.cols = columns(_effective(host, "max_vessels"), _effective(host, "max_obstacles"))
        for e in experts:
            if e.policy is not None and e.policy.obs_dim != self.cols.gains_end:
                raise ValueError(f"expert {e.name!r} reads {e.policy.obs_dim} entries per vessel: a switched expert reads "
                                 f"the layout up to the gains block, {self.cols.gains_end} here (no links or sensor block)")
        host_cp = host.get("control_params") or ControlParams()
        host["control_params"] = dataclasses.replace(host_cp, omega=rough.base.omega, K1=rough.base.K1, K2=rough.base.K2)
        # a copy of the rule: it holds per-episode state and (bound below) the host's columns
        self.stretch = None if stretch is None else copy.copy(stretch)
        # the paper's gains, of the stretch rule and of a guard on them (the host's range covers them only then)
        on_paper = stretch is not None or (guard is not None and self.guard_gains == "paper")
        self.paper = Expert("law:stretch", ControlParams()) if on_paper else None
        bounded = experts + ([self.paper] if self.paper is not None else [])
        self._ratio = {e.name: base_log_ratio(e.base, host["control_params"], f"expert {e.name!r}") for e in bounded}
        b = np.stack([e.factor_bounds(self._ratio[e.name]) for e in bounded])
        lo, hi = np.minimum(b[..., 0].min(axis=0), 1.0), np.maximum(b[..., 1].max(axis=0), 1.0)
        self.gain_range = np.stack([lo, hi], axis=1)
        host["gain_range"] = self.gain_range.tolist()
        host["residual_mode"] = "gains"
        host["sensor_obs"] = True  # the receiver's period, last in every observation
        mv, mo = _effective(host, "max_vessels"), _effective(host, "max_obstacles")
        self._widths = {observation_size(mv, mo, True, links, True, True) for links in (False, True)}
        self.env_id = GAINS_ENV_ID
        self.env_kwargs = host
        self.obs_dim = None
        self.act_dim = 3
        self.source = source
        self.dt = float(_effective(host, "dt"))
        if not self.gate_time / self.dt < 1e9:
            raise ValueError(f"gate_time {gate_time!r} s is more than 1e9 agent steps of {self.dt:g} s")
        self.gate_steps = int(round(self.gate_time / self.dt))
        if self.gate_steps < 2:
            raise ValueError(f"gate_time {gate_time!r} s is under two agent steps of {self.dt:g} s: the roughness needs "
                             "two pose-rate changes")
        self.meter = RoughnessMeter(self.cols)
        if self.stretch is not None:
            self.stretch.bind(mv, mo)
        self._obstacle_cols = [slot_columns(f, mv, mo, "obstacles") for f in ("valid", "clearance")]
        self.reset()

    def __repr__(self):
        third = f", unswayed={self.unswayed.name}" if self.unswayed is not None else ""
        if self.mid is not None:
            third += f", mid={self.mid.name}, rough_threshold={self.rough_threshold:g} m/s"
        return (f"SwitchedGainsPolicy(rough={self.rough.name}, clean={self.clean.name}{third}, "
                f"threshold={self.threshold:g} m/s, period_threshold={self.period_threshold:g} s, "
                f"mismatch_threshold={self.mismatch_threshold:g}, gate_time={self.gate_time:g} s"
                + ("" if self.stretch is None else f", stretch={self.stretch.spec()}"
                   + (" (fleet oracle)" if self.stretch.fleet else ""))
                + ("" if self.guard is None else f", guard={self.guard:g} m on the {self.guard_gains} gains"
                   + ("" if self.guard_sides is None else f" for the {'/'.join(self.guard_sides)} sides"))
                + ("" if self.margins is None else f", margins={self.margins}") + ")")

    def reset(self) -> None:
        """Forget the episode: the next `predict` is its first step."""
        self.meter.reset()
        self.choice = None
        self.roughness = self.fix_period = self.mismatch = self.sway_ratio = None
        self.stretched = None  # (N,) the vessels the stretch rule put on the paper's gains at the last step
        self.guarded = None  # (N,) the vessels the guard put on its gains at the last step
        if self.stretch is not None:
            self.stretch.reset()

    def _latch(self, x):
        m = self.meter
        self.roughness, self.mismatch, self.sway_ratio = m.value, m.mismatch, m.sway_ratio
        self.fix_period = x[:, -len(SENSOR_FEATURES)].copy()  # the "sensor" block is last
        if self.force is not None:
            return np.full(x.shape[0], SIDES.index(self.force))
        return latch(self.roughness, self.fix_period, self.mismatch, self.sway_ratio, self.threshold,
                     self.period_threshold, self.mismatch_threshold, self.unswayed is not None, self.rough_threshold)

    def predict(self, obs, deterministic: bool = True) -> np.ndarray:
        """Gain actions (N, 3) for the host env's (N, D) per-vessel observations, or the joint (3N,) for its
        joint (N*D,) observation; one call per agent step (the switch keeps per-episode state: `reset()`)."""
        x = numeric_observation(obs)
        flat = x.ndim == 1  # the env's joint observation (N*D,): the joint action (3N,) back
        fits = [w for w in sorted(self._widths) if flat and x.size and x.size % w == 0]
        if len(fits) == 1:
            x = x.reshape(-1, fits[0])
        if x.ndim != 2 or x.shape[1] not in self._widths:
            raise ValueError(f"observation must be (N, D) per-vessel observations of the host env (make_env(): "
                             f"sensor_obs=True, D in {sorted(self._widths)}) or its joint (N*D,) observation, got "
                             f"{np.shape(obs)}" + (" (a multiple of both widths: give (N, D))" if len(fits) > 1 else ""))
        if self.choice is not None and self.choice.shape[0] != x.shape[0]:
            raise ValueError(f"{x.shape[0]} vessels, {self.choice.shape[0]} at the episode start: call reset() between episodes")
        if self.choice is None or (self.choice < 0).all():  # the statistics are of the gate only
            self.meter.update(x)
        if self.choice is None:
            self.choice = np.full(x.shape[0], -1)
        if self.meter.steps > self.gate_steps and (self.choice < 0).all():
            self.choice = self._latch(x)
        f = self.rough.factors(x, self._ratio[self.rough.name], self.cols)
        for code, e in ((SIDES.index(s), getattr(self, s)) for s in SIDES[1:]):
            c = self.choice == code
            if c.any():
                f[c] = e.factors(x[c], self._ratio[e.name], self.cols)
        if self.stretch is not None:
            self.stretched = self.stretch.step(x, self.choice == SIDES.index("clean"), self.dt)
            if self.stretched.any():
                f[self.stretched] = self.paper.factors(x[self.stretched], self._ratio[self.paper.name], self.cols)
        if self.guard is not None:  # near an obstacle, on its sides: a law's gains, or (floor) none below the host's
            self.guarded = nearest_clearance(x, *self._obstacle_cols) < self.guard
            if self.guard_sides is not None:  # before its latch (-1) a vessel runs the rough expert
                side = np.where(self.choice < 0, SIDES.index("rough"), self.choice)
                self.guarded &= np.isin(side, [SIDES.index(x) for x in self.guard_sides])
            g = self.guarded
            if g.any():
                if self.guard_gains == "floor":
                    f[g] = np.maximum(f[g], 1.0)
                else:
                    f[g] = 1.0 if self.guard_gains == "host" else self.paper.factors(x[g], self._ratio[self.paper.name],
                                                                                     self.cols)
        lo, hi = self.gain_range[:, 0], self.gain_range[:, 1]
        a = gain_action(np.clip(f, lo, hi), self.gain_range)
        return a.reshape(-1) if flat else a

    __call__ = predict

    def make_env(self, **overrides):
        """``gym.make(env_id, **env_kwargs, **overrides)``, the host env; the overrides are task keywords
        (scenario, sensor_noise, ...): the interface ones the switch was built for are refused. A task's
        scenario_overrides are merged into the host's (its keys win), but with margins the radii are the margins'."""
        import gymnasium as gym

        fixed = sorted(set(overrides) & set(INTERFACE))
        if fixed:
            raise ValueError(f"{fixed} are the host env's interface, which the switch and its experts were built for")
        kw = merged_kwargs(self.env_kwargs, overrides)  # the host's radii (e.g. its rough expert's) kept
        if self.margins is not None:  # merged: the task's overrides, and the margins' radii, which are the law's
            user = dict(overrides.get("scenario_overrides") or {})
            if "radii" in user:
                raise ValueError(f"scenario_overrides give radii, but this switch's margins {self.margins} set the "
                                 "host law's radii")
            sc = overrides.get("scenario")
            if isinstance(sc, dict):  # a scenario as its dict, as the env takes it
                sc = Scenario.from_dict(sc)
            own = sc.radii if isinstance(sc, Scenario) else None
            if own is not None and own != Radii():
                raise ValueError(f"the scenario's radii {own} are not the default radii, which this switch's margins "
                                 f"{self.margins} narrow: give it the default radii")
            host = self.env_kwargs["scenario_overrides"]
            kw["scenario_overrides"] = {**host, **user, "radii": host["radii"]}
        return gym.make(self.env_id, **kw)


def _expert(spec, side: str, folder: pathlib.Path) -> Expert:
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in ("policy", "law"):
        raise PolicyFileError(f"{side!r} must be {{'policy': file name}} or {{'law': control_params}}, got {spec!r}")
    if "policy" in spec:
        name = spec["policy"]
        if not isinstance(name, str) or not name or pathlib.PurePath(name).name != name or name.startswith("."):
            raise PolicyFileError(f"{side!r} policy must be a file name in the spec's folder (no path), got {name!r}")
        path = folder / name
        if not path.exists() and not path.is_symlink():
            raise PolicyFileError(f"{side!r} policy {name!r} not found in the spec's folder {folder}")
        if path.is_symlink() or path.resolve().parent != folder.resolve() or not path.is_file():
            raise PolicyFileError(f"{side!r} policy {name!r} must be a regular file in the spec's folder (no symlink)")
        return Expert.of_policy(pathlib.PurePath(name).stem, load_policy(path), str(path))
    if not isinstance(spec["law"], dict):
        raise PolicyFileError(f"{side!r} law must be an object of control_params fields ({{}}: the paper's gains), "
                              f"got {spec['law']!r}")
    try:
        cp = _env_objects({"control_params": spec["law"]})["control_params"]
    except (TypeError, ValueError) as err:
        raise PolicyFileError(f"{side!r} law: {err}") from err
    return Expert(f"law:{side}", cp)


def load_switched(path) -> SwitchedGainsPolicy:
    """Load a ``*.switch.json`` spec (see the module docstring); PolicyFileError on any defect, TypeError unless
    `path` is a path."""
    if not isinstance(path, (str, bytes, os.PathLike)):
        raise TypeError(f"path must be a path (str, bytes, os.PathLike), got {type(path).__name__}")
    p = pathlib.Path(os.fsdecode(os.fspath(path)))
    try:
        with open_regular(p) as f:
            raw = f.read(MAX_SPEC_BYTES + 1)
        if len(raw) > MAX_SPEC_BYTES:
            raise PolicyFileError(f"larger than {MAX_SPEC_BYTES} bytes")
        spec = json.loads(raw.decode("utf-8"))
        version = spec.get("version") if isinstance(spec, dict) else None
        if (not isinstance(spec, dict) or spec.get("format") != SPEC_FORMAT or isinstance(version, bool)
                or version != SPEC_VERSION):
            raise PolicyFileError(f"not a {SPEC_FORMAT} spec of version {SPEC_VERSION}")
        unknown = sorted(set(spec) - set(SPEC_KEYS))
        if unknown:
            raise PolicyFileError(f"unknown field(s) {unknown}; known: {list(SPEC_KEYS)}")
        rough, clean = (_expert(spec.get(k), k, p.parent) for k in ("rough", "clean"))
        third, mid = (None if spec.get(k) is None else _expert(spec[k], k, p.parent) for k in ("unswayed", "mid"))
        host = None
        if rough.policy is None:
            host = {"control_params": rough.base, "gain_filter": V.real("gain_filter", spec.get("gain_filter", 1.0),
                                                                         nonneg=True)}
        elif "gain_filter" in spec:
            raise PolicyFileError("gain_filter is the rough policy's own; a spec sets it only for a law as the rough side")

        def limit(k):
            return math.inf if spec.get(k) is None else spec[k]

        stretch = None
        if spec.get("stretch") is not None:
            st = spec["stretch"]
            if not isinstance(st, dict) or "lower" not in st:
                raise PolicyFileError(f"stretch must be an object with lower and optionally {list(STRETCH_KEYS[1:])}, "
                                      f"got {st!r}")
            if sorted(set(st) - set(STRETCH_KEYS)):
                raise PolicyFileError(f"stretch: unknown field(s) {sorted(set(st) - set(STRETCH_KEYS))}; known: "
                                      f"{list(STRETCH_KEYS)}")
            hold = st.get("fix_hold")
            if isinstance(hold, str) and hold != "episode":
                raise PolicyFileError(f"stretch fix_hold must be seconds, \"episode\" or null, got {hold!r}")
            stretch = StretchRule(st["lower"], math.inf if st.get("upper") is None else st["upper"],
                                  math.inf if hold == "episode" else hold, st.get("not_expanding", False))
        return SwitchedGainsPolicy(rough, clean, spec.get("threshold"), spec.get("gate_time", 5.0),
                                   limit("period_threshold"), host_kwargs=host, source=str(p),
                                   mismatch_threshold=limit("mismatch_threshold"), unswayed=third,
                                   force=spec.get("force"), mid=mid, rough_threshold=spec.get("rough_threshold"),
                                   stretch=stretch, guard=spec.get("guard"),
                                   guard_gains=spec.get("guard_gains", "paper"), guard_sides=spec.get("guard_sides"),
                                   margins=spec.get("margins"))
    except PolicyFileError as err:
        raise PolicyFileError(f"{p}: {err}") from err.__cause__
    except (ValueError, TypeError, KeyError, OverflowError, json.JSONDecodeError, UnicodeDecodeError, OSError,
            RecursionError) as err:
        raise PolicyFileError(f"{p}: {type(err).__name__}: {err}"[:500]) from err
