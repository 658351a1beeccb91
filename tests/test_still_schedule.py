"""`gain_action` (the inverse of `gain_factors`) and `still_gains`, the rule-based gain schedule.

Checked against independent computations: the factors the env applies (its gain_scale), the
analytic a_dot of the peng2020 pattern (zero after 210 s), a vessel whose formation offset is zero,
and the rule applied by hand through the action.
"""

import math

import gymnasium as gym
import numpy as np
import pytest

import asv_envs  # noqa: F401  (registers the ids)
from asv_envs.sim.fleet_sim import check_gain_range, gain_action, gain_factors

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


def test_still_gains_rejects_bad_values_and_other_modes():
    for bad in [(1.0, 1.0), (0.0, 1.0, 1.0), (float("nan"), 1.0, 1.0), "abc", (-1.0, 2.0, 1.0), (True, 3.0, 1.0), 0.7,
                ("1", "2", "0.5")]:  # numbers only: a string is refused, not parsed
        with pytest.raises(ValueError, match="still_gains"):
            gym.make("ASVFormationGainScheduled-v0", disable_env_checker=True, still_gains=bad)
    with pytest.raises(ValueError, match="still_gains applies only"):
        gym.make("ASVFormationResidual-v0", disable_env_checker=True, still_gains=(0.7, 3.0, 1.0))


def _gain_run(steps, action_fn, **kw):
    env = gym.make("ASVFormationGainScheduled-v0", disable_env_checker=True, scenario="peng2020-saturated",
                   gain_range=RANGE, dt=0.5, control_dt=0.005, **kw)
    u = env.unwrapped
    obs, info = env.reset(seed=0)
    n, d = u.n_vessels, u.obs_dim
    scales, etas, ts = [], [], []
    for k in range(steps):
        obs_before = obs.reshape(n, d).copy()
        obs, _, term, trunc, info = env.step(action_fn(obs_before, u).reshape(env.action_space.shape))
        scales.append(u.sim.state.gain_scale[0].copy())
        etas.append(u.sim.state.eta[0].copy())
        ts.append(info["t"])
        if term or trunc:
            break
    env.close()
    return np.array(scales), np.array(etas), np.array(ts), u


def _rate_cols(u):
    start, _, names = u.sim.obs_layout["self"]
    return [start + names.index("offset_rate_x"), start + names.index("offset_rate_y")]


def test_still_gains_switch_at_the_static_line():
    """peng2020: a_dot = 0 from 210 s (spec), so the vessels with a nonzero offset take the factors from the
    first observation after 210 s and not before, the vessel with a zero offset from the start."""
    zero = lambda o, u: np.zeros((u.n_vessels, 3), np.float32)  # noqa: E731
    scales, _, ts, u = _gain_run(460, zero, still_gains=(0.7, 3.0, 1.0))
    zero_offset = np.all(u.scenario.formation.offsets[:, :2] == 0.0, axis=1)  # the pattern's centre vessel
    assert zero_offset.tolist() == [True, False, False, False, False]
    on = (scales != 1.0).any(axis=2)  # (steps, N)
    np.testing.assert_allclose(scales[on], np.tile([0.7, 3.0, 1.0], (on.sum(), 1)), rtol=1e-15)
    np.testing.assert_array_equal(scales[~on], 1.0)
    assert on[:, zero_offset].all()
    first = ts[np.argmax(on[:, ~zero_offset], axis=0)] - 0.5  # the time of the observation that switched it
    # the first observation at or after 210 s (a_dot = -0.006 (t - 210) before; the step grid may put it at 210 s
    # or, by rounding, one agent step later); not before
    assert ((first > 210.0 - 1e-9) & (first < 210.5 + 1e-9)).all() and len(set(first.round(9))) == 1


def test_still_gains_multiply_the_action_and_equal_the_rule_by_hand():
    """A constant action with the rule = by hand, the same action times the factors where the observed
    offset rate is 0 (the gain_action of the product; float32 actions: 1e-6)."""
    a = np.array([0.3, -0.2, 0.1], np.float32)
    const = lambda o, u: np.tile(a, (u.n_vessels, 1))  # noqa: E731
    s_rule, e_rule, _, u = _gain_run(60, const, still_gains=(0.7, 1.5, 1.0))
    f_a = gain_factors(a.astype(np.float64), check_gain_range(RANGE))

    def by_hand(o, u):
        still = (o[:, _rate_cols(u)] == 0.0).all(axis=1)
        return np.where(still[:, None], gain_action(f_a * [0.7, 1.5, 1.0], RANGE), a).astype(np.float32)

    s_hand, e_hand, _, _ = _gain_run(60, by_hand)
    np.testing.assert_allclose(s_rule[:, 0], np.tile(f_a * [0.7, 1.5, 1.0], (60, 1)), rtol=1e-12)
    np.testing.assert_allclose(s_rule[:, 1:], np.tile(f_a, (60, 4, 1)), rtol=1e-12)
    np.testing.assert_allclose(s_hand, s_rule, rtol=1e-6)
    np.testing.assert_allclose(e_hand, e_rule, rtol=0, atol=1e-5)
    assert np.abs(e_rule - _gain_run(60, const)[1]).max() > 1e-4  # the rule moves the fleet


def _bench():
    import pathlib
    import sys

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "baselines"))
    import benchmark

    return benchmark


def test_benchmark_schedule_controller_equals_an_independent_rollout():
    """`reference-filtered-still` in the benchmark: the same episode as the gain-scheduling env on the
    filter-controller driven by hand, the factors' action where the observed offset rate is exactly 0
    (float32 actions: 1e-6 m)."""
    import dataclasses

    bm = _bench()
    ctrl = next(c for c in bm.builtin_controllers() if c.name == "reference-filtered-still")
    assert ctrl.kind == "zero" and ctrl.interface["still_gains"] == bm.STILL_FACTORS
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
    np.testing.assert_allclose(res["traj"]["formation_error"][1:], np.array(errs), rtol=0, atol=1e-6)  # [0]: reset


def test_still_gains_go_through_the_gain_filter_and_skip_inactive_fleets():
    """The rule's factors are the filter's target (first order in log): after one agent step from 1 the factor is
    exp(k log f), k = 1 - exp(-dt / tau); a fleet left out of the step keeps its factors."""
    from asv_envs.config import EnvConfig

    cfg = EnvConfig(scenario="peng2020-saturated", residual=True, residual_mode="gains", gain_range=RANGE,
                    gain_filter=2.0, still_gains=(0.5, 4.0, 2.0), dt=0.5)
    sim = cfg.build_sim(n_fleets=3)
    sim.reset(np.random.default_rng(0))
    a = np.zeros((3, sim.N, 3))
    sim.step(a, np.random.default_rng(1), active=np.array([True, False, True]))
    k = -math.expm1(-sim.dt / 2.0)
    want = np.exp(k * np.log([0.5, 4.0, 2.0]))
    for b in (0, 2):  # the centre vessel (offset 0) is still; the others move at t = 0
        np.testing.assert_allclose(sim.state.gain_scale[b, 0], want, rtol=1e-12)
        np.testing.assert_array_equal(sim.state.gain_scale[b, 1:], 1.0)
    np.testing.assert_array_equal(sim.state.gain_scale[1], 1.0)


def test_still_gains_round_trip_through_policy_interface():
    bm = _bench()

    class P:  # what load_policy returns, as far as the benchmark reads it
        env_id = "ASVFormationGainScheduled-v0"
        env_kwargs = {"scenario": "peng2020-saturated", "residual_mode": "gains", "still_gains": [0.7, 3.0, 1.0],
                      "gain_range": RANGE}

    iface = bm._policy_interface(P())
    assert iface["still_gains"] == [0.7, 3.0, 1.0] and iface["residual_mode"] == "gains"
    env = gym.make(P.env_id, disable_env_checker=True, **{k: v for k, v in iface.items() if k != "residual"})
    np.testing.assert_array_equal(env.unwrapped.sim.still_gains, [0.7, 3.0, 1.0])
    env.close()


@pytest.mark.parametrize("col", [0, 1])
def test_still_gains_need_both_rate_entries_zero(col):
    """Either entry of the offset rate nonzero (x or y) keeps the vessel off the rule: an `any` in place of
    `all`, or one entry read, fails here."""
    from asv_envs.config import EnvConfig

    sim = EnvConfig(scenario="peng2020-saturated", residual=True, residual_mode="gains", gain_range=RANGE,
                    still_gains=(0.5, 4.0, 2.0), dt=0.5).build_sim(n_fleets=1)
    sim.reset(np.random.default_rng(0))
    start, _, names = sim.obs_layout["self"]
    cols = [start + names.index("offset_rate_x"), start + names.index("offset_rate_y")]
    assert (sim.obs[0, 0, cols] == 0.0).all()  # the centre vessel: still
    sim.obs[0, 0, cols[col]] = 0.25  # as if its offset moved along one axis
    sim.step(np.zeros((1, sim.N, 3)), np.random.default_rng(1))
    np.testing.assert_array_equal(sim.state.gain_scale[0], 1.0)


def _train_script():
    """training/train.py as a module (the training scripts are not a package)."""
    import pathlib
    import sys

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "training"))
    import train

    return train


def test_train_script_passes_still_gains_to_the_env_config_which_refuses_them_outside_gains():
    from asv_envs.config import EnvConfig

    train_script = _train_script()
    cfg = {**train_script.DEFAULTS, "residual": True, "residual_mode": "gains", "still_gains": [0.7, 3.0, 1.0]}
    kw = train_script.env_kwargs_for(cfg, training=False)
    assert kw["still_gains"] == [0.7, 3.0, 1.0]
    assert EnvConfig(residual=True, **kw).still_gains == (0.7, 3.0, 1.0)  # (the env id sets residual)
    for bad, msg in (({"residual": False}, "needs residual=True"),  # not silently dropped
                     ({"residual": False, "residual_mode": "force"}, "still_gains applies only"),
                     ({"residual": True, "residual_mode": "force"}, "still_gains applies only")):
        with pytest.raises(ValueError, match=msg):
            EnvConfig(residual=bad["residual"], **train_script.env_kwargs_for({**cfg, **bad}, training=False))


@pytest.mark.parametrize("flag, value, msg", [
    ("gain_range", [[0.5, 2], [0.5, 2], [0.5, 2]], "gain_range applies only"),
    ("gain_filter", 1.0, "gain_filter applies only"),
    ("residual_mode", "gains", "needs residual=True"),
])
def test_train_script_never_drops_a_gains_flag_without_residual(flag, value, msg):
    from asv_envs.config import EnvConfig

    train_script = _train_script()
    gains = {"residual": True, "residual_mode": "gains"}
    kw = train_script.env_kwargs_for({**train_script.DEFAULTS, **gains, flag: value}, training=False)
    assert kw[flag] == value  # with --residual and the gains mode: passed on as given
    EnvConfig(residual=True, **kw)
    cfg = {**train_script.DEFAULTS, flag: value}  # no --residual: the config names the flag instead of ignoring it
    with pytest.raises(ValueError, match=msg):
        EnvConfig(residual=cfg["residual"], **train_script.env_kwargs_for(cfg, training=False))
