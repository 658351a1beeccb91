"""The pick of switched_suite_v7 (training/v7_pick.py): its rule, and the shipped spec against the committed record."""

import json
import pathlib
import sys

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "baselines"))
sys.path.insert(0, str(ROOT / "training"))

import benchmark as bm  # noqa: E402
import v7_pick as P  # noqa: E402

RECORD = ROOT / "baselines" / "results" / "v7" / "pick.json"
SHIPPED = ROOT / "baselines" / "models" / "switched_suite_v7.switch.json"


def _rows(name, case, rms, successes, n=4):
    return [{"controller": name, "case": case, "seed": 700 + k, "success": int(k < successes), "formation_rms": r}
            for k, r in enumerate([rms] * n)]


def test_the_rule_drops_a_candidate_with_fewer_successes_in_one_case_and_takes_the_lower_mean():
    rows = (_rows("v6", "x", 1.0, 4) + _rows("v6", "y", 1.0, 3)
            + _rows("A", "x", 0.9, 4) + _rows("A", "y", 0.9, 3)
            + _rows("B", "x", 0.5, 4) + _rows("B", "y", 0.5, 2))  # B: the lowest mean, one success fewer in y
    chosen, scores = P.pick(rows, ["x", "y"], base="v6")
    assert chosen == "A" and scores["B"] == (False, 0.5) and scores["A"] == (True, pytest.approx(0.9))
    rows = [r for r in rows if r["controller"] != "B"] + _rows("B", "x", 0.8, 4) + _rows("B", "y", 0.9, 4)
    assert P.pick(rows, ["x", "y"], base="v6")[0] == "B"  # the mean over cases: (0.8 + 0.9) / 2 < 0.9
    rows = [r for r in rows if r["controller"] != "B"] + _rows("B", "x", 0.9, 4) + _rows("B", "y", 0.9, 4)
    assert P.pick(rows, ["x", "y"], base="v6")[0] == "A"  # a tie goes to A
    rows = [r for r in rows if r["controller"] != "A"] + _rows("A", "x", 0.1, 3) + _rows("A", "y", 0.1, 3)
    assert P.pick([r for r in rows if r["controller"] != "B"] + _rows("B", "x", 0.1, 0) + _rows("B", "y", 0.1, 3),
                  ["x", "y"], base="v6")[0] is None


def test_the_candidates_differ_from_v6_only_where_the_preregistration_says():
    base = json.loads((bm.MODELS_DIR / "switched_suite_v6.switch.json").read_text())
    c = P.candidate_specs(base)
    assert {k: v for k, v in c["A"].items() if k != "margins"} == base and c["A"]["margins"] == list(bm.MARGIN_FACTORS)
    def but_clean(s):
        return {k: v for k, v in s.items() if k != "clean"}

    assert but_clean(c["B"]) == but_clean(c["A"]) and c["B"]["clean"] == {"law": {}} != c["A"]["clean"]


def test_the_shipped_v7_is_the_committed_pick_and_the_record_recomputes():
    rec = json.loads(RECORD.read_text())
    cases = list(dict.fromkeys(r["case"] for r in rec["rows"]))
    assert len(cases) == 18 and len(rec["rows"]) == 18 * 3 * rec["episodes"]
    chosen, scores = P.pick(rec["rows"], cases)
    assert chosen == rec["picked"] and {k: list(v) for k, v in scores.items()} == rec["scores"]
    base = json.loads((bm.MODELS_DIR / "switched_suite_v6.switch.json").read_text())
    shipped = json.loads(SHIPPED.read_text())
    assert {k: v for k, v in shipped.items() if k != "fit"} == {k: v for k, v in P.candidate_specs(base)[chosen].items()
                                                                 if k != "fit"}
    assert shipped["fit"]["candidate"] == chosen
    v6 = np.mean([np.mean([r["formation_rms"] for r in rec["rows"] if r["controller"] == "switched_suite_v6"
                           and r["case"] == c]) for c in cases])
    assert scores[chosen][1] < v6  # the pick was lower than v6 on its training seeds (0.667 against 0.719 m)


def test_the_benchmark_runs_v7_on_the_narrowed_radii_merged_with_each_cases_keywords():
    import suite as suite_mod

    ks = {c.name: c for c in bm.discover_policies(log=lambda *a: None)}
    v7, v6 = ks["switched_suite_v7"], ks["switched_suite_v6"]
    assert v7.interface["scenario_overrides"] == {"radii": bm.design_radii(bm.MARGIN_FACTORS)}
    assert "scenario_overrides" not in v6.interface
    assert "design margins x(0.5, 1.0, 1.0)" in v7.description and "margins" not in v6.description
    case = suite_mod.make_suite(episodes=1, cases=["saturated"])[0]
    own, _ = case.episode(case.seeds[0])
    kw, _ = bm.episode_env_kwargs(case, case.seeds[0], v7)
    assert kw["scenario_overrides"] == {**own.get("scenario_overrides", {}), "radii": bm.design_radii(bm.MARGIN_FACTORS)}
    assert own["scenario_overrides"]["duration"] == kw["scenario_overrides"]["duration"]  # the case's kept
