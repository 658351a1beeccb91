"""The pick of switched_suite_v8 (training/v8_pick.py): its rule, its candidates and the check against v7's record."""

import json
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "baselines"))
sys.path.insert(0, str(ROOT / "training"))

import benchmark as bm  # noqa: E402
import v8_pick as P  # noqa: E402


def _rows(name, case, rms, successes, n=4):
    return [{"controller": name, "case": case, "seed": 700 + k, "success": int(k < successes), "failure": "",
             "formation_rms": r} for k, r in enumerate([rms] * n)]


def test_the_rule_keeps_v7s_successes_then_the_lowest_mean_and_ships_only_below_v7():
    v7 = _rows("v7", "x", 1.0, 4) + _rows("v7", "y", 0.6, 3)  # v7's mean over cases 0.8
    rows = v7 + (_rows("C0", "x", 0.7, 4) + _rows("C0", "y", 0.7, 3)      # 0.7, passes
                 + _rows("C1", "x", 0.2, 4) + _rows("C1", "y", 0.2, 2)    # lowest, one success fewer in y
                 + _rows("C2", "x", 0.9, 4) + _rows("C2", "y", 0.5, 4))   # 0.7, passes: a tie with C0
    chosen, scores, base = P.pick(rows, ["x", "y"], ["C0", "C1", "C2"], base="v7")
    assert base == pytest.approx(0.8) and chosen == "C0"  # the tie goes to the lower seed
    assert scores["C1"] == (False, pytest.approx(0.2)) and scores["C2"] == (True, pytest.approx(0.7))
    worse = v7 + _rows("C0", "x", 0.9, 4) + _rows("C0", "y", 0.8, 4)  # passes the successes test, mean 0.85 > 0.8
    assert P.pick(worse, ["x", "y"], ["C0"], base="v7")[0] is None
    equal = v7 + _rows("C0", "x", 0.8, 4) + _rows("C0", "y", 0.8, 4)  # not below v7's mean: no v8
    assert P.pick(equal, ["x", "y"], ["C0"], base="v7")[0] is None
    traded = v7 + _rows("C0", "x", 0.1, 3) + _rows("C0", "y", 0.1, 4)  # as many successes in all, one fewer in x
    chosen, scores, _ = P.pick(traded, ["x", "y"], ["C0"], base="v7")
    assert chosen is None and scores["C0"][0] is False


def test_the_candidates_are_v7_with_only_the_rough_expert_replaced():
    base = json.loads((bm.MODELS_DIR / "switched_suite_v7.switch.json").read_text())
    c = P.candidate_specs(base, [0, 1, 2])
    assert list(c) == ["C0", "C1", "C2"]
    for k, spec in enumerate(c.values()):
        assert spec["rough"] == {"policy": f"gains_suite_v11_seed{k}.zip"} != base["rough"]
        assert {n: v for n, v in spec.items() if n != "rough"} == {n: v for n, v in base.items() if n != "rough"}


def test_v7s_episodes_are_checked_against_its_record_episode_by_episode():
    rec = _rows("A", "x", 1.0, 4)
    assert P.same_as_record(_rows("v7", "x", 1.0, 4), rec, "v7") == []
    changed = _rows("v7", "x", 1.0, 4)
    changed[2]["formation_rms"] = 1.0 + 1e-12
    assert P.same_as_record(changed, rec, "v7") == [("x", 702)]
    assert P.same_as_record(changed[:3], rec, "v7") == [("x", 702), ("x", 703)]  # a missing episode counts
    for field, value in (("success", 0), ("failure", "collision")):
        other = _rows("v7", "x", 1.0, 4)
        other[1][field] = value
        assert P.same_as_record(other, rec, "v7") == [("x", 701)], field
    nan = _rows("v7", "x", float("nan"), 4)
    assert P.same_as_record(nan, _rows("A", "x", float("nan"), 4), "v7") == []  # NaN equals NaN here


RECORD = ROOT / "baselines" / "results" / "v8" / "pick.json"
SEEDS = ROOT / "baselines" / "generalist_seeds_v11"


def test_the_shipped_v8_and_v11_are_the_committed_picks_and_the_records_recompute():
    """switched_suite_v8 is the record's pick with its rough expert the shipped generalist; the generalist is the
    seed pick that `select_checkpoint.pick_candidate` takes from the three seeds' validation files."""
    import hashlib

    import select_checkpoint as sel

    rec = json.loads(RECORD.read_text())
    cases = list(dict.fromkeys(r["case"] for r in rec["rows"]))
    assert len(cases) == 18 and len(rec["rows"]) == 18 * 4 * rec["episodes"] and rec["v7_differs_from_record"] == []
    assert P.same_as_record(rec["rows"], json.loads(P.V7_RECORD.read_text())["rows"]) == []
    names = [f"C{k}" for k in range(len(rec["picks"]))]
    chosen, scores, v7 = P.pick(rec["rows"], cases, names)
    assert chosen == rec["picked"] == "C0" and v7 == pytest.approx(rec["v7_mean"])
    assert {k: list(v) for k, v in scores.items()} == rec["scores"] and scores[chosen][1] < v7
    base = json.loads((bm.MODELS_DIR / "switched_suite_v7.switch.json").read_text())
    shipped = json.loads((bm.MODELS_DIR / "switched_suite_v8.switch.json").read_text())
    want = {**P.candidate_specs(base, [0])["C0"], "rough": {"policy": "gains_suite_v11.zip"}}
    assert {k: v for k, v in shipped.items() if k != "fit"} == {k: v for k, v in want.items() if k != "fit"}

    vals = [json.loads((SEEDS / f"gains_suite_v11_seed{k}.validation.json").read_text()) for k in range(3)]
    picks = [next(c for c in v["candidates"] if c["path"] == v["pick"]) for v in vals]
    best = sel.pick_candidate(picks)
    k = picks.index(best)
    assert k == rec["generalist"] == 0

    def digest(p):
        return hashlib.sha256(p.read_bytes()).hexdigest()

    assert digest(bm.MODELS_DIR / "gains_suite_v11.zip") == digest(SEEDS / f"gains_suite_v11_seed{k}.zip")


def test_v11_and_v8_run_on_the_narrowed_radii_in_the_benchmark():
    ks = {c.name: c for c in bm.discover_policies(log=lambda *a: None)}
    narrowed = {"radii": bm.design_radii(bm.MARGIN_FACTORS)}
    for name in ("gains_suite_v11", "zero-residual:gains_suite_v11", "switched_suite_v8"):
        assert ks[name].interface["scenario_overrides"] == narrowed, name
    assert "scenario_overrides" not in ks["gains_suite_v9"].interface
    assert "R_bar 1.5 m" in ks["zero-residual:gains_suite_v11"].description


@pytest.mark.parametrize("version, columns", [("v7", ["switched_suite_v6", "A", "B"]),
                                              ("v8", ["switched_suite_v7", "C0", "C1", "C2"])])
def test_each_pick_md_table_is_its_pick_json_rows(version, columns):
    import v7_pick as V7

    rec = json.loads((ROOT / "baselines" / "results" / version / "pick.json").read_text())
    md = (ROOT / "baselines" / "results" / version / "pick.md").read_text()
    assert "\n".join(V7.table(rec["rows"], V7.suite_cases(), columns)) in md


def test_the_shipped_v11_keeps_its_narrowed_radii_in_make_env_unless_the_overrides_name_radii():
    from asv_envs.rl import load_policy

    p = load_policy(bm.MODELS_DIR / "gains_suite_v11.zip")
    env = p.make_env(scenario_overrides={"duration": 30.0})
    env.reset(seed=0)
    assert env.unwrapped.scenario.radii.R_bar == 1.5 and env.unwrapped.scenario.duration == 30.0
    for empty in (None, {}):  # an empty override keeps the file's
        env = p.make_env(scenario_overrides=empty)
        env.reset(seed=0)
        assert env.unwrapped.scenario.radii.R_bar == 1.5
    env = p.make_env(scenario_overrides={"radii": {"R_bar": 2.0}})
    env.reset(seed=0)
    assert env.unwrapped.scenario.radii.R_bar == 2.0
    assert p.env_kwargs["scenario_overrides"] == {"radii": bm.design_radii(bm.MARGIN_FACTORS)}  # the file unchanged
