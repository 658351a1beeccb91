"""Held-out evaluation cases of the controller benchmark.

Every case is a named, frozen `Case`: the task keyword arguments of
`asv_envs.envs.ASVFormationEnv` (scenario, sensor noise, disturbance, plant
mismatch, ...), a duration and a tuple of episode seeds. The controller adds
its own *interface* keywords (residual or pure env, dt, control_params, ...),
so every controller meets exactly the same episodes.

Seeds: policies are trained on seeds < 1000 (`TRAINING_SEED_LIMIT`); the
benchmark evaluates on seeds >= 10_000 (`EVAL_SEED_BASE`) and `make_suite`
refuses anything lower unless explicitly allowed (gain tuning uses training
seeds on purpose, see `tune_gains.py`). A seed fixes everything random in an
episode: the environment's generator (`env.reset(seed=seed)`: sensor noise,
Gauss-Markov forces and, for ``scenario="random"``, the scenario itself) and a
separate generator for the per-episode quantities of the harness
(``np.random.default_rng([seed, k])``): the initial-pose jitter of the
peng2020 cases (k = 1) and the fleet size of the random case (k = 2).

Cases (the paper's cases keep its 250 s; one factor at a time, on top of the
saturated scenario unless named otherwise):

| case | what changes |
|---|---|
| nominal | peng2020: no actuator limit (`actuator_limits="none"`), sinusoidal disturbance |
| saturated | peng2020-saturated: CyberShip II limits 2 N, 2 N, 1.5 N m |
| noise | saturated + pose noise 0.01 m / 0.005 rad at every control step |
| mismatch-heavy | saturated, plant mass and damping x 1.2 (controller keeps nominal) |
| mismatch-light | saturated, plant mass and damping x 0.8 |
| currents | saturated, Gauss-Markov forces sigma (1.0, 1.0, 0.5) N, N, N m, tau_c 10 s, bias (0.5, -0.3, 0) instead of the sinusoid (peaks beyond the 2 N limit) |
| low-rate | saturated, poses measured every 0.1 s (20 control steps, sample and hold) |
| random | `random_scenario`: 3-8 vessels drawn from the seed, random tree graph, formation, path, 0-4 obstacles, disturbance and noise level; 100 s (shortened from 150 s) |
| waves-moderate | saturated, a JONSWAP sea (gamma 3.3) instead of the sinusoid: hs 0.03 m, tp 1.0 s at model scale (Froude 1:70: Hs 2.1 m, Tp 8.4 s, a moderate sea), travelling at 3 pi / 4 rad, abeam of the path (heading pi / 4); a new sea from every episode seed |
| waves-rough | the same with hs 0.05 m, tp 1.2 s (Hs 3.5 m, Tp 10.0 s, a rough sea) |

The peng2020 cases start from the paper's initial poses plus a small jitter
(uniform +-0.3 m in x and y, +-0.1 rad heading, redrawn until feasible), so that
episodes differ even where the case has no noise; seed-for-seed the jitter is
the same in every peng2020 case and for every controller.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from asv_envs.scenarios import make_scenario

TRAINING_SEED_LIMIT = 1000  # training (RL, gain tuning) uses seeds < 1000
EVAL_SEED_BASE = 10_000  # evaluation seeds are >= 10_000
PAPER_DURATION = 250.0  # [s]
RANDOM_DURATION = 100.0  # [s] random case, shortened from the generator's 150 s
INIT_JITTER = (0.3, 0.1)  # ([m] x/y, [rad] heading) half-widths of the uniform initial-pose jitter
NOISE = (0.01, 0.005)  # ([m], [rad]) pose-noise std of the noisy cases (spec section 5)
CURRENTS = {"kind": "gauss_markov", "sigma": (1.0, 1.0, 0.5), "tau_c": 10.0, "bias": (0.5, -0.3, 0.0)}
LOW_RATE_PERIOD = 0.1  # [s]
# communication and faults (the regimes where the law's assumptions break)
COMM_LOSS = {"period": 0.1, "delay": 0.2, "loss": 0.3}  # 10 Hz packets, 0.2 s delay, 30 % independent loss
COMM_BURST = {"period": 0.1, "delay": 0.05, "loss": 0.3, "burst": 4.0}  # bursts of 4 lost packets on average
GNSS_OUTAGE = [{"kind": "sensor_dropout", "vessel": 1, "start": 60.0, "end": 80.0}]
THRUST_LOSS = [{"kind": "actuator", "vessel": 2, "start": 40.0, "effectiveness": [0.5, 0.5, 0.5]}]
VESSEL_LOST = [{"kind": "vessel_lost", "vessel": 4, "start": 100.0}]
CURRENT_STEP = [{"kind": "current_step", "start": 120.0, "force": [0.5, -0.3, 0.0]}]
# waves (model scale; Froude scaling at 1:70 gives Hs = 70 hs, Tp = sqrt(70) tp): beam seas on the path, heading pi / 4
WAVES_DIRECTION = 3 * math.pi / 4  # [rad] where the waves travel to
WAVES_MODERATE = {"kind": "waves", "hs": 0.03, "tp": 1.0, "direction": WAVES_DIRECTION}  # Hs 2.1 m, Tp 8.4 s
WAVES_ROUGH = {"kind": "waves", "hs": 0.05, "tp": 1.2, "direction": WAVES_DIRECTION}  # Hs 3.5 m, Tp 10.0 s


@dataclasses.dataclass(frozen=True)
class Case:
    """One evaluation case.

    Attributes:
        name: short identifier (CSV and table rows).
        env_kwargs: task keyword arguments of `ASVFormationEnv` (JSON-serialisable).
        duration: episode length [s] (truncation).
        seeds: episode seeds, the same for every controller.
        description: one line for the tables.
        init_jitter: (position [m], heading [rad]) half-widths of the initial-pose
            jitter, or None to start from the scenario's own poses.
        random_fleet: draw the fleet size 3-8 from the seed (scenario="random").
    """

    name: str
    env_kwargs: dict
    duration: float
    seeds: tuple
    description: str = ""
    init_jitter: tuple | None = None
    random_fleet: bool = False

    def __post_init__(self):
        if not self.name or not self.seeds:
            raise ValueError("Case needs a name and at least one seed")
        if not (self.duration > 0 and math.isfinite(self.duration)):
            raise ValueError(f"Case {self.name!r}: duration must be positive, got {self.duration}")
        bad = set(self.env_kwargs) - TASK_KEYS
        if bad:
            raise ValueError(f"Case {self.name!r}: {sorted(bad)} are not task keywords; known: {sorted(TASK_KEYS)}")
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))

    def episode(self, seed: int):
        """Environment keywords and reset options of one episode.

        Returns:
            (env_kwargs dict, reset options dict or None). The scenario duration is
            set to `self.duration`; for the random case `n_vessels` is drawn here.
        """
        kw = dict(self.env_kwargs)
        over = dict(kw.pop("scenario_overrides", None) or {})
        over["duration"] = float(self.duration)
        kw["scenario_overrides"] = over
        options = None
        if self.random_fleet:
            kw["n_vessels"] = int(np.random.default_rng([seed, 2]).integers(3, 9))
        elif self.init_jitter is not None:
            options = {"eta": jittered_poses(kw.get("scenario", "peng2020"), seed, self.init_jitter)}
        return kw, options


TASK_KEYS = frozenset({"scenario", "sensor_noise", "sensor_period", "disturbance", "mismatch", "scenario_overrides",
                       "n_vessels", "actuator_limits", "comm", "faults", "actuators"})


def jittered_poses(scenario: str, seed: int, jitter=INIT_JITTER) -> np.ndarray:
    """The scenario's initial poses plus a seeded uniform jitter, (N, 3) [m, m, rad]; always feasible."""
    sc = make_scenario(scenario)
    rng = np.random.default_rng([seed, 1])
    dp, dh = jitter
    for _ in range(100):
        eta = sc.initial_eta.copy()
        eta[:, :2] += rng.uniform(-dp, dp, size=(sc.n_vessels, 2))
        eta[:, 2] += rng.uniform(-dh, dh, size=sc.n_vessels)
        p = eta[:, :2]
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)[np.triu_indices(sc.n_vessels, 1)]
        if d.min() > sc.radii.R_bar:  # keep the paper's "no pair starts inside R_bar"
            try:
                sc.check_pose_feasible(eta)
            except ValueError:
                continue
            return eta
    raise RuntimeError(f"no feasible jittered start for seed {seed}")


def _cases(seeds, random_duration=RANDOM_DURATION, paper_duration=PAPER_DURATION):
    sat = {"scenario": "peng2020-saturated"}
    j = INIT_JITTER
    return [
        Case("nominal", {"scenario": "peng2020", "actuator_limits": "none"}, paper_duration, seeds, "peng2020, no actuator limit", j),
        Case("saturated", dict(sat), paper_duration, seeds, "peng2020-saturated (2 N, 2 N, 1.5 N m)", j),
        Case("noise", {**sat, "sensor_noise": NOISE}, paper_duration, seeds,
             f"saturated + pose noise {NOISE[0]} m / {NOISE[1]} rad", j),
        Case("mismatch-heavy", {**sat, "mismatch": (1.2, 1.2)}, paper_duration, seeds,
             "saturated, plant mass and damping x1.2", j),
        Case("mismatch-light", {**sat, "mismatch": (0.8, 0.8)}, paper_duration, seeds,
             "saturated, plant mass and damping x0.8", j),
        Case("currents", {**sat, "disturbance": dict(CURRENTS)}, paper_duration, seeds,
             "saturated, Gauss-Markov currents sigma 1.0/1.0/0.5, tau_c 10 s, bias 0.5/-0.3/0", j),
        Case("low-rate", {**sat, "sensor_period": LOW_RATE_PERIOD}, paper_duration, seeds,
             f"saturated, poses every {LOW_RATE_PERIOD} s", j),
        Case("random", {"scenario": "random"}, random_duration, seeds,
             f"random fleets of 3-8, graphs, paths, obstacles ({random_duration:g} s)", random_fleet=True),
        Case("comm-loss", {**sat, "comm": dict(COMM_LOSS)}, paper_duration, seeds,
             "saturated, links at 10 Hz, 0.2 s delay, 30 % packet loss", j),
        Case("comm-burst", {**sat, "comm": dict(COMM_BURST)}, paper_duration, seeds,
             "saturated, links at 10 Hz, 0.05 s delay, 30 % loss in bursts of 4", j),
        Case("gnss-outage", {**sat, "faults": list(GNSS_OUTAGE)}, paper_duration, seeds,
             "saturated, vessel 1 without pose measurements 60-80 s", j),
        Case("thrust-loss", {**sat, "faults": list(THRUST_LOSS)}, paper_duration, seeds,
             "saturated, vessel 2 at 50 % thrust from 40 s", j),
        Case("vessel-lost", {**sat, "faults": list(VESSEL_LOST)}, paper_duration, seeds,
             "saturated, vessel 4 lost at 100 s (drifts, stays an obstacle)", j),
        Case("current-step", {**sat, "faults": list(CURRENT_STEP)}, paper_duration, seeds,
             "saturated, a current step of 0.5/-0.3/0 N at 120 s", j),
        Case("waves-moderate", {**sat, "disturbance": dict(WAVES_MODERATE)}, paper_duration, seeds,
             "saturated, JONSWAP beam sea hs 0.03 m, tp 1.0 s (1:70 of Hs 2.1 m, Tp 8.4 s)", j),
        Case("waves-rough", {**sat, "disturbance": dict(WAVES_ROUGH)}, paper_duration, seeds,
             "saturated, JONSWAP beam sea hs 0.05 m, tp 1.2 s (1:70 of Hs 3.5 m, Tp 10.0 s)", j),
        Case("cybership2-thrusters", {**sat, "actuators": "cybership2"}, paper_duration, seeds,
             "saturated, CyberShip II propellers, rudders and bow thruster (thrust allocation, shaft lag, rate limits)", j),
        Case("underactuated", {**sat, "actuators": "underactuated"}, paper_duration, seeds,
             "saturated, no sway force (tau = X, 0, N)", j),
    ]


SUITES = ("default", "smoke")


def make_suite(name: str = "default", episodes: int = 20, seed: int = EVAL_SEED_BASE, cases=None,
               allow_training_seeds: bool = False, duration: float | None = None) -> list:
    """The list of `Case`s of a named suite.

    Args:
        name: "default" (every case above) or "smoke" (saturated and random, 1 episode
            each unless `episodes` says otherwise, 30 s).
        episodes: episodes per case; seeds are seed, seed + 1, ..., the same in every case.
        seed: first seed; must be >= EVAL_SEED_BASE unless allow_training_seeds.
        cases: optional list of case names to keep.
        duration: optional override of every case's duration [s] (smoke tests).
    """
    if name not in SUITES:
        raise ValueError(f"unknown suite {name!r}; known: {SUITES}")
    if episodes < 1:
        raise ValueError("episodes must be >= 1")
    if not allow_training_seeds and seed < EVAL_SEED_BASE:
        raise ValueError(f"evaluation seeds must be >= {EVAL_SEED_BASE} (training uses seeds < {TRAINING_SEED_LIMIT}); got {seed}")
    if allow_training_seeds and seed + episodes > TRAINING_SEED_LIMIT:
        raise ValueError(f"training seeds must stay below {TRAINING_SEED_LIMIT}; got {seed}..{seed + episodes - 1}")
    seeds = tuple(range(seed, seed + episodes))
    if name == "smoke":
        d = 30.0 if duration is None else duration
        out = [c for c in _cases(seeds, d, d) if c.name in ("saturated", "random")]
    else:
        out = _cases(seeds)
        if duration is not None:
            out = [dataclasses.replace(c, duration=float(duration)) for c in out]
    if cases:
        known = {c.name for c in out}
        bad = sorted(set(cases) - known)
        if bad:
            raise ValueError(f"unknown case(s) {bad}; suite {name!r} has {sorted(known)}")
        out = [c for c in out if c.name in cases]
    return out


def case_table(cases) -> str:
    """Markdown list of the cases (for the README)."""
    rows = ["| case | description | duration [s] | episodes | seeds |", "|---|---|---|---|---|"]
    for c in cases:
        rows.append(f"| {c.name} | {c.description} | {c.duration:g} | {len(c.seeds)} | {c.seeds[0]}-{c.seeds[-1]} |")
    return "\n".join(rows)
