"""Scenario: what the fleet must do (graph, path, formation, obstacles, radii, ...).

A `Scenario` is a frozen, validated description; its parts (`Path`, `Formation`,
`Radii`, `Disturbance`, `Sensor`, `Mismatch`) are frozen dataclasses too.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..core.dynamics import CYBERSHIP2_LIMITS, PRESETS
from .guidance import SCALE_KINDS, formation_scale, path_eval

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

