"""training/stretch_check.py: the stretch rule (a diagnosis), its neighbour distance and its table."""

import importlib.util
import json
import math
import pathlib

import numpy as np
import pytest

from asv_envs.adapters.switched_policy import farthest_neighbour
from asv_envs.rl import load_switched
from asv_envs.task.observation import observation_layout

ROOT = pathlib.Path(__file__).resolve().parents[1]
LAY = observation_layout(residual=True, gains=True, sensor=True)
D = LAY["sensor"][1]


# a switch of two laws after a 2 s gate, every vessel clean (threshold 1e9), the paper's law as the unswayed side
LAWS_SPEC = {"format": "asv-envs-switched-gains", "version": 1, "gate_time": 2.0, "threshold": 1e9,
             "rough": {"law": {"omega": 0.7539, "K1": [0.0881] * 3, "K2": [58.6407, 76.8239, 6.2732]}},
             "clean": {"law": {"omega": 10.0}}, "unswayed": {"law": {}}}


def _module():
    spec = importlib.util.spec_from_file_location("stretch_check", ROOT / "training" / "stretch_check.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _slot(k, f):
    return LAY["others"][0] + LAY["others"][2].index(f"{k}.{f}")


def test_farthest_neighbour_against_a_direct_computation():
    rng = np.random.default_rng(3)
    obs = np.zeros((4, D))
    want = np.zeros(4)
    for i in range(4):
        for k in range(7):
            rel, flag = rng.uniform(-0.9, 0.9, 2), float(rng.integers(0, 2)) if i < 3 else 0.0
            obs[i, [_slot(k, "rel_x"), _slot(k, "rel_y")]] = rel
            obs[i, _slot(k, "neighbour")], obs[i, _slot(k, "valid")] = flag, 1.0
            if flag:
                want[i] = max(want[i], 10.0 * math.sqrt(rel[0] ** 2 + rel[1] ** 2))  # positions are m / 10
    cols = [[_slot(k, f) for k in range(7)] for f in ("neighbour", "rel_x", "rel_y")]
    got = farthest_neighbour(obs, *cols)
    assert np.allclose(got, want, rtol=1e-12) and got[3] == 0.0 and (want[:3] > 0).all()  # 3: sensed vessels only


def test_the_rule_follows_the_true_edge_lengths_in_the_host_env(tmp_path):
    """Without noise or link faults a vessel measures its neighbours exactly: after the gate a clean vessel
    takes the paper's gains at exactly the steps where its longest true graph edge (info["eta"], the
    scenario's edges) lies in (lower, upper), and the applied omega is the paper's there."""
    mod = _module()
    spec = {"format": "asv-envs-switched-gains", "version": 1, "gate_time": 2.0, "threshold": 1e9,
            "rough": {"law": {"omega": 0.7539, "K1": [0.0881] * 3, "K2": [58.6407, 76.8239, 6.2732]}},
            "clean": {"law": {"omega": 10.0}}, "unswayed": {"law": {}},  # as in switched_suite: its range holds the paper's
            "gain_filter": 0.0}  # no filter: the applied gains are the asked ones
    p = tmp_path / "laws.switch.json"
    p.write_text(json.dumps(spec))
    pol = mod.Stretch(load_switched(p), lower=5.0, upper=5.6)
    env = pol.switched.make_env(scenario="peng2020-saturated")
    obs, info = env.reset(seed=0)
    pol.reset()
    n = env.unwrapped.n_vessels
    edges = np.array(env.unwrapped.scenario.edges).reshape(-1, 2)
    seen = set()
    for k in range(500):  # 50 s: the paper's edges pass R_m = 5 m at about 30 s and hold near 5.8 m
        longest = np.zeros(n)
        for a, b in edges:
            d = math.hypot(*(info["eta"][a, :2] - info["eta"][b, :2]))
            longest[a], longest[b] = max(longest[a], d), max(longest[b], d)
        obs, _, term, trunc, info = env.step(pol.predict(obs.reshape(n, -1)))
        if k > pol.switched.gate_steps:
            want = (longest > 5.0) & (longest < 5.6)
            clear = (np.abs(longest - 5.0) > 1e-3) & (np.abs(longest - 5.6) > 1e-3)  # float32 observations
            assert (pol.switched.choice == 1).all() and np.array_equal(pol.stretched[clear], want[clear])
            omega = env.unwrapped.sim.state.gain_scale[0, :, 0] * 0.7539
            assert np.allclose(omega[clear], np.where(want, 20.0, 10.0)[clear], rtol=1e-5)
            seen.update(pol.stretched.tolist())
    assert seen == {True, False} and pol.n_steps == 500


def test_the_table_against_hand_figures():
    mod = _module()
    s = mod.STRETCHED
    rows = [{"case": c, "controller": k, "formation_rms": v} for c, k, v in (
        ("a", "reference-paper", 1.0), ("a", "reference-paper", 3.0), ("a", "reference-tuned", 1.0),
        ("a", "switched_suite", 1.0), ("a", s, 2.1), ("a", s, 2.1),  # better law 1.0: +110 %
        ("b", "reference-paper", 0.5), ("b", "reference-tuned", 0.8), ("b", "switched_suite", 0.5), ("b", s, 0.45))]
    rows[4]["stretch_share"], rows[5]["stretch_share"] = 0.2, 0.4
    text = mod.table(rows, ["a", "b"], [*mod.LAWS, "switched_suite", s])
    assert "| a | 2.0000 | 1.0000 | 1.0000 | 2.1000 | +0.0 % | +110.0 % |" in text
    assert "| b | 0.5000 | 0.8000 | 0.5000 | 0.4500 | +0.0 % | -10.0 % |" in text
    assert f"{s}: mean change over cases +50.0 % (worst +110.0 %, 1 cases more than 5 % worse)" in text
    assert "paper's law in 30.0 % of the agent steps" in text


@pytest.mark.parametrize("argv, match", [(["--seed", "998"], "training seeds only"), (["--episodes", "0"], "--seed must be"),
                                         (["--lower", "6", "--upper", "5"], "--lower < --upper"),
                                         (["--cases", "no-such-case"], "--cases")])
def test_bad_options_are_refused_before_anything_runs(argv, match):
    with pytest.raises(SystemExit, match=match):
        _module().main(argv)


def test_only_clean_side_vessels_take_the_rule_and_only_after_the_gate(tmp_path):
    mod = _module()
    spec = {"format": "asv-envs-switched-gains", "version": 1, "gate_time": 0.3, "threshold": 0.5,
            "rough": {"law": {"omega": 0.7539, "K1": [0.0881] * 3, "K2": [58.6407, 76.8239, 6.2732]}},
            "clean": {"law": {"omega": 10.0}}, "unswayed": {"law": {}}}
    p = tmp_path / "laws.switch.json"
    p.write_text(json.dumps(spec))
    pol = mod.Stretch(load_switched(p))
    pol.reset()
    rate = LAY["self"][0] + LAY["self"][2].index("pose_rate_x")
    obs = np.zeros((3, D))
    obs[:, _slot(0, "neighbour")], obs[:, _slot(0, "rel_y")] = 1.0, [0.6, 0.6, 0.4]  # 6, 6 and 4 m
    obs[:, [LAY["gains"][0] + k for k in range(3)]] = 0.5  # applied = demanded: a force box with sway
    obs[:, [LAY["reference"][0] + LAY["reference"][2].index("tau_ref_u") + k for k in range(3)]] = 0.5
    for k in range(3):  # the gate: vessel 1's pose rate alternates, so it keeps the rough law
        obs[1, rate] = 4.0 * (k % 2)
        pol.predict(obs)
        assert not pol.stretched.any()
    pol.predict(obs)
    assert pol.switched.choice.tolist() == [1, 0, 1] and pol.stretched.tolist() == [True, False, False]


def test_window_rms_against_hand_figures():
    mod = _module()
    t = np.arange(1, 2601) * 0.1  # 0.1 .. 260 s
    err = np.where(t <= 60.0, 1.0, 2.0)[:, None] * np.array([[3.0, 4.0]])  # RMS over vessels 3.54 m, then twice that
    w = mod.window_rms(t, err)
    rms = math.sqrt(12.5)
    assert w == pytest.approx([rms, 2 * rms, 2 * rms, 2 * rms, 2 * rms], rel=1e-12)
    assert math.isnan(mod.window_rms(t[t <= 90.0], err[t <= 90.0])[3])  # a terminated episode: no step there
    rows = [{"case": "a", "controller": "x", "windows": [1.0, 2.0, math.nan, math.nan, math.nan]},
            {"case": "a", "controller": "x", "windows": [3.0, 4.0, 5.0, math.nan, math.nan]}]
    assert "| a | x | 2.000 | 3.000 | 5.000 | - | - |" in mod.window_table(rows, ["a"], ["x"])


def test_a_task_runs_the_wrapper_and_reports_its_share_and_windows():
    import dataclasses

    mod = _module()
    case = dataclasses.replace(mod.suite_mod.make_suite("default", episodes=1, seed=600, cases=["saturated"],
                                                        allow_training_seeds=True)[0], duration=40.0)
    try:
        rule_args = mod.Rule(5.0, math.inf)
        plain = mod._task((case, 600, "switched_suite", rule_args, True))
        rule = mod._task((case, 600, mod.STRETCHED, rule_args, True))
        pol = mod.bench._POLICY_CACHE[mod._CTRLS[rule_args][mod.STRETCHED].path]
        assert isinstance(pol, mod.Stretch) and pol.n_steps == 400
        assert rule["stretch_share"] == pytest.approx(pol.steps.mean() / 400, rel=1e-12) and 0 < rule["stretch_share"] < 0.5
        assert "stretch_share" not in plain and rule["formation_rms"] != plain["formation_rms"]
        assert plain["windows"][0] == pytest.approx(plain["formation_rms"], rel=1e-9)  # 20-40 s: the benchmark's window
        assert all(math.isnan(w) for w in rule["windows"][1:])  # the episode ends at 40 s
    finally:
        for k in [k for k in mod.bench._POLICY_CACHE if str(k).startswith("<stretch_check")]:
            del mod.bench._POLICY_CACHE[k]


@pytest.mark.parametrize("hold, fleet", [(0.0, False), (0.25, False), (math.inf, False), (0.25, True)])
def test_the_fix_gate_holds_the_rule_off_after_a_lost_fix(tmp_path, hold, fleet):
    """Every vessel has a graph neighbour 5.5 m away. Vessel 0 has no fix at steps 3-4 (its age of the latest
    lost fix 0, then counting); vessel 1 hears at step 8 of a fix lost 0.3 s before; vessel 2 never. The rule is
    off for a vessel from then until `hold` seconds after the fix was lost (fleet: by the fleet's latest)."""
    mod = _module()
    spec = dict(LAWS_SPEC)
    p = tmp_path / "laws.switch.json"
    p.write_text(json.dumps(spec))
    pol = mod.Stretch(load_switched(p), fix_hold=hold, fleet=fleet)
    pol.reset()
    n, dt = 3, pol.switched.dt
    pol.switched.choice = np.ones(n, dtype=int)  # every vessel latched to the clean side
    c = LAY["sensor"][0]
    for k in range(14):
        t = k * dt
        lost = [min(k, 4) * dt if k >= 3 else None, 0.5 if k >= 8 else None, None]  # when each knows a fix was lost
        obs = np.zeros((n, D))
        obs[:, _slot(0, "valid")] = obs[:, _slot(0, "neighbour")] = 1.0
        obs[:, _slot(0, "rel_x")] = 0.55  # 5.5 m
        obs[:, c] = 0.005
        obs[0, c + 1] = 1.0 if k in (3, 4) else 0.0
        obs[:, c + 2] = [10.0 if v is None else min(t - v, 10.0) for v in lost]
        pol.predict(obs)
        known = [v for v in lost if v is not None]
        latest = [max(known) if known else None] * n if fleet else lost
        want = np.array([v is None or t - v > hold + 1e-9 for v in latest])
        assert np.array_equal(pol.stretched, want), (k, pol.stretched, want)
    assert np.array_equal(pol.stretched, [False, False, True]) if math.isinf(hold) else pol.stretched.all()
    pol.reset()  # a new episode forgets the lost fixes
    pol.switched.choice = np.ones(n, dtype=int)
    obs[:, c + 1], obs[:, c + 2] = 0.0, 10.0
    pol.predict(obs)
    assert pol.stretched.all()


def test_not_expanding_holds_the_rule_off_while_the_desired_offsets_grow(tmp_path):
    mod = _module()
    spec = dict(LAWS_SPEC)
    p = tmp_path / "laws.switch.json"
    p.write_text(json.dumps(spec))
    pol = mod.Stretch(load_switched(p), not_expanding=True)
    pol.reset()
    pol.switched.choice = np.ones(2, dtype=int)
    desired = [0.40, 0.42, 0.44, 0.44, 0.43, 0.45]  # the longest desired offset [m / 10] of each step
    want = [True, False, False, True, True, False]  # off where it grew since the step before (the first: no before)
    for d, w in zip(desired, want):
        obs = np.zeros((2, D))
        obs[:, _slot(0, "valid")] = obs[:, _slot(0, "neighbour")] = 1.0
        obs[:, _slot(0, "rel_x")] = 0.55
        obs[:, _slot(0, "desired_rel_y")] = [d, 0.0]  # vessel 1's pattern does not move
        obs[:, LAY["sensor"][0] + 2] = 10.0
        pol.predict(obs)
        assert list(pol.stretched) == [w, True]


def test_a_switch_with_the_rule_in_its_spec_acts_as_the_wrapper_around_one_without(tmp_path):
    """The rule inside `SwitchedGainsPolicy` (a spec's "stretch") and `Stretch` around the same spec without it give
    the same actions at every step, before the gate, while the pattern grows and shrinks, and after a lost fix."""
    mod = _module()
    spec = dict(LAWS_SPEC)
    (tmp_path / "a.switch.json").write_text(json.dumps(spec))
    rule = {"lower": 5.0, "fix_hold": "episode", "not_expanding": True}
    (tmp_path / "b.switch.json").write_text(json.dumps({**spec, "stretch": rule}))
    inner = load_switched(tmp_path / "b.switch.json")
    outer = mod.Stretch(load_switched(tmp_path / "a.switch.json"), fix_hold=math.inf, not_expanding=True)
    faults = [{"kind": "sensor_dropout", "vessel": 1, "start": 70.0, "end": 72.0}]
    env = inner.make_env(scenario="peng2020-saturated", faults=faults)
    obs, _ = env.reset(seed=2)
    inner.reset()
    outer.reset()
    n = env.unwrapped.n_vessels
    on = []
    for k in range(760):  # 76 s: the gate, the growing pattern (to about 64 s), the stretch, the lost fix at 70 s
        x = obs.reshape(n, -1)
        a, b = inner.predict(x), outer.predict(x)
        assert np.array_equal(a, b) and np.array_equal(inner.stretched, outer.stretched), k
        on.append(inner.stretched.any())
        obs, *_ = env.step(a)
    t = np.arange(760) * 0.1
    assert not any(np.array(on)[t < 60.0]) and any(np.array(on)[(t > 64.5) & (t < 70.0)])
    assert not any(np.array(on)[t > 70.5])  # every vessel with a graph edge has heard of the lost fix
