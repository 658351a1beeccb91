"""The batched formation task: B fleets of N vessels stepped in one compiled call.

`FleetSim` owns the named bundles of `asv_envs.core.state`: the `FleetState` of every
fleet (true poses and velocities, measured poses, the virtual leader's theta and
vartheta, the reference law's observer and TD, disturbance states), the per-fleet
`FleetTask` arrays of the scenarios and the law's `LawParams`. One call to
`FleetSim.step` advances every fleet by one agent step through the stages of
`asv_envs.sim.step`, then computes the observations (`asv_envs.task.observation`)
and the rewards (`asv_envs.task.reward`).

The Gymnasium env, the PettingZoo env and the SB3 vector env are all thin
adapters over this class (the single envs use B = 1).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import warnings

import numba
import numpy as np

from .. import _validate as va
from ..control.law import control_law
from ..control.los import LOSParams, connectivity_scale_cap
from ..control.params import ControlParams
from ..core.disturbances import gauss_markov_step
from ..core.dynamics import CYBERSHIP2_LIMITS, N_PARAMS, PRESETS
from ..core.state import (PAIR_SEARCH_MIN, DIST_KINDS, ETA_HAT, N_STATS, ST_MAX_EDGE, ST_MIN_CLEARANCE, ST_MIN_PAIR,
                          ST_SATURATION, FleetTask, LawParams, StepConfig, StepInputs, pair_search, zero_state)
from ..core.waves import N_HEADER as WAVE_HEADER
from ..task.guidance import PATH_LEN, SCALE_LEN
from ..task.observation import AGE_SCALE, GAIN_LOG_SCALE, OBS_CLIP, kernel_layout, observation_layout, observation_size, observe_fleet  # noqa: F401
from ..task import reward as task_reward
from ..task.reward import REWARD_TERMS, RewardWeights, reward_out, weight_vector
from ..task.safety import accumulate_safety, reset_safety
from ..task.scenario import MAX_HEADING, Scenario
from ..core.comm import Comm, alloc_links, delivered_ratio, reset_links
from ..core.state import NO_FIX_LOSS, PACKET_LEN, PK_FIX_LOSS, PK_POSE, PK_THETA, PK_THETA_RATE, Net
from ..task.faults import KINDS as FAULT_KINDS
from ..task.faults import alloc_fault_state, compile_faults, fault_state_at, pad_fault_table, stack_fault_tables
from ..core.actuation import ACT_DIRECT, actuator_setup
from .step import Post, finish, forked_after_openmp, los_law_stage, observe_fleets, refresh_errors, start_state, step_parallel, step_serial

MAX_RESET_COORDINATE = 1e5  # [m] reset poses beyond this are refused (far below the divergence bound)
MAX_FAULT_ROWS = 4096  # fault events of one fleet's scenario at most (the table grows to the largest loaded)


def resolve_limits(actuator_limits, scenario: Scenario) -> np.ndarray:
    """The clip limits (3,) [N, N, N m] from the actuator_limits argument: "scenario" (the
    scenario's own, inf where it has none), "none" (inf) or three positive numbers."""
    if isinstance(actuator_limits, str):
        if actuator_limits == "scenario":
            lim = scenario.actuator_limits
            return np.full(3, np.inf) if lim is None else np.array(lim, dtype=np.float64)
        if actuator_limits == "none":
            return np.full(3, np.inf)
        raise ValueError(f"actuator_limits must be 'scenario', 'none' or three positive numbers, got {actuator_limits!r}")
    if actuator_limits is None:
        return resolve_limits("scenario", scenario)
    return np.array(va.vector("actuator_limits", actuator_limits, 3, positive=True), dtype=np.float64)


def perfect_net():
    """The `net` of the paper's perfect information: None (the kernels then skip links and faults)."""
    return None


RESIDUAL_MODES = ("force", "gains")
REFERENCES = ("backstepping", "los")  # the residual env's internal reference law (keyword `reference`)
LOS_ACTUATORS = ("underactuated", "cybership2-underactuated")  # actuators reference="los" is made for


def check_reference(reference, los_params, residual, residual_mode, actuators, links=False):
    """Validated (reference, LOSParams) of the keywords `reference` and `los_params`.

    "backstepping" is the paper's law (eq. 29); "los" the underactuated LOS law of
    `asv_envs.control.los`, which needs residual=True, residual_mode="force", an underactuated
    actuator model (LOS_ACTUATORS) and the paper's perfect exchange (no comm model or faults).
    los_params: a LOSParams, a dict of its fields, or None (LOSParams()).
    """
    if not isinstance(reference, str) or reference not in REFERENCES:
        raise ValueError(f"reference must be one of {list(REFERENCES)}, got {reference!r}")
    lp = los_params
    if isinstance(lp, dict):
        bad = sorted(set(lp) - {f.name for f in dataclasses.fields(LOSParams)})
        if bad:
            raise ValueError(f"los_params has unknown LOSParams field(s) {bad}")
        lp = LOSParams(**lp)
    if lp is not None and not isinstance(lp, LOSParams):
        raise TypeError(f"los_params must be a LOSParams or a dict of its fields, got {type(lp).__name__}")
    if reference == "backstepping":
        if lp is not None:
            raise ValueError("los_params sets the gains of reference='los'; with reference='backstepping' it does nothing")
        return reference, None
    if not residual:
        raise ValueError("reference='los' is the internal reference law of the residual env: it needs residual=True "
                         "(the ASVFormationUnderactuatedResidual-v0 id); the pure env runs no law inside")
    if residual_mode != "force":
        raise ValueError(f"reference='los' needs residual_mode='force' (residual_mode={residual_mode!r} schedules the "
                         "paper's law's gains)")
    if actuators not in LOS_ACTUATORS:
        raise ValueError(f"reference='los' is the law of an underactuated fleet (no sway force): it needs actuators in "
                         f"{list(LOS_ACTUATORS)}, got actuators={actuators!r}")
    if links:
        raise ValueError("reference='los' uses the paper's perfect exchange (every measured pose): it cannot run with "
                         "a comm model or faults")
    return reference, LOSParams() if lp is None else lp
# default factors of the "gains" mode at actions -1 and +1: omega and K2 down to 1/16 (a quieter
# observer and a softer kinetic law, where the measurement noise dominates) and up to 2; K1 x 1/4 .. 4
GAIN_RANGE = ((1.0 / 16.0, 2.0), (0.25, 4.0), (1.0 / 16.0, 2.0))


def _all_real(items) -> bool:
    """Every entry of a flat sequence a real number (int, float or numpy real; not bool, str or None)."""
    return all(isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))
               for x in items)


def check_gain_range(value) -> np.ndarray:
    """The (3, 2) array of validated (low, high) factors of omega, K1 and K2 (None: GAIN_RANGE)."""
    r = np.array(GAIN_RANGE if value is None else value, dtype=object)
    try:
        r = np.asarray(r.tolist(), dtype=np.float64) if _all_real(r.ravel()) else None
    except (TypeError, ValueError):
        r = None
    if r is None:  # a string, a bool or a ragged list: refused, never coerced
        raise ValueError(f"gain_range must be three (low, high) pairs of numbers for omega, K1, K2, got {value!r}")
    if r.shape != (3, 2):
        raise ValueError(f"gain_range must be three (low, high) pairs for omega, K1, K2, got shape {r.shape}")
    if not (np.isfinite(r).all() and (r[:, 0] > 0).all() and (r[:, 0] <= 1).all() and (r[:, 1] >= 1).all()):
        raise ValueError(f"gain_range needs finite 0 < low <= 1 <= high for each of omega, K1, K2, got {r.tolist()}")
    return r


def gain_factors(action, gain_range) -> np.ndarray:
    """Factors on (omega, K1, K2) of normalised actions in [-1, 1], (..., 3) -> (..., 3).

    Geometric in the action, exactly 1 at a = 0 (the base gains): high**a for a >= 0,
    low**(-a) for a < 0; a = -1 gives `low`, a = +1 `high`.
    """
    lo, hi = gain_range[:, 0], gain_range[:, 1]
    return np.where(action >= 0.0, hi ** action, lo ** (-action))


def check_still_gains(value) -> np.ndarray:
    """The (3,) array of validated `still_gains` factors on omega, K1, K2 (real, finite, > 0; no bools).

    The factors multiply the action's, so the product may leave `gain_range`, which bounds the
    action's part only."""
    items = list(value) if isinstance(value, (list, tuple, np.ndarray)) else None
    if items is None or len(items) != 3 or not _all_real(items):  # no bools, no strings
        raise ValueError(f"still_gains must be three factors (numbers) on omega, K1, K2, got {value!r}")
    try:
        f = np.asarray(items, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"still_gains must be three real factors on omega, K1, K2, got {value!r}") from None
    if not (np.isfinite(f).all() and (f > 0).all()):
        raise ValueError(f"still_gains must be three finite factors > 0 on omega, K1, K2, got {value!r}")
    return f


def gain_action(factors, gain_range) -> np.ndarray:
    """The normalised action whose `gain_factors` are `factors` on (omega, K1, K2), (..., 3) -> (..., 3).

    The inverse of `gain_factors`: log(f) / log(high) for f >= 1, -log(f) / log(low) for f < 1.
    Raises ValueError unless every factor is finite and within its (low, high) of `gain_range`
    (validated by `check_gain_range`).
    """
    r = check_gain_range(gain_range)
    f = np.asarray(factors, dtype=np.float64)
    lo, hi = r[:, 0], r[:, 1]
    if f.shape[-1:] != (3,) or not (np.isfinite(f).all() and (f >= lo).all() and (f <= hi).all()):
        raise ValueError(f"gain factors must be finite (omega, K1, K2) factors within gain_range {r.tolist()}, got {f.tolist()}")
    with np.errstate(divide="ignore", invalid="ignore"):  # a bound of 1 divides by log(1) = 0 in a branch not taken
        a = np.where(f > 1.0, np.log(f) / np.log(hi), -np.log(f) / np.log(lo))
    return np.where(f == 1.0, 0.0, a)


def _ctrl_params(control_params):
    if control_params is None:
        return ControlParams()
    if not isinstance(control_params, ControlParams):
        raise TypeError(f"control_params must be a ControlParams, got {type(control_params).__name__}")
    return control_params


@dataclasses.dataclass(frozen=True)
class SimSettings:
    """How a `FleetSim` steps, acts, observes and rewards (the interface fields of `EnvConfig`,
    which builds them: `EnvConfig.sim_settings`). Checked when a FleetSim is built from them.

    Fields:
        dt: agent step [s]; control_dt: inner control/physics step [s]; dt must be a multiple.
        actuator_limits: "scenario" (the scenario's own limits; none if it has none), "none",
            or 3 numbers [N, N, N m].
        action_scale: force of a unit normalised action, 3 numbers [N, N, N m]
            (default: the CyberShip II limits 2, 2, 1.5), independent of the limits.
        residual: run the reference law inside and treat actions as corrections.
        residual_scale: per-DOF residual authority as a fraction of the action scale.
        control_params: ControlParams of the reference law (residual mode and its observations).
        residual_mode: what a residual action does: "force" (a force correction on top of the law's
            clipped output) or "gains" (gain scheduling: factors on the law's omega, K1 and K2 per
            vessel and step, see `gain_factors`); a zero action is exactly the reference law in both.
        gain_range: ((low, high) of omega, (low, high) of K1, (low, high) of K2), 0 < low <= 1 <= high:
            the factors that actions -1 and +1 give in the "gains" mode.
        gain_filter: time constant [s] of a first-order filter on the log of the factors in the
            "gains" mode (0: the factors follow the action at once). Smooth schedules keep the
            observer's time-varying bandwidth from exciting it (fast switching of omega made the
            unlimited-actuator case diverge in training).
        still_gains: None, or factors on (omega, K1, K2) the "gains" mode multiplies into the action's
            (before the filter) for each vessel whose formation-offset rate in the observation the
            action was chosen on is exactly 0 (its offset is still: in peng2020 after 210 s, and
            throughout for the centre vessel, whose offset is 0; in a formation of constant size,
            every vessel from t = 0). A zero action is then this rule-based schedule. `gain_range`
            bounds the action's factors only, not the product.
        sensor_obs: append the "sensor" block to the observation: each vessel's pose receiver period
            (the time between its fixes), a no-fix flag (sensor dropout) and the age of the latest lost
            fix in the fleet that has reached it over the links; see `observation_layout`.
        max_vessels, max_obstacles: observation slots (nearest first; any fleet size fits).
        reward_weights: RewardWeights.
        actuators: "force" (the force box), "underactuated" (the force box, sway force 0),
            "cybership2" (propellers, rudders and bow thruster behind a thrust allocation) or
            "cybership2-underactuated" (no bow thruster); see `asv_envs.core.actuation`.
        action_level: "force" (normalised tau, 3 per vessel) or "actuator" (normalised shaft
            speeds and rudder angles, 5 per vessel; cybership2 actuators only).
        reference: the residual mode's internal reference law: "backstepping" (the paper's, eq. 29)
            or "los" (the underactuated LOS law of `asv_envs.control.los`; needs residual=True and
            actuators "underactuated" or "cybership2-underactuated"; see `check_reference`).
        los_params: LOSParams (or a dict of its fields) of reference="los"; None: LOSParams().
    """

    dt: float = 0.1
    control_dt: float = 0.005
    actuator_limits: object = "scenario"
    action_scale: object = None
    actuators: str = "force"
    action_level: str = "force"
    residual: bool = False
    residual_scale: object = (0.5, 0.5, 0.5)
    residual_mode: str = "force"
    gain_range: object = None
    gain_filter: float = 0.0
    still_gains: object = None
    sensor_obs: bool = False
    control_params: object = None
    reference: str = "backstepping"
    los_params: object = None
    max_vessels: int = 8
    max_obstacles: int = 4
    reward_weights: object = None


class FleetSim:
    """B fleets of the same size N, each with its own scenario, stepped together.

    Args:
        scenarios: list of B Scenarios with the same number of vessels.
        parallel: use the multi-threaded kernel (default: B >= 16).
        obstacle_capacity: obstacle slots to hold at least (scenarios drawn later may have more obstacles).
        settings: `SimSettings` (default: SimSettings()).
    """

    def __init__(self, scenarios, settings=None, *, parallel=None, obstacle_capacity=0):
        settings = SimSettings() if settings is None else settings
        if not isinstance(settings, SimSettings):
            raise TypeError(f"settings must be a SimSettings, got {type(settings).__name__}")
        self.settings = settings
        ss = settings  # read by name (an unpacking in field order would break silently if the fields were reordered)
        dt, control_dt, actuator_limits, action_scale = ss.dt, ss.control_dt, ss.actuator_limits, ss.action_scale
        actuators, action_level, residual, residual_scale = ss.actuators, ss.action_level, ss.residual, ss.residual_scale
        residual_mode, gain_range, gain_filter = ss.residual_mode, ss.gain_range, ss.gain_filter
        control_params = ss.control_params
        reference, los_params, max_vessels, max_obstacles = ss.reference, ss.los_params, ss.max_vessels, ss.max_obstacles
        reward_weights = ss.reward_weights
        scenarios = list(scenarios)
        if not scenarios or not all(isinstance(s, Scenario) for s in scenarios):
            raise ValueError("FleetSim needs a non-empty list of Scenario objects")
        n = scenarios[0].n_vessels
        if any(s.n_vessels != n for s in scenarios):
            raise ValueError("all scenarios of a FleetSim must have the same number of vessels")
        dt = va.real("dt", dt, positive=True)
        control_dt = va.real("control_dt", control_dt, positive=True)
        n_inner = round(dt / control_dt)
        if n_inner < 1 or abs(n_inner * control_dt - dt) > 1e-6 * dt:
            raise ValueError(f"dt = {dt} must be a positive integer multiple of control_dt = {control_dt}")
        if n_inner > 100000:
            raise ValueError(f"dt / control_dt = {n_inner} inner steps per agent step is more than 100000")
        if va._is_bool(residual_scale) or isinstance(residual_scale, (int, float, np.integer, np.floating)):
            rs = (va.real("residual_scale", residual_scale, nonneg=True),) * 3
        else:
            rs = va.vector("residual_scale", residual_scale, 3, nonneg=True)
        scale = np.array(CYBERSHIP2_LIMITS if action_scale is None else
                         va.vector("action_scale", action_scale, 3, positive=True), dtype=np.float64)
        for s in scenarios:
            resolve_limits(actuator_limits, s)  # validate early
        max_vessels = va.integer("max_vessels", max_vessels, lo=1, hi=4096)
        max_obstacles = va.integer("max_obstacles", max_obstacles, lo=0, hi=4096)
        self.control_params = _ctrl_params(control_params)
        self.reward_weights = RewardWeights() if reward_weights is None else reward_weights
        if not isinstance(self.reward_weights, RewardWeights):
            raise TypeError(f"reward_weights must be a RewardWeights, got {type(self.reward_weights).__name__}")
        self.actuator_limits = actuator_limits
        self.action_scale = scale
        self.B, self.N = len(scenarios), n
        self.dt, self.control_dt, self.n_inner = n_inner * control_dt, control_dt, int(n_inner)  # dt snapped to the grid
        self.residual = bool(residual)
        self.residual_mode = va.choice("residual_mode", residual_mode, RESIDUAL_MODES, what="residual mode")
        if self.residual_mode == "gains" and not self.residual:
            raise ValueError('residual_mode="gains" schedules the reference law\'s gains: it needs residual=True')
        self.gain_range = check_gain_range(gain_range)
        self.gain_filter = va.real("gain_filter", gain_filter, nonneg=True)
        self.still_gains = None if ss.still_gains is None else check_still_gains(ss.still_gains)
        if self.residual_mode != "gains":  # the same three checks as EnvConfig's, for a FleetSim built directly
            for name, given in (("gain_range", gain_range is not None), ("gain_filter", self.gain_filter != 0.0),
                                ("still_gains", self.still_gains is not None)):
                if given:
                    raise ValueError(f"{name} applies only to residual_mode='gains'")
        self.residual_scale = np.array(rs, dtype=np.float64)
        self.max_vessels, self.max_obstacles = max_vessels, max_obstacles
        self.parallel = self.B >= 16 and not forked_after_openmp() if parallel is None else bool(parallel)
        self._parallel_asked = parallel is not None and bool(parallel)  # (the forked-child warning, step)
        obstacle_capacity = va.integer("obstacle_capacity", obstacle_capacity, lo=0, hi=4096)
        self.K = max(self.max_obstacles, obstacle_capacity, max(len(s.obstacles) for s in scenarios))
        # links and faults: on when any scenario has a comm model or faults (else the paper's perfect exchange)
        self.links_on = any(s.comm is not None or len(s.faults) > 0 for s in scenarios)
        g = self.residual_mode == "gains"
        self.sensor_obs = va.flag("sensor_obs", ss.sensor_obs)
        self.obs_layout = observation_layout(self.max_vessels, self.max_obstacles, self.residual, self.links_on, g,
                                             self.sensor_obs)
        self.obs_dim = observation_size(self.max_vessels, self.max_obstacles, self.residual, self.links_on, g,
                                        self.sensor_obs)
        self._lay = kernel_layout(self.max_vessels, self.max_obstacles, self.residual, self.links_on, g)
        self._gain_cols = self.obs_layout["gains"][0] if g else -1
        self._sensor_cols = self.obs_layout["sensor"][0] if self.sensor_obs else -1
        start, _, names = self.obs_layout["self"]
        self._rate_cols = np.array([start + names.index("offset_rate_x"), start + names.index("offset_rate_y")])
        act_mode, act_params, self.act_dim = actuator_setup(actuators, action_level)
        if act_mode == ACT_DIRECT and self.residual and not np.all(self.residual_scale == self.residual_scale[0]):
            raise ValueError("residual_scale must be one number (or three equal ones) with action_level='actuator': "
                             f"it scales the residual on all five actuator commands, got {tuple(rs)}")
        self.actuators, self.action_level = actuators, action_level
        if self.residual_mode == "gains" and self.act_dim != 3:
            raise ValueError(f"residual_mode='gains' acts on the law's gains: use action_level='force' with it "
                             f"(got action_level={action_level!r})")
        self.reference, self.los_params = check_reference(reference, los_params, self.residual, self.residual_mode,
                                                          actuators, self.links_on)
        self.los_on = self.reference == "los"
        if self.control_params.observer_pose and (not self.residual or self.los_on):
            raise ValueError("ControlParams(observer_pose=True) makes the paper's law read its observer's pose estimates: "
                             "it needs residual=True with reference='backstepping' (the pure env and reference='los' run "
                             "no such observer)")
        if self.control_params.dead_reckoning and (not self.residual or self.los_on):
            raise ValueError("ControlParams(dead_reckoning=True) makes the paper's law dead-reckon a vessel without a "
                             "pose fix on its observer: it needs residual=True with reference='backstepping' (the pure "
                             "env and reference='los' run no such observer)")
        self._cfg = StepConfig(self.n_inner, self.control_dt, self.residual, act_mode, act_params,
                               self.los_params.vector() if self.los_on else None)
        B, N, K = self.B, self.N, self.K
        z = np.zeros
        # wave slots: room for the default number of components, or the most any scenario asks for
        n_wave = max([100] + [s.disturbance.n_components for s in scenarios if s.disturbance.kind == "waves"])
        self.task = FleetTask(adj=z((B, N, N)), a0=z((B, N)), path=z((B, PATH_LEN)), offsets=z((B, N, 3)),
                              scale_fn=z((B, SCALE_LEN)), obstacles=z((B, K, 3)), radii=z((B, 6)), u_s=z(B),
                              path_gains=z((B, 2)), limits=z((B, 3)), action_scale=np.tile(scale, (B, 1)),
                              dist_kind=z(B, dtype=np.int64), dist_scale=z(B), plant=z((B, N, N_PARAMS)),
                              meas_every=np.ones(B, dtype=np.int64), duration=z(B),
                              waves=z((B, WAVE_HEADER + 4 * n_wave)), scale_cap=np.full(B, math.inf),
                              los_limits=z((B, 3)))
        self.state = zero_state(B, N)
        self.law = None
        self._perfect = Comm(period=control_dt)  # links of a scenario with faults but no comm model
        if self.links_on:
            cap = max(max((s.comm or self._perfect).capacity for s in scenarios), 4)
            self._fault_rows = max(16, max(len(s.faults) for s in scenarios))
            self.net = Net(alloc_links(B, N, cap, PACKET_LEN),
                           stack_fault_tables([compile_faults([], N, [], rows=self._fault_rows)] * B),  # filled per fleet
                           alloc_fault_state(B, N), np.zeros((self.n_inner, B, N, N + 1, 2)), z((B, N + 1, PACKET_LEN)))
        else:
            self.net = perfect_net()
        self._draw_uniforms = False
        # Python-side noise and Gauss-Markov parameters (drawn here, outside the kernels)
        self._noise_std, self._gm_on = z((B, 3)), z(B, dtype=bool)
        self._gm_sigma, self._gm_tau, self._gm_mean = z((B, 3)), np.ones(B), z((B, 3))
        self._waves = [None] * B  # each fleet's `Waves` (kind "waves"): its realisation is drawn at reset
        self.done = np.ones(B, dtype=bool)
        self.obs = z((B, N, self.obs_dim))
        self.scenarios = [None] * B
        for b, s in enumerate(scenarios):
            self.set_scenario(b, s)
        self._no_noise = z((0, B, N, 3))
        self._w_src, self._w = None, None  # reward weights as the kernel's vector, rebuilt if reward_weights changes
        self._out = reward_out(B, N)
        self._entry = {}  # kernel -> compiled entry point (see _call)
        self._warned_fork = False  # the forked-after-OpenMP warning (step) is given once
        self._rs = self.residual_scale if self.residual else np.ones(3)
        self._zero_action = z((B, N, 3))
        self._start = start_state(self.state)  # scratch: the state at the start of a step (restored on divergence)
        self._pairs = pair_search(B, N) if N > PAIR_SEARCH_MIN else None  # large fleets: the sweep's pair search

    # -- scenario and reset ---------------------------------------------------------
    def check_scenario(self, sc: Scenario) -> None:
        """Raise as `set_scenario` would for `sc`; writes nothing."""
        self._checked_scenario(sc)

    def set_scenario(self, b: int, sc: Scenario):
        """Load scenario `sc` into fleet slot b (takes effect at its next reset).

        Everything is validated before anything is written: a rejected scenario
        leaves every array as it was.
        """
        every, lim, pnom, plant, table, rows, waves, obst = self._checked_scenario(sc)
        # -- everything validated: write
        if self.links_on and rows > self._fault_rows:  # more fault events than any scenario before (random draws)
            self.net = self.net._replace(table=pad_fault_table(self.net.table, rows))
            self._fault_rows = rows
        d = sc.disturbance
        if self.law is None:
            self.law = LawParams(self.control_params.vector(), pnom)
        tk = self.task
        self.scenarios[b] = sc
        tk.adj[b], tk.a0[b] = sc.adjacency, sc.leader_weights
        tk.path[b], tk.offsets[b], tk.scale_fn[b] = sc.path.vector(), sc.formation.offsets, sc.formation.vector()
        tk.obstacles[b], tk.radii[b] = obst, sc.radii.vector()
        tk.u_s[b], tk.path_gains[b], tk.limits[b] = sc.u_s, sc.path_gains, lim
        tk.dist_kind[b], tk.dist_scale[b] = DIST_KINDS[d.kind], d.scale
        tk.plant[b], tk.meas_every[b], tk.duration[b] = plant, every, sc.duration
        if self.los_on:  # the LOS law's scale cap (a reference governor) and the forces it may ask for
            frac = self.los_params.cap_frac
            tk.scale_cap[b] = (connectivity_scale_cap(sc.formation.offsets, sc.adjacency, sc.radii.vector(), frac)
                               if frac < 1.0 else math.inf)
            tk.los_limits[b] = np.minimum(lim, self.action_scale)  # what LOSFormation's normalised action can apply
        self._gm_on[b] = d.gauss_markov
        self._waves[b] = waves
        tk.waves[b] = 0.0  # filled at reset
        self._gm_sigma[b], self._gm_tau[b], self._gm_mean[b] = d.sigma, d.tau_c, d.bias
        self._noise_std[b] = (sc.sensor.position_noise, sc.sensor.position_noise, sc.sensor.heading_noise)
        if table is not None:
            for name, arr in table._asdict().items():
                getattr(self.net.table, name)[b] = arr[0]
        self._draw_uniforms = self.links_on and any(
            s is not None and s.comm is not None and (s.comm.loss > 0 or s.comm.jitter > 0) for s in self.scenarios)

    def _checked_scenario(self, sc: Scenario) -> tuple:
        """Every check of `set_scenario` and what it computes from `sc` (nothing written)."""
        if not isinstance(sc, Scenario):
            raise TypeError(f"scenario must be a Scenario, got {type(sc).__name__}")
        if sc.n_vessels != self.N:
            raise ValueError(f"scenario {sc.name!r} has {sc.n_vessels} vessels; this simulator has {self.N}")
        if len(sc.obstacles) > self.K:
            raise ValueError(f"scenario {sc.name!r} has {len(sc.obstacles)} obstacles; at most {self.K} fit")
        period = sc.sensor.period
        every = 1
        if period is not None:
            ratio = period / self.control_dt
            every = round(ratio) if math.isfinite(ratio) and ratio < 1e9 else -1
            if every < 1 or abs(every * self.control_dt - period) > 1e-9:
                raise ValueError(f"sensor period {period} s must be a positive multiple of control_dt = {self.control_dt}")
        if every > 1 and self.control_params.dead_reckoning:  # (its fix flag would not say whether eta_m is fresh)
            raise ValueError(f"ControlParams(dead_reckoning=True) needs a pose measurement at every control step: "
                             f"scenario {sc.name!r} has sensor period {period} s, control_dt is {self.control_dt} s")
        lim = resolve_limits(self.actuator_limits, sc)
        params = PRESETS[sc.vessel]
        pnom = params.vector()
        if self.law is not None and not np.array_equal(self.law.plant_nominal, pnom):
            raise ValueError("all fleets of a FleetSim must share the controller's nominal vessel model "
                             f"(scenario {sc.name!r} uses vessel {sc.vessel!r})")
        plant = params.vector(sc.mismatch.mass_scale, sc.mismatch.damping_scale)
        table = None
        if (sc.comm is not None or len(sc.faults) > 0) and not self.links_on:
            raise ValueError(f"scenario {sc.name!r} has a comm model or faults, but this simulator was built without "
                             "links (give the first scenario a comm model or faults)")
        rows = self._fault_rows if self.links_on else 0
        if self.links_on:
            if len(sc.faults) > MAX_FAULT_ROWS:
                raise ValueError(f"scenario {sc.name!r} has {len(sc.faults)} fault events; at most {MAX_FAULT_ROWS} fit")
            rows = max(rows, len(sc.faults))  # the table grows (all fleets, empty rows) to hold more events
            if (sc.comm or self._perfect).capacity > self.net.links.slot_on.shape[3]:
                raise ValueError(f"scenario {sc.name!r}: its comm model needs {sc.comm.capacity} in-flight packets per "
                                 f"link, more than the {self.net.links.slot_on.shape[3]} this simulator holds")
            table = compile_faults(list(sc.faults), self.N, sc.edges, seed=0, rows=rows)
        d = sc.disturbance
        waves = d.waves()
        if waves is not None and WAVE_HEADER + 4 * waves.n_components > self.task.waves.shape[1]:
            raise ValueError(f"scenario {sc.name!r}: its waves have {waves.n_components} components; at most "
                             f"{(self.task.waves.shape[1] - WAVE_HEADER) // 4} fit (give the first scenarios as many)")
        obst = np.zeros((self.K, 3))
        obst[: len(sc.obstacles)] = sc.obstacles
        return every, lim, pnom, plant, table, rows, waves, obst

    def check_reset_pose(self, name, value):
        """A validated (N, 3) float64 copy of a reset pose or velocity option."""
        try:
            a = np.array(value, dtype=np.float64) if not isinstance(value, np.ndarray) or value.dtype.kind in "fiu" else None
        except (ValueError, TypeError):  # text, a ragged nesting, an object: named below, as any other bad pose
            a = None
        if a is None or a.dtype.kind != "f" or a.shape != (self.N, 3) or not np.all(np.isfinite(a)):
            raise ValueError(f"options['{name}'] must be a finite real array of shape ({self.N}, 3)")
        if name == "eta" and (np.any(np.abs(a[:, :2]) > MAX_RESET_COORDINATE) or np.any(np.abs(a[:, 2]) > MAX_HEADING)):
            raise ValueError(f"options['eta'] positions must be within +-{MAX_RESET_COORDINATE:g} m and headings within "
                             f"+-{MAX_HEADING:g} rad")
        if name == "nu" and np.any(np.abs(a) >= 10.0):
            raise ValueError("options['nu'] velocities must be below 10 m/s (rad/s) in magnitude")
        return a

    def reset(self, rng: np.random.Generator, fleets=None, eta=None, nu=None):
        """Reset fleets (all by default) to their scenario's start, or to the given (N, 3) eta / nu."""
        fleets = np.arange(self.B) if fleets is None else np.atleast_1d(np.asarray(fleets, dtype=np.int64))
        st = self.state
        for b in fleets:
            sc = self.scenarios[b]
            st.eta[b] = sc.initial_eta if eta is None else eta
            st.nu[b] = sc.initial_nu if nu is None else nu
            self.task.adj[b], self.task.a0[b] = sc.adjacency, sc.leader_weights  # lost vessels (faults) cut edges
        st.t[fleets] = 0.0
        st.theta[fleets] = 0.0
        st.vartheta[fleets] = 0.0
        st.gain_scale[fleets] = 1.0
        st.meas_count[fleets] = 0
        st.eta_m[fleets] = st.eta[fleets] + self._noise_std[fleets, None, :] * rng.standard_normal((len(fleets), self.N, 3))
        st.eta_prev[fleets] = st.eta_m[fleets]
        st.ctrl[fleets] = 0.0
        st.ctrl[fleets, :, ETA_HAT:ETA_HAT + 3] = st.eta_m[fleets]  # eta_hat(0) = measured eta(0)
        st.ctrl_init[fleets] = False
        st.tau[fleets] = 0.0
        st.tau_ref[fleets] = 0.0
        st.tau_cmd[fleets] = 0.0
        st.tau_plant[fleets] = 0.0
        st.act_x[fleets] = 0.0  # shafts at rest, rudders amidships
        st.act_cmd[fleets] = 0.0
        st.diverged[fleets] = False
        self.done[fleets] = False
        for b in fleets:  # safety figures of the reset poses (later steps accumulate them in the kernel)
            reset_safety(st.stats[b])
            accumulate_safety(st.eta[b], self.task.adj[b], self.task.obstacles[b], st.stats[b])
            st.stats[b, :, 3:] = 0.0
        for b in fleets:  # a new sea for every wave fleet, seeded from the reset's generator (before the
            if self._waves[b] is not None:  # Gauss-Markov draws: adding currents leaves the sea of a seed as it was)
                wv = self._waves[b].vector(int(rng.integers(2**63 - 1)))
                self.task.waves[b] = 0.0
                self.task.waves[b, : len(wv)] = wv
        g = fleets[self._gm_on[fleets]]
        st.bias[fleets] = 0.0
        if len(g):  # stationary start of the Gauss-Markov forces
            st.bias[g] = self._gm_mean[g, None] + self._gm_sigma[g, None] * rng.standard_normal((len(g), self.N, 3))
        for b in fleets:
            st.bias[b] += 0.0 if self._gm_on[b] else self._gm_mean[b]
        if self.links_on:  # every receiver starts holding its neighbours' first measurements (a handshake)
            for b in fleets:
                sc = self.scenarios[b]
                fault_state_at(b, self.net.table, 0.0, self.net.faults)
                payload0 = np.zeros((self.N + 1, PACKET_LEN))
                payload0[: self.N, PK_POSE:PK_POSE + 3] = st.eta_m[b]
                payload0[:, PK_FIX_LOSS] = NO_FIX_LOSS  # the handshake carries no news: it crosses links that are down
                payload0[self.N, PK_THETA] = st.theta[b]  # the leader's theta and theta_dot (eq. 27)
                payload0[self.N, PK_THETA_RATE] = self.task.u_s[b] - st.vartheta[b]
                reset_links(self.net.links, b, sc.comm or self._perfect, sc.adjacency, sc.leader_weights, payload0, rng)
                payload0[: self.N, PK_FIX_LOSS] = np.where(self.net.faults.sensor_dropout[b], 0.0, NO_FIX_LOSS)
                self.net.payload[b] = payload0  # each vessel's own latest known lost fix starts from here
        refresh_errors(fleets, st, self.task, self.law, self.net)
        if self.residual:  # the reference law's first output, for the observation
            for b in fleets:
                ctrl = st.ctrl[b].copy()
                if self.los_on:  # observer started above: eta_hat = eta_m, nu_hat = zeta_hat = 0 (`eso_init`)
                    los_law_stage(b, self._cfg.los_gains, st, self.task, self.law, self.net)
                else:
                    control_law(b, st, self.task, self.law, self.net)
                st.ctrl[b] = ctrl
        self._observe(fleets)  # the other fleets' observations are unchanged
        return self.obs

    def _observe(self, fleets=None):
        """Recompute the observations of the given fleets (all by default) from the state."""
        fleets = np.arange(self.B) if fleets is None else fleets
        observe_fleets(fleets, self.state, self.task, self.net, self.dt, self._lay, self.obs)
        self._observe_own_blocks()

    def _observe_own_blocks(self):
        """The blocks FleetSim writes after the kernel; a lost vessel's observation stays all zeros.

        "gains" (gain-scheduling mode): applied tau / action scale, log factors / log 16.
        "sensor" (sensor_obs): the receiver's period between fixes [s] (at most OBS_CLIP), 1 while without a
        fix, and the seconds since the latest lost fix of any vessel that it knows of (its own, 0 while it
        lasts, or relayed over the links, `PK_FIX_LOSS`), OBS_CLIP when none is known.
        """
        st, cols = self.state, []
        if self._gain_cols >= 0:
            c = self._gain_cols
            self.obs[:, :, c:c + 3] = np.clip(st.tau / self.task.action_scale[:, None, :], -OBS_CLIP, OBS_CLIP)
            self.obs[:, :, c + 3:c + 6] = np.clip(np.log(st.gain_scale) / GAIN_LOG_SCALE, -OBS_CLIP, OBS_CLIP)
            cols.append(slice(c, c + 6))
        if self._sensor_cols >= 0:
            c = self._sensor_cols
            self.obs[:, :, c] = np.minimum(self.task.meas_every * self.control_dt, OBS_CLIP)[:, None]  # as every entry
            if self.net is None:
                self.obs[:, :, c + 1] = 0.0
                self.obs[:, :, c + 2] = OBS_CLIP
            else:
                dropout, t = self.net.faults.sensor_dropout, st.t[:, None]
                self.obs[:, :, c + 1] = dropout
                known = np.where(dropout, t, self.net.payload[:, :self.N, PK_FIX_LOSS])  # (B, N), as the vessels last sent
                self.obs[:, :, c + 2] = np.clip((t - known) / AGE_SCALE, 0.0, OBS_CLIP)
            cols.append(slice(c, c + 3))
        if self.net is not None:
            for sl in cols:
                self.obs[self.net.faults.lost, sl] = 0.0

    # -- stepping -------------------------------------------------------------------
    def check_action(self, action) -> np.ndarray:
        """Validate a normalised action of shape (B, N, act_dim); returns a float64 copy clipped to [-1, 1]."""
        a = np.asarray(action)
        if a.dtype.kind not in "fiu":
            raise TypeError(f"action must be an array of real numbers, got dtype {a.dtype}")
        a = a.astype(np.float64, copy=False)  # not written: the clip below makes the copy
        if a.shape != (self.B, self.N, self.act_dim):
            raise ValueError(f"action must have shape {(self.B, self.N, self.act_dim)} (fleets, vessels, "
                             f"{self.act_dim}), got {a.shape}")
        if not np.isfinite(a).all():
            bad = np.argwhere(~np.isfinite(a))[0]
            raise ValueError(f"action contains NaN or infinite values (first at index {tuple(int(x) for x in bad)})")
        return np.minimum(np.maximum(a, -1.0), 1.0)

    def step(self, action, rng: np.random.Generator, active=None):
        """Advance every active fleet by one agent step.

        Args:
            action: (B, N, act_dim) normalised actions in [-1, 1] (validated by `check_action`;
                act_dim 3: force level, 5: actuator level).
            rng: generator for sensor noise and Gauss-Markov forces.
            active: optional (B,) bool mask of fleets to advance (default: not done).
        Returns:
            (obs (B, N, D), reward (B, N), terminated (B,), truncated (B,), terms dict of (B, N) arrays).
        """
        a = self.check_action(action)
        active = ~self.done if active is None else np.asarray(active, dtype=bool)
        st = self.state
        st.eta_prev[:] = st.eta_m
        if self._gm_on.any():
            g = np.flatnonzero(self._gm_on & active)
            st.bias[g] = self._gm_mean[g, None] + gauss_markov_step(
                st.bias[g] - self._gm_mean[g, None], self._gm_sigma[g, None], self._gm_tau[g, None], self.dt, rng)
        if self._noise_std.any() and (active & self._noise_std.any(axis=1)).any():
            noise = rng.standard_normal((self.n_inner, self.B, self.N, 3)) * self._noise_std[None, :, None, :]
        else:
            noise = self._no_noise
        if self._draw_uniforms:  # the link model's loss and jitter draws of this agent step
            self.net.uniforms[:] = rng.random(self.net.uniforms.shape)
        if self.residual_mode == "gains":  # the action schedules the law's gains; no force correction
            target = gain_factors(a[active], self.gain_range)
            if self.still_gains is not None:  # the rule, on the observation the action was chosen on
                still = (self.obs[:, :, self._rate_cols][active] == 0.0).all(axis=-1)
                if self.net is not None:  # a lost vessel's observation is all zeros: not a still offset
                    still &= ~self.net.faults.lost[active]
                target = np.where(still[..., None], target * self.still_gains, target)
            if self.gain_filter > 0.0:  # first order in log(factor): exact steady state, factor 1 stays 1
                k = -math.expm1(-self.dt / self.gain_filter)
                g = np.log(st.gain_scale[active])
                target = np.exp(g + k * (np.log(target) - g))
            st.gain_scale[active] = target
            a = self._zero_action
        inp = StepInputs(a, self._rs, noise, np.ascontiguousarray(active))
        w = self.reward_weights
        if self._w_src is not w:
            self._w_src = w
            self._w = weight_vector(w)
        start = self._start  # the kernel copies the starting state here first (save_start)
        post = Post(self._lay, self.dt, self.obs, start.theta, inp.active, self._w, self._out, self.done, start)
        args = (self._cfg, inp, st, self.task, self.law, self.net, post, self._pairs)
        parallel = self.parallel
        if parallel and forked_after_openmp():  # GNU OpenMP would terminate this process at the launch
            parallel = False
            if self._parallel_asked and not self._warned_fork:
                self._warned_fork = True
                warnings.warn("this process was forked from one that had launched numba's OpenMP threads: "
                              "FleetSim runs its serial kernel (same results; use a 'spawn' or 'forkserver' "
                              "start method, or NUMBA_THREADING_LAYER=workqueue, for the parallel one)",
                              RuntimeWarning, stacklevel=2)
        if parallel:
            torch = sys.modules.get("torch")  # never imported here: only a process that uses torch has it
            n_torch = torch.get_num_threads() if torch is not None else 0
            try:
                if step_parallel not in self._entry:
                    # start numba's thread pool first: a kernel cached while its parallel callee came from the cache
                    # does not start the pool when loaded, and its first parallel launch segfaults (numba issue #8578)
                    numba.get_num_threads()
                self._call(step_parallel, args)  # advance, observe, reward: one call
            finally:
                if torch is not None and torch.get_num_threads() != n_torch:
                    # numba's OpenMP layer set the process-wide OpenMP thread count that torch's CPU ops use too
                    torch.set_num_threads(n_torch)
        else:
            self._call(step_serial, args)
        div = st.diverged & active
        if div.any():  # keep the last finite state (the start of the step) so observations stay finite
            for k, v in start._asdict().items():
                getattr(st, k)[div] = v[div]
            st.eta_m[div] = st.eta_prev[div]
            st.stats[div] = np.nan_to_num(st.stats[div], nan=0.0, posinf=1e3, neginf=-1e3)
            refresh_errors(np.flatnonzero(div), st, self.task, self.law, self.net)
            finish(st, self.task, self.net, post)
        self._observe_own_blocks()
        return self.obs, *self._reward_results()

    def _call(self, kernel, args):
        """Call a compiled kernel; after its first call, through its compiled entry point.

        numba's dispatcher resolves the type of every array in the bundles at every call
        (about 17 us for a step's 70 arrays); the bundles' types never change, so the
        overload is looked up once per kernel and simulator.
        """
        fn = self._entry.get(kernel)
        if fn is None:
            kernel(*args)
            if not hasattr(kernel, "overloads"):  # a plain Python function (a test's pure-Python reference)
                return
            sig = tuple(numba.typeof(a) for a in args)
            ov = kernel.overloads.get(sig)
            if ov is not None:
                self._entry[kernel] = ov.entry_point
            return
        fn(*args)

    def __getstate__(self):
        """Picklable: the compiled entry points (`_call`'s cache) are not, and are looked up again after loading."""
        state = self.__dict__.copy()
        state["_entry"] = {}
        return state

    def _reward_results(self):
        out = self._out
        rows, flags = out.terms.copy(), out.flags.copy()  # one fresh copy each; the terms are its rows
        terms = {name: rows[k] for k, name in enumerate(REWARD_TERMS)}
        terms["formation_error"] = rows[len(REWARD_TERMS)]
        terms["collision_flag"], terms["obstacle_flag"], terms["broken_edges"] = flags[0], flags[1], out.broken.copy()
        return out.reward.copy(), out.terminated.copy(), out.truncated.copy(), terms

    def arrays(self) -> dict:
        """Copies of every array that defines the simulator's future (state, task, observations, flags)."""
        out = {f"state.{k}": v.copy() for k, v in self.state._asdict().items()}
        out.update({f"task.{k}": v.copy() for k, v in self.task._asdict().items()})
        out.update({f"law.{k}": v.copy() for k, v in self.law._asdict().items()})
        for part in ("links", "table", "faults") if self.net is not None else ():
            out.update({f"net.{part}.{k}": np.array(v, copy=True) for k, v in getattr(self.net, part)._asdict().items()})
        out.update({k: v.copy() for k, v in vars(self).items() if isinstance(v, np.ndarray)})
        return out

    # -- ground truth -----------------------------------------------------------------
    def fleet_info(self, b: int) -> dict:
        """Ground truth of fleet b for evaluation (never part of observations)."""
        st = self.state
        stats = st.stats[b].T.copy()  # rows: the step's figures per vessel (one fresh array; the values are its rows)
        now, err = np.zeros((self.N, N_STATS)), np.empty(self.N)  # the safety figures at the current poses
        self._call(task_reward.truth_figures, (st.eta[b], st.eta_des[b], self.task.adj[b], self.task.obstacles[b], now, err))
        now = now.T  # rows, as stats
        return {
            "t": float(st.t[b]),
            "theta": float(st.theta[b]),
            "eta": st.eta[b].copy(),
            "nu": st.nu[b].copy(),
            "tau": st.tau[b].copy(),
            "eta_meas": st.eta_m[b].copy(),
            "eta_des": st.eta_des[b].copy(),
            "formation_error": err,
            "closest_vessel": float(now[ST_MIN_PAIR].min()),
            "closest_obstacle": float(now[ST_MIN_CLEARANCE].min()) if len(self.scenarios[b].obstacles) else math.inf,
            "longest_edge": float(now[ST_MAX_EDGE].max()),
            "closest_vessel_each": now[ST_MIN_PAIR],
            "longest_edge_each": now[ST_MAX_EDGE],
            "closest_obstacle_each": now[ST_MIN_CLEARANCE],
            "min_pair_step": stats[ST_MIN_PAIR],
            "min_obstacle_clearance_step": stats[ST_MIN_CLEARANCE],
            "max_edge_step": stats[ST_MAX_EDGE],
            "saturation": stats[ST_SATURATION],
            "diverged": bool(st.diverged[b]),
            **(self._link_info(b) if self.links_on else {}),
            **(self._actuator_info(b) if self.actuators != "force" else {}),
            **(self._wave_info(b) if self._waves[b] is not None else {}),
        }

    def _wave_info(self, b: int) -> dict:
        """wave_force (N, 3) [N, N, N m]: the wave force on each vessel at its current pose and time (never observed)."""
        from ..core.plant import fleet_wave_forces

        out = np.zeros((self.N, 3))
        fleet_wave_forces(self.task.waves[b], float(self.state.t[b]), self.state.eta[b], out)
        return {"wave_force": out}

    def _actuator_info(self, b: int) -> dict:
        """The actuator layer's ground truth of fleet b (last control step; never observed).

        tau_cmd (N, 3): the commanded force; tau_unproduced (N, 3) = tau_cmd - tau: the part the
        actuators did not produce (allocation residual, lag, rate limits; the sway force of
        "underactuated"); with the cybership2 actuators also actuator_commands and
        actuator_state (N, 5): (n1, n2, n3 [rps], delta1, delta2 [rad]).
        """
        st = self.state
        out = {"tau_cmd": st.tau_cmd[b].copy(), "tau_unproduced": st.tau_cmd[b] - st.tau[b]}
        if self.actuators.startswith("cybership2"):
            out["actuator_commands"] = st.act_cmd[b].copy()
            out["actuator_state"] = st.act_x[b].copy()
        return out

    def _link_info(self, b: int) -> dict:
        """Faults active and what the links delivered (fleet b), fixed keys and shapes."""
        fs, links = self.net.faults, self.net.links
        ratio = delivered_ratio(links, b)
        table = self.net.table
        t = self.state.t[b]
        on = (table.kind[b] >= 0) & (table.start[b] <= t + 1e-7) & (t + 1e-7 < table.end[b])
        return {
            "faults_active": np.array([bool(np.any(on & (table.kind[b] == k))) for k in range(len(FAULT_KINDS))]),
            "lost": fs.lost[b].copy(),
            "sensor_dropout": fs.sensor_dropout[b].copy(),
            "actuator_effectiveness": fs.eff[b].copy(),
            "tau_plant": self.state.tau_plant[b].copy(),  # what the plant got: after effectiveness, a stuck value, loss
            "link_age": np.where(links.topo[b], links.age[b], 0.0),
            "delivered_ratio": float(ratio["total"]) if np.isfinite(ratio["total"]) else 1.0,
        }
