"""Seeded irregular-wave disturbance: JONSWAP sea, first-order forces and slowly varying drift.

Scale. CyberShip II is a 1:70 model (L = 1.255 m, m = 23.8 kg). `hs` [m] and `tp` [s]
are *model-scale* values, as waves in the basin: Froude scaling gives full-scale
Hs = 70 hs and Tp = sqrt(70) tp, so hs = 0.05 m, tp = 1.0 s is Hs = 3.5 m, Tp = 8.4 s.
Deep water is assumed (k = omega^2 / g): MC-Lab's basin is 1.5 m deep, kh > 3 for tp < 1.4 s.

Sea state (Fossen 2021, Handbook of Marine Craft Hydrodynamics and Motion Control, 2nd ed.,
sec. 10.2; DNV-RP-C205 sec. 3.5.5):

    S_PM(w) = 5/16 hs^2 wp^4 w^-5 exp(-5/4 (wp/w)^4)                (modified Pierson-Moskowitz)
    S_J(w)  = (1 - 0.287 ln gamma) S_PM(w) gamma^exp(-(w - wp)^2 / (2 sigma^2 wp^2)),
              sigma = 0.07 (w <= wp), 0.09 (w > wp), wp = 2 pi / tp;  gamma = 1 is S_PM.

Realisation: a sum of M long-crested sinusoids with random phases (Fossen 2021 sec. 10.2.3),
on equal-energy bins of S over [0.5 wp, 4 wp]: component i sits at a random frequency inside
the i-th of M bins holding m0/M each (random frequencies: the record never repeats; the
realised cumulative spectrum is within 1/M of the target everywhere, and the peak is resolved
finely where the energy is), all amplitudes a = sqrt(2 m0 / M), m0 = hs^2/16 exactly (the
spectrum outside the band, ~1.5 % of m0 mostly above 4 wp, is folded in; 4 sqrt(m0) = hs).
Why a sum of sinusoids rather than the linear filter K_w s / (s^2 + 2 lambda w0 s + w0^2):
it reproduces the JONSWAP shape itself (the 2nd-order filter only matches the peak), its
spectrum is exactly known (checkable by Welch), it is a pure function of time and position
(no state to advance, independent of dt and of RK4 substeps, identical for every caller), and
evaluating it at each vessel's own position gives the right spatial correlation inside a
fleet and the encounter-frequency (Doppler) shift of a moving vessel for free.

Forces (body frame, x forward, y to the side psi turns towards, N about z, same handedness as
the earth frame of `eta`). First order: Froude-Krylov force of each wave component on an
equivalent box hull (L, B, draft T) -- the undisturbed incident pressure
p = rho g a e^{kz} cos(theta_i - k (x_b cos chi + y_b sin chi)) integrated over the box's wetted
sides, closed form below (diffraction and radiation neglected; a model-scale approximation,
order of magnitude right, scale it with `wf_gain`). For a 1.255 m box in hs = 0.05 m beam sea
the sway force is ~10 N rms at ~1 Hz; it moves the 34 kg (with added mass) hull only ~1 cm.

Mean and slowly varying drift: Newman's approximation on the same wave train,
F_d(t) = C_dr rho g |A(t)|^2 / 2 * (B |cos chi| + L |sin chi|) along the wave direction, with
A(t) = sum_i a_i exp(j theta_i) the complex envelope at the vessel; its mean is
C_dr rho g m0 (projected length) -- the mean drift on a reflecting wall per unit length is
rho g R^2 m0 for irregular waves (Faltinsen 1990, Sea Loads on Ships and Offshore Structures,
ch. 5) -- and it varies at the wave-group (difference) frequencies. This replaces a separate
Gauss-Markov slow process: it is stateless, seeded by the same phases, and proportional to
hs^2 by construction. C_dr (an effective R^2) is assumed, default 0.2. No mean yaw moment
(fore-aft symmetric box).

Parameters travel to numba as one float64 vector (`Waves.vector(seed)`): a header of
`N_HEADER` entries (indices below) followed by omega[M], k[M], amplitude[M], phase[M].
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit

G = 9.81  # [m/s^2]
RHO = 1025.0  # [kg/m^3] sea water (the basin is fresh water, 1000: a 2.5 % difference)

# header layout of the wave parameter vector
W_M = 0  # number of components
W_BETA = 1  # wave propagation direction in the earth frame [rad]
W_COSB = 2
W_SINB = 3
W_L = 4  # hull length [m]
W_B = 5  # hull beam [m]
W_T = 6  # hull draft [m]
W_RHOG = 7  # rho g [N/m^3]
W_GAIN = 8  # first-order force gain [-]
W_CDR = 9  # drift coefficient C_dr [-]
N_HEADER = 10

# CyberShip II main dimensions: L = 1.255 m, B = 0.29 m (Skjetne, Smogeli and Fossen 2004);
# draft of the box with the model's displacement: T = m / (rho L B) = 23.8 / (1025 * 1.255 * 0.29).
CS2_LENGTH = 1.255  # [m]
CS2_BEAM = 0.29  # [m]
CS2_DRAFT = 23.8 / (RHO * CS2_LENGTH * CS2_BEAM)  # [m] ~0.0638


def jonswap(omega, hs, tp, gamma=3.3):
    """JONSWAP spectrum (modified Pierson-Moskowitz for gamma = 1), DNV-RP-C205 eq. 3.5.5.

    Args:
        omega: (...) wave frequency [rad/s], > 0.
        hs: significant wave height [m]; tp: peak period [s]; gamma: peak enhancement [-].
    Returns:
        (...) S(omega) [m^2 s / rad].
    """
    w = np.asarray(omega, dtype=np.float64)
    wp = 2.0 * math.pi / tp
    s_pm = 5.0 / 16.0 * hs**2 * wp**4 * w**-5.0 * np.exp(-1.25 * (wp / w) ** 4)
    sigma = np.where(w <= wp, 0.07, 0.09)
    peak = gamma ** np.exp(-((w - wp) ** 2) / (2.0 * sigma**2 * wp**2))
    return (1.0 - 0.287 * math.log(gamma)) * s_pm * peak


def _num(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"Waves.{name} must be a finite number, got {v!r}")


@dataclasses.dataclass(frozen=True)
class Waves:
    """Long-crested JONSWAP sea at model scale (see the module docstring).

    Attributes:
        hs: significant wave height [m], model scale, >= 0 (0: no waves).
        tp: peak period [s], model scale, > 0.
        direction: direction the waves travel towards, earth frame, measured like psi [rad].
            In the body frame chi = direction - psi: 0 following sea, pi head sea.
        gamma: JONSWAP peak enhancement, >= 1 (1: modified Pierson-Moskowitz).
        seed: seed of the phases and frequencies (None: must be given to `vector`).
        n_components: number of sinusoids M.
        wf_gain: gain on the first-order (Froude-Krylov) force [-].
        drift_coeff: C_dr, effective reflection R^2 of the mean drift force [-].
        length, beam, draft: equivalent box hull [m] (CyberShip II).
    """

    hs: float = 0.0
    tp: float = 1.0
    direction: float = 0.0
    gamma: float = 3.3
    seed: int | None = None
    n_components: int = 100
    wf_gain: float = 1.0
    drift_coeff: float = 0.2
    length: float = CS2_LENGTH
    beam: float = CS2_BEAM
    draft: float = CS2_DRAFT

    def __post_init__(self):
        for name in ("hs", "tp", "direction", "gamma", "wf_gain", "drift_coeff", "length", "beam", "draft"):
            _num(name, getattr(self, name))
        if self.hs < 0:
            raise ValueError(f"Waves.hs must be >= 0, got {self.hs!r}")
        if self.tp <= 0:
            raise ValueError(f"Waves.tp must be > 0, got {self.tp!r}")
        if self.gamma < 1:
            raise ValueError(f"Waves.gamma must be >= 1, got {self.gamma!r}")
        if self.wf_gain < 0 or self.drift_coeff < 0:
            raise ValueError("Waves.wf_gain and Waves.drift_coeff must be >= 0")
        if min(self.length, self.beam, self.draft) <= 0:
            raise ValueError("Waves.length, Waves.beam and Waves.draft must be > 0")
        if isinstance(self.n_components, bool) or not isinstance(self.n_components, int) or self.n_components < 1:
            raise ValueError(f"Waves.n_components must be a positive int, got {self.n_components!r}")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, int)):
            raise TypeError(f"Waves.seed must be an int or None, got {self.seed!r}")

    @classmethod
    def from_dict(cls, d: dict) -> "Waves":
        """From {"kind": "waves", "hs": ..., "tp": ..., "direction": ..., "gamma"?, "seed"?, ...}."""
        if not isinstance(d, dict):
            raise TypeError(f"Waves.from_dict expects a dict, got {type(d).__name__}")
        d = dict(d)
        kind = d.pop("kind", "waves")
        if kind != "waves":
            raise ValueError(f"Waves.from_dict: kind must be 'waves', got {kind!r}")
        names = {f.name for f in dataclasses.fields(cls)}
        for k in d:
            if k not in names:
                raise ValueError(f"Waves.from_dict: unknown key {k!r}; known: {sorted(names)}")
        return cls(**d)

    def to_dict(self) -> dict:
        return {"kind": "waves", **dataclasses.asdict(self)}

    def components(self, seed: int | None = None):
        """The M sinusoids: (omega [rad/s], k [rad/m], amplitude [m], phase [rad]), each (M,)."""
        seed = self.seed if seed is None else seed
        if seed is None:
            raise ValueError("Waves: a seed is needed (Waves.seed or the seed argument)")
        rng = np.random.default_rng(seed)
        m = self.n_components
        wp = 2.0 * math.pi / self.tp
        grid = np.linspace(0.5 * wp, 4.0 * wp, 8001)
        s = jonswap(grid, 1.0, self.tp, self.gamma)
        cdf = np.concatenate([[0.0], np.cumsum(0.5 * (s[1:] + s[:-1]) * np.diff(grid))])
        cdf /= cdf[-1]
        # equal-energy bins: component i sits at a random quantile inside [i/M, (i+1)/M)
        omega = np.interp((np.arange(m) + rng.uniform(0.0, 1.0, m)) / m, cdf, grid)
        phase = rng.uniform(0.0, 2.0 * math.pi, m)
        amp = np.full(m, math.sqrt(2.0 * (self.hs**2 / 16.0) / m))  # sum a^2/2 = m0 = hs^2/16
        return omega, omega**2 / G, amp, phase

    def vector(self, seed: int | None = None) -> np.ndarray:
        """Flat float64 parameter vector for the kernels, length N_HEADER + 4 M."""
        omega, k, amp, phase = self.components(seed)
        head = np.zeros(N_HEADER)
        head[W_M] = self.n_components
        head[W_BETA] = self.direction
        head[W_COSB] = math.cos(self.direction)
        head[W_SINB] = math.sin(self.direction)
        head[W_L], head[W_B], head[W_T] = self.length, self.beam, self.draft
        head[W_RHOG] = RHO * G
        head[W_GAIN] = self.wf_gain
        head[W_CDR] = self.drift_coeff
        return np.concatenate([head, omega, k, amp, phase]).astype(np.float64)


@njit(cache=True, inline="always")
def _sinc(x):
    if abs(x) < 1e-8:
        return 1.0
    return math.sin(x) / x


@njit(cache=True, inline="always")
def _x_sin_moment(alpha, h):
    """int_{-h}^{h} x sin(alpha x) dx = 2 (sin(alpha h) / alpha^2 - h cos(alpha h) / alpha)."""
    if abs(alpha * h) < 1e-4:
        return 2.0 * alpha * h**3 / 3.0  # series, avoids cancellation
    return 2.0 * (math.sin(alpha * h) / alpha**2 - h * math.cos(alpha * h) / alpha)


@njit(cache=True, inline="always")
def fk_coefficients(k, chi, L, B, T):
    """Froude-Krylov force on a box per unit wave amplitude and per rho g.

    For the component zeta = a cos(theta) at the box centre, the force is
        X = -cx a rho g sin(theta),  Y = -cy a rho g sin(theta),  N = cn a rho g cos(theta),
    with D = (1 - e^{-kT}) / k (depth integral of e^{kz}), c = cos chi, s = sin chi:
        cx = 2 D B sinc(k s B/2) sin(k c L/2)
        cy = 2 D L sinc(k c L/2) sin(k s B/2)
        cn = 2 D [sin(k s B/2) I_L(k c) - sin(k c L/2) I_B(k s)],  I_h(alpha) = int x sin(alpha x) dx
    Long-wave check: X -> -rho g (L B T) d(zeta)/dx, the buoyancy of the sloping surface.
    Returns (cx [m^2], cy [m^2], cn [m^3]).
    """
    c = math.cos(chi)
    s = math.sin(chi)
    D = (1.0 - math.exp(-k * T)) / k
    sl = math.sin(0.5 * k * c * L)
    sb = math.sin(0.5 * k * s * B)
    cx = 2.0 * D * B * _sinc(0.5 * k * s * B) * sl
    cy = 2.0 * D * L * _sinc(0.5 * k * c * L) * sb
    cn = 2.0 * D * (sb * _x_sin_moment(k * c, 0.5 * L) - sl * _x_sin_moment(k * s, 0.5 * B))
    return cx, cy, cn


@njit(cache=True)
def wave_elevation(wp, t, x, y):
    """Surface elevation zeta [m] at earth position (x, y) [m] and time t [s]."""
    m = int(wp[W_M])
    cb = wp[W_COSB]
    sb = wp[W_SINB]
    z = 0.0
    for i in range(m):
        om = wp[N_HEADER + i]
        k = wp[N_HEADER + m + i]
        a = wp[N_HEADER + 2 * m + i]
        ph = wp[N_HEADER + 3 * m + i]
        z += a * math.cos(om * t - k * (x * cb + y * sb) + ph)
    return z


@njit(cache=True)
def wave_force_parts(wp, t, x, y, psi):
    """First-order and drift wave forces on one vessel, body frame.

    Args:
        wp: wave parameter vector (`Waves.vector`); t: time [s];
        x, y: vessel position, earth frame [m]; psi: heading [rad].
    Returns:
        (X1, Y1, N1, Xd, Yd, Nd): first-order [N, N, N m] and drift [N, N, N m] parts.
    """
    m = int(wp[W_M])
    cb = wp[W_COSB]
    sb = wp[W_SINB]
    L = wp[W_L]
    B = wp[W_B]
    T = wp[W_T]
    rg = wp[W_RHOG]
    chi = wp[W_BETA] - psi  # encounter angle, 0 following sea
    pos = x * cb + y * sb
    X1 = 0.0
    Y1 = 0.0
    N1 = 0.0
    ar = 0.0  # complex envelope A = sum a exp(j theta)
    ai = 0.0
    for i in range(m):
        om = wp[N_HEADER + i]
        k = wp[N_HEADER + m + i]
        a = wp[N_HEADER + 2 * m + i]
        th = om * t - k * pos + wp[N_HEADER + 3 * m + i]
        st = math.sin(th)
        ct = math.cos(th)
        cx, cy, cn = fk_coefficients(k, chi, L, B, T)
        X1 -= cx * a * st
        Y1 -= cy * a * st
        N1 += cn * a * ct
        ar += a * ct
        ai += a * st
    g = wp[W_GAIN] * rg
    cc = math.cos(chi)
    ss = math.sin(chi)
    fd = wp[W_CDR] * rg * 0.5 * (ar * ar + ai * ai) * (B * abs(cc) + L * abs(ss))  # Newman drift [N]
    return g * X1, g * Y1, g * N1, fd * cc, fd * ss, 0.0


@njit(cache=True)
def wave_force_at(wp, t, x, y, psi):
    """Total wave force (X, Y, N) [N, N, N m] on a vessel at (x, y) with heading psi, body frame."""
    X1, Y1, N1, Xd, Yd, Nd = wave_force_parts(wp, t, x, y, psi)
    return X1 + Xd, Y1 + Yd, N1 + Nd


@njit(cache=True)
def wave_force(wp, t, psi):
    """Total wave force (X, Y, N) on a vessel at the earth origin (a spatially uniform sea)."""
    return wave_force_at(wp, t, 0.0, 0.0, psi)


def wave_force_series(wp, t, x=0.0, y=0.0, psi=0.0, parts=False) -> np.ndarray:
    """Vectorised helper over times t (T,): (T, 3) total force, or (T, 6) parts if `parts`."""
    t = np.atleast_1d(np.asarray(t, dtype=np.float64))
    return _series(np.asarray(wp, dtype=np.float64), t, float(x), float(y), float(psi), bool(parts))


@njit(cache=True)
def _series(wp, t, x, y, psi, parts):
    out = np.empty((t.shape[0], 6 if parts else 3))
    for j in range(t.shape[0]):
        f = wave_force_parts(wp, t[j], x, y, psi)
        if parts:
            for c in range(6):
                out[j, c] = f[c]
        else:
            out[j, 0] = f[0] + f[3]
            out[j, 1] = f[1] + f[4]
            out[j, 2] = f[2] + f[5]
    return out


@njit(cache=True)
def elevation_series(wp, t, x, y):
    """zeta at times t (T,) at a fixed earth point -> (T,)."""
    out = np.empty(t.shape[0])
    for j in range(t.shape[0]):
        out[j] = wave_elevation(wp, t[j], x, y)
    return out
