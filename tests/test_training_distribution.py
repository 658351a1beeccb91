"""The generalist training recipe: the suite-kind distribution, scenario_fn resets, the training CLI."""

import hashlib
import json
import pathlib
import sys

import numpy as np
import pytest
from gymnasium.utils import seeding

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "training"))
import distribution as dist  # noqa: E402
import pick_safe  # noqa: E402
import select_checkpoint as sel  # noqa: E402
import train as train_script  # noqa: E402

from asv_envs.rl import load_policy  # noqa: E402
from asv_envs.task.observation import observation_size  # noqa: E402
from asv_envs.task.presets import make_scenario  # noqa: E402
from asv_envs.task.scenario import Disturbance  # noqa: E402
from asv_envs.vec_env import FleetVecEnv  # noqa: E402


def test_every_kind_is_drawn_with_its_ranges():
    rng = np.random.default_rng(0)
    seen = {}
    for _ in range(600):
        sc, kind = dist.draw_scenario(rng)
        seen.setdefault(kind, []).append(sc)
    assert set(seen) == set(dist.KINDS)
    base = make_scenario("peng2020-saturated")
    for sc in seen["noise"]:
        assert 0.002 <= sc.sensor.position_noise <= 0.02 and sc.sensor.heading_noise == sc.sensor.position_noise / 2
    for sc in seen["comm"]:
        assert sc.comm.period == 0.1 and 0 <= sc.comm.loss <= 0.4 and 0 <= sc.comm.delay <= 0.3
    for sc in seen["low-rate"]:
        assert sc.sensor.period in (0.05, 0.1, 0.2)
    for sc in seen["mismatch"]:
        assert 0.75 <= sc.mismatch.mass_scale <= 1.25 and 0.75 <= sc.mismatch.damping_scale <= 1.25
    for kind in ("gnss-outage", "thrust-loss", "vessel-lost", "current-step"):
        assert all(len(sc.faults) == 1 for sc in seen[kind])
    for sc in seen["saturated"]:  # the paper's scenario up to the jitter of the initial poses
        assert sc.actuator_limits == base.actuator_limits and sc.duration == 250.0
        d = np.abs(sc.initial_eta - base.initial_eta)
        assert d[:, :2].max() <= 0.3 and d[:, 2].max() <= 0.1
    assert all(sc.actuator_limits is None for sc in seen["nominal"])
    assert all(sc.n_vessels == dist.N_VESSELS and sc.duration == 100.0 for sc in seen["random"])
    noisy = np.mean([sc.sensor.position_noise > 0 for k in dist.KINDS if k not in ("noise", "random") for sc in seen[k]])
    assert 0.4 < noisy < 0.6  # P_EXTRA_NOISE = 0.5 on top of the other kinds


def test_vec_env_draws_each_fleet_from_its_own_generator():
    fn = dist.SuiteDistribution()
    v = FleetVecEnv(n_fleets=4, residual=True, residual_mode="gains", scenario="peng2020-saturated",
                    comm=dist.LINKS_COMM, seed=7, scenario_fn=fn)
    v.reset()
    for b in range(4):  # an independent replay of fleet b's generator gives the same scenario
        expect, _ = dist.draw_scenario(seeding.np_random(7 + b)[0])
        got = v.sim.scenarios[b]
        assert got.to_dict() == expect.to_dict()
    assert sum(fn.counts.values()) == 4
    obs, _, _, _ = v.step(np.zeros((v.num_envs, 3)))
    assert np.isfinite(obs).all()


def test_a_bad_scenario_fn_is_named_and_changes_nothing():
    v = FleetVecEnv(n_fleets=2, scenario="peng2020-saturated", seed=1, scenario_fn=lambda rng: "peng2020")
    with pytest.raises(TypeError, match="scenario_fn must return a Scenario"):
        v.reset()
    with pytest.raises(TypeError, match="scenario_fn must be a callable"):
        FleetVecEnv(n_fleets=2, scenario_fn=3)


def test_selection_rule_against_hand_computed_scores():
    laws = {"paper": {"a": {"rms": 2.0, "success": 2}, "b": {"rms": 1.0, "success": 1}},
            "tuned": {"a": {"rms": 1.0, "success": 1}, "b": {"rms": 4.0, "success": 2}}}
    cand = {"a": {"rms": 0.5, "success": 1}, "b": {"rms": 1.5, "success": 1}}
    s = sel.score(cand, laws)  # better law: tuned on a (1.0, 1 success), paper on b (1.0, 1 success)
    assert s["score"] == pytest.approx((0.5 + 1.5) / 2) and s["eligible"]
    s = sel.score({"a": {"rms": 0.5, "success": 0}, "b": {"rms": 0.2, "success": 1}}, laws)
    assert s["missing_successes"] == 1 and not s["eligible"]


def test_static_selection_rule_against_hand_computed_figures():
    def fig(rms, mid, static, ok):
        return {"rms": rms, "rms_mid": mid, "rms_static": static, "success": ok}
    laws = {"reference-paper": {"noise": fig(1.9, 1.9, 2.0, 2), "saturated": fig(0.68, 0.75, 0.001, 2)},
            "reference-tuned": {"noise": fig(0.69, 0.75, 0.06, 2), "saturated": fig(0.68, 0.75, 0.06, 2)}}
    good = {"noise": fig(0.6, 0.74, 0.008, 2), "saturated": fig(0.6, 0.7, 0.005, 2)}
    s = sel.score_static(good, laws)
    assert s["score"] == 0.008 and s["eligible"] and s["mid_bar"] == 0.75  # the noise-free paper law's 20-210 s
    assert s["rms_ratio"] == pytest.approx((0.6 / 0.69 + 0.6 / 0.68) / 2)
    slow = {**good, "noise": fig(0.6, 0.76, 0.004, 2)}  # a better static line, but the 20-210 s phase above the bar
    assert not sel.score_static(slow, laws)["eligible"]
    lost = {**good, "saturated": fig(0.6, 0.7, 0.005, 1)}  # a missing success
    assert not sel.score_static(lost, laws)["eligible"]
    with pytest.raises(ValueError, match="noise and saturated"):
        sel.select([], cases=["noise"], objective="static")
    # the pick: eligible first, then the lower static line (a lower but ineligible one is passed over)
    cands = [{"name": "slow", **sel.score_static(slow, laws)}, {"name": "good", **sel.score_static(good, laws)},
             {"name": "lost", **sel.score_static(lost, laws)}]
    assert sel.pick_candidate(cands, "static")["name"] == "good"
    assert sel.pick_candidate(cands[:1], "static")["name"] == "slow"  # none eligible: still a pick


def test_training_cli_gains_on_the_suite_distribution(tmp_path):
    out = tmp_path / "g.zip"
    cfg = train_script.resolve(["--residual", "--residual-mode", "gains", "--distribution", "suite",
                                "--gain-range", "[[0.5, 2], [0.5, 2], [0.5, 2]]", "--n-fleets", "2", "--n-steps", "32",
                                "--batch-size", "320", "--n-epochs", "1", "--total-timesteps", "320", "--quiet",
                                "--out", str(out)])
    train_script.train(cfg, command="test")
    p = load_policy(out)
    assert p.env_id == "ASVFormationGainScheduled-v0"
    assert p.env_kwargs["residual_mode"] == "gains" and p.env_kwargs["gain_range"] == [[0.5, 2], [0.5, 2], [0.5, 2]]
    assert p.obs_dim == observation_size(8, 4, residual=True, gains=True)  # the links block is cut: the policy fits every case
    assert json.loads(json.dumps(p.metadata["settings"]))["distribution"] == "suite"


def test_kind_weights_set_the_draw_frequencies():
    kinds = dist.weighted_kinds({"nominal": 3, "currents": 2})
    assert len(kinds) == len(dist.KINDS) + 3 and kinds.count("nominal") == 3 and kinds.count("currents") == 2
    assert dist.weighted_kinds() == dist.KINDS
    d = dist.SuiteDistribution(kinds)
    rng = np.random.default_rng(0)
    for _ in range(1500):
        d(rng)
    n = sum(d.counts.values())
    assert abs(d.counts["nominal"] / n - 3 / 15) < 0.03 and abs(d.counts["currents"] / n - 2 / 15) < 0.03
    assert abs(d.counts["noise"] / n - 1 / 15) < 0.02
    for bad in ({"nominl": 2}, {"nominal": -1}, {"nominal": 1.5}, {"nominal": True}, [["nominal", 2]],
                dict.fromkeys(dist.KINDS, 0)):
        with pytest.raises(ValueError, match="kind"):
            dist.weighted_kinds(bad)
    # a specialist: every kind but one at 0
    only = dist.weighted_kinds({**dict.fromkeys(dist.KINDS, 0), "currents": 1})
    assert only == ("currents",) and dist.weighted_kinds({"nominal": 0}) == dist.KINDS[1:]


def test_the_opt_in_wave_kind_is_drawn_only_when_named():
    assert "waves" not in dist.weighted_kinds() and "waves" not in dist.weighted_kinds({"nominal": 3})
    kinds = dist.weighted_kinds({"nominal": 3, "waves": 6})
    assert kinds[:len(dist.KINDS) + 2] == dist.weighted_kinds({"nominal": 3}) and kinds[-6:] == ("waves",) * 6
    # an earlier recipe's draws are unchanged: digests of 60 draws and the generator's next number, computed with
    # the distribution before the opt-in kinds existed (872c90c's training/distribution.py, the same code)
    for weights, digest in ((None, "1bfd287469341f5f"),
                            ({"nominal": 3, "currents": 2, "gnss-outage": 2, "thrust-loss": 2}, "2d435fb5576b398f")):
        rng, kinds, h = np.random.default_rng(11), dist.weighted_kinds(weights), hashlib.sha256()
        for _ in range(60):
            sc, k = dist.draw_scenario(rng, kinds)
            h.update(json.dumps([k, sc.to_dict()], sort_keys=True, default=repr).encode())
        h.update(repr(rng.random()).encode())
        assert h.hexdigest()[:16] == digest, weights
    rng = np.random.default_rng(0)
    base = make_scenario("peng2020-saturated")
    seas = [dist.draw_scenario(rng, ("waves",))[0] for _ in range(200)]
    for sc in seas:
        w = sc.disturbance  # a sea and nothing else: the Disturbance of these three numbers with every other default
        assert w == Disturbance(kind="waves", hs=w.hs, tp=w.tp, direction=w.direction)
        assert 0.02 <= w.hs <= 0.06 and 0.8 <= w.tp <= 1.4 and -np.pi <= w.direction <= np.pi
        assert sc.actuator_limits == base.actuator_limits and sc.duration == 250.0 and not sc.faults
    for key, lo, hi in (("hs", 0.02, 0.06), ("tp", 0.8, 1.4), ("direction", -np.pi, np.pi)):  # the whole ranges
        x = np.array([getattr(sc.disturbance, key) for sc in seas])
        assert x.min() < lo + 0.1 * (hi - lo) and x.max() > hi - 0.1 * (hi - lo), key
    noisy = np.mean([sc.sensor.position_noise > 0 for sc in seas])
    assert 0.4 < noisy < 0.6  # pose noise on top, as every kind
    with pytest.raises(ValueError, match="unknown training kind"):
        dist.SuiteDistribution(("swell",))
    assert dist.SuiteDistribution(("waves",)).kinds == ("waves",)


def test_validation_episodes_give_consecutive_seeds():
    assert sel.validation_seeds() == sel.VALIDATION_SEEDS == (500, 501)
    assert sel.validation_seeds(4) == (500, 501, 502, 503)
    cs = sel.validation_cases(["nominal"], episodes=3)
    assert [c.name for c in cs] == ["nominal"] and list(cs[0].seeds) == [500, 501, 502]
    for bad in (0, 401, 2.0, True):
        with pytest.raises(ValueError, match="validation episodes"):
            sel.validation_seeds(bad)


def _val_json(path, seed, steps, policy_eps, rms, first_seed=500):
    eps = [dict(seed=first_seed + k, completed=c, collision=col, obstacle=ob, broken_edge_steps=be)
           for k, (c, col, ob, be) in enumerate(policy_eps)]
    meta = {"seed": seed, "total_timesteps": steps} if steps is not None else {}
    path.write_text(json.dumps({"policy_file": str(path).replace(".val.json", ".zip"), "episodes": {"policy": eps},
                                "policy_metadata": meta,
                                "summary": {"policy": {"rms_after_20s": rms}, "reference": {"rms_after_20s": 2.0}}}))
    return path


def test_pick_safe_counts_clean_episodes_then_takes_the_lower_rms(tmp_path, capsys):
    ok, hit, edge, cut = (True, False, False, 0), (False, True, False, 0), (True, False, False, 3), (False, False, False, 0)
    files = [_val_json(tmp_path / "a.val.json", 0, 1000, [ok, ok, hit, ok], 1.0),  # 3 clean, the lowest RMS
             _val_json(tmp_path / "b.val.json", 1, 2000, [ok, ok, ok, edge], 3.0),  # 3 clean
             _val_json(tmp_path / "c.val.json", 2, 3000, [ok, ok, ok, ok], 5.0),  # 4 clean: the pick
             _val_json(tmp_path / "d.val.json", 2, 4000, [ok, ok, ok, cut], 0.5)]  # unfinished is not clean
    rows = [pick_safe.row(f) for f in files]
    assert [r["clean"] for r in rows] == [3, 3, 4, 3]
    assert (rows[0]["collisions"], rows[1]["broken_edges"], rows[3]["clean"]) == (1, 1, 3)
    assert pick_safe.pick(rows)["file"].endswith("c.zip")
    assert pick_safe.pick(rows[:2])["file"].endswith("a.zip") and pick_safe.pick([rows[1], rows[3]])["steps"] == 4000
    assert pick_safe.main([str(f) for f in files]) == 0 and "pick: " + str(tmp_path / "c.zip") in capsys.readouterr().out
    with pytest.raises(SystemExit, match="no such result file"):
        pick_safe.main([str(tmp_path / "missing.json")])
    other = _val_json(tmp_path / "e.val.json", 10, 1000, [ok, ok, ok, ok], 1.0, first_seed=1000)
    with pytest.raises(SystemExit, match="validation seeds"):
        pick_safe.main([str(files[0]), str(other)])
    bare = _val_json(tmp_path / "f.val.json", None, None, [ok, ok, ok, ok], 1.0)  # no metadata, no _stepN
    assert pick_safe.main([str(files[0]), str(bare)]) == 0 and "| None | **?** | **4/4**" in capsys.readouterr().out


def test_suite_draws_with_radii_carry_them_and_draw_the_same_cases():
    """`SuiteDistribution(radii=...)` changes only the drawn scenarios' radii (the same generator calls, so the
    same cases), and the fleets' law reads those radii; anything but a Radii is refused."""
    from asv_envs.task.scenario import Radii

    narrow = Radii().narrowed(0.5, 1, 1)
    fn = dist.SuiteDistribution(radii=narrow)
    v = FleetVecEnv(n_fleets=3, residual=True, residual_mode="gains", scenario="peng2020-saturated",
                    comm=dist.LINKS_COMM, seed=11, scenario_fn=fn)
    v.reset()
    for b in range(3):
        expect, _ = dist.draw_scenario(seeding.np_random(11 + b)[0])
        got = v.sim.scenarios[b]
        assert got.radii == narrow and got.radii != expect.radii
        assert got.replace(radii=expect.radii).to_dict() == expect.to_dict()
    assert np.allclose(v.sim.task.radii[:, 1], 1.5)  # R_bar, the pair band's outer edge, of every fleet
    with pytest.raises(TypeError, match="radii must be None or a Radii"):
        dist.SuiteDistribution(radii={"R_bar": 1.5})


@pytest.mark.parametrize("suite", [False, True])
def test_training_with_margins_narrows_the_training_and_the_saved_env(tmp_path, suite):
    """`--margins` narrows the law's bands in the training fleets (the suite's draws or the one scenario) and in
    the saved env (what the benchmark and a switch read); the radii are `Radii().narrowed` of the defaults."""
    out = tmp_path / "m.zip"
    args = ["--residual", "--residual-mode", "gains", "--margins", "0.5,1,0.25", "--n-fleets", "2", "--n-steps", "32",
            "--batch-size", "320", "--n-epochs", "1", "--total-timesteps", "320", "--quiet", "--out", str(out)]
    cfg = train_script.resolve(args + (["--distribution", "suite"] if suite else ["--train-duration", "40"]))
    venv, base = train_script.make_training_env(cfg)
    venv.reset()
    want = {"R": 1.0, "R_bar": 1.5, "R_m": 5.0, "R_bar_m": 6.0, "obstacle_margin": 0.25, "detection": 10.0}
    for sc in base.sim.scenarios:
        assert sc.radii.R_bar == 1.5 and sc.radii.obstacle_margin == 0.25
        assert suite or sc.duration == 40.0
    venv.close()
    train_script.train(cfg, command="test")
    p = load_policy(out)
    assert p.env_kwargs["scenario_overrides"] == {"radii": want}  # the training duration is the training env's only
    assert p.metadata["settings"]["margins"] == [0.5, 1.0, 0.25]


@pytest.mark.parametrize("margins, match", [("0.5,1", "three factors"), ("0.5,1,x", "PAIR,CONN,OBST"),
                                             ("0,1,1", "pair factor"), ("0.5,1.5,1", "conn factor")])
def test_bad_training_margins_are_refused_by_name_before_anything_is_written(tmp_path, margins, match, capsys):
    out = tmp_path / "never.zip"
    with pytest.raises(SystemExit) as err:
        train_script.resolve(["--residual", "--residual-mode", "gains", "--margins", margins, "--out", str(out)])
    said = capsys.readouterr().err + str(err.value.code)  # argparse's type errors on stderr, the settings' in the exit
    assert "margins" in said and match in said


@pytest.mark.parametrize("extra", [["--actuator-mix", '{"underactuated": 1}', "--n-fleets", "3"],
                                   ["--actuator-mix", '{"underactuated": 1}', "--n-fleets", "3", "--distribution", "suite"],
                                   ["--centralised", "--n-fleets", "2"]])
def test_margins_reach_every_part_of_a_mixed_or_centralised_training_env(tmp_path, extra):
    cfg = train_script.resolve(["--residual", "--residual-mode", "gains", "--margins", "0.5,1,0.25", "--quiet",
                                "--out", str(tmp_path / "m.zip"), *extra])
    venv, base = train_script.make_training_env(cfg)
    venv.reset()
    if "--centralised" in extra:
        radii = [e.unwrapped.scenario.radii for e in base.envs]
    else:
        radii = [sc.radii for part in getattr(base, "parts", [base])
                 for sc in part.sim.scenarios]
    assert len(radii) >= 2 and all(r.R_bar == 1.5 and r.obstacle_margin == 0.25 for r in radii)
    venv.close()


def test_settings_recorded_before_margins_existed_give_the_same_env_keywords():
    old = {k: v for k, v in train_script.DEFAULTS.items() if k != "margins"}
    assert train_script.env_kwargs_for(old, False) == train_script.env_kwargs_for(dict(train_script.DEFAULTS), False)
    assert "scenario_overrides" not in train_script.env_kwargs_for(old, False)


@pytest.mark.parametrize("extra, match", [(["--centralised"], "not --centralised"),
                                          (["--train-duration", "40"], "does not apply to --distribution suite")])
def test_the_suite_distribution_refuses_what_it_would_ignore(tmp_path, extra, match):
    with pytest.raises(SystemExit, match=match):
        train_script.resolve(["--residual", "--residual-mode", "gains", "--distribution", "suite",
                              "--out", str(tmp_path / "x.zip"), *extra])
