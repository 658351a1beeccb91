"""Observer-backstepping formation law of Peng, Wang, Li and Han (2020).

The one place where the law lives, readable against the paper (equation numbers
in comments, spec sections 2-4). Every stage works on fleet b of the named
bundles in `asv_envs.core.state` (`FleetState`, `FleetTask`, `LawParams`) and
calls its worker on that fleet's plain arrays (`error_terms`, `law_terms`,
`observer_td_step`, `path_speed`), which the batched step kernel calls directly:

- `formation_errors`: z1 (eq. 22), the potential term z3 and q = z1 + R^T z3;
- `control_law`: virtual control nu_c (eqs. 25-26) and kinetic law tau (eq. 29),
  using the observer's estimates and the tracking differentiator's output;
  K1, K2 (and omega in `control_update`) times each vessel's scheduled factors
  `FleetState.gain_scale` (1 unless the gain-scheduling residual mode sets them);
- `control_update`: forward-Euler advance of the extended-state observer
  (eq. 16) and the finite-time tracking differentiator (eq. 31) over one control
  period, driven by the tau that was actually *applied* (after the actuator
  limits; feeding the unclipped command winds zeta_hat up under saturation);
- `path_update`: the virtual leader's path update law, eq. (27).

The potentials are eqs. (1)-(2) (collision), (3)-(4) (obstacle) and (5)-(6)
(connectivity), in `asv_envs.control.potentials`. Controller state per vessel is
a row of `FleetState.ctrl` with the column offsets of `asv_envs.core.state`.

`ObserverBackstepping` (in `asv_envs.control.policy`) is the stateful reference
policy that drives the single environments from their measured poses.
"""

from __future__ import annotations

import math

from numba import njit

from ..core.neighbours import sweep_close_pairs
from ..core.kinematics import P_M11, P_M22, P_M23, P_M32, P_M33, minv, to_body, to_earth, wrap
from ..core.state import (CTRL_LEN, ETA_HAT, GS_K1, GS_K2, GS_OMEGA, NU_HAT, NUC_HAT, NUCD_HAT, PK_NU_HAT, PK_POSE, PK_THETA,
                          PK_THETA_RATE, R_BAR, R_BAR_M,
                          R_COLLISION, R_M, R_OBSTACLE_MARGIN, ZETA_HAT, FleetGraph, FleetPairs, Guidance, LawOut)
from ..task.guidance import formation_scale, path_eval
from .params import ControlParams  # noqa: F401  (re-exported: the law's gains)
from .potentials import connectivity_factor, repulsive_factor

STATE_LEN = CTRL_LEN  # name of the first release

# columns of ControlParams.vector(): the law's gains
G_K1 = 0  # K1, 3 entries, eq. (25)
G_DELTA1 = 3  # Delta1, eq. (25)
G_DELTA2 = 4  # Delta2, eq. (29)
G_K2 = 5  # K2, 3 entries, eq. (29)
G_OMEGA = 8  # observer bandwidth omega [rad/s], eq. (16)
G_GAMMA = 9  # TD gain gamma, eq. (31)
G_TD_K1, G_TD_K2 = 10, 11  # TD gains k1, k2
G_RHO1, G_RHO2 = 12, 13  # TD exponents rho1, rho2 = 2 rho1 / (1 + rho1)
G_PREDICT = 14  # link prediction horizon [s] (0: received values used as they are)
G_OBS_POSE = 15  # 1: the law reads the observer's pose estimates eta_hat in place of the measured poses
G_DEAD_RECKON = 16  # 1: a vessel without a pose fix (sensor dropout) dead-reckons on its observer (`dead_reckoned`)
VARTHETA_BOUND = 5.0  # |vartheta| <= 5 u_s: theta_dot stays within [-4 u_s, 6 u_s]


@njit(cache=True, inline="always")
def _sig(x, a):
    return math.copysign(abs(x) ** a, x)


@njit(cache=True, inline="always")
def predict_packets(held, age, topo, horizon, out):
    """The law's link prediction: what a receiver takes a held packet to say *now* (one fleet's arrays).

    held (N, N + 1, PACKET_LEN) the held packets, age (N, N + 1) their ages [s], topo (N, N + 1)
    the links; out (N, N + 1, PACKET_LEN) is written (the simulator calls it only for h > 0; the law
    then reads `out`, see `law_packets`). With horizon h > 0, a vessel's position is
    carried forward by a = min(age, h) at the velocity it reports, constant in the earth frame:
    x + a (cos psi u - sin psi v), y + a (sin psi u + cos psi v) (nu_hat = (u, v, r)); the leader's
    theta by a theta_dot. Every other entry, and every entry with h = 0, is copied: the packet as
    received. A delay d on a path at speed U otherwise leaves each consensus edge a bias of about
    U d, which the graph's Laplacian adds up along the tree (0.2-0.5 m in the comm-loss case, README
    "Communication and faults"). The heading is not carried forward: on the scenarios' paths it
    hardly moves, and psi + a r with the tuned law's slow yaw-rate estimate (omega 0.75 rad/s) made
    that law diverge under the comm-loss links (formation RMS 3.1 m against 0.67 m without it, measured
    on the benchmark's seeds 10000-10003 with that first version).
    """
    n = held.shape[0]
    for i in range(n):
        for j in range(n + 1):
            for d in range(held.shape[2]):
                out[i, j, d] = held[i, j, d]
            if horizon <= 0.0 or not topo[i, j]:
                continue
            a = min(age[i, j], horizon)
            if j < n:
                psi = held[i, j, PK_POSE + 2]
                u, v = held[i, j, PK_NU_HAT], held[i, j, PK_NU_HAT + 1]
                c, s = math.cos(psi), math.sin(psi)
                out[i, j, PK_POSE] += a * (c * u - s * v)
                out[i, j, PK_POSE + 1] += a * (s * u + c * v)
            else:
                out[i, j, PK_THETA] += a * held[i, j, PK_THETA_RATE]


@njit(cache=True, inline="always")
def law_poses(eta_m, cs, gains, buf):
    """The poses fleet b's law reads (N, 3): the measured eta_m, or with `ControlParams.observer_pose`
    each vessel's observer estimate eta_hat (the ETA_HAT columns of cs, copied into buf, which is returned).
    The step kernel and `ObserverBackstepping` call it; `refresh_errors` (`formation_errors` on st.eta_m)
    does not: at a reset eta_hat = eta_m, and after a divergence the terminal observation's z1 comes from
    the restored measurements (the observer's state may not be finite then)."""
    if gains[G_OBS_POSE] == 0.0:
        return eta_m
    for i in range(eta_m.shape[0]):
        for d in range(3):
            buf[i, d] = cs[i, ETA_HAT + d]
    return buf


@njit(cache=True)
def dead_reckoned(eta_m, cs, dropout, buf):
    """The poses fleet b's observer and law take as measured with `ControlParams.dead_reckoning` (N, 3):
    eta_m, with each vessel in sensor dropout (dropout (N,) bool: no fix) at its observer estimate eta_hat
    (the ETA_HAT columns of cs), written into buf, which is returned. The observer's innovation
    eta_hat - pose is then 0 for that vessel, so it runs on its own prediction until the fix returns.
    Without faults (dropout None) every fix is present: eta_m itself."""
    if dropout is None:
        return eta_m
    for i in range(eta_m.shape[0]):
        for d in range(3):
            buf[i, d] = cs[i, ETA_HAT + d] if dropout[i] else eta_m[i, d]
    return buf


@njit(cache=True)
def fix_flags(dropout, out):
    """Copy fleet b's no-fix flags dropout (N,) into out (for `restart_on_fix`); nothing without faults (None)."""
    if dropout is None:
        return
    for i in range(out.shape[0]):
        out[i] = dropout[i]


@njit(cache=True)
def restart_on_fix(eta_m, cs, was, dropout):
    """With `ControlParams.dead_reckoning`: a vessel whose fix returned in this control step (was[i], the flag
    before the step's fault update, and not dropout[i]) restarts its observer's pose at the fresh
    measurement, eta_hat = eta_m, keeping nu_hat and zeta_hat. Otherwise the drift of the outage would reach
    the high-gain observer as one innovation step and make nu_hat and zeta_hat peak. Nothing without faults."""
    if dropout is None:
        return
    for i in range(eta_m.shape[0]):
        if was[i] and not dropout[i]:
            for d in range(3):
                cs[i, ETA_HAT + d] = eta_m[i, d]


@njit(cache=True, inline="always")
def law_packets(links, b, horizon):
    """What fleet b's law reads of the packets its vessels hold: with a link prediction horizon > 0 the
    prediction (`links.predicted`, filled by `predict_packets` at every control instant), else the held
    packets themselves."""
    return links.predicted[b] if horizon > 0.0 else links.held[b]


@njit(cache=True, inline="always")
def formation_errors(b, st, task, law, net):
    """z1_i (eq. 22) and q_i = z1_i + R_i^T z3_i (spec section 4) of fleet b.

    Reads st.eta_m[b], st.t[b], st.theta[b] and the fleet's task; writes st.z1[b] and
    st.q[b] (N, 3), body frame of each vessel. z3 sums the gradients of the collision
    potential over every other vessel, of the connectivity potential over graph
    neighbours and of the obstacle potential (weight 2) over the obstacles.

    Information: a vessel senses the others' positions (potentials: their measured
    poses); what it knows of a neighbour for the consensus term, and of theta where
    a_i0 = 1, is what it *received* when `net` is given (`law_packets`: the held packets, carried
    forward by the law's link prediction if it has one), else (None) the perfect exchange of the paper.
    Edges incident to a lost vessel are dropped.
    """
    graph = FleetGraph(task.adj[b], task.a0[b], task.offsets[b])
    guide = Guidance(task.path[b], task.scale_fn[b])
    if net is None:
        error_terms(st.eta_m[b], graph, task.obstacles[b], task.radii[b], guide, st.t[b], st.theta[b], None,
                    st.z1[b], st.q[b], None)
    else:
        error_terms(st.eta_m[b], graph, task.obstacles[b], task.radii[b], guide, st.t[b], st.theta[b],
                    law_packets(net.links, b, law.gains[G_PREDICT]), st.z1[b], st.q[b], None)


@njit(cache=True)
def fleet_pairs(b, pairs, adj):
    """Fleet b's `FleetPairs` of a `PairSearch` workspace with its adjacency lists filled from adj (N, N),
    or None when pairs is None (every pair is visited)."""
    if pairs is None:
        return None
    adjl, deg = pairs.adjl[b], pairs.deg[b]
    n = adj.shape[0]
    for i in range(n):
        d = 0
        for j in range(n):
            if j != i and adj[i, j] != 0.0:
                adjl[i, d] = j
                d += 1
        deg[i] = d
    return FleetPairs(pairs.order[b], pairs.cnt[b], pairs.close[b], adjl, deg, pairs.cand[b])


@njit(cache=True, inline="always")
def pair_candidates(pairs, i, n):
    """Vessel i's candidates into pairs.cand, ascending, returning their count: its graph neighbours
    (pairs.adjl) merged with the vessels closer than R_bar (pairs.close, from the sweep)."""
    d = pairs.deg[i]
    m = pairs.cnt[i]
    u = 0
    v = 0
    c = 0
    while u < d or v < m:
        ja = pairs.adjl[i, u] if u < d else n
        jc = pairs.close[i, v] if v < m else n
        j = min(ja, jc)
        if ja == j:
            u += 1
        if jc == j:
            v += 1
        pairs.cand[c] = j
        c += 1
    return c


@njit(cache=True)
def error_terms(eta_m, graph, obst, radii, guide, t, theta, held, z1, q, pairs, informed_only=False):
    """The worker of `formation_errors` on one fleet's arrays, written into z1 and q (N, 3).

    eta_m (N, 3) measured poses; graph `FleetGraph`; obst (K, 3), radii (6,) the fleet's rows;
    guide `Guidance`; t [s], theta the time and path variable; held (N, N + 1, PACKET_LEN) or None (perfect).
    pairs: None (vessel i visits every other vessel), or the fleet's `FleetPairs` (`fleet_pairs`;
    large fleets): vessel i visits its graph neighbours (adjacency lists, a superset of the current
    edges: edges are only removed within an agent step) and the vessels closer than R_bar (a sweep
    along x of eta_m), merged in ascending order. Every pair left out has exact-zero terms, so the
    sums add the same non-zero terms in the same order: z1 and q equal the all-pairs result.
    informed_only: only the rows of vessels with a_i0 != 0 are written (the others keep theirs);
    pure RL needs no more at the control steps inside an agent step (all but its last), where only
    the path update law (eq. 27) reads q.
    """
    adj, a0, base = graph.adj, graph.a0, graph.offsets
    path, scale_fn = guide.path, guide.scale_fn
    n = eta_m.shape[0]
    a, _ = formation_scale(scale_fn, t)
    x0, y0, psi0, _, _, _ = path_eval(path, theta)
    R, Rb, Rm, Rbm, margin = radii[R_COLLISION], radii[R_BAR], radii[R_M], radii[R_BAR_M], radii[R_OBSTACLE_MARGIN]
    if pairs is not None:
        sweep_close_pairs(eta_m, Rb, pairs.order, pairs.cnt, pairs.close)
    for i in range(n):
        if informed_only and a0[i] == 0.0:
            continue
        ex = 0.0
        ey = 0.0
        ep = 0.0
        zx = 0.0
        zy = 0.0
        xi, yi, pi_ = eta_m[i, 0], eta_m[i, 1], eta_m[i, 2]
        m = n
        if pairs is not None:
            m = pair_candidates(pairs, i, n)
        for u in range(m):
            j = u
            if pairs is not None:
                j = pairs.cand[u]
            if j == i:
                continue
            dx = xi - eta_m[j, 0]
            dy = yi - eta_m[j, 1]
            if adj[i, j] != 0.0:  # consensus term of eq. (22); a lost vessel's edges are 0 (sim.step)
                rx, ry, pj = dx, dy, eta_m[j, 2]
                if held is not None:  # what vessel i received from j
                    rx = xi - held[i, j, PK_POSE]
                    ry = yi - held[i, j, PK_POSE + 1]
                    pj = held[i, j, PK_POSE + 2]
                ex += adj[i, j] * (rx - (base[i, 0] - base[j, 0]) * a)
                ey += adj[i, j] * (ry - (base[i, 1] - base[j, 1]) * a)
                ep += adj[i, j] * wrap(pi_ - pj - (base[i, 2] - base[j, 2]) * a)
                k = connectivity_factor(dx * dx + dy * dy, Rm, Rbm)  # eqs. (5)-(6)
                zx += k * dx
                zy += k * dy
            k = repulsive_factor(dx * dx + dy * dy, R, Rb)  # eqs. (1)-(2)
            zx += k * dx
            zy += k * dy
        if a0[i] != 0.0:  # leader term of eq. (22)
            if held is not None:  # at the theta vessel i received from the virtual leader
                x0, y0, psi0, _, _, _ = path_eval(path, held[i, n, PK_THETA])
            ex += a0[i] * (xi - x0 - base[i, 0] * a)
            ey += a0[i] * (yi - y0 - base[i, 1] * a)
            ep += a0[i] * wrap(pi_ - psi0 - base[i, 2] * a)
        for k_ in range(obst.shape[0]):
            rad = obst[k_, 2]
            if rad <= 0.0:
                continue
            dx = xi - obst[k_, 0]
            dy = yi - obst[k_, 1]
            k = 2.0 * repulsive_factor(dx * dx + dy * dy, rad, rad + margin)  # eqs. (3)-(4), weight 2
            zx += k * dx
            zy += k * dy
        c = math.cos(pi_)
        s = math.sin(pi_)
        z1[i, 0], z1[i, 1] = to_body(c, s, ex, ey)
        z1[i, 2] = ep
        q[i, 0] = z1[i, 0] + c * zx + s * zy  # q = z1 + R^T z3
        q[i, 1] = z1[i, 1] - s * zx + c * zy
        q[i, 2] = z1[i, 2]


@njit(cache=True, inline="always")
def control_law(b, st, task, law, net):
    """Reference law of fleet b at one control instant.

    Fills st.z1[b], st.q[b], st.nu_c[b] and st.tau_ref[b] (unclipped) [N, N, N m]
    from the measured poses and the controller state st.ctrl[b]; when
    st.ctrl_init[b] is False the TD is started at nu_c_hat = nu_c, nu_cd_hat = 0
    (spec section 2) in place. Neighbours' headings and velocity estimates nu_hat_j
    (eq. 25) and theta are the received ones when `net` is given (see `formation_errors`).
    """
    formation_errors(b, st, task, law, net)
    graph = FleetGraph(task.adj[b], task.a0[b], task.offsets[b])
    guide = Guidance(task.path[b], task.scale_fn[b])
    out = LawOut(st.q[b], st.nu_c[b], st.tau_ref[b])
    if net is None:
        law_terms(st.eta_m[b], graph, guide, st.t[b], st.theta[b], task.u_s[b], st.ctrl[b], st.gain_scale[b],
                  st.ctrl_init[b], law, None, out)
    else:
        law_terms(st.eta_m[b], graph, guide, st.t[b], st.theta[b], task.u_s[b], st.ctrl[b], st.gain_scale[b],
                  st.ctrl_init[b], law, law_packets(net.links, b, law.gains[G_PREDICT]), out)


@njit(cache=True)
def law_terms(eta_m, graph, guide, t, theta, u_s, cs, gs, ctrl_init, law, held, out):
    """The worker of `control_law` after the errors q: nu_c (eqs. 25-26) and tau (eq. 29) of one fleet's arrays.

    eta_m (N, 3) measured poses; graph `FleetGraph`; guide `Guidance`; t [s], theta, u_s the time, path variable
    and path speed; cs (N, CTRL_LEN) controller states (the TD started in place unless ctrl_init); gs (N, 3)
    gain factors; law `LawParams`; held (N, N + 1, PACKET_LEN) or None (perfect); out `LawOut`: q read
    (from `error_terms`), nu_c and tau_ref written.
    """
    adj, a0, base = graph.adj, graph.a0, graph.offsets
    path, scale_fn = guide.path, guide.scale_fn
    gains, pnom = law.gains, law.plant_nominal
    q, nu_c, tau = out.q, out.nu_c, out.tau_ref
    k1u, k1v, k1r, delta1 = gains[G_K1], gains[G_K1 + 1], gains[G_K1 + 2], gains[G_DELTA1]
    k2u, k2v, k2r, delta2 = gains[G_K2], gains[G_K2 + 1], gains[G_K2 + 2], gains[G_DELTA2]
    n = eta_m.shape[0]
    _, adot = formation_scale(scale_fn, t)
    _, _, _, xt, yt, _pt = path_eval(path, theta)
    m11, m22, m23, m32, m33 = pnom[P_M11], pnom[P_M22], pnom[P_M23], pnom[P_M32], pnom[P_M33]
    for i in range(n):
        c = math.cos(eta_m[i, 2])
        s = math.sin(eta_m[i, 2])
        a_s = a0[i]
        g1, g2 = gs[i, GS_K1], gs[i, GS_K2]  # scheduled factors on K1 and K2 (1: the base gains)
        # earth-frame sums of eq. (25): neighbours' velocities R_j nu_hat_j and offset rates
        sx = 0.0
        sy = 0.0
        sp = 0.0
        for j in range(n):
            if j == i or adj[i, j] == 0.0:
                continue
            a_s += adj[i, j]
            pj, uj, vj, rj = eta_m[j, 2], cs[j, NU_HAT], cs[j, NU_HAT + 1], cs[j, NU_HAT + 2]
            if held is not None:  # what vessel i received from j
                pj = held[i, j, PK_POSE + 2]
                uj, vj, rj = held[i, j, PK_NU_HAT], held[i, j, PK_NU_HAT + 1], held[i, j, PK_NU_HAT + 2]
            cj = math.cos(pj)
            sj = math.sin(pj)
            ux, uy = to_earth(cj, sj, uj, vj)  # R_j nu_hat_j
            sx += adj[i, j] * (ux + (base[i, 0] - base[j, 0]) * adot)
            sy += adj[i, j] * (uy + (base[i, 1] - base[j, 1]) * adot)
            sp += adj[i, j] * (rj + (base[i, 2] - base[j, 2]) * adot)
        if a0[i] != 0.0:  # leader terms: eta_0^theta u_s and eta_0d_dot = 0
            if held is not None:
                _, _, _, xt, yt, _pt = path_eval(path, held[i, n, PK_THETA])
            sx += a0[i] * (xt * u_s + base[i, 0] * adot)
            sy += a0[i] * (yt * u_s + base[i, 1] * adot)
            sp += a0[i] * (_pt * u_s + base[i, 2] * adot)
        if a_s == 0.0:  # cut off from every neighbour and the leader (faults): a_s = 1 keeps eq. (25) finite
            a_s = 1.0
        nq = math.sqrt(q[i, 0] ** 2 + q[i, 1] ** 2 + q[i, 2] ** 2 + delta1 ** 2)
        nu_c[i, 0] = (-g1 * k1u * q[i, 0] / nq + c * sx + s * sy) / a_s  # eq. (25)
        nu_c[i, 1] = (-g1 * k1v * q[i, 1] / nq - s * sx + c * sy) / a_s
        nu_c[i, 2] = (-g1 * k1r * q[i, 2] / nq + sp) / a_s
        if not ctrl_init:
            for d in range(3):
                cs[i, NUC_HAT + d] = nu_c[i, d]
                cs[i, NUCD_HAT + d] = 0.0
        z2x = cs[i, NU_HAT] - nu_c[i, 0]  # z2 = nu_hat - nu_c
        z2y = cs[i, NU_HAT + 1] - nu_c[i, 1]
        z2r = cs[i, NU_HAT + 2] - nu_c[i, 2]
        nz = math.sqrt(z2x * z2x + z2y * z2y + z2r * z2r + delta2 ** 2)
        # eq. (29): tau = M (-K2 z2 / sqrt(|z2|^2 + Delta2^2) - a_s q - zeta_hat + nu_cd_hat)
        f0 = -g2 * k2u * z2x / nz - a_s * q[i, 0] - cs[i, ZETA_HAT] + cs[i, NUCD_HAT]
        f1 = -g2 * k2v * z2y / nz - a_s * q[i, 1] - cs[i, ZETA_HAT + 1] + cs[i, NUCD_HAT + 1]
        f2 = -g2 * k2r * z2r / nz - a_s * q[i, 2] - cs[i, ZETA_HAT + 2] + cs[i, NUCD_HAT + 2]
        tau[i, 0] = m11 * f0
        tau[i, 1] = m22 * f1 + m23 * f2
        tau[i, 2] = m32 * f1 + m33 * f2


@njit(cache=True, inline="always")
def control_update(b, st, law, dt):
    """Forward-Euler advance of the observer (eq. 16) and the TD (eq. 31) of fleet b over dt [s].

    Driven by the measured poses st.eta_m[b], the *applied* forces st.tau[b] and the
    virtual control st.nu_c[b] of this instant; updates st.ctrl[b] in place.
    """
    observer_td_step(st.eta_m[b], st.tau[b], st.nu_c[b], st.gain_scale[b], law.gains, law.plant_nominal, dt, st.ctrl[b])


@njit(cache=True, inline="always")
def eso_vessel(cs, i, eta_m, tau, pnom, w, dt):
    """Forward-Euler advance of vessel i's extended-state observer, eq. (16), over dt [s].

    e = eta_hat - eta_m; eta_hat_dot = -3 w e + R nu_hat; nu_hat_dot = -3 w^2 R^T e + zeta_hat + M^-1 tau;
    zeta_hat_dot = -w^3 R^T e, with the applied tau (N, 3) and bandwidth w [rad/s]; updates the
    ETA_HAT, NU_HAT and ZETA_HAT columns of cs[i]. The one implementation of eq. (16): the paper's
    law (`observer_td_step`) and the LOS law (`asv_envs.control.los.eso_update`) both call it.
    """
    c = math.cos(eta_m[i, 2])
    s = math.sin(eta_m[i, 2])
    ex = cs[i, ETA_HAT] - eta_m[i, 0]  # e = eta_hat - eta
    ey = cs[i, ETA_HAT + 1] - eta_m[i, 1]
    ep = wrap(cs[i, ETA_HAT + 2] - eta_m[i, 2])
    bx, by = to_body(c, s, ex, ey)  # R^T e
    u, v, r = cs[i, NU_HAT], cs[i, NU_HAT + 1], cs[i, NU_HAT + 2]
    mt0, mt1, mt2 = minv(pnom, tau[i, 0], tau[i, 1], tau[i, 2])  # M^-1 tau
    cs[i, ETA_HAT] += dt * (-3.0 * w * ex + c * u - s * v)
    cs[i, ETA_HAT + 1] += dt * (-3.0 * w * ey + s * u + c * v)
    cs[i, ETA_HAT + 2] += dt * (-3.0 * w * ep + r)
    cs[i, NU_HAT] += dt * (-3.0 * w * w * bx + cs[i, ZETA_HAT] + mt0)
    cs[i, NU_HAT + 1] += dt * (-3.0 * w * w * by + cs[i, ZETA_HAT + 1] + mt1)
    cs[i, NU_HAT + 2] += dt * (-3.0 * w * w * ep + cs[i, ZETA_HAT + 2] + mt2)
    cs[i, ZETA_HAT] += dt * (-w * w * w * bx)
    cs[i, ZETA_HAT + 1] += dt * (-w * w * w * by)
    cs[i, ZETA_HAT + 2] += dt * (-w * w * w * ep)


@njit(cache=True)
def observer_td_step(eta_m, tau, nu_c, gs, gains, pnom, dt, cs):
    """The worker of `control_update` on one fleet's arrays: advances the controller states cs (N, CTRL_LEN)."""
    w0 = gains[G_OMEGA]
    gam = gains[G_GAMMA]
    k1, k2, rho1, rho2 = gains[G_TD_K1], gains[G_TD_K2], gains[G_RHO1], gains[G_RHO2]
    for i in range(eta_m.shape[0]):
        eso_vessel(cs, i, eta_m, tau, pnom, w0 * gs[i, GS_OMEGA], dt)  # eq. (16), scheduled bandwidth
        # eq. (31), finite-time tracking differentiator per component
        for d in range(3):
            x1 = cs[i, NUC_HAT + d]
            x2 = cs[i, NUCD_HAT + d]
            cs[i, NUC_HAT + d] = x1 + dt * x2
            cs[i, NUCD_HAT + d] = x2 + dt * (-gam * gam * (k1 * _sig(x1 - nu_c[i, d], rho1) + k2 * _sig(x2 / gam, rho2)))


@njit(cache=True, inline="always")
def path_update(b, st, task, net, dt):
    """Path update law of the virtual leader, eq. (27), over one control step dt [s].

    vartheta_dot = -lambda (vartheta + mu sum_i a_i0 (eta_0^theta)^T R_i q_i),
    theta_dot = u_s - vartheta, forward Euler on the errors q of this instant.
    vartheta is bounded by VARTHETA_BOUND u_s: a numerical safeguard, inactive in the
    paper's runs (|vartheta| <= 3.3 there); near R the collision potential is singular
    and, under an RL policy, would otherwise send theta to -1e7.
    """
    st.theta[b], st.vartheta[b] = path_speed(st.eta_m[b], st.q[b], task.a0[b], task.path[b], task.path_gains[b],
                                             task.u_s[b], st.theta[b], st.vartheta[b], dt)


@njit(cache=True)
def path_speed(eta_m, q, a0, path, gains, u_s, theta, vartheta, dt):
    """The worker of `path_update` on one fleet's arrays: returns the new (theta, vartheta)."""
    _, _, _, xt, yt, pt = path_eval(path, theta)
    acc = 0.0
    for i in range(eta_m.shape[0]):
        if a0[i] != 0.0:  # a lost vessel's a_i0 is 0 (sim.step)
            c = math.cos(eta_m[i, 2])
            s = math.sin(eta_m[i, 2])
            rqx, rqy = to_earth(c, s, q[i, 0], q[i, 1])  # R_i q_i
            acc += a0[i] * (xt * rqx + yt * rqy + pt * q[i, 2])
    lam, mu = gains[0], gains[1]
    vt1 = vartheta + dt * (-lam * (vartheta + mu * acc))
    return theta + dt * (u_s - vartheta), min(max(vt1, -VARTHETA_BOUND * u_s), VARTHETA_BOUND * u_s)
