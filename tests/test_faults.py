"""Fault schedule (asv_envs.task.faults): validation, compilation, the state kernel against a
pure-Python evaluation of the dict events, and the random generator."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from asv_envs.task.faults import (
    KINDS,
    FaultState,
    actuated,
    alloc_fault_state,
    compile_faults,
    fault_state_at,
    random_faults,
    stack_fault_tables,
    validate_faults,
)

N = 5
EDGES = [(0, 1), (0, 2), (1, 3), (2, 4), (3, 4)]
ISSUE_EVENTS = [
    {"kind": "actuator", "vessel": 2, "start": 40.0, "end": None, "effectiveness": [0.5, 0.5, 0.5]},
    {"kind": "actuator_stuck", "vessel": 2, "start": 40.0, "value": [1.0, 0.0, 0.0]},
    {"kind": "sensor_dropout", "vessel": 1, "start": 60.0, "end": 80.0},
    {"kind": "sensor_outlier", "vessel": 1, "start": 60.0, "end": 61.0, "magnitude": 2.0},
    {"kind": "link_down", "edge": [0, 2], "start": 30.0, "end": 50.0},
    {"kind": "leader_outage", "start": 30.0, "end": 50.0},
    {"kind": "vessel_lost", "vessel": 4, "start": 100.0},
    {"kind": "current_step", "start": 120.0, "force": [0.5, -0.3, 0.0]},
]


def reference_state(events, t, seed=0):
    """Fault state at t written directly from the dict schema (module docstring)."""
    eff, stuck, stuck_val = np.ones((N, 3)), np.zeros((N, 3), bool), np.zeros((N, 3))
    drop, outl, lost = np.zeros(N, bool), np.zeros((N, 3)), np.zeros(N, bool)
    up, leader_up, cur = np.ones((N, N), bool), True, np.zeros(3)
    for k, e in enumerate(events):
        end = math.inf if e.get("end") is None else e["end"]
        if not (e["start"] <= t < end):
            continue
        kind = e["kind"]
        if kind == "actuator":
            eff[e["vessel"]] *= e["effectiveness"]
        elif kind == "actuator_stuck":
            stuck[e["vessel"]] = True
            stuck_val[e["vessel"]] = e["value"]
        elif kind == "sensor_dropout":
            drop[e["vessel"]] = True
        elif kind == "sensor_outlier":
            phi = e["direction"] if "direction" in e else np.random.default_rng([seed, k]).uniform(0, 2 * np.pi)
            outl[e["vessel"], :2] += e["magnitude"] * np.array([math.cos(phi), math.sin(phi)])
        elif kind == "link_down":
            i, j = e["edge"]
            up[i, j] = up[j, i] = False
        elif kind == "leader_outage":
            leader_up = False
        elif kind == "vessel_lost":
            lost[e["vessel"]] = True
        elif kind == "current_step":
            cur += e["force"]
    up[lost, :] = False
    up[:, lost] = False
    return FaultState(eff, stuck, stuck_val, drop, outl, up, leader_up, lost, cur)


def kernel_state(table, t, b=0, B=1):
    out = alloc_fault_state(B, N)
    fault_state_at(b, table, t, out)
    return out


def assert_state(out, ref, b=0):
    for name in FaultState._fields:
        np.testing.assert_allclose(getattr(out, name)[b], getattr(ref, name), atol=1e-12, err_msg=name)


# ----------------------------------------------------------------------------- validation


def test_issue_example_validates_and_round_trips_json():
    evs = validate_faults(ISSUE_EVENTS, N, EDGES)
    assert [e["kind"] for e in evs] == [e["kind"] for e in ISSUE_EVENTS]
    assert evs[1]["end"] is None and evs[2]["end"] == 80.0
    again = validate_faults(json.loads(json.dumps(evs)), N, EDGES)
    assert again == evs
    assert validate_faults(None, N, EDGES) == []
    # numpy scalars accepted
    ok = validate_faults([{"kind": "sensor_dropout", "vessel": np.int64(1), "start": np.float32(2.0)}], N, EDGES)
    assert ok[0]["vessel"] == 1 and type(ok[0]["vessel"]) is int and ok[0]["start"] == 2.0


def _bad(k, **change):
    ev = copy.deepcopy(ISSUE_EVENTS[k])
    for key, v in change.items():
        if v is KeyError:
            ev.pop(key)
        else:
            ev[key] = v
    return [ISSUE_EVENTS[0], ev]  # the bad event is faults[1]


@pytest.mark.parametrize("events, exc, words", [
    ([{"kind": "explosion", "start": 1.0}], ValueError, ["faults[0]", "explosion"]),
    (_bad(2, magnitude=1.0), ValueError, ["faults[1]", "sensor_dropout", "magnitude"]),
    (_bad(2, vessel=KeyError), ValueError, ["faults[1]", "sensor_dropout", "vessel"]),
    (_bad(2, start=KeyError), ValueError, ["faults[1]", "start"]),
    (_bad(2, vessel=5), ValueError, ["faults[1]", "sensor_dropout", "out of range"]),
    (_bad(2, vessel=-1), ValueError, ["faults[1]", "out of range"]),
    (_bad(2, vessel=True), TypeError, ["faults[1]", "vessel"]),
    (_bad(2, vessel=1.0), TypeError, ["faults[1]", "vessel"]),
    (_bad(2, end=60.0), ValueError, ["faults[1]", "sensor_dropout", "not after start"]),
    (_bad(2, end=50.0), ValueError, ["faults[1]", "not after start"]),
    (_bad(2, start=-1.0), ValueError, ["faults[1]", "start"]),
    (_bad(2, start=float("nan")), ValueError, ["faults[1]", "start"]),
    (_bad(2, start="60"), TypeError, ["faults[1]", "start"]),
    (_bad(0, effectiveness=[0.5, 1.2, 0.5]), ValueError, ["faults[1]", "actuator", "effectiveness"]),
    (_bad(0, effectiveness=[0.5, -0.1, 0.5]), ValueError, ["faults[1]", "effectiveness"]),
    (_bad(0, effectiveness=[0.5, 0.5]), TypeError, ["faults[1]", "effectiveness"]),
    (_bad(1, value=[1.0, float("inf"), 0.0]), ValueError, ["faults[1]", "actuator_stuck", "value"]),
    (_bad(3, magnitude=-2.0), ValueError, ["faults[1]", "sensor_outlier", "magnitude"]),
    (_bad(4, edge=[1, 2]), ValueError, ["faults[1]", "link_down", "not a graph edge"]),
    (_bad(4, edge=[0, 7]), ValueError, ["faults[1]", "out of range"]),
    (_bad(4, edge=[0]), TypeError, ["faults[1]", "edge"]),
    (_bad(6, end=120.0), ValueError, ["faults[1]", "vessel_lost", "end"]),
    (_bad(7, force=[0.5, True, 0.0]), TypeError, ["faults[1]", "current_step", "force"]),
    (["actuator"], TypeError, ["faults[0]"]),
])
def test_validation_names_the_event(events, exc, words):
    with pytest.raises(exc) as info:
        validate_faults(events, N, EDGES)
    for w in words:
        assert w in str(info.value), (w, str(info.value))


def test_faults_must_be_a_list():
    with pytest.raises(TypeError, match="faults"):
        validate_faults({"kind": "leader_outage", "start": 0.0}, N, EDGES)
    # the reversed orientation of a graph edge is the same edge
    assert validate_faults([{"kind": "link_down", "edge": [2, 0], "start": 0.0}], N, EDGES)[0]["edge"] == [2, 0]


# ----------------------------------------------------------------------------- kernel


TIMES = [0.0, 29.999, 30.0, 39.99, 40.0, 49.999, 50.0, 60.0, 60.5, 61.0, 79.99, 80.0, 99.99, 100.0, 120.0, 500.0]


@pytest.mark.parametrize("t", TIMES)
def test_issue_example_state_matches_reference(t):
    table = compile_faults(ISSUE_EVENTS, N, EDGES, seed=4)
    assert_state(kernel_state(table, t), reference_state(ISSUE_EVENTS, t, seed=4))


def test_issue_example_hand_checked():
    table = compile_faults(ISSUE_EVENTS, N, EDGES, seed=0)
    s = kernel_state(table, 45.0)
    np.testing.assert_array_equal(s.eff[0, 2], [0.5, 0.5, 0.5])
    assert s.stuck[0, 2].all() and not s.stuck[0, [0, 1, 3, 4]].any()
    assert not s.link_up[0, 0, 2] and not s.link_up[0, 2, 0] and s.link_up[0, 0, 1]
    assert not s.leader_up[0]
    # the stuck actuator wins over effectiveness; others are scaled
    assert actuated(s, 0, 2, 0, 3.0) == 1.0 and actuated(s, 0, 2, 1, 3.0) == 0.0
    assert actuated(s, 0, 1, 0, 3.0) == 3.0
    s = kernel_state(table, 60.5)
    assert s.sensor_dropout[0, 1] and np.linalg.norm(s.outlier[0, 1, :2]) == pytest.approx(2.0)
    assert s.outlier[0, 1, 2] == 0.0
    assert s.leader_up[0] and s.link_up[0, 0, 2]
    s = kernel_state(table, 61.0)  # the outlier window [60, 61) has closed
    np.testing.assert_array_equal(s.outlier[0], 0.0)
    s = kernel_state(table, 130.0)
    assert s.lost[0, 4] and not s.link_up[0, 4].any() and not s.link_up[0, :, 4].any() and s.link_up[0, 0, 1]
    np.testing.assert_array_equal(s.current[0], [0.5, -0.3, 0.0])


def test_overlaps_combine():
    evs = [
        {"kind": "actuator", "vessel": 0, "start": 0.0, "effectiveness": [0.5, 1.0, 0.2]},
        {"kind": "actuator", "vessel": 0, "start": 5.0, "end": 10.0, "effectiveness": [0.5, 0.5, 1.0]},
        {"kind": "actuator_stuck", "vessel": 1, "start": 0.0, "value": [1.0, 2.0, 3.0]},
        {"kind": "actuator_stuck", "vessel": 1, "start": 1.0, "value": [-1.0, -2.0, -3.0]},
        {"kind": "current_step", "start": 0.0, "force": [1.0, 0.0, 0.0]},
        {"kind": "current_step", "start": 2.0, "force": [0.5, 0.25, 0.0]},
        {"kind": "sensor_outlier", "vessel": 3, "start": 0.0, "magnitude": 1.0, "direction": 0.0},
        {"kind": "sensor_outlier", "vessel": 3, "start": 0.0, "magnitude": 2.0, "direction": math.pi / 2},
    ]
    s = kernel_state(compile_faults(evs, N, EDGES), 6.0)
    np.testing.assert_allclose(s.eff[0, 0], [0.25, 0.5, 0.2])
    np.testing.assert_array_equal(s.stuck_val[0, 1], [-1.0, -2.0, -3.0])  # the later event wins
    np.testing.assert_allclose(s.current[0], [1.5, 0.25, 0.0])
    np.testing.assert_allclose(s.outlier[0, 3], [1.0, 2.0, 0.0], atol=1e-12)


def test_random_events_match_reference_at_random_times():
    rng = np.random.default_rng(11)
    evs = random_faults(rng, N, EDGES, 100.0, 0.05, kinds=KINDS, mean_duration=15.0)
    assert len(evs) > 10 and {e["kind"] for e in evs} >= {"actuator", "link_down", "current_step"}
    table = compile_faults(evs, N, EDGES, seed=2)
    ts = np.concatenate([rng.uniform(0, 110, 60), [e["start"] for e in evs],
                         [e["end"] for e in evs if e["end"] is not None]])
    for t in ts:
        assert_state(kernel_state(table, float(t)), reference_state(evs, float(t), seed=2))


def test_outlier_direction_seeded():
    ev = [{"kind": "sensor_outlier", "vessel": 0, "start": 0.0, "magnitude": 3.0}]
    a = compile_faults(ev, N, EDGES, seed=1).value[0, 0]
    b = compile_faults(ev, N, EDGES, seed=1).value[0, 0]
    c = compile_faults(ev, N, EDGES, seed=2).value[0, 0]
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert math.hypot(a[0], a[1]) == pytest.approx(3.0) and a[2] == 0.0


def test_stacked_tables_keep_fleets_apart():
    t0 = compile_faults([ISSUE_EVENTS[5]], N, EDGES)  # leader outage [30, 50)
    t1 = compile_faults(ISSUE_EVENTS, N, EDGES)
    t2 = compile_faults(None, N, EDGES)
    table = stack_fault_tables([t0, t1, t2])
    assert table.kind.shape == (3, len(ISSUE_EVENTS)) and (table.kind[0, 1:] == -1).all()
    out = alloc_fault_state(3, N)
    for b in range(3):
        fault_state_at(b, table, 45.0, out)
    assert not out.leader_up[0] and not out.leader_up[1] and out.leader_up[2]
    np.testing.assert_array_equal(out.eff[0], 1.0)
    np.testing.assert_array_equal(out.eff[2], 1.0)
    assert out.eff[1, 2, 0] == 0.5
    with pytest.raises(ValueError, match="rows"):
        compile_faults(ISSUE_EVENTS, N, EDGES, rows=3)


def test_state_is_reset_between_calls():
    table = compile_faults(ISSUE_EVENTS, N, EDGES)
    out = alloc_fault_state(1, N)
    fault_state_at(0, table, 130.0, out)
    fault_state_at(0, table, 0.0, out)
    assert_state(out, reference_state(ISSUE_EVENTS, 0.0))


# ----------------------------------------------------------------------------- random generator


def test_random_faults_seeded_and_poisson_count():
    a = random_faults(np.random.default_rng(3), N, EDGES, 200.0, 0.01)
    b = random_faults(np.random.default_rng(3), N, EDGES, 200.0, 0.01)
    assert a == b
    assert all(e["kind"] in ("actuator", "actuator_stuck", "sensor_dropout", "sensor_outlier", "link_down") for e in a)
    assert [e["start"] for e in a] == sorted(e["start"] for e in a)
    # count: Poisson(rate * N * duration) = Poisson(10) per draw; over 400 draws mean 10 +- 0.16
    rng = np.random.default_rng(4)
    counts = [len(random_faults(rng, N, EDGES, 200.0, 0.01)) for _ in range(400)]
    assert abs(np.mean(counts) - 10.0) < 4.5 * math.sqrt(10.0 / 400)
    assert random_faults(rng, N, EDGES, 200.0, 0.0) == []
    # durations Exp(mean_duration)
    evs = [e for _ in range(100) for e in random_faults(rng, N, EDGES, 200.0, 0.01, kinds=("sensor_dropout",),
                                                       mean_duration=7.0)]
    d = np.array([e["end"] - e["start"] for e in evs])
    assert abs(d.mean() - 7.0) < 4.5 * 7.0 / math.sqrt(len(d))
    with pytest.raises(ValueError, match="rate_per_vessel"):
        random_faults(rng, N, EDGES, 200.0, -1.0)
    with pytest.raises(ValueError, match="kind"):
        random_faults(rng, N, EDGES, 200.0, 0.1, kinds=("meteor",))


def test_a_fault_rate_beyond_the_fault_table_is_refused_before_drawing():
    """rate x duration x N above MAX_EXPECTED_EVENTS (half the simulator's table) is refused at once, not after
    drawing 1e8 events (a rate of 1e6/s grew memory without end) nor at a random later reset."""
    import gymnasium as gym

    from asv_envs.sim.fleet_sim import MAX_FAULT_ROWS
    from asv_envs.task.faults import MAX_EXPECTED_EVENTS

    assert 2 * MAX_EXPECTED_EVENTS <= MAX_FAULT_ROWS
    at = MAX_EXPECTED_EVENTS / (200.0 * N)  # the largest rate allowed for this fleet and duration
    assert len(random_faults(np.random.default_rng(0), N, EDGES, 200.0, at)) < MAX_FAULT_ROWS
    with pytest.raises(ValueError, match="expected events; at most 2048"):
        random_faults(np.random.default_rng(0), N, EDGES, 200.0, at * 1.001)
    with pytest.raises(ValueError, match="fault_rate"):
        gym.make("ASVFormation-v0", scenario="random", fault_rate=1e6)
    with pytest.raises(ValueError, match="fault_rate"):
        gym.make("ASVFormation-v0", scenario="random", fault_rate=3.35, n_vessels=8)  # 4020 expected
