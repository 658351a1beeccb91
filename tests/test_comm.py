"""Communication links (asv_envs.core.comm): config validation, an independent pure-Python
reference of the link model run on the same uniforms, and the model's statistics
(loss rate, Gilbert-Elliott burst length, delay and jitter, range, outages, hold)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from asv_envs.core.comm import (
    P_BG,
    P_GB,
    Comm,
    alloc_links,
    as_comm,
    comm_step,
    delivered_ratio,
    reset_links,
    uniforms_per_call,
)

EPS = 1e-7


# ----------------------------------------------------------------------------- config


def test_comm_round_trip_and_dict():
    c = Comm.from_dict({"period": 0.1, "delay": 0.2, "loss": 0.3, "burst": 4.0, "range": 30.0})
    assert (c.period, c.delay, c.loss, c.burst, c.range) == (0.1, 0.2, 0.3, 4.0, 30.0)
    d = json.loads(json.dumps(c.to_dict()))
    assert Comm.from_dict(d) == c
    assert as_comm(None) is None and as_comm(c) is c and as_comm(d) == c
    # numpy scalars are accepted and stored as Python floats
    c2 = Comm(period=np.float32(0.5), delay=np.int64(1), loss=np.float64(0.25))
    assert type(c2.period) is float and c2.delay == 1.0 and c2.loss == 0.25


@pytest.mark.parametrize("kw, exc, word", [
    ({"period": 0.0}, ValueError, "period"),
    ({"period": -1.0}, ValueError, "period"),
    ({"period": float("nan")}, ValueError, "period"),
    ({"delay": -0.1}, ValueError, "delay"),
    ({"delay": float("inf")}, ValueError, "delay"),
    ({"jitter": -1.0}, ValueError, "jitter"),
    ({"jitter_dist": "gauss"}, ValueError, "jitter_dist"),
    ({"loss": 1.0}, ValueError, "loss"),
    ({"loss": -0.1}, ValueError, "loss"),
    ({"loss": True}, TypeError, "loss"),
    ({"period": True}, TypeError, "period"),
    ({"delay": "0.1"}, TypeError, "delay"),
    ({"burst": 0.5}, ValueError, "burst"),
    ({"loss": 0.8, "burst": 2.0}, ValueError, "burst"),  # needs burst >= 0.8 / 0.2 = 4
    ({"burst": np.bool_(True)}, TypeError, "burst"),
    ({"range": 0.0}, ValueError, "range"),
    ({"range": -3.0}, ValueError, "range"),
    ({"leader": 1}, TypeError, "leader"),
])
def test_comm_rejects_bad_fields(kw, exc, word):
    with pytest.raises(exc, match=word):
        Comm(**kw)


def test_comm_unknown_key_and_type():
    with pytest.raises(ValueError, match="delya"):
        Comm.from_dict({"delya": 0.1})
    with pytest.raises(TypeError, match="comm"):
        as_comm(0.1)


def test_ge_transitions_from_loss_and_burst():
    c = Comm(loss=0.3, burst=4.0)
    p_gb, p_bg = c.transitions
    assert p_bg == pytest.approx(0.25)
    assert p_gb / (p_gb + p_bg) == pytest.approx(0.3)  # stationary loss rate
    # the boundary case burst = loss / (1 - loss) is allowed and makes p_gb = 1
    assert Comm(loss=0.8, burst=4.0).transitions[0] == pytest.approx(1.0)


# ----------------------------------------------------------------------------- reference model


class RefFleet:
    """Pure-Python link model written from the module docstring (lists of packets, a send counter)."""

    def __init__(self, comm, adj, a0, payload0, bad0, t0=0.0):
        self.c = comm
        self.N = len(a0)
        self.links = {}
        for i in range(self.N):
            for j in range(self.N + 1):
                on = (j < self.N and adj[i][j] != 0 and i != j) or (j == self.N and a0[i] != 0)
                if on:
                    self.links[i, j] = dict(held=np.array(payload0[j], float), stamp=t0, bad=bool(bad0[i, j]),
                                            flight=[], sent=0, delivered=0)
        self.count = [0] * (self.N + 1)  # sends done per sender
        self.t0 = t0
        if comm.burst is None:
            self.p_gb = self.p_bg = None
        else:  # p_bg = 1 / mean burst; stationary p_gb / (p_gb + p_bg) = loss
            self.p_bg = 1.0 / comm.burst
            self.p_gb = comm.loss * self.p_bg / (1.0 - comm.loss)

    def step(self, t, payload, pos, link_up, leader_up, u):
        c, N = self.c, self.N
        for j in range(N + 1):
            if self.t0 + self.count[j] * c.period > t + EPS:
                continue
            while self.t0 + self.count[j] * c.period <= t + EPS:
                self.count[j] += 1
            for (i, jj), L in self.links.items():
                if jj != j:
                    continue
                L["sent"] += 1
                if j == N and not c.leader:
                    if leader_up:
                        L["delivered"] += 1
                        L["held"], L["stamp"] = np.array(payload[j], float), t
                    continue
                if self.p_gb is None:
                    lost = u[i, j, 0] < c.loss
                else:
                    L["bad"] = (u[i, j, 0] >= self.p_bg) if L["bad"] else (u[i, j, 0] < self.p_gb)
                    lost = L["bad"]
                up = leader_up if j == N else link_up[i, j]
                if j < N and c.range is not None and math.dist(pos[i][:2], pos[j][:2]) > c.range:
                    lost = True
                if lost or not up:
                    continue
                if c.jitter_dist == "uniform":
                    J = c.jitter * u[i, j, 1]
                else:
                    J = -c.jitter * math.log(1.0 - u[i, j, 1])
                L["flight"].append((t + c.delay + J, t, np.array(payload[j], float)))
        for (i, j), L in self.links.items():
            up = leader_up if j == N else link_up[i, j]
            keep = []
            for arrive, stamp, pl in L["flight"]:
                if arrive > t + EPS:
                    keep.append((arrive, stamp, pl))
                elif up:
                    L["delivered"] += 1
                    if stamp >= L["stamp"]:
                        L["held"], L["stamp"] = pl, stamp
            L["flight"] = keep


def _run_pair(comm, adj, a0, steps, dt, seed, outage_every=None, walk=0.0, pos0=None):
    """Kernel and reference side by side on the same uniforms; asserts equality at every step."""
    rng = np.random.default_rng(seed)
    N = len(a0)
    links = alloc_links(1, N, comm.capacity)
    payload0 = rng.normal(size=(N + 1, 3))
    reset_links(links, 0, comm, adj, a0, payload0, np.random.default_rng(seed + 1))
    ref = RefFleet(comm, adj, a0, payload0, links.ge_bad[0].copy())
    pos = rng.uniform(-3, 3, size=(N, 2)) if pos0 is None else np.array(pos0, float)
    link_up, leader_up = np.ones((N, N), bool), True
    for k in range(steps):
        t = k * dt
        payload = rng.normal(size=(N + 1, 3))
        pos = pos + walk * rng.normal(size=pos.shape)
        if outage_every and k % outage_every == 0:
            link_up = rng.random((N, N)) < 0.7
            link_up = link_up & link_up.T
            leader_up = bool(rng.random() < 0.7)
        u = rng.random(uniforms_per_call(N))
        comm_step(0, links, t, payload, pos, link_up, leader_up, u)
        ref.step(t, payload, pos, link_up, leader_up, u)
        for (i, j), L in ref.links.items():
            assert links.stamp[0, i, j] == L["stamp"], (k, i, j)
            np.testing.assert_array_equal(links.held[0, i, j], L["held"])
            assert links.age[0, i, j] == pytest.approx(t - L["stamp"], abs=1e-12)
            assert links.sent[0, i, j] == L["sent"] and links.delivered[0, i, j] == L["delivered"], (k, i, j)
            assert links.ge_bad[0, i, j] == L["bad"]
            assert links.slot_on[0, i, j].sum() == len(L["flight"])  # no slot overflow
    return links, ref


ADJ5 = np.array([[0, 1, 1, 0, 0], [1, 0, 0, 1, 0], [1, 0, 0, 1, 1], [0, 1, 1, 0, 0], [0, 0, 1, 0, 0]])
A05 = np.array([1, 0, 1, 0, 0])


@pytest.mark.parametrize("comm", [
    Comm(period=0.03, delay=0.05, jitter=0.08, loss=0.3, burst=2.0, range=4.0),
    Comm(period=0.02, delay=0.0, jitter=0.1, jitter_dist="exponential", loss=0.2, range=5.0),
    Comm(period=0.05, delay=0.1, loss=0.5, burst=3.0, leader=False),
    Comm(period=0.004, delay=0.02),  # period shorter than control_dt: one send per instant
])
def test_kernel_matches_reference(comm):
    links, ref = _run_pair(comm, ADJ5, A05, steps=1500, dt=0.01, seed=3, outage_every=37, walk=0.05)
    assert 0 < links.delivered[0].sum() < links.sent[0].sum()  # some delivered, some lost (outages at least)


def test_reference_check_catches_a_planted_bug():
    """The equality above is sensitive: a wrong p_bg in the kernel's parameters breaks it."""
    comm = Comm(period=0.03, delay=0.05, loss=0.3, burst=2.0)
    with pytest.raises(AssertionError):
        rng = np.random.default_rng(0)
        links = alloc_links(1, 5, comm.capacity)
        p0 = np.zeros((6, 3))
        reset_links(links, 0, comm, ADJ5, A05, p0, rng)
        links.params[0, P_BG] = 1.0 / (comm.burst + 1.0)  # planted: mean burst + 1
        ref = RefFleet(comm, ADJ5, A05, p0, links.ge_bad[0].copy())
        pos, up = np.zeros((5, 2)), np.ones((5, 5), bool)
        for k in range(500):
            u = rng.random((5, 6, 2))
            comm_step(0, links, k * 0.01, p0, pos, up, True, u)
            ref.step(k * 0.01, p0, pos, up, True, u)
        np.testing.assert_array_equal(links.delivered[0], [[ref.links[i, j]["delivered"] if (i, j) in ref.links else 0
                                                            for j in range(6)] for i in range(5)])


# ----------------------------------------------------------------------------- statistics

COMPLETE8 = np.ones((8, 8)) - np.eye(8)
A08 = np.zeros(8)
A08[[0, 3]] = 1


def _loss_sequences(comm, steps, seed, dt=None):
    """Run a complete 8-vessel graph with period = control_dt, delay 0: every call sends and
    delivers at once. Returns the (steps, L) bool array 'lost' over the L directed links."""
    dt = comm.period if dt is None else dt
    rng = np.random.default_rng(seed)
    links = alloc_links(1, 8, comm.capacity)
    reset_links(links, 0, comm, COMPLETE8, A08, np.zeros((9, 3)), rng)
    topo = links.topo[0]
    pos, up = np.zeros((8, 2)), np.ones((8, 8), bool)
    prev = links.delivered[0][topo].copy()
    lost = np.empty((steps, topo.sum()), bool)
    U = rng.random((steps, 8, 9, 2))
    for k in range(steps):
        comm_step(0, links, k * dt, np.zeros((9, 3)), pos, up, True, U[k])
        cur = links.delivered[0][topo]
        lost[k] = cur == prev
        prev = cur.copy()
    assert np.all(links.sent[0][topo] == steps)
    return lost, links


def test_independent_loss_rate_binomial():
    comm = Comm(period=0.01, loss=0.3)
    lost, links = _loss_sequences(comm, 1600, seed=1)  # 1600 x 64 = 102400 sends
    n = lost.size
    sd = math.sqrt(0.3 * 0.7 / n)
    assert abs(lost.mean() - 0.3) < 4.5 * sd
    st = delivered_ratio(links, 0)
    assert st["total"] == pytest.approx(1.0 - lost.mean())
    assert st["sent"].sum() == n and st["delivered"].sum() == n - lost.sum()
    assert np.isnan(st["ratio"][0, 0])  # no self link
    # independent losses: mean burst length 1 / (1 - loss)
    assert _mean_burst(lost)[0] == pytest.approx(1 / 0.7, rel=0.03)


def _mean_burst(lost):
    """Mean length of runs of consecutive losses, per link column, pooled."""
    total, runs = 0, 0
    for col in lost.T:
        x = np.concatenate([[False], col, [False]]).astype(np.int8)
        d = np.diff(x)
        starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        total += (ends - starts).sum()
        runs += len(starts)
    return total / runs, runs


def _ge_ok(lost, loss, burst):
    """Stationary loss rate and mean burst length within 5 sigma of a GE chain's."""
    p_bg = 1 / burst
    p_gb = loss * p_bg / (1 - loss)
    lam = 1 - p_gb - p_bg  # chain's second eigenvalue: variance inflation (1 + lam) / (1 - lam)
    n = lost.size
    sd_rate = math.sqrt(loss * (1 - loss) / n * (1 + lam) / (1 - lam))
    mean_b, runs = _mean_burst(lost)
    sd_b = math.sqrt(1 - p_bg) / p_bg / math.sqrt(runs)  # geometric run lengths
    return abs(lost.mean() - loss) < 5 * sd_rate and abs(mean_b - burst) < 5 * sd_b


def test_gilbert_elliott_rate_and_burst():
    comm = Comm(period=0.01, loss=0.3, burst=4.0)
    lost, _ = _loss_sequences(comm, 1600, seed=2)
    assert _ge_ok(lost, 0.3, 4.0)
    mean_b, runs = _mean_burst(lost)
    assert runs > 5000
    # independent losses at the same rate would have mean burst 1.43, far from 4
    assert not _ge_ok(lost, 0.3, 1 / 0.7)


@pytest.mark.parametrize("plant", ["p_bg", "p_gb"])
def test_gilbert_elliott_check_fails_on_planted_bug(plant, monkeypatch):
    """A wrong transition probability (mean burst + 1, or p_gb of the bad state) is detected."""
    comm = Comm(period=0.01, loss=0.3, burst=4.0)
    p_gb, p_bg = comm.transitions
    vec = comm.vector()
    if plant == "p_bg":
        vec[P_BG] = 1 / 5.0  # bursts of mean 5
    else:
        vec[P_GB] = p_gb * 1.3  # stationary rate 0.36
    monkeypatch.setattr(Comm, "vector", lambda self: vec.copy())
    lost, _ = _loss_sequences(comm, 1600, seed=2)
    assert not _ge_ok(lost, 0.3, 4.0)


def _ages_at_delivery(comm, steps, dt, seed):
    """Age of each newly held packet right after it is delivered, over a complete 8-vessel graph."""
    rng = np.random.default_rng(seed)
    links = alloc_links(1, 8, comm.capacity)
    reset_links(links, 0, comm, COMPLETE8, A08, np.zeros((9, 3)), rng)
    pos, up = np.zeros((8, 2)), np.ones((8, 8), bool)
    ages = []
    prev = links.stamp[0].copy()
    for k in range(1, steps):
        t = k * dt
        comm_step(0, links, t, np.zeros((9, 3)), pos, up, True, rng.random((8, 9, 2)))
        new = (links.stamp[0] != prev) & links.topo[0]
        ages.extend(links.age[0][new])
        prev = links.stamp[0].copy()
    return np.array(ages)


def test_fixed_delay_age_equals_delay():
    comm = Comm(period=0.1, delay=0.2)
    ages = _ages_at_delivery(comm, 2000, 0.01, seed=0)
    assert len(ages) > 500
    np.testing.assert_allclose(ages, 0.2, atol=1e-9)


@pytest.mark.parametrize("dist, mean, sd", [("uniform", 0.2 + 0.15 / 2, 0.15 / math.sqrt(12)),
                                            ("exponential", 0.2 + 0.1, 0.1)])
def test_jitter_distribution(dist, mean, sd):
    """Age at delivery = delay + J rounded up to the control grid (dt = 1 ms): mean and spread.
    Period 1 s >> jitter, so (but with probability < 1e-8) no packet is overtaken."""
    comm = Comm(period=1.0, delay=0.2, jitter=0.1 if dist == "exponential" else 0.15, jitter_dist=dist)
    dt = 0.001
    ages = _ages_at_delivery(comm, 60_000, dt, seed=5)
    n = len(ages)
    assert n == 60 * 58  # 60 sends on 56 vessel + 2 leader links, every packet delivered and held
    assert abs(ages.mean() - (mean + dt / 2)) < 4.5 * sd / math.sqrt(n) + 1e-9
    assert ages.std() == pytest.approx(sd, rel=0.1)
    assert ages.min() >= 0.2 - 1e-9
    if dist == "uniform":
        assert ages.max() <= 0.2 + 0.15 + dt + 1e-9


def test_range_cuts_vessel_links_not_the_leader_link():
    comm = Comm(period=0.1, range=30.0)
    for d, expect in ((29.9, True), (30.1, False)):
        links = alloc_links(1, 2, comm.capacity)
        reset_links(links, 0, comm, [[0, 1], [1, 0]], [1, 0], np.zeros((3, 3)), np.random.default_rng(0))
        pos = np.array([[0.0, 0.0], [d * 0.6, d * 0.8]])
        for k in range(100):
            comm_step(0, links, k * 0.05, np.ones((3, 3)), pos, np.ones((2, 2), bool), True, np.full((2, 3, 2), 0.5))
        assert (links.delivered[0, 0, 1] == 50 and links.delivered[0, 1, 0] == 50) == expect
        assert (links.delivered[0, 0, 1] == 0 and links.delivered[0, 1, 0] == 0) == (not expect)
        assert links.delivered[0, 0, 2] == 50  # leader link: no range


def test_outage_blocks_delivery_and_ages_grow_linearly():
    comm = Comm(period=0.1, delay=0.05)
    dt = 0.01
    adj = np.array([[0, 1], [1, 0]])
    links = alloc_links(1, 2, comm.capacity)
    reset_links(links, 0, comm, adj, [1, 0], np.zeros((3, 3)), np.random.default_rng(0))
    pos = np.zeros((2, 2))
    ages, times, dlv = [], [], []
    for k in range(1000):
        t = k * dt
        down = 3.0 - EPS <= t < 5.0 - EPS
        up = np.ones((2, 2), bool)
        if down:
            up[0, 1] = up[1, 0] = False
        payload = np.array([[t, 0, 0], [t, 1, 0], [t, 2, 0]])
        before = links.delivered[0].copy()
        comm_step(0, links, t, payload, pos, up, not down, np.full((2, 3, 2), 0.9))
        dlv.append(links.delivered[0] - before)
        ages.append(links.age[0].copy())
        times.append(t)
    ages, times, dlv = np.array(ages), np.array(times), np.array(dlv)
    win = (times >= 3.0 - EPS) & (times < 5.0 - EPS)
    assert dlv[win].sum() == 0 and dlv[~win].sum() > 0
    # the last packet before the outage was sent at 2.9 and delivered at 2.95; the one sent at
    # 2.95+ ... is none (period 0.1): so in the window age = t - 2.9 exactly, for every link
    for (i, j) in ((0, 1), (1, 0), (0, 2)):
        np.testing.assert_allclose(ages[win, i, j], times[win] - 2.9, atol=1e-9)
    # after the window: first send at 5.0, delivered at 5.05 with age 0.05
    k = int(round(5.05 / dt))
    np.testing.assert_allclose(ages[k, 0, 1], 0.05, atol=1e-9)


def test_in_flight_packet_lost_when_link_goes_down():
    comm = Comm(period=1.0, delay=0.5)
    links = alloc_links(1, 2, comm.capacity)
    reset_links(links, 0, comm, [[0, 1], [1, 0]], [0, 1], np.zeros((3, 3)), np.random.default_rng(0))
    up, down = np.ones((2, 2), bool), np.zeros((2, 2), bool)
    u = np.full((2, 3, 2), 0.5)
    comm_step(0, links, 0.0, np.ones((3, 3)), np.zeros((2, 2)), up, True, u)  # sent, in flight
    comm_step(0, links, 0.5, np.ones((3, 3)), np.zeros((2, 2)), down, True, u)  # arrives while down
    assert links.delivered[0].sum() == 1  # only the leader link (still up)
    assert links.held[0, 0, 1, 0] == 0.0 and links.held[0, 1, 2, 0] == 1.0


def test_zero_order_hold_holds_last_delivered_packet():
    """Payload encodes (send time, sender, 7): every held value must be its own packet's."""
    comm = Comm(period=0.05, delay=0.03, jitter=0.1, loss=0.4, burst=2.0)
    rng = np.random.default_rng(9)
    N = 5
    links = alloc_links(1, N, comm.capacity)
    p0 = np.column_stack([np.zeros(N + 1), np.arange(N + 1), np.full(N + 1, 7.0)])
    reset_links(links, 0, comm, ADJ5, A05, p0, rng)
    pos, up = np.zeros((N, 2)), np.ones((N, N), bool)
    for k in range(3000):
        t = k * 0.01
        payload = np.column_stack([np.full(N + 1, t), np.arange(N + 1), np.full(N + 1, 7.0)])
        comm_step(0, links, t, payload, pos, up, True, rng.random((N, N + 1, 2)))
        topo = links.topo[0]
        np.testing.assert_array_equal(links.held[0, ..., 0][topo], links.stamp[0][topo])
        np.testing.assert_array_equal(links.held[0, ..., 1][topo], np.broadcast_to(np.arange(N + 1), (N, N + 1))[topo])
        np.testing.assert_allclose(links.age[0][topo], t - links.stamp[0][topo], atol=1e-12)
    assert links.age[0][links.topo[0]].max() < 2.0  # fresh packets keep arriving


def test_perfect_leader_link():
    comm = Comm(period=0.1, delay=0.3, loss=0.9, leader=False)
    links = alloc_links(1, 2, comm.capacity)
    reset_links(links, 0, comm, [[0, 1], [1, 0]], [1, 1], np.zeros((3, 3)), np.random.default_rng(0))
    rng = np.random.default_rng(1)
    for k in range(100):
        t = k * 0.1
        comm_step(0, links, t, np.full((3, 3), t), np.zeros((2, 2)), np.ones((2, 2), bool), True, rng.random((2, 3, 2)))
        np.testing.assert_array_equal(links.age[0, :, 2], 0.0)
        np.testing.assert_array_equal(links.held[0, :, 2, 0], t)
    assert delivered_ratio(links, 0)["leader"] == 1.0
    assert delivered_ratio(links, 0)["ratio"][0, 1] < 0.3


def test_fleets_are_independent_in_a_batch():
    """Fleet 1's state is untouched by comm_step on fleet 0; reset_links validates shapes and capacity."""
    comm = Comm(period=0.1, delay=0.2)
    links = alloc_links(2, 2, comm.capacity)
    for b in range(2):
        reset_links(links, b, comm, [[0, 1], [1, 0]], [1, 0], np.full((3, 3), b), np.random.default_rng(b))
    for k in range(50):
        comm_step(0, links, k * 0.05, np.full((3, 3), 5.0), np.zeros((2, 2)), np.ones((2, 2), bool), True,
                  np.full((2, 3, 2), 0.5))
    assert links.sent[1].sum() == 0 and np.all(links.held[1] == 1.0)
    assert links.sent[0].sum() > 0 and links.held[0, 0, 1, 0] == 5.0
    with pytest.raises(ValueError, match="capacity"):
        reset_links(links, 0, Comm(period=0.01, delay=1.0), [[0, 1], [1, 0]], [1, 0], np.zeros((3, 3)),
                    np.random.default_rng(0))
    with pytest.raises(ValueError, match="payload0"):
        reset_links(links, 0, comm, [[0, 1], [1, 0]], [1, 0], np.zeros((2, 3)), np.random.default_rng(0))
