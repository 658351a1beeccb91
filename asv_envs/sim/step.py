"""The inner sampled-data step of B fleets, as named stages (spec section 5).

Each of the `n_inner = dt / control_dt` control steps of one agent step reads like the
paper's loop:

0. faults and links (only with a comm model or faults): the fault state at t, then
   every due packet sent and every arrived one delivered (`asv_envs.core.comm`);
1. law: the reference law on the measured poses (residual mode: the paper's law, or with
   reference="los" the underactuated LOS law of `asv_envs.control.los`), else only the
   formation errors q that the path update needs (`asv_envs.control.law`);
2. actuate: action (and tau_ref) -> applied tau, scaling and clipping in one place
   (`asv_envs.core.actuation`; with `actuators="cybership2"` through the thrust
   allocation, shaft lag and rate limits to the produced force), then actuator faults
   -> the force the plant receives;
3. observer and TD, driven by the applied tau (residual mode);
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

from ..control.law import control_law, control_update, formation_errors, path_update
from ..control.los import LG_OMEGA, eso_update, formation_target_rates, los_law
from ..core.actuation import actuate_force, actuate_layer, effort_figures
from ..core.plant import measure, plant_step
from ..core.comm import comm_step
from ..core.state import Net, NU_HAT, PK_NU_HAT, PK_POSE, PK_THETA, ST_EFFORT, ST_SATURATION
from ..task.faults import actuated, fault_state_at
from ..task.guidance import formation_targets
from ..task.observation import observe_fleet
from ..task.reward import rewards
from ..task.safety import accumulate_safety, reset_safety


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


@njit(cache=True, inline="always")
def links_and_faults(b, k, t, st, task, net):
    """Stage 0: the fault state at t and the link model's sends and deliveries of fleet b."""
    fault_state_at(b, net.table, t, net.faults)
    pay = net.payload[b]
    n = st.eta.shape[1]
    for i in range(n):  # a lost vessel leaves the graph for good: its incident edges drop (the reset restores them)
        if net.faults.lost[b, i]:
            task.a0[b, i] = 0.0
            for j in range(n):
                task.adj[b, i, j] = 0.0
                task.adj[b, j, i] = 0.0
    for j in range(n):  # each vessel sends what it measures and its observer's velocity estimate
        for d in range(3):
            pay[j, PK_POSE + d] = st.eta_m[b, j, d]
            pay[j, PK_NU_HAT + d] = st.ctrl[b, j, NU_HAT + d]
    pay[n, PK_THETA] = st.theta[b]  # the virtual leader sends theta
    comm_step(b, net.links, t, pay, st.eta[b], net.faults.link_up[b], net.faults.leader_up[b], net.uniforms[k, b])


@njit(cache=True, inline="always")
def faulty_actuators(b, st, net):
    """Stage 2b: the force each vessel's actuators deliver (effectiveness, stuck DOFs; lost vessels 0)."""
    for i in range(st.tau.shape[1]):
        for d in range(3):
            st.tau_plant[b, i, d] = st.tau[b, i, d]
            if net is not None:
                st.tau_plant[b, i, d] = 0.0 if net.faults.lost[b, i] else actuated(net.faults, b, i, d, st.tau[b, i, d])


@njit(cache=True)
def los_law_stage(b, gains, st, task, law, net):
    """Stage 1 with reference="los": q for the path update (eq. 27) and the observation, then the
    underactuated LOS law (`asv_envs.control.los`: formation_target_rates, then los_law) into st.tau_ref[b] = [X, 0, N].

    The LOS observer (eq. 16) is st.ctrl[b]'s first LOS_STATE_LEN columns (eta_hat, nu_hat, zeta_hat,
    the paper's observer columns). theta_dot = u_s - vartheta, the rate of eq. (27) at this instant.
    gains: (LOS_GAINS_LEN,) `LOSParams.vector()`, or None: nothing (numba prunes the body).
    """
    if gains is None:
        return
    formation_errors(b, st, task, net)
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
def advance_fleet(b, cfg, inp, st, task, law, net):
    """Advance fleet b by one agent step (cfg.n_inner control steps of cfg.dt)."""
    stats = st.stats[b]
    reset_safety(stats)
    for i in range(stats.shape[0]):
        stats[i, ST_EFFORT] = 0.0
        stats[i, ST_SATURATION] = 0.0
    for k in range(cfg.n_inner):
        t = st.t[b]
        # 0. faults and links
        if net is not None:
            links_and_faults(b, k, t, st, task, net)
        # 1. law at the control instant, from measured and received values
        if cfg.residual and cfg.los_gains is not None:  # reference="los" (the paper's law compiles without it)
            los_law_stage(b, cfg.los_gains, st, task, law, net)
        elif cfg.residual:
            control_law(b, st, task, law, net)
        else:
            formation_errors(b, st, task, net)
        # 2. actuate: the force box, or the actuator layer (cfg.act_params; the force box compiles without it)
        if cfg.act_params is None:
            actuate_force(inp.action[b], st.tau_ref[b], cfg.residual, inp.residual_scale, task.action_scale[b],
                          task.limits[b], st.tau[b])
        else:
            actuate_layer(b, cfg.act_mode, cfg.act_params, cfg.residual, cfg.dt, inp, st, task)
        faulty_actuators(b, st, net)
        # 3. observer and TD with the force the law applied
        if cfg.residual and cfg.los_gains is not None:
            los_observer_stage(b, cfg.los_gains, st, law, cfg.dt)
        elif cfg.residual:
            control_update(b, st, law, cfg.dt)
            st.ctrl_init[b] = True
        # 4. path update law, eq. (27)
        path_update(b, st, task, net, cfg.dt)
        # 5. plant
        bad = plant_step(b, st, task, net, t, cfg.dt)
        effort_figures(st.tau[b], task.action_scale[b], task.limits[b], cfg.n_inner, stats, ST_EFFORT, ST_SATURATION)
        st.t[b] = t + cfg.dt
        if bad:
            st.diverged[b] = True
            return
        # 6. measure
        measure(b, k, st, task, net, inp.noise)
        # 7. safety figures on the true state
        accumulate_safety(st.eta[b], task.adj[b], task.obstacles[b], stats)
    formation_targets(b, st, task)


@njit(cache=True)
def advance_serial(cfg, inp, st, task, law, net):
    """advance_fleet for every active fleet, one after the other."""
    for b in range(st.eta.shape[0]):
        if inp.active[b]:
            advance_fleet(b, cfg, inp, st, task, law, net)


@njit(cache=True)
def advance_parallel(cfg, inp, st, task, law, net):
    """advance_fleet for every active fleet, fleets spread over numba's threads."""
    if net is None:
        _advance_parallel_perfect(cfg, inp, st, task, law)
    else:
        _advance_parallel_net(cfg, inp, st, task, law, net.links, net.table, net.faults, net.uniforms, net.payload)


@njit(cache=True, parallel=True)
def _advance_parallel_perfect(cfg, inp, st, task, law):
    for b in prange(st.eta.shape[0]):
        if inp.active[b]:
            advance_fleet(b, cfg, inp, st, task, law, None)


@njit(cache=True, parallel=True)
def _advance_parallel_net(cfg, inp, st, task, law, links, table, faults, uniforms, payload):
    # numba's parallel loops cannot take a namedtuple of namedtuples: Net is passed in parts and rebuilt
    for b in prange(st.eta.shape[0]):
        if inp.active[b]:
            advance_fleet(b, cfg, inp, st, task, law, Net(links, table, faults, uniforms, payload))


@njit(cache=True)
def refresh_errors(fleets, st, task, net):
    """Formation errors z1, q and targets eta_des of the given fleets (after a reset)."""
    for b in fleets:
        formation_errors(b, st, task, net)
        formation_targets(b, st, task)


class Post(NamedTuple):
    """What the step kernel computes after advancing: observations and rewards (see `finish`)."""

    lay: tuple  # ObsLayout of the observation kernel
    agent_dt: float  # agent step [s]
    obs: np.ndarray  # (B, N, D) observations, written
    theta0: np.ndarray  # (B,) theta at the start of the agent step
    active: np.ndarray  # (B,) bool fleets that advanced
    weights: np.ndarray  # reward weights in REWARD_TERMS order
    out: tuple  # RewardOut, written
    done: np.ndarray  # (B,) bool, updated


@njit(cache=True)
def observe_all(st, task, net, agent_dt, lay, obs):
    """Observations of every fleet (asv_envs.task.observation.observe_fleet)."""
    for b in range(st.eta.shape[0]):
        observe_fleet(b, st, task, net, agent_dt, lay, obs)


@njit(cache=True)
def finish(st, task, net, post):
    """After advancing: observations of every fleet, then rewards, terminations and truncations."""
    observe_all(st, task, net, post.agent_dt, post.lay, post.obs)
    rewards(st, task, net, post.agent_dt, post.theta0, post.active, post.weights, post.out, post.done)


@njit(cache=True)
def step_serial(cfg, inp, st, task, law, net, post):
    """One agent step of every active fleet, serially, then observations and rewards: one compiled call."""
    advance_serial(cfg, inp, st, task, law, net)
    finish(st, task, net, post)


@njit(cache=True)
def step_parallel(cfg, inp, st, task, law, net, post):
    """As step_serial, with the fleets spread over numba's threads."""
    advance_parallel(cfg, inp, st, task, law, net)
    finish(st, task, net, post)
