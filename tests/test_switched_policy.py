"""SwitchedGainsPolicy: the roughness statistic, the base conversion, the latch, the spec file."""

import copy
import dataclasses
import json
import math

import numpy as np
import pytest

from asv_envs.adapters.policy_file import Policy, PolicyFileError
from asv_envs.adapters.switched_policy import (
    Expert,
    RoughnessMeter,
    SwitchedGainsPolicy,
    base_log_ratio,
    load_switched,
)
from asv_envs.control import ControlParams
from asv_envs.task.observation import GAIN_LOG_SCALE, RATE_SCALE, observation_layout

TUNED = ControlParams(K1=(0.0881,) * 3, K2=(58.6407, 76.8239, 6.2732), omega=0.7539)
LAY = observation_layout(residual=True, gains=True, sensor=True)
D = LAY["sensor"][1]  # the host env's observation: the sensor block last
PERIOD = LAY["sensor"][0]
RATE_X = LAY["self"][2].index("pose_rate_x")
LOG_OMEGA = LAY["gains"][0] + LAY["gains"][2].index("log_gain_omega")


def _linear_gains_policy(W, b, base=None, gain_range=None):
    """A per-vessel gains policy a = W obs + b (one identity layer, no normalisation)."""
    kw = {"residual_mode": "gains", "gain_filter": 1.0}
    if base is not None:
        kw["control_params"] = {k: list(v) if isinstance(v, tuple) else v
                                for k, v in dataclasses.asdict(base).items() if k in ("omega", "K1", "K2")}
    if gain_range is not None:
        kw["gain_range"] = gain_range
    meta = {"format_version": 2, "env_id": "ASVFormationGainScheduled-v0", "env_kwargs": kw, "algo": None,
            "actor": {"activations": ["identity"], "squash": False}, "obs_norm": None}
    return Policy(meta, {"W0": np.asarray(W, dtype=np.float64), "b0": np.asarray(b, dtype=np.float64)})


def test_base_log_ratio_of_the_paper_over_the_tuned_gains():
    r = base_log_ratio(ControlParams(), TUNED)
    assert r[0] == pytest.approx(math.log(20.0 / 0.7539), rel=1e-12)
    assert r[1] == pytest.approx(math.log(0.2 / 0.0881), rel=1e-12)
    assert r[2] == pytest.approx(np.mean(np.log(np.array([129.0, 169.0, 13.8]) / [58.6407, 76.8239, 6.2732])), rel=1e-12)
    assert np.array_equal(base_log_ratio(TUNED, TUNED), np.zeros(3))


def test_base_log_ratio_refuses_a_K2_that_is_not_one_factor_of_the_hosts():
    odd = dataclasses.replace(TUNED, K2=(58.6407, 2 * 76.8239, 6.2732))
    with pytest.raises(ValueError, match="K2 .* not the host's .* times one factor"):
        base_log_ratio(odd, TUNED)


def test_roughness_is_the_rms_of_the_pose_rate_proxys_step_changes():
    rng = np.random.default_rng(1)
    rates = rng.standard_normal((12, 3, 2))  # steps, vessels, (x, y) in observation units
    m = RoughnessMeter()
    for r in rates:
        obs = np.zeros((3, D))
        obs[:, RATE_X:RATE_X + 2] = r
        m.update(obs)
    d = np.diff(rates[1:] * RATE_SCALE, axis=0)  # the reset observation (step 0) is not counted
    assert m.count == 10
    assert np.allclose(m.value, np.sqrt((d ** 2).sum(axis=2).mean(axis=0)), rtol=1e-12)


def test_a_law_expert_asks_for_its_base_on_the_hosts_gains():
    host = SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.1,
                               host_kwargs={"control_params": TUNED})
    f = host.clean.factors(np.zeros((2, D)), host._ratio["paper"])
    assert np.allclose(f * [0.7539, 0.0881, 58.6407], [[20.0, 0.2, 129.0]] * 2, rtol=1e-5)
    assert np.array_equal(host.rough.factors(np.zeros((2, D)), host._ratio["tuned"]), np.ones((2, 3)))


def test_an_expert_reads_its_own_base_and_its_factors_move_to_the_hosts():
    W = np.zeros((3, LAY["gains"][1]))  # an expert reads the layout up to the gains block
    W[0, LOG_OMEGA] = 1.0  # its omega action is the log-omega entry it reads
    pol = _linear_gains_policy(W, [0.0, 0.25, 0.0], base=ControlParams(), gain_range=[[0.25, 4], [0.5, 2], [0.5, 2]])
    sw = SwitchedGainsPolicy(Expert("tuned", TUNED), Expert.of_policy("p", pol), threshold=0.1,
                             host_kwargs={"control_params": TUNED})
    r = sw._ratio["p"]
    host_log = np.array([0.2, -0.1])  # the host's log(omega factor) / log 16 on two vessels
    obs = np.zeros((2, D))
    obs[:, LOG_OMEGA] = host_log
    f = sw.clean.factors(obs, r)
    a = np.clip(host_log - r[0] / GAIN_LOG_SCALE, -1, 1)  # what it reads: its own base's log factor (= its action)
    own = np.where(a >= 0, 4.0 ** a, 0.25 ** (-a))
    assert np.allclose(f[:, 0], own * 20.0 / 0.7539, rtol=1e-6)  # float32 actions
    assert np.allclose(f[:, 1], 2.0 ** 0.25 * 0.2 / 0.0881, rtol=1e-6)


def _obs_with_rates(rates):
    obs = np.zeros((len(rates), D))
    obs[:, RATE_X] = rates
    return obs


def test_the_switch_latches_at_the_gate_per_vessel_and_stays():
    sw = SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.5,
                             gate_time=1.0, host_kwargs={"control_params": TUNED, "dt": 0.1})
    assert sw.gate_steps == 10
    rough_paper = math.log(20.0 / 0.7539) / math.log(sw.gain_range[0, 1])  # the host action of the paper's omega
    for k in range(10):  # t = 0 .. 0.9 s
        a = sw.predict(_obs_with_rates([0.0, 4.0 * (k % 2)]))  # vessel 1 alternates: step changes 2 m/s
        assert (sw.choice == -1).all() and np.array_equal(a, np.zeros((2, 3)))  # the rough law until the gate
    a = sw.predict(_obs_with_rates([0.0, 0.0]))  # t = 1 s: the gate
    assert sw.choice.tolist() == [1, 0]
    assert sw.roughness[0] == 0.0 and sw.roughness[1] == pytest.approx(2.0)
    assert a[0, 0] == pytest.approx(rough_paper, rel=1e-12) and np.array_equal(a[1], np.zeros(3))
    for _ in range(5):  # vessel 1 is smooth now, vessel 0 rough: the latch holds
        sw.predict(_obs_with_rates([40.0 * (_ % 2), 0.0]))
    assert sw.choice.tolist() == [1, 0]
    sw.reset()
    assert sw.choice is None and sw.meter.steps == 0


def test_the_switch_refuses_a_changed_fleet_without_reset():
    sw = SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.5,
                             host_kwargs={"control_params": TUNED})
    sw.predict(np.zeros((3, D)))
    with pytest.raises(ValueError, match="call reset"):
        sw.predict(np.zeros((4, D)))
    assert sw.meter.steps == 1  # the refused call changed nothing


@pytest.mark.parametrize("kw, err, match", [({"threshold": -1.0}, ValueError, "threshold"),
                                            ({"threshold": True}, TypeError, "threshold"),
                                            ({"threshold": "0.1"}, TypeError, "threshold"),
                                            ({"threshold": float("nan")}, ValueError, "threshold"),
                                            ({"period_threshold": -0.1}, ValueError, "period_threshold"),
                                            ({"period_threshold": 0.0}, ValueError, "period_threshold"),
                                            ({"gate_time": 0.0}, ValueError, "gate_time")])
def test_bad_switch_parameters_are_refused(kw, err, match):
    args = {"threshold": 0.1, "gate_time": 5.0} | kw
    with pytest.raises(err, match=match):
        SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), host_kwargs={"control_params": TUNED},
                            **args)


def test_the_host_env_runs_the_clean_law_with_the_papers_gains(tmp_path):
    """End to end: a law switch in its host env; after the gate the clean vessels' applied gains
    converge to the paper's (the env's gain filter, 1 s), the rough ones stay at the tuned law's."""
    spec = {"format": "asv-envs-switched-gains", "version": 1, "gate_time": 2.0, "threshold": 1e9,
            "rough": {"law": {"omega": 0.7539, "K1": [0.0881] * 3, "K2": [58.6407, 76.8239, 6.2732]}},
            "clean": {"law": {}}}
    p = tmp_path / "laws.switch.json"
    p.write_text(json.dumps(spec))
    sw = load_switched(p)
    env = sw.make_env(scenario="peng2020-saturated")
    obs, _ = env.reset(seed=0)
    sw.reset()
    n = env.unwrapped.n_vessels
    for _ in range(200):  # 20 s
        obs, *_ = env.step(sw.predict(obs.reshape(n, -1)))
    g = env.unwrapped.sim.state.gain_scale[0]
    assert (sw.choice == 1).all()
    assert np.allclose(g * [0.7539, 0.0881, 58.6407], [20.0, 0.2, 129.0], rtol=1e-5)


@pytest.mark.parametrize("change, match", [
    (lambda s: s.update(format="other"), "not a asv-envs-switched-gains spec"),
    (lambda s: s.update(rough={"policy": "../x.zip"}), "file name in the spec's folder"),
    (lambda s: s.update(rough={"policy": "a.zip", "law": {}}), "must be"),
    (lambda s: s.update(threshold="0.1"), "threshold"),
    (lambda s: s.update(clean={"law": {"omega": -1.0}}), "law"),
])
def test_bad_spec_files_are_refused(tmp_path, change, match):
    spec = {"format": "asv-envs-switched-gains", "version": 1, "gate_time": 2.0, "threshold": 0.1,
            "rough": {"law": {}}, "clean": {"law": {}}}
    change(spec)
    p = tmp_path / "bad.switch.json"
    p.write_text(json.dumps(spec))
    with pytest.raises(PolicyFileError, match=match):
        load_switched(p)


def test_a_slow_receiver_keeps_the_rough_expert_however_smooth():
    sw = SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.5, gate_time=0.5,
                             period_threshold=0.05, host_kwargs={"control_params": TUNED, "dt": 0.1})
    obs = np.zeros((3, D))
    obs[:, PERIOD] = [0.005, 0.1, 0.05]  # the last at the threshold: clean (rough only above it)
    for _ in range(6):
        sw.predict(obs)
    assert sw.choice.tolist() == [1, 0, 1]
    assert sw.fix_period.tolist() == [0.005, 0.1, 0.05]


def test_an_observation_without_the_sensor_block_is_refused():
    sw = SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.5,
                             host_kwargs={"control_params": TUNED})
    assert sw.env_kwargs["sensor_obs"] is True
    with pytest.raises(ValueError, match="sensor_obs=True"):
        sw.predict(np.zeros((2, LAY["gains"][1])))
    assert sw.meter.steps == 0 and sw.choice is None


TAU = [LAY["gains"][0] + k for k in range(3)]
TAU_REF = [LAY["reference"][0] + LAY["reference"][2].index("tau_ref_u") + k for k in range(3)]


def test_the_actuation_statistics_against_a_direct_computation():
    rng = np.random.default_rng(4)
    ref = rng.uniform(-2, 2, (8, 2, 3))  # steps, vessels, (surge, sway, yaw) / action scale
    tau = np.clip(ref, -1, 1) + rng.normal(0, 0.1, ref.shape)
    tau[:, 1, 1] = 0.0  # vessel 1 without sway force
    m = RoughnessMeter()
    for k in range(8):
        obs = np.zeros((2, D))
        obs[:, TAU], obs[:, TAU_REF] = tau[k], ref[k]
        m.update(obs)
    t, r = tau[1:], ref[1:]  # the reset observation is not counted
    mis = np.minimum(abs(t - r), abs(t - np.clip(r, -1, 1)))[..., [0, 2]]
    assert np.allclose(m.mismatch, np.sqrt((mis ** 2).mean(axis=(0, 2))), rtol=1e-12)
    sway = np.sqrt((t[..., 1] ** 2).sum(axis=0) / (np.clip(r[..., 1], -1, 1) ** 2).sum(axis=0))
    assert np.allclose(m.sway_ratio, sway, rtol=1e-12) and m.sway_ratio[1] == 0.0


def _gate(sw, obs, steps):
    for _ in range(steps):
        sw.predict(obs)
    return sw.choice.tolist()


def test_an_unswayed_vessel_takes_the_third_expert_and_a_mismatched_one_the_rough():
    sw = SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.5, gate_time=0.3,
                             mismatch_threshold=0.1, unswayed=Expert("paper-x2", dataclasses.replace(
                                 ControlParams(), omega=40.0)), host_kwargs={"control_params": TUNED, "dt": 0.1})
    obs = np.zeros((3, D))
    obs[:, TAU_REF] = [0.5, 0.5, 0.5]
    obs[:, TAU] = [[0.5, 0.5, 0.5], [0.5, 0.0, 0.5], [0.2, 0.5, 0.5]]  # a force box; no sway; allocation lag
    assert _gate(sw, obs, 5) == [1, 2, 0]
    a = sw.predict(obs)
    assert gain_factors_of(a[1], sw.gain_range)[0] == pytest.approx(40.0 / 0.7539, rel=1e-9)
    forced = SwitchedGainsPolicy(sw.rough, sw.clean, threshold=0.5, gate_time=0.3, unswayed=sw.unswayed,
                                 force="clean", host_kwargs={"control_params": TUNED, "dt": 0.1})
    assert _gate(forced, obs, 5) == [1, 1, 1]
    with pytest.raises(ValueError, match="force"):
        SwitchedGainsPolicy(sw.rough, sw.clean, threshold=0.5, force="unswayed", host_kwargs={"control_params": TUNED})


def gain_factors_of(action, gain_range):
    from asv_envs.sim.fleet_sim import gain_factors

    return gain_factors(np.asarray(action, dtype=np.float64), gain_range)


def test_a_spec_with_an_unknown_field_is_refused(tmp_path):
    p = tmp_path / "x.switch.json"
    p.write_text(json.dumps({"format": "asv-envs-switched-gains", "version": 1, "threshold": 0.1,
                             "rough": {"law": {}}, "clean": {"law": {}}, "treshold": 0.2}))
    with pytest.raises(PolicyFileError, match="unknown field.*treshold"):
        load_switched(p)


def _laws(**kw):
    return SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.5,
                               host_kwargs={"control_params": TUNED, **kw.pop("host", {})}, **kw)


def test_a_host_with_other_slots_reads_its_own_columns():
    """max_obstacles=6 moves the gains block: the force-box mismatch must still be exactly 0."""
    sw = _laws(gate_time=0.5, host={"max_obstacles": 6})
    env = sw.make_env(scenario="peng2020-saturated")
    obs, _ = env.reset(seed=1)
    sw.reset()
    n = env.unwrapped.n_vessels
    for _ in range(8):
        obs, *_ = env.step(sw.predict(obs.reshape(n, -1)))
    assert sw.cols.tau[0] == env.unwrapped.obs_layout["gains"][0] == 108  # 100 with the default 4 obstacle slots
    assert np.array_equal(sw.mismatch, np.zeros(n)) and (sw.sway_ratio > 0.5).all()


def test_a_nan_observation_is_refused_and_changes_nothing():
    sw = _laws()
    obs = np.zeros((2, D))
    sw.predict(obs)
    obs[1, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        sw.predict(obs)
    assert sw.meter.steps == 1


def test_an_expert_trained_on_another_interface_is_refused():
    W = np.zeros((3, LAY["gains"][1]))
    pol = _linear_gains_policy(W, [0.0, 0.0, 0.0], base=ControlParams())
    pol.env_kwargs["dt"] = 0.2
    with pytest.raises(ValueError, match="dt=0.2"):
        SwitchedGainsPolicy(Expert("tuned", TUNED), Expert.of_policy("p", pol), threshold=0.1,
                            host_kwargs={"control_params": TUNED})
    wide = _linear_gains_policy(np.zeros((3, D)), [0.0, 0.0, 0.0], base=ControlParams())
    with pytest.raises(ValueError, match=f"reads {D} entries"):
        SwitchedGainsPolicy(Expert("tuned", TUNED), Expert.of_policy("p", wide), threshold=0.1,
                            host_kwargs={"control_params": TUNED})


def test_a_gate_under_two_agent_steps_and_interface_overrides_are_refused():
    with pytest.raises(ValueError, match="two agent steps"):
        _laws(gate_time=0.1)
    with pytest.raises(ValueError, match="interface"):
        _laws().make_env(scenario="peng2020", dt=0.2)


def test_a_spec_reads_only_regular_files_in_its_own_folder(tmp_path):
    import os

    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "a.zip").write_bytes(b"x")
    d = tmp_path / "specs"
    d.mkdir()
    (d / "a.zip").symlink_to(outside / "a.zip")
    spec = {"format": "asv-envs-switched-gains", "version": 1, "threshold": 0.1,
            "rough": {"policy": "a.zip"}, "clean": {"law": {}}}
    (d / "s.switch.json").write_text(json.dumps(spec))
    with pytest.raises(PolicyFileError, match="regular file in the spec's folder"):
        load_switched(d / "s.switch.json")
    os.mkfifo(d / "fifo.switch.json")
    with pytest.raises(PolicyFileError, match="not a regular file"):
        load_switched(d / "fifo.switch.json")


def test_a_specs_gain_filter_is_validated_and_only_for_a_law_host(tmp_path):
    spec = {"format": "asv-envs-switched-gains", "version": 1, "threshold": 0.1, "gain_filter": -3.0,
            "rough": {"law": {}}, "clean": {"law": {}}}
    p = tmp_path / "g.switch.json"
    p.write_text(json.dumps(spec))
    with pytest.raises(PolicyFileError, match="gain_filter"):
        load_switched(p)


def test_a_rough_policy_without_a_recorded_gain_filter_keeps_its_own():
    """train.py records gain_filter only when it is not 0: the host then runs the policy's 0, not 1 s."""
    pol = _linear_gains_policy(np.zeros((3, LAY["gains"][1])), [0.0, 0.0, 0.0], base=ControlParams())
    pol.env_kwargs.pop("gain_filter")
    sw = SwitchedGainsPolicy(Expert.of_policy("p", pol), Expert("tuned", TUNED), threshold=0.1)
    assert sw.env_kwargs["gain_filter"] == 0.0


def test_task_keywords_pass_make_env_and_a_host_with_still_gains_is_refused():
    env = _laws().make_env(scenario="peng2020", actuator_limits="none", sensor_period=0.1)
    assert env.unwrapped.sim.task.meas_every[0] == 20
    with pytest.raises(ValueError, match="still_gains"):
        _laws(host={"still_gains": (0.7, 3.0, 1.0)})


def test_fit_thresholds_finds_the_cut_a_direct_search_finds():
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / "training" / "fit_switch.py"
    spec = importlib.util.spec_from_file_location("fit_switch", path)
    fit = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fit)
    rng = np.random.default_rng(3)
    r = np.array([0.1, 0.2, 0.5, 0.6])
    eps = [_ep([x], {"rough": 1.0 + (x < 0.3) * rng.uniform(0.5, 1), "clean": 1.0 + (x > 0.3) * rng.uniform(0.5, 1)})
           for x in r]
    (thr, pthr, mthr, rthr), cost = fit.fit_thresholds(eps)
    assert thr == pytest.approx(0.35) and pthr is None and mthr is None and rthr is None and cost == pytest.approx(4.0)
    direct = min(sum(e["cost"]["clean" if e["r"] <= t else "rough"] for e in eps) for t in (0.0, 0.15, 0.35, 0.55, 2.2))
    assert cost == pytest.approx(direct)
    assert [fit.choose(e, thr, pthr, mthr) for e in eps] == ["clean", "clean", "rough", "rough"]


def _ep(r, cost, p=0.005, m=0.0, s=1.0):
    """A fit episode whose vessels have roughness r (list), the other statistics alike."""
    n = len(r)
    return {"r": float(np.mean(r)), "p": p, "m": m, "s": s, "cost": cost,
            "vessels": {"r": [float(x) for x in r], "p": [p] * n, "m": [m] * n, "s": [s] * n}}


def _fit_module():
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / "training" / "fit_switch.py"
    spec = importlib.util.spec_from_file_location("fit_switch", path)
    fit = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fit)
    return fit


def test_fit_with_a_mid_side_finds_the_band_a_brute_force_search_finds():
    fit = _fit_module()
    rng = np.random.default_rng(7)
    r = np.array([0.01, 0.02, 0.05, 0.06, 0.3, 0.4])  # clean, clean, mid, mid, rough, rough: each side cheapest there
    best = np.array([1, 1, 3, 3, 0, 0])
    eps = []
    for x, b in zip(r, best):
        cost = {s: 1.0 + rng.uniform(0.2, 1.0) for s in ("rough", "clean", "mid")}
        cost[("rough", "clean", "unswayed", "mid")[b]] = 1.0
        eps.append(_ep([x], cost))
    (thr, pthr, mthr, rthr), cost = fit.fit_thresholds(eps)
    assert (thr, rthr) == (pytest.approx(0.035), pytest.approx(0.18)) and cost == pytest.approx(6.0)
    cands = [0.0, 0.015, 0.035, 0.055, 0.18, 0.35, 1.8]

    def side(x, t, u):
        return "rough" if x > u else ("mid" if x > t else "clean")
    direct = min(sum(e["cost"][side(e["r"], t, u)] for e in eps) for t in cands for u in cands if u >= t)
    assert cost == pytest.approx(direct)
    assert [fit.choose(e, thr, pthr, mthr, rthr) for e in eps] == ["clean", "clean", "mid", "mid", "rough", "rough"]
    spec = fit.spec_of({"rough": {"law": {}}, "clean": {"law": {}}, "mid": {"law": {}}}, 5.0, (thr, pthr, mthr, rthr))
    assert spec["rough_threshold"] == rthr and spec["mid"] == {"law": {}}


def test_latch_with_a_mid_band():
    from asv_envs.adapters.switched_policy import latch

    r = np.array([0.01, 0.05, 0.2, 0.05, 0.05, 0.05])
    p = np.array([0.005, 0.005, 0.005, 0.1, 0.005, 0.005])
    m = np.array([0.0, 0.0, 0.0, 0.0, 0.5, 0.0])
    s = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.0])
    codes = latch(r, p, m, s, 0.03, 0.05, 0.2, True, rough_threshold=0.1)
    assert codes.tolist() == [1, 3, 0, 0, 0, 2]  # clean, mid, rough by roughness, by period, by mismatch; unswayed
    assert latch(r, p, m, s, 0.03, 0.05, 0.2, True).tolist() == [1, 0, 0, 0, 0, 2]  # no band: rough above 0.03
    assert latch(r, p, m, s, 0.03, 0.05, 0.2, True, rough_threshold=0.03).tolist() == [1, 0, 0, 0, 0, 2]  # empty band


def test_the_switch_sends_a_vessel_in_the_band_to_the_mid_expert():
    mid = Expert("paper-x2", dataclasses.replace(ControlParams(), omega=40.0))
    sw = SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.5, gate_time=1.0,
                             mid=mid, rough_threshold=1.5, host_kwargs={"control_params": TUNED, "dt": 0.1})
    for k in range(10):  # step changes of 0, 1 and 2 m/s
        sw.predict(_obs_with_rates([0.0, 2.0 * (k % 2), 4.0 * (k % 2)]))
    a = sw.predict(_obs_with_rates([0.0, 0.0, 0.0]))
    assert sw.roughness.tolist() == pytest.approx([0.0, 1.0, 2.0])
    assert sw.choice.tolist() == [1, 3, 0]
    f = gain_factors_of(a, sw.gain_range)
    assert f[0, 0] == pytest.approx(20.0 / 0.7539, rel=1e-9) and f[1, 0] == pytest.approx(40.0 / 0.7539, rel=1e-9)
    assert np.allclose(f[2], 1.0)
    assert "mid=paper-x2" in repr(sw)


@pytest.mark.parametrize("kw, match", [({"rough_threshold": 1.0}, "together"), ({"mid": "m"}, "together"),
                                       ({"mid": "m", "rough_threshold": 0.2}, "rough_threshold"),
                                       ({"mid": "m", "rough_threshold": float("nan")}, "rough_threshold")])
def test_a_mid_band_needs_its_expert_and_a_top_at_or_above_the_threshold(kw, match):
    if kw.get("mid") == "m":
        kw = {**kw, "mid": Expert("paper-x2", dataclasses.replace(ControlParams(), omega=40.0))}
    with pytest.raises(ValueError, match=match):
        SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.5,
                            host_kwargs={"control_params": TUNED}, **kw)


def test_a_spec_with_a_mid_side_loads_and_one_without_its_top_is_refused(tmp_path):
    spec = {"format": "asv-envs-switched-gains", "version": 1, "threshold": 0.1, "rough_threshold": 0.3,
            "rough": {"law": {}}, "clean": {"law": {"omega": 10.0}}, "mid": {"law": {"omega": 5.0}}}
    p = tmp_path / "m.switch.json"
    p.write_text(json.dumps(spec))
    sw = load_switched(p)
    assert sw.rough_threshold == 0.3 and sw.mid.base.omega == 5.0
    del spec["rough_threshold"]
    p.write_text(json.dumps(spec))
    with pytest.raises(PolicyFileError, match="together"):
        load_switched(p)


def test_a_fleet_the_thresholds_split_costs_its_worst_side():
    fit = _fit_module()
    eps = [_ep([0.1, 0.12], {"rough": 1.5, "clean": 1.0}),  # clean
           _ep([0.5, 0.6], {"rough": 1.0, "clean": 1.5}),  # rough
           _ep([0.15, 0.4], {"rough": 1.1, "clean": 1.0}),  # mean 0.275: clean, but any cut in (0.15, 0.4) splits it
           _ep([0.3, 0.32], {"rough": 1.0, "clean": 2.0})]  # rough
    assert fit.choose(eps[2], 0.3, None, None) == "split" and fit.episode_cost(eps[2], 0.3, None, None) == 1.1
    (thr, pthr, mthr, rthr), cost = fit.fit_thresholds(eps)
    # a cut between the means 0.275 and 0.31 would score 4.0 on fleet means; per vessel it splits the third fleet
    assert cost == pytest.approx(4.1)
    vals = sorted(x for e in eps for x in e["vessels"]["r"])
    cands = [0.0] + [(a + b) / 2 for a, b in zip(vals, vals[1:])] + [2.2]
    assert cost == pytest.approx(min(sum(fit.episode_cost(e, t, None, None) for e in eps) for t in cands))
    assert thr == pytest.approx(0.225)  # of the two cuts at 4.1 (0.135, 0.225) the one in the wider gap


@pytest.mark.parametrize("record, spec", [("fit_suite", "models/switched_suite"), ("fit_laws", "models/switched_laws"),
                                          ("gate5/fit_suite", "models/switched_suite_gate5")])
def test_the_shipped_specs_refit_from_their_committed_records(tmp_path, record, spec, capsys):
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1]
    out = tmp_path / "x.switch.json"
    _fit_module().main(["--refit", str(root / "baselines/results/switch_fit" / f"{record}.json"), "--out", str(out)])
    shipped = json.loads((root / "baselines" / f"{spec}.switch.json").read_text())
    assert json.loads(out.read_text()) == shipped
    assert "| waves-rough |" in capsys.readouterr().out


def test_refit_refuses_a_record_without_per_vessel_statistics_and_options_it_overrides(tmp_path):
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1] / "baselines/results/switch_fit"
    fit = _fit_module()
    with pytest.raises(SystemExit, match="per-vessel"):
        fit.main(["--refit", str(root / "v2/fit_laws.json"), "--out", str(tmp_path / "x.switch.json")])
    with pytest.raises(SystemExit, match="--gate-time"):
        fit.main(["--refit", str(root / "fit_laws.json"), "--gate-time", "3", "--out", str(tmp_path / "x.switch.json")])
    (tmp_path / "other.json").write_text('{"spec": {}}')
    with pytest.raises(SystemExit, match="not a fit record"):
        fit.main(["--refit", str(tmp_path / "other.json"), "--out", str(tmp_path / "x.switch.json")])
    assert not (tmp_path / "x.switch.json").exists()


def test_the_vectorised_search_matches_a_direct_one_on_random_fleets():
    fit = _fit_module()
    rng = np.random.default_rng(11)
    sides = ("rough", "clean", "unswayed", "mid")
    for trial in range(12):
        eps = []
        for _ in range(8):
            n = int(rng.integers(1, 5))
            r = rng.choice([0.01, 0.02, 0.05, 0.1, 0.3], size=n) * rng.uniform(0.8, 1.2, size=n)
            ep = _ep(list(r), {k: float(rng.choice([1.0, 1.1, 1.5, 2.0])) for k in sides})
            ep["vessels"]["p"] = [float(x) for x in rng.choice([0.005, 0.1], size=n, p=[0.8, 0.2])]
            ep["vessels"]["s"] = [float(x) for x in rng.choice([1.0, 0.0], size=n, p=[0.9, 0.1])]
            eps.append(ep)
        (thr, pthr, mthr, rthr), cost = fit.fit_thresholds(eps)
        assert cost == pytest.approx(sum(fit.episode_cost(e, thr, pthr, mthr, rthr) for e in eps))
        vals = sorted({x for e in eps for x in e["vessels"]["r"]})
        cands = [0.0] + [(a + b) / 2 for a, b in zip(vals, vals[1:])] + [vals[-1] * 2 + 1]
        direct = min(sum(fit.episode_cost(e, t, p_, None, u) for e in eps)
                     for t in cands for u in cands if u >= t for p_ in (None, 0.0525))
        assert cost == pytest.approx(direct), trial


def test_force_mid_and_a_bad_rough_threshold():
    mid = Expert("paper-x2", dataclasses.replace(ControlParams(), omega=40.0))
    base = dict(threshold=0.5, gate_time=0.3, host_kwargs={"control_params": TUNED, "dt": 0.1})
    sw = SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), mid=mid, rough_threshold=1.0,
                             force="mid", **base)
    assert _gate(sw, _obs_with_rates([0.0, 0.0]), 5) == [3, 3]
    for bad, err in ((True, TypeError), (math.inf, ValueError), (-1.0, ValueError), (0.4, ValueError)):
        with pytest.raises(err, match="rough_threshold"):
            SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), mid=mid, rough_threshold=bad,
                                **base)


def test_the_benchmark_describes_a_mid_side():
    import pathlib
    import sys

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "baselines"))
    import benchmark as bench

    mid = Expert("paper-x2", dataclasses.replace(ControlParams(), omega=40.0))
    sw = SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.01, mid=mid,
                             rough_threshold=0.2, host_kwargs={"control_params": TUNED})
    text = bench._switch_text(sw, "x.switch.json", "abc")
    assert "over the first 5 s exceeds 0.2 m/s" in text and "omega=40.0 where it exceeds 0.01 m/s" in text
    assert "obstacle" not in text  # no guard, no word of one (the shipped switches' definitions are unchanged)
    for gains, words in (("paper", "the paper's gains"), ("host", "host's base gains"), ("floor", "none below 1")):
        sw = SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.01, guard=0.8,
                                 guard_gains=gains, host_kwargs={"control_params": TUNED})
        assert bench._switch_text(sw, "x.switch.json", "abc").endswith(f"within 0.8 m of an observed obstacle, "
                                                                        f"{bench.GUARD_TEXT[gains]}")
        assert words in bench.GUARD_TEXT[gains]
    sw = SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.01, guard=0.8,
                             guard_gains="floor", guard_sides=["rough"], host_kwargs={"control_params": TUNED})
    assert bench._switch_text(sw, "x.switch.json", "abc").endswith(f"{bench.GUARD_TEXT['floor']}, on the rough sides")


def _stretch_spec(tmp_path, stretch):
    spec = {"format": "asv-envs-switched-gains", "version": 1, "gate_time": 2.0, "threshold": 1e9,
            "rough": {"law": {"omega": 0.7539, "K1": [0.0881] * 3, "K2": [58.6407, 76.8239, 6.2732]}},
            "clean": {"law": {"omega": 10.0}}, "gain_filter": 0.0}
    if stretch is not None:
        spec["stretch"] = stretch
    p = tmp_path / f"s{len(list(tmp_path.iterdir()))}.switch.json"
    p.write_text(json.dumps(spec))
    return p


def test_a_spec_stretch_rule_puts_clean_vessels_on_the_papers_gains_while_a_neighbour_is_far(tmp_path):
    """A spec with the stretch rule: after the gate a clean-side vessel applies the paper's omega (20) at exactly
    the steps where its rule says so and the clean expert's (10) elsewhere, the rule's mask coming from the
    vessel's own farthest neighbour in its observation (no filter: the applied gains are the asked ones)."""
    from asv_envs.adapters.switched_policy import farthest_neighbour

    pol = load_switched(_stretch_spec(tmp_path, {"lower": 5.0, "upper": 5.6}))
    env = pol.make_env(scenario="peng2020-saturated")
    obs, _ = env.reset(seed=0)
    pol.reset()
    n = env.unwrapped.n_vessels
    rule = pol.stretch
    seen = set()
    for k in range(450):
        x = obs.reshape(n, -1).astype(np.float64)
        far = farthest_neighbour(x, *rule.rel)
        obs, *_ = env.step(pol.predict(x))
        if k > pol.gate_steps:
            want = (far > 5.0) & (far < 5.6)
            assert np.array_equal(pol.stretched, want)
            omega = env.unwrapped.sim.state.gain_scale[0, :, 0] * 0.7539
            assert np.allclose(omega, np.where(want, 20.0, 10.0), rtol=1e-5)
            seen.update(want.tolist())
    assert seen == {True, False}


@pytest.mark.parametrize("stretch, match", [({"upper": 6.0}, "an object with lower"),
                                            ({"lower": 5.0, "fleet": True}, r"unknown field\(s\) \['fleet'\]"),
                                            ({"lower": -1.0}, "stretch lower"), ({"lower": 5.0, "upper": 4.0}, "stretch upper"),
                                            ({"lower": 5.0, "fix_hold": "forever"}, "fix_hold must be seconds"),
                                            ({"lower": 5.0, "fix_hold": True}, "stretch fix_hold"),
                                            ({"lower": 5.0, "not_expanding": "yes"}, "not_expanding must be true or false"),
                                            ("5", "an object with lower")])
def test_a_bad_stretch_rule_in_a_spec_is_refused_by_name(tmp_path, stretch, match):
    with pytest.raises(PolicyFileError, match=match):
        load_switched(_stretch_spec(tmp_path, stretch))


def test_a_spec_stretch_rule_round_trips_and_episode_means_for_good(tmp_path):
    pol = load_switched(_stretch_spec(tmp_path, {"lower": 5.0, "fix_hold": "episode", "not_expanding": True}))
    assert pol.stretch.spec() == {"lower": 5.0, "upper": None, "fix_hold": "episode", "not_expanding": True}
    assert math.isinf(pol.stretch.fix_hold) and "stretch=" in repr(pol)
    from asv_envs.adapters.switched_policy import StretchRule, SwitchedGainsPolicy

    rule = StretchRule()
    a = SwitchedGainsPolicy(pol.rough, pol.clean, 0.1, host_kwargs={"control_params": pol.rough.base}, stretch=rule)
    assert a.stretch is not rule and a.stretch.spec() == rule.spec()  # a copy: its episode state is its own
    assert load_switched(_stretch_spec(tmp_path, None)).stretch is None


def test_the_joint_observation_gives_the_joint_action_and_odd_dtypes_are_refused():
    """The module docstring's `env.step(p.predict(obs))`: a flat (N*D,) observation is the (N, D) one, vessel
    by vessel, and the action comes back flat; bool, string and complex observations are refused unchanged."""
    flat, per = _laws(gate_time=0.5), _laws(gate_time=0.5)
    env = flat.make_env(scenario="peng2020-saturated")
    obs, _ = env.reset(seed=2)
    flat.reset()
    per.reset()
    n = env.unwrapped.n_vessels
    for _ in range(8):  # through the gate: both latch alike
        a = flat.predict(obs)
        assert a.shape == (3 * n,)
        np.testing.assert_array_equal(a, per.predict(obs.reshape(n, -1)).reshape(-1))
        obs, *_ = env.step(a)
    steps = flat.meter.steps
    for bad, err in ((obs.astype(bool), TypeError), (obs.astype(str), TypeError), (obs + 1j, TypeError),
                     (obs[:-1], ValueError)):
        with pytest.raises(err, match="numeric" if err is TypeError else "joint"):
            flat.predict(bad)
    assert flat.meter.steps == steps


def test_a_spec_is_read_only_from_a_regular_file_and_deep_nesting_is_a_file_error(tmp_path):
    import os

    spec = {"format": "asv-envs-switched-gains", "version": 1, "gate_time": 2.0, "threshold": 0.1,
            "rough": {"law": {}}, "clean": {"law": {}}}
    p = tmp_path / "s.switch.json"
    p.write_text(json.dumps({**spec, "fit": None})[:-1] + ', "x": ' + "[" * 30_000 + "]" * 30_000 + "}")
    assert p.stat().st_size < 1 << 16  # within the size limit, so the parser meets it
    with pytest.raises(PolicyFileError, match="RecursionError"):
        load_switched(p)
    fifo = tmp_path / "f.switch.json"
    os.mkfifo(fifo)
    with pytest.raises(PolicyFileError, match="not a regular file"):
        load_switched(fifo)
    p.write_text(json.dumps(spec))
    assert load_switched(os.fsencode(p)).threshold == 0.1  # a bytes path is a path
    with pytest.raises(TypeError, match="path must be a path"):
        load_switched(None)


def test_the_guard_puts_a_vessel_near_an_obstacle_on_the_papers_gains_on_any_side(tmp_path):
    """`guard`: a vessel whose observation shows an obstacle clearance below it takes the paper's gains (omega 20,
    K1 0.2, K2 129/169/13.8: on the tuned host, factors 20/0.7539, 0.2/0.0881 and 129/58.6407), whatever its
    side; an invalid slot or a farther obstacle changes nothing."""
    start, _, names = LAY["obstacles"]
    col = {f: [start + names.index(f"{k}.{f}") for k in range(2)] for f in ("valid", "clearance")}
    sw, plain = _laws(guard=0.8), _laws()
    obs = np.zeros((4, D))
    obs[:, col["valid"][0]] = [1.0, 1.0, 0.0, 1.0]
    obs[:, col["clearance"][0]] = [0.79 / 10, 0.81 / 10, 0.0, 2.0 / 10]  # (m / 10); the third's slot is empty
    obs[3, col["valid"][1]], obs[3, col["clearance"][1]] = 1.0, 0.5 / 10  # the fourth: its second slot is near
    obs[2, col["clearance"][1]] = 0.1 / 10  # an invalid slot's number is no obstacle
    a, b = sw.predict(obs), plain.predict(obs)
    assert sw.guarded.tolist() == [True, False, False, True]
    np.testing.assert_allclose(gain_factors_of(a[0], sw.gain_range), [20.0 / 0.7539, 0.2 / 0.0881, 129.0 / 58.6407],
                               rtol=1e-4)
    np.testing.assert_array_equal(a[1:3], b[1:3])
    np.testing.assert_array_equal(a[3], a[0])
    np.testing.assert_allclose(gain_factors_of(b[0], plain.gain_range), [1.0, 1.0, 1.0], rtol=1e-9)  # the tuned law
    # after the gate too, on a clean side of other gains (omega 2: still observations latch clean)
    other = Expert("other", dataclasses.replace(TUNED, omega=2.0))
    sw = SwitchedGainsPolicy(Expert("tuned", TUNED), other, threshold=0.5, gate_time=0.5, guard=0.8,
                             host_kwargs={"control_params": TUNED})
    for _ in range(7):
        a = sw.predict(obs)
    assert (sw.choice == 1).all() and sw.guarded.tolist() == [True, False, False, True]
    f = gain_factors_of(a, sw.gain_range)
    np.testing.assert_allclose(f[[0, 3]], [[20.0 / 0.7539, 0.2 / 0.0881, 129.0 / 58.6407]] * 2, rtol=1e-4)
    np.testing.assert_allclose(f[[1, 2]], [[2.0 / 0.7539, 1.0, 1.0]] * 2, rtol=1e-9)
    # guard_gains="host": the guarded take the host's base gains (the rough expert's law, every factor 1)
    sw = SwitchedGainsPolicy(Expert("tuned", TUNED), other, threshold=0.5, gate_time=0.5, guard=0.8,
                             guard_gains="host", host_kwargs={"control_params": TUNED})
    for _ in range(7):
        a = sw.predict(obs)
    f = gain_factors_of(a, sw.gain_range)
    np.testing.assert_allclose(f[[0, 3]], np.ones((2, 3)), rtol=1e-12)
    np.testing.assert_allclose(f[[1, 2]], [[2.0 / 0.7539, 1.0, 1.0]] * 2, rtol=1e-9)
    assert sw.paper is None  # no rule on the paper's gains: they do not widen the host's range
    # guard_gains="floor": the guarded keep their side's factors, each raised to at least 1 (the host's base);
    # the clean side here asks omega x 0.5, K1 x 0.5, K2 x 1.3 (still observations latch clean, as above)
    low = Expert("low", dataclasses.replace(TUNED, omega=0.5 * 0.7539, K1=tuple(np.multiply(TUNED.K1, 0.5)),
                                              K2=tuple(np.multiply(TUNED.K2, 1.3))))
    sw = SwitchedGainsPolicy(Expert("tuned", TUNED), low, threshold=0.5, gate_time=0.5, guard=0.8,
                             guard_gains="floor", host_kwargs={"control_params": TUNED})
    for _ in range(7):
        a = sw.predict(obs)
    assert (sw.choice == 1).all() and sw.guarded.tolist() == [True, False, False, True]
    f = gain_factors_of(a, sw.gain_range)
    np.testing.assert_allclose(f[[0, 3]], [[1.0, 1.0, 1.3]] * 2, rtol=1e-6)
    np.testing.assert_allclose(f[[1, 2]], [[0.5, 0.5, 1.3]] * 2, rtol=1e-6)
    assert sw.paper is None and sw.gain_range[1].tolist() == [0.5, 1.0]  # no paper's gains to cover: K1 0.5 to 1
    # guard_sides: only the vessels of these sides; before the latch every vessel is on the rough side
    for sides, before, after in ((["clean"], [False] * 4, [True, False, False, True]),
                                 (["rough"], [True, False, False, True], [False] * 4)):
        sw = SwitchedGainsPolicy(Expert("tuned", TUNED), low, threshold=0.5, gate_time=0.5, guard=0.8,
                                 guard_gains="floor", guard_sides=sides, host_kwargs={"control_params": TUNED})
        sw.predict(obs)
        assert (sw.choice < 0).all() and sw.guarded.tolist() == before
        for _ in range(6):
            a = sw.predict(obs)
        assert (sw.choice == 1).all() and sw.guarded.tolist() == after
        f = gain_factors_of(a, sw.gain_range)
        np.testing.assert_allclose(f, np.where(np.array(after)[:, None], [1.0, 1.0, 1.3], [0.5, 0.5, 1.3]), rtol=1e-6)
    for bad, err in (("rough", TypeError), (["left"], ValueError), ([], ValueError), (["mid", "mid"], ValueError)):
        with pytest.raises(err, match="guard_sides"):
            SwitchedGainsPolicy(Expert("tuned", TUNED), low, threshold=0.5, guard=0.8, guard_sides=bad,
                                host_kwargs={"control_params": TUNED})
    with pytest.raises(ValueError, match=r"guard_sides \['mid'\] name sides this switch has no expert for"):
        SwitchedGainsPolicy(Expert("tuned", TUNED), low, threshold=0.5, guard=0.8, guard_sides=["rough", "mid"],
                            host_kwargs={"control_params": TUNED})
    with pytest.raises(ValueError, match="guard_sides needs a guard"):
        SwitchedGainsPolicy(Expert("tuned", TUNED), low, threshold=0.5, guard_sides=["mid"],
                            host_kwargs={"control_params": TUNED})
    with pytest.raises(ValueError, match="guard_gains"):
        SwitchedGainsPolicy(Expert("tuned", TUNED), other, threshold=0.5, guard=0.8, guard_gains="tuned",
                            host_kwargs={"control_params": TUNED})
    spec = {"format": "asv-envs-switched-gains", "version": 1, "gate_time": 2.0, "threshold": 0.5,
            "rough": {"law": {"omega": 0.7539, "K1": [0.0881] * 3, "K2": [58.6407, 76.8239, 6.2732]}},
            "clean": {"law": {}}, "guard": 0.8}
    p = tmp_path / "g.switch.json"
    p.write_text(json.dumps(spec))
    assert load_switched(p).guard == 0.8 and "guard=0.8 m on the paper gains" in repr(load_switched(p))
    p.write_text(json.dumps({**spec, "guard_gains": "host"}))
    assert load_switched(p).guard_gains == "host"
    p.write_text(json.dumps({**spec, "guard_gains": "floor"}))
    assert load_switched(p).guard_gains == "floor" and "guard=0.8 m on the floor gains" in repr(load_switched(p))
    p.write_text(json.dumps({**spec, "guard_gains": "floor", "guard_sides": ["clean", "rough"]}))
    assert load_switched(p).guard_sides == ("clean", "rough") and "for the clean/rough sides" in repr(load_switched(p))
    p.write_text(json.dumps({**spec, "guard_sides": "mid"}))
    with pytest.raises(PolicyFileError, match="guard_sides"):
        load_switched(p)
    for bad in (0.0, -1.0, "1"):
        p.write_text(json.dumps({**spec, "guard": bad}))
        with pytest.raises(PolicyFileError, match="guard"):
            load_switched(p)


def test_an_expert_recording_the_default_residual_scale_shares_a_host_that_records_none():
    """A residual_scale that is not recorded is the default 0.5 (`effective_residual_scale`), on either side."""
    import types

    from asv_envs.adapters.switched_policy import _check_compatible

    for given, ok in ((0.5, True), ((0.5, 0.5, 0.5), True), (None, True), (0.3, False)):
        e = Expert("e", TUNED, types.SimpleNamespace(env_kwargs={"residual_mode": "gains", "residual_scale": given}))
        if ok:
            _check_compatible(e, {"residual_mode": "gains"})
        else:
            with pytest.raises(ValueError, match="residual_scale=0.3"):
                _check_compatible(e, {"residual_mode": "gains"})


def _laws_spec(**extra):
    return {"format": "asv-envs-switched-gains", "version": 1, "gate_time": 2.0, "threshold": 1e9,
            "rough": {"law": {}}, "clean": {"law": {}}, **extra}


def test_a_specs_margins_narrow_the_host_laws_bands_and_keep_the_constraints(tmp_path):
    """The margins reach the law's radii table (what the law's potentials read) and nothing else of the radii; a
    task's own scenario_overrides are merged with them; the trajectory equals the gains env run directly on the
    narrowed radii, and differs from the switch without margins (the pair band acts: vessels 0 and 1 start 1.7 m apart)."""
    from asv_envs.task.scenario import Radii

    p = tmp_path / "m.switch.json"
    p.write_text(json.dumps(_laws_spec(margins=[0.5, 1, 0.5])))
    sw = load_switched(p)
    assert sw.margins == (0.5, 1.0, 0.5) and "margins=(0.5, 1.0, 0.5)" in repr(sw)
    want = Radii(R_bar=1.5, obstacle_margin=0.5)  # R + 0.5 (R_bar - R); 0.5 x the obstacle margin
    env = sw.make_env(scenario="peng2020-saturated", scenario_overrides={"duration": 30.0})
    env.reset(seed=0)
    u = env.unwrapped
    assert u.scenario.radii == want and u.scenario.duration == 30.0
    assert np.array_equal(u.sim.task.radii[0], [1.0, 1.5, 5.0, 6.0, 0.5, 10.0])

    def run(make, steps=60):
        e = make()
        obs, _ = e.reset(seed=3)
        sw.reset()
        out = []
        for _ in range(steps):
            obs, *_ = e.step(np.zeros(3 * e.unwrapped.n_vessels))
            out.append(e.unwrapped.sim.state.eta[0].copy())
        return np.array(out)

    close = {"initial_eta": [[2.0, 2.5, 0.0], [2.0, 0.8, 0.0], [5.0, 0.0, 0.0], [-1.0, 5.0, 0.0], [7.0, -2.0, 0.0]]}
    ref = dict(sw.env_kwargs, scenario="peng2020-saturated")
    narrowed = run(lambda: sw.make_env(scenario="peng2020-saturated", scenario_overrides=close))
    direct = run(lambda: __import__("gymnasium").make(sw.env_id, **{**ref, "scenario_overrides": {
        **close, "radii": dataclasses.asdict(want)}}))
    plain = load_switched(_write(tmp_path / "p.switch.json", _laws_spec()))
    wide = run(lambda: plain.make_env(scenario="peng2020-saturated", scenario_overrides=close))
    assert np.array_equal(narrowed, direct)
    assert np.abs(narrowed - wide).max() > 1e-3


def _write(path, spec):
    path.write_text(json.dumps(spec))
    return path


@pytest.mark.parametrize("margins, match", [("0.5", "three factors"), ([0.5, 1], "three factors"),
                                             ({"pair": 0.5}, "three factors"), ([0.0, 1, 1], "pair factor"),
                                             ([0.5, 1.5, 1], "conn factor"), ([0.5, 1, float("nan")], "obstacle factor"),
                                             ([0.5, True, 1], "conn factor")])
def test_bad_margins_are_refused_by_name(tmp_path, margins, match):
    with pytest.raises(PolicyFileError, match=match):
        load_switched(_write(tmp_path / "b.switch.json", _laws_spec(margins=margins)))


def test_a_task_cannot_override_the_radii_the_margins_set(tmp_path):
    sw = load_switched(_write(tmp_path / "m.switch.json", _laws_spec(margins=[0.5, 1, 1])))
    before = copy.deepcopy(sw.env_kwargs)
    with pytest.raises(ValueError, match="margins"):
        sw.make_env(scenario_overrides={"radii": {"R_bar": 1.8}})
    assert sw.env_kwargs == before


def test_the_margins_force_only_the_radii_and_refuse_a_scenario_with_other_radii(tmp_path):
    """A task's scenario_overrides win over the host's own other keys (only the radii are the margins'); a Scenario
    object whose radii are not the defaults is refused, as the margins narrow the default radii."""
    from asv_envs.task.scenario import Radii

    sw = load_switched(_write(tmp_path / "m.switch.json", _laws_spec(margins=[0.5, 1, 1])))
    sw.env_kwargs["scenario_overrides"] = {**sw.env_kwargs["scenario_overrides"], "duration": 12.0}
    env = sw.make_env(scenario="peng2020-saturated", scenario_overrides={"duration": 30.0})
    env.reset(seed=0)
    assert env.unwrapped.scenario.duration == 30.0 and env.unwrapped.scenario.radii.R_bar == 1.5
    base = env.unwrapped.scenario
    other = dataclasses.replace(base, radii=Radii(R=0.5, R_bar_m=8.0))
    with pytest.raises(ValueError, match="default radii"):
        sw.make_env(scenario=other)
    sw.make_env(scenario=dataclasses.replace(base, radii=Radii()))  # the defaults: accepted


def test_margins_agree_with_a_host_that_already_runs_on_their_radii_and_refuse_other_radii():
    """A rough expert trained with `train.py --margins` records the narrowed radii in its env: a switch with the
    same margins takes them (the host's radii unchanged); radii other than the margins' are refused, naming both."""
    from asv_envs.task.scenario import Radii

    same = {"scenario_overrides": {"radii": dataclasses.asdict(Radii().narrowed(0.5, 1, 1)), "duration": 50.0}}
    sw = SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.1,
                             host_kwargs=copy.deepcopy(same), margins=[0.5, 1, 1])
    assert sw.env_kwargs["scenario_overrides"] == same["scenario_overrides"]
    other = {"scenario_overrides": {"radii": dataclasses.asdict(Radii().narrowed(0.75, 1, 1))}}
    with pytest.raises(ValueError, match=r"margins \(0.5, 1.0, 1.0\).*other radii.*'R_bar': 1.75"):
        SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.1,
                            host_kwargs=other, margins=[0.5, 1, 1])


def test_margins_accept_the_same_radii_in_any_form_the_env_takes():
    from asv_envs.task.scenario import Radii

    for form in ({"R_bar": 1.5}, Radii(R_bar=1.5)):  # some fields of a dict, or a Radii
        sw = SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.1,
                                 host_kwargs={"scenario_overrides": {"radii": form}}, margins=[0.5, 1, 1])
        assert sw.env_kwargs["scenario_overrides"]["radii"] == dataclasses.asdict(Radii().narrowed(0.5, 1, 1))  # in full
    with pytest.raises(ValueError, match="other radii"):  # the same R_bar, but these margins also narrow R_m
        SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.1,
                            host_kwargs={"scenario_overrides": {"radii": {"R_bar": 1.5}}}, margins=[0.5, 0.5, 1])
    with pytest.raises(ValueError, match="host env's scenario_overrides radii .* are not radii"):
        SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.1,
                            host_kwargs={"scenario_overrides": {"radii": {"foo": 1.5}}}, margins=[0.5, 1, 1])
    with pytest.raises(TypeError, match="three factors"):  # unordered: the factors could land on the wrong band
        SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.1,
                            margins={0.5, 1.0, 0.25})


def test_a_switch_without_margins_keeps_its_hosts_radii_when_a_task_gives_scenario_overrides():
    """A host trained on narrowed radii (its rough expert's env) keeps them: a task's scenario_overrides are merged
    into the host's, the task's keys winning."""
    from asv_envs.task.scenario import Radii

    narrow = dataclasses.asdict(Radii().narrowed(0.5, 1, 1))
    sw = SwitchedGainsPolicy(Expert("tuned", TUNED), Expert("paper", ControlParams()), threshold=0.1,
                             host_kwargs={"residual_mode": "gains", "scenario_overrides": {"radii": narrow}})
    env = sw.make_env(scenario="peng2020-saturated", scenario_overrides={"duration": 30.0})
    env.reset(seed=0)
    assert env.unwrapped.scenario.radii.R_bar == 1.5 and env.unwrapped.scenario.duration == 30.0
    env = sw.make_env(scenario="peng2020-saturated", scenario_overrides={"radii": {"R_bar": 1.8}})
    env.reset(seed=0)
    assert env.unwrapped.scenario.radii.R_bar == 1.8  # without margins a task may set its own radii
    for empty in (None, {}):
        env = sw.make_env(scenario="peng2020-saturated", scenario_overrides=empty)
        env.reset(seed=0)
        assert env.unwrapped.scenario.radii.R_bar == 1.5


def test_margins_refuse_a_scenario_dict_with_other_radii(tmp_path):
    sw = load_switched(_write(tmp_path / "m.switch.json", _laws_spec(margins=[0.5, 1, 1])))
    env = sw.make_env(scenario="peng2020-saturated")
    env.reset(seed=0)
    own = env.unwrapped.scenario.to_dict()
    own["radii"] = {**own["radii"], "R_bar": 1.8}
    with pytest.raises(ValueError, match="not the default radii"):
        sw.make_env(scenario=own)
