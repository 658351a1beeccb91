"""The training distribution of the generalist recipe: the benchmark suite's kinds of case, widened.

Every training episode draws one *kind* uniformly from `KINDS` (the suite's cases,
`baselines/suite.py`) with its intensity drawn around (and beyond) the suite's value, and
then, independently with probability `P_EXTRA_NOISE`, pose noise on top, so that noise
is met in every regime. The draws use only the fleet's training generator (seeded
below `TRAINING_SEED_LIMIT` by the training env), never the benchmark's seeds.

| kind | what is drawn |
|---|---|
| nominal | peng2020, no actuator limit, sinusoid |
| saturated | peng2020-saturated |
| noise | position noise U(0.002, 0.02) m, heading noise = position / 2 rad |
| mismatch | mass and damping scale U(0.75, 1.25) each |
| currents | Gauss-Markov sigma U(0.3, 1.2) x (1, 1, 0.5) N, tau_c U(5, 20) s, bias U(-0.6, 0.6) N (surge, sway) |
| low-rate | pose period 0.05, 0.1 or 0.2 s |
| random | `random_scenario` of 5 vessels (graph, formation, path, obstacles, noise), 100 s |
| comm | links at 10 Hz, delay U(0, 0.3) s, loss U(0, 0.4), bursts of U(1, 6) packets half the time |
| gnss-outage | one vessel without pose measurements for U(5, 30) s, starting U(20, 200) s |
| thrust-loss | one vessel at effectiveness U(0.3, 0.8) from U(20, 150) s |
| vessel-lost | one vessel lost at U(40, 200) s |
| current-step | a current step of U(-0.6, 0.6) N (surge, sway) at U(30, 200) s |
| waves (opt-in) | a JONSWAP sea, hs U(0.02, 0.06) m, tp U(0.8, 1.4) s, travelling at U(-pi, pi) rad (the suite's two seas: hs 0.03 and 0.05 m, tp 1.0 and 1.2 s, at 3 pi / 4) |

The peng2020 kinds start from the paper's poses with the suite's uniform jitter. The *opt-in* kinds
(`OPT_IN_KINDS`) are drawn only when a kind weight names them: a recipe written before they existed draws
exactly what it drew then.
"""

from __future__ import annotations

import pathlib
import sys

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
if str(HERE.parent / "baselines") not in sys.path:
    sys.path.insert(0, str(HERE.parent / "baselines"))

import suite as suite_mod  # noqa: E402

from asv_envs.core.comm import Comm  # noqa: E402
from asv_envs.task.presets import make_scenario  # noqa: E402
from asv_envs.task.random_scenario import random_scenario  # noqa: E402
from asv_envs.task.scenario import Disturbance, Mismatch, Radii, Sensor  # noqa: E402

KINDS = ("nominal", "saturated", "noise", "mismatch", "currents", "low-rate", "random", "comm", "gnss-outage",
         "thrust-loss", "vessel-lost", "current-step")
OPT_IN_KINDS = ("waves",)  # weight 0 unless named: added after recipes v1-v9, which do not draw them
KNOWN_KINDS = KINDS + OPT_IN_KINDS
P_EXTRA_NOISE = 0.5  # probability of pose noise on top of any kind (besides "noise" and "random")
N_VESSELS = 5  # the training env's fleet size (the policy is per vessel and sees nearest-K slots)
LINKS_COMM = {"period": 0.005}  # the training env's first scenario: links on (every control step, no loss)


def _noise(rng):
    pos = float(rng.uniform(0.002, 0.02))
    return Sensor(position_noise=pos, heading_noise=pos / 2)


def draw_scenario(rng: np.random.Generator, kinds=KINDS):
    """One training scenario of a kind drawn uniformly from `kinds`, and the kind's name."""
    kind = kinds[int(rng.integers(len(kinds)))]
    if kind == "random":
        sc = random_scenario(n_vessels=N_VESSELS, rng=rng)
        return sc.replace(duration=suite_mod.RANDOM_DURATION), kind
    base = "peng2020" if kind == "nominal" else "peng2020-saturated"
    sc = make_scenario(base)
    eta0 = suite_mod.jittered_poses(base, int(rng.integers(0, suite_mod.TRAINING_SEED_LIMIT)))
    ch = {"initial_eta": eta0, "duration": suite_mod.PAPER_DURATION}
    n = sc.n_vessels
    vessel = int(rng.integers(n))
    if kind == "noise":
        ch["sensor"] = _noise(rng)
    elif kind == "mismatch":
        ch["mismatch"] = Mismatch(mass_scale=float(rng.uniform(0.75, 1.25)), damping_scale=float(rng.uniform(0.75, 1.25)))
    elif kind == "currents":
        s = float(rng.uniform(0.3, 1.2))
        ch["disturbance"] = Disturbance(kind="gauss_markov", sigma=(s, s, 0.5 * s), tau_c=float(rng.uniform(5, 20)),
                                        bias=(float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-0.6, 0.6)), 0.0))
    elif kind == "low-rate":
        ch["sensor"] = Sensor(period=float(rng.choice([0.05, 0.1, 0.2])))
    elif kind == "comm":
        burst = float(rng.uniform(1.0, 6.0)) if rng.random() < 0.5 else None
        ch["comm"] = Comm(period=0.1, delay=float(rng.uniform(0.0, 0.3)), loss=float(rng.uniform(0.0, 0.4)),
                          **({"burst": burst} if burst else {}))
    elif kind == "gnss-outage":
        start = float(rng.uniform(20, 200))
        ch["faults"] = [{"kind": "sensor_dropout", "vessel": vessel, "start": start, "end": start + float(rng.uniform(5, 30))}]
    elif kind == "thrust-loss":
        e = float(rng.uniform(0.3, 0.8))
        ch["faults"] = [{"kind": "actuator", "vessel": vessel, "start": float(rng.uniform(20, 150)), "effectiveness": [e, e, e]}]
    elif kind == "vessel-lost":
        ch["faults"] = [{"kind": "vessel_lost", "vessel": vessel, "start": float(rng.uniform(40, 200))}]
    elif kind == "current-step":
        ch["faults"] = [{"kind": "current_step", "start": float(rng.uniform(30, 200)),
                         "force": [float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-0.6, 0.6)), 0.0]}]
    elif kind == "waves":
        ch["disturbance"] = Disturbance(kind="waves", hs=float(rng.uniform(0.02, 0.06)), tp=float(rng.uniform(0.8, 1.4)),
                                        direction=float(rng.uniform(-np.pi, np.pi)))
    if kind != "noise" and rng.random() < P_EXTRA_NOISE:
        period = ch["sensor"].period if "sensor" in ch else None
        noisy = _noise(rng)
        ch["sensor"] = Sensor(position_noise=noisy.position_noise, heading_noise=noisy.heading_noise, period=period)
    return sc.replace(**ch), kind


def weighted_kinds(weights=None) -> tuple:
    """KINDS, then OPT_IN_KINDS, with kind k repeated weights[k] times (a whole number >= 0; 0 leaves it out;
    unnamed kinds of KINDS once, unnamed opt-in kinds never), for `SuiteDistribution`: a uniform draw over the
    result draws kind k with probability weights[k] / sum. A specialist trains on one kind: every other kind at 0."""
    if weights is not None and not isinstance(weights, dict):
        raise ValueError(f"kind weights must be a dict {{kind: whole number}}, got {type(weights).__name__}")
    weights = dict(weights or {})
    bad = sorted(set(weights) - set(KNOWN_KINDS))
    if bad:
        raise ValueError(f"unknown training kind(s) {bad} in the kind weights; known: {list(KNOWN_KINDS)}")
    for k, w in weights.items():
        if isinstance(w, bool) or not isinstance(w, int) or w < 0:
            raise ValueError(f"kind weight of {k!r} must be a whole number >= 0, got {w!r}")
    kinds = (tuple(k for k in KINDS for _ in range(weights.get(k, 1)))
             + tuple(k for k in OPT_IN_KINDS for _ in range(weights.get(k, 0))))
    if not kinds:
        raise ValueError("the kind weights leave no kind to draw: give at least one a weight >= 1")
    return kinds


class SuiteDistribution:
    """Callable rng -> Scenario for `FleetVecEnv(scenario_fn=...)`; counts the kinds it drew. With `radii` (a
    `Radii`, e.g. `Radii().narrowed(...)`: the law's design bands) every draw carries those radii; the draws
    themselves are unchanged (the same generator calls)."""

    def __init__(self, kinds=KINDS, radii=None):
        bad = sorted(set(kinds) - set(KNOWN_KINDS))
        if bad:
            raise ValueError(f"unknown training kind(s) {bad}; known: {list(KNOWN_KINDS)}")
        if radii is not None and not isinstance(radii, Radii):
            raise TypeError(f"radii must be None or a Radii, got {type(radii).__name__}")
        self.kinds = tuple(kinds)
        self.radii = radii
        self.counts = dict.fromkeys(self.kinds, 0)

    def __call__(self, rng):
        sc, kind = draw_scenario(rng, self.kinds)
        self.counts[kind] += 1
        return sc if self.radii is None else sc.replace(radii=self.radii)
