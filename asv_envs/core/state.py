"""Named data of the batched simulator: what flows through the step kernel (shared by every layer).

Every array has the fleet index b first (B fleets of N vessels, K obstacle slots).

- `FleetState`: what changes during an episode (the plant, the sensor, the virtual
  leader, the reference law's observer and TD, the applied forces, running figures);
- `FleetTask`: what a scenario fixes for each fleet (graph, path, formation, obstacles,
  radii, limits, disturbance and plant parameters);
- `LawParams`: the reference law's gains and its nominal vessel model (shared by the fleets);
- `StepInputs`: what one agent step receives (actions, pre-drawn sensor noise, active mask).

numba compiles kernels over these namedtuples, so a kernel takes a handful of named
bundles instead of dozens of positional arrays, and cannot receive them in the wrong order.
Column offsets into the rows are the named constants below.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

# ---- controller state per vessel, FleetState.ctrl[b, i]: five 3-vectors (spec section 2)
ETA_HAT = 0  # observer pose estimate eta_hat, eq. (16)
NU_HAT = 3  # observer velocity estimate nu_hat
ZETA_HAT = 6  # observer lumped-disturbance estimate zeta_hat
NUC_HAT = 9  # TD estimate of the virtual control nu_c, eq. (31)
NUCD_HAT = 12  # TD estimate of its derivative
CTRL_LEN = 15

# ---- running safety and effort figures per vessel over the last agent step, FleetState.stats[b, i]
ST_MIN_PAIR = 0  # [m] distance to the nearest other vessel (minimum over the step)
ST_MIN_CLEARANCE = 1  # [m] clearance to the nearest obstacle disc (minimum over the step)
ST_MAX_EDGE = 2  # [m] longest incident graph edge (maximum over the step)
ST_EFFORT = 3  # mean (tau / action_scale)^2 over the inner steps and DOFs
ST_SATURATION = 4  # fraction of inner steps and DOFs at an actuator limit
N_STATS = 5

# ---- columns of FleetState.gain_scale[b, i]: factors on the law's base gains (gain-scheduling residual mode)
GS_OMEGA, GS_K1, GS_K2 = 0, 1, 2  # observer bandwidth omega (eq. 16), K1 (eq. 25), K2 (eq. 29)

# ---- disturbance kinds, FleetTask.dist_kind[b]
DIST_NONE, DIST_SINUSOID, DIST_GAUSS_MARKOV, DIST_WAVES = 0, 1, 2, 3
DIST_KINDS = {"none": DIST_NONE, "sinusoid": DIST_SINUSOID, "gauss_markov": DIST_GAUSS_MARKOV, "waves": DIST_WAVES}
NO_WAVES = np.zeros((0, 0))  # FleetTask.waves of a task built without wave slots (no fleet may have DIST_WAVES)
NO_LOS = np.zeros(0)  # FleetTask's LOS fields of a task built without them (StepConfig.los_gains must be None)


class FleetState(NamedTuple):
    eta: np.ndarray  # (B, N, 3) true poses [m, m, rad]
    nu: np.ndarray  # (B, N, 3) true body velocities [m/s, m/s, rad/s]
    eta_m: np.ndarray  # (B, N, 3) measured poses (noise, sample and hold)
    eta_prev: np.ndarray  # (B, N, 3) measured poses at the start of the agent step
    meas_count: np.ndarray  # (B,) int64 control steps since the last measurement
    t: np.ndarray  # (B,) time [s]
    theta: np.ndarray  # (B,) path variable of the virtual leader
    vartheta: np.ndarray  # (B,) its speed error, eq. (27)
    ctrl: np.ndarray  # (B, N, CTRL_LEN) observer and TD states (columns above)
    ctrl_init: np.ndarray  # (B,) bool: the TD has been started
    gain_scale: np.ndarray  # (B, N, 3) scheduled gain factors of the law per vessel (columns GS_*); 1 = the base gains
    z1: np.ndarray  # (B, N, 3) consensus errors, eq. (22), body frame
    q: np.ndarray  # (B, N, 3) z1 + R^T z3 (potential terms)
    nu_c: np.ndarray  # (B, N, 3) virtual control, eqs. (25)-(26)
    tau_ref: np.ndarray  # (B, N, 3) the reference law's unclipped output [N, N, N m]
    tau: np.ndarray  # (B, N, 3) applied forces: the clipped command the law and its observer know [N, N, N m]
    tau_plant: np.ndarray  # (B, N, 3) forces the plant receives (tau through actuator faults; = tau when healthy)
    bias: np.ndarray  # (B, N, 3) slowly varying disturbance force (Gauss-Markov or constant) [N, N, N m]
    eta_des: np.ndarray  # (B, N, 3) formation targets eta_0(theta) + eta_id(t)
    stats: np.ndarray  # (B, N, N_STATS) figures of the last agent step (columns above)
    diverged: np.ndarray  # (B,) bool
    # actuator layer (`asv_envs.core.actuation`; zeros and unused with actuators="force")
    tau_cmd: np.ndarray = None  # (B, N, 3) commanded force before the actuators [N, N, N m]
    act_x: np.ndarray = None  # (B, N, N_ACT) actuator state (n1, n2, n3 [rps], delta1, delta2 [rad])
    act_cmd: np.ndarray = None  # (B, N, N_ACT) actuator commands of the last control step (same units)
    # LOS reference law (`asv_envs.control.los`, reference="los"; its observer of eq. 16 is ctrl[..., :9])
    los_targets: np.ndarray = None  # (B, N, 6) scratch: formation targets x, y, psi and their rates (columns T_*)


class FleetTask(NamedTuple):
    adj: np.ndarray  # (B, N, N) a_ij
    a0: np.ndarray  # (B, N) a_i0 (receives the leader)
    path: np.ndarray  # (B, PATH_LEN) `asv_envs.task.guidance.path_eval` vector
    offsets: np.ndarray  # (B, N, 3) formation offsets at unit scale
    scale_fn: np.ndarray  # (B, SCALE_LEN) `formation_scale` vector
    obstacles: np.ndarray  # (B, K, 3) x, y, radius [m]; radius 0 = empty slot
    radii: np.ndarray  # (B, 6) `Radii.vector()`: R, R_bar, R_m, R_bar_m, obstacle margin, detection
    u_s: np.ndarray  # (B,) desired path speed
    path_gains: np.ndarray  # (B, 2) lambda, mu of eq. (27)
    limits: np.ndarray  # (B, 3) actuator limits (clip) [N, N, N m]; inf = none
    action_scale: np.ndarray  # (B, 3) force of a unit normalised action [N, N, N m]
    dist_kind: np.ndarray  # (B,) int64 DIST_* code
    dist_scale: np.ndarray  # (B,) factor of the sinusoidal disturbance
    plant: np.ndarray  # (B, N, N_PARAMS) true vessel parameters (mismatch applied)
    meas_every: np.ndarray  # (B,) int64 control steps between pose measurements
    duration: np.ndarray  # (B,) episode length [s]
    # (B, W) `asv_envs.core.waves.Waves.vector` of each fleet's sea (read only where dist_kind is DIST_WAVES;
    # drawn again at every reset; W = N_HEADER + 4 x the largest number of components; zeros elsewhere)
    waves: np.ndarray = NO_WAVES
    # LOS reference law (reference="los"; read only when StepConfig.los_gains is given)
    scale_cap: np.ndarray = NO_LOS  # (B,) largest formation scale of its targets (`connectivity_scale_cap`; inf: none)
    los_limits: np.ndarray = NO_LOS  # (B, 3) the limits its X and N are clipped to: min(limits, action_scale) [N, N, N m]


# radii columns, FleetTask.radii[b]
R_COLLISION, R_BAR, R_M, R_BAR_M, R_OBSTACLE_MARGIN, R_DETECTION = 0, 1, 2, 3, 4, 5


class LawParams(NamedTuple):
    gains: np.ndarray  # (16,) `ControlParams.vector()`, columns G_* in asv_envs.control.law
    plant_nominal: np.ndarray  # (N_PARAMS,) the controller's vessel model


# ---- one fleet's views, grouped for the per-fleet workers of the law and the observation (taken once per
# agent step; a tuple passes exactly its member arrays, so grouping adds no reference counting per call)
class FleetGraph(NamedTuple):
    """Fleet b's graph and formation pattern (`FleetTask` rows)."""

    adj: np.ndarray  # (N, N) a_ij
    a0: np.ndarray  # (N,) a_i0
    offsets: np.ndarray  # (N, 3) formation offsets eta_id at unit scale


class Guidance(NamedTuple):
    """Fleet b's leader path and formation-scale schedule (`FleetTask` rows)."""

    path: np.ndarray  # (PATH_LEN,) `asv_envs.task.guidance.path_eval` vector
    scale_fn: np.ndarray  # (SCALE_LEN,) `formation_scale` vector


class LawOut(NamedTuple):
    """Fleet b's law terms (`FleetState` rows): q from the errors (eq. 22), then nu_c and tau_ref from the law."""

    q: np.ndarray  # (N, 3) z1 + R^T z3, body frame
    nu_c: np.ndarray  # (N, 3) virtual control, eqs. (25)-(26)
    tau_ref: np.ndarray  # (N, 3) unclipped reference force [N, N, N m]


class FleetLinks(NamedTuple):
    """What fleet b's vessels received, and which are lost (`LinkState`, `FaultState` rows); the workers take
    None in its place for the perfect exchange (numba prunes `links is not None` on an argument, not on members)."""

    held: np.ndarray  # (N, N + 1, PACKET_LEN) held packets
    age: np.ndarray  # (N, N + 1) their ages [s]
    lost: np.ndarray  # (N,) bool lost vessels


class StepInputs(NamedTuple):
    action: np.ndarray  # (B, N, 3) normalised actions in [-1, 1]
    residual_scale: np.ndarray  # (3,) residual authority as a fraction of the action scale (1 in pure mode)
    noise: np.ndarray  # (n_inner, B, N, 3) pre-drawn sensor noise, or (0, B, N, 3) for none
    active: np.ndarray  # (B,) bool: fleets to advance


# packet payload of a vessel over a link: its measured pose, then its observer's nu_hat, then PK_FIX_LOSS: the
# latest time [s] at which it knows a vessel of its fleet to have had no pose fix (the sensor_dropout fault; what
# a GNSS receiver reports as its fix quality): now while its own receiver has none, else the latest of what it
# sent before and of the times in the packets it holds from its neighbours, so the news spreads hop by hop over
# the links (NO_FIX_LOSS: none known; `Net.payload` keeps each vessel's value between control steps);
# the virtual leader (sender N) sends its path variable theta in column PK_THETA and its rate theta_dot (eq. 27)
# in PK_THETA_RATE
PK_POSE, PK_NU_HAT, PK_FIX_LOSS, PK_THETA, PK_THETA_RATE, PACKET_LEN = 0, 3, 6, 0, 1, 7
NO_FIX_LOSS = -1e9  # [s] PK_FIX_LOSS when no lost fix is known

N_ACT = 5  # actuator state per vessel (n1, n2, n3, delta1, delta2), as `asv_envs.core.actuators.N_ACT`


class Net(NamedTuple):
    """Communication links and faults of every fleet (`asv_envs.core.comm`, `asv_envs.task.faults`).

    The kernels take `net=None` when no scenario has a comm model or faults: numba then
    compiles them without the links-and-faults branches (dead-branch pruning on
    `net is None`), exactly the paper's perfect-information loop.
    """

    links: tuple  # LinkState
    table: tuple  # FaultTable
    faults: tuple  # FaultState at the current control instant
    uniforms: np.ndarray  # (n_inner, B, N, N + 1, 2) pre-drawn uniforms of the link model
    payload: np.ndarray  # (B, N + 1, PACKET_LEN) what each sender sends now; column PK_FIX_LOSS carries over steps


class PairSearch(NamedTuple):
    """Workspace of the formation errors' pair search in large fleets, leading fleet axis B.

    With it (`FleetSim` builds one for fleets of more than `PAIR_SEARCH_MIN` vessels) vessel i's
    errors visit only its graph neighbours and the vessels closer than R_bar (found by a sweep
    along x, `asv_envs.core.neighbours.sweep_close_pairs`) instead of every other vessel; see
    `asv_envs.control.law.error_terms`.
    """

    order: np.ndarray  # (B, N) int64: the vessels by x at the last sweep (a permutation)
    cnt: np.ndarray  # (B, N) int64: vessels closer than R_bar, per vessel ...
    close: np.ndarray  # (B, N, N) int64: ... in close[b, i, :cnt[b, i]], ascending
    adjl: np.ndarray  # (B, N, N) int64: row i's graph neighbours (adj[i, j] != 0), ascending, in adjl[b, i, :deg[b, i]]
    deg: np.ndarray  # (B, N) int64
    cand: np.ndarray  # (B, 2 N) int64 scratch: one vessel's merged candidates


class FleetPairs(NamedTuple):
    """Fleet b's rows of a `PairSearch` (inside a kernel)."""

    order: np.ndarray
    cnt: np.ndarray
    close: np.ndarray
    adjl: np.ndarray
    deg: np.ndarray
    cand: np.ndarray


PAIR_SEARCH_MIN = 32  # fleets of more vessels search pairs by a sweep (fewer: every pair, cheaper)


def pair_search(B: int, N: int) -> PairSearch:
    """A `PairSearch` workspace for B fleets of N vessels."""
    z = np.zeros
    return PairSearch(np.tile(np.arange(N, dtype=np.int64), (B, 1)), z((B, N), np.int64), z((B, N, N), np.int64),
                      z((B, N, N), np.int64), z((B, N), np.int64), z((B, 2 * N), np.int64))


class StepConfig(NamedTuple):
    n_inner: int  # control steps per agent step
    dt: float  # control step [s]
    residual: bool  # run the reference law inside (residual envs, reproduction)
    act_mode: int = 0  # actuator layer, `asv_envs.core.actuation.ACT_*` (0: the force box)
    act_params: object = None  # (N_ACT_PARAMS,) `Actuators.vector()`, or None: the force box (compiled without the layer)
    # internal reference law of the residual mode: None, the paper's law (compiled without the LOS stage), or
    # (LOS_GAINS_LEN,) `LOSParams.vector()`: the underactuated LOS law (`asv_envs.control.los`, reference="los")
    los_gains: object = None


def zero_state(B: int, N: int) -> FleetState:
    """A FleetState of zeros for B fleets of N vessels (gain factors 1: the base gains)."""
    z = np.zeros
    return FleetState(eta=z((B, N, 3)), nu=z((B, N, 3)), eta_m=z((B, N, 3)), eta_prev=z((B, N, 3)),
                      meas_count=z(B, dtype=np.int64), t=z(B), theta=z(B), vartheta=z(B), ctrl=z((B, N, CTRL_LEN)),
                      ctrl_init=z(B, dtype=np.bool_), gain_scale=np.ones((B, N, 3)), z1=z((B, N, 3)), q=z((B, N, 3)), nu_c=z((B, N, 3)),
                      tau_ref=z((B, N, 3)), tau=z((B, N, 3)), tau_plant=z((B, N, 3)), bias=z((B, N, 3)), eta_des=z((B, N, 3)),
                      stats=z((B, N, N_STATS)), diverged=z(B, dtype=np.bool_), tau_cmd=z((B, N, 3)),
                      act_x=z((B, N, N_ACT)), act_cmd=z((B, N, N_ACT)), los_targets=z((B, N, 6)))
