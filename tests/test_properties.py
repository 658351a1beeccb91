"""Property tests: any constructor kwargs, scenario overrides, reset options and actions either
fail with a clear ValueError / TypeError and change nothing, or give finite, bounded outputs.

"Change nothing" is checked on every array of the simulator (`FleetSim.arrays()`) and on the
random generators' states. "Bounded" means: observations within [-10, 10] (the documented
clip), rewards finite and at least the documented lower bound, the sum of the maximal
penalties of every term (see `lower_bound`).

Crash-prone cases (large sizes, huge forces) run in a subprocess, so a segfault in a kernel
fails the test instead of killing the test run. The default run of this file takes well under
a minute; heavier variants are marked slow (`pytest -m slow`).
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from asv_envs.adapters.gymnasium_env import ASVFormationEnv
from asv_envs.adapters.pettingzoo_env import ASVFormationParallelEnv
from asv_envs.config import EnvConfig
from asv_envs.task.presets import make_scenario
from asv_envs.task.reward import EFFORT_CAP, FORMATION_CAP, PATH_CAP, RewardWeights

OBS_BOUND = 10.0
FAST = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                       HealthCheck.function_scoped_fixture])
FEW = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                      HealthCheck.function_scoped_fixture])
HEAVY = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
CLEAR = (ValueError, TypeError)
NAN, INF = float("nan"), float("inf")


def lower_bound(w: RewardWeights, n_vessels: int) -> float:
    """Least per-vessel reward per step: every capped term at its cap, all incident edges broken, every flag."""
    return -(w.formation * FORMATION_CAP + w.path * PATH_CAP + w.effort * EFFORT_CAP + w.collision + w.obstacle
             + w.edge * max(n_vessels - 1, 0) + w.divergence + w.proximity + w.clearance + w.stretch)


def check_outputs(sim, obs, reward):
    obs = np.asarray(obs, dtype=np.float64)
    assert np.all(np.isfinite(obs)) and np.abs(obs).max(initial=0.0) <= OBS_BOUND
    r = np.asarray(reward, dtype=np.float64)
    assert np.all(np.isfinite(r))
    assert np.all(r >= lower_bound(sim.reward_weights, sim.N) - 1e-9)
    for k, v in sim.arrays().items():  # the state stays finite too (inf only where it means "none")
        if v.dtype.kind == "f" and not k.startswith(("task.limits", "state.stats", "task.duration", "task.scale_cap")):
            assert np.all(np.isfinite(v)), k


def assert_unchanged(before: dict, after: dict):
    assert before.keys() == after.keys()
    for k in before:
        np.testing.assert_array_equal(before[k], after[k], err_msg=f"{k} changed by a rejected call")


# ------------------------------------------------------------------------------ value strategies

BAD_REALS = [0, -1, NAN, INF, -INF, True, "x", None, [0.1], 1e300]
KWARG_VALUES = {
    "scenario": ["peng2020", "peng2020-saturated", "random", "bogus", 3, None],
    "n_vessels": [1, 2, 3, 7, 9, np.int64(4), 0, -2, 2.7, True, "5"],
    "dt": [0.1, 0.05, 0.2, np.float64(0.1), 0.1 + 1e-12, 0.0123, *BAD_REALS],
    "control_dt": [0.005, 0.01, 0.025, *BAD_REALS],
    "max_vessels": [1, 2, 5, 8, 12, np.int64(3), 0, -1, 4097, 2.5, True],
    "max_obstacles": [0, 1, 4, 6, np.int64(2), -1, -10, 4097, 3.0, True],
    "residual": [True, False, 1, 0, "yes", None, 2],
    "residual_scale": [0.5, 0.0, 1.0, (0.1, 0.2, 0.3), np.float32(0.25), -1, NAN, INF, (1, 2), "ab"],
    "sensor_noise": [None, (0.01, 0.001), (0.0, 0.0), 0.01, (NAN, 0.0), (0.0, INF), (-1.0, 0.0), "ab", (1e6, 1e6)],
    "sensor_period": [None, 0.005, 0.01, 0.05, 0.0123, INF, 0, -1, NAN, "x", 1e300],
    "mismatch": [None, (1.2, 0.8), (0.5, 2.0), 0, (0, 1), (INF, 1), (1,), (NAN, 1), "ab", (1e-3, 1e3)],  # 1e-300: HUGE_BUGS
    "disturbance": [None, "none", "sinusoid", "gauss_markov", "bogus", 3, {"kind": "gauss_markov", "sigma": (0.1, 0.1, 0.1)},
                    {"kind": "sinusoid", "scale": -1}, {"kind": "sinusoid", "scale": 1e3}, {"kind": "none", "foo": 1}],
    "actuator_limits": [None, "none", "scenario", (2, 2, 1.5), (0.1, 0.1, 0.1), (0, 1, 1), "bogus", (NAN, 1, 1), (1, 1)],
    "action_scale": [None, (1, 1, 1), (2.0, 2.0, 1.5), (50.0, 50.0, 10.0), (0, 1, 1), (INF, 1, 1), (-1, 1, 1), 2.0],
    "reward_weights": [None, {"formation": 2.0}, {"edge": 0.0}, {"collision": -1.0}, {"bogus": 1.0}, "x"],
    "control_params": [None, {"omega": 5.0}, {"K2": [20, 20, 2]}, {"rho1": 1.5}, {"omega": NAN}, 3],
    "render_mode": [None, "rgb_array", "bogus"],
}


# what a keyword applies only with: n_vessels to random scenarios, residual_scale to the residual envs
NEEDS = {"n_vessels": {"scenario": "random"}, "residual_scale": {"residual": True}}


def _accepted_alone(k, v) -> bool:
    try:
        EnvConfig.from_kwargs(**{k: v, **NEEDS.get(k, {})})
        return True
    except CLEAR:
        return False


GOOD_VALUES = {k: [v for v in vs if _accepted_alone(k, v)] for k, vs in KWARG_VALUES.items()}


@st.composite
def env_kwargs(draw, keys=tuple(KWARG_VALUES), max_keys=5):
    """Up to max_keys keywords; in two examples of three every value is one EnvConfig accepts on its own
    (so combinations are exercised), else any value, bad ones included."""
    chosen = draw(st.lists(st.sampled_from(keys), max_size=max_keys, unique=True))
    pool = GOOD_VALUES if draw(st.integers(0, 2)) else KWARG_VALUES
    kw = {k: draw(st.sampled_from(pool[k])) for k in chosen}
    if pool is GOOD_VALUES:
        for k in set(kw) & set(NEEDS):
            kw.update(NEEDS[k])
    if draw(st.integers(0, 19)) == 0:
        kw["bogus_keyword"] = 1
    return kw


def actions_for(rng, n, kind):
    return rng.uniform(-1.5, 1.5, (n, 3)) if kind == "random" else np.full((n, 3), {"zero": 0.0, "max": 1.0}[kind])


# --------------------------------------------------------------------------------- constructors


@FAST
@given(kw=env_kwargs(), seed=st.integers(0, 2**31 - 1), act=st.sampled_from(["zero", "random", "max"]))
def test_gym_constructor_kwargs_fail_clearly_or_run_bounded(kw, seed, act):
    try:
        cfg = EnvConfig.from_kwargs(**kw)
    except CLEAR:
        event("rejected by EnvConfig")
        with pytest.raises(CLEAR):
            ASVFormationEnv(**kw)
        return
    assert EnvConfig.from_json(json.loads(json.dumps(cfg.to_json()))) == cfg  # JSON round trip of anything accepted
    try:
        env = ASVFormationEnv(**kw)
    except CLEAR:  # rejected when the simulator is built (e.g. a sensor period that is not a multiple)
        return
    rng = np.random.default_rng(seed)
    try:
        obs, info = env.reset(seed=seed)
    except CLEAR as e:  # a random draw the overrides make infeasible: the message names them
        assert "scenario_overrides" in str(e) or "Scenario" in str(e)
        return
    event("ran")
    sim = env.unwrapped.sim
    check_outputs(sim, obs, [0.0])
    for _ in range(3):
        obs, r, term, trunc, info = env.step(actions_for(rng, env.n_vessels, act).reshape(-1))
        check_outputs(sim, obs, r)
        assert isinstance(term, bool) and isinstance(trunc, bool)
        if term or trunc:
            break
    env.close()


@FEW
@given(kw=env_kwargs(keys=("scenario", "n_vessels", "max_vessels", "max_obstacles", "residual", "sensor_noise",
                           "mismatch", "disturbance", "actuator_limits", "action_scale"), max_keys=4),
       seed=st.integers(0, 2**31 - 1))
def test_parallel_env_kwargs_fail_clearly_or_run_bounded(kw, seed):
    try:
        env = ASVFormationParallelEnv(**kw)
    except CLEAR:
        event("rejected")
        return
    event("ran")
    try:
        obs, infos = env.reset(seed=seed)
    except CLEAR:
        return
    sim = env.sim
    check_outputs(sim, np.array(list(obs.values())), [0.0])
    rng = np.random.default_rng(seed)
    for _ in range(2):
        obs, rew, term, trunc, infos = env.step({a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents})
        check_outputs(sim, np.array(list(obs.values())), list(rew.values()))
        if not env.agents:
            break


VEC_VALUES = {"n_fleets": [1, 2, 3, 1, 2, np.int64(2), 0, -1, 2.5, True, "2"],
              "seed": [0, 7, None, 0, 7, np.int64(3), -5, -1, 2**63, 1.5, "x"],
              "stagger": [True, False]}


@FEW
@given(vkw=st.fixed_dictionaries({}, optional={k: st.sampled_from(v) for k, v in VEC_VALUES.items()}),
       kw=env_kwargs(keys=("scenario", "n_vessels", "residual", "max_obstacles", "sensor_noise", "disturbance"),
                     max_keys=3))
def test_vec_env_kwargs_fail_clearly_or_run_bounded(vkw, kw):
    from asv_envs.adapters.sb3_vec_env import FleetVecEnv

    try:
        venv = FleetVecEnv(**vkw, **kw)
    except CLEAR:
        event("rejected")
        return
    event("ran")
    obs = venv.reset()
    assert obs.shape == (venv.num_envs, venv.obs_dim)
    check_outputs(venv.sim, obs, [0.0])
    rng = np.random.default_rng(0)
    for _ in range(2):
        obs, rew, done, infos = venv.step(rng.uniform(-1, 1, (venv.num_envs, 3)).astype(np.float32))
        check_outputs(venv.sim, obs, rew)
        assert len(infos) == venv.num_envs and done.shape == (venv.num_envs,)


# ----------------------------------------------------------------------------- scenario overrides

OVERRIDE_VALUES = {
    "u_s": [1.0, 0.5, 10.0, 0, -1, INF, NAN, "x"],
    "duration": [10.0, 0.15, 1e4, 0, INF, NAN, -5],
    "obstacles": [[], [[10.0, 40.0, 1.0]], [[0.0, 0.0, 2.0]], [[1, 2]], [[1, 2, -1]], [[NAN, 0, 1]],
                  [[20.0 + 3 * k, 30.0, 1.0] for k in range(6)]],
    "path_gains": [(10.0, 10.0), (1.0, 0.1), (NAN, 1.0), "ab", (1.0,), (-10.0, 10.0), (INF, 1.0)],
    "radii": [{"detection": 30.0}, {"R": 0.5, "R_bar": 1.5}, {"R": 3.0}, {"detection": 0.0}, {"bogus": 1.0}],
    "sensor": [{"position_noise": 0.05}, {"period": 0.02}, {"period": 0.0123}, {"heading_noise": -1.0}],
    "actuator_limits": [(1.0, 1.0, 1.0), None, (0.0, 1.0, 1.0), (1.0, 1.0)],
    "vessel": ["cybership2", "cybership2_2004", "bogus"],
    "name": ["renamed"],
    "bogus_field": [1],
    "initial_nu": [np.full((5, 3), 0.1), np.zeros((4, 3)), np.full((5, 3), NAN)],
}


@FAST
@given(ov=st.dictionaries(st.sampled_from(sorted(OVERRIDE_VALUES)), st.none(), max_size=3).flatmap(
    lambda keys: st.fixed_dictionaries({k: st.sampled_from(OVERRIDE_VALUES[k]) for k in keys})),
    scenario=st.sampled_from(["peng2020", "random"]), seed=st.integers(0, 1000))
def test_scenario_overrides_fail_clearly_or_run_bounded(ov, scenario, seed):
    if scenario == "random":
        ov = {k: v for k, v in ov.items() if k != "initial_nu"}
    try:
        env = ASVFormationEnv(scenario=scenario, scenario_overrides=ov)
    except CLEAR as e:
        # the message names an override, the part or field at fault, or the scenario check that failed
        names = {*ov, "Radii", "Sensor", "Scenario", "obstacle", "sensor period", "scenario_overrides"}
        assert any(k.lower() in str(e).lower() for k in names), str(e)
        event("rejected")
        return
    try:
        obs, _ = env.reset(seed=seed)
    except CLEAR as e:
        assert "scenario_overrides" in str(e), str(e)
        return
    event("ran")
    check_outputs(env.unwrapped.sim, obs, [0.0])
    for _ in range(2):
        obs, r, term, trunc, _ = env.step(np.zeros(3 * env.n_vessels))
        check_outputs(env.unwrapped.sim, obs, r)
        if term or trunc:
            break


# ---------------------------------------------------------------------------------- reset options

_ENVS = {}


def shared_env(kind):
    """One env per kind for the whole module (hypothesis reuses it across examples)."""
    if kind not in _ENVS:
        _ENVS[kind] = {"gym": lambda: ASVFormationEnv(), "gym-res": lambda: ASVFormationEnv(residual=True),
                       "pz": lambda: ASVFormationParallelEnv(residual=True),
                       "gym-random": lambda: ASVFormationEnv(scenario="random", n_vessels=5)}[kind]()
    return _ENVS[kind]


def _rng_state(env):
    return copy.deepcopy((env.unwrapped if hasattr(env, "unwrapped") else env)._np_random.bit_generator.state)


PEN = make_scenario("peng2020")


@st.composite
def pose_option(draw, name):
    kind = draw(st.sampled_from(["near", "jitter", "far", "nan", "shape", "str", "list", "huge", "int"]))
    base = PEN.initial_eta if name == "eta" else np.zeros((5, 3))
    if kind == "near":
        return base + draw(st.floats(-0.2, 0.2))
    if kind == "jitter":
        return base + np.array(draw(st.lists(st.floats(-3, 3), min_size=15, max_size=15))).reshape(5, 3)
    if kind == "far":
        return base + draw(st.sampled_from([1e5, 1e5 + 1, 1e7, -1e7, 9.99, 10.0]))
    if kind == "nan":
        a = base.copy()
        a[draw(st.integers(0, 4)), draw(st.integers(0, 2))] = draw(st.sampled_from([NAN, INF, -INF]))
        return a
    if kind == "shape":
        return np.zeros(draw(st.sampled_from([(4, 3), (5, 2), (15,), (5, 3, 1), ()])))
    if kind == "str":
        return np.full((5, 3), "a")
    if kind == "list":
        return base.tolist()
    if kind == "huge":
        return np.full((5, 3), 1e308)
    return base.astype(np.int64)


SCENARIO_OPTIONS = [None, PEN, make_scenario("peng2020-saturated"), make_scenario("peng2020", u_s=1.0),
                    make_scenario("peng2020", vessel="cybership2_2004", obstacles=[[10, 40, 1.0]]),
                    make_scenario("random", seed=3, n_vessels=6), make_scenario("random", seed=4, n_vessels=5),
                    make_scenario("peng2020", obstacles=[[20.0 + 3 * k, 30.0, 1.0] for k in range(7)]),
                    "peng2020", 3]


@FAST
@given(kind=st.sampled_from(["gym", "gym-res", "pz", "gym-random"]),
       opts=st.fixed_dictionaries({}, optional={"eta": pose_option("eta"), "nu": pose_option("nu"),
                                                "scenario": st.sampled_from(SCENARIO_OPTIONS)}),
       seed=st.one_of(st.none(), st.integers(0, 2**31 - 1)), steps=st.integers(0, 2))
def test_reset_options_fail_clearly_and_change_nothing_or_run_bounded(kind, opts, seed, steps):
    env = shared_env(kind)
    env.reset(seed=11)
    sim = env.unwrapped.sim if hasattr(env, "unwrapped") else env.sim
    zero = np.zeros(15) if kind != "pz" else None
    for _ in range(steps):  # a state that is not the reset state
        env.step(zero) if kind != "pz" else env.step({a: np.zeros(3, np.float32) for a in env.agents})
    before, rng_before = sim.arrays(), _rng_state(env)
    try:
        out = env.reset(seed=seed, options=opts)
    except CLEAR:
        event("rejected")
        assert_unchanged(before, sim.arrays())
        assert _rng_state(env) == rng_before
        return
    event("ran")
    obs = out[0] if kind != "pz" else np.array(list(out[0].values()))
    check_outputs(sim, obs, [0.0])
    if opts.get("eta") is not None:
        np.testing.assert_array_equal(sim.state.eta[0], np.asarray(opts["eta"], dtype=np.float64))
    if kind != "pz":
        obs, r, *_ = env.step(np.full(3 * env.n_vessels, 0.5))
    else:
        obs, r, *_ = env.step({a: np.full(3, 0.5, np.float32) for a in env.agents})
        obs, r = np.array(list(obs.values())), list(r.values())
    check_outputs(sim, obs, r)


# ------------------------------------------------------------------------------------------ actions

ACTION_DTYPES = ["float64", "float32", "float16", "int64", "int8", "uint8", "bool", "complex128", "str", "object",
                 "datetime64[s]"]


@st.composite
def action_array(draw, shape):
    """Half the time a valid action (real dtype, right shape, finite; out-of-range values are clipped),
    else one broken in one way: dtype, shape or a non-finite entry."""
    n = int(np.prod(shape))
    vals = np.array(draw(st.lists(st.floats(-3.0, 3.0), min_size=n, max_size=n))).reshape(shape)
    how = draw(st.sampled_from(["valid", "valid", "valid", "dtype", "shape", "nonfinite"]))
    if how == "valid":
        dtype = draw(st.sampled_from(["float64", "float32", "float16", "int64", "int8"]))
        return vals.astype(dtype) if dtype[0] != "i" else np.round(vals).astype(dtype)
    if how == "dtype":
        dtype = draw(st.sampled_from(["bool", "complex128", "str", "object", "datetime64[s]", "uint8"]))
        if dtype == "object":
            return np.full(shape, None, dtype=object)
        if dtype == "uint8":  # an unsigned action is real: accepted (values 0..3 are clipped to 1)
            return np.abs(np.round(vals)).astype(np.uint8)
        return np.zeros(shape, dtype=dtype)
    if how == "shape":
        shp = draw(st.sampled_from([shape[::-1], (n + 3,), (), (1, *shape), (n - 1,)]))
        return np.zeros(shp)
    a = vals.copy()
    a.flat[draw(st.integers(0, n - 1))] = draw(st.sampled_from([NAN, INF, -INF]))
    return a


@FAST
@given(kind=st.sampled_from(["gym", "gym-res", "pz"]), data=st.data())
def test_actions_fail_clearly_and_change_nothing_or_run_bounded(kind, data):
    env = shared_env(kind)
    env.reset(seed=5)
    sim = env.unwrapped.sim if hasattr(env, "unwrapped") else env.sim
    if kind == "pz":
        action = {a: data.draw(action_array((3,))) for a in env.agents}
        if data.draw(st.booleans()):
            action.pop("asv_2")
        if data.draw(st.integers(0, 9)) == 0:
            action["asv_99"] = np.zeros(3)
    else:
        action = data.draw(action_array((5, 3)) if data.draw(st.booleans()) else action_array((15,)))
    before, rng_before = sim.arrays(), _rng_state(env)
    try:
        out = env.step(action)
    except CLEAR:
        event("rejected")
        assert_unchanged(before, sim.arrays())
        assert _rng_state(env) == rng_before
        return
    event("ran")
    obs, r = (out[0], out[1]) if kind != "pz" else (np.array(list(out[0].values())), list(out[1].values()))
    check_outputs(sim, obs, r)


@FEW
@given(data=st.data())
def test_vec_env_actions_fail_clearly_and_change_nothing_or_run_bounded(data):
    from asv_envs.adapters.sb3_vec_env import FleetVecEnv

    if "vec" not in _ENVS:
        _ENVS["vec"] = FleetVecEnv(n_fleets=2, seed=0, residual=True)
    venv = _ENVS["vec"]
    venv.reset()
    action = data.draw(action_array((venv.num_envs, 3)))
    before = venv.sim.arrays()
    rngs = copy.deepcopy([venv._step_rng.bit_generator.state] + [g.bit_generator.state for g in venv._fleet_rngs])
    try:
        obs, rew, done, infos = venv.step(action)
    except CLEAR:
        assert_unchanged(before, venv.sim.arrays())
        assert rngs == [venv._step_rng.bit_generator.state] + [g.bit_generator.state for g in venv._fleet_rngs]
        return
    check_outputs(venv.sim, obs, rew)


# ------------------------------------------------------------------------------ crash-prone cases

CHILD = textwrap.dedent("""
    import json, sys, numpy as np
    from asv_envs.adapters.gymnasium_env import ASVFormationEnv
    from asv_envs.task.reward import EFFORT_CAP, FORMATION_CAP, PATH_CAP
    cases = json.loads(sys.argv[1])
    for kw, steps, act in cases:
        print("CASE", json.dumps(kw), flush=True)
        try:
            env = ASVFormationEnv(**kw)
            obs, _ = env.reset(seed=0)
        except (ValueError, TypeError) as e:
            print("REJECTED", type(e).__name__, str(e)[:200], flush=True)
            continue
        w, n = env.unwrapped.sim.reward_weights, env.n_vessels
        lb = -(w.formation * FORMATION_CAP + w.path * PATH_CAP + w.effort * EFFORT_CAP + w.collision
               + w.obstacle + w.edge * max(n - 1, 0) + w.divergence + w.proximity + w.clearance + w.stretch)
        assert np.all(np.isfinite(obs)) and np.abs(obs).max() <= 10.0
        for _ in range(steps):
            obs, r, term, trunc, info = env.step(np.full(3 * n, act))
            assert np.all(np.isfinite(obs)) and np.abs(obs).max() <= 10.0, "observation"
            assert np.isfinite(r) and r >= lb - 1e-9, ("reward", r, lb)
            if term or trunc:
                break
        print("OK", flush=True)
""")


def run_child(cases, timeout=300):
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-c", CHILD, json.dumps(cases)], capture_output=True, text=True,
                       timeout=timeout, env=env)
    assert p.returncode == 0, f"child exited {p.returncode}:\n{p.stdout[-2000:]}\n{p.stderr[-3000:]}"
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith(("OK", "REJECTED"))]
    assert len(lines) == len(cases), p.stdout
    return lines


CRASH_CASES = [
    ({"action_scale": [1e300, 1e300, 1e300], "actuator_limits": "none"}, 3, 1.0),
    ({"action_scale": [1e9, 1e9, 1e9], "actuator_limits": "none", "residual": True}, 3, -1.0),
    ({"max_vessels": 1, "max_obstacles": 0}, 2, 0.5),
    ({"max_vessels": 300, "max_obstacles": 300}, 2, 0.5),
    ({"scenario": "random", "n_vessels": 1}, 3, 1.0),
    ({"scenario": "random", "n_vessels": 40, "max_vessels": 2}, 2, 0.3),
    ({"dt": 50.0, "control_dt": 0.01}, 1, 1.0),
    ({"sensor_noise": [1e6, 1e6]}, 2, 0.0),
    ({"sensor_noise": [0.01, 0.01], "sensor_period": 0.05, "residual": True}, 3, 0.0),
    ({"disturbance": {"kind": "gauss_markov", "sigma": [1e6, 1e6, 1e6]}}, 3, 0.0),
    ({"disturbance": {"kind": "sinusoid", "scale": 1e12}}, 3, 0.0),
    ({"mismatch": [1e-6, 1e6]}, 3, 1.0),
    ({"mismatch": [1e6, 1e-6]}, 3, 1.0),
    ({"scenario_overrides": {"u_s": 1e-300}}, 2, 0.0),
    ({"scenario_overrides": {"u_s": 1e300}}, 2, 0.0),
    ({"scenario_overrides": {"radii": {"detection": 1e300}}}, 2, 0.0),
    ({"reward_weights": {"formation": 1e300, "collision": 1e300}}, 2, 0.0),
    ({"control_params": {"omega": 1e6, "gamma": 1e6}, "residual": True}, 2, 0.0),
]


def test_crash_prone_cases_in_a_subprocess():
    lines = run_child(CRASH_CASES)
    for (kw, _, _), ln in zip(CRASH_CASES, lines):
        if ln.startswith("REJECTED"):
            assert ln.split()[1] in ("ValueError", "TypeError")


@pytest.mark.slow
def test_crash_prone_large_fleets_in_a_subprocess():
    cases = [({"scenario": "random", "n_vessels": 1024, "max_vessels": 8}, 2, 0.5),
             ({"max_vessels": 4096, "max_obstacles": 4096}, 2, 0.5),
             ({"dt": 500.0, "control_dt": 0.005}, 1, 1.0)]
    run_child(cases, timeout=1200)


@pytest.mark.slow
@HEAVY
@given(kw=env_kwargs(max_keys=8), seed=st.integers(0, 2**31 - 1), act=st.sampled_from(["zero", "random", "max"]))
def test_gym_constructor_kwargs_heavy(kw, seed, act):
    test_gym_constructor_kwargs_fail_clearly_or_run_bounded.hypothesis.inner_test(kw, seed, act)


# huge but finite values: rejected by the validators' bounds (0.1.0 accepted them and gave NaN / -inf outputs)
HUGE_BUGS = [
    pytest.param({"scenario_overrides": {"path": {"amplitude": 1e300, "omega": 1e300}}}, id="path-amplitude-omega"),
    pytest.param({"scenario_overrides": {"path": {"origin": [1e300, 0.0], "direction": [1e300, 1e300]}}},
                 id="path-origin-direction",),
    pytest.param({"scenario_overrides": {"formation": {"offsets": [[0, 0, 0], [-1, -1, 0], [1, -1, 0], [-2, 2, 0],
                                                                   [2, -2, 0]],
                                                       "scale": "sinusoid", "params": [1e300, 1e299, 1e300]}}},
                 id="formation-rate"),
    pytest.param({"mismatch": [1e-300, 1e300]}, id="mismatch-underflow",),
    pytest.param({"reward_weights": {"formation": 1e308}}, id="reward-weight"),
]


@pytest.mark.parametrize("kw", HUGE_BUGS)
def test_huge_scenario_values_rejected_or_bounded(kw):
    run_child([(kw, 3, 0.0)])
