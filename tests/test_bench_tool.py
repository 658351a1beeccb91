"""`asv-envs bench` helpers that do not time anything: verdict rows and the side-by-side table of --compare."""

import pytest

from asv_envs.tools import bench


def rate_row(key, best, median, unit="vessel-steps/s"):
    return {"key": key, "figure": f"fig {key}", "unit": unit, "best": best, "median": median, "reps": 3,
            "target": None, "op": ">=", "pass": None, "note": ""}


def test_ratio_row_divides_best_by_best_and_median_by_median():
    r = bench._ratio_row("k", "f", rate_row("a", 600.0, 300.0), rate_row("b", 1000.0, 900.0), 0.5, "n")
    assert r["best"] == pytest.approx(0.6) and r["median"] == pytest.approx(1 / 3)
    assert r["pass"] is True and r["target"] == 0.5 and r["op"] == ">="
    r = bench._ratio_row("k", "f", rate_row("a", 400.0, 300.0), rate_row("b", 1000.0, 900.0), 0.5, "n")
    assert r["pass"] is False


def test_compare_table_merges_by_key_and_gives_this_over_other():
    ours = [rate_row("shared", 3000.0, 2000.0), rate_row("new_only", 10.0, 9.0)]
    other = {"results": [rate_row("old_only", 5.0, 4.0), rate_row("shared", 1000.0, 800.0),
                         {"key": "skipped_one", "skipped": "not installed"}]}
    lines = bench._compare_table(ours, other, "abc").splitlines()
    assert lines[0].count("|") == 8 and "abc" in lines[0]
    body = {ln.split("|")[1].strip(): [c.strip() for c in ln.split("|")[2:-1]] for ln in lines[2:]}
    assert body["fig shared"] == ["vessel-steps/s", "3,000", "2,000", "1,000", "800", "3.00×"]
    assert body["fig new_only"][3:] == ["—", "—", "—"]
    assert body["fig old_only"][1:3] == ["—", "—"] and body["fig old_only"][3] == "5"
    assert "skipped_one" in body  # a row without figures keeps its key and shows dashes
    assert body["skipped_one"][1:] == ["—"] * 5


def test_compare_table_marks_times_and_unit_changes():
    ours = [rate_row("t", 2.0, 2.5, unit="s"), rate_row("u", 1.0, 1.0, unit="µs/step")]
    other = {"results": [rate_row("t", 4.0, 4.0, unit="s"), rate_row("u", 1.0, 1.0, unit="ms/step")]}
    lines = bench._compare_table(ours, other, "old").splitlines()
    assert "0.50× (time: lower is better)" in lines[2]
    assert "units differ" in lines[3]


def test_compare_refuses_an_unknown_revision():
    with pytest.raises(ValueError, match="--compare"):
        bench._run_other_commit("no-such-revision-xyz", quick=True)
