"""The inner sampled-data step of B fleets, as named stages (spec section 5).

Each of the `n_inner = dt / control_dt` control steps of one agent step reads like the
paper's loop:

1. law: the reference law on the measured poses (residual mode), else only the
   formation errors q that the path update needs (`asv_envs.control.law`);
2. actuate: action (and tau_ref) -> applied tau, scaling and clipping in one place
   (`asv_envs.core.actuation`);
3. observer and TD, driven by the applied tau (residual mode);
4. path update law of the virtual leader, eq. (27);
5. plant: RK4 with tau and w held (`asv_envs.core.plant`);
6. measure: sample-and-hold pose measurement with noise;
7. safety: pair, edge and obstacle figures of the true poses (`asv_envs.task.safety`).

After the last control step the formation targets eta_des are updated.
"""

from __future__ import annotations

import os

import numba
from numba import njit, prange

from ..control.law import control_law, control_update, formation_errors, path_update
from ..core.actuation import actuate_force, effort_figures
from ..core.plant import measure, plant_step
from ..core.state import ST_EFFORT, ST_SATURATION
from ..task.guidance import formation_targets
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


@njit(cache=True)
def advance_fleet(b, cfg, inp, st, task, law):
    """Advance fleet b by one agent step (cfg.n_inner control steps of cfg.dt)."""
    stats = st.stats[b]
    reset_safety(stats)
    for i in range(stats.shape[0]):
        stats[i, ST_EFFORT] = 0.0
        stats[i, ST_SATURATION] = 0.0
    for k in range(cfg.n_inner):
        t = st.t[b]
        # 1. law at the control instant, from measured poses
        if cfg.residual:
            control_law(b, st, task, law)
        else:
            formation_errors(b, st, task)
        # 2. actuate
        actuate_force(inp.action[b], st.tau_ref[b], cfg.residual, inp.residual_scale, task.action_scale[b],
                      task.limits[b], st.tau[b])
        # 3. observer and TD with the force actually applied
        if cfg.residual:
            control_update(b, st, law, cfg.dt)
            st.ctrl_init[b] = True
        # 4. path update law, eq. (27)
        path_update(b, st, task, cfg.dt)
        # 5. plant
        bad = plant_step(b, st, task, t, cfg.dt)
        effort_figures(st.tau[b], task.action_scale[b], task.limits[b], cfg.n_inner, stats, ST_EFFORT, ST_SATURATION)
        st.t[b] = t + cfg.dt
        if bad:
            st.diverged[b] = True
            return
        # 6. measure
        measure(b, k, st, task, inp.noise)
        # 7. safety figures on the true state
        accumulate_safety(st.eta[b], task.adj[b], task.obstacles[b], stats)
    formation_targets(b, st, task)


@njit(cache=True)
def advance_serial(cfg, inp, st, task, law):
    """advance_fleet for every active fleet, one after the other."""
    for b in range(st.eta.shape[0]):
        if inp.active[b]:
            advance_fleet(b, cfg, inp, st, task, law)


@njit(cache=True, parallel=True)
def advance_parallel(cfg, inp, st, task, law):
    """advance_fleet for every active fleet, fleets spread over numba's threads."""
    for b in prange(st.eta.shape[0]):
        if inp.active[b]:
            advance_fleet(b, cfg, inp, st, task, law)


@njit(cache=True)
def refresh_errors(fleets, st, task):
    """Formation errors z1, q and targets eta_des of the given fleets (after a reset)."""
    for b in fleets:
        formation_errors(b, st, task)
        formation_targets(b, st, task)
