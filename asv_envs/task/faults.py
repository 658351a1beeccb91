"""Fault schedule: JSON events, validated, compiled into flat arrays a kernel reads at every control instant.

Event schema (vessel indices from 0, times [s], "end": null or absent = to the end of
the episode; an event is active for start <= t < end):

=================  ==========================================  ======================================
kind               keys (besides kind, start, end)             effect while active
=================  ==========================================  ======================================
actuator           vessel, effectiveness [3] in [0, 1]         tau_applied = effectiveness * tau
actuator_stuck     vessel, value [3] [N, N, N m]               tau_applied = value (all 3 DOF)
sensor_dropout     vessel                                      no new pose measurement (hold)
sensor_outlier     vessel, magnitude [m], direction [rad]?     measured (x, y) += magnitude *
                                                               (cos phi, sin phi); phi = direction,
                                                               or drawn once per event from the
                                                               compile seed when absent
link_down          edge [i, j] (a graph edge)                  link i <-> j down (both directions)
leader_outage      (none)                                      virtual leader's link down
vessel_lost        vessel (end must be null)                   vessel lost from t = start on; its
                                                               links are down
current_step       force [3] [N, N, N m]                       w += force on every vessel
=================  ==========================================  ======================================

Overlaps combine: effectiveness factors multiply, stuck values of the later event win,
outlier offsets and current forces add, link/leader outages and losses are unions.

`compile_faults` turns a list of events into a `FaultTable` (one row per event) and
`stack_fault_tables` pads the tables of B fleets into one; the kernel
`fault_state_at(b, table, t, out)` writes fleet b's `FaultState` at time t.
"""

from __future__ import annotations

import collections
import math

import numpy as np
from numba import njit

# kind codes of FaultTable.kind (-1 = empty padding row)
KINDS = ("actuator", "actuator_stuck", "sensor_dropout", "sensor_outlier", "link_down", "leader_outage",
         "vessel_lost", "current_step")
ACTUATOR, ACTUATOR_STUCK, SENSOR_DROPOUT, SENSOR_OUTLIER, LINK_DOWN, LEADER_OUTAGE, VESSEL_LOST, CURRENT_STEP = range(8)
FAULT_EPS = 1e-7  # [s] tolerance when comparing a control instant with a window edge

_KEYS = {  # required, optional keys besides kind / start / end
    "actuator": ({"vessel", "effectiveness"}, set()),
    "actuator_stuck": ({"vessel", "value"}, set()),
    "sensor_dropout": ({"vessel"}, set()),
    "sensor_outlier": ({"vessel", "magnitude"}, {"direction"}),
    "link_down": ({"edge"}, set()),
    "leader_outage": (set(), set()),
    "vessel_lost": ({"vessel"}, set()),
    "current_step": ({"force"}, set()),
}


def _is_num(v):
    return not isinstance(v, (bool, np.bool_)) and isinstance(v, (int, float, np.integer, np.floating))


def validate_faults(faults, n_vessels: int, edges) -> list:
    """Check a `faults` list and return it normalised (floats, lists, "end" None when open).

    Args:
        faults: None or a list of dict events (schema in the module docstring).
        n_vessels: N. edges: the scenario's undirected graph edges [(i, j), ...].
    Returns:
        list of new dicts with every key present ("end": None or a float), JSON-able.
    Raises:
        ValueError / TypeError naming the event (faults[k], its kind) and the key.
    """
    if faults is None:
        return []
    if isinstance(faults, (str, bytes, dict)) or not hasattr(faults, "__iter__"):
        raise TypeError(f"faults must be a list of dict events, got {type(faults).__name__}")
    edge_set = {frozenset((int(i), int(j))) for i, j in edges}
    out = []
    for k, ev in enumerate(faults):
        if not isinstance(ev, dict):
            raise TypeError(f"faults[{k}] must be a dict, got {type(ev).__name__}")
        kind = ev.get("kind")
        where = f"faults[{k}] ({kind!r})"
        if not isinstance(kind, str) or kind not in _KEYS:
            raise ValueError(f"faults[{k}]: unknown kind {kind!r}; known: {list(KINDS)}")
        req, opt = _KEYS[kind]
        allowed = req | opt | {"kind", "start", "end"}
        bad = sorted(set(ev) - allowed, key=str)
        if bad:
            raise ValueError(f"{where}: unknown key(s) {bad}; allowed: {sorted(allowed)}")
        missing = sorted((req | {"start"}) - set(ev))
        if missing:
            raise ValueError(f"{where}: missing key(s) {missing}")

        def num(key, lo=None, hi=None):
            v = ev[key]
            if not _is_num(v):
                raise TypeError(f"{where}: {key} must be a number, got {v!r}")
            x = float(v)
            if not math.isfinite(x) or (lo is not None and x < lo) or (hi is not None and x > hi):
                raise ValueError(f"{where}: {key} = {v!r} must be finite and in [{lo}, {hi}]")
            return x

        def vec(key, lo=None, hi=None):
            v = ev[key]
            if isinstance(v, (str, bytes)) or not hasattr(v, "__len__") or len(v) != 3 or not all(_is_num(x) for x in v):
                raise TypeError(f"{where}: {key} must be a list of 3 numbers, got {v!r}")
            x = [float(a) for a in v]
            if not all(math.isfinite(a) and (lo is None or a >= lo) and (hi is None or a <= hi) for a in x):
                raise ValueError(f"{where}: {key} = {list(v)!r} must be finite and in [{lo}, {hi}]")
            return x

        def index(v, key):
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
                raise TypeError(f"{where}: {key} must be an integer vessel index, got {v!r}")
            if not 0 <= int(v) < n_vessels:
                raise ValueError(f"{where}: {key} = {int(v)} is out of range for {n_vessels} vessels")
            return int(v)

        e = {"kind": kind, "start": num("start", lo=0.0)}
        end = ev.get("end")
        if end is not None:
            if kind == "vessel_lost":
                raise ValueError(f"{where}: a lost vessel does not come back; end must be null or absent")
            end = num("end")
            if not end > e["start"]:
                raise ValueError(f"{where}: end = {end} is not after start = {e['start']}")
        e["end"] = end
        if "vessel" in req:
            e["vessel"] = index(ev["vessel"], "vessel")
        if kind == "actuator":
            e["effectiveness"] = vec("effectiveness", 0.0, 1.0)
        elif kind == "actuator_stuck":
            e["value"] = vec("value")
        elif kind == "sensor_outlier":
            e["magnitude"] = num("magnitude", lo=0.0)
            if "direction" in ev:
                e["direction"] = num("direction")
        elif kind == "link_down":
            ed = ev["edge"]
            if isinstance(ed, (str, bytes)) or not hasattr(ed, "__len__") or len(ed) != 2:
                raise TypeError(f"{where}: edge must be a pair [i, j], got {ed!r}")
            i, j = index(ed[0], "edge[0]"), index(ed[1], "edge[1]")
            if frozenset((i, j)) not in edge_set or i == j:
                raise ValueError(f"{where}: edge [{i}, {j}] is not a graph edge; edges: {sorted(tuple(x) for x in edges)}")
            e["edge"] = [i, j]
        elif kind == "current_step":
            e["force"] = vec("force")
        out.append(e)
    return out


# ----------------------------------------------------------------------------- compiled table

FaultTable = collections.namedtuple("FaultTable", ["kind", "vessel", "edge", "start", "end", "value"])
FaultTable.__doc__ = """Compiled faults of B fleets, one row per event (E rows, padded with kind = -1).

kind (B, E) int64: index into KINDS, -1 = empty.  vessel (B, E) int64 (-1 when none).
edge (B, E, 2) int64 (-1 when none).  start, end (B, E) float [s] (end = inf when open).
value (B, E, 3) float: effectiveness, stuck value [N, N, N m], outlier offset (dx, dy, 0) [m]
or current force [N, N, N m], by kind.
"""

FaultState = collections.namedtuple(
    "FaultState", ["eff", "stuck", "stuck_val", "sensor_dropout", "outlier", "link_up", "leader_up", "lost", "current"])
FaultState.__doc__ = """Fault state of B fleets at one instant (written by fault_state_at).

eff (B, N, 3) float: actuator effectiveness (1 = healthy).
stuck (B, N, 3) bool, stuck_val (B, N, 3) float: stuck actuator DOFs and their output [N, N, N m].
sensor_dropout (B, N) bool: no new pose measurement.
outlier (B, N, 3) float: offset added to the measured pose [m, m, rad] (heading 0).
link_up (B, N, N) bool: link i <-> j up (symmetric; False for a lost vessel's links).
leader_up (B,) bool: virtual leader's link up.
lost (B, N) bool: vessel lost.
current (B, 3) float: extra disturbance force on every vessel [N, N, N m].
"""


def compile_faults(faults, n_vessels: int, edges, seed: int = 0, rows: int | None = None) -> FaultTable:
    """Validate and compile one fleet's events into a FaultTable with B = 1.

    Args:
        faults: list of dict events (or None). n_vessels: N. edges: undirected graph edges.
        seed: seeds the outlier directions that events leave unset (event k uses
            np.random.default_rng([seed, k]): phi ~ U[0, 2 pi)).
        rows: E, rows of the table (default len(faults), at least 1).
    Returns:
        FaultTable with arrays of shape (1, E, ...).
    """
    evs = validate_faults(faults, n_vessels, edges)
    E = max(1, len(evs)) if rows is None else int(rows)
    if E < len(evs):
        raise ValueError(f"compile_faults: rows = {E} < {len(evs)} events")
    kind = np.full((1, E), -1, np.int64)
    vessel = np.full((1, E), -1, np.int64)
    edge = np.full((1, E, 2), -1, np.int64)
    start, end = np.zeros((1, E)), np.full((1, E), np.inf)
    value = np.zeros((1, E, 3))
    for k, e in enumerate(evs):
        kind[0, k] = KINDS.index(e["kind"])
        vessel[0, k] = e.get("vessel", -1)
        if "edge" in e:
            edge[0, k] = e["edge"]
        start[0, k] = e["start"]
        end[0, k] = np.inf if e["end"] is None else e["end"]
        if e["kind"] == "actuator":
            value[0, k] = e["effectiveness"]
        elif e["kind"] == "actuator_stuck":
            value[0, k] = e["value"]
        elif e["kind"] == "current_step":
            value[0, k] = e["force"]
        elif e["kind"] == "sensor_outlier":
            phi = e["direction"] if "direction" in e else np.random.default_rng([int(seed), k]).uniform(0.0, 2 * np.pi)
            value[0, k] = (e["magnitude"] * math.cos(phi), e["magnitude"] * math.sin(phi), 0.0)
    return FaultTable(kind, vessel, edge, start, end, value)


_EMPTY_ROW = {"kind": -1, "vessel": -1, "edge": -1, "start": 0.0, "end": np.inf, "value": 0.0}  # a row without an event


def pad_fault_table(table: FaultTable, rows: int) -> FaultTable:
    """`table` (any B) with empty rows appended up to `rows` events per fleet."""
    out = {}
    for name in FaultTable._fields:
        a = getattr(table, name)
        pad = np.full((a.shape[0], rows - a.shape[1]) + a.shape[2:], _EMPTY_ROW[name], a.dtype)
        out[name] = np.concatenate([a, pad], axis=1)
    return FaultTable(**out)


def stack_fault_tables(tables) -> FaultTable:
    """One FaultTable for B fleets from B single-fleet tables (rows padded to the largest E)."""
    tables = list(tables)
    if not tables:
        raise ValueError("stack_fault_tables needs at least one table")
    E = max(t.kind.shape[1] for t in tables)
    padded = [pad_fault_table(t, E) for t in tables]
    return FaultTable(**{name: np.concatenate([getattr(t, name) for t in padded], axis=0) for name in FaultTable._fields})


def alloc_fault_state(n_fleets: int, n_vessels: int) -> FaultState:
    """A healthy FaultState for B fleets of N vessels."""
    B, N = int(n_fleets), int(n_vessels)
    return FaultState(eff=np.ones((B, N, 3)), stuck=np.zeros((B, N, 3), np.bool_), stuck_val=np.zeros((B, N, 3)),
                      sensor_dropout=np.zeros((B, N), np.bool_), outlier=np.zeros((B, N, 3)),
                      link_up=np.ones((B, N, N), np.bool_), leader_up=np.ones(B, np.bool_),
                      lost=np.zeros((B, N), np.bool_), current=np.zeros((B, 3)))


@njit(cache=True)
def fault_state_at(b, table, t, out):
    """Write fleet b's fault state at time t (events active for start <= t < end).

    Args:
        b: fleet index (into both table and out).
        table: FaultTable (B, E, ...).
        t: time [s].
        out: FaultState (B, N, ...), fleet b overwritten.
    """
    N = out.eff.shape[1]
    for i in range(N):
        out.sensor_dropout[b, i] = False
        out.lost[b, i] = False
        for d in range(3):
            out.eff[b, i, d] = 1.0
            out.stuck[b, i, d] = False
            out.stuck_val[b, i, d] = 0.0
            out.outlier[b, i, d] = 0.0
        for j in range(N):
            out.link_up[b, i, j] = True
    out.leader_up[b] = True
    for d in range(3):
        out.current[b, d] = 0.0
    for e in range(table.kind.shape[1]):
        k = table.kind[b, e]
        if k < 0 or t + FAULT_EPS < table.start[b, e] or t + FAULT_EPS >= table.end[b, e]:
            continue
        v = table.vessel[b, e]
        if k == ACTUATOR:
            for d in range(3):
                out.eff[b, v, d] *= table.value[b, e, d]
        elif k == ACTUATOR_STUCK:
            for d in range(3):
                out.stuck[b, v, d] = True
                out.stuck_val[b, v, d] = table.value[b, e, d]
        elif k == SENSOR_DROPOUT:
            out.sensor_dropout[b, v] = True
        elif k == SENSOR_OUTLIER:
            for d in range(3):
                out.outlier[b, v, d] += table.value[b, e, d]
        elif k == LINK_DOWN:
            i, j = table.edge[b, e, 0], table.edge[b, e, 1]
            out.link_up[b, i, j] = False
            out.link_up[b, j, i] = False
        elif k == LEADER_OUTAGE:
            out.leader_up[b] = False
        elif k == VESSEL_LOST:
            out.lost[b, v] = True
        elif k == CURRENT_STEP:
            for d in range(3):
                out.current[b, d] += table.value[b, e, d]
    for i in range(N):
        if out.lost[b, i]:
            for j in range(N):
                out.link_up[b, i, j] = False
                out.link_up[b, j, i] = False


@njit(cache=True)
def actuated(fs, b, i, d, tau):
    """Force the actuator of vessel i, DOF d delivers for the (clipped) command tau [N or N m]:
    the stuck value when stuck, else effectiveness * tau."""
    if fs.stuck[b, i, d]:
        return fs.stuck_val[b, i, d]
    return fs.eff[b, i, d] * tau


# ----------------------------------------------------------------------------- random scenarios

RANDOM_KINDS = ("actuator", "actuator_stuck", "sensor_dropout", "sensor_outlier", "link_down")
# expected events of one draw at most: half the simulator's fault table (fleet_sim.MAX_FAULT_ROWS = 4096), so a
# Poisson draw overflows it with probability below 1e-300, and the draw's Python lists stay small
MAX_EXPECTED_EVENTS = 2048


def random_faults(rng: np.random.Generator, n_vessels: int, edges, duration: float, rate_per_vessel: float,
                  kinds=RANDOM_KINDS, mean_duration: float = 10.0, outlier_magnitude: float = 2.0) -> list:
    """Random fault events: a Poisson process per vessel, each event of a kind drawn uniformly.

    Per vessel i the number of events is Poisson(rate_per_vessel * duration) with starts
    uniform on [0, duration); each lasts Exp(mean_duration) seconds (vessel_lost: forever).
    Parameters by kind: actuator effectiveness U(0.2, 0.8) per DOF; actuator_stuck value
    U(-1, 1) N per DOF; sensor_outlier magnitude `outlier_magnitude` m with a uniform
    direction; link_down on a uniformly chosen graph edge incident to i (skipped if none);
    leader_outage and current_step (force U(-0.5, 0.5) per DOF) are fleet-wide.

    Args:
        rng: numpy Generator (the only source of randomness).
        n_vessels: N. edges: undirected graph edges. duration: episode length [s].
        rate_per_vessel: expected events per vessel per second [1/s], >= 0.
        kinds: kinds to draw from (names from KINDS).
        mean_duration: mean event length [s]. outlier_magnitude: [m].
    Returns:
        list of validated event dicts, sorted by start time.
    """
    for name, v in (("duration", duration), ("rate_per_vessel", rate_per_vessel), ("mean_duration", mean_duration),
                    ("outlier_magnitude", outlier_magnitude)):
        if not _is_num(v) or not math.isfinite(float(v)) or float(v) < 0:
            raise ValueError(f"random_faults: {name} must be a finite number >= 0, got {v!r}")
    expected = float(rate_per_vessel) * float(duration) * int(n_vessels)
    if expected > MAX_EXPECTED_EVENTS:
        raise ValueError(f"random_faults: rate_per_vessel (fault_rate) {float(rate_per_vessel):g}/s x duration "
                         f"{float(duration):g} s x {int(n_vessels)} vessels is {expected:.4g} expected events; at most "
                         f"{MAX_EXPECTED_EVENTS} (a rate up to {MAX_EXPECTED_EVENTS / max(float(duration) * int(n_vessels), 1e-300):.3g}/s here)")
    kinds = tuple(kinds)
    bad = [k for k in kinds if k not in KINDS]
    if bad or not kinds:
        raise ValueError(f"random_faults: unknown kind(s) {bad}; known: {list(KINDS)}")
    edges = [(int(i), int(j)) for i, j in edges]
    events = []
    for i in range(int(n_vessels)):
        for _ in range(rng.poisson(float(rate_per_vessel) * float(duration))):
            kind = kinds[rng.integers(len(kinds))]
            start = float(rng.uniform(0.0, duration))
            end = start + float(rng.exponential(mean_duration)) if mean_duration > 0 else None
            ev = {"kind": kind, "start": start, "end": end}
            if kind == "actuator":
                ev.update(vessel=i, effectiveness=[float(x) for x in rng.uniform(0.2, 0.8, 3)])
            elif kind == "actuator_stuck":
                ev.update(vessel=i, value=[float(x) for x in rng.uniform(-1.0, 1.0, 3)])
            elif kind == "sensor_dropout":
                ev.update(vessel=i)
            elif kind == "sensor_outlier":
                ev.update(vessel=i, magnitude=float(outlier_magnitude), direction=float(rng.uniform(0, 2 * np.pi)))
            elif kind == "link_down":
                inc = [e for e in edges if i in e]
                if not inc:
                    continue
                ev.update(edge=list(inc[rng.integers(len(inc))]))
            elif kind == "vessel_lost":
                ev.update(vessel=i, end=None)
            elif kind == "current_step":
                ev.update(force=[float(x) for x in rng.uniform(-0.5, 0.5, 3)])
            if ev["end"] is not None and not ev["end"] > ev["start"]:
                ev["end"] = None
            events.append(ev)
    events.sort(key=lambda e: e["start"])
    return validate_faults(events, n_vessels, edges)
