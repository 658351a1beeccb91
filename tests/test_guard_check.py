"""training/guard_check.py: the obstacle guard's pre-registered selection rule, against hand rows."""

import json
import math
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "training"))

import guard_check as mod  # noqa: E402

BASE, G1, G2 = mod.BASE, mod.name_of(0.6), mod.name_of(1.0)


def _rows(case, controller, rms, clear, ok=None):
    ok = [1] * len(rms) if ok is None else ok
    return [{"case": case, "controller": controller, "formation_rms": r, "closest_obstacle": c, "success": s}
            for r, c, s in zip(rms, clear, ok)]


def _blocks(g1_clear=(0.5, 0.6, 0.7), g2_rms=1.0, g2_ok=(1, 1, 1)):
    w = (_rows("waves-rough", BASE, [1.0] * 3, [0.1, 0.4, 0.5]) + _rows("waves-rough", G1, [1.0] * 3, list(g1_clear))
         + _rows("waves-rough", G2, [1.0] * 3, [0.3, 0.45, 0.6], list(g2_ok)))
    s = [r for k, rms in ((BASE, 1.0), (G1, 1.005), (G2, g2_rms)) for c in ("a", "b")
         for r in _rows(c, k, [rms] * 2, [math.inf] * 2)]
    return mod.summarise(w), mod.summarise(s)


def test_summary_is_the_mean_the_successes_and_the_clearance_quantiles():
    d = mod.summarise(_rows("c", "k", [1.0, math.nan, 2.0], [0.1, 0.4, 0.5], [1, 0, 1]))[("c", "k")]
    # numpy's linear 5th percentile of (0.1, 0.4, 0.5) is 0.1 + 0.1 x 0.3
    assert d["rms"] == 1.5 and (d["ok"], d["n"]) == (2, 3) and d["clear"] == pytest.approx((0.1, 0.13, 0.4))


def test_the_rule_takes_the_higher_rough_wave_5th_percentile_among_those_that_pass():
    waves, suite = _blocks()
    chosen, why, mean = mod.select(waves, suite, [G1, G2])
    assert chosen == G1 and why == {G1: [], G2: []} and mean[G1] == pytest.approx(1.005)  # 0.51 above 0.315
    # G1 over the 1 % bound on the mean: G2
    waves, suite = _blocks()
    suite[("a", G1)]["rms"] = 1.03
    chosen, why, _ = mod.select(waves, suite, [G1, G2])
    assert chosen == G2 and "18-case mean RMS" in why[G1][0]
    # G2 with one success fewer in rough waves, G1 over the bound: none
    waves, suite = _blocks(g2_ok=(1, 0, 1))
    suite[("a", G1)]["rms"] = 1.03
    chosen, why, _ = mod.select(waves, suite, [G1, G2])
    assert chosen is None and "fewer successes" in why[G2][0]
    # ranked on the 5th percentile, not the median: G2's median is the higher, G1's 5th percentile
    waves, suite = _blocks(g1_clear=(0.4, 0.42, 0.44))
    assert waves[("waves-rough", G2)]["clear"][2] > waves[("waves-rough", G1)]["clear"][2]
    assert mod.select(waves, suite, [G1, G2])[0] == G1
    # a NaN mean does not pass the 1 % bound
    waves, suite = _blocks()
    suite[("a", G1)]["rms"] = math.nan
    chosen, why, _ = mod.select(waves, suite, [G1, G2])
    assert chosen == G2 and "18-case mean RMS" in why[G1][0]
    # the best passing candidate no higher than the base in rough waves: none
    waves, suite = _blocks(g1_clear=(0.1, 0.1, 0.1), g2_rms=2.0)
    chosen, why, _ = mod.select(waves, suite, [G1, G2])
    assert chosen is None and "not above" in why[G1][0]


def test_candidates_are_the_base_spec_plus_a_guard_and_its_experts(tmp_path):
    models = pathlib.Path(mod.bench.MODELS_DIR)
    mod.write_candidates(models, tmp_path)
    base = json.loads((models / f"{BASE}.switch.json").read_text())
    for g in mod.GUARDS:
        spec = json.loads((tmp_path / f"{mod.name_of(g)}.switch.json").read_text())
        assert spec == {**base, "guard": g}
    mod.write_candidates(models, tmp_path, gains="host")
    spec = json.loads((tmp_path / f"{mod.name_of(1.0, 'host')}.switch.json").read_text())
    assert spec == {**base, "guard": 1.0, "guard_gains": "host"} and mod.name_of(1.0, "host").endswith("_guard1_host")
    assert mod.main(["--gains", "floor", "--sides", "rough", "mid", "--guards", "1.0", "--write", str(tmp_path / "s")]) == 0
    (only,) = (tmp_path / "s").glob("*_guard*.switch.json")
    assert only.name == "switched_suite_v5_guard1_floor_rough_mid.switch.json"
    assert json.loads(only.read_text()) == {**base, "guard": 1.0, "guard_gains": "floor", "guard_sides": ["rough", "mid"]}
    for bad in (["--guards", "0"], ["--guards", "1", "1"], ["--sides", "mid", "mid"]):
        with pytest.raises(SystemExit, match="--guards|--sides"):
            mod.main([*bad, "--write", str(tmp_path / "x")])
    assert mod.main(["--gains", "floor", "--write", str(tmp_path / "w")]) == 0  # --write: the specs only, no episode
    spec = json.loads((tmp_path / "w" / f"{mod.name_of(0.6, 'floor')}.switch.json").read_text())
    assert spec == {**base, "guard": 0.6, "guard_gains": "floor"}
    assert sorted(p.name for p in tmp_path.glob("*.zip")) == sorted(
        base[s]["policy"] for s in ("rough", "clean", "mid") if "policy" in base[s])


def test_a_mid_candidate_is_the_base_spec_with_only_its_mid_expert_replaced(tmp_path):
    models = pathlib.Path(mod.bench.MODELS_DIR)
    base = json.loads((models / f"{BASE}.switch.json").read_text())
    mid = tmp_path / "gains_waves.zip"
    mid.write_bytes((models / base["rough"]["policy"]).read_bytes())  # any policy file: only copied here
    assert mod.main(["--mid", str(mid), "--write", str(tmp_path / "m")]) == 0
    specs = sorted(p.name for p in (tmp_path / "m").glob("*.switch.json"))
    assert specs == [f"{BASE}.switch.json", f"{BASE}_mid_gains_waves.switch.json"]
    spec = json.loads((tmp_path / "m" / specs[1]).read_text())
    assert spec == {**base, "mid": {"policy": "gains_waves.zip"}} and base["mid"] != spec["mid"]
    assert (tmp_path / "m" / "gains_waves.zip").read_bytes() == mid.read_bytes()
    for f in mod.experts(base):  # the base's experts beside it, unchanged
        assert (tmp_path / "m" / f).read_bytes() == (models / f).read_bytes()
    for bad, msg in ((["--guards", "1.0"], "drop --guards"), (["--gains", "paper"], "drop --gains"),
                     (["--sides", "mid"], "drop --sides")):
        with pytest.raises(SystemExit, match=msg):
            mod.main(["--mid", str(mid), *bad, "--write", str(tmp_path / "x")])
    with pytest.raises(SystemExit, match="no such policy file"):
        mod.main(["--mid", str(tmp_path / "none.zip"), "--write", str(tmp_path / "x")])
    (tmp_path / "notes.txt").write_text("not a policy")
    (tmp_path / "notes.zip").write_text("not a policy")
    for bad, msg in (("notes.txt", "not a policy file"), ("notes.zip", "not a zip archive")):
        with pytest.raises(SystemExit, match=msg):
            mod.main(["--mid", str(tmp_path / bad), "--write", str(tmp_path / "x")])
    with pytest.raises(SystemExit, match="schedules gains"):  # a pure-RL policy cannot be an expert
        mod.main(["--mid", str(models / "ppo_random.zip"), "--write", str(tmp_path / "x")])
    same = tmp_path / base["mid"]["policy"]
    same.write_bytes(mid.read_bytes())
    with pytest.raises(SystemExit, match="already has an expert file named"):
        mod.main(["--mid", str(same), "--write", str(tmp_path / "x")])
    assert not (tmp_path / "x").exists()  # refused before anything is written
    (tmp_path / "y").mkdir()
    with pytest.raises(ValueError, match="already has an expert file named"):  # the library call too: nothing written
        mod.write_candidates(models, tmp_path / "y", mid=same)
    assert not any((tmp_path / "y").iterdir())


def test_per_seed_lists_each_episode_by_case_in_suite_order_then_seed():
    rows = [{"case": c, "seed": s, "controller": k, "formation_rms": f"{v}"}
            for c, s, k, v in (("waves-rough", 601, BASE, 0.7), ("nominal", 601, BASE, 0.5), ("nominal", 600, BASE, 0.4),
                               ("nominal", 600, G1, 0.45), ("nominal", 601, G1, 0.55), ("waves-rough", 601, G1, 0.75))]
    assert mod.per_seed(rows, [BASE, G1]) == ["| nominal | 600 | 0.4000 | 0.4500 |", "| nominal | 601 | 0.5000 | 0.5500 |",
                                             "| waves-rough | 601 | 0.7000 | 0.7500 |"]
