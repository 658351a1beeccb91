"""Communication links: what a vessel receives from its neighbours and from the virtual leader.

A vessel *senses* its own pose (the sensor model, with noise); everything else it
knows arrives as packets over directed links j -> i:

* vessel j -> vessel i for every graph edge (i, j), both directions; the payload is
  P numbers the caller chooses (the simulator's, `asv_envs.core.state`: the pose sender j's
  law reads (x, y, psi) [m, m, rad], its observer's nu_hat and the latest lost pose fix it knows of);
* the virtual leader -> vessel i for every leader-informed vessel (a_i0 = 1); the
  leader is sender index N (an extra sender) and its payload is (theta, theta_dot, ...)
  (theta in component 0).

Model of one directed link, evaluated at the control instants t_k (every control_dt):

* **period** T [s]: every sender transmits at t = 0, T, 2T, ... (at the first control
  instant at or after each scheduled time; the packet is stamped with that instant).
* **delay**: a packet sent at t_s arrives at t_s + delay + J, J >= 0 the jitter:
  ``jitter_dist="uniform"``: J ~ U(0, jitter), mean jitter / 2;
  ``jitter_dist="exponential"``: J ~ Exp(mean = jitter). It is handed to the receiver at
  the first control instant at or after its arrival time.
* **loss**: each sent packet is lost independently with probability ``loss``; with
  ``burst`` set, a two-state Gilbert-Elliott chain per directed link decides instead
  (bad state = packet lost, good = delivered), advanced once per send:
  P(good -> bad) = p_gb = loss / (burst (1 - loss)), P(bad -> good) = p_bg = 1 / burst.
  Its stationary loss rate is p_gb / (p_gb + p_bg) = loss and the mean number of
  consecutive lost packets is 1 / p_bg = burst (Gilbert 1960; Elliott 1963).
* **range** [m]: a packet is lost when sender and receiver are farther apart than
  ``range`` at the send instant (true positions). The leader link has no range.
* **outages** (scheduled faults, `asv_envs.task.faults`): a packet is lost when its link
  is down at the send instant or at the delivery instant.
* **zero-order hold**: receiver i holds the freshest packet delivered from j (a packet
  older than the held one, overtaken under jitter, is discarded as stale) and its
  **age** = t - (send time of the held packet) [s].

``comm=None`` means perfect, instantaneous exchange (the simulator keeps its old path).

Kernel data: a `LinkState` namedtuple of batched arrays (B fleets, N vessels,
S = N + 1 senders, C in-flight slots per directed link); `comm_step` updates fleet b
in place at one control instant and reads 2 pre-drawn uniforms per directed link.
"""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np
from numba import njit

from .. import _validate as V

COMM_EPS = 1e-7  # [s] tolerance when comparing a control instant with a scheduled time

# columns of the per-fleet parameter vector LinkState.params[b]
P_PERIOD, P_DELAY, P_JITTER, P_JITTER_EXP, P_LOSS, P_GE, P_GB, P_BG, P_RANGE, P_LEADER = range(10)
COMM_LEN = 10

JITTER_DISTS = ("uniform", "exponential")
EXP_JITTER_QUANTILE = math.log(1e6)  # slots are sized for the 1 - 1e-6 quantile of Exp jitter
MAX_IN_FLIGHT = 1024  # in-flight slots per directed link at most (`Comm.capacity`): B x N x N x 1024 packets


@dataclasses.dataclass(frozen=True)
class Comm:
    """Model of every communication link of a fleet (see the module docstring).

    Args:
        period: transmission period of every sender [s], > 0.
        delay: fixed transport delay [s], >= 0.
        jitter: random extra delay [s], >= 0: the width of U(0, jitter) or the mean of Exp.
        jitter_dist: "uniform" or "exponential".
        loss: packet loss probability in [0, 1) (the stationary rate under `burst`).
        burst: None (independent losses) or the mean number of consecutive lost packets
            of the Gilbert-Elliott chain, >= 1 and >= loss / (1 - loss).
        range: None (unlimited) or the maximum sender-receiver distance [m], > 0.
        leader: True: the leader link (theta) obeys this model too (without range);
            False: vessels with a_i0 = 1 receive theta perfectly and instantly.
    """

    period: float = 0.1  # [s]
    delay: float = 0.0  # [s]
    jitter: float = 0.0  # [s]
    jitter_dist: str = "uniform"
    loss: float = 0.0
    burst: float | None = None  # [packets]
    range: float | None = None  # [m]
    leader: bool = True

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("period", V.real("Comm.period", self.period))
        set_("delay", V.real("Comm.delay", self.delay))
        set_("jitter", V.real("Comm.jitter", self.jitter))
        set_("loss", V.real("Comm.loss", self.loss))
        set_("burst", V.real("Comm.burst", self.burst, optional=True))
        set_("range", V.real("Comm.range", self.range, optional=True))
        if not self.period > 0:
            raise ValueError(f"Comm.period must be > 0 s, got {self.period}")
        if self.delay < 0 or self.jitter < 0:
            raise ValueError(f"Comm.delay and Comm.jitter must be >= 0 s, got {self.delay}, {self.jitter}")
        if not isinstance(self.jitter_dist, str) or self.jitter_dist not in JITTER_DISTS:
            raise ValueError(f"Comm.jitter_dist must be one of {JITTER_DISTS}, got {self.jitter_dist!r}")
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"Comm.loss must be in [0, 1), got {self.loss}")
        if self.burst is not None:
            if self.burst < 1.0:
                raise ValueError(f"Comm.burst (mean lost-burst length) must be >= 1 packet, got {self.burst}")
            if self.loss / (1.0 - self.loss) > self.burst * (1 + 1e-12):
                raise ValueError(
                    f"Comm.burst = {self.burst} is too short for Comm.loss = {self.loss}: a Gilbert-Elliott chain "
                    f"needs burst >= loss / (1 - loss) = {self.loss / (1 - self.loss):.4g}")
        if self.range is not None and not self.range > 0:
            raise ValueError(f"Comm.range must be > 0 m or None, got {self.range}")
        if not isinstance(self.leader, (bool, np.bool_)):
            raise TypeError(f"Comm.leader must be a bool, got {self.leader!r}")
        set_("leader", bool(self.leader))
        if not self.max_delay / self.period < MAX_IN_FLIGHT - 1:
            raise ValueError(f"Comm: a delay of up to {self.max_delay:g} s at a period of {self.period:g} s keeps "
                             f"{self.max_delay / self.period:.3g} packets in flight per link; at most {MAX_IN_FLIGHT - 2} "
                             "fit (a longer period or a shorter delay)")

    @property
    def transitions(self) -> tuple:
        """Gilbert-Elliott (p_gb, p_bg) per send; (loss, 1 - loss) for independent losses."""
        if self.burst is None:
            return self.loss, 1.0 - self.loss
        p_bg = 1.0 / self.burst
        return min(1.0, self.loss / (1.0 - self.loss) * p_bg), p_bg

    @property
    def max_delay(self) -> float:
        """Largest delay a slot buffer is sized for [s] (exponential jitter: its 1 - 1e-6 quantile)."""
        j = self.jitter * (EXP_JITTER_QUANTILE if self.jitter_dist == "exponential" else 1.0)
        return self.delay + j

    @property
    def capacity(self) -> int:
        """In-flight slots per directed link: packets sent within max_delay, plus margin."""
        return int(math.floor(self.max_delay / self.period)) + 2

    def vector(self) -> np.ndarray:
        """(COMM_LEN,) float parameters for the kernel (columns P_*)."""
        p_gb, p_bg = self.transitions
        return np.array([self.period, self.delay, self.jitter, float(self.jitter_dist == "exponential"), self.loss,
                         float(self.burst is not None), p_gb, p_bg,
                         np.inf if self.range is None else self.range, float(self.leader)])

    def to_dict(self) -> dict:
        """Plain JSON-able dict; Comm.from_dict(c.to_dict()) == c."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d) -> "Comm":
        """Build from a dict; unknown keys are a ValueError naming them."""
        if not isinstance(d, dict):
            raise TypeError(f"comm must be a dict, a Comm or None, got {type(d).__name__}")
        names = [f.name for f in dataclasses.fields(cls)]
        bad = sorted(set(d) - set(names), key=str)
        if bad:
            raise ValueError(f"unknown comm key(s) {bad}; known: {names}")
        return cls(**d)


def as_comm(comm) -> Comm | None:
    """The `comm` keyword: None, a dict or a Comm -> None or a validated Comm."""
    if comm is None or isinstance(comm, Comm):
        return comm
    return Comm.from_dict(comm)


# ----------------------------------------------------------------------------- state

LinkState = collections.namedtuple(
    "LinkState",
    ["params", "topo", "held", "predicted", "stamp", "age", "next_send", "ge_bad",
     "slot_on", "slot_arrive", "slot_stamp", "slot_payload", "sent", "delivered"],
)
LinkState.__doc__ = """Per-fleet link state, batched over B fleets (receiver i, sender j; S = N + 1, j = N the leader).

params (B, COMM_LEN) float: Comm.vector() of each fleet.
topo (B, N, S) bool: directed link j -> i exists (graph edge, or a_i0 = 1 for j = N).
held (B, N, S, P) float: payload of the held (freshest delivered) packet (P = `width`).
predicted (B, N, S, P) float: the held payload carried forward to now by the law's link prediction
    (`asv_envs.control.law.predict_packets`), kept only when the law has one; the law reads it then,
    else `held` (`asv_envs.control.law.law_packets`).
stamp (B, N, S) float: send time of the held packet [s].
age (B, N, S) float: t - stamp at the last comm_step [s].
next_send (B, S) float: next scheduled send time of each sender [s].
ge_bad (B, N, S) bool: Gilbert-Elliott state of each directed link (True = bad).
slot_on (B, N, S, C) bool; slot_arrive, slot_stamp (B, N, S, C) float [s]; slot_payload (B, N, S, C, P):
    packets in flight.
sent, delivered (B, N, S) int64: packets sent on / delivered over each directed link (delivered
    includes stale packets that were discarded on arrival).
"""


def alloc_links(n_fleets: int, n_vessels: int, capacity: int, width: int = 3) -> LinkState:
    """Zeroed LinkState for B fleets of N vessels with C in-flight slots per link.

    Args:
        n_fleets: B. n_vessels: N. capacity: C, at least max(c.capacity for each fleet's Comm).
        width: P, numbers per packet (3: a pose; the simulator sends `PACKET_LEN` = 7: pose, the observer's
            nu_hat and the latest lost fix it knows of, `asv_envs.core.state`).
    Returns:
        LinkState (fields as documented there; S = N + 1).
    """
    B, N, S, C = int(n_fleets), int(n_vessels), int(n_vessels) + 1, int(capacity)
    if B < 1 or N < 1 or C < 1:
        raise ValueError(f"alloc_links needs n_fleets, n_vessels, capacity >= 1, got {B}, {N}, {C}")
    f = np.float64
    return LinkState(
        params=np.zeros((B, COMM_LEN), f), topo=np.zeros((B, N, S), np.bool_),
        held=np.zeros((B, N, S, int(width)), f), predicted=np.zeros((B, N, S, int(width)), f),
        stamp=np.zeros((B, N, S), f), age=np.zeros((B, N, S), f),
        next_send=np.zeros((B, S), f), ge_bad=np.zeros((B, N, S), np.bool_),
        slot_on=np.zeros((B, N, S, C), np.bool_), slot_arrive=np.zeros((B, N, S, C), f),
        slot_stamp=np.zeros((B, N, S, C), f), slot_payload=np.zeros((B, N, S, C, int(width)), f),
        sent=np.zeros((B, N, S), np.int64), delivered=np.zeros((B, N, S), np.int64),
    )


def reset_links(links: LinkState, b: int, comm: Comm, adj, a0, payload0, rng: np.random.Generator, t0: float = 0.0):
    """Start fleet b's links at time t0: every receiver holds payload0 stamped t0 (a handshake).

    Args:
        links: LinkState from alloc_links (capacity >= comm.capacity).
        b: fleet index. comm: the fleet's Comm (not None).
        adj: (N, N) adjacency a_ij (non-zero = edge). a0: (N,) leader weights a_i0.
        payload0: (S, P) initial payload of each sender (measured poses, ...; row N the leader's).
        rng: draws the stationary initial Gilbert-Elliott state of each link.
        t0: start time [s]; the first send is at t0.
    """
    if not isinstance(comm, Comm):
        raise TypeError(f"reset_links needs a Comm, got {type(comm).__name__}")
    N = links.topo.shape[1]
    if comm.capacity > links.slot_on.shape[3]:
        raise ValueError(f"LinkState capacity {links.slot_on.shape[3]} < Comm.capacity {comm.capacity}")
    adj, a0, payload0 = np.asarray(adj), np.asarray(a0), np.asarray(payload0, dtype=np.float64)
    if adj.shape != (N, N) or a0.shape != (N,) or payload0.shape != (N + 1, links.held.shape[3]):
        raise ValueError(f"reset_links: adj (N, N), a0 (N,), payload0 (N + 1, P) with N = {N}; "
                         f"got {adj.shape}, {a0.shape}, {payload0.shape}")
    links.params[b] = comm.vector()
    topo = np.zeros((N, N + 1), dtype=bool)
    topo[:, :N] = adj != 0
    np.fill_diagonal(topo[:, :N], False)
    topo[:, N] = a0 != 0
    links.topo[b] = topo
    links.held[b] = payload0[None, :, :]
    links.predicted[b] = payload0[None, :, :]
    links.stamp[b] = t0
    links.age[b] = 0.0
    links.next_send[b] = t0
    loss = comm.loss if comm.burst is not None else 0.0  # stationary start; unused for independent loss
    links.ge_bad[b] = rng.random((N, N + 1)) < loss
    links.slot_on[b] = False
    links.sent[b] = 0
    links.delivered[b] = 0


# ----------------------------------------------------------------------------- kernel


@njit(cache=True)
def comm_step(b, links, t, payload, pos, link_up, leader_up, u):
    """Advance fleet b's links to control instant t: send what is due, deliver what arrived, age.

    Order: (1) every sender whose next_send <= t sends `payload[j]` on each of its
    directed links (loss decided now: Gilbert-Elliott / independent draw, range,
    link_up); (2) every in-flight packet with arrival <= t is delivered if its link is
    up now, and held when fresher than the held one; (3) age = t - stamp.

    Args:
        b: fleet index into `links`.
        links: LinkState (batched), updated in place for fleet b.
        t: current control instant [s].
        payload: (S, P) what each sender sends now (S = N + 1; row N the leader's theta, ...).
        pos: (N, >=2) true positions x, y [m] for the range check.
        link_up: (N, N) bool, link between vessels i and j up (faults; lost vessels down).
        leader_up: bool, the virtual leader's link up.
        u: (N, S, 2) uniforms in [0, 1): u[i, j, 0] decides loss, u[i, j, 1] the jitter of
            the packet j -> i sent now; read only for links that send at this instant.
    """
    p = links.params[b]
    period, delay, jit = p[P_PERIOD], p[P_DELAY], p[P_JITTER]
    jit_exp, loss, ge, p_gb, p_bg, rng_max = p[P_JITTER_EXP] != 0.0, p[P_LOSS], p[P_GE] != 0.0, p[P_GB], p[P_BG], p[P_RANGE]
    leader_modelled = p[P_LEADER] != 0.0
    N = links.topo.shape[1]
    S = N + 1
    C = links.slot_on.shape[3]
    P = links.held.shape[3]
    for j in range(S):
        if links.next_send[b, j] > t + COMM_EPS:
            continue
        # next scheduled send strictly after t (catches up when period < control_dt)
        ns = links.next_send[b, j] + period
        while ns <= t + COMM_EPS:
            ns += period
        links.next_send[b, j] = ns
        for i in range(N):
            if not links.topo[b, i, j]:
                continue
            links.sent[b, i, j] += 1
            if j == N and not leader_modelled:  # perfect leader link
                up = leader_up
                if up:
                    links.delivered[b, i, j] += 1
                    for d in range(P):
                        links.held[b, i, j, d] = payload[j, d]
                    links.stamp[b, i, j] = t
                continue
            # channel: Gilbert-Elliott chain advanced once per send, or an independent draw
            if ge:
                if links.ge_bad[b, i, j]:
                    if u[i, j, 0] < p_bg:
                        links.ge_bad[b, i, j] = False
                elif u[i, j, 0] < p_gb:
                    links.ge_bad[b, i, j] = True
                lost = links.ge_bad[b, i, j]
            else:
                lost = u[i, j, 0] < loss
            if j == N:
                lost = lost or not leader_up
            else:
                lost = lost or not link_up[i, j]
                if not lost and rng_max < np.inf:
                    dx = pos[i, 0] - pos[j, 0]
                    dy = pos[i, 1] - pos[j, 1]
                    lost = math.sqrt(dx * dx + dy * dy) > rng_max
            if lost:
                continue
            if jit_exp:
                extra = -jit * math.log(1.0 - u[i, j, 1])  # Exp(mean jit)
            else:
                extra = jit * u[i, j, 1]  # U(0, jit)
            for c in range(C):
                if not links.slot_on[b, i, j, c]:
                    links.slot_on[b, i, j, c] = True
                    links.slot_arrive[b, i, j, c] = t + delay + extra
                    links.slot_stamp[b, i, j, c] = t
                    for d in range(P):
                        links.slot_payload[b, i, j, c, d] = payload[j, d]
                    break
            # no free slot: the packet is dropped (capacity is sized so this needs > 1e-6 tail jitter)
    for i in range(N):
        for j in range(S):
            if links.topo[b, i, j]:
                up = leader_up if j == N else link_up[i, j]
                for c in range(C):
                    if links.slot_on[b, i, j, c] and links.slot_arrive[b, i, j, c] <= t + COMM_EPS:
                        links.slot_on[b, i, j, c] = False
                        if not up:
                            continue  # lost in flight: the link went down
                        links.delivered[b, i, j] += 1
                        if links.slot_stamp[b, i, j, c] >= links.stamp[b, i, j]:
                            links.stamp[b, i, j] = links.slot_stamp[b, i, j, c]
                            for d in range(P):
                                links.held[b, i, j, d] = links.slot_payload[b, i, j, c, d]
            links.age[b, i, j] = t - links.stamp[b, i, j]


def uniforms_per_call(n_vessels: int) -> tuple:
    """Shape of the `u` array one comm_step call reads for one fleet: (N, N + 1, 2)."""
    return (int(n_vessels), int(n_vessels) + 1, 2)


def delivered_ratio(links: LinkState, b: int | None = None) -> dict:
    """Delivery statistics for `info`: per directed link and in total.

    Args:
        links: LinkState. b: one fleet, or None for all fleets.
    Returns:
        dict with "sent", "delivered" ((N, S) or (B, N, S) int arrays), "ratio" (same shape,
        delivered / sent, NaN where nothing was sent), "total" (float, over every link; NaN
        when nothing was sent), "leader" (float, over the leader links only).
    """
    sl = slice(None) if b is None else b
    sent, dlv = links.sent[sl].copy(), links.delivered[sl].copy()
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(sent > 0, dlv / np.maximum(sent, 1), np.nan)
    ts, td = sent.sum(), dlv.sum()
    ls, ld = sent[..., -1].sum(), dlv[..., -1].sum()
    return {"sent": sent, "delivered": dlv, "ratio": ratio,
            "total": float(td / ts) if ts else float("nan"), "leader": float(ld / ls) if ls else float("nan")}
