"""`gain_action` (the inverse of `gain_factors`) and `StillFormationSchedule`, the rule-based gain schedule.

Checked against independent computations: the factors the env applies (its gain_scale) after an
action of the schedule, the analytic a_dot of the peng2020 pattern (zero after 210 s), and a vessel
whose formation offset is zero.
"""

import math

import gymnasium as gym
import numpy as np
import pytest

import asv_envs  # noqa: F401  (registers the ids)
from asv_envs.control.schedule import StillFormationSchedule
from asv_envs.sim.fleet_sim import check_gain_range, gain_action, gain_factors
from asv_envs.task.observation import observation_layout

RANGE = [[0.5, 2.0], [0.25, 4.0], [0.125, 4.0]]


def test_gain_action_inverts_gain_factors():
    r = check_gain_range(RANGE)
    f = np.array([[0.7, 3.0, 1.0], [0.5, 4.0, 0.125], [2.0, 0.25, 1.7]])
    a = gain_action(f, r)
    np.testing.assert_allclose(gain_factors(a, r), f, rtol=1e-14)
    # independent: log base of the bound taken
    np.testing.assert_allclose(a[0], [-math.log(0.7) / math.log(0.5), math.log(3.0) / math.log(4.0), 0.0], rtol=1e-14)
    np.testing.assert_array_equal(a[1], [-1.0, 1.0, -1.0])


def test_gain_action_with_a_bound_of_one_and_bad_factors():
    r = [[1.0, 2.0], [0.25, 1.0], [1.0, 1.0]]
    np.testing.assert_array_equal(gain_action((1.0, 1.0, 1.0), r), [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(gain_action((2.0, 0.25, 1.0), r), [1.0, -1.0, 0.0])
    for bad in [(3.0, 1.0, 1.0), (1.0, 0.1, 1.0), (float("nan"), 1.0, 1.0), (1.0, 1.0), (0.0, 1.0, 1.0)]:
        with pytest.raises(ValueError, match="gain factors"):
            gain_action(bad, RANGE)


def test_schedule_rejects_bad_arguments():
    with pytest.raises(ValueError, match="gain factors"):
        StillFormationSchedule(RANGE, factors=(4.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="gain_range"):
        StillFormationSchedule([[2.0, 1.0], [1, 1], [1, 1]])
    with pytest.raises(ValueError, match="tol"):
        StillFormationSchedule(RANGE, tol=-1.0)
    with pytest.raises(TypeError, match="tol"):
        StillFormationSchedule(RANGE, tol="0")
    pi = StillFormationSchedule(RANGE)
    with pytest.raises(ValueError, match="observations"):
        pi.predict(np.zeros((5, pi.obs_dim - 1)))


def test_schedule_reads_only_the_own_offset_rate():
    pi = StillFormationSchedule(RANGE, factors=(0.7, 3.0, 1.0), tol=0.01)
    start, _, names = observation_layout(8, 4, residual=True, links=True, gains=True)["self"]
    ix, iy = start + names.index("offset_rate_x"), start + names.index("offset_rate_y")
    obs = np.random.default_rng(0).uniform(-1, 1, (4, 120)).astype(np.float32)
    obs[0, [ix, iy]] = 0.0  # still
    obs[1, [ix, iy]] = (0.005, -0.01)  # within tol
    obs[2, [ix, iy]] = (0.0, 0.02)  # y moves
    obs[3, [ix, iy]] = (0.03, 0.0)  # x moves
    act, state = pi.predict(obs)
    assert state is None and act.dtype == np.float32 and act.shape == (4, 3)
    on = gain_action((0.7, 3.0, 1.0), RANGE).astype(np.float32)
    np.testing.assert_array_equal(act, [on, on, np.zeros(3), np.zeros(3)])
    np.testing.assert_array_equal(pi.predict(obs[0])[0], on)  # one vessel's (d,) observation


def test_schedule_in_the_env_switches_at_the_static_line():
    """peng2020: a_dot = 0 from 210 s (spec), so every vessel with a nonzero offset switches there and not
    before, the vessel with a zero offset always; the env then applies exactly the factors (gain_scale)."""
    env = gym.make("ASVFormationGainScheduled-v0", disable_env_checker=True, scenario="peng2020-saturated",
                   gain_range=RANGE, dt=0.5, control_dt=0.005)
    u = env.unwrapped
    pi = StillFormationSchedule(u.sim.gain_range, factors=(0.7, 3.0, 1.0))
    obs, info = env.reset(seed=0)
    n, d = u.n_vessels, u.obs_dim
    zero_offset = np.all(u.scenario.formation.offsets[:, :2] == 0.0, axis=1)  # the pattern's centre vessel(s)
    assert zero_offset.tolist() == [True, False, False, False, False]
    first = np.full(n, np.nan)
    t = 0.0
    term = trunc = False
    while not (term or trunc):
        act, _ = pi.predict(obs.reshape(n, d))
        on = np.abs(act).sum(axis=1) > 0
        first[np.isnan(first) & on] = t
        obs, _, term, trunc, info = env.step(act.reshape(env.action_space.shape))
        if on.any():  # without a gain filter the factors apply from this step
            np.testing.assert_allclose(u.sim.state.gain_scale[0][on], np.tile([0.7, 3.0, 1.0], (on.sum(), 1)), rtol=1e-6)
        np.testing.assert_array_equal(u.sim.state.gain_scale[0][~on], np.ones(((~on).sum(), 3)))
        t = info["t"]
    env.close()
    np.testing.assert_array_equal(first[zero_offset], 0.0)  # a zero offset never moves: the factors throughout
    # the others from the first observation after 210 s (agent step 0.5 s; a_dot = -0.006 (t - 210) before)
    np.testing.assert_allclose(first[~zero_offset], 210.5, atol=1e-9)


def _bench():
    import pathlib
    import sys

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "baselines"))
    import benchmark

    return benchmark


def test_benchmark_schedule_controller_equals_an_independent_rollout():
    """`reference-filtered-still` in the benchmark: the same episode as the gain-scheduling env on the
    filter-controller driven by hand, the factors where the observed offset rate is exactly 0."""
    import dataclasses

    bm = _bench()
    ctrl = next(c for c in bm.builtin_controllers() if c.name == "reference-filtered-still")
    assert ctrl.kind == "schedule" and ctrl.schedule == bm.STILL_FACTORS
    case = next(c for c in bm.suite_mod.make_suite("default", episodes=1, seed=10000, cases=["noise"]))
    case = dataclasses.replace(case, duration=6.0)
    res = bm.run_episode(case, 10000, ctrl, record=True)
    kw, options = case.episode(10000)
    env = gym.make("ASVFormationGainScheduled-v0", disable_env_checker=True,
                   **{**kw, "gain_range": [list(r) for r in bm.SPECIALIST_GAIN_RANGE], "gain_filter": 1.0,
                      "control_params": bm.filtered_params()})
    obs, info = env.reset(seed=10000, options=options)
    n, d = env.unwrapped.n_vessels, env.unwrapped.obs_dim
    start, _, names = env.unwrapped.sim.obs_layout["self"]
    rate = [start + names.index("offset_rate_x"), start + names.index("offset_rate_y")]
    on = np.array([math.log(0.7) / math.log(0.5) * -1.0, math.log(3.0) / math.log(4.0), 0.0])
    errs, term, trunc = [], False, False
    while not (term or trunc):
        o = obs.reshape(n, d)
        act = np.where((o[:, rate] == 0.0).all(axis=1)[:, None], on, 0.0).astype(np.float32)
        obs, _, term, trunc, info = env.step(act.ravel())
        errs.append(info["formation_error"].copy())
    env.close()
    assert res["metrics"]["success"] == 1
    np.testing.assert_array_equal(res["traj"]["formation_error"][1:], np.array(errs))  # [0]: at the reset
    assert np.ptp(np.array(errs)[:, 0]) > 0.0
