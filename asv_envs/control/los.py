"""Line-of-sight formation controller for an *underactuated* CyberShip II fleet (sway unactuated).

tau_i = [X_i, 0, N_i]: no sway force, so the paper's law (eq. 29, which needs all
three) cannot be used; this is the reference controller of the underactuated
variant. Every vessel runs it on measured poses only (output feedback): its own
and the others' measured positions, the broadcast path variable theta of the
virtual leader (eq. 27, evolved by the env) and the time.

1. **Formation targets** (`formation_target_rates`): p_id = p_0(theta) + a(t) o_i,
   the targets of the paper's eq. (22) (`asv_envs.task.guidance`), and their rates
   p_0^theta theta_dot + a_dot o_i as velocity feed-forward v_t. The scale is capped
   (`connectivity_scale_cap`, a reference governor) so that no edge's *target*
   is longer than R_m + 0.5 (R_bar_m - R_m) = 5.5 m: the paper's pattern asks for
   6.5 m edges around t = 64 s, past the 6 m connectivity radius.
2. **Guidance** (`los_guidance`): a desired earth-frame velocity from the
   constant-bearing guidance law (Breivik and Fossen 2005, "Principles of
   guidance-based path following in 2D and 3D", IEEE CDC-ECC, section on target
   tracking; Fossen 2021, "Handbook of Marine Craft Hydrodynamics and Motion
   Control", 2nd ed., ch. 12.3, LOS / pure pursuit / constant bearing) applied to
   the paper's error q, with lookahead distance Delta:
       q_i = e_i + k_pot z3_i - k_vort c_i,
       v_d = v_t - U_a q_i / sqrt(|q_i|^2 + Delta^2) - k_bar (z3_i - k_vort c_i),
   e_i a blend (weight `consensus`) of the own target error p_i - p_id and the
   consensus error z1_i of eq. (22); z3_i the gradient of the paper's potentials
   (eqs. 1-6: collision, connectivity over edges, obstacles with weight 2;
   `potential_gradient`); c_i a circulation round the obstacles (tangent, as long
   as the obstacle's gradient, turned the way the vessel is going), so a vessel
   slides round an obstacle instead of stopping in front of it. The k_bar term is
   the barriers' unsaturated part: the saturated term alone cannot beat v_t.
   |v_d| is capped at U_max, and at U_slow near obstacles (a speed schedule: an
   underactuated vessel brakes only by surge, and the obstacle band is 1 m thick).
3. **Course and speed**: chi_d = psi_t + sat(atan2(v_cross, max(v_along, a_min)),
   chi_max), with (v_along, v_cross) = v_d in the frame of the target heading psi_t:
   a vessel ahead of its target brakes (or backs) instead of turning round and
   orbiting it. u_d = v_d . [cos psi, sin psi], the part of v_d the surge can make.
4. **Control through the observer** (active-disturbance-rejection style): the
   extended-state observer of eq. (16) (`eso_update`, the equations of
   `asv_envs.control.law.control_update`) gives nu_hat and the lumped term
   zeta_hat = M^-1 (w - C nu - D nu), so nu_dot = zeta + M^-1 tau. Surge:
   X = m11 (-k_u (u_hat - u_d) - zeta_u). Heading, cascade P/P (a PD on psi):
   r_d = sat(-k_psi wrap(psi - chi_d), r_max), N = (-k_r (r_hat - r_d) - zeta_r) / (M^-1)_33
   (with Y = 0, r_dot = zeta_r + (M^-1)_33 N, CyberShip II nominal M). X and N are
   clipped to the actuator limits, and the observer is driven by the *clipped* tau,
   so nothing winds up under saturation (the anti-windup of spec section 5).

Kernels work on plain arrays of one fleet (no bundles), so the batched step calls
them as the internal reference law of the residual underactuated env
(`ASVFormationUnderactuatedResidual-v0`, env keyword reference="los":
`asv_envs.sim.step.los_law_stage` and `los_observer_stage`, at every control step);
`LOSFormation` wraps them as a stateful policy for the pure envs (normalised action
with sway entry 0; its observer runs once per agent step).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit

from .. import _validate as V
from ..core.kinematics import P_M11, P_M22, P_M23, P_M32, P_M33, to_body, wrap
from ..core.state import ETA_HAT, NU_HAT, R_BAR, R_BAR_M, R_COLLISION, R_M, R_OBSTACLE_MARGIN, ZETA_HAT
from ..task.guidance import formation_scale, path_eval
from .law import eso_vessel
from .policy import check_force_env
from .potentials import connectivity_factor, repulsive_factor

# columns of LOSParams.vector(), in the order of GAIN_FIELDS
GAIN_FIELDS = ("U_a", "Delta", "k_pot", "U_max", "k_psi", "r_max", "k_r", "k_u", "omega", "crab", "a_min", "k_vort",
               "consensus", "k_bar", "chi_max", "eps", "U_slow", "d_slow", "inflate")
(LG_UA, LG_DELTA, LG_KPOT, LG_UMAX, LG_KPSI, LG_RMAX, LG_KR, LG_KU, LG_OMEGA, LG_CRAB, LG_AMIN, LG_KVORT, LG_CONS,
 LG_KBAR, LG_CHIMAX, LG_EPS, LG_USLOW, LG_DSLOW, LG_INFLATE) = range(len(GAIN_FIELDS))
LOS_GAINS_LEN = len(GAIN_FIELDS)

# controller state per vessel (row of an (N, LOS_STATE_LEN) array): the observer of eq. (16)
LOS_STATE_LEN = 9  # eta_hat (ETA_HAT), nu_hat (NU_HAT), zeta_hat (ZETA_HAT)

# columns of the (N, 6) target array: earth-frame pose and its rate
T_X, T_Y, T_PSI, T_XDOT, T_YDOT, T_PSIDOT = 0, 1, 2, 3, 4, 5


@dataclasses.dataclass(frozen=True)
class LOSParams:
    """Gains of the underactuated LOS formation controller (`asv_envs.control.los`).

    Defaults tuned by hand on `peng2020-saturated` at the default agent step dt = 0.1 s
    (also run at 0.05 s and 0.2 s, and with sensor noise; docs/underactuated.md).
    """

    U_a: float = 0.4  # [m/s] approach speed of the constant-bearing term
    Delta: float = 2.0  # [m] lookahead distance
    k_pot: float = 1.0  # weight of z3 in q (1: the paper's q = z1 + z3)
    U_max: float = 0.6  # [m/s] cap of |v_d|
    k_psi: float = 1.0  # [1/s] heading gain
    r_max: float = 0.5  # [rad/s] cap of the desired yaw rate
    k_r: float = 2.0  # [1/s] yaw-rate gain
    k_u: float = 1.0  # [1/s] surge-speed gain
    omega: float = 3.0  # [rad/s] observer bandwidth of eq. (16); forward Euler at dt needs omega dt well below 1
    crab: float = 0.0  # weight in [0, 1] of crab-angle compensation psi_d = chi_d - asin(v_hat / |v_d|); 1 spins here
    a_min: float = 0.1  # [m/s] least along-target speed used for the course
    k_vort: float = 1.0  # circulation round obstacles, relative to their repulsion (0: none)
    consensus: float = 0.3  # weight in [0, 1] of the consensus error z1 (eq. 22) against the own target error
    k_bar: float = 0.3  # [m^2/s] unsaturated weight of the potential gradient in v_d
    chi_max: float = 1.0  # [rad] largest course relative to the target's heading
    eps: float = 0.1  # [m] the potentials' bands continued eps before their singular edges (0: the paper's)
    U_slow: float = 0.2  # [m/s] speed cap at an obstacle's band
    d_slow: float = 2.0  # [m] distance from the band over which the cap rises to U_max
    inflate: float = 0.3  # [m] added to every obstacle radius in the guidance (0: the paper's obstacles)
    cap_frac: float = 0.5  # formation scale capped so edge targets are R_m + cap_frac (R_bar_m - R_m); 1: no cap

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            name = f"LOSParams.{f.name}"
            if f.name in ("crab", "consensus", "cap_frac"):
                v = V.real(name, v, lo=0.0, hi=1.0)
            elif f.name == "eps":
                v = V.real(name, v, nonneg=True, hi=0.5)
            elif f.name in ("k_vort", "inflate"):
                v = V.real(name, v, nonneg=True)
            else:
                v = V.real(name, v, positive=True)
            object.__setattr__(self, f.name, v)

    def vector(self) -> np.ndarray:
        """(LOS_GAINS_LEN,) float64: the kernels' gains, columns LG_* (GAIN_FIELDS order)."""
        return np.array([getattr(self, k) for k in GAIN_FIELDS], dtype=np.float64)


@njit(cache=True)
def formation_target_rates(path, theta, theta_dot, scale_fn, t, offsets, scale_cap, out):
    """Formation targets eta_id = eta_0(theta) + a(t) offsets_i and their rates (earth frame).

    Args:
        path: (PATH_LEN,) path vector of `asv_envs.task.guidance.path_eval`.
        theta, theta_dot: the virtual leader's path variable and its rate [1/s] (broadcast, eq. 27).
        scale_fn: (SCALE_LEN,) `formation_scale` vector; t: time [s].
        offsets: (N, 3) formation offsets at unit scale.
        scale_cap: largest scale used (`connectivity_scale_cap`; inf: none): a = min(a(t), scale_cap),
            a_dot = 0 while capped, so that no edge's target length exceeds what the graph can keep.
        out: (N, 6) written: x, y, psi [m, m, rad], x_dot, y_dot, psi_dot [m/s, m/s, rad/s].
    """
    a, adot = formation_scale(scale_fn, t)
    if a > scale_cap:
        a = scale_cap
        adot = 0.0
    x0, y0, psi0, xt, yt, pt = path_eval(path, theta)
    for i in range(offsets.shape[0]):
        out[i, T_X] = x0 + offsets[i, 0] * a
        out[i, T_Y] = y0 + offsets[i, 1] * a
        out[i, T_PSI] = psi0 + offsets[i, 2] * a
        out[i, T_XDOT] = xt * theta_dot + offsets[i, 0] * adot
        out[i, T_YDOT] = yt * theta_dot + offsets[i, 1] * adot
        out[i, T_PSIDOT] = pt * theta_dot + offsets[i, 2] * adot


def connectivity_scale_cap(offsets, adj, radii, frac=0.5) -> float:
    """Largest formation scale at which every graph edge's target length is R_m + frac (R_bar_m - R_m) [m].

    A reference governor for the formation targets: the paper's pattern (spec section 2) asks
    for edges of a(t) sqrt(2) m, longer than R_bar_m = 6 m while a(t) > 4.24; an
    underactuated vessel cannot hold such a target against the connectivity barrier without
    oscillating across it. Returns inf when no edge has a planar offset.

    Args:
        offsets: (N, 3) formation offsets at unit scale; adj: (N, N) a_ij; radii: (6,) `Radii.vector()`.
        frac: in [0, 1], where in the connectivity band [R_m, R_bar_m] the longest edge target lies.
    """
    offsets = np.asarray(offsets, dtype=np.float64)
    adj = np.asarray(adj, dtype=np.float64)
    d = radii[R_M] + frac * (radii[R_BAR_M] - radii[R_M])
    cap = math.inf
    n = offsets.shape[0]
    for i in range(n):
        for j in range(n):
            if j != i and adj[i, j] != 0.0:
                L = math.hypot(offsets[i, 0] - offsets[j, 0], offsets[i, 1] - offsets[j, 1])
                if L > 0.0:
                    cap = min(cap, d / L)
    return cap


@njit(cache=True)
def potential_gradient(eta_m, i, adj, obstacles, radii, eps, inflate):
    """z3_i: planar gradient of the paper's potentials at vessel i (eqs. 1-6), earth frame.

    Collision (eqs. 1-2) over every other vessel, connectivity (eqs. 5-6) over graph
    edges (adj[i, j] != 0), obstacles (eqs. 3-4, weight 2, radius 0 = empty slot):
    with eps = 0 the same sum as z3 in `asv_envs.control.law.formation_errors`.
    With eps > 0 [m] the singular bands are continued past their edges: a pair closer
    than R + eps, an edge longer than R_bar_m - eps or a vessel closer than
    radius + eps to an obstacle's centre gets the gradient factor of that edge distance
    (so a vessel that overshoots a barrier is still pushed back, where the paper's
    potential is 0 beyond R_bar_m and inside R). inflate [m] is added to every obstacle's
    radius (0: the paper's potential). Returns (gx, gy).
    """
    R, Rb, Rm, Rbm, margin = radii[R_COLLISION], radii[R_BAR], radii[R_M], radii[R_BAR_M], radii[R_OBSTACLE_MARGIN]
    xi, yi = eta_m[i, 0], eta_m[i, 1]
    gx = 0.0
    gy = 0.0
    for j in range(eta_m.shape[0]):
        if j == i:
            continue
        dx = xi - eta_m[j, 0]
        dy = yi - eta_m[j, 1]
        s = dx * dx + dy * dy
        if eps > 0.0:
            k = repulsive_factor(max(s, (R + eps) ** 2), R, Rb)  # eqs. (1)-(2), continued inside R + eps
            if adj[i, j] != 0.0:
                k += connectivity_factor(min(s, (Rbm - eps) ** 2), Rm, Rbm)  # eqs. (5)-(6), continued
        else:
            k = repulsive_factor(s, R, Rb)  # eqs. (1)-(2)
            if adj[i, j] != 0.0:
                k += connectivity_factor(s, Rm, Rbm)  # eqs. (5)-(6)
        gx += k * dx
        gy += k * dy
    for k_ in range(obstacles.shape[0]):
        rad = obstacles[k_, 2]
        if rad <= 0.0:
            continue
        rad += inflate
        dx = xi - obstacles[k_, 0]
        dy = yi - obstacles[k_, 1]
        s = dx * dx + dy * dy
        if eps > 0.0:
            s = max(s, (rad + eps) ** 2)
        k = 2.0 * repulsive_factor(s, rad, rad + margin)  # eqs. (3)-(4), weight 2
        gx += k * dx
        gy += k * dy
    return gx, gy


@njit(cache=True)
def los_guidance(eta_m, targets, adj, a0, obstacles, radii, gains, v_out):
    """Desired earth-frame velocity of every vessel: constant-bearing guidance on the paper's q.

        q_i = e_i + k_pot z3_i - k_vort c_i,
        v_d = v_t - U_a q_i / sqrt(|q_i|^2 + Delta^2) - k_bar (z3_i - k_vort c_i),

    capped at U_max (U_slow near obstacles) with its direction kept. e_i = (1 - w) (p_i - p_id)
    + w z1_i with w = consensus and z1_i the consensus error of eq. (22) in the earth frame
    (neighbours' measured positions); z3_i = `potential_gradient` (eqs. 1-6); c_i the
    circulation round each obstacle whose potential is active: the tangent of the
    obstacle's circle, as long as the obstacle's gradient, turned towards
    v_t - U_a e_i / sqrt(|e_i|^2 + Delta^2). With w = 1, k_pot = 1 and no obstacles, q is
    the q of the paper's law (spec section 4), which the path update law (eq. 27) uses.
    The U_a term is the constant-bearing guidance law (Breivik and Fossen 2005; Fossen
    2021, ch. 12.3) with q in place of the target error and Delta as lookahead distance.

    Args:
        eta_m: (N, 3) measured poses [m, m, rad]; targets: (N, 6) `formation_target_rates` output.
        adj: (N, N) graph weights a_ij; a0: (N,) a_i0; obstacles: (K, 3) x, y, radius [m]
            (radius 0: empty slot); radii: (6,) `Radii.vector()`; gains: (LOS_GAINS_LEN,) `LOSParams.vector()`.
        v_out: (N, 2) written [m/s].
    """
    ua, delta, kpot, umax = gains[LG_UA], gains[LG_DELTA], gains[LG_KPOT], gains[LG_UMAX]
    kvort, wcons, kbar, eps = gains[LG_KVORT], gains[LG_CONS], gains[LG_KBAR], gains[LG_EPS]
    uslow, dslow, inflate = min(gains[LG_USLOW], umax), gains[LG_DSLOW], gains[LG_INFLATE]
    margin = radii[R_OBSTACLE_MARGIN]
    n = eta_m.shape[0]
    for i in range(n):
        ox = eta_m[i, 0] - targets[i, T_X]  # own error p_i - p_id
        oy = eta_m[i, 1] - targets[i, T_Y]
        cx = a0[i] * ox  # consensus error z1_i of eq. (22), earth frame
        cy = a0[i] * oy
        for j in range(n):
            if j != i and adj[i, j] != 0.0:
                cx += adj[i, j] * (ox - (eta_m[j, 0] - targets[j, T_X]))
                cy += adj[i, j] * (oy - (eta_m[j, 1] - targets[j, T_Y]))
        ex = (1.0 - wcons) * ox + wcons * cx
        ey = (1.0 - wcons) * oy + wcons * cy
        gx, gy = potential_gradient(eta_m, i, adj, obstacles, radii, eps, inflate)
        qx = ex + kpot * gx
        qy = ey + kpot * gy
        ke = ua / math.sqrt(ex * ex + ey * ey + delta * delta)
        ax = targets[i, T_XDOT] - ke * ex  # where the vessel heads without the potentials
        ay = targets[i, T_YDOT] - ke * ey
        cx_ = 0.0
        cy_ = 0.0
        for k_ in range(obstacles.shape[0]):  # circulation round each obstacle
            rad = obstacles[k_, 2]
            if rad <= 0.0:
                continue
            rad += inflate
            dx = eta_m[i, 0] - obstacles[k_, 0]
            dy = eta_m[i, 1] - obstacles[k_, 1]
            k = 2.0 * repulsive_factor(max(dx * dx + dy * dy, (rad + eps) ** 2), rad, rad + margin)  # eqs. (3)-(4)
            if k == 0.0:
                continue
            tx, ty = -dy, dx  # tangent of the obstacle's circle
            if tx * ax + ty * ay < 0.0:
                tx, ty = dy, -dx
            cx_ += abs(k) * tx  # as long as this obstacle's gradient
            cy_ += abs(k) * ty
        qx -= kvort * kpot * cx_  # v_d gains + tangent, in both the saturated and the barrier part
        qy -= kvort * kpot * cy_
        kq = ua / math.sqrt(qx * qx + qy * qy + delta * delta)
        # the barrier's unbounded part keeps R < |p_ij| < R_bar_m and vessels out of the obstacles
        vx = targets[i, T_XDOT] - kq * qx - kbar * (gx - kvort * cx_)
        vy = targets[i, T_YDOT] - kq * qy - kbar * (gy - kvort * cy_)
        # speed schedule: U_max far from obstacles, U_slow within d_slow of an obstacle's potential band
        # (an underactuated vessel brakes only through surge: it must reach the 1 m band slowly)
        cap = umax
        for k_ in range(obstacles.shape[0]):
            rad = obstacles[k_, 2]
            if rad > 0.0:
                c = math.hypot(eta_m[i, 0] - obstacles[k_, 0], eta_m[i, 1] - obstacles[k_, 1]) - rad - inflate - margin
                cap = min(cap, uslow + (umax - uslow) * min(max(c / dslow, 0.0), 1.0))
        sp = math.hypot(vx, vy)
        if sp > cap:
            vx *= cap / sp
            vy *= cap / sp
        v_out[i, 0] = vx
        v_out[i, 1] = vy


@njit(cache=True)
def los_law(eta_m, targets, adj, a0, obstacles, radii, gains, pnom, lim, state, tau_out):
    """Underactuated LOS formation law: forces [X, 0, N] of every vessel at one control instant.

    Args:
        eta_m: (N, 3) measured poses [m, m, rad].
        targets: (N, 6) formation targets and rates (`formation_target_rates`).
        adj: (N, N) a_ij; obstacles: (K, 3); radii: (6,) `Radii.vector()` columns R_*.
        gains: (LOS_GAINS_LEN,) `LOSParams.vector()`; pnom: (N_PARAMS,) nominal vessel model.
        lim: (3,) actuator limits [N, N, N m] (inf = none); only lim[0] and lim[2] are used.
        state: (N, LOS_STATE_LEN) observer states (read only here; advance with `eso_update`).
        tau_out: (N, 3) written: clipped [X, 0, N] [N, 0, N m].
    """
    kpsi, rmax, kr, ku = gains[LG_KPSI], gains[LG_RMAX], gains[LG_KR], gains[LG_KU]
    amin, crab, chimax = gains[LG_AMIN], gains[LG_CRAB], gains[LG_CHIMAX]
    m11 = pnom[P_M11]
    det = pnom[P_M22] * pnom[P_M33] - pnom[P_M23] * pnom[P_M32]
    minv33 = pnom[P_M22] / det  # (M^-1)_33: r_dot per unit yaw moment when Y = 0
    n = eta_m.shape[0]
    v_d = np.empty((n, 2))
    los_guidance(eta_m, targets, adj, a0, obstacles, radii, gains, v_d)
    for i in range(n):
        psi = eta_m[i, 2]
        u_hat, v_hat, r_hat = state[i, NU_HAT], state[i, NU_HAT + 1], state[i, NU_HAT + 2]
        # course from v_d in the target's frame (heading psi_t), within chi_max of psi_t, so a
        # vessel ahead of its target brakes (or backs) instead of turning round and orbiting it
        ct = math.cos(targets[i, T_PSI])
        stt = math.sin(targets[i, T_PSI])
        along, cross = to_body(ct, stt, v_d[i, 0], v_d[i, 1])
        chi_d = targets[i, T_PSI] + min(max(math.atan2(cross, max(along, amin)), -chimax), chimax)
        psi_d = chi_d
        if crab > 0.0:  # crab-angle compensation: R(psi_d) [u_d, v] = v_d (Fossen 2021, 12.1.1)
            ud_tot = math.hypot(along, cross)
            if ud_tot > 1e-6:
                v = crab * min(max(v_hat, -0.8 * ud_tot), 0.8 * ud_tot)
                psi_d = chi_d - math.asin(v / ud_tot)
        e_psi = wrap(psi - psi_d)
        u_d = v_d[i, 0] * math.cos(psi) + v_d[i, 1] * math.sin(psi)  # v_d along the body x axis
        r_d = min(max(-kpsi * e_psi, -rmax), rmax)
        x_f = m11 * (-ku * (u_hat - u_d) - state[i, ZETA_HAT])  # surge through the observer
        n_f = (-kr * (r_hat - r_d) - state[i, ZETA_HAT + 2]) / minv33  # yaw, Y = 0
        tau_out[i, 0] = min(max(x_f, -lim[0]), lim[0])
        tau_out[i, 1] = 0.0
        tau_out[i, 2] = min(max(n_f, -lim[2]), lim[2])


@njit(cache=True)
def eso_update(eta_m, tau, pnom, omega, dt, state):
    """Forward-Euler advance of the extended-state observer, eq. (16), over dt [s].

    e = eta_hat - eta_m; eta_hat_dot = -3 omega e + R nu_hat;
    nu_hat_dot = -3 omega^2 R^T e + zeta_hat + M^-1 tau; zeta_hat_dot = -omega^3 R^T e
    (`asv_envs.control.law.eso_vessel`, the paper's observer, per vessel).

    Args:
        eta_m: (N, 3) measured poses; tau: (N, 3) *applied* forces [N, N, N m];
        pnom: nominal vessel model; omega: bandwidth [rad/s]; state: (N, LOS_STATE_LEN), updated.
    """
    for i in range(eta_m.shape[0]):
        eso_vessel(state, i, eta_m, tau, pnom, omega, dt)


def eso_init(eta_m, state):
    """Start the observer: eta_hat = measured eta, nu_hat = zeta_hat = 0 (spec section 2)."""
    state[:] = 0.0
    state[:, ETA_HAT:ETA_HAT + 3] = eta_m


class LOSFormation:
    """Underactuated LOS formation controller as a stateful policy for the pure envs (sway 0).

    Built from an environment (`LOSFormation(env.unwrapped)`), it reads the scenario
    (graph, path, formation, obstacles, radii), the actuator limits and the agent
    step from it. Each call takes only the measured poses (`info["eta_meas"]`), the
    broadcast path variable theta (`info["theta"]`) and the time (`info["t"]`);
    theta_dot is the finite difference of successive thetas (u_s at the first call).
    It never reads true poses, velocities or disturbances: velocities come from its
    own observer (eq. 16), run once per agent step with the applied tau. Information
    model: the paper's perfect exchange (comm=None); with a link model it warns and
    still uses every vessel's measured pose.

    Example:
        >>> env = gym.make("ASVFormation-v0", scenario="peng2020-saturated")
        >>> obs, info = env.reset(seed=0)
        >>> pi = LOSFormation(env.unwrapped)
        >>> obs, r, term, trunc, info = env.step(pi(obs, info))   # action[1::3] == 0
    """

    def __init__(self, env, params: LOSParams | None = None):
        env = getattr(env, "unwrapped", env)
        sim = getattr(env, "sim", None)
        if sim is None or sim.B != 1:
            raise ValueError("LOSFormation needs an asv_envs environment (ASVFormationEnv or ASVFormationParallelEnv)")
        check_force_env(env, "LOSFormation")
        self.params = params if params is not None else LOSParams()
        if not isinstance(self.params, LOSParams):
            raise TypeError(f"params must be a LOSParams, got {type(self.params).__name__}")
        self.env = env
        self.dt = sim.dt
        if getattr(sim, "links_on", False):
            import warnings

            warnings.warn("LOSFormation uses the paper's perfect exchange (comm=None): the env's link model and "
                          "faults are not seen by it", stacklevel=2)
        self._gains = self.params.vector()
        self._pnom = np.ascontiguousarray(sim.law.plant_nominal, dtype=np.float64)
        self._load()

    def _load(self):
        """Read the scenario of the env's fleet (again after a reset: random scenarios change)."""
        sim = self.env.sim
        task = sim.task
        self._adj = np.ascontiguousarray(task.adj[0])
        self._a0 = np.ascontiguousarray(task.a0[0])
        self._obst = np.ascontiguousarray(task.obstacles[0])
        self._radii = np.ascontiguousarray(task.radii[0])
        self._path = np.ascontiguousarray(task.path[0])
        self._scale = np.ascontiguousarray(task.scale_fn[0])
        self._offsets = np.ascontiguousarray(task.offsets[0])
        self._u_s = float(task.u_s[0])
        self.scale_cap = (connectivity_scale_cap(self._offsets, self._adj, self._radii, self.params.cap_frac)
                          if self.params.cap_frac < 1.0 else math.inf)
        self.action_scale = task.action_scale[0].copy()
        self.lim = np.minimum(task.limits[0], self.action_scale)  # what a normalised action can apply
        self.lim[1] = 0.0  # sway unactuated
        n = sim.N
        self.state = np.zeros((n, LOS_STATE_LEN))
        self.targets = np.zeros((n, 6))
        self._tau = np.zeros((n, 3))
        self._theta_prev = None
        self._t_prev = -math.inf

    def reset(self):
        """Forget the observer and theta history and re-read the scenario (call after env.reset;
        a call whose time is not after the previous one also starts a new episode)."""
        self._load()

    @property
    def nu_hat(self) -> np.ndarray:
        return self.state[:, NU_HAT:NU_HAT + 3].copy()

    def tau_from(self, eta_m, t, theta) -> np.ndarray:
        """Applied forces (N, 3) [N, 0, N m] from measured poses (N, 3), time [s] and theta; advances the observer."""
        eta_m = np.ascontiguousarray(eta_m, dtype=np.float64)
        if eta_m.shape != self.state[:, :3].shape:
            raise ValueError(f"eta_m must have shape {self.state[:, :3].shape}, got {eta_m.shape}")
        if t <= self._t_prev:  # a new episode without reset()
            self._load()
        self._t_prev = float(t)
        if self._theta_prev is None:
            eso_init(eta_m, self.state)
            theta_dot = self._u_s
        else:
            theta_dot = (theta - self._theta_prev) / self.dt
        self._theta_prev = float(theta)
        formation_target_rates(self._path, float(theta), float(theta_dot), self._scale, float(t), self._offsets,
                               self.scale_cap, self.targets)
        los_law(eta_m, self.targets, self._adj, self._a0, self._obst, self._radii, self._gains, self._pnom, self.lim,
                self.state, self._tau)
        eso_update(eta_m, self._tau, self._pnom, self._gains[LG_OMEGA], self.dt, self.state)
        return self._tau.copy()

    def tau(self, info) -> np.ndarray:
        """As `tau_from`, reading eta_meas, t and theta from a Gymnasium info or PettingZoo infos."""
        if "eta_meas" in info:
            return self.tau_from(info["eta_meas"], float(info["t"]), float(info["theta"]))
        agents = self.env.possible_agents
        if not all(a in info for a in agents):
            raise ValueError("LOSFormation needs the infos of every agent (eta_meas, t, theta)")
        eta = np.array([info[a]["eta_meas"] for a in agents], dtype=np.float64)
        first = info[agents[0]]
        return self.tau_from(eta, float(first["t"]), float(first["theta"]))

    def __call__(self, obs, info):
        """Map (observation, info) to the normalised action, sway entry 0: (3N,) Gymnasium, {agent: (3,)} PettingZoo."""
        a = self.tau(info) / self.action_scale
        a[:, 1] = 0.0
        if isinstance(obs, dict):
            return {ag: a[i].astype(np.float32) for i, ag in enumerate(self.env.possible_agents) if ag in obs}
        return a.reshape(-1).astype(np.float32)
