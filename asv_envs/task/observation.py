"""Observation of the formation task: one fixed-size vector per vessel, output feedback only.

Every entry is a function of *measured* poses (noise, sample and hold), the graph,
the formation pattern and -- only where a_i0 = 1 -- the leader's path. Never true
velocities, disturbances or simulator internals. The layout is programmatic
(`observation_layout`), the kernel's offsets derive from it, and the README's and
the env docstrings' table is generated from it (`observation_table`).

Slots: `max_vessels - 1` for other vessels (graph neighbours always, others within
the detection radius; nearest first, so any fleet size fits) and `max_obstacles`
for obstacles within the detection radius (nearest first).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..core.kinematics import to_body, wrap
from ..core.state import NU_HAT, PK_POSE, PK_THETA, R_DETECTION, ZETA_HAT, FleetGraph, FleetLinks, Guidance
from .guidance import formation_scale, path_eval

POS_SCALE = 10.0  # [m] relative positions are divided by this
RATE_SCALE = 0.5  # [m/s] formation-offset rates, pose rates and observer estimates are divided by this
OBS_CLIP = 10.0  # every entry is clipped to [-OBS_CLIP, OBS_CLIP]

SELF_FEATURES = ("z1_x", "z1_y", "z1_psi", "sin_psi", "cos_psi", "offset_rate_x", "offset_rate_y",
                 "pose_rate_x", "pose_rate_y", "pose_rate_psi")
LEADER_FEATURES = ("has_leader", "target_x", "target_y", "target_psi", "tangent_x", "tangent_y")
OTHER_FEATURES = ("valid", "neighbour", "rel_x", "rel_y", "sin_rel_psi", "cos_rel_psi", "desired_rel_x", "desired_rel_y")
OBSTACLE_FEATURES = ("valid", "rel_x", "rel_y", "clearance")
RESIDUAL_FEATURES = ("nu_hat_u", "nu_hat_v", "nu_hat_r", "zeta_hat_u", "zeta_hat_v", "zeta_hat_r",
                     "tau_ref_u", "tau_ref_v", "tau_ref_r", "q_x", "q_y", "q_psi")
LINK_FEATURES = ("age",)  # per other-vessel slot, then one for the leader's theta
# own pose receiver: seconds between its fixes, 1 without a fix; seconds since the latest lost fix in the fleet it knows of
SENSOR_FEATURES = ("fix_period", "no_fix", "fix_loss_age")
AGE_SCALE = 1.0  # [s] packet ages are divided by this

GAIN_FEATURES = ("tau_x", "tau_y", "tau_n", "log_gain_omega", "log_gain_K1", "log_gain_K2")
GAIN_LOG_SCALE = 2.772588722239781  # log(16): the gains block's scale of log(factor)

# what each block means, for the generated tables: (features, quantity, unit and scaling)
BLOCK_DOCS = {
    "self": [(("z1_x", "z1_y", "z1_psi"), "own consensus error z1_i (eq. 22)", "m / 5, rad"),
             (("sin_psi", "cos_psi"), "sin, cos of own measured heading", "-"),
             (("offset_rate_x", "offset_rate_y"), "rate of own formation offset d eta_id / dt", "m/s / 0.5"),
             (("pose_rate_x", "pose_rate_y", "pose_rate_psi"),
              "measured-pose difference over the last agent step / dt (a velocity proxy from poses)", "m/s / 0.5, rad/s")],
    "leader": [(LEADER_FEATURES, "leader block (zeros unless a_i0 = 1): flag, vector to own target "
                "eta_0(theta) + eta_id, heading error, path tangent", "m / 10, rad, -")],
    "others": [(OTHER_FEATURES, "{slots} slots, nearest first, for graph neighbours (always) and other vessels "
                "within the detection radius: valid, is-neighbour, relative position, sin/cos relative heading, "
                "desired relative offset", "m / 10, -")],
    "obstacles": [(OBSTACLE_FEATURES, "{slots} slots, nearest first, for obstacles within the detection radius: "
                   "valid, relative centre, clearance", "m / 10")],
    "reference": [(RESIDUAL_FEATURES, "residual mode only: the law's nu_hat, zeta_hat, tau_ref / action scale, q",
                   "m/s / 0.5, -, m / 5")],
    "gains": [(GAIN_FEATURES, "residual_mode=\"gains\" only: the applied force tau / action scale (the actuators' "
               "own feedback) and log of the current gain factors of omega, K1, K2 / log 16", "-")],
    "links": [(LINK_FEATURES, "with a comm model or faults only: age of the held packet of each other-vessel slot "
               "(0 for vessels only sensed), then of the leader's theta (0 unless a_i0 = 1)", "s")],
    "sensor": [(SENSOR_FEATURES, "sensor_obs=True only: own pose receiver's period between fixes (at most 10), 1 "
                "while it has no fix (sensor dropout), else 0, and the seconds since the latest lost fix of any vessel "
                "of the fleet that the vessel knows of: its own (0 while it lasts) or relayed hop by hop over the "
                "links; 10 when none is known or it is 10 s old", "s, -, s")],
}


def _check_slots(max_vessels, max_obstacles):
    for name, v, lo in (("max_vessels", max_vessels, 1), ("max_obstacles", max_obstacles, 0)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise TypeError(f"{name} must be an integer, got {v!r}")
        if not lo <= int(v) <= 4096:
            raise ValueError(f"{name} must be in {lo}..4096, got {v!r}")


def observation_layout(max_vessels: int = 8, max_obstacles: int = 4, residual: bool = False, links: bool = False,
                       gains: bool = False, sensor: bool = False) -> dict:
    """Layout of one agent's observation vector: name -> (start, stop, feature names).

    Blocks: "self", "leader" (zeros unless a_i0 = 1), "others" (max_vessels - 1 slots,
    nearest first), "obstacles" (max_obstacles slots, nearest first), in residual
    mode "reference" (the reference law's own estimates and outputs), in the gain-scheduling
    mode "gains" (applied force and current gain factors; written by `FleetSim`, not by the
    kernel), with a comm model or faults, "links" (ages of the received values), and with
    `sensor` "sensor" (the own pose receiver's period and fix status, and the age of the latest lost
    fix in the fleet relayed to it over the links; written by `FleetSim`), last.
    A policy trained without the later blocks reads its prefix of a layout with them.
    """
    _check_slots(max_vessels, max_obstacles)
    blocks = [("self", SELF_FEATURES, 1), ("leader", LEADER_FEATURES, 1),
              ("others", OTHER_FEATURES, int(max_vessels) - 1), ("obstacles", OBSTACLE_FEATURES, int(max_obstacles))]
    if residual:
        blocks.append(("reference", RESIDUAL_FEATURES, 1))
    if gains:
        blocks.append(("gains", GAIN_FEATURES, 1))
    if links:
        blocks.append(("links", tuple(f"{k}.age" for k in range(int(max_vessels) - 1)) + ("leader.age",), 1))
    if sensor:
        blocks.append(("sensor", SENSOR_FEATURES, 1))
    out, start = {}, 0
    for name, feats, slots in blocks:
        stop = start + len(feats) * slots
        out[name] = (start, stop, feats if slots == 1 else tuple(f"{k}.{f}" for k in range(slots) for f in feats))
        start = stop
    return out


def observation_size(max_vessels=8, max_obstacles=4, residual=False, links=False, gains=False, sensor=False) -> int:
    """Length of one agent's observation vector."""
    return list(observation_layout(max_vessels, max_obstacles, residual, links, gains, sensor).values())[-1][1]


def observation_table(max_vessels=8, max_obstacles=4, residual=True, links=True, gains=True, sensor=True) -> str:
    """The Markdown table of the observation (README, env docstrings), generated from the layout."""
    lay = observation_layout(max_vessels, max_obstacles, residual, links, gains, sensor)
    rows = ["| index | quantity (body frame of the vessel) | unit, scaling |", "|---|---|---|"]
    for name, (start, stop, _) in lay.items():
        slots = {"others": max_vessels - 1, "obstacles": max_obstacles}.get(name, 1)
        if slots == 0:
            continue
        k = start
        for feats, what, unit in BLOCK_DOCS[name]:
            width = len(feats) * slots if name != "links" else stop - start
            rows.append(f"| {k}–{k + width - 1} | {what.format(slots=slots)} | {unit} |")
            k += width
    return "\n".join(rows)


class ObsLayout(NamedTuple):
    """Block offsets of the observation kernel (from `observation_layout`)."""

    leader: int
    others: int
    n_others: int
    obstacles: int
    n_obstacles: int
    reference: int  # -1 without the reference block
    links: int  # -1 without the links block


def kernel_layout(max_vessels, max_obstacles, residual, links=False, gains=False) -> ObsLayout:
    lay = observation_layout(max_vessels, max_obstacles, residual, links, gains)
    return ObsLayout(lay["leader"][0], lay["others"][0], int(max_vessels) - 1, lay["obstacles"][0],
                     int(max_obstacles), lay["reference"][0] if residual else -1, lay["links"][0] if links else -1)


class OwnTerms(NamedTuple):
    """Fleet b's rows behind the "self" block (`FleetState`)."""

    eta_m: np.ndarray  # (N, 3) measured poses
    eta_prev: np.ndarray  # (N, 3) measured poses at the start of the agent step
    z1: np.ndarray  # (N, 3) consensus errors, eq. (22), body frame


class Reference(NamedTuple):
    """Fleet b's rows behind the "reference" block (`FleetState`, `FleetTask`; read only when lay.reference >= 0)."""

    ctrl: np.ndarray  # (N, CTRL_LEN) observer and TD states
    tau_ref: np.ndarray  # (N, 3) the reference law's unclipped output [N, N, N m]
    q: np.ndarray  # (N, 3) z1 + R^T z3
    action_scale: np.ndarray  # (3,) force of a unit normalised action [N, N, N m]


# feature columns inside the blocks
_S = {f: k for k, f in enumerate(SELF_FEATURES)}
_L = {f: k for k, f in enumerate(LEADER_FEATURES)}
_O = {f: k for k, f in enumerate(OTHER_FEATURES)}
_B = {f: k for k, f in enumerate(OBSTACLE_FEATURES)}
_R = {f: k for k, f in enumerate(RESIDUAL_FEATURES)}
S_Z1, S_SIN, S_COS, S_OFFSET_RATE, S_POSE_RATE = _S["z1_x"], _S["sin_psi"], _S["cos_psi"], _S["offset_rate_x"], _S["pose_rate_x"]
L_FLAG, L_TARGET, L_HEADING, L_TANGENT = _L["has_leader"], _L["target_x"], _L["target_psi"], _L["tangent_x"]
O_VALID, O_NEIGHBOUR, O_REL, O_SIN, O_COS, O_DESIRED = (_O["valid"], _O["neighbour"], _O["rel_x"], _O["sin_rel_psi"],
                                                        _O["cos_rel_psi"], _O["desired_rel_x"])
O_WIDTH = len(OTHER_FEATURES)
B_VALID, B_REL, B_CLEARANCE, B_WIDTH = _B["valid"], _B["rel_x"], _B["clearance"], len(OBSTACLE_FEATURES)
R_NU_HAT, R_ZETA_HAT, R_TAU_REF, R_Q = _R["nu_hat_u"], _R["zeta_hat_u"], _R["tau_ref_u"], _R["q_x"]


@njit(cache=True, inline="always")
def sort_nearest(dist, order, m):
    """Sort the first m entries of dist ascending, carrying order along (selection sort; m is small)."""
    for u in range(m):
        best = u
        for v in range(u + 1, m):
            if dist[v] < dist[best]:
                best = v
        dist[u], dist[best] = dist[best], dist[u]
        order[u], order[best] = order[best], order[u]


@njit(cache=True, inline="always")
def observe_fleet(b, st, task, net, dt, lay, out):
    """Observations of fleet b into out[b] (N, D), from measured and received values only.

    With a comm model or faults (`net` given) a graph neighbour's slot holds what the vessel
    received from it (pose, with the packet's age in the "links" block) and the leader
    block uses the received theta; vessels that are only sensed (within the detection
    radius) keep their measured poses. A lost vessel's own observation is all zeros.
    """
    own = OwnTerms(st.eta_m[b], st.eta_prev[b], st.z1[b])
    graph = FleetGraph(task.adj[b], task.a0[b], task.offsets[b])
    guide = Guidance(task.path[b], task.scale_fn[b])
    ref = Reference(st.ctrl[b], st.tau_ref[b], st.q[b], task.action_scale[b])
    det = task.radii[b, R_DETECTION]
    if net is None:
        observe_terms(own, graph, task.obstacles[b], det, guide, st.t[b], st.theta[b], ref, None, dt, lay, out[b])
    else:
        links = FleetLinks(net.links.held[b], net.links.age[b], net.faults.lost[b])
        observe_terms(own, graph, task.obstacles[b], det, guide, st.t[b], st.theta[b], ref, links, dt, lay, out[b])


@njit(cache=True)
def observe_terms(own, graph, obst, det, guide, t, theta, ref, links, dt, lay, out):
    """The worker of `observe_fleet` on one fleet's arrays into out (N, D).

    own `OwnTerms`; graph `FleetGraph`; obst (K, 3) obstacles; det [m] detection radius; guide `Guidance`;
    t [s], theta the time and path variable; ref `Reference`; links `FleetLinks` or None (perfect exchange);
    dt [s] the agent step; lay `ObsLayout`.
    """
    eta_m, eta_prev, z1 = own.eta_m, own.eta_prev, own.z1
    adj, a0, base = graph.adj, graph.a0, graph.offsets
    path, scale_fn = guide.path, guide.scale_fn
    n = eta_m.shape[0]
    a, adot = formation_scale(scale_fn, t)
    x0, y0, psi0, xt, yt, _ = path_eval(path, theta)
    dist = np.empty(max(n, obst.shape[0]))
    order = np.empty(max(n, obst.shape[0]), dtype=np.int64)
    rel = np.empty((n, 3))  # what vessel i knows of each other vessel j (received or sensed)
    for i in range(n):
        o = out[i]
        o[:] = 0.0
        if links is not None:
            if links.lost[i]:
                continue
        xi, yi, psii = eta_m[i, 0], eta_m[i, 1], eta_m[i, 2]
        c = math.cos(psii)
        s = math.sin(psii)
        o[S_Z1] = z1[i, 0] / POS_SCALE * 2.0  # m / 5
        o[S_Z1 + 1] = z1[i, 1] / POS_SCALE * 2.0
        o[S_Z1 + 2] = z1[i, 2]
        o[S_SIN] = s
        o[S_COS] = c
        rx, ry = to_body(c, s, base[i, 0] * adot, base[i, 1] * adot)
        o[S_OFFSET_RATE] = rx / RATE_SCALE
        o[S_OFFSET_RATE + 1] = ry / RATE_SCALE
        px, py = to_body(c, s, xi - eta_prev[i, 0], yi - eta_prev[i, 1])
        o[S_POSE_RATE] = px / dt / RATE_SCALE
        o[S_POSE_RATE + 1] = py / dt / RATE_SCALE
        o[S_POSE_RATE + 2] = wrap(psii - eta_prev[i, 2]) / dt
        if a0[i] != 0.0:
            if links is not None:  # the path at the theta this vessel received
                x0, y0, psi0, xt, yt, _ = path_eval(path, links.held[i, n, PK_THETA])
            tn = math.hypot(xt, yt)
            g = lay.leader
            gx, gy = to_body(c, s, x0 + base[i, 0] * a - xi, y0 + base[i, 1] * a - yi)
            o[g + L_FLAG] = 1.0
            o[g + L_TARGET] = gx / POS_SCALE
            o[g + L_TARGET + 1] = gy / POS_SCALE
            o[g + L_HEADING] = wrap(psi0 + base[i, 2] * a - psii)
            tx, ty = to_body(c, s, xt, yt)
            o[g + L_TANGENT] = tx / tn
            o[g + L_TANGENT + 1] = ty / tn
        # other vessels: graph neighbours always (communication), others within detection range
        m = 0
        for j in range(n):
            if j == i:
                continue
            rel[j, 0], rel[j, 1], rel[j, 2] = eta_m[j, 0], eta_m[j, 1], eta_m[j, 2]
            if links is not None:
                if adj[i, j] != 0.0:
                    held = links.held
                    rel[j, 0], rel[j, 1], rel[j, 2] = held[i, j, PK_POSE], held[i, j, PK_POSE + 1], held[i, j, PK_POSE + 2]
            dd = math.hypot(rel[j, 0] - xi, rel[j, 1] - yi)
            if adj[i, j] != 0.0 or dd < det:
                dist[m] = dd
                order[m] = j
                m += 1
        sort_nearest(dist, order, m)
        off = lay.others
        for u in range(min(m, lay.n_others)):
            j = order[u]
            rx, ry = to_body(c, s, rel[j, 0] - xi, rel[j, 1] - yi)
            ox, oy = to_body(c, s, (base[j, 0] - base[i, 0]) * a, (base[j, 1] - base[i, 1]) * a)
            dp = rel[j, 2] - psii
            o[off + O_VALID] = 1.0
            o[off + O_NEIGHBOUR] = adj[i, j]
            o[off + O_REL] = rx / POS_SCALE
            o[off + O_REL + 1] = ry / POS_SCALE
            o[off + O_SIN] = math.sin(dp)
            o[off + O_COS] = math.cos(dp)
            o[off + O_DESIRED] = ox / POS_SCALE
            o[off + O_DESIRED + 1] = oy / POS_SCALE
            if links is not None:
                if lay.links >= 0 and adj[i, j] != 0.0:
                    o[lay.links + u] = links.age[i, j] / AGE_SCALE
            off += O_WIDTH
        if links is not None:
            if lay.links >= 0 and a0[i] != 0.0:
                o[lay.links + lay.n_others] = links.age[i, n] / AGE_SCALE
        # obstacles within detection range, nearest first
        m = 0
        for k in range(obst.shape[0]):
            if obst[k, 2] > 0.0:
                cl = math.hypot(obst[k, 0] - xi, obst[k, 1] - yi) - obst[k, 2]
                if cl < det:
                    dist[m] = cl
                    order[m] = k
                    m += 1
        sort_nearest(dist, order, m)
        off = lay.obstacles
        for u in range(min(m, lay.n_obstacles)):
            k = order[u]
            rx, ry = to_body(c, s, obst[k, 0] - xi, obst[k, 1] - yi)
            o[off + B_VALID] = 1.0
            o[off + B_REL] = rx / POS_SCALE
            o[off + B_REL + 1] = ry / POS_SCALE
            o[off + B_CLEARANCE] = dist[u] / POS_SCALE
            off += B_WIDTH
        if lay.reference >= 0:
            off = lay.reference
            for d in range(3):
                o[off + R_NU_HAT + d] = ref.ctrl[i, NU_HAT + d] / RATE_SCALE
                o[off + R_ZETA_HAT + d] = ref.ctrl[i, ZETA_HAT + d] / RATE_SCALE
                o[off + R_TAU_REF + d] = ref.tau_ref[i, d] / ref.action_scale[d]
                o[off + R_Q + d] = ref.q[i, d] / POS_SCALE * 2.0  # m / 5
        for f in range(o.shape[0]):
            o[f] = min(max(o[f], -OBS_CLIP), OBS_CLIP)
