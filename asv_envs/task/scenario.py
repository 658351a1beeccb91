"""Scenario: what the fleet must do (graph, path, formation, obstacles, radii, ...).

A `Scenario` is a frozen, validated description; its parts (`Path`, `Formation`,
`Radii`, `Disturbance`, `Sensor`, `Mismatch`) are frozen dataclasses too. Every
field is checked by `asv_envs._validate` (type, finiteness, sign, length):
TypeError for a wrong type, ValueError for a wrong value, naming the field.
Numbers are stored as Python floats, vectors as tuples of floats, arrays as
read-only float64 arrays; `Scenario.to_dict` / `Scenario.from_dict` round-trip
through JSON.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .. import _validate as V
from ..core.dynamics import CYBERSHIP2_LIMITS, PRESETS
from ..core.waves import Waves
from .guidance import SCALE_KINDS, formation_scale, path_eval

MIN_DIRECTION = 1e-9  # [m per theta unit] least |Path.direction|, so that its unit normal is finite


def _set(obj, name, value):
    object.__setattr__(obj, name, value)


MAX_COORD = 1e5  # [m] start positions and the path origin stay within this (far below the divergence bound)
MAX_HEADING = 1e3  # [rad] start headings

@dataclasses.dataclass(frozen=True)
class Path:
    """Leader path p(theta) = origin + theta * direction + amplitude sin(omega theta) n.

    n is the unit normal to `direction` (left of it); heading = tangent direction.
    |direction| must exceed MIN_DIRECTION so that n is finite.
    """

    origin: tuple = (3.0, 3.0)  # [m]
    direction: tuple = (0.09, 0.09)  # [m per theta unit]
    amplitude: float = 0.0  # [m]
    omega: float = 0.0  # [rad per theta unit]

    def __post_init__(self):
        _set(self, "origin", V.vector("Path.origin", self.origin, 2, lo=-MAX_COORD, hi=MAX_COORD))
        _set(self, "direction", V.vector("Path.direction", self.direction, 2, lo=-1e3, hi=1e3))
        _set(self, "amplitude", V.real("Path.amplitude", self.amplitude, lo=-1e4, hi=1e4))
        _set(self, "omega", V.real("Path.omega", self.omega, lo=-1e3, hi=1e3))
        if not math.hypot(*self.direction) > MIN_DIRECTION:
            raise ValueError(f"Path.direction must be non-zero (norm > {MIN_DIRECTION:g}), got {self.direction!r}")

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

    scale: "constant" (a = params[0] > 0), "peng2020" (the spec's piecewise a(t);
    params ignored but finite), or "sinusoid" (a = p0 + p1 sin(p2 t), p0 - |p1| > 0
    so that a(t) > 0 for all t).
    """

    offsets: np.ndarray  # (N, 3), heading component usually 0
    scale: str = "constant"
    params: tuple = (1.0, 0.0, 0.0)

    def __post_init__(self):
        _set(self, "offsets", V.array("Formation.offsets", self.offsets, (None, 3), min_rows=1))
        _set(self, "scale", V.choice("Formation.scale", self.scale, SCALE_KINDS, what="formation scale"))
        _set(self, "params", V.vector("Formation.params", self.params, 3, lo=-1e4, hi=1e4))
        p0, p1, _ = self.params
        if self.scale == "constant" and not p0 > 0:
            raise ValueError(f"Formation.params: a constant scale a = params[0] must be > 0, got {self.params!r}")
        if self.scale == "sinusoid" and not p0 - abs(p1) > 0:
            raise ValueError(
                f"Formation.params: a sinusoid scale a(t) = p0 + p1 sin(p2 t) must stay > 0 (p0 - |p1| > 0), got {self.params!r}"
            )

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
        for f in dataclasses.fields(self):
            _set(self, f.name, V.real(f"Radii.{f.name}", getattr(self, f.name), positive=True))
        if not (0 < self.R < self.R_bar < self.R_m < self.R_bar_m):
            raise ValueError(
                f"Radii must satisfy 0 < R < R_bar < R_m < R_bar_m, got {self.R}, {self.R_bar}, {self.R_m}, {self.R_bar_m}"
            )
        # the potentials act on measured poses and clearances: whatever they act on must be within sensing range
        if self.detection < max(self.R_bar_m, self.obstacle_margin):
            raise ValueError(f"Radii.detection ({self.detection}) must be at least the connectivity limit R_bar_m "
                             f"({self.R_bar_m}) and the obstacle margin ({self.obstacle_margin}): the collision, "
                             f"connectivity and obstacle potentials act on what a vessel senses")

    def vector(self) -> np.ndarray:
        return np.array([self.R, self.R_bar, self.R_m, self.R_bar_m, self.obstacle_margin, self.detection])

    def narrowed(self, pair: float = 1.0, conn: float = 1.0, obstacle: float = 1.0) -> "Radii":
        """These radii with the law's bands shrunk toward the constraints they guard.

        The potentials push inside bands that end at barriers on the constraints: a pair from R_bar in to R,
        an edge from R_m out to R_bar_m, an obstacle from its radius plus obstacle_margin in to its radius.
        Each factor in (0, 1] scales one band's width (1 keeps it): R_bar = R + pair (R_bar - R),
        R_m = R_bar_m - conn (R_bar_m - R_m), obstacle_margin = obstacle x obstacle_margin. The constraints
        (R, R_bar_m, the obstacle discs) and the detection range are kept.
        """
        pair, conn, obstacle = (V.real(f"Radii.narrowed {name} factor", f, lo=0.0, hi=1.0, lo_open=True)
                                for name, f in (("pair", pair), ("conn", conn), ("obstacle", obstacle)))
        return dataclasses.replace(self, R_bar=self.R + pair * (self.R_bar - self.R),
                                   R_m=self.R_bar_m - conn * (self.R_bar_m - self.R_m),
                                   obstacle_margin=obstacle * self.obstacle_margin)


def margin_radii(margins) -> Radii:
    """`Radii().narrowed(pair, conn, obstacle)`: the default radii with the law's bands narrowed by three margin
    factors in (0, 1] (a switch spec's "margins", `train.py --margins`, the benchmark's margin laws). TypeError
    unless three factors; ValueError naming a bad one."""
    if not isinstance(margins, (list, tuple, np.ndarray)) or len(margins) != 3:  # ordered: pair, conn, obstacle
        raise TypeError(f"margins must be three factors (pair, conn, obstacle), got {margins!r}")
    return Radii().narrowed(*margins)


@dataclasses.dataclass(frozen=True)
class Disturbance:
    """Environmental forces w(t) [N, N, N m], seen by the plant only.

    kind: "none", "sinusoid" (the spec's w(t) times `scale`, same for every ship),
    "gauss_markov" (a first-order Gauss-Markov current/wave force per ship,
    stationary std `sigma` per DOF and correlation time `tau_c`, around `bias`), or
    "waves" (a seeded long-crested JONSWAP sea, `asv_envs.core.waves`: first-order
    Froude-Krylov forces and slowly varying drift on each ship at its own position and
    heading; a new realisation at every reset, drawn from the reset's generator).
    scale >= 0, sigma >= 0, tau_c > 0, bias any; all finite.

    `bias` is a constant force with every kind (the mean of the Gauss-Markov force).
    Waves (model scale, CyberShip II is 1:70: full-scale Hs = 70 hs, Tp = sqrt(70) tp):
    hs [m] significant height >= 0, tp [s] peak period in [0.2, 10], direction [rad]
    where the waves travel to (earth frame, measured like psi: psi = direction is a
    following sea, direction - psi = pi a head sea, +-pi/2 a beam sea), gamma the JONSWAP
    peak enhancement in [1, 20] (1: modified Pierson-Moskowitz), n_components the
    number of sinusoids (1..MAX_WAVE_COMPONENTS), wf_gain >= 0 on the first-order force,
    drift_coeff >= 0 the drift coefficient C_dr. These fields are validated with any kind
    and used only with "waves". Currents with waves: `currents=True` (kind "waves" only)
    adds the Gauss-Markov force of sigma, tau_c and bias to the waves, exactly as kind
    "gauss_markov" would (same draws from the generator).
    """

    kind: str = "none"
    scale: float = 1.0
    sigma: tuple = (0.2, 0.2, 0.1)  # [N, N, N m]
    tau_c: float = 20.0  # [s]
    bias: tuple = (0.0, 0.0, 0.0)  # [N, N, N m]
    hs: float = 0.03  # [m] model scale (2.1 m full scale)
    tp: float = 1.0  # [s] model scale (8.4 s full scale)
    direction: float = 0.0  # [rad] earth frame, where the waves travel to
    gamma: float = 3.3  # JONSWAP peak enhancement [-]
    n_components: int = 100  # sinusoids of the realisation
    wf_gain: float = 1.0  # gain on the first-order force [-]
    drift_coeff: float = 0.2  # C_dr of the slowly varying drift [-]
    currents: bool = False  # waves plus the Gauss-Markov force (sigma, tau_c, bias)

    KINDS = ("none", "sinusoid", "gauss_markov", "waves")
    MAX_WAVE_COMPONENTS = 1000

    def __post_init__(self):
        _set(self, "kind", V.choice("Disturbance.kind", self.kind, self.KINDS, what="disturbance kind"))
        _set(self, "scale", V.real("Disturbance.scale", self.scale, nonneg=True))
        _set(self, "sigma", V.vector("Disturbance.sigma", self.sigma, 3, nonneg=True))
        _set(self, "tau_c", V.real("Disturbance.tau_c", self.tau_c, positive=True))
        _set(self, "bias", V.vector("Disturbance.bias", self.bias, 3))
        _set(self, "hs", V.real("Disturbance.hs", self.hs, nonneg=True, hi=1.0))
        _set(self, "tp", V.real("Disturbance.tp", self.tp, lo=0.2, hi=10.0))
        _set(self, "direction", V.real("Disturbance.direction", self.direction, lo=-MAX_HEADING, hi=MAX_HEADING))
        _set(self, "gamma", V.real("Disturbance.gamma", self.gamma, lo=1.0, hi=20.0))
        _set(self, "n_components", V.integer("Disturbance.n_components", self.n_components, 1, self.MAX_WAVE_COMPONENTS))
        _set(self, "wf_gain", V.real("Disturbance.wf_gain", self.wf_gain, nonneg=True, hi=1e3))
        _set(self, "drift_coeff", V.real("Disturbance.drift_coeff", self.drift_coeff, nonneg=True, hi=1e3))
        _set(self, "currents", V.flag("Disturbance.currents", self.currents))
        if self.currents and self.kind != "waves":
            raise ValueError(f"Disturbance.currents applies to kind 'waves' only (use kind 'gauss_markov' alone), "
                             f"got kind {self.kind!r}")

    def waves(self):
        """The `asv_envs.core.waves.Waves` of kind "waves" (no seed: drawn at each reset), else None."""
        if self.kind != "waves":
            return None
        return Waves(hs=self.hs, tp=self.tp, direction=self.direction, gamma=self.gamma,
                     n_components=self.n_components, wf_gain=self.wf_gain, drift_coeff=self.drift_coeff)

    @property
    def gauss_markov(self) -> bool:
        """True if the Gauss-Markov force (sigma, tau_c around bias) is on: that kind, or waves with currents."""
        return self.kind == "gauss_markov" or self.currents


@dataclasses.dataclass(frozen=True)
class Sensor:
    """Pose measurement: additive Gaussian noise and a measurement period.

    period: seconds between measurements (sample and hold), finite > 0; None means
    every control step. Noise stds are finite >= 0.
    """

    position_noise: float = 0.0  # [m] std
    heading_noise: float = 0.0  # [rad] std
    period: float | None = None  # [s]

    def __post_init__(self):
        _set(self, "position_noise", V.real("Sensor.position_noise", self.position_noise, nonneg=True))
        _set(self, "heading_noise", V.real("Sensor.heading_noise", self.heading_noise, nonneg=True))
        _set(self, "period", V.real("Sensor.period", self.period, positive=True, optional=True))


@dataclasses.dataclass(frozen=True)
class Mismatch:
    """Plant model mismatch: the plant's M and D are scaled; controllers keep nominal values."""

    mass_scale: float = 1.0
    damping_scale: float = 1.0

    def __post_init__(self):
        _set(self, "mass_scale", V.real("Mismatch.mass_scale", self.mass_scale, lo=1e-3, hi=1e3))
        _set(self, "damping_scale", V.real("Mismatch.damping_scale", self.damping_scale, lo=1e-3, hi=1e3))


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
    comm: object = None  # asv_envs.core.comm.Comm (or its dict); None: perfect, instantaneous exchange
    faults: tuple = ()  # scheduled fault events (JSON dicts, `asv_envs.task.faults`)

    def __post_init__(self):
        _set(self, "name", V.string("Scenario.name", self.name))
        for field, cls in _PARTS.items():
            V.instance(f"Scenario.{field}", getattr(self, field), cls)
        eta0 = V.array("Scenario.initial_eta", self.initial_eta, (None, 3), min_rows=1)
        if np.any(np.abs(eta0[:, :2]) > MAX_COORD) or np.any(np.abs(eta0[:, 2]) > MAX_HEADING):
            raise ValueError(f"Scenario.initial_eta must have positions within +-{MAX_COORD:g} m and headings within "
                             f"+-{MAX_HEADING:g} rad")
        n = eta0.shape[0]
        _set(self, "initial_eta", eta0)
        nu0 = np.zeros((n, 3)) if self.initial_nu is None else self.initial_nu
        _set(self, "initial_nu", V.array(f"Scenario.initial_nu (a row per vessel of initial_eta: {n})", nu0, (n, 3)))
        obst = self.obstacles
        if obst is None or (isinstance(obst, (list, tuple, np.ndarray)) and len(obst) == 0):
            obst = np.zeros((0, 3))
        _set(self, "obstacles", V.array("Scenario.obstacles", obst, (None, 3)))
        _set(self, "edges", self._edges(self.edges))
        _set(self, "leader", tuple(sorted(V.integers("Scenario.leader", self.leader))))
        _set(self, "u_s", V.real("Scenario.u_s", self.u_s, positive=True))
        _set(self, "duration", V.real("Scenario.duration", self.duration, positive=True))
        _set(self, "actuator_limits",
             V.vector("Scenario.actuator_limits", self.actuator_limits, 3, positive=True, optional=True))
        _set(self, "vessel", V.choice("Scenario.vessel", self.vessel, PRESETS, what="vessel preset"))
        _set(self, "path_gains", V.vector("Scenario.path_gains", self.path_gains, 2, positive=True))
        if self.formation.offsets.shape[0] != n:
            raise ValueError(f"Scenario {self.name!r}: formation has {self.formation.offsets.shape[0]} offsets for {n} vessels")
        for i, j in self.edges:
            if not (0 <= i < n and 0 <= j < n) or i == j:
                raise ValueError(f"Scenario {self.name!r}: invalid graph edge ({i}, {j}) for {n} vessels")
        if not self.leader or any(not 0 <= i < n for i in self.leader) or len(set(self.leader)) != len(self.leader):
            raise ValueError(
                f"Scenario {self.name!r}: leader must list at least one valid vessel index, each once, got {self.leader}"
            )
        if np.any(self.obstacles[:, 2] <= 0):
            raise ValueError(f"Scenario {self.name!r}: obstacle radii must be positive, got {self.obstacles[:, 2].tolist()}")
        from ..core.comm import as_comm
        from .faults import validate_faults

        _set(self, "comm", as_comm(self.comm))
        _set(self, "faults", tuple(validate_faults(self.faults, n, self.edges)))
        self._check_connected()
        self.check_pose_feasible(self.initial_eta)

    @staticmethod
    def _edges(edges) -> tuple:
        """Scenario.edges as a tuple of (i, j) Python int pairs."""
        out = []
        for k, e in enumerate(V.sequence("Scenario.edges", edges, "a sequence of (i, j) vessel index pairs")):
            pair = V.integers(f"Scenario.edges[{k}]", e)
            if len(pair) != 2:
                raise ValueError(f"Scenario.edges[{k}] must be an (i, j) pair of vessel indices, got {e!r}")
            out.append(pair)
        return tuple(out)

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
        (longer than R_bar_m) or start inside an obstacle, or if eta is not (n_vessels, 3)."""
        eta = np.asarray(eta, dtype=np.float64)
        if eta.shape != (self.n_vessels, 3):
            raise ValueError(f"Scenario {self.name!r}: initial poses must be ({self.n_vessels}, 3), one per vessel, "
                             f"got shape {eta.shape}")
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

    def to_dict(self) -> dict:
        """Every field as plain JSON types: nested dataclasses as dicts, arrays and tuples as lists."""
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, d) -> "Scenario":
        """The Scenario of `to_dict` output (e.g. after a JSON round trip); validated as usual.

        Nested parts may be dicts of their fields or instances; unknown keys are an error naming the key.
        """
        d = _fields_of(cls, d, "Scenario")
        for field, part in _PARTS.items():
            if isinstance(d.get(field), dict):
                d[field] = part(**_fields_of(part, d[field], f"Scenario.{field}"))
        return cls(**d)


_PARTS = {"path": Path, "formation": Formation, "radii": Radii, "disturbance": Disturbance, "sensor": Sensor,
          "mismatch": Mismatch}


def _plain(v):
    """v with dataclasses, arrays and tuples turned into dicts and lists (JSON types)."""
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    return v


def _fields_of(cls, d, name) -> dict:
    """A copy of the mapping d, checked to hold only fields of the dataclass cls."""
    if not isinstance(d, dict):
        raise TypeError(f"{name} must be a dict of {cls.__name__} fields, got {type(d).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    bad = sorted(set(d) - names, key=str)
    if bad:
        raise ValueError(f"{name} has no field(s) {bad}; fields: {sorted(names)}")
    return dict(d)

