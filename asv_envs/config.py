"""One validated, JSON-round-trippable configuration of an environment (`EnvConfig`).

Every adapter (Gymnasium, PettingZoo, the SB3 vec env, the Gymnasium vector env),
the policy files, the training scripts and the benchmark build from an `EnvConfig`,
so each keyword is parsed in exactly one place:

    cfg = EnvConfig.from_kwargs(scenario="random", n_vessels=6, residual=True)
    cfg.to_json()                         # plain JSON types
    EnvConfig.from_json(cfg.to_json()) == cfg
    sim = cfg.build_sim(n_fleets=256)     # a FleetSim
    sc = cfg.draw_scenario(rng)           # a new random scenario (bounded redraws), or the fixed one

Task fields say what the fleet must do (scenario and its overrides); interface fields
say how an agent sees and drives it (time steps, action scaling, observation slots,
reward weights, rendering).
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np

from . import _validate as V
from .control.params import ControlParams
from .core.dynamics import CYBERSHIP2_LIMITS
from .task.presets import PRESET_NAMES, make_scenario
from .task.random_scenario import MAX_RANDOM_OBSTACLES, random_scenario
from .task.random_scenario import MAX_VESSELS as RANDOM_MAX_VESSELS
from .task.reward import RewardWeights
from .task.scenario import _PARTS, Disturbance, Mismatch, Scenario, Sensor

DEFAULT_RESIDUAL_SCALE = 0.5  # the residual authority where residual_scale is not given

RENDER_MODES = ("human", "rgb_array")
MAX_REDRAWS = 100  # random scenarios whose overrides make a draw infeasible are redrawn at most this often
TRANSIENT = 20.0  # [s] formation-error statistics (metrics, training logs, the benchmark) count from this time on
# [s] the paper's scenario (Peng et al. 2020, peng2020 preset): the formation is a static line from 210 s on;
# asv_envs.metrics reports the formation RMS of TRANSIENT < t <= STATIC_PHASE and of t > STATIC_PHASE
# (NaN when an episode has no step in the window, e.g. the 100 s random scenarios)
STATIC_PHASE = 210.0

# what each keyword means, for the generated kwargs table: name -> (default shown, meaning)
KWARG_DOCS = {
    "scenario": ('"peng2020"', 'preset name ("peng2020", "peng2020-saturated", "random") or a `Scenario`'),
    "n_vessels": ("5", 'fleet size for scenario="random" (a new scenario is drawn at every reset); any N >= 1'),
    "scenario_overrides": ("None", "dict of Scenario fields to replace (objects or their JSON dicts)"),
    "sensor_noise": ("None", "(position std [m], heading std [rad]) of the pose measurements"),
    "sensor_period": ("None", "seconds between pose measurements (sample and hold); None: every control_dt"),
    "disturbance": ("None", '"none", "sinusoid", "gauss_markov", "waves" or a dict of `Disturbance` fields, e.g. '
                    '{"kind": "waves", "hs": 0.03, "tp": 1.0, "direction": 0.5} (JONSWAP sea at model scale: hs [m], '
                    'tp [s], direction the waves travel to [rad]; "currents": True adds the Gauss-Markov force)'),
    "mismatch": ("None", "(mass scale, damping scale) of the plant; controllers keep the nominal model"),
    "comm": ("None", 'link model, a dict or `Comm`, e.g. {"period": 0.1, "delay": 0.2, "loss": 0.3, "burst": 4.0, '
             '"range": 30.0}; None: perfect, instantaneous exchange (the paper)'),
    "faults": ("None", "list of fault events (dicts, see the README), e.g. "
               '[{"kind": "actuator", "vessel": 2, "start": 40.0, "effectiveness": [0.5, 0.5, 0.5]}]'),
    "fault_rate": ("None", 'random scenarios: draw random faults at this rate per vessel [1/s] at every reset'),
    "dt": ("0.1", "agent step [s]"),
    "control_dt": ("0.005", "inner control and physics step [s]; dt must be a multiple"),
    "actuator_limits": ("None", 'None: the scenario\'s limits (none for "peng2020"); "none"; or three numbers [N, N, N m]'),
    "action_scale": ("None", "force of a unit normalised action [N, N, N m]; None: the CyberShip II limits 2, 2, 1.5"),
    "actuators": ('"force"', '"force" (force box, the first release), "underactuated" (force box, sway force 0; the '
                  'sway action is ignored), "cybership2" (two propellers, two rudders, bow thruster behind a QP thrust '
                  'allocation, with shaft lag and rate limits) or "cybership2-underactuated" (no bow thruster)'),
    "action_level": ('"force"', '"force": normalised tau, 3 per vessel; "actuator" (cybership2 actuators only): '
                     'normalised (n1, n2, n3, delta1, delta2), 5 per vessel'),
    "residual": ("False", "act as a correction on top of the reference law (the residual env ids set it)"),
    "residual_scale": ("0.5", "per-DOF residual authority as a fraction of the action scale (one or three numbers); "
                       "residual=True only: refused without it"),
    "residual_mode": ('"force"', 'residual action: "force" (a force correction on the law\'s clipped output) or "gains" '
                      "(gain scheduling: per-vessel factors on the law's omega, K1, K2); a zero action is the law"),
    "gain_range": ("(1/16, 2), (1/4, 4), (1/16, 2)", 'residual_mode="gains": (low, high) factors of omega, K1, K2 at '
                   "actions -1 and +1 (geometric in between, 1 at 0)"),
    "gain_filter": ("0", 'residual_mode="gains": time constant [s] of a first-order filter on the log factors '
                    "(0: the factors follow the action at once)"),
    "still_gains": ("None", 'residual_mode="gains": factors on omega, K1, K2 the law takes on top of the action\'s '
                    "where a vessel's observed formation-offset rate is 0 (its offset is still: in peng2020 every vessel "
                    "after 210 s and the centre vessel throughout; in a formation of constant size every vessel from t = 0): "
                    "a rule-based schedule, which a zero action then is; gain_range bounds only the action's part; None: none"),
    "sensor_obs": ("False", 'append the "sensor" block to each observation: the own pose receiver\'s period between '
                   "fixes [s], a no-fix flag (1 in sensor dropout) and the age [s] of the latest lost fix in the "
                   "fleet relayed to it over the links (10: none known in the last 10 s)"),
    "control_params": ("paper's", "`ControlParams` (or a dict of its fields) of the internal reference law"),
    "reference": ('"backstepping"', 'internal reference law of the residual env: "backstepping" (the paper\'s, eq. 29) or '
                  '"los" (the underactuated LOS law of `asv_envs.control.los`, sway force 0; needs residual=True, '
                  'actuators="underactuated" or "cybership2-underactuated" and no comm model or faults; the '
                  'ASVFormationUnderactuatedResidual-v0 id sets it)'),
    "los_params": ("LOSParams()", '`LOSParams` (or a dict of its fields) of reference="los"'),
    "max_vessels": ("8", "observation slots for other vessels are max_vessels - 1 (nearest first; any fleet size)"),
    "max_obstacles": ("4", "observation slots for obstacles (nearest first)"),
    "reward_weights": ("defaults", "`RewardWeights` (or a dict of its fields)"),
    "render_mode": ("None", '"rgb_array" or "human"'),
}


def _scenario_overrides(value) -> dict:
    """Validated overrides: Scenario field -> value, JSON dicts of parts turned into their dataclasses."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise TypeError(f"scenario_overrides must be a dict of Scenario fields, got {type(value).__name__}")
    names = {f.name for f in dataclasses.fields(Scenario)}
    bad = sorted(set(value) - names)
    if bad:
        raise ValueError(f"scenario_overrides has unknown Scenario field(s) {bad}; fields: {sorted(names)}")
    if "name" in value:
        raise ValueError("scenario_overrides cannot rename the scenario")
    out = {}
    for k, v in value.items():
        part = _PARTS.get(k)
        v = copy.deepcopy(v)  # the caller's lists and dicts stay theirs: a later edit must not reach the config
        out[k] = part(**v) if part is not None and isinstance(v, dict) else v
    return out


def _json_value(v):
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _json_value(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (tuple, list)):
        return [_json_value(x) for x in v]
    if isinstance(v, dict):
        return {k: _json_value(x) for k, x in v.items()}
    return v


@dataclasses.dataclass(frozen=True, eq=False)
class EnvConfig:
    """The validated keyword arguments of every env (see KWARG_DOCS and the README's table)."""

    # task
    scenario: object = "peng2020"
    n_vessels: int | None = None
    scenario_overrides: dict | None = None
    sensor_noise: tuple | None = None
    sensor_period: float | None = None
    disturbance: object = None
    mismatch: tuple | None = None
    comm: object = None
    faults: object = None
    fault_rate: float | None = None
    # interface
    dt: float = 0.1
    control_dt: float = 0.005
    actuator_limits: object = None
    action_scale: tuple | None = None
    actuators: str = "force"
    action_level: str = "force"
    residual: bool = False
    residual_scale: object = None  # None: DEFAULT_RESIDUAL_SCALE with residual=True (given without it: refused)
    residual_mode: str = "force"
    gain_range: object = None
    gain_filter: float = 0.0
    still_gains: tuple | None = None
    sensor_obs: bool = False
    control_params: ControlParams | None = None
    reference: str = "backstepping"
    los_params: object = None
    max_vessels: int = 8
    max_obstacles: int = 4
    reward_weights: RewardWeights | None = None
    render_mode: str | None = None

    @classmethod
    def from_kwargs(cls, **kwargs) -> "EnvConfig":
        """An EnvConfig from env keyword arguments; an unknown keyword is a TypeError naming it."""
        names = [f.name for f in dataclasses.fields(cls)]
        bad = sorted(set(kwargs) - set(names))
        if bad:
            raise TypeError(f"unknown keyword argument(s) {bad}; known: {names}")
        return cls(**kwargs)

    def __post_init__(self):
        s = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        sc = self.scenario
        if isinstance(sc, dict):
            sc = Scenario.from_dict(sc)
        if isinstance(sc, str):
            if sc not in PRESET_NAMES:
                raise ValueError(f"unknown scenario {sc!r}; known: {list(PRESET_NAMES)} or a Scenario object")
        elif not isinstance(sc, Scenario):
            raise TypeError(f"scenario must be a preset name or a Scenario, got {type(sc).__name__}")
        s("scenario", sc)
        if self.n_vessels is not None:
            if sc != "random":
                raise ValueError("n_vessels applies only to scenario='random'")
            s("n_vessels", V.integer("n_vessels", self.n_vessels, 1, RANDOM_MAX_VESSELS))
        s("scenario_overrides", _scenario_overrides(self.scenario_overrides) or None)
        if self.sensor_noise is not None:
            s("sensor_noise", V.vector("sensor_noise", self.sensor_noise, 2, nonneg=True))
        if self.sensor_period is not None:
            s("sensor_period", V.real("sensor_period", self.sensor_period, positive=True))
        d = self.disturbance
        if isinstance(d, str):
            d = Disturbance(kind=d)
        elif isinstance(d, dict):
            d = Disturbance(**d)
        elif d is not None and not isinstance(d, Disturbance):
            raise TypeError(f"disturbance must be a kind name, a dict of Disturbance fields or a Disturbance, got {d!r}")
        s("disturbance", d)
        if self.mismatch is not None:
            s("mismatch", V.vector("mismatch", self.mismatch, 2, positive=True))
        from .core.comm import as_comm

        s("comm", as_comm(self.comm))
        if self.faults is not None:
            if isinstance(self.faults, (str, bytes, dict)) or not hasattr(self.faults, "__iter__"):
                raise TypeError(f"faults must be a list of dict events, got {type(self.faults).__name__}")
            # copied (the caller's dicts stay theirs); checked against the scenario (vessels, edges) when it is built
            s("faults", tuple(copy.deepcopy(list(self.faults))))
        if self.fault_rate is not None:
            if not self.is_random:
                raise ValueError("fault_rate applies only to scenario='random' (give scheduled faults with faults=[...])")
            s("fault_rate", V.real("fault_rate", self.fault_rate, nonneg=True))
        s("dt", V.real("dt", self.dt, positive=True))
        s("control_dt", V.real("control_dt", self.control_dt, positive=True))
        lim = self.actuator_limits
        if isinstance(lim, str):
            if lim not in ("scenario", "none"):
                raise ValueError(f"actuator_limits must be 'scenario', 'none' or three positive numbers, got {lim!r}")
        elif lim is not None:
            lim = V.vector("actuator_limits", lim, 3, positive=True)
        s("actuator_limits", lim)
        if self.action_scale is not None:
            s("action_scale", V.vector("action_scale", self.action_scale, 3, positive=True))
        s("residual", V.flag("residual", self.residual))
        s("sensor_obs", V.flag("sensor_obs", self.sensor_obs))
        rs = self.residual_scale
        if rs is not None:
            try:
                scalar = np.ndim(rs) == 0
            except ValueError:  # a ragged sequence
                raise ValueError(f"residual_scale must be one or three non-negative finite numbers, got {rs!r}") from None
            s("residual_scale", V.real("residual_scale", rs, nonneg=True) if scalar
              else V.vector("residual_scale", rs, 3, nonneg=True))
            if not self.residual:
                raise ValueError(f"residual_scale={rs!r} applies only to residual=True (the residual env ids): a pure-RL "
                                 "action is the force itself")
            if np.all(np.asarray(self.residual_scale) == DEFAULT_RESIDUAL_SCALE):
                s("residual_scale", None)  # the default given: stored as not given (equality, to_json, replace)
        from .sim.fleet_sim import RESIDUAL_MODES, check_gain_range, check_still_gains

        s("residual_mode", V.choice("residual_mode", self.residual_mode, RESIDUAL_MODES, what="residual mode"))
        if self.residual_mode == "gains" and not self.residual:
            raise ValueError('residual_mode="gains" schedules the reference law\'s gains: it needs residual=True '
                             "(the ASVFormationResidual-v0 id)")
        s("gain_filter", V.real("gain_filter", self.gain_filter, nonneg=True))
        if self.gain_filter and self.residual_mode != "gains":
            raise ValueError("gain_filter applies only to residual_mode='gains'")
        if self.gain_range is not None:
            s("gain_range", tuple(tuple(float(x) for x in row) for row in check_gain_range(self.gain_range)))
            if self.residual_mode != "gains":
                raise ValueError("gain_range applies only to residual_mode='gains'")
        if self.still_gains is not None:
            s("still_gains", tuple(float(x) for x in check_still_gains(self.still_gains)))
            if self.residual_mode != "gains":
                raise ValueError("still_gains applies only to residual_mode='gains'")
        from .core.actuation import actuator_setup

        actuator_setup(self.actuators, self.action_level)  # ValueError naming actuators / action_level
        if self.residual_mode == "gains" and self.action_level != "force":
            raise ValueError("residual_mode='gains' acts on the law's gains: use action_level='force' with it "
                             f"(got action_level={self.action_level!r})")
        rs = self.residual_scale
        if self.action_level == "actuator" and self.residual and hasattr(rs, "__len__") and len(set(rs)) > 1:
            raise ValueError("residual_scale must be one number with action_level='actuator' (it scales the residual "
                             f"on all five actuator commands), got {rs!r}")
        cp = self.control_params
        if isinstance(cp, dict):
            cp = ControlParams(**cp)
        if cp is not None and not isinstance(cp, ControlParams):
            raise TypeError(f"control_params must be a ControlParams or a dict of its fields, got {type(cp).__name__}")
        s("control_params", cp)
        from .sim.fleet_sim import check_reference

        _, lp = check_reference(self.reference, self.los_params, self.residual, self.residual_mode, self.actuators)
        s("los_params", None if lp is None or lp == _default_los() else lp)
        s("max_vessels", V.integer("max_vessels", self.max_vessels, 1, 4096))
        s("max_obstacles", V.integer("max_obstacles", self.max_obstacles, 0, 4096))
        rw = self.reward_weights
        if isinstance(rw, dict):
            rw = RewardWeights(**rw)
        if rw is not None and not isinstance(rw, RewardWeights):
            raise TypeError(f"reward_weights must be a RewardWeights or a dict of its fields, got {type(rw).__name__}")
        s("reward_weights", rw)
        if self.render_mode is not None and self.render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES} or None, got {self.render_mode!r}")
        n_inner = self.dt / self.control_dt
        if not (math.isfinite(n_inner) and round(n_inner) >= 1 and abs(round(n_inner) * self.control_dt - self.dt) <= 1e-6 * self.dt):
            raise ValueError(f"dt = {self.dt} must be a positive integer multiple of control_dt = {self.control_dt}")
        object.__setattr__(self, "_first", self._make_first())
        if self.reference == "los" and (self._first.comm is not None or len(self._first.faults) > 0 or self.fault_rate):
            check_reference(self.reference, self.los_params, self.residual, self.residual_mode, self.actuators, True)

    @property
    def action_size(self) -> int:
        """Action entries per vessel: 3 (force level) or 5 (actuator level)."""
        return 5 if self.action_level == "actuator" else 3

    # -- scenarios --------------------------------------------------------------------
    @property
    def is_random(self) -> bool:
        return isinstance(self.scenario, str) and self.scenario == "random"

    def overrides(self) -> dict:
        """Scenario fields to replace, from scenario_overrides and the plain keywords."""
        out = dict(self.scenario_overrides or {})
        if self.sensor_noise is not None or self.sensor_period is not None:
            pos, head = (0.0, 0.0) if self.sensor_noise is None else self.sensor_noise
            out["sensor"] = Sensor(position_noise=pos, heading_noise=head, period=self.sensor_period)
        if self.disturbance is not None:
            out["disturbance"] = self.disturbance
        if self.mismatch is not None:
            out["mismatch"] = Mismatch(mass_scale=self.mismatch[0], damping_scale=self.mismatch[1])
        if self.comm is not None:
            out["comm"] = self.comm
        if self.faults is not None:
            out["faults"] = self.faults
        return out

    def _make_first(self) -> Scenario:
        if self.is_random:
            return self._draw(np.random.default_rng(0))
        return make_scenario(self.scenario, **self.overrides())

    @property
    def first_scenario(self) -> Scenario:
        """The scenario that fixes the spaces (for "random": the draw of seed 0)."""
        return self._first

    @property
    def fleet_size(self) -> int:
        return self._first.n_vessels

    def _draw(self, rng) -> Scenario:
        n = 5 if self.n_vessels is None else self.n_vessels
        ov = self.overrides()
        err = None
        for _ in range(MAX_REDRAWS if ov else 1):
            sc = random_scenario(n_vessels=n, rng=rng)
            if self.fault_rate:  # seeded random faults of this draw
                from .task.faults import random_faults

                sc = sc.replace(faults=random_faults(rng, sc.n_vessels, sc.edges, sc.duration, self.fault_rate))
            if not ov:
                return sc
            try:
                return sc.replace(**ov)
            except ValueError as e:  # these overrides make this draw infeasible: draw again
                err = e
        raise ValueError(f"scenario_overrides {sorted(ov)} made {MAX_REDRAWS} random draws in a row infeasible "
                         f"(last: {err}); the overrides are incompatible with random scenarios of {n} vessels")

    def draw_scenario(self, rng) -> Scenario:
        """A new random scenario from rng (redrawn while the overrides make it infeasible), else the fixed one."""
        return self._draw(rng) if self.is_random else self._first

    @property
    def effective_residual_scale(self):
        """The residual authority the sim uses: `residual_scale`, or DEFAULT_RESIDUAL_SCALE where it is None."""
        return effective_residual_scale(self.residual_scale)

    # -- building -----------------------------------------------------------------------
    def sim_settings(self):
        """The `SimSettings` of these interface fields."""
        from .sim.fleet_sim import SimSettings

        return SimSettings(dt=self.dt, control_dt=self.control_dt,
                           actuator_limits="scenario" if self.actuator_limits is None else self.actuator_limits,
                           action_scale=CYBERSHIP2_LIMITS if self.action_scale is None else self.action_scale,
                           actuators=self.actuators, action_level=self.action_level, residual=self.residual,
                           residual_scale=self.effective_residual_scale, residual_mode=self.residual_mode,
                           gain_range=self.gain_range, gain_filter=self.gain_filter, still_gains=self.still_gains,
                           sensor_obs=self.sensor_obs, control_params=self.control_params,
                           reference=self.reference, los_params=self.los_params, max_vessels=self.max_vessels,
                           max_obstacles=self.max_obstacles, reward_weights=self.reward_weights)

    def build_sim(self, n_fleets: int = 1, parallel=None):
        """A FleetSim of n_fleets copies of the first scenario."""
        from .sim.fleet_sim import FleetSim

        n_fleets = V.integer("n_fleets", n_fleets, 1, 1 << 20)
        return FleetSim([self._first] * n_fleets, self.sim_settings(), parallel=parallel,
                        obstacle_capacity=MAX_RANDOM_OBSTACLES if self.is_random else 0)

    # -- JSON ---------------------------------------------------------------------------
    def to_json(self) -> dict:
        """The non-default fields as plain JSON types (a Scenario object as its to_dict())."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None or (f.default is not dataclasses.MISSING and _same(v, f.default)):
                continue
            out[f.name] = v.to_dict() if isinstance(v, Scenario) else _json_value(v)
        return out

    @classmethod
    def from_json(cls, d: dict) -> "EnvConfig":
        """The EnvConfig of `to_json` output (or any JSON dict of env keyword arguments)."""
        if not isinstance(d, dict):
            raise TypeError(f"an EnvConfig JSON must be a dict, got {type(d).__name__}")
        return cls.from_kwargs(**d)

    def replace(self, **changes) -> "EnvConfig":
        return EnvConfig.from_kwargs(**{**{f.name: getattr(self, f.name) for f in dataclasses.fields(self)}, **changes})

    def __eq__(self, other):
        return isinstance(other, EnvConfig) and self.to_json() == other.to_json()

    __hash__ = None


def effective_residual_scale(value):
    """A residual_scale keyword as the sim reads it: DEFAULT_RESIDUAL_SCALE where it is None (not given)."""
    return DEFAULT_RESIDUAL_SCALE if value is None else value


def _default_los():
    from .control.los import LOSParams

    return LOSParams()


def _same(a, b) -> bool:
    try:
        return bool(a == b)
    except Exception:
        return False


def kwargs_table() -> str:
    """The Markdown table of the env keyword arguments (README, env docstrings), from the config."""
    rows = ["| argument | default | meaning |", "|---|---|---|"]
    for f in dataclasses.fields(EnvConfig):
        default, meaning = KWARG_DOCS[f.name]
        rows.append(f"| {f.name} | {default} | {meaning} |")
    return "\n".join(rows)
