"""Scenarios: what the fleet must do (graph, path, formation, obstacles, radii, ...).

A `Scenario` is a frozen, validated description. `make_scenario(name, ...)`
builds the presets:

- ``"peng2020"``: the paper's section V scenario exactly as in the spec (5 ships,
  printed offsets, graph 1-2, 1-3, 3-5 with ships 1 and 4 receiving the leader,
  u_s = 2, 250 s, sinusoidal disturbance, no actuator limit);
- ``"peng2020-saturated"``: the same with the CyberShip II limits 2 N, 2 N, 1.5 N m;
- ``"random"``: seeded draws (fleet size 3-8, random spanning trees, line / wedge /
  diamond / circle formations with static or time-varying scale, straight and
  curved paths, 0-4 obstacles near the path, disturbance and sensor-noise levels),
  always feasible at the start.

The path and formation kernels (`path_eval`, `formation_scale`) are the single
implementation used by the simulator, the controller and the Python helpers.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np
from numba import njit

from .dynamics import CYBERSHIP2_LIMITS, PRESETS

# ----------------------------------------------------------------------------- kernels

PATH_LEN = 8  # [x0, y0, dx, dy, amplitude, omega, nx, ny]
SCALE_LEN = 4  # [kind, s0, s1, s2]
SCALE_KINDS = {"constant": 0, "peng2020": 1, "sinusoid": 2}


@njit(cache=True)
def path_eval(pp, theta):
    """Leader pose eta_0(theta) and its derivative eta_0^theta (spec section 2).

    The path is p(theta) = p0 + theta d + A sin(omega theta) n; the heading is the
    path tangent's direction.

    Returns:
        (x, y, psi, x_theta, y_theta, psi_theta).
    """
    sn = math.sin(pp[5] * theta)
    cs = math.cos(pp[5] * theta)
    a = pp[4]
    x = pp[0] + pp[2] * theta + a * sn * pp[6]
    y = pp[1] + pp[3] * theta + a * sn * pp[7]
    xp = pp[2] + a * pp[5] * cs * pp[6]
    yp = pp[3] + a * pp[5] * cs * pp[7]
    xpp = -a * pp[5] * pp[5] * sn * pp[6]
    ypp = -a * pp[5] * pp[5] * sn * pp[7]
    return x, y, math.atan2(yp, xp), xp, yp, (xp * ypp - yp * xpp) / (xp * xp + yp * yp)


@njit(cache=True)
def formation_scale(fs, t):
    """Scale a(t) of the formation pattern and its analytic derivative a_dot(t)."""
    kind = int(fs[0])
    if kind == 0:
        return fs[1], 0.0
    if kind == 1:  # spec section 2
        if t < 200.0:
            return 2.8 - 1.8 * math.cos((t + 30.0) / 30.0), (1.8 / 30.0) * math.sin((t + 30.0) / 30.0)
        if t < 210.0:
            return 2.76 - 0.003 * (t - 210.0) ** 2, -0.006 * (t - 210.0)
        return 2.76, 0.0
    return fs[1] + fs[2] * math.sin(fs[3] * t), fs[2] * fs[3] * math.cos(fs[3] * t)


# ----------------------------------------------------------------------------- parts


def _frozen_array(x, shape=None, name="array"):
    a = np.array(x, dtype=np.float64)
    if shape is not None and (a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape))):
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True)
class Path:
    """Leader path p(theta) = origin + theta * direction + amplitude sin(omega theta) n.

    n is the unit normal to `direction` (left of it); heading = tangent direction.
    """

    origin: tuple = (3.0, 3.0)  # [m]
    direction: tuple = (0.09, 0.09)  # [m per theta unit]
    amplitude: float = 0.0  # [m]
    omega: float = 0.0  # [rad per theta unit]

    def __post_init__(self):
        if len(self.origin) != 2 or len(self.direction) != 2:
            raise ValueError("Path.origin and Path.direction must be 2-vectors")
        if math.hypot(*self.direction) <= 0:
            raise ValueError("Path.direction must be non-zero")
        if not all(math.isfinite(v) for v in (*self.origin, *self.direction, self.amplitude, self.omega)):
            raise ValueError("Path parameters must be finite")

    def vector(self) -> np.ndarray:
        d = np.asarray(self.direction, dtype=np.float64)
        n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        return np.array([*self.origin, *d, self.amplitude, self.omega, *n], dtype=np.float64)

    def eta0(self, theta):
        """Leader pose and derivative wrt theta. Returns ((..., 3), (..., 3))."""
        pp = self.vector()
        th = np.asarray(theta, dtype=np.float64)
        out = np.array([path_eval(pp, float(x)) for x in th.ravel()]).reshape(th.shape + (6,))
        return out[..., :3], out[..., 3:]


@dataclasses.dataclass(frozen=True, eq=False)
class Formation:
    """Time-varying formation pattern eta_id(t) = a(t) * offsets_i (earth frame).

    scale: "constant" (a = params[0]), "peng2020" (the spec's piecewise a(t)), or
    "sinusoid" (a = p0 + p1 sin(p2 t)).
    """

    offsets: np.ndarray  # (N, 3), heading component usually 0
    scale: str = "constant"
    params: tuple = (1.0, 0.0, 0.0)

    def __post_init__(self):
        object.__setattr__(self, "offsets", _frozen_array(self.offsets, (None, 3), "Formation.offsets"))
        if self.scale not in SCALE_KINDS:
            raise ValueError(f"unknown formation scale {self.scale!r}; known: {sorted(SCALE_KINDS)}")
        if len(self.params) != 3 or not all(math.isfinite(p) for p in self.params):
            raise ValueError("Formation.params must be three finite numbers")

    def vector(self) -> np.ndarray:
        return np.array([SCALE_KINDS[self.scale], *self.params], dtype=np.float64)

    def scale_at(self, t):
        """(a(t), a_dot(t)) for scalar t."""
        return formation_scale(self.vector(), float(t))

    def offsets_at(self, t) -> np.ndarray:
        """eta_id(t), (N, 3)."""
        return self.offsets * self.scale_at(t)[0]

    def rates_at(self, t) -> np.ndarray:
        """d eta_id / dt, (N, 3)."""
        return self.offsets * self.scale_at(t)[1]


@dataclasses.dataclass(frozen=True)
class Radii:
    """Safety radii of the potentials (eqs. 1-6) [m]."""

    R: float = 1.0  # collision
    R_bar: float = 2.0  # collision-avoidance activation
    R_m: float = 5.0  # connectivity activation
    R_bar_m: float = 6.0  # connectivity limit (edge broken beyond)
    obstacle_margin: float = 1.0  # R_bar_o - R_o; R_o is each obstacle's radius
    detection: float = 10.0  # range at which other vessels and obstacles are sensed

    def __post_init__(self):
        if not (0 < self.R < self.R_bar < self.R_m < self.R_bar_m):
            raise ValueError("Radii must satisfy 0 < R < R_bar < R_m < R_bar_m")
        if not (self.obstacle_margin > 0 and self.detection > 0):
            raise ValueError("Radii.obstacle_margin and Radii.detection must be positive")

    def vector(self) -> np.ndarray:
        return np.array([self.R, self.R_bar, self.R_m, self.R_bar_m, self.obstacle_margin, self.detection])


@dataclasses.dataclass(frozen=True)
class Disturbance:
    """Environmental forces w(t) [N, N, N m], seen by the plant only.

    kind: "none", "sinusoid" (the spec's w(t) times `scale`, same for every ship),
    or "gauss_markov" (a first-order Gauss-Markov current/wave force per ship,
    stationary std `sigma` per DOF and correlation time `tau_c`, plus `bias`).
    """

    kind: str = "none"
    scale: float = 1.0
    sigma: tuple = (0.2, 0.2, 0.1)  # [N, N, N m]
    tau_c: float = 20.0  # [s]
    bias: tuple = (0.0, 0.0, 0.0)  # [N, N, N m]

    def __post_init__(self):
        if self.kind not in ("none", "sinusoid", "gauss_markov"):
            raise ValueError(f"unknown disturbance kind {self.kind!r}; known: none, sinusoid, gauss_markov")
        try:
            object.__setattr__(self, "sigma", tuple(float(x) for x in self.sigma))
            object.__setattr__(self, "bias", tuple(float(x) for x in self.bias))
        except (TypeError, ValueError):
            raise ValueError("Disturbance.sigma and Disturbance.bias must be 3-vectors of numbers") from None
        if len(self.sigma) != 3 or len(self.bias) != 3 or not self.tau_c > 0 or min(self.sigma) < 0:
            raise ValueError("Disturbance: sigma and bias are 3-vectors, sigma >= 0, tau_c > 0")
        if not all(math.isfinite(x) for x in (*self.sigma, *self.bias, self.scale, self.tau_c)):
            raise ValueError("Disturbance parameters must be finite")


@dataclasses.dataclass(frozen=True)
class Sensor:
    """Pose measurement: additive Gaussian noise and a measurement period.

    period: seconds between measurements (sample and hold); None means every
    control step.
    """

    position_noise: float = 0.0  # [m] std
    heading_noise: float = 0.0  # [rad] std
    period: float | None = None  # [s]

    def __post_init__(self):
        if self.position_noise < 0 or self.heading_noise < 0:
            raise ValueError("Sensor noise levels must be >= 0")
        if self.period is not None and not self.period > 0:
            raise ValueError("Sensor.period must be positive or None")


@dataclasses.dataclass(frozen=True)
class Mismatch:
    """Plant model mismatch: the plant's M and D are scaled; controllers keep nominal values."""

    mass_scale: float = 1.0
    damping_scale: float = 1.0

    def __post_init__(self):
        if not (self.mass_scale > 0 and self.damping_scale > 0):
            raise ValueError("Mismatch scales must be positive")


@dataclasses.dataclass(frozen=True, eq=False)
class Scenario:
    """A complete formation-maneuvering task.

    Vessels are indexed 0..N-1 (the paper's ships 1..N). `edges` are undirected
    graph links with weight 1; `leader` lists the vessels with a_i0 = 1.
    `obstacles` is (K, 3): x, y, radius [m].
    """

    name: str
    edges: tuple
    leader: tuple
    path: Path
    formation: Formation
    initial_eta: np.ndarray  # (N, 3)
    obstacles: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    initial_nu: np.ndarray | None = None
    radii: Radii = Radii()
    u_s: float = 2.0  # desired path speed [theta units / s]
    duration: float = 250.0  # [s]
    disturbance: Disturbance = Disturbance()
    sensor: Sensor = Sensor()
    mismatch: Mismatch = Mismatch()
    actuator_limits: tuple | None = None  # [N, N, N m]
    vessel: str = "cybership2"
    path_gains: tuple = (10.0, 10.0)  # (lambda, mu) of the path update law, eq. (27)

    def __post_init__(self):
        eta0 = _frozen_array(self.initial_eta, (None, 3), "Scenario.initial_eta")
        n = eta0.shape[0]
        object.__setattr__(self, "initial_eta", eta0)
        nu0 = np.zeros((n, 3)) if self.initial_nu is None else self.initial_nu
        object.__setattr__(self, "initial_nu", _frozen_array(nu0, (n, 3), "Scenario.initial_nu"))
        obst = np.zeros((0, 3)) if self.obstacles is None or len(self.obstacles) == 0 else self.obstacles
        object.__setattr__(self, "obstacles", _frozen_array(obst, (None, 3), "Scenario.obstacles"))
        object.__setattr__(self, "edges", tuple((int(i), int(j)) for i, j in self.edges))
        object.__setattr__(self, "leader", tuple(sorted(int(i) for i in self.leader)))
        if n < 1:
            raise ValueError("Scenario needs at least one vessel")
        if self.formation.offsets.shape[0] != n:
            raise ValueError(f"Scenario {self.name!r}: formation has {self.formation.offsets.shape[0]} offsets for {n} vessels")
        for i, j in self.edges:
            if not (0 <= i < n and 0 <= j < n) or i == j:
                raise ValueError(f"Scenario {self.name!r}: invalid graph edge ({i}, {j}) for {n} vessels")
        if not self.leader or any(not 0 <= i < n for i in self.leader):
            raise ValueError(f"Scenario {self.name!r}: leader must list at least one valid vessel index, got {self.leader}")
        if np.any(self.obstacles[:, 2] <= 0):
            raise ValueError(f"Scenario {self.name!r}: obstacle radii must be positive")
        if not (self.u_s > 0 and self.duration > 0):
            raise ValueError("Scenario: u_s and duration must be positive")
        if self.actuator_limits is not None:
            lim = tuple(float(x) for x in self.actuator_limits)
            if len(lim) != 3 or min(lim) <= 0 or not all(math.isfinite(x) for x in lim):
                raise ValueError(f"actuator_limits must be three positive finite numbers, got {self.actuator_limits!r}")
            object.__setattr__(self, "actuator_limits", lim)
        if self.vessel not in PRESETS:
            raise ValueError(f"unknown vessel preset {self.vessel!r}; known: {sorted(PRESETS)}")
        self._check_connected()
        self.check_pose_feasible(self.initial_eta)

    @property
    def n_vessels(self) -> int:
        return self.initial_eta.shape[0]

    @property
    def adjacency(self) -> np.ndarray:
        """(N, N) symmetric 0/1 matrix a_ij."""
        a = np.zeros((self.n_vessels, self.n_vessels))
        for i, j in self.edges:
            a[i, j] = a[j, i] = 1.0
        return a

    @property
    def leader_weights(self) -> np.ndarray:
        """(N,) a_i0."""
        a0 = np.zeros(self.n_vessels)
        a0[list(self.leader)] = 1.0
        return a0

    def _check_connected(self):
        n = self.n_vessels
        seen = set(self.leader)
        frontier = list(self.leader)
        adj = self.adjacency
        while frontier:
            i = frontier.pop()
            for j in np.flatnonzero(adj[i]):
                if j not in seen:
                    seen.add(int(j))
                    frontier.append(int(j))
        if len(seen) != n:
            missing = sorted(set(range(n)) - seen)
            raise ValueError(f"Scenario {self.name!r}: graph is disconnected; vessels {missing} are not reachable from the leader")

    def check_pose_feasible(self, eta):
        """Raise ValueError if poses overlap (pair closer than R), break an edge
        (longer than R_bar_m) or start inside an obstacle."""
        eta = np.asarray(eta, dtype=np.float64)
        p = eta[:, :2]
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)
        n = len(p)
        iu = np.triu_indices(n, 1)
        if n > 1 and d[iu].min() <= self.radii.R:
            k = int(np.argmin(d[iu]))
            raise ValueError(
                f"Scenario {self.name!r}: vessels {iu[0][k]} and {iu[1][k]} start {d[iu][k]:.3f} m apart, "
                f"closer than the collision radius R = {self.radii.R}"
            )
        for i, j in self.edges:
            if d[i, j] >= self.radii.R_bar_m:
                raise ValueError(
                    f"Scenario {self.name!r}: edge ({i}, {j}) starts {d[i, j]:.3f} m long, beyond R_bar_m = {self.radii.R_bar_m}"
                )
        for k, (ox, oy, rad) in enumerate(self.obstacles):
            dd = np.hypot(p[:, 0] - ox, p[:, 1] - oy)
            if dd.min() <= rad:
                raise ValueError(f"Scenario {self.name!r}: vessel {int(np.argmin(dd))} starts inside obstacle {k}")

    def limits_or_default(self) -> tuple:
        return self.actuator_limits if self.actuator_limits is not None else CYBERSHIP2_LIMITS

    def replace(self, **changes) -> "Scenario":
        """A copy with fields changed (validated again); unknown fields are an error."""
        names = {f.name for f in dataclasses.fields(self)}
        bad = sorted(set(changes) - names)
        if bad:
            raise ValueError(f"Scenario has no field(s) {bad}; fields: {sorted(names)}")
        return dataclasses.replace(self, **changes)


# ----------------------------------------------------------------------------- presets

PENG2020_WIND = "sinusoid"


def peng2020(saturated: bool = False) -> Scenario:
    """The paper's simulation scenario (spec section 2)."""
    return Scenario(
        name="peng2020-saturated" if saturated else "peng2020",
        edges=((0, 1), (0, 2), (2, 4)),
        leader=(0, 3),
        path=Path(origin=(3.0, 3.0), direction=(0.09, 0.09)),
        formation=Formation(
            offsets=[[0, 0, 0], [-1, -1, 0], [1, -1, 0], [-2, 2, 0], [2, -2, 0]], scale="peng2020", params=(0, 0, 0)
        ),
        initial_eta=[[2, 2.5, 0], [0, 0.5, 0], [5, 0, 0], [-1, 5, 0], [7, -2, 0]],
        obstacles=[[23.0, 35.0, 6.0], [35.0, 23.0, 6.0]],
        u_s=2.0,
        duration=250.0,
        disturbance=Disturbance(kind="sinusoid"),
        actuator_limits=CYBERSHIP2_LIMITS if saturated else None,
    )


FAMILIES = ("line", "wedge", "diamond", "circle")


def _family_offsets(family: str, n: int) -> np.ndarray:
    """Unit-spaced formation points (N, 2) of a family, centred on vessel 0's slot."""
    if family == "line":
        pts = [(0.0, k - (n - 1) / 2) for k in range(n)]
    elif family == "wedge":
        pts = [(0.0, 0.0)]
        for k in range(1, n):
            side = 1 if k % 2 else -1
            rank = (k + 1) // 2
            pts.append((-rank * 0.8, side * rank * 0.8))
    elif family == "diamond":
        base = [(0, 0), (-1, 1), (-1, -1), (-2, 0), (-2, 2), (-2, -2), (-3, 1), (-3, -1)]
        pts = [(0.8 * x, 0.8 * y) for x, y in base[:n]]
    elif family == "circle":
        rad = 0.5 / math.sin(math.pi / n) if n > 1 else 0.0
        pts = [(rad * math.cos(2 * math.pi * k / n), rad * math.sin(2 * math.pi * k / n)) for k in range(n)]
    else:
        raise ValueError(f"unknown formation family {family!r}; known: {FAMILIES}")
    return np.array(pts, dtype=np.float64)


def random_scenario(seed: int | None = None, n_vessels: int | None = None, rng=None) -> Scenario:
    """A feasible random scenario.

    Args:
        seed: seed of the draw (ignored when `rng` is given).
        n_vessels: fleet size; drawn from 3-8 when None.
        rng: optional numpy Generator to draw from.
    Returns:
        Scenario named "random".
    """
    rng = np.random.default_rng(seed) if rng is None else rng
    radii = Radii()
    for _ in range(1000):
        n = int(rng.integers(3, 9)) if n_vessels is None else int(n_vessels)
        if not 1 <= n <= 16:
            raise ValueError(f"n_vessels must be in 1..16, got {n}")
        family = FAMILIES[int(rng.integers(len(FAMILIES)))]
        heading = rng.uniform(-math.pi, math.pi)
        c, s = math.cos(heading), math.sin(heading)
        local = _family_offsets(family, n)
        local = local[rng.permutation(n)] if n > 1 else local
        # formation points in the earth frame, oriented with the initial path direction
        pts = np.stack([c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1]], axis=1)
        pts -= pts[0]
        # random spanning tree preferring short links: MST of jittered distances
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) if n > 1 else np.zeros((1, 1))
        w = d * rng.uniform(1.0, 1.6, size=d.shape)
        w = np.minimum(w, w.T)
        in_tree, edges = {0}, []
        while len(in_tree) < n:
            best = min(((w[i, j], i, j) for i in in_tree for j in range(n) if j not in in_tree))
            edges.append((best[1], best[2]))
            in_tree.add(best[2])
        min_pair = d[np.triu_indices(n, 1)].min() if n > 1 else 1.0
        max_edge = max((d[i, j] for i, j in edges), default=1.0)
        a_lo, a_hi = 2.4 / min_pair, 4.5 / max_edge
        if a_lo > a_hi:
            continue
        if rng.random() < 0.5:
            scale, params = "constant", (float(rng.uniform(a_lo, a_hi)), 0.0, 0.0)
        else:
            mid, amp = 0.5 * (a_lo + a_hi), 0.5 * (a_hi - a_lo) * rng.uniform(0.3, 1.0)
            scale, params = "sinusoid", (mid, amp, float(rng.uniform(0.02, 0.08)))
        formation = Formation(offsets=np.c_[pts, np.zeros(n)], scale=scale, params=params)
        speed = rng.uniform(0.2, 0.32)  # leader speed [m/s]
        u_s = 2.0
        dvec = (speed / u_s) * np.array([c, s])
        if rng.random() < 0.5:
            amplitude, omega = 0.0, 0.0
        else:
            wavelength = rng.uniform(50.0, 100.0)  # [m]
            amplitude = float(rng.uniform(3.0, 8.0))
            omega = float(2 * math.pi * (speed / u_s) / wavelength)
        path = Path(origin=tuple(rng.uniform(-5, 5, size=2)), direction=tuple(dvec), amplitude=amplitude, omega=omega)
        duration = 150.0
        n_lead = 1 if n < 4 else int(rng.integers(1, 3))
        leader = tuple(int(i) for i in rng.choice(n, size=n_lead, replace=False))
        pp = path.vector()
        a0 = formation.offsets_at(0.0)
        x0, y0, psi0 = path_eval(pp, 0.0)[:3]
        eta_init = np.c_[a0[:, :2] + [x0, y0] + rng.uniform(-1.5, 1.5, size=(n, 2)), psi0 + rng.uniform(-0.8, 0.8, size=n)]
        p = eta_init[:, :2]
        dd = np.linalg.norm(p[:, None] - p[None], axis=-1)
        if n > 1 and dd[np.triu_indices(n, 1)].min() <= radii.R_bar:
            continue
        if any(dd[i, j] >= radii.R_m for i, j in edges):
            continue
        obstacles = []
        for _k in range(int(rng.integers(0, 5))):
            th = rng.uniform(0.25, 0.85) * duration * u_s
            ox, oy, _, xt, yt, _ = path_eval(pp, th)
            nrm = np.array([-yt, xt]) / math.hypot(xt, yt)
            rad = rng.uniform(2.0, 4.5)
            off = rng.choice([-1.0, 1.0]) * rng.uniform(rad + 3.0, rad + 8.0)
            obstacles.append([ox + off * nrm[0], oy + off * nrm[1], rad])
        obstacles = np.array(obstacles).reshape(-1, 3)
        if len(obstacles) and np.min(np.hypot(p[:, None, 0] - obstacles[None, :, 0], p[:, None, 1] - obstacles[None, :, 1]) - obstacles[None, :, 2]) <= radii.obstacle_margin + 1:
            continue
        kind = ("none", "sinusoid", "gauss_markov")[int(rng.integers(3))]
        dist = Disturbance(
            kind=kind,
            scale=float(rng.uniform(0.5, 1.5)),
            sigma=tuple(float(x) for x in rng.uniform(0.05, 0.25) * np.array([1.0, 1.0, 0.5])),
        )
        level = int(rng.integers(3))
        sensor = Sensor(position_noise=(0.0, 0.005, 0.01)[level], heading_noise=(0.0, 0.0025, 0.005)[level])
        return Scenario(
            name="random",
            edges=tuple(edges),
            leader=leader,
            path=path,
            formation=formation,
            initial_eta=eta_init,
            obstacles=obstacles,
            radii=radii,
            u_s=u_s,
            duration=duration,
            disturbance=dist,
            sensor=sensor,
            actuator_limits=CYBERSHIP2_LIMITS,
        )
    raise RuntimeError("could not draw a feasible random scenario in 1000 attempts")


PRESET_NAMES = ("peng2020", "peng2020-saturated", "random")


def make_scenario(name: str | Scenario, seed: int | None = None, **overrides) -> Scenario:
    """Build a named scenario, optionally overriding fields (validated).

    Args:
        name: "peng2020", "peng2020-saturated", "random", or a Scenario (returned with overrides).
        seed: seed for "random".
        overrides: Scenario fields to replace, e.g. ``sensor=Sensor(position_noise=0.01)``;
            for "random" also ``n_vessels``.
    """
    if isinstance(name, Scenario):
        return name.replace(**overrides) if overrides else name
    if name == "peng2020":
        sc = peng2020(False)
    elif name == "peng2020-saturated":
        sc = peng2020(True)
    elif name == "random":
        sc = random_scenario(seed=seed, n_vessels=overrides.pop("n_vessels", None))
    else:
        raise ValueError(f"unknown scenario {name!r}; known: {list(PRESET_NAMES)}")
    return sc.replace(**overrides) if overrides else sc


def format_table(scenarios: Sequence[Scenario]) -> str:
    """Markdown summary of scenarios (for docs)."""
    rows = ["| name | vessels | edges | leader | obstacles | limits | disturbance | noise |", "|---|---|---|---|---|---|---|---|"]
    for s in scenarios:
        rows.append(
            f"| {s.name} | {s.n_vessels} | {len(s.edges)} | {list(s.leader)} | {len(s.obstacles)} | {s.actuator_limits} | "
            f"{s.disturbance.kind} | {s.sensor.position_noise} m / {s.sensor.heading_noise} rad |"
        )
    return "\n".join(rows)
