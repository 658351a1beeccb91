"""The batched formation task: B fleets of N vessels stepped in one compiled call.

`FleetSim` owns the state of every fleet (true poses and velocities, measured
poses, the virtual leader's theta/vartheta, the reference controller's states,
disturbance states) and the per-fleet scenario arrays. One call to
`FleetSim.step` advances every fleet by one agent step: `n_inner = dt /
control_dt` sampled-data steps of

1. the control instant: in residual mode the reference law (`asv_envs.control`)
   on the measured poses, tau = clip(tau_ref + residual); in pure mode tau =
   clip(action); in both the formation errors q from measured poses;
2. the path update law of the virtual leader, eq. (27), on those q;
3. one RK4 step of the plant (`asv_envs.dynamics.rk4_vessel`) with tau and w held;
4. a new pose measurement when the sensor is due (sample and hold, noise).

The Gymnasium env, the PettingZoo env and the SB3 vector env are all thin
adapters over this class (the single envs use B = 1).
"""

from __future__ import annotations

import math
import os

import numba
import numpy as np
from numba import njit, prange

from ..control.law import STATE_LEN, ControlParams, control_step, formation_errors
from ..core.disturbances import gauss_markov_step, sinusoid_force
from ..core.dynamics import CYBERSHIP2_LIMITS, N_PARAMS, PRESETS, rk4_vessel
from ..core.kinematics import wrap
from ..task.guidance import PATH_LEN, SCALE_LEN, formation_scale, path_eval
from ..task.reward import RewardWeights
from ..task.scenario import Scenario

def _prefer_workqueue():
    """Use numba's workqueue threading layer unless the user chose one.

    With the default OpenMP layer, the parallel fleet kernel switches the
    process-wide OpenMP thread count that torch also uses, and torch's CPU ops
    then run about 50x slower (measured: tanh on 4096x64 from 0.1 ms to 8 ms).
    The workqueue layer has no such interaction. It can only be chosen before
    the first parallel launch; later it is left alone.
    """
    if "NUMBA_THREADING_LAYER" in os.environ:
        return
    try:
        numba.threading_layer()  # raises ValueError while no layer is initialised
    except ValueError:
        numba.config.THREADING_LAYER = "workqueue"


_prefer_workqueue()

N_STATS = 5  # per vessel: min distance to another vessel, min obstacle clearance, max incident edge, effort, saturation
VARTHETA_BOUND = 5.0  # |vartheta| <= 5 u_s: theta_dot stays within [-4 u_s, 6 u_s]
DIVERGENCE_SPEED = 100.0  # [m/s] or [rad/s]: a state beyond this is numerically diverged


# ----------------------------------------------------------------------------- kernels


@njit(cache=True)
def _targets_one(b, t, theta, pp, base, fs, eta_des):
    """Formation targets of fleet b: eta_des = eta_0(theta) + eta_id(t)."""
    a, _ = formation_scale(fs[b], t[b])
    x0, y0, psi0, _, _, _ = path_eval(pp[b], theta[b])
    for i in range(base.shape[1]):
        eta_des[b, i, 0] = x0 + base[b, i, 0] * a
        eta_des[b, i, 1] = y0 + base[b, i, 1] * a
        eta_des[b, i, 2] = psi0 + base[b, i, 2] * a


@njit(cache=True)
def _advance_one(b, n_inner, dt, residual_mode, action, eta, nu, eta_m, noise, meas_every, meas_count,
                 t, theta, vartheta, cs, ctrl_init, z1, q, nu_c, tau_ref, tau, stats, diverged,
                 adj, a0, pp, base, fs, obst, radii, u_s, pgains, lim, scale, dist, bias, plant, pnom, gains, eta_des):
    n = eta.shape[1]
    has_noise = noise.shape[0] > 0
    for i in range(n):
        stats[b, i, 0] = np.inf
        stats[b, i, 1] = np.inf
        stats[b, i, 2] = 0.0
        stats[b, i, 3] = 0.0
        stats[b, i, 4] = 0.0
    for k in range(n_inner):
        tb = t[b]
        # 1. control instant
        if residual_mode:
            control_step(eta_m[b], tb, theta[b], u_s[b], adj[b], a0[b], pp[b], base[b], fs[b], obst[b], radii[b],
                         gains, pnom, cs[b], ctrl_init[b], action[b], lim[b], dt, z1[b], q[b], nu_c[b], tau_ref[b], tau[b])
            ctrl_init[b] = True
        else:
            formation_errors(eta_m[b], tb, theta[b], adj[b], a0[b], pp[b], base[b], fs[b], obst[b], radii[b], z1[b], q[b])
            for i in range(n):
                for d in range(3):
                    tau[b, i, d] = min(max(action[b, i, d], -lim[b, d]), lim[b, d])
        # 2. path update law, eq. (27)
        _, _, _, xt, yt, pt = path_eval(pp[b], theta[b])
        acc = 0.0
        for i in range(n):
            if a0[b, i] != 0.0:
                c = math.cos(eta_m[b, i, 2])
                s = math.sin(eta_m[b, i, 2])
                rqx = c * q[b, i, 0] - s * q[b, i, 1]  # R_i q_i
                rqy = s * q[b, i, 0] + c * q[b, i, 1]
                acc += a0[b, i] * (xt * rqx + yt * rqy + pt * q[b, i, 2])
        vt = vartheta[b]
        vt1 = vt + dt * (-pgains[b, 0] * (vt + pgains[b, 1] * acc))
        # numerical safeguard, inactive in the paper's runs (|vartheta| <= 3.3 there): near R the
        # collision potential is singular and, under an RL policy, would send theta to -1e7
        vartheta[b] = min(max(vt1, -VARTHETA_BOUND * u_s[b]), VARTHETA_BOUND * u_s[b])
        theta[b] = theta[b] + dt * (u_s[b] - vt)
        # 3. plant, RK4 with tau and w held
        w0, w1, w2 = 0.0, 0.0, 0.0
        if dist[b, 0] == 1.0:
            w0, w1, w2 = sinusoid_force(tb, dist[b, 1])
        bad = False
        for i in range(n):
            rk4_vessel(eta[b, i], nu[b, i], tau[b, i, 0] + w0 + bias[b, i, 0], tau[b, i, 1] + w1 + bias[b, i, 1],
                       tau[b, i, 2] + w2 + bias[b, i, 2], dt, plant[b, i])
            for d in range(3):
                if not (abs(nu[b, i, d]) < DIVERGENCE_SPEED and abs(eta[b, i, d]) < 1e6):
                    bad = True
                e = tau[b, i, d] / scale[b, d]
                stats[b, i, 3] += e * e / (3.0 * n_inner)
                if abs(tau[b, i, d]) >= lim[b, d]:
                    stats[b, i, 4] += 1.0 / (3.0 * n_inner)
        t[b] = tb + dt
        if bad:
            diverged[b] = True
            return
        # 4. measurement (sample and hold)
        meas_count[b] += 1
        if meas_count[b] >= meas_every[b]:
            meas_count[b] = 0
            for i in range(n):
                for d in range(3):
                    eta_m[b, i, d] = eta[b, i, d] + (noise[k, b, i, d] if has_noise else 0.0)
        # safety figures on the true state
        for i in range(n):
            xi, yi = eta[b, i, 0], eta[b, i, 1]
            for j in range(n):
                if j != i:
                    dd = math.hypot(xi - eta[b, j, 0], yi - eta[b, j, 1])
                    stats[b, i, 0] = min(stats[b, i, 0], dd)
                    if adj[b, i, j] != 0.0:
                        stats[b, i, 2] = max(stats[b, i, 2], dd)
            for kk in range(obst.shape[1]):
                if obst[b, kk, 2] > 0.0:
                    cl = math.hypot(xi - obst[b, kk, 0], yi - obst[b, kk, 1]) - obst[b, kk, 2]
                    stats[b, i, 1] = min(stats[b, i, 1], cl)
    _targets_one(b, t, theta, pp, base, fs, eta_des)


@njit(cache=True)
def _advance_serial(active, n_inner, dt, residual_mode, action, eta, nu, eta_m, noise, meas_every, meas_count,
                    t, theta, vartheta, cs, ctrl_init, z1, q, nu_c, tau_ref, tau, stats, diverged,
                    adj, a0, pp, base, fs, obst, radii, u_s, pgains, lim, scale, dist, bias, plant, pnom, gains, eta_des):
    for b in range(eta.shape[0]):
        if active[b]:
            _advance_one(b, n_inner, dt, residual_mode, action, eta, nu, eta_m, noise, meas_every, meas_count,
                         t, theta, vartheta, cs, ctrl_init, z1, q, nu_c, tau_ref, tau, stats, diverged,
                         adj, a0, pp, base, fs, obst, radii, u_s, pgains, lim, scale, dist, bias, plant, pnom, gains, eta_des)


@njit(cache=True, parallel=True)
def _advance_parallel(active, n_inner, dt, residual_mode, action, eta, nu, eta_m, noise, meas_every, meas_count,
                      t, theta, vartheta, cs, ctrl_init, z1, q, nu_c, tau_ref, tau, stats, diverged,
                      adj, a0, pp, base, fs, obst, radii, u_s, pgains, lim, scale, dist, bias, plant, pnom, gains, eta_des):
    for b in prange(eta.shape[0]):
        if active[b]:
            _advance_one(b, n_inner, dt, residual_mode, action, eta, nu, eta_m, noise, meas_every, meas_count,
                         t, theta, vartheta, cs, ctrl_init, z1, q, nu_c, tau_ref, tau, stats, diverged,
                         adj, a0, pp, base, fs, obst, radii, u_s, pgains, lim, scale, dist, bias, plant, pnom, gains, eta_des)


@njit(cache=True)
def _fleet_figures(b, eta, eta_des, adj, rbm, err, broken):
    """Ground-truth figures of fleet b at its current poses.

    Fills err[b] (N,) with the position error to eta_des [m] and broken[b] (N,)
    with the number of incident graph edges longer than rbm [m]; returns
    (closest pair distance, longest graph edge) [m] (inf / 0 when there is none).
    """
    n = eta.shape[1]
    closest = np.inf
    longest = 0.0
    for i in range(n):
        dx = eta[b, i, 0] - eta_des[b, i, 0]
        dy = eta[b, i, 1] - eta_des[b, i, 1]
        err[b, i] = math.sqrt(dx * dx + dy * dy)
        nb = 0
        for j in range(n):
            dx = eta[b, i, 0] - eta[b, j, 0]
            dy = eta[b, i, 1] - eta[b, j, 1]
            d = math.sqrt(dx * dx + dy * dy)
            if adj[b, i, j] > 0.0:
                if d > rbm:
                    nb += 1
                if j > i:
                    longest = max(longest, d)
            if j > i:
                closest = min(closest, d)
        broken[b, i] = nb
    return closest, longest


@njit(cache=True)
def _rewards_kernel(active, div, dt, theta0, theta, u_s, t, duration, eta, eta_des, stats, radii, adj, w,
                    reward, terms, flags, broken, terminated, truncated, done):
    """Per-vessel reward terms (see `RewardWeights`), termination and truncation of every fleet.

    terms (7, B, N): formation, path, effort, collision, obstacle, edge, formation_error;
    flags (2, B, N): collision, obstacle; broken (B, N) int64; w: the six weights in that order.
    """
    B, n = eta.shape[0], eta.shape[1]
    err = terms[6]
    for b in range(B):
        _fleet_figures(b, eta, eta_des, adj, radii[b, 3], err, broken)
        path_err = abs((theta[b] - theta0[b]) / dt - u_s[b]) / u_s[b]
        path_err = 10.0 if path_err > 10.0 else path_err
        hit = div[b]
        for i in range(n):
            col = stats[b, i, 0] < radii[b, 0]
            obs = stats[b, i, 1] < 0.0
            # an edge broken during the step but not at its end still counts once
            nb = broken[b, i]
            if nb == 0 and stats[b, i, 2] > radii[b, 3]:
                nb = 1
            broken[b, i] = nb
            e = err[b, i]
            terms[0, b, i] = -w[0] * (20.0 if e > 20.0 else e)
            terms[1, b, i] = -w[1] * path_err
            terms[2, b, i] = -w[2] * stats[b, i, 3]
            terms[3, b, i] = -w[3] * (1.0 if col else 0.0)
            terms[4, b, i] = -w[4] * (1.0 if obs else 0.0)
            terms[5, b, i] = -w[5] * nb
            flags[0, b, i] = col
            flags[1, b, i] = obs
            hit = hit or col or obs
            r = 0.0
            for k in range(6):
                r += terms[k, b, i]
            reward[b, i] = r if active[b] else 0.0
        terminated[b] = active[b] and hit
        truncated[b] = active[b] and not terminated[b] and t[b] >= duration[b] - 1e-9
        done[b] = done[b] or terminated[b] or truncated[b]


# ----------------------------------------------------------------------------- observations

POS_SCALE = 10.0  # [m] relative positions are divided by this
RATE_SCALE = 0.5  # [m/s] formation-offset rates and pose rates are divided by this
OBS_CLIP = 10.0
SELF_FEATURES = ("z1_x", "z1_y", "z1_psi", "sin_psi", "cos_psi", "offset_rate_x", "offset_rate_y",
                 "pose_rate_x", "pose_rate_y", "pose_rate_psi")
LEADER_FEATURES = ("has_leader", "target_x", "target_y", "target_psi", "tangent_x", "tangent_y")
OTHER_FEATURES = ("valid", "neighbour", "rel_x", "rel_y", "sin_rel_psi", "cos_rel_psi", "desired_rel_x", "desired_rel_y")
OBSTACLE_FEATURES = ("valid", "rel_x", "rel_y", "clearance")
RESIDUAL_FEATURES = ("nu_hat_u", "nu_hat_v", "nu_hat_r", "zeta_hat_u", "zeta_hat_v", "zeta_hat_r",
                     "tau_ref_u", "tau_ref_v", "tau_ref_r", "q_x", "q_y", "q_psi")


def observation_layout(max_vessels: int = 8, max_obstacles: int = 4, residual: bool = False) -> dict:
    """Layout of one agent's observation vector: name -> (start, stop, feature names).

    Blocks: "self" (own consensus error z1 [m/POS_SCALE, rad], heading, own
    formation-offset rate and measured-pose rate in the body frame), "leader"
    (zeros unless a_i0 = 1), "others" (max_vessels - 1 slots, nearest first),
    "obstacles" (max_obstacles slots, nearest first) and, in residual mode,
    "reference" (the reference law's own estimates and outputs).
    """
    blocks = [("self", SELF_FEATURES, 1), ("leader", LEADER_FEATURES, 1),
              ("others", OTHER_FEATURES, max_vessels - 1), ("obstacles", OBSTACLE_FEATURES, max_obstacles)]
    if residual:
        blocks.append(("reference", RESIDUAL_FEATURES, 1))
    out, start = {}, 0
    for name, feats, slots in blocks:
        stop = start + len(feats) * slots
        out[name] = (start, stop, feats if slots == 1 else tuple(f"{k}.{f}" for k in range(slots) for f in feats))
        start = stop
    return out


def observation_size(max_vessels=8, max_obstacles=4, residual=False) -> int:
    return list(observation_layout(max_vessels, max_obstacles, residual).values())[-1][1]


@njit(cache=True)
def _observe_one(b, dt, residual_mode, eta_m, eta_prev, z1, q, t, theta, adj, a0, pp, base, fs, obst, radii, scale,
                 cs, tau_ref, n_others, n_obst, out):
    n = eta_m.shape[1]
    a, adot = formation_scale(fs[b], t[b])
    x0, y0, psi0, xt, yt, _ = path_eval(pp[b], theta[b])
    tn = math.hypot(xt, yt)
    det = radii[b, 5]
    dist = np.empty(n)
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        o = out[b, i]
        o[:] = 0.0
        xi, yi, psii = eta_m[b, i, 0], eta_m[b, i, 1], eta_m[b, i, 2]
        c = math.cos(psii)
        s = math.sin(psii)
        o[0] = z1[b, i, 0] / POS_SCALE * 2.0
        o[1] = z1[b, i, 1] / POS_SCALE * 2.0
        o[2] = z1[b, i, 2]
        o[3] = s
        o[4] = c
        rx, ry = base[b, i, 0] * adot, base[b, i, 1] * adot
        o[5] = (c * rx + s * ry) / RATE_SCALE
        o[6] = (-s * rx + c * ry) / RATE_SCALE
        dx, dy = xi - eta_prev[b, i, 0], yi - eta_prev[b, i, 1]
        o[7] = (c * dx + s * dy) / dt / RATE_SCALE
        o[8] = (-s * dx + c * dy) / dt / RATE_SCALE
        o[9] = wrap(psii - eta_prev[b, i, 2]) / dt
        if a0[b, i] != 0.0:
            gx = x0 + base[b, i, 0] * a - xi
            gy = y0 + base[b, i, 1] * a - yi
            o[10] = 1.0
            o[11] = (c * gx + s * gy) / POS_SCALE
            o[12] = (-s * gx + c * gy) / POS_SCALE
            o[13] = wrap(psi0 + base[b, i, 2] * a - psii)
            o[14] = (c * xt + s * yt) / tn
            o[15] = (-s * xt + c * yt) / tn
        # other vessels: graph neighbours always (communication), others within detection range
        m = 0
        for j in range(n):
            if j == i:
                continue
            dd = math.hypot(eta_m[b, j, 0] - xi, eta_m[b, j, 1] - yi)
            if adj[b, i, j] != 0.0 or dd < det:
                dist[m] = dd
                order[m] = j
                m += 1
        for u in range(m):  # selection sort, nearest first (m <= 15)
            best = u
            for v in range(u + 1, m):
                if dist[v] < dist[best]:
                    best = v
            dist[u], dist[best] = dist[best], dist[u]
            order[u], order[best] = order[best], order[u]
        off = 16
        for u in range(min(m, n_others)):
            j = order[u]
            dx, dy = eta_m[b, j, 0] - xi, eta_m[b, j, 1] - yi
            ox, oy = (base[b, j, 0] - base[b, i, 0]) * a, (base[b, j, 1] - base[b, i, 1]) * a
            dp = eta_m[b, j, 2] - psii
            o[off + 0] = 1.0
            o[off + 1] = adj[b, i, j]
            o[off + 2] = (c * dx + s * dy) / POS_SCALE
            o[off + 3] = (-s * dx + c * dy) / POS_SCALE
            o[off + 4] = math.sin(dp)
            o[off + 5] = math.cos(dp)
            o[off + 6] = (c * ox + s * oy) / POS_SCALE
            o[off + 7] = (-s * ox + c * oy) / POS_SCALE
            off += 8
        off = 16 + 8 * n_others
        # obstacles within detection range, nearest first
        m = 0
        for k in range(obst.shape[1]):
            if obst[b, k, 2] > 0.0:
                cl = math.hypot(obst[b, k, 0] - xi, obst[b, k, 1] - yi) - obst[b, k, 2]
                if cl < det:
                    dist[m] = cl
                    order[m] = k
                    m += 1
        for u in range(m):
            best = u
            for v in range(u + 1, m):
                if dist[v] < dist[best]:
                    best = v
            dist[u], dist[best] = dist[best], dist[u]
            order[u], order[best] = order[best], order[u]
        for u in range(min(m, n_obst)):
            k = order[u]
            dx, dy = obst[b, k, 0] - xi, obst[b, k, 1] - yi
            o[off + 0] = 1.0
            o[off + 1] = (c * dx + s * dy) / POS_SCALE
            o[off + 2] = (-s * dx + c * dy) / POS_SCALE
            o[off + 3] = dist[u] / POS_SCALE
            off += 4
        off = 16 + 8 * n_others + 4 * n_obst
        if residual_mode:
            for d in range(3):
                o[off + d] = cs[b, i, 3 + d] / RATE_SCALE
                o[off + 3 + d] = cs[b, i, 6 + d] / RATE_SCALE
                o[off + 6 + d] = tau_ref[b, i, d] / scale[b, d]
                o[off + 9 + d] = q[b, i, d] / POS_SCALE * 2.0
        for f in range(o.shape[0]):
            o[f] = min(max(o[f], -OBS_CLIP), OBS_CLIP)


@njit(cache=True)
def _observe(dt, residual_mode, eta_m, eta_prev, z1, q, t, theta, adj, a0, pp, base, fs, obst, radii, scale,
             cs, tau_ref, n_others, n_obst, out):
    for b in range(eta_m.shape[0]):
        _observe_one(b, dt, residual_mode, eta_m, eta_prev, z1, q, t, theta, adj, a0, pp, base, fs, obst, radii,
                     scale, cs, tau_ref, n_others, n_obst, out)


@njit(cache=True)
def _refresh_errors(fleets, eta_m, t, theta, adj, a0, pp, base, fs, obst, radii, z1, q, eta_des):
    for b in fleets:
        formation_errors(eta_m[b], t[b], theta[b], adj[b], a0[b], pp[b], base[b], fs[b], obst[b], radii[b], z1[b], q[b])
        _targets_one(b, t, theta, pp, base, fs, eta_des)


# ----------------------------------------------------------------------------- Python side


def _limits(actuator_limits, scenario: Scenario):
    """(clip limits, action scale) from the env's actuator_limits kwarg."""
    if isinstance(actuator_limits, str):
        if actuator_limits == "scenario":
            lim = scenario.limits_or_default()
            return np.array(lim, dtype=np.float64), np.array(lim, dtype=np.float64)
        if actuator_limits == "none":
            return np.full(3, np.inf), np.array(CYBERSHIP2_LIMITS)
        raise ValueError(f"actuator_limits must be 'scenario', 'none' or three positive numbers, got {actuator_limits!r}")
    if actuator_limits is None:
        return _limits("scenario", scenario)
    try:
        lim = np.array(actuator_limits, dtype=np.float64).reshape(3)
    except (TypeError, ValueError):
        raise ValueError(f"actuator_limits must be three positive numbers, got {actuator_limits!r}") from None
    if not (np.all(np.isfinite(lim)) and np.all(lim > 0)):
        raise ValueError(f"actuator_limits must be three positive finite numbers, got {actuator_limits!r}")
    return lim, lim.copy()


class FleetSim:
    """B fleets of the same size N, each with its own scenario, stepped together.

    Args:
        scenarios: list of B Scenarios with the same number of vessels.
        dt: agent step [s]; control_dt: inner control/physics step [s]; dt must be a multiple.
        actuator_limits: "scenario" (the scenario's, else CyberShip II's), "none"
            (no clipping; actions scaled by the CyberShip II limits), or 3 numbers [N, N, N m].
        residual: run the reference law inside and treat actions as corrections.
        residual_scale: per-DOF residual authority as a fraction of the action scale.
        control_params: gains of the reference law (residual mode and its observations).
        max_vessels, max_obstacles: observation slots.
        reward_weights: RewardWeights.
        parallel: use the multi-threaded kernel (worth it for B >= 16).
    """

    def __init__(self, scenarios, dt=0.1, control_dt=0.005, actuator_limits="scenario", residual=False,
                 residual_scale=(0.5, 0.5, 0.5), control_params=None, max_vessels=8, max_obstacles=4,
                 reward_weights=None, parallel=None):
        scenarios = list(scenarios)
        if not scenarios or not all(isinstance(s, Scenario) for s in scenarios):
            raise ValueError("FleetSim needs a non-empty list of Scenario objects")
        n = scenarios[0].n_vessels
        if any(s.n_vessels != n for s in scenarios):
            raise ValueError("all scenarios of a FleetSim must have the same number of vessels")
        for name, v in (("dt", dt), ("control_dt", control_dt)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {v!r}")
        n_inner = round(dt / control_dt)
        if n_inner < 1 or abs(n_inner * control_dt - dt) > 1e-9 * dt:
            raise ValueError(f"dt = {dt} must be a positive integer multiple of control_dt = {control_dt}")
        if n > max_vessels:
            raise ValueError(f"scenario has {n} vessels but max_vessels = {max_vessels}")
        rs = np.array(residual_scale, dtype=np.float64).reshape(-1)
        if rs.size == 1:
            rs = np.repeat(rs, 3)
        if rs.size != 3 or not np.all(np.isfinite(rs)) or np.any(rs < 0):
            raise ValueError(f"residual_scale must be one or three non-negative numbers, got {residual_scale!r}")
        self.actuator_limits = actuator_limits
        _limits(actuator_limits, scenarios[0])  # validate early
        self.B, self.N = len(scenarios), n
        self.dt, self.control_dt, self.n_inner = float(dt), float(control_dt), int(n_inner)
        self.residual = bool(residual)
        self.residual_scale = rs
        self.control_params = control_params if control_params is not None else ControlParams()
        if not isinstance(self.control_params, ControlParams):
            raise ValueError("control_params must be a ControlParams")
        self.gains = self.control_params.vector()
        self.max_vessels, self.max_obstacles = int(max_vessels), int(max_obstacles)
        self.reward_weights = reward_weights if reward_weights is not None else RewardWeights()
        if not isinstance(self.reward_weights, RewardWeights):
            raise ValueError("reward_weights must be a RewardWeights")
        self.parallel = self.B >= 16 if parallel is None else bool(parallel)
        self.K = max(self.max_obstacles, max(len(s.obstacles) for s in scenarios))
        self.obs_dim = observation_size(self.max_vessels, self.max_obstacles, self.residual)
        B, N, K = self.B, self.N, self.K
        f = np.float64
        self.adj, self.a0 = np.zeros((B, N, N)), np.zeros((B, N))
        self.pp, self.base, self.fs = np.zeros((B, PATH_LEN)), np.zeros((B, N, 3)), np.zeros((B, SCALE_LEN))
        self.obst, self.radii = np.zeros((B, K, 3)), np.zeros((B, 6))
        self.u_s, self.pgains = np.zeros(B), np.zeros((B, 2))
        self.lim, self.scale = np.zeros((B, 3)), np.zeros((B, 3))
        self.dist, self.plant = np.zeros((B, 2)), np.zeros((B, N, N_PARAMS))
        self.gm_sigma, self.gm_tau = np.zeros((B, 3)), np.ones(B)
        self.gm_on, self.gm_mean = np.zeros(B, dtype=bool), np.zeros((B, 3))
        self.noise_std = np.zeros((B, 3))
        self.meas_every = np.ones(B, dtype=np.int64)
        self.duration = np.zeros(B)
        self.pnom = None
        # state
        self.eta, self.nu, self.eta_m, self.eta_prev = (np.zeros((B, N, 3), f) for _ in range(4))
        self.meas_count = np.zeros(B, dtype=np.int64)
        self.t, self.theta, self.vartheta = np.zeros(B), np.zeros(B), np.zeros(B)
        self.cs = np.zeros((B, N, STATE_LEN))
        self.ctrl_init = np.zeros(B, dtype=np.bool_)
        self.z1, self.q, self.nu_c = (np.zeros((B, N, 3)) for _ in range(3))
        self.tau_ref, self.tau, self.bias = (np.zeros((B, N, 3)) for _ in range(3))
        self.eta_des = np.zeros((B, N, 3))
        self.stats = np.zeros((B, N, N_STATS))
        self.diverged = np.zeros(B, dtype=np.bool_)
        self.done = np.ones(B, dtype=bool)
        self.obs = np.zeros((B, N, self.obs_dim))
        self.scenarios = [None] * B
        for b, s in enumerate(scenarios):
            self.set_scenario(b, s)
        self._no_noise = np.zeros((0, B, N, 3))
        self._w_src, self._w = None, None  # reward weights as the kernel's vector, rebuilt if reward_weights changes

    # -- scenario and reset ---------------------------------------------------------
    def set_scenario(self, b: int, sc: Scenario):
        """Load scenario `sc` into fleet slot b (takes effect at its next reset)."""
        if sc.n_vessels != self.N:
            raise ValueError(f"scenario {sc.name!r} has {sc.n_vessels} vessels; this simulator has {self.N}")
        if len(sc.obstacles) > self.K:
            raise ValueError(f"scenario {sc.name!r} has {len(sc.obstacles)} obstacles; at most {self.K} fit")
        period = sc.sensor.period
        every = 1 if period is None else round(period / self.control_dt)
        if period is not None and (every < 1 or abs(every * self.control_dt - period) > 1e-9):
            raise ValueError(f"sensor period {period} s must be a positive multiple of control_dt = {self.control_dt}")
        lim, scale = _limits(self.actuator_limits, sc)
        self.scenarios[b] = sc
        self.adj[b] = sc.adjacency
        self.a0[b] = sc.leader_weights
        self.pp[b] = sc.path.vector()
        self.base[b] = sc.formation.offsets
        self.fs[b] = sc.formation.vector()
        self.obst[b] = 0.0
        self.obst[b, : len(sc.obstacles)] = sc.obstacles
        self.radii[b] = sc.radii.vector()
        self.u_s[b] = sc.u_s
        self.pgains[b] = sc.path_gains
        self.lim[b], self.scale[b] = lim, scale
        d = sc.disturbance
        self.dist[b] = (1.0 if d.kind == "sinusoid" else 0.0, d.scale)
        self.gm_on[b] = d.kind == "gauss_markov"
        self.gm_sigma[b], self.gm_tau[b], self.gm_mean[b] = d.sigma, d.tau_c, d.bias
        params = PRESETS[sc.vessel]
        self.plant[b] = params.vector(sc.mismatch.mass_scale, sc.mismatch.damping_scale)
        pnom = params.vector()
        if self.pnom is None:
            self.pnom = pnom
        elif not np.array_equal(self.pnom, pnom):
            raise ValueError("all fleets of a FleetSim must share the controller's nominal vessel model")
        self.noise_std[b] = (sc.sensor.position_noise, sc.sensor.position_noise, sc.sensor.heading_noise)
        self.meas_every[b] = every
        self.duration[b] = sc.duration

    def reset(self, rng: np.random.Generator, fleets=None, eta=None, nu=None):
        """Reset fleets (all by default) to their scenario's start, or to the given (N, 3) eta / nu."""
        fleets = np.arange(self.B) if fleets is None else np.atleast_1d(np.asarray(fleets, dtype=np.int64))
        for b in fleets:
            sc = self.scenarios[b]
            e0 = sc.initial_eta if eta is None else eta
            n0 = sc.initial_nu if nu is None else nu
            self.eta[b], self.nu[b] = e0, n0
        self.t[fleets] = 0.0
        self.theta[fleets] = 0.0
        self.vartheta[fleets] = 0.0
        self.meas_count[fleets] = 0
        self.eta_m[fleets] = self.eta[fleets] + self.noise_std[fleets, None, :] * rng.standard_normal((len(fleets), self.N, 3))
        self.eta_prev[fleets] = self.eta_m[fleets]
        self.cs[fleets] = 0.0
        self.cs[fleets, :, 0:3] = self.eta_m[fleets]  # eta_hat(0) = measured eta(0)
        self.ctrl_init[fleets] = False
        self.tau[fleets] = 0.0
        self.tau_ref[fleets] = 0.0
        self.diverged[fleets] = False
        self.done[fleets] = False
        self._initial_stats(fleets)
        g = fleets[self.gm_on[fleets]]
        self.bias[fleets] = 0.0
        if len(g):  # stationary start of the Gauss-Markov forces
            self.bias[g] = self.gm_mean[g, None] + self.gm_sigma[g, None] * rng.standard_normal((len(g), self.N, 3))
        for b in fleets:
            self.bias[b] += 0.0 if self.gm_on[b] else self.gm_mean[b]
        _refresh_errors(fleets, self.eta_m, self.t, self.theta, self.adj, self.a0, self.pp, self.base, self.fs,
                        self.obst, self.radii, self.z1, self.q, self.eta_des)
        if self.residual:  # the reference law's first output, for the observation
            self._reference_preview(fleets)
        self._observe()
        return self.obs

    def _initial_stats(self, fleets):
        """Safety figures of the reset poses (later steps accumulate them in the kernel)."""
        for b in fleets:
            p = self.eta[b, :, :2]
            d = np.linalg.norm(p[:, None] - p[None], axis=-1)
            np.fill_diagonal(d, np.inf)
            self.stats[b, :, 0] = d.min(axis=1)
            ob = self.obst[b][self.obst[b, :, 2] > 0]
            self.stats[b, :, 1] = (np.min(np.hypot(p[:, None, 0] - ob[:, 0], p[:, None, 1] - ob[:, 1]) - ob[:, 2], axis=1)
                                   if len(ob) else np.inf)
            np.fill_diagonal(d, 0.0)
            self.stats[b, :, 2] = np.max(np.where(self.adj[b] > 0, d, 0.0), axis=1)
            self.stats[b, :, 3:] = 0.0

    def _reference_preview(self, fleets):
        from ..control.law import control_law

        nu_c = np.zeros((self.N, 3))
        for b in fleets:
            control_law(self.eta_m[b], self.t[b], self.theta[b], self.u_s[b], self.adj[b], self.a0[b], self.pp[b],
                        self.base[b], self.fs[b], self.obst[b], self.radii[b], self.gains, self.pnom, self.cs[b].copy(),
                        False, self.z1[b], self.q[b], nu_c, self.tau_ref[b])

    def _observe(self):
        _observe(self.dt, self.residual, self.eta_m, self.eta_prev, self.z1, self.q, self.t, self.theta, self.adj,
                 self.a0, self.pp, self.base, self.fs, self.obst, self.radii, self.scale, self.cs, self.tau_ref,
                 self.max_vessels - 1, self.max_obstacles, self.obs)

    # -- stepping -------------------------------------------------------------------
    def check_action(self, action) -> np.ndarray:
        """Validate a normalised action of shape (B, N, 3); returns a float64 copy clipped to [-1, 1]."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.B, self.N, 3):
            raise ValueError(f"action must have shape {(self.B, self.N, 3)} (fleets, vessels, 3), got {a.shape}")
        if not np.isfinite(a).all():
            bad = np.argwhere(~np.isfinite(a))[0]
            raise ValueError(f"action contains NaN or infinite values (first at index {tuple(int(x) for x in bad)})")
        return np.minimum(np.maximum(a, -1.0), 1.0)

    def step(self, action, rng: np.random.Generator, active=None):
        """Advance every active fleet by one agent step.

        Args:
            action: (B, N, 3) normalised actions in [-1, 1] (validated by `check_action`).
            rng: generator for sensor noise and Gauss-Markov forces.
            active: optional (B,) bool mask of fleets to advance (default: not done).
        Returns:
            (obs (B, N, D), reward (B, N), terminated (B,), truncated (B,), terms dict of (B, N) arrays).
        """
        a = self.check_action(action)
        active = ~self.done if active is None else np.asarray(active, dtype=bool)
        tau_cmd = a * (self.residual_scale if self.residual else 1.0) * self.scale[:, None, :]
        snapshot = (self.eta.copy(), self.nu.copy())  # restored where the state diverges
        self.eta_prev[:] = self.eta_m
        theta0 = self.theta.copy()
        g = np.flatnonzero(self.gm_on & active)
        if len(g):
            self.bias[g] = self.gm_mean[g, None] + gauss_markov_step(
                self.bias[g] - self.gm_mean[g, None], self.gm_sigma[g, None], self.gm_tau[g, None], self.dt, rng)
        noisy = active & (self.noise_std > 0).any(axis=1)
        if noisy.any():
            noise = rng.standard_normal((self.n_inner, self.B, self.N, 3)) * self.noise_std[None, :, None, :]
        else:
            noise = self._no_noise
        kernel = _advance_parallel if self.parallel else _advance_serial
        kernel(active, self.n_inner, self.control_dt, self.residual, tau_cmd, self.eta, self.nu, self.eta_m, noise,
               self.meas_every, self.meas_count, self.t, self.theta, self.vartheta, self.cs, self.ctrl_init, self.z1,
               self.q, self.nu_c, self.tau_ref, self.tau, self.stats, self.diverged, self.adj, self.a0, self.pp,
               self.base, self.fs, self.obst, self.radii, self.u_s, self.pgains, self.lim, self.scale, self.dist,
               self.bias, self.plant, self.pnom, self.gains, self.eta_des)
        div = self.diverged & active
        if div.any():  # restore the last finite state so observations stay finite
            self.eta[div], self.nu[div] = snapshot[0][div], snapshot[1][div]
            self.eta_m[div] = self.eta_prev[div]
            self.stats[div] = np.nan_to_num(self.stats[div], posinf=1e3)
        self._observe()
        return self.obs, *self._rewards(active, theta0, div)

    def _rewards(self, active, theta0, div):
        w = self.reward_weights
        if self._w_src is not w:
            self._w_src = w
            self._w = np.array([w.formation, w.path, w.effort, w.collision, w.obstacle, w.edge], dtype=np.float64)
        B, N = self.B, self.N
        reward, terms = np.empty((B, N)), np.empty((7, B, N))
        flags, broken = np.empty((2, B, N), dtype=np.bool_), np.empty((B, N), dtype=np.int64)
        terminated, truncated = np.empty(B, dtype=np.bool_), np.empty(B, dtype=np.bool_)
        _rewards_kernel(active, div, self.dt, theta0, self.theta, self.u_s, self.t, self.duration, self.eta,
                        self.eta_des, self.stats, self.radii, self.adj, self._w, reward, terms, flags, broken,
                        terminated, truncated, self.done)
        names = ("formation", "path", "effort", "collision", "obstacle", "edge", "formation_error")
        out = dict(zip(names, terms))
        out["collision_flag"], out["obstacle_flag"], out["broken_edges"] = flags[0], flags[1], broken
        return reward, terminated, truncated, out

    # -- ground truth -----------------------------------------------------------------
    def fleet_info(self, b: int) -> dict:
        """Ground truth of fleet b for evaluation (never part of observations)."""
        st = self.stats[b]
        err, broken = np.empty((1, self.N)), np.empty((1, self.N), dtype=np.int64)
        sl = slice(b, b + 1)
        closest, longest = _fleet_figures(0, self.eta[sl], self.eta_des[sl], self.adj[sl], self.radii[b, 3], err, broken)
        return {
            "t": float(self.t[b]),
            "theta": float(self.theta[b]),
            "eta": self.eta[b].copy(),
            "nu": self.nu[b].copy(),
            "tau": self.tau[b].copy(),
            "eta_meas": self.eta_m[b].copy(),
            "eta_des": self.eta_des[b].copy(),
            "formation_error": err[0],
            "closest_vessel": closest,
            "closest_obstacle": float(st[:, 1].min()) if len(self.scenarios[b].obstacles) else math.inf,
            "longest_edge": longest,
            "min_pair_step": st[:, 0].copy(),
            "min_obstacle_clearance_step": st[:, 1].copy(),
            "max_edge_step": st[:, 2].copy(),
            "saturation": st[:, 4].copy(),
            "diverged": bool(self.diverged[b]),
        }
