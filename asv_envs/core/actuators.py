"""CyberShip II actuators: two main propellers with rudders and a bow tunnel thruster.

Forward model (Skjetne, Smogeli and Fossen 2004, "A nonlinear ship manoeuvering model:
identification and adaptive control with experiments for a model ship", MIC 25(1) 3-27,
actuator model and identified coefficients; the numbers below as transcribed in the public
TUD-RL CyberShipII environment, github MarWaltz/TUD_RL, "rps_angle" mode). Shaft speeds n
[rps], rudder angles delta [rad], surge speed u [m/s]:

  main propellers i = 1, 2 (asymmetric forward/reverse, zero in the dead band):
    n >= nbar_u = max(0, T_nu+ u / T_nn+):  T = T_nn+ |n| n - T_nu+ |n| u
    n <= nbar_l = min(0, T_nu- u / T_nn-):  T = T_nn- |n| n - T_nu- |n| u
    otherwise                               T = 0
  bow tunnel thruster:                      T3 = T_n3n3 |n3| n3
  rudder inflow (momentum theory slipstream, k_u = 0.5 halfway into the race):
    u_rud = u + k_u (sqrt(max(0, 8 T / (pi rho d^2) + u^2)) - u)   (u >= 0),   u_rud = u  (u < 0)
  rudder lift (sway force at the rudder; +/- coefficients by the sign of u_rud):
    L = (L_d delta - L_dd |delta| delta) |u_rud| u_rud
  tau = sum over actuators of (Fx, Fy, x Fy - y Fx) at their positions (rudder drag neglected).

Positions [m] (same source): propellers (-0.499, -/+0.078), rudders (-0.549, -/+0.078),
bow thruster (0.466, 0); y positive to starboard as in Fossen's body frame.

Limits. The source gives no shaft-speed limits; they are set here to reach the issue's envelope
Fx in [-4, 8] N at u = 0: n in [-19.8, 33.1] rps (33.1 rps = 2000 rpm, 2 T_nn+ n^2 = 8 N;
2 T_nn- 19.8^2 = 4 N). Bow thruster |n3| <= 100 rps (T3 = 1.57 N): with the rudders in full
slipstream (2 x 1.24 N at 35 deg) Fy reaches about +-4 N, N about +-2.6 N m. Rudders
+-35 deg (TUD-RL). Lift peaks (stall) at L_d / (2 L_dd) = 31.6 deg for u_rud > 0, so the
allocation never commands beyond min(delta_max, stall). Shaft lag T_n = 0.15 s, shaft
acceleration <= 150 rps/s, bow 300 rps/s, rudder rate 1.0 rad/s: assumptions for small DC
motors and an RC servo, not identified values (the Froude-scaled IMO rudder-rate minimum,
2.32 deg/s x sqrt(70), would be 0.34 rad/s).

Thrust allocation: virtual forces f = (T1, T2, T3, L1, L2), tau = B f with B constant
(geometry). For a given u the thrusts have box bounds from the shaft-speed limits; a rudder's
lift is bounded by the slipstream of its own propeller, |L_i| <= cap(T_i) = c_max u_rud(T_i)^2.
cap is concave in T_i >= 0 (linear at u = 0) and small and nearly flat for T_i <= 0, so the
feasible set is a union of four convex pieces, one per sign pattern of (T1, T2). `allocate`
solves on each piece

    min_f  (B f - tau)' W (B f - tau) + eps |f|^2,   thrust boxes,  |L_i| <= a_k + s_k T_i

(T_i >= 0: tangents of cap at six fixed thrusts and at the last solution's thrust, a tight
outer bound, exact at u = 0; T_i <= 0: |L_i| <= cap(t_lo)), keeps the best piece, and at
u > 0 repeats `passes` times with the new tangent point. Each QP is solved exactly by a
primal active-set method (finite for a strictly convex QP, Nocedal and Wright 2006, Numerical
Optimization, alg. 16.3; 5 variables, 32 rows). Why not a clipped pseudo-inverse: it neither
reproduces a feasible tau near the limits nor minimises the residual when saturated, and it
cannot see that a rudder needs thrust on its propeller (a box bound on L taken from the
previous thrust makes the iteration oscillate: the minimum-norm solution drops the thrust that
enabled the lift). Then n and delta follow from closed-form inverses of the maps above.
The unproduced part tau_cmd - tau(commands) is computed with the forward model itself, so it
is exact for the returned commands. eps = 1e-8 picks the minimum-norm f among exact
solutions (residual of a feasible tau < 1e-6 N, ~1e-8 N typically). Against a multi-start
bounded optimisation over (n, delta) the residual matches the global optimum (tests).
Cost ~15 us (u <= 0) to ~30 us (u > 0) per call on this machine, so call it once per
control step, not per RK4 stage.

Underactuated variant: no bow thruster (n3 limits 0); sway then comes only from the rudders.

Arrays: parameters as one float64 vector (`Actuators.vector()`, indices `A_*`); actuator
state and commands as (5,) = (n1, n2, n3 [rps], delta1, delta2 [rad]).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit

# parameter vector layout
A_X1, A_Y1, A_X2, A_Y2, A_X3, A_Y3 = 0, 1, 2, 3, 4, 5  # propeller 1, 2 and bow thruster positions [m]
A_XR1, A_XR2 = 6, 7  # rudder x positions [m]
A_TNN_P, A_TNU_P, A_TNN_M, A_TNU_M, A_TN3 = 8, 9, 10, 11, 12  # thrust coefficients
A_LD_P, A_LDD_P, A_LD_M, A_LDD_M = 13, 14, 15, 16  # lift coefficients
A_KU, A_RHO, A_DP = 17, 18, 19  # slipstream factor [-], water density [kg/m^3], propeller diameter [m]
A_NMAX, A_NMIN, A_N3MAX, A_N3MIN, A_DMAX = 20, 21, 22, 23, 24  # limits [rps, rps, rps, rps, rad]
A_TN, A_TN3_LAG, A_NDOT, A_N3DOT, A_TD, A_DDOT = 25, 26, 27, 28, 29, 30  # lags [s], rates [rps/s, rad/s]
A_WX, A_WY, A_WN, A_EPS, A_ITER = 31, 32, 33, 34, 35  # allocation weights, regularisation, passes
N_ACT_PARAMS = 36
N_ACT = 5  # (n1, n2, n3, delta1, delta2)


@dataclasses.dataclass(frozen=True)
class Actuators:
    """CyberShip II actuator parameters (see the module docstring for sources).

    Thrust coefficients: T [N] with n [rps], u [m/s]; lift coefficients: L [N] with delta
    [rad], u_rud [m/s]. `bow_thruster=False` is the underactuated variant.
    """

    T_nn_pos: float = 3.65034e-3  # T_|n|n^+ [N s^2]
    T_nu_pos: float = 1.52468e-4  # T_|n|u^+ [N s^2 / m]
    T_nn_neg: float = 5.10256e-3  # T_|n|n^- [N s^2]
    T_nu_neg: float = 4.55822e-2  # T_|n|u^- [N s^2 / m]
    T_n3n3: float = 1.56822e-4  # bow thruster [N s^2]
    L_d_pos: float = 6.43306  # L_delta^+ [N s^2 / (m^2 rad)]
    L_dd_pos: float = 5.83594  # L_|delta|delta^+ [N s^2 / (m^2 rad^2)]
    L_d_neg: float = 3.19573
    L_dd_neg: float = 2.34356
    k_u: float = 0.5  # induced velocity factor [-]
    rho: float = 1014.0  # [kg/m^3]
    d_prop: float = 0.06  # propeller diameter [m] (Lindegaard's thesis, via TUD-RL)
    prop_x: float = -0.499  # [m]
    prop_y: float = 0.078  # [m] propeller 1 at -prop_y (port), 2 at +prop_y (starboard)
    rudder_x: float = -0.549  # [m]
    bow_x: float = 0.466  # [m]
    n_max: float = 33.1  # forward shaft-speed limit [rps]
    n_min: float = -19.8  # reverse shaft-speed limit [rps]
    n3_max: float = 100.0  # bow thruster limit [rps] (symmetric)
    delta_max: float = math.radians(35.0)  # [rad]
    bow_thruster: bool = True
    T_shaft: float = 0.15  # main shaft time constant [s]
    T_bow: float = 0.15  # bow shaft time constant [s]
    n_rate_max: float = 150.0  # [rps/s]
    n3_rate_max: float = 300.0  # [rps/s]
    T_rudder: float = 0.0  # rudder servo time constant [s] (0: rate limit only)
    delta_rate_max: float = 1.0  # [rad/s]
    weights: tuple = (1.0, 1.0, 1.0)  # allocation residual weights (X [1/N^2], Y, N [1/(N m)^2])
    eps: float = 1e-8  # regularisation on |f|^2
    passes: int = 3  # passes; each adds a tangent of the lift bound at the previous thrust (u > 0)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "bow_thruster":
                if not isinstance(v, bool):
                    raise TypeError(f"Actuators.bow_thruster must be a bool, got {v!r}")
            elif f.name == "weights":
                if len(v) != 3 or not all(isinstance(w, (int, float)) and math.isfinite(w) and w > 0 for w in v):
                    raise ValueError(f"Actuators.weights must be 3 positive numbers, got {v!r}")
            elif f.name == "passes":
                if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                    raise ValueError(f"Actuators.passes must be a positive int, got {v!r}")
            elif isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"Actuators.{f.name} must be a finite number, got {v!r}")
        positive = ("T_nn_pos", "T_nn_neg", "T_n3n3", "L_d_pos", "L_dd_pos", "L_d_neg", "L_dd_neg",
                    "rho", "d_prop", "n_max", "n3_max", "delta_max", "n_rate_max", "n3_rate_max",
                    "delta_rate_max", "eps")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"Actuators.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("T_nu_pos", "T_nu_neg", "k_u", "T_shaft", "T_bow", "T_rudder"):
            if getattr(self, name) < 0:
                raise ValueError(f"Actuators.{name} must be >= 0, got {getattr(self, name)!r}")
        if self.n_min >= 0:
            raise ValueError(f"Actuators.n_min must be < 0 (reverse limit), got {self.n_min!r}")

    @classmethod
    def from_dict(cls, d: dict) -> "Actuators":
        if not isinstance(d, dict):
            raise TypeError(f"Actuators.from_dict expects a dict, got {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        for k in d:
            if k not in names:
                raise ValueError(f"Actuators.from_dict: unknown key {k!r}; known: {sorted(names)}")
        d = dict(d)
        if "weights" in d:
            d["weights"] = tuple(d["weights"])
        return cls(**d)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["weights"] = list(self.weights)
        return d

    def vector(self) -> np.ndarray:
        """Flat (N_ACT_PARAMS,) float64 parameter vector for the kernels."""
        p = np.zeros(N_ACT_PARAMS)
        p[A_X1], p[A_Y1] = self.prop_x, -self.prop_y
        p[A_X2], p[A_Y2] = self.prop_x, self.prop_y
        p[A_X3], p[A_Y3] = self.bow_x, 0.0
        p[A_XR1] = p[A_XR2] = self.rudder_x
        p[A_TNN_P], p[A_TNU_P], p[A_TNN_M], p[A_TNU_M] = self.T_nn_pos, self.T_nu_pos, self.T_nn_neg, self.T_nu_neg
        p[A_TN3] = self.T_n3n3
        p[A_LD_P], p[A_LDD_P], p[A_LD_M], p[A_LDD_M] = self.L_d_pos, self.L_dd_pos, self.L_d_neg, self.L_dd_neg
        p[A_KU], p[A_RHO], p[A_DP] = self.k_u, self.rho, self.d_prop
        p[A_NMAX], p[A_NMIN] = self.n_max, self.n_min
        p[A_N3MAX] = self.n3_max if self.bow_thruster else 0.0
        p[A_N3MIN] = -self.n3_max if self.bow_thruster else 0.0
        p[A_DMAX] = self.delta_max
        p[A_TN], p[A_TN3_LAG], p[A_NDOT], p[A_N3DOT] = self.T_shaft, self.T_bow, self.n_rate_max, self.n3_rate_max
        p[A_TD], p[A_DDOT] = self.T_rudder, self.delta_rate_max
        p[A_WX], p[A_WY], p[A_WN] = self.weights
        p[A_EPS], p[A_ITER] = self.eps, self.passes
        return p


PRESETS = {
    "cybership2": Actuators(),
    "cybership2_underactuated": Actuators(bow_thruster=False),
}


# ---------------------------------------------------------------- forward model


@njit(cache=True, inline="always")
def prop_thrust(n, u, p):
    """Main propeller thrust T [N] for shaft speed n [rps] at surge speed u [m/s]."""
    nbar_u = max(0.0, p[A_TNU_P] / p[A_TNN_P] * u)
    nbar_l = min(0.0, p[A_TNU_M] / p[A_TNN_M] * u)
    if n >= nbar_u:
        return p[A_TNN_P] * abs(n) * n - p[A_TNU_P] * abs(n) * u
    if n <= nbar_l:
        return p[A_TNN_M] * abs(n) * n - p[A_TNU_M] * abs(n) * u
    return 0.0


@njit(cache=True, inline="always")
def rudder_inflow(T, u, p):
    """Rudder inflow speed u_rud [m/s] behind a propeller with thrust T [N]."""
    if u < 0.0:
        return u
    d = p[A_DP]
    w = 8.0 * T / (math.pi * p[A_RHO] * d * d) + u * u
    return u + p[A_KU] * (math.sqrt(max(0.0, w)) - u)


@njit(cache=True, inline="always")
def rudder_lift(delta, u_rud, p):
    """Rudder sway force L [N] at rudder angle delta [rad] and inflow u_rud [m/s]."""
    if u_rud >= 0.0:
        c = p[A_LD_P] * delta - p[A_LDD_P] * abs(delta) * delta
    else:
        c = p[A_LD_M] * delta - p[A_LDD_M] * abs(delta) * delta
    return c * abs(u_rud) * u_rud


@njit(cache=True, inline="always")
def _tau_from_f(T1, T2, T3, L1, L2, p):
    """tau = B f: X, Y, N = x Fy - y Fx summed over actuators."""
    X = T1 + T2
    Y = T3 + L1 + L2
    N = -p[A_Y1] * T1 - p[A_Y2] * T2 + p[A_X3] * T3 + p[A_XR1] * L1 + p[A_XR2] * L2
    return X, Y, N


@njit(cache=True)
def actuator_forces(n, delta, nu, p):
    """Generalised force of the actuators.

    Args:
        n: (3,) shaft speeds (n1, n2, n3) [rps]; delta: (2,) rudder angles [rad];
        nu: (3,) body velocity (u, v, r) (only u enters this model); p: parameter vector.
    Returns:
        (X [N], Y [N], N [N m]).
    """
    u = nu[0]
    T1 = prop_thrust(n[0], u, p)
    T2 = prop_thrust(n[1], u, p)
    T3 = p[A_TN3] * abs(n[2]) * n[2]
    L1 = rudder_lift(delta[0], rudder_inflow(T1, u, p), p)
    L2 = rudder_lift(delta[1], rudder_inflow(T2, u, p), p)
    return _tau_from_f(T1, T2, T3, L1, L2, p)


@njit(cache=True)
def produced_tau(x, nu, p):
    """tau (X, Y, N) produced by actuator state x (5,) = (n1, n2, n3, delta1, delta2) at nu (3,)."""
    return actuator_forces(x[0:3], x[3:5], nu, p)


# ---------------------------------------------------------------- actuator dynamics


@njit(cache=True, inline="always")
def _lag_rate(x, target, lo, hi, T, rate, dt):
    """Clip target to [lo, hi]; exact ZOH first-order lag (T > 0), then |dx| <= rate dt."""
    target = min(max(target, lo), hi)
    if T > 0.0:
        xn = target + (x - target) * math.exp(-dt / T)
    else:
        xn = target
    dx = min(max(xn - x, -rate * dt), rate * dt)
    return min(max(x + dx, lo), hi)


@njit(cache=True)
def actuate_step(commands, x, dt, p):
    """Advance the actuator state x (5,) in place by dt [s] towards commands (5,).

    Shafts: x_{k+1} = c + (x_k - c) e^{-dt/T} (exact for a held command c), increment limited
    to rate * dt; rudders the same with their own T (0: none) and rate; all saturated.
    """
    x[0] = _lag_rate(x[0], commands[0], p[A_NMIN], p[A_NMAX], p[A_TN], p[A_NDOT], dt)
    x[1] = _lag_rate(x[1], commands[1], p[A_NMIN], p[A_NMAX], p[A_TN], p[A_NDOT], dt)
    x[2] = _lag_rate(x[2], commands[2], p[A_N3MIN], p[A_N3MAX], p[A_TN3_LAG], p[A_N3DOT], dt)
    dm = p[A_DMAX]
    x[3] = _lag_rate(x[3], commands[3], -dm, dm, p[A_TD], p[A_DDOT], dt)
    x[4] = _lag_rate(x[4], commands[4], -dm, dm, p[A_TD], p[A_DDOT], dt)


# ---------------------------------------------------------------- normalised actions


@njit(cache=True)
def normalized_to_commands(a, p, out):
    """Map an actuator-level action a (5,) in [-1, 1] to commands out (5,).

    Shaft speeds: a >= 0 -> a n_max, a < 0 -> |a| n_min (asymmetric); bow likewise with its
    limits (0 in the underactuated variant); rudders a delta_max. a is clipped to [-1, 1].
    """
    for i in range(3):
        ai = min(max(a[i], -1.0), 1.0)
        hi = p[A_NMAX] if i < 2 else p[A_N3MAX]
        lo = p[A_NMIN] if i < 2 else p[A_N3MIN]
        out[i] = ai * hi if ai >= 0.0 else -ai * lo
    for i in range(3, 5):
        out[i] = min(max(a[i], -1.0), 1.0) * p[A_DMAX]


@njit(cache=True)
def commands_to_normalized(c, p, out):
    """Inverse of `normalized_to_commands` (0 where a limit is 0)."""
    for i in range(3):
        hi = p[A_NMAX] if i < 2 else p[A_N3MAX]
        lo = p[A_NMIN] if i < 2 else p[A_N3MIN]
        if c[i] >= 0.0:
            out[i] = c[i] / hi if hi > 0.0 else 0.0
        else:
            out[i] = -c[i] / lo if lo < 0.0 else 0.0
    for i in range(3, 5):
        out[i] = c[i] / p[A_DMAX]


# ---------------------------------------------------------------- allocation


@njit(cache=True, inline="always")
def _prop_n_from_thrust(T, u, p):
    """Inverse of `prop_thrust` on its monotone branches: n [rps] producing T [N] at u."""
    if T > 0.0:
        a = p[A_TNU_P] * u
        return (a + math.sqrt(a * a + 4.0 * p[A_TNN_P] * T)) / (2.0 * p[A_TNN_P])
    if T < 0.0:
        a = p[A_TNU_M] * u
        m = (-a + math.sqrt(a * a - 4.0 * p[A_TNN_M] * T)) / (2.0 * p[A_TNN_M])
        return -m
    return 0.0


@njit(cache=True, inline="always")
def _delta_cap(u_rud, p):
    """Largest useful rudder angle [rad]: min(delta_max, stall angle L_d / (2 L_dd))."""
    if u_rud >= 0.0:
        st = p[A_LD_P] / (2.0 * p[A_LDD_P])
    else:
        st = p[A_LD_M] / (2.0 * p[A_LDD_M])
    return min(p[A_DMAX], st)


@njit(cache=True, inline="always")
def _delta_from_lift(L, u_rud, p):
    """Rudder angle [rad] giving lift L [N] at inflow u_rud, on the pre-stall branch, capped."""
    q = abs(u_rud) * u_rud
    if abs(q) < 1e-12:
        return 0.0
    c = L / q
    if u_rud >= 0.0:
        ld, ldd = p[A_LD_P], p[A_LDD_P]
    else:
        ld, ldd = p[A_LD_M], p[A_LDD_M]
    cap = _delta_cap(u_rud, p)
    disc = ld * ld - 4.0 * ldd * abs(c)
    if disc <= 0.0:
        da = cap
    else:
        da = min((ld - math.sqrt(disc)) / (2.0 * ldd), cap)
    return da if c >= 0.0 else -da


@njit(cache=True)
def _solve_dense(K, rhs, n, sol):
    """Solve K[:n, :n] sol = rhs[:n] by Gaussian elimination with partial pivoting (in place).

    Returns False when a pivot vanishes (singular system).
    """
    for c in range(n):
        piv = c
        for r in range(c + 1, n):
            if abs(K[r, c]) > abs(K[piv, c]):
                piv = r
        if abs(K[piv, c]) < 1e-14:
            return False
        if piv != c:
            for k in range(n):
                tmp = K[c, k]
                K[c, k] = K[piv, k]
                K[piv, k] = tmp
            tmp = rhs[c]
            rhs[c] = rhs[piv]
            rhs[piv] = tmp
        for r in range(c + 1, n):
            fct = K[r, c] / K[c, c]
            if fct != 0.0:
                for k in range(c, n):
                    K[r, k] -= fct * K[c, k]
                rhs[r] -= fct * rhs[c]
    for c in range(n - 1, -1, -1):
        sm = rhs[c]
        for k in range(c + 1, n):
            sm -= K[c, k] * sol[k]
        sol[c] = sm / K[c, c]
    return True


@njit(cache=True, inline="always")
def _most_negative_multiplier(sol, n, nw, idx):
    """The constraint of the working set whose multiplier sol[n + a] is most negative (below -1e-12), or -1."""
    worst = -1e-12
    drop = -1
    for a in range(nw):
        if sol[n + a] < worst:
            worst = sol[n + a]
            drop = idx[a]
    return drop


@njit(cache=True)
def qp_active_set(H, g, Ac, b, x):
    """min 0.5 x'Hx - g'x subject to Ac x <= b; H (n, n) SPD, Ac (m, n); x (n,) feasible start, updated.

    Primal active-set method (Nocedal and Wright 2006, Numerical Optimization, alg. 16.3):
    each iteration solves the equality-constrained subproblem on the working set through its
    KKT system; a blocking constraint is added, a negative multiplier's constraint dropped.
    Returns the number of iterations; negative if it stopped early at a degenerate (linearly
    dependent) working set, x then feasible but maybe not optimal (the allocation removes
    repeated rows so that this does not happen there).
    """
    n = H.shape[0]
    m = Ac.shape[0]
    work = np.zeros(m, dtype=np.bool_)
    idx = np.empty(m, dtype=np.int64)
    K = np.empty((2 * n, 2 * n))  # a linearly independent working set has at most n rows
    rhs = np.empty(2 * n)
    sol = np.empty(2 * n)
    it = 0
    for it in range(1, 8 * (n + m)):
        nw = 0
        for i in range(m):
            if work[i]:
                idx[nw] = i
                nw += 1
        nk = n + nw
        for r in range(nk):
            for c in range(nk):
                K[r, c] = 0.0
        for r in range(n):
            gr = -g[r]
            for c in range(n):
                K[r, c] = H[r, c]
                gr += H[r, c] * x[c]
            rhs[r] = -gr
        for a in range(nw):
            for c in range(n):
                K[n + a, c] = Ac[idx[a], c]
                K[c, n + a] = Ac[idx[a], c]
            rhs[n + a] = 0.0
        if not _solve_dense(K, rhs, nk, sol):
            return -it  # degenerate working set: x is feasible, stop
        pn = 0.0
        xn = 0.0
        for c in range(n):
            pn = max(pn, abs(sol[c]))
            xn = max(xn, abs(x[c]))
        if pn <= 1e-12 * (1.0 + xn):
            # multipliers mu (H p + grad + A_W' mu = 0): optimal when all mu >= 0
            drop = _most_negative_multiplier(sol, n, nw, idx)
            if drop < 0:
                return it
            work[drop] = False
            continue
        alpha = 1.0
        block = -1
        for i in range(m):
            if work[i]:
                continue
            ap = 0.0
            ax = 0.0
            for c in range(n):
                ap += Ac[i, c] * sol[c]
                ax += Ac[i, c] * x[c]
            if ap > 1e-15:
                t = (b[i] - ax) / ap
                if t < alpha:
                    alpha = max(t, 0.0)
                    block = i
        for c in range(n):
            x[c] += alpha * sol[c]
        if block >= 0:
            if nw >= n:
                return -1000 - it  # would make the working set dependent: x is feasible, stop
            work[block] = True
            continue
        # full step: x is the minimiser on the working set and sol[n:] its multipliers
        # (checked here rather than re-solving, whose round-off step would never reach 0)
        drop = _most_negative_multiplier(sol, n, nw, idx)
        if drop < 0:
            return it
        work[drop] = False
    return it


@njit(cache=True, inline="always")
def _lift_bound_line(T_ref, u, p):
    """Linear bound |L| <= a + s T on the rudder lift behind a propeller, tangent at T_ref [N].

    The reachable lift is cap(T) = c_max u_rud(T)^2 with c_max the lift coefficient at the
    largest useful angle; for u >= 0 and T >= 0 it is concave in T (exactly linear at u = 0),
    so the tangent bounds it from above and is exact at T_ref. For u < 0: a = cap, s = 0.
    Returns (a [N], s [-]).
    """
    if u < 0.0:
        dc = _delta_cap(u, p)
        return abs(p[A_LD_M] * dc - p[A_LDD_M] * dc * dc) * u * u, 0.0
    dc = _delta_cap(1.0, p)
    cmax = p[A_LD_P] * dc - p[A_LDD_P] * dc * dc
    k = p[A_KU]
    d = p[A_DP]
    al = 8.0 / (math.pi * p[A_RHO] * d * d)
    T_ref = max(T_ref, 0.0)
    sq = math.sqrt(u * u + al * T_ref)
    ur = u + k * (sq - u)
    if sq > 1e-9:
        s = cmax * ur * k * al / sq
    else:
        s = cmax * k * k * al
    return cmax * ur * ur - s * T_ref, s


@njit(cache=True, inline="always")
def _lift_cap_reverse(t_lo, u, p):
    """A lift bound valid for every thrust in [t_lo, 0]: cap(t_lo), the smallest [N]."""
    ur = rudder_inflow(t_lo, u, p)
    dc = _delta_cap(ur, p)
    return abs(rudder_lift(dc, ur, p))


N_TANGENTS = 6  # fixed tangent points of each lift bound, T_k = t_hi (k / 5)^2
ROWS_PER_PAIR = 2 + 2 * (N_TANGENTS + 1)  # thrust box, +-L against each tangent (and T_ref's)
N_ROWS = 2 + 2 * ROWS_PER_PAIR


@njit(cache=True)
def _pair_rows(Ac, b, r0, ct, cl, positive, t_lo, t_hi, T_ref, a_rev, u, p):
    """Constraint rows of one propeller (column ct) / rudder (column cl) pair from row r0.

    positive: 0 <= T <= t_hi and |L| <= a_k + s_k T for tangents of cap(T) at N_TANGENTS
    fixed points and at T_ref (a tight outer bound of the concave cap); otherwise
    t_lo <= T <= 0 and |L| <= a_rev. Unused rows are zero with b = 1 (never binding).
    """
    tiny = 1e-9  # [N] keeps parallel bounds apart (a non-degenerate working set)
    for r in range(r0, r0 + ROWS_PER_PAIR):
        for j in range(5):
            Ac[r, j] = 0.0
        b[r] = 1.0
    Ac[r0, ct] = 1.0
    Ac[r0 + 1, ct] = -1.0
    if positive:
        b[r0], b[r0 + 1] = t_hi, 0.0
        for k in range(N_TANGENTS + 1):
            if k < N_TANGENTS:
                Tk = t_hi * (k / (N_TANGENTS - 1.0)) ** 2
            else:
                Tk = min(max(T_ref, 0.0), t_hi)
            a, sl = _lift_bound_line(Tk, u, p)
            a = max(a, tiny)
            # a (nearly) repeated line would make the working set degenerate: keep the first
            dup = False
            for kk in range(k):
                rr = r0 + 2 + 2 * kk
                if abs(-Ac[rr, ct] - sl) <= 1e-9 * (1.0 + sl) and abs(b[rr] - a) <= 1e-9 * (1.0 + a):
                    dup = True
            if dup:
                continue
            r = r0 + 2 + 2 * k
            Ac[r, cl], Ac[r, ct], b[r] = 1.0, -sl, a
            Ac[r + 1, cl], Ac[r + 1, ct], b[r + 1] = -1.0, -sl, a
    else:
        b[r0], b[r0 + 1] = 0.0, -t_lo
        Ac[r0 + 2, cl], b[r0 + 2] = 1.0, a_rev
        Ac[r0 + 3, cl], b[r0 + 3] = -1.0, a_rev


@njit(cache=True)
def allocate(tau_cmd, nu, x, p, out):
    """Thrust allocation for one vessel.

    Solves min (B f - tau)' W (B f - tau) + eps |f|^2 over f = (T1, T2, T3, L1, L2) subject
    to the thrust bounds at u and the slipstream bound on each rudder's lift. That bound is
    concave in T_i >= 0 (bounded by its tangents: exact at u = 0, tight otherwise, refreshed at
    the solution's thrust on a second pass) and a small constant for T_i <= 0, so the feasible
    set is a union of convex pieces: one QP per sign pattern of (T1, T2), the best kept. Then
    n and delta follow from closed-form inverses of the maps.

    Args:
        tau_cmd: (3,) commanded (X [N], Y [N], N [N m]); nu: (3,) body velocity (u used);
        x: (5,) current actuator state (its thrust is the first extra tangent point);
        p: parameter vector; out: (5,) written with the commands (n1, n2, n3 [rps], delta1,
        delta2 [rad]).
    Returns:
        (dX, dY, dN) = tau_cmd - tau(out, nu): the part the actuators cannot produce
        (in steady state; the lag of `actuate_step` comes on top).
    """
    u = nu[0]
    H = np.empty((5, 5))
    g = np.empty(5)
    Ac = np.zeros((N_ROWS, 5))
    b = np.ones(N_ROWS)
    f = np.zeros(5)
    best = np.zeros(5)
    # B (3 x 5), columns T1, T2, T3, L1, L2 (tau = B f, see _tau_from_f)
    Bm = np.zeros((3, 5))
    Bm[0, 0] = 1.0
    Bm[0, 1] = 1.0
    Bm[1, 2] = 1.0
    Bm[1, 3] = 1.0
    Bm[1, 4] = 1.0
    Bm[2, 0] = -p[A_Y1]
    Bm[2, 1] = -p[A_Y2]
    Bm[2, 2] = p[A_X3]
    Bm[2, 3] = p[A_XR1]
    Bm[2, 4] = p[A_XR2]
    w0, w1, w2 = p[A_WX], p[A_WY], p[A_WN]
    for i in range(5):
        g[i] = w0 * Bm[0, i] * tau_cmd[0] + w1 * Bm[1, i] * tau_cmd[1] + w2 * Bm[2, i] * tau_cmd[2]
        for j in range(5):
            H[i, j] = w0 * Bm[0, i] * Bm[0, j] + w1 * Bm[1, i] * Bm[1, j] + w2 * Bm[2, i] * Bm[2, j]
        H[i, i] += p[A_EPS]
    t_lo = prop_thrust(p[A_NMIN], u, p)
    t_hi = prop_thrust(p[A_NMAX], u, p)
    t3_lo = p[A_TN3] * abs(p[A_N3MIN]) * p[A_N3MIN]
    t3_hi = p[A_TN3] * p[A_N3MAX] * p[A_N3MAX]
    rb = 2 * ROWS_PER_PAIR  # last two rows: bow thruster box
    if t3_hi - t3_lo > 0.0:
        Ac[rb, 2], b[rb] = 1.0, t3_hi
        Ac[rb + 1, 2], b[rb + 1] = -1.0, -t3_lo
    else:
        # no bow thruster: decouple T3 and pin it at 0 (its rows stay 0 <= 1, never binding)
        for j in range(5):
            H[2, j] = 0.0
            H[j, 2] = 0.0
        H[2, 2] = 1.0
        g[2] = 0.0
    tiny = 1e-9
    a_rev = max(_lift_cap_reverse(t_lo, u, p), tiny)
    T_ref1 = prop_thrust(x[0], u, p)
    T_ref2 = prop_thrust(x[1], u, p)
    n_pass = int(p[A_ITER]) if u > 0.0 else 1  # at u <= 0 the tangents are exact
    for _ in range(n_pass):
        cost_best = np.inf
        for branch in range(4):
            pos1 = (branch & 1) == 0
            pos2 = (branch & 2) == 0
            if (pos1 or pos2) and t_hi < tiny:
                continue
            if (not (pos1 and pos2)) and t_lo > -tiny:
                continue
            _pair_rows(Ac, b, 0, 0, 3, pos1, t_lo, t_hi, T_ref1, a_rev, u, p)
            _pair_rows(Ac, b, ROWS_PER_PAIR, 1, 4, pos2, t_lo, t_hi, T_ref2, a_rev, u, p)
            for j in range(5):
                f[j] = 0.0  # feasible in every branch
            qp_active_set(H, g, Ac, b, f)
            cost = 0.0
            for i in range(5):
                hf = 0.0
                for j in range(5):
                    hf += H[i, j] * f[j]
                cost += 0.5 * f[i] * hf - g[i] * f[i]
            if cost < cost_best - 1e-15:
                cost_best = cost
                for j in range(5):
                    best[j] = f[j]
        T_ref1, T_ref2 = best[0], best[1]
    out[0] = min(max(_prop_n_from_thrust(best[0], u, p), p[A_NMIN]), p[A_NMAX])
    out[1] = min(max(_prop_n_from_thrust(best[1], u, p), p[A_NMIN]), p[A_NMAX])
    T3 = best[2]
    out[2] = math.copysign(math.sqrt(abs(T3) / p[A_TN3]), T3) if T3 != 0.0 else 0.0
    out[2] = min(max(out[2], p[A_N3MIN]), p[A_N3MAX])
    out[3] = _delta_from_lift(best[3], rudder_inflow(prop_thrust(out[0], u, p), u, p), p)
    out[4] = _delta_from_lift(best[4], rudder_inflow(prop_thrust(out[1], u, p), u, p), p)
    X, Y, N = actuator_forces(out[0:3], out[3:5], nu, p)
    return tau_cmd[0] - X, tau_cmd[1] - Y, tau_cmd[2] - N
