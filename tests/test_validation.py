"""Validation of every config dataclass field (asv_envs._validate and its users).

Bad values raise ValueError (bad value) or TypeError (bad type) naming the field;
valid values (Python or numpy numbers) are stored as the same Python floats.
"""

from __future__ import annotations

import dataclasses
import json
import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from asv_envs import _validate as V
from asv_envs.control.params import ControlParams
from asv_envs.task.guidance import formation_scale
from asv_envs.task.presets import make_scenario, peng2020
from asv_envs.task.reward import RewardWeights
from asv_envs.task.scenario import Disturbance, Formation, Mismatch, Path, Radii, Scenario, Sensor

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# ----------------------------------------------------------------------------- the field table
# kind of each numeric field: "real" any finite, "pos" > 0, "nonneg" >= 0, "unit" in (0, 1), bounded kinds
# "coord" |x| <= 1e5, "b4" |x| <= 1e4, "b3" |x| <= 1e3, "scale" in [1e-3, 1e3], "weight" in [0, 1e6];
# vectors are ("vec", n, kind); a trailing "?" allows None.
FIELDS = {
    Path: {"origin": ("vec", 2, "coord"), "amplitude": "b4", "omega": "b3"},
    Disturbance: {"scale": "nonneg", "sigma": ("vec", 3, "nonneg"), "tau_c": "pos", "bias": ("vec", 3, "real")},
    Sensor: {"position_noise": "nonneg", "heading_noise": "nonneg", "period": "pos?"},
    Mismatch: {"mass_scale": "scale", "damping_scale": "scale"},
    Scenario: {"u_s": "pos", "duration": "pos", "path_gains": ("vec", 2, "pos"), "actuator_limits": ("vec", 3, "pos?")},
    ControlParams: {"K1": ("vec", 3, "pos"), "K2": ("vec", 3, "pos"), "Delta1": "pos", "Delta2": "pos", "omega": "pos",
                    "gamma": "pos", "k1": "pos", "k2": "pos", "rho1": "unit"},
    RewardWeights: {f.name: "weight" for f in dataclasses.fields(RewardWeights)},
}
CASES = [(cls, name, kind) for cls, fields in FIELDS.items() for name, kind in fields.items()]
CASE_IDS = [f"{cls.__name__}.{name}" for cls, name, _ in CASES]
PENG = peng2020()


def build(cls, **kw):
    """An instance of cls with fields kw (a Scenario: the paper's with kw replaced)."""
    return PENG.replace(**kw) if cls is Scenario else cls(**kw)


def _finite(lo=None, hi=None, exclude_min=False, exclude_max=False):
    return st.floats(min_value=lo, max_value=hi, exclude_min=exclude_min, exclude_max=exclude_max,
                     allow_nan=False, allow_infinity=False)


def good_number(kind):
    """Valid numbers of a scalar kind, as Python floats/ints and numpy scalars."""
    base = {"real": _finite(-1e12, 1e12), "pos": _finite(0.0, 1e12, exclude_min=True), "nonneg": _finite(0.0, 1e12),
            "unit": _finite(0.0, 1.0, exclude_min=True, exclude_max=True), "coord": _finite(-1e5, 1e5),
            "b4": _finite(-1e4, 1e4), "b3": _finite(-1e3, 1e3), "scale": _finite(1e-3, 1e3),
            "weight": _finite(0.0, 1e6)}[kind.rstrip("?")]
    ints = {"real": st.integers(-10**6, 10**6), "pos": st.integers(1, 10**6), "nonneg": st.integers(0, 10**6),
            "unit": st.nothing(), "coord": st.integers(-10**5, 10**5), "b4": st.integers(-10**4, 10**4),
            "b3": st.integers(-10**3, 10**3), "scale": st.integers(1, 1000), "weight": st.integers(0, 10**6)}[kind.rstrip("?")]
    return st.one_of(base, base.map(np.float64), base.map(np.float32).filter(lambda x: _ok(kind, float(x))),
                     ints, ints.map(np.int64), ints.map(np.int32))


def _ok(kind, x):
    k = kind.rstrip("?")
    bounds = {"coord": (-1e5, 1e5), "b4": (-1e4, 1e4), "b3": (-1e3, 1e3), "scale": (1e-3, 1e3), "weight": (0.0, 1e6)}
    if k in bounds:
        return math.isfinite(x) and bounds[k][0] <= x <= bounds[k][1]
    return math.isfinite(x) and (k == "real" or (k == "pos" and x > 0) or (k == "nonneg" and x >= 0)
                                 or (k == "unit" and 0 < x < 1))


def bad_value_number(kind):
    """Numbers of the right type but a bad value (ValueError)."""
    k = kind.rstrip("?")
    out = st.sampled_from([math.nan, -math.inf, math.inf, np.float64(math.nan), np.float32(math.inf), 10**400])
    if k == "pos":
        out = out | _finite(hi=0.0) | st.integers(max_value=0)
    elif k == "nonneg":
        out = out | _finite(hi=0.0, exclude_max=True) | st.integers(max_value=-1)
    elif k == "unit":
        out = out | _finite(hi=0.0) | _finite(lo=1.0)
    elif k in ("coord", "b4", "b3"):
        lim = {"coord": 1e5, "b4": 1e4, "b3": 1e3}[k]
        out = out | _finite(lo=lim * 1.001) | _finite(hi=-lim * 1.001)
    elif k == "scale":
        out = out | _finite(hi=9.99e-4) | _finite(lo=1.001e3)
    elif k == "weight":
        out = out | _finite(hi=0.0, exclude_max=True) | _finite(lo=1.001e6)
    return out


BAD_TYPE_SCALARS = [True, False, np.bool_(True), "1.0", b"1", [1.0], (1.0,), np.array([1.0]), {"x": 1.0}, object(), 1j]


def bad_type_number(kind):
    """Values of a wrong type where a number is meant (TypeError)."""
    vals = BAD_TYPE_SCALARS + ([] if kind.endswith("?") else [None])
    return st.sampled_from(vals)


def good_vector(n, kind):
    elems = st.lists(good_number(kind), min_size=n, max_size=n)
    return st.one_of(elems.map(tuple), elems, elems.map(lambda v: np.array([float(x) for x in v])))


# ----------------------------------------------------------------------------- property tests


def _stored_equal(stored, given_value):
    assert type(stored) is float, type(stored)
    assert stored == float(given_value)


@pytest.mark.parametrize("cls, name, kind", CASES, ids=CASE_IDS)
@SETTINGS
@given(data=st.data())
def test_valid_values_are_stored_as_the_same_python_floats(cls, name, kind, data):
    if isinstance(kind, tuple):
        _, n, k = kind
        v = data.draw(good_vector(n, k))
        stored = getattr(build(cls, **{name: v}), name)
        assert type(stored) is tuple and len(stored) == n
        for s, x in zip(stored, v):
            _stored_equal(s, x)
    else:
        v = data.draw(good_number(kind))
        _stored_equal(getattr(build(cls, **{name: v}), name), v)


@pytest.mark.parametrize("cls, name, kind", CASES, ids=CASE_IDS)
@SETTINGS
@given(data=st.data())
def test_bad_values_raise_value_error_naming_the_field(cls, name, kind, data):
    if isinstance(kind, tuple):
        _, n, k = kind
        good = st.lists(good_number(k), min_size=n, max_size=n)
        bad = st.one_of(
            # one element with a bad value
            st.tuples(good, st.integers(0, n - 1), bad_value_number(k)).map(lambda t: [*t[0][:t[1]], t[2], *t[0][t[1] + 1:]]),
            # wrong length
            st.lists(good_number(k), min_size=0, max_size=n - 1), st.lists(good_number(k), min_size=n + 1, max_size=n + 3),
            # a 2-d array
            good.map(lambda v: np.array([[float(x) for x in v]])),
        )
    else:
        bad = bad_value_number(kind)
    v = data.draw(bad)
    with pytest.raises(ValueError, match=rf"\b{cls.__name__}\.{name}\b"):
        build(cls, **{name: v})


@pytest.mark.parametrize("cls, name, kind", CASES, ids=CASE_IDS)
@SETTINGS
@given(data=st.data())
def test_bad_types_raise_type_error_naming_the_field(cls, name, kind, data):
    if isinstance(kind, tuple):
        _, n, k = kind
        none = [] if k.endswith("?") else [None]
        bad = st.one_of(
            st.sampled_from(["ab", "abc", b"ab", 5.0, 3, True, {"a": 1.0}, object()] + none),
            # one element of a wrong type
            st.tuples(st.lists(good_number(k), min_size=n, max_size=n), st.integers(0, n - 1),
                      st.sampled_from([True, np.bool_(False), "1", None, [1.0]])).map(
                lambda t: [*t[0][:t[1]], t[2], *t[0][t[1] + 1:]]),
        )
    else:
        bad = bad_type_number(kind)
    v = data.draw(bad)
    with pytest.raises(TypeError, match=rf"\b{cls.__name__}\.{name}\b"):
        build(cls, **{name: v})


def test_optional_fields_accept_none():
    assert Sensor(period=None).period is None
    assert PENG.replace(actuator_limits=None).actuator_limits is None


# ----------------------------------------------------------------------------- the issue's cases


@pytest.mark.parametrize(
    "build_bad, exc, field",
    [
        (lambda: Sensor(position_noise=math.nan), ValueError, "Sensor.position_noise"),
        (lambda: Sensor(position_noise=math.inf), ValueError, "Sensor.position_noise"),
        (lambda: Sensor(heading_noise=math.nan), ValueError, "Sensor.heading_noise"),
        (lambda: Sensor(period=math.inf), ValueError, "Sensor.period"),
        (lambda: Sensor(period=True), TypeError, "Sensor.period"),
        (lambda: make_scenario("peng2020", u_s=math.inf), ValueError, "Scenario.u_s"),
        (lambda: make_scenario("peng2020", duration=math.inf), ValueError, "Scenario.duration"),
        (lambda: make_scenario("peng2020", duration=True), TypeError, "Scenario.duration"),
        (lambda: make_scenario("peng2020", path_gains=(math.nan, math.nan)), ValueError, "Scenario.path_gains"),
        (lambda: make_scenario("peng2020", path_gains="ab"), TypeError, "Scenario.path_gains"),
        (lambda: make_scenario("peng2020", path_gains=(1.0,)), ValueError, "Scenario.path_gains"),
        (lambda: make_scenario("peng2020", path_gains=(-10, 10)), ValueError, "Scenario.path_gains"),
        (lambda: Path(direction=(1e-300, 0.0)), ValueError, "Path.direction"),
        (lambda: Path(direction=(math.nan, 1.0)), ValueError, "Path.direction"),
        (lambda: Path(direction="xy"), TypeError, "Path.direction"),
        (lambda: Mismatch(mass_scale=math.inf), ValueError, "Mismatch.mass_scale"),
        (lambda: ControlParams(omega="fast"), TypeError, "ControlParams.omega"),
        (lambda: ControlParams(k1=True), TypeError, "ControlParams.k1"),
        (lambda: RewardWeights(effort=-0.01), ValueError, "RewardWeights.effort"),
        (lambda: RewardWeights(effort=None), TypeError, "RewardWeights.effort"),
    ],
    ids=lambda v: v if isinstance(v, str) else "",
)
def test_issue_cases_are_rejected_naming_the_field(build_bad, exc, field):
    with pytest.raises(exc, match=rf"\b{field}\b"):
        build_bad()


def test_path_gains_message_reads_as_specified():
    with pytest.raises(ValueError) as err:
        PENG.replace(path_gains=(math.nan, math.nan))
    assert str(err.value) == "Scenario.path_gains must be two positive finite numbers, got (nan, nan)"


# ----------------------------------------------------------------------------- helpers, for env kwargs


@pytest.mark.parametrize(
    "call, exc",
    [
        (lambda: V.real("dt", True, positive=True), TypeError),
        (lambda: V.real("dt", np.bool_(False), positive=True), TypeError),
        (lambda: V.real("dt", "0.1", positive=True), TypeError),
        (lambda: V.real("dt", None, positive=True), TypeError),
        (lambda: V.real("dt", 0.0, positive=True), ValueError),
        (lambda: V.real("duration", math.inf, positive=True), ValueError),
        (lambda: V.real("x", math.nan, finite=False), ValueError),
        (lambda: V.real("x", 10**400), ValueError),
        (lambda: V.real("rho1", 1.0, lo=0, hi=1, lo_open=True, hi_open=True), ValueError),
        (lambda: V.real("w", -1e-300, nonneg=True), ValueError),
        (lambda: V.real("x", 5.0, lo=1.0, hi=4.0), ValueError),
        (lambda: V.integer("n_vessels", 2.7, 1, 16), TypeError),
        (lambda: V.integer("n_vessels", 3.0, 1, 16), TypeError),
        (lambda: V.integer("n_vessels", True, 1, 16), TypeError),
        (lambda: V.integer("n_vessels", "3", 1, 16), TypeError),
        (lambda: V.integer("n_vessels", 17, 1, 16), ValueError),
        (lambda: V.integer("n_vessels", np.int64(0), 1, 16), ValueError),
        (lambda: V.vector("sensor_noise", (math.nan, 0.0), 2, nonneg=True), ValueError),
        (lambda: V.vector("sensor_noise", (math.inf, 0.0), 2, nonneg=True), ValueError),
        (lambda: V.vector("sensor_noise", 0.01, 2, nonneg=True), TypeError),
        (lambda: V.vector("sensor_noise", np.zeros((1, 2)), 2, nonneg=True), ValueError),
        (lambda: V.choice("disturbance", "tsunami", ("none", "sinusoid")), ValueError),
        (lambda: V.choice("disturbance", 3, ("none", "sinusoid")), TypeError),
        (lambda: V.choice("disturbance", ["none"], ("none", "sinusoid")), TypeError),
        (lambda: V.flag("residual", 1), TypeError),
        (lambda: V.string("name", 3), TypeError),
        (lambda: V.array("eta", [[0.0, 0.0]], (None, 3)), ValueError),
        (lambda: V.array("eta", [[0.0, 0.0, 0.0], [1.0, 2.0]], (None, 3)), ValueError),
        (lambda: V.array("eta", [[True, False, True]], (None, 3)), TypeError),
        (lambda: V.array("eta", [["a", "b", "c"]], (None, 3)), TypeError),
        (lambda: V.array("eta", [[0.0, math.inf, 0.0]], (None, 3)), ValueError),
        (lambda: V.array("eta", np.zeros((0, 3)), (None, 3), min_rows=1), ValueError),
        (lambda: V.integers("leader", (0, 1.0)), TypeError),
    ],
)
def test_helpers_classify_bad_input(call, exc):
    with pytest.raises(exc) as err:
        call()
    assert type(err.value) is exc  # exactly one of the two, never both or another
    assert str(err.value).split(" ")[0].split("[")[0] in ("dt", "duration", "x", "rho1", "w", "n_vessels",
                                                          "sensor_noise", "disturbance", "residual", "name", "eta",
                                                          "leader", "unknown")


def test_helpers_return_plain_python_values():
    assert V.real("dt", np.float32(0.1)) == float(np.float32(0.1)) and type(V.real("dt", np.float32(0.1))) is float
    assert V.real("dt", np.array(0.25)) == 0.25
    assert V.real("x", math.inf, finite=False) == math.inf
    assert V.real("x", 4.0, lo=1.0, hi=4.0) == 4.0
    assert V.integer("n", np.int64(5)) == 5 and type(V.integer("n", np.int64(5))) is int
    assert V.integer("n", None, optional=True) is None
    v = V.vector("v", np.array([1, 2, 3], dtype=np.int32), 3)
    assert v == (1.0, 2.0, 3.0) and all(type(x) is float for x in v)
    assert V.choice("kind", np.str_("none"), ("none", "sinusoid")) == "none"
    assert type(V.choice("kind", np.str_("none"), ("none", "sinusoid"))) is str
    assert V.flag("residual", np.bool_(True)) is True
    src = np.ones((2, 3), dtype=np.float32)
    a = V.array("eta", src, (None, 3))
    assert a.dtype == np.float64 and not a.flags.writeable and src.flags.writeable
    assert V.integers("leader", np.array([3, 0])) == (3, 0)


# ----------------------------------------------------------------------------- cross-field rules


@SETTINGS
@given(st.lists(_finite(1e-3, 1e3), min_size=4, max_size=4, unique=True))
def test_radii_must_be_strictly_increasing(r):
    kw = dict(zip(("R", "R_bar", "R_m", "R_bar_m"), r), detection=2e3)  # (covering every R_bar_m drawn)
    if r == sorted(r):
        radii = Radii(**kw)
        assert radii.vector().tolist() == [*r, 1.0, 2e3]
    else:
        with pytest.raises(ValueError, match=r"Radii must satisfy 0 < R < R_bar < R_m < R_bar_m"):
            Radii(**kw)


def test_the_detection_radius_covers_what_the_potentials_act_on():
    """The potentials act on measured poses: a detection radius below the connectivity limit (or the obstacle
    margin) would let a vessel's law react to a vessel it neither senses nor hears from."""
    assert Radii(detection=6.0).detection == 6.0
    for kw in ({"detection": 5.99}, {"detection": 7.0, "obstacle_margin": 7.5}):
        with pytest.raises(ValueError, match="Radii.detection .* must be at least the connectivity limit"):
            Radii(**kw)
    with pytest.raises(ValueError, match="Radii.detection"):
        gym.make("ASVFormationResidual-v0", scenario_overrides={"radii": {"detection": 3.0}})


@pytest.mark.parametrize("field", ["R", "R_bar", "R_m", "R_bar_m", "obstacle_margin", "detection"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_radii_fields_positive_finite(field, value):
    with pytest.raises(ValueError, match=rf"Radii\.{field}\b"):
        Radii(**{field: value})


@SETTINGS
@given(st.tuples(_finite(-1e-9, 1e-9), _finite(-1e-9, 1e-9)))
def test_path_direction_too_short_is_rejected(d):
    if math.hypot(*d) > 1e-9:
        return
    with pytest.raises(ValueError, match=r"Path\.direction must be non-zero"):
        Path(direction=d)


@SETTINGS
@given(st.tuples(_finite(-1e3, 1e3), _finite(-1e3, 1e3)).filter(lambda d: math.hypot(*d) > 1e-9))
def test_path_direction_long_enough_gives_a_finite_unit_normal(d):
    pp = Path(direction=d).vector()
    n = pp[6:8]
    assert np.all(np.isfinite(pp))
    assert abs(math.hypot(*n) - 1.0) < 1e-12
    assert abs(n[0] * d[0] + n[1] * d[1]) <= 1e-12 * math.hypot(*d)  # normal to the direction
    assert n[0] * d[1] - n[1] * d[0] < 0  # left of it: d x n > 0


@SETTINGS
@given(_finite(-5, 5), _finite(-5, 5), _finite(-1, 1), _finite(0, 500))
def test_sinusoid_scale_accepted_iff_it_stays_positive(p0, p1, p2, t):
    offsets = np.zeros((2, 3))
    if p0 - abs(p1) > 0:
        f = Formation(offsets=offsets, scale="sinusoid", params=(p0, p1, p2))
        a, _ = formation_scale(f.vector(), t)
        assert a > 0 and a == pytest.approx(p0 + p1 * math.sin(p2 * t), rel=1e-12, abs=1e-12)
    else:
        with pytest.raises(ValueError, match=r"Formation\.params"):
            Formation(offsets=offsets, scale="sinusoid", params=(p0, p1, p2))


@pytest.mark.parametrize("p0", [0.0, -1.0])
def test_constant_scale_must_be_positive(p0):
    with pytest.raises(ValueError, match=r"Formation\.params"):
        Formation(offsets=np.zeros((2, 3)), scale="constant", params=(p0, 0.0, 0.0))


@pytest.mark.parametrize(
    "kw, exc, field",
    [
        (dict(params=(math.nan, 0, 0)), ValueError, "Formation.params"),
        (dict(params=(1.0, 0.0)), ValueError, "Formation.params"),
        (dict(params="abc"), TypeError, "Formation.params"),
        (dict(scale="exponential"), ValueError, "Formation.scale"),
        (dict(scale=1), TypeError, "Formation.scale"),
        (dict(offsets=np.zeros((2, 2))), ValueError, "Formation.offsets"),
        (dict(offsets=np.zeros((0, 3))), ValueError, "Formation.offsets"),
        (dict(offsets=[[0.0, math.nan, 0.0]]), ValueError, "Formation.offsets"),
        (dict(offsets=[["a", "b", "c"]]), TypeError, "Formation.offsets"),
    ],
)
def test_formation_fields(kw, exc, field):
    kw = {"offsets": np.zeros((2, 3)), "scale": "peng2020", **kw}
    with pytest.raises(exc, match=rf"{field}\b"):
        Formation(**kw)


def test_peng2020_formation_ignores_params_but_they_must_be_finite():
    f = Formation(offsets=np.zeros((2, 3)), scale="peng2020", params=(-3, 7, 0))
    assert f.params == (-3.0, 7.0, 0.0) and f.scale_at(0.0) == formation_scale(np.array([1.0, 0, 0, 0]), 0.0)


def test_disturbance_kind():
    with pytest.raises(ValueError, match=r"unknown disturbance kind 'tsunami'.*Disturbance\.kind"):
        Disturbance(kind="tsunami")
    with pytest.raises(TypeError, match=r"Disturbance\.kind"):
        Disturbance(kind=None)


@pytest.mark.parametrize(
    "kw, exc, field",
    [
        (dict(name=5), TypeError, "Scenario.name"),
        (dict(path=(0.0, 0.0)), TypeError, "Scenario.path"),
        (dict(radii={"R": 1.0}), TypeError, "Scenario.radii"),
        (dict(sensor=None), TypeError, "Scenario.sensor"),
        (dict(vessel="cybership3"), ValueError, "Scenario.vessel"),
        (dict(vessel=None), TypeError, "Scenario.vessel"),
        (dict(edges=((0, 1), (0, 2.0), (2, 4))), TypeError, "Scenario.edges"),
        (dict(edges=((0, 1), (0, 2, 3), (2, 4))), ValueError, "Scenario.edges"),
        (dict(edges=((0, 1), (0, True), (2, 4))), TypeError, "Scenario.edges"),
        (dict(edges="01"), TypeError, "Scenario.edges"),
        (dict(leader=(0, 3.0)), TypeError, "Scenario.leader"),
        (dict(leader=(0, 0, 3)), ValueError, "leader"),
        (dict(leader=3), TypeError, "Scenario.leader"),
        (dict(initial_eta=np.full((5, 3), np.nan)), ValueError, "Scenario.initial_eta"),
        (dict(initial_eta=np.zeros((0, 3))), ValueError, "Scenario.initial_eta"),
        (dict(initial_nu=[[math.inf, 0, 0]] * 5), ValueError, "Scenario.initial_nu"),
        (dict(obstacles=[[23.0, 35.0, math.nan]]), ValueError, "Scenario.obstacles"),
        (dict(obstacles=[[23.0, 35.0, 0.0]]), ValueError, "obstacle radii must be positive"),
        (dict(obstacles=[[23.0, 35.0]]), ValueError, "Scenario.obstacles"),
    ],
)
def test_scenario_fields(kw, exc, field):
    with pytest.raises(exc, match=rf"{field}\b"):
        PENG.replace(**kw)


def test_scenario_normalises_indices_and_arrays():
    sc = PENG.replace(edges=[np.array([0, 1]), [np.int64(0), 2], (2, 4)], leader=np.array([3, 0]),
                      obstacles=[], initial_nu=np.zeros((5, 3), np.float32))
    assert sc.edges == ((0, 1), (0, 2), (2, 4)) and all(type(i) is int for e in sc.edges for i in e)
    assert sc.leader == (0, 3) and all(type(i) is int for i in sc.leader)
    assert sc.obstacles.shape == (0, 3) and sc.initial_nu.dtype == np.float64
    for a in (sc.initial_eta, sc.initial_nu, sc.obstacles, sc.formation.offsets):
        assert a.dtype == np.float64 and not a.flags.writeable


def test_config_dataclasses_stay_hashable_and_compare_by_value():
    assert ControlParams(K1=[0.2, 0.2, 0.2], K2=np.array([129.0, 169.0, 13.8])) == ControlParams()
    assert hash(ControlParams(K1=[0.2, 0.2, 0.2])) == hash(ControlParams())
    assert hash(Disturbance(sigma=[0.2, 0.2, 0.1])) == hash(Disturbance())
    assert Path(origin=np.array([3.0, 3.0]), direction=[np.float32(0.5), 0]) == Path(direction=(0.5, 0.0))
    assert RewardWeights(formation=np.int64(1)) == RewardWeights()
    json.dumps([dataclasses.asdict(x) for x in (ControlParams(K1=[1, 2, 3]), RewardWeights(), Sensor(period=np.float32(0.5)))])


def test_paper_defaults_are_stored_unchanged():
    sc = make_scenario("peng2020")
    assert sc.path.vector().tolist() == [3.0, 3.0, 0.09, 0.09, 0.0, 0.0, -0.09 / math.hypot(0.09, 0.09),
                                         0.09 / math.hypot(0.09, 0.09)]
    assert sc.path_gains == (10.0, 10.0) and sc.u_s == 2.0 and sc.duration == 250.0
    assert ControlParams().vector().tolist() == [0.2, 0.2, 0.2, 1.0, 1.0, 129.0, 169.0, 13.8, 20.0, 10.0, 1.0, 1.0, 0.5,
                                                 2 * 0.5 / 1.5, 0.0, 0.0, 0.0]  # no link prediction, measured poses,
    # no dead reckoning


# ----------------------------------------------------------------------------- JSON round trip


def assert_same_scenario(a: Scenario, b: Scenario):
    for f in dataclasses.fields(Scenario):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert isinstance(y, np.ndarray) and y.dtype == np.float64 and not y.flags.writeable, f.name
            np.testing.assert_array_equal(x, y, err_msg=f.name)
            assert x.shape == y.shape, f.name
        elif isinstance(x, Formation):
            assert x.scale == y.scale and x.params == y.params, f.name
            np.testing.assert_array_equal(x.offsets, y.offsets)
        else:
            assert x == y, f.name
            assert type(x) is type(y), f.name


def _json_round_trip(sc):
    d = sc.to_dict()
    text = json.dumps(d, allow_nan=False)  # plain JSON, no NaN/inf
    return Scenario.from_dict(json.loads(text))


@pytest.mark.parametrize("name", ["peng2020", "peng2020-saturated"])
def test_json_round_trip_of_the_papers_scenarios(name):
    sc = make_scenario(name)
    back = _json_round_trip(sc)
    assert_same_scenario(sc, back)
    assert back.path.vector().tolist() == sc.path.vector().tolist()
    assert back.formation.vector().tolist() == sc.formation.vector().tolist()


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10**6), st.integers(1, 8))
def test_json_round_trip_of_random_scenarios(seed, n):
    sc = make_scenario("random", seed=seed, n_vessels=n)
    assert_same_scenario(sc, _json_round_trip(sc))


def test_json_round_trip_of_every_non_default_field():
    sc = PENG.replace(
        name="custom", initial_nu=np.full((5, 3), 0.1), u_s=1.5, duration=33.0, vessel="cybership2",
        sensor=Sensor(position_noise=0.01, heading_noise=0.002, period=0.05),
        mismatch=Mismatch(mass_scale=1.2, damping_scale=0.8), actuator_limits=(2.0, 2.0, 1.5),
        disturbance=Disturbance(kind="gauss_markov", scale=0.7, sigma=(0.1, 0.2, 0.05), tau_c=12.0, bias=(0.1, -0.1, 0)),
        radii=Radii(R=0.9, R_bar=1.9, R_m=5.5, R_bar_m=6.5, obstacle_margin=1.5, detection=12.0),
        path=Path(origin=(1.0, 2.0), direction=(0.1, 0.05), amplitude=4.0, omega=0.05), path_gains=(5.0, 20.0),
    )
    d = sc.to_dict()
    assert set(d) == {f.name for f in dataclasses.fields(Scenario)}
    assert d["sensor"] == {"position_noise": 0.01, "heading_noise": 0.002, "period": 0.05}
    assert d["edges"] == [[0, 1], [0, 2], [2, 4]] and d["initial_nu"] == [[0.1] * 3] * 5
    assert_same_scenario(sc, _json_round_trip(sc))


def test_from_dict_rejects_unknown_keys_and_accepts_instances():
    d = PENG.to_dict()
    with pytest.raises(ValueError, match=r"Scenario has no field\(s\) \['speed'\]"):
        Scenario.from_dict({**d, "speed": 3.0})
    with pytest.raises(ValueError, match=r"Scenario\.sensor has no field\(s\) \['noise'\]"):
        Scenario.from_dict({**d, "sensor": {"noise": 0.1}})
    with pytest.raises(TypeError, match=r"Scenario"):
        Scenario.from_dict([("name", "x")])
    with pytest.raises(ValueError, match=r"Sensor\.period"):
        Scenario.from_dict({**d, "sensor": {"period": -1.0}})
    sc = Scenario.from_dict({**d, "sensor": Sensor(position_noise=0.01), "radii": {}})
    assert sc.sensor.position_noise == 0.01 and sc.radii == Radii()
