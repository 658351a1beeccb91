"""The inner sampled-data step of B fleets, as named stages (spec section 5).

Each of the `n_inner = dt / control_dt` control steps of one agent step reads like the
paper's loop:

0. faults and links (only with a comm model or faults): the fault state at t, then
   every due packet sent and every arrived one delivered (`asv_envs.core.comm`);
1. law: the reference law on the measured poses (or with `ControlParams.observer_pose` on its
   observer's estimates, `law_poses`; with `ControlParams.dead_reckoning` a vessel without a
   fix at its estimate, `dead_reckoned`) (residual mode: the paper's law, or with
   reference="los" the underactuated LOS law of `asv_envs.control.los`), else only the
   formation errors q that the path update needs (`asv_envs.control.law`);
2. actuate: action (and tau_ref) -> applied tau, scaling and clipping in one place
   (`asv_envs.core.actuation`; with `actuators="cybership2"` through the thrust
   allocation, shaft lag and rate limits to the produced force), then actuator faults
   -> the force the plant receives;
3. observer and TD, driven by the applied tau and the measured (or dead-reckoned) poses (residual mode);
4. path update law of the virtual leader, eq. (27);
5. plant: RK4 with tau and w held (`asv_envs.core.plant`);
6. measure: sample-and-hold pose measurement with noise;
7. safety: pair, edge and obstacle figures of the true poses (`asv_envs.task.safety`).

After the last control step the formation targets eta_des are updated.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numba
import numpy as np
from numba import njit, prange

from ..control.law import (G_DEAD_RECKON, G_OBS_POSE, G_PREDICT, dead_reckoned, error_terms, fix_flags, fleet_pairs,
                           formation_errors, law_packets, law_poses, law_terms, observer_td_step, path_speed,
                           predict_packets, restart_on_fix)
from ..control.los import LG_OMEGA, eso_update, formation_target_rates, los_law
from ..core.actuation import actuate_force, actuate_layer, effort_figures
from ..core.plant import measure_fleet, plant_force, rk4_fleet, rk4_fleet_waves
from ..core.comm import comm_step
from ..core.state import (DIST_WAVES, FleetGraph, Guidance, LawOut, Net, NU_HAT, PK_FIX_LOSS, PK_NU_HAT, PK_POSE, PK_THETA, PK_THETA_RATE,
                          R_BAR_M, ST_EFFORT, ST_SATURATION)
from ..task.faults import actuated, fault_state_at
from ..task.guidance import formation_targets
from ..task.observation import observe_fleet
from ..task.reward import fleet_rewards, rewards
from ..task.safety import accumulate_safety, accumulate_safety_near, reset_safety


def fixed_threading_layer():
    """numba's threading layer if it can no longer be chosen here, else None: the layer a parallel
    kernel already ran with, or the user's NUMBA_THREADING_LAYER."""
    try:
        return numba.threading_layer()  # raises ValueError while no layer is initialised
    except ValueError:
        pass
    if "NUMBA_THREADING_LAYER" in os.environ:
        return numba.config.THREADING_LAYER
    return None


def _layer_is_ours():
    """True while the package may still choose numba's layer: none launched, none chosen by the user
    (NUMBA_THREADING_LAYER or NUMBA_THREADING_LAYER_PRIORITY)."""
    return fixed_threading_layer() is None and "NUMBA_THREADING_LAYER_PRIORITY" not in os.environ


def _prefer_openmp():
    """Use numba's OpenMP threading layer where it loads, else workqueue, unless the user chose one.

    OpenMP ran the 256-fleet vec env about 1.3x faster than workqueue here, in a bare process and
    inside SB3 training (README, Speed). Its two hazards are handled where they arise:
    `FleetSim.step` restores torch's thread count after each parallel launch (OpenMP sets the
    process-wide count that torch's CPU ops use), and a process forked from one that already
    launched OpenMP threads runs the serial kernel (`forked_after_openmp`; GNU OpenMP is not
    fork-safe and terminates such a child at its first parallel launch), and any other forked child
    uses workqueue (`_note_fork`). The layer can only be chosen before the first parallel launch;
    later it is left alone.
    """
    if _layer_is_ours():
        numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]
        numba.config.THREADING_LAYER = "default"


_prefer_openmp()
_FORKED_AFTER_OPENMP = False


def _note_fork():
    """In a forked child: never launch OpenMP threads here. If the parent had launched numba's OpenMP
    threads, the parallel kernel must not run (`forked_after_openmp`); if it had launched none, the
    parent may still have used OpenMP through torch (the same libgomp), and numba's OpenMP layer would
    then hang at its first launch here, so a layer the user did not choose becomes workqueue."""
    global _FORKED_AFTER_OPENMP
    try:
        _FORKED_AFTER_OPENMP = numba.threading_layer() == "omp"  # the parent's layer, if it had launched one
    except ValueError:  # no numba threads yet: this process launches its own, but not OpenMP's
        if _layer_is_ours():
            numba.config.THREADING_LAYER = "workqueue"


os.register_at_fork(after_in_child=_note_fork)


def forked_after_openmp() -> bool:
    """True in a process forked from one that had already launched numba's OpenMP threads: a parallel
    kernel here would be terminated by GNU OpenMP ("fork() called from a process already using GNU OpenMP")."""
    return _FORKED_AFTER_OPENMP


@njit(cache=True)
def relay_fix_loss(t, dropout, held, topo, pay):
    """Each vessel's latest known lost fix into its payload's PK_FIX_LOSS column (one fleet's arrays): t [s] now if
    its receiver has none (dropout (N,)), else the latest of its value there (from the control step before) and of the held packets
    (N, N + 1, PACKET_LEN) of its links (topo (N, N + 1)); pay (N + 1, PACKET_LEN).

    Not inlined into the step: the comm cases' trajectories are chaotic, and a change to the inlined step's
    compiled code can move their last bits (and, 250 s later, their formation RMS by a few per cent)."""
    n = dropout.shape[0]
    for j in range(n):
        known = t if dropout[j] else pay[j, PK_FIX_LOSS]
        for k in range(n):
            if topo[j, k] and held[j, k, PK_FIX_LOSS] > known:
                known = held[j, k, PK_FIX_LOSS]
        pay[j, PK_FIX_LOSS] = known


@njit(cache=True, inline="always")
def links_and_faults(b, k, t, st, task, net, horizon, poses):
    """Stage 0: the fault state at t, the link model's sends and deliveries of fleet b, and what its
    vessels' law takes the held packets to say now (`predict_packets` with the law's horizon [s]).
    poses (N, 3): the poses the vessels send, those their law reads (`law_poses`)."""
    fault_state_at(b, net.table, t, net.faults)
    pay = net.payload[b]
    n = st.eta.shape[1]
    for i in range(n):  # a lost vessel leaves the graph for good: its incident edges drop (the reset restores them)
        if net.faults.lost[b, i]:
            task.a0[b, i] = 0.0
            for j in range(n):
                task.adj[b, i, j] = 0.0
                task.adj[b, j, i] = 0.0
    for j in range(n):  # each vessel sends the pose its law reads (measured, or its estimate), its velocity estimate
        for d in range(3):  # and the latest lost fix it knows of (`relay_fix_loss`)
            pay[j, PK_POSE + d] = poses[j, d]
            pay[j, PK_NU_HAT + d] = st.ctrl[b, j, NU_HAT + d]
    relay_fix_loss(t, net.faults.sensor_dropout[b], net.links.held[b], net.links.topo[b], pay)
    pay[n, PK_THETA] = st.theta[b]  # the virtual leader sends theta and its rate, eq. (27)
    pay[n, PK_THETA_RATE] = task.u_s[b] - st.vartheta[b]
    comm_step(b, net.links, t, pay, st.eta[b], net.faults.link_up[b], net.faults.leader_up[b], net.uniforms[k, b])
    if horizon > 0.0:  # without a horizon the law reads the held packets themselves (`law_packets`)
        lk = net.links
        predict_packets(lk.held[b], lk.age[b], lk.topo[b], horizon, lk.predicted[b])


@njit(cache=True)
def faulty_actuators(b, tau, tau_plant, net):
    """Stage 2b: the force each vessel's actuators deliver (effectiveness, stuck DOFs; lost vessels 0).

    tau, tau_plant: fleet b's (N, 3) commanded and delivered forces [N, N, N m].
    """
    for i in range(tau.shape[0]):
        for d in range(3):
            tau_plant[i, d] = tau[i, d]
            if net is not None:
                tau_plant[i, d] = 0.0 if net.faults.lost[b, i] else actuated(net.faults, b, i, d, tau[i, d])


@njit(cache=True)
def fleet_net(b, net, horizon):
    """What the stages of fleet b read from links and faults, or four None (the perfect exchange).

    Returns what the law reads of the held packets (N, N + 1, PACKET_LEN) of `asv_envs.core.comm`
    (`law_packets` with the law's link prediction horizon [s]), the current force (3,),
    sensor dropout flags (N,) and outlier offsets (N, 3) of `asv_envs.task.faults`.
    """
    if net is None:
        return None, None, None, None
    f = net.faults
    return law_packets(net.links, b, horizon), f.current[b], f.sensor_dropout[b], f.outlier[b]


@njit(cache=True)
def los_law_stage(b, gains, st, task, law, net):
    """Stage 1 with reference="los", after the errors q (eq. 22; the path update and the observation need them): the
    underactuated LOS law (`asv_envs.control.los`: formation_target_rates, then los_law) into st.tau_ref[b] = [X, 0, N].

    The LOS observer (eq. 16) is st.ctrl[b]'s first LOS_STATE_LEN columns (eta_hat, nu_hat, zeta_hat,
    the paper's observer columns). theta_dot = u_s - vartheta, the rate of eq. (27) at this instant.
    gains: (LOS_GAINS_LEN,) `LOSParams.vector()`, or None: nothing (numba prunes the body).
    """
    if gains is None:
        return
    formation_target_rates(task.path[b], st.theta[b], task.u_s[b] - st.vartheta[b], task.scale_fn[b], st.t[b],
                           task.offsets[b], task.scale_cap[b], st.los_targets[b])
    los_law(st.eta_m[b], st.los_targets[b], task.adj[b], task.a0[b], task.obstacles[b], task.radii[b], gains,
            law.plant_nominal, task.los_limits[b], st.ctrl[b], st.tau_ref[b])


@njit(cache=True)
def los_observer_stage(b, gains, st, law, dt):
    """Stage 3 with reference="los": the LOS observer (eq. 16, forward Euler over dt [s]) driven by the
    applied st.tau[b]; gains None: nothing (pruned)."""
    if gains is None:
        return
    eso_update(st.eta_m[b], st.tau[b], law.plant_nominal, gains[LG_OMEGA], dt, st.ctrl[b])


@njit(cache=True)
def advance_fleet(b, cfg, inp, st, task, law, net, pairs):
    """Advance fleet b by one agent step (cfg.n_inner control steps of cfg.dt).

    pairs: None, or a `PairSearch` workspace (large fleets): the formation errors then visit
    graph neighbours and vessels within R_bar only, with the same results (`error_terms`).

    The stages call their workers on fleet b's arrays, taken once here: an inlined stage
    that received the bundles would make numba count references to every array in them
    at every call (about 4 ns per array, 1 us per control step of a fleet).
    """
    stats = st.stats[b]
    reset_safety(stats)
    for i in range(stats.shape[0]):
        stats[i, ST_EFFORT] = 0.0
        stats[i, ST_SATURATION] = 0.0
    eta, eta_m, z1, q, nu_c, ctrl, gs = st.eta[b], st.eta_m[b], st.z1[b], st.q[b], st.nu_c[b], st.ctrl[b], st.gain_scale[b]
    adj, a0, base, obst, radii = task.adj[b], task.a0[b], task.offsets[b], task.obstacles[b], task.radii[b]
    scale_fn, path, u_s, path_gains, plant = task.scale_fn[b], task.path[b], task.u_s[b], task.path_gains[b], task.plant[b]
    nu, tau, tau_ref, tau_plant, bias = st.nu[b], st.tau[b], st.tau_ref[b], st.tau_plant[b], st.bias[b]
    gains, pnom, dt, scale, limits = law.gains, law.plant_nominal, cfg.dt, task.action_scale[b], task.limits[b]
    graph, guide, law_out = FleetGraph(adj, a0, base), Guidance(path, scale_fn), LawOut(q, nu_c, tau_ref)
    held, current, dropout, outlier = fleet_net(b, net, law.gains[G_PREDICT])
    fp = fleet_pairs(b, pairs, adj)
    obs_pose = cfg.residual and law.gains[G_OBS_POSE] != 0.0  # the law reads eta_hat (`law_poses`)
    buf = np.empty_like(eta_m) if obs_pose else eta_m
    # without a fix a vessel's observer and law take its eta_hat as measured (`dead_reckoned`)
    reckon = cfg.residual and law.gains[G_DEAD_RECKON] != 0.0
    rbuf = np.empty_like(eta_m) if reckon else eta_m
    was = np.zeros(eta_m.shape[0] if reckon else 0, dtype=np.bool_)  # the no-fix flags before a step's fault update
    for k in range(cfg.n_inner):
        t = st.t[b]
        meas = dead_reckoned(eta_m, ctrl, dropout, rbuf) if reckon else eta_m  # (the flags the last measurement had)
        pose = law_poses(meas, ctrl, gains, buf) if obs_pose else meas  # what the law takes the poses to be
        if reckon:
            fix_flags(dropout, was)
        # 0. faults and links
        if net is not None:
            links_and_faults(b, k, t, st, task, net, law.gains[G_PREDICT], pose)
        # 1. law at the control instant, from measured and received values: errors q (eq. 22), nu_c and tau_ref;
        # in pure RL only the path update law reads q, so until the last inner step (whose z1 the observation
        # shows) only the leader-informed vessels' rows are needed
        informed_only = not cfg.residual and k < cfg.n_inner - 1
        error_terms(pose, graph, obst, radii, guide, t, st.theta[b], held, z1, q, fp, informed_only)
        if cfg.residual and cfg.los_gains is not None:  # reference="los" (the paper's law compiles without it)
            los_law_stage(b, cfg.los_gains, st, task, law, net)
        elif cfg.residual:
            law_terms(pose, graph, guide, t, st.theta[b], u_s, ctrl, gs, st.ctrl_init[b], law, held, law_out)
        # 2. actuate: the force box, or the actuator layer (cfg.act_params; the force box compiles without it)
        if cfg.act_params is None:
            actuate_force(inp.action[b], tau_ref, cfg.residual, inp.residual_scale, scale, limits, tau)
        else:
            actuate_layer(b, cfg.act_mode, cfg.act_params, cfg.residual, cfg.dt, inp, st, task)
        faulty_actuators(b, tau, tau_plant, net)
        # 3. observer and TD with the force the law applied
        if cfg.residual and cfg.los_gains is not None:
            los_observer_stage(b, cfg.los_gains, st, law, cfg.dt)
        elif cfg.residual:
            observer_td_step(meas, tau, nu_c, gs, gains, pnom, dt, ctrl)
            st.ctrl_init[b] = True
        # 4. path update law, eq. (27)
        st.theta[b], st.vartheta[b] = path_speed(pose, q, a0, path, path_gains, u_s, st.theta[b], st.vartheta[b], dt)
        # 5. plant
        w0, w1, w2 = plant_force(t, task.dist_kind[b], task.dist_scale[b], current)
        if task.dist_kind[b] == DIST_WAVES:  # each vessel's wave force at its pose, held over dt
            bad = rk4_fleet_waves(eta, nu, tau_plant, bias, plant, w0, w1, w2, dt, task.waves[b], t)
        else:
            bad = rk4_fleet(eta, nu, tau_plant, bias, plant, w0, w1, w2, dt)
        effort_figures(tau, scale, limits, cfg.n_inner, stats, ST_EFFORT, ST_SATURATION)
        st.t[b] = t + dt
        if bad:
            st.diverged[b] = True
            return
        # 6. measure
        st.meas_count[b] = measure_fleet(eta, eta_m, inp.noise, k, b, st.meas_count[b], task.meas_every[b], dropout,
                                         outlier)
        if reckon:  # a fix back: the observer's pose restarts at it
            restart_on_fix(eta_m, ctrl, was, dropout)
        # 7. safety figures on the true state
        if pairs is None:  # (pruned at compile time: fp is None exactly then)
            accumulate_safety(eta, adj, obst, stats)
        else:  # large fleet: the pairs within the connectivity radius by a sweep (same figures)
            accumulate_safety_near(eta, adj, obst, stats, fp, radii[R_BAR_M])
    formation_targets(b, st, task)


@njit(cache=True)
def advance_serial(cfg, inp, st, task, law, net, pairs):
    """advance_fleet for every active fleet, one after the other."""
    for b in range(st.eta.shape[0]):
        if inp.active[b]:
            advance_fleet(b, cfg, inp, st, task, law, net, pairs)


@njit(cache=True)
def refresh_errors(fleets, st, task, law, net):
    """Formation errors z1, q and targets eta_des of the given fleets (after a reset)."""
    for b in fleets:
        formation_errors(b, st, task, law, net)
        formation_targets(b, st, task)


class StartState(NamedTuple):
    """Scratch copies of the FleetState arrays at the start of an agent step (`save_start`): restored
    where a fleet diverges, so its observations stay finite; theta also gives the path term's speed."""

    eta: np.ndarray  # (B, N, 3)
    nu: np.ndarray  # (B, N, 3)
    t: np.ndarray  # (B,)
    theta: np.ndarray  # (B,)
    vartheta: np.ndarray  # (B,)
    ctrl: np.ndarray  # (B, N, CTRL_LEN)
    act_x: np.ndarray  # (B, N, N_ACT) actuator states (the cybership2 layer)
    # the forces observed and reported, which a diverged step leaves NaN: tau_ref (the observation), tau (the gains
    # block, info), tau_plant, and the actuator layer's tau_cmd and act_cmd (info)
    tau_ref: np.ndarray  # (B, N, 3)
    tau: np.ndarray  # (B, N, 3)
    tau_plant: np.ndarray  # (B, N, 3)
    tau_cmd: np.ndarray  # (B, N, 3)
    act_cmd: np.ndarray  # (B, N, N_ACT)


def start_state(st) -> StartState:
    """A StartState shaped like FleetState st."""
    return StartState(*(np.empty_like(getattr(st, k)) for k in StartState._fields))


@njit(cache=True)
def save_start(st, start):
    """Copy the state every fleet starts the agent step from into the scratch `start`."""
    start.eta[:] = st.eta
    start.nu[:] = st.nu
    start.t[:] = st.t
    start.theta[:] = st.theta
    start.vartheta[:] = st.vartheta
    start.ctrl[:] = st.ctrl
    start.act_x[:] = st.act_x
    start.tau_ref[:] = st.tau_ref
    start.tau[:] = st.tau
    start.tau_plant[:] = st.tau_plant
    start.tau_cmd[:] = st.tau_cmd
    start.act_cmd[:] = st.act_cmd


class Post(NamedTuple):
    """What the step kernel computes after advancing: observations and rewards (see `finish`)."""

    lay: tuple  # ObsLayout of the observation kernel
    agent_dt: float  # agent step [s]
    obs: np.ndarray  # (B, N, D) observations, written
    theta0: np.ndarray  # (B,) theta at the start of the agent step (start.theta, written by save_start)
    active: np.ndarray  # (B,) bool fleets that advanced
    weights: np.ndarray  # reward weights in REWARD_TERMS order
    out: tuple  # RewardOut, written
    done: np.ndarray  # (B,) bool, updated
    start: tuple  # StartState, written before advancing


@njit(cache=True)
def observe_all(st, task, net, agent_dt, lay, obs):
    """Observations of every fleet (asv_envs.task.observation.observe_fleet)."""
    for b in range(st.eta.shape[0]):
        observe_fleet(b, st, task, net, agent_dt, lay, obs)


@njit(cache=True)
def observe_fleets(fleets, st, task, net, agent_dt, lay, obs):
    """Observations of the given fleets (an int64 array) only, e.g. those just reset."""
    for b in fleets:
        observe_fleet(b, st, task, net, agent_dt, lay, obs)


@njit(cache=True)
def finish(st, task, net, post):
    """After advancing: observations of every fleet, then rewards, terminations and truncations."""
    observe_all(st, task, net, post.agent_dt, post.lay, post.obs)
    rewards(st, task, net, post.agent_dt, post.theta0, post.active, post.weights, post.out, post.done)


@njit(cache=True)
def step_serial(cfg, inp, st, task, law, net, post, pairs):
    """One agent step of every active fleet, serially, then observations and rewards: one compiled call.

    pairs: None, or the `PairSearch` workspace of a large fleet (see `advance_fleet`)."""
    save_start(st, post.start)
    advance_serial(cfg, inp, st, task, law, net, pairs)
    finish(st, task, net, post)


@njit(cache=True)
def finish_fleet(b, st, task, net, agent_dt, lay, obs, theta0, active, weights, out, done):
    """`finish` of fleet b alone: its observations, then its rewards, termination and truncation."""
    observe_fleet(b, st, task, net, agent_dt, lay, obs)
    fleet_rewards(b, b + 1, st, task, net, agent_dt, theta0, active, weights, out, done)


@njit(cache=True)
def step_parallel(cfg, inp, st, task, law, net, post, pairs):
    """As step_serial, with the fleets spread over numba's threads: each thread advances a fleet, then
    observes and rewards it (fleets share nothing, so the results equal the serial step's)."""
    save_start(st, post.start)
    # numba's parallel loops cannot take a namedtuple of namedtuples: Net and Post are passed in parts
    if net is None:
        _step_parallel_perfect(cfg, inp, st, task, law, pairs, post.lay, post.agent_dt, post.obs, post.theta0,
                               post.weights, post.out, post.done)
    else:
        _step_parallel_net(cfg, inp, st, task, law, net.links, net.table, net.faults, net.uniforms, net.payload, pairs,
                           post.lay, post.agent_dt, post.obs, post.theta0, post.weights, post.out, post.done)


@njit(cache=True, parallel=True)
def _step_parallel_perfect(cfg, inp, st, task, law, pairs, lay, agent_dt, obs, theta0, weights, out, done):
    for b in prange(st.eta.shape[0]):
        if inp.active[b]:
            advance_fleet(b, cfg, inp, st, task, law, None, pairs)
        finish_fleet(b, st, task, None, agent_dt, lay, obs, theta0, inp.active, weights, out, done)


@njit(cache=True, parallel=True)
def _step_parallel_net(cfg, inp, st, task, law, links, table, faults, uniforms, payload, pairs, lay, agent_dt, obs,
                       theta0, weights, out, done):
    for b in prange(st.eta.shape[0]):
        net = Net(links, table, faults, uniforms, payload)
        if inp.active[b]:
            advance_fleet(b, cfg, inp, st, task, law, net, pairs)
        finish_fleet(b, st, task, net, agent_dt, lay, obs, theta0, inp.active, weights, out, done)
