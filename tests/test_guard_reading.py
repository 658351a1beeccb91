"""training/guard_reading.py: the stage-2 reading, against a direct computation on the committed main run."""

import csv
import pathlib
import sys

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "training"))

import guard_reading as mod  # noqa: E402

RUN = ROOT / "baselines" / "results"  # seeds 10000-10019: both wave cases and the whole suite


def _direct(base, cand):
    eps = list(csv.DictReader(open(RUN / "episodes.csv")))
    p5 = {(c, k): float(np.quantile([float(r["closest_obstacle"]) for r in eps if r["case"] == c and r["controller"] == k],
                                    0.05)) for c in mod.WAVES for k in (base, cand)}
    summ = {(r["case"], r["controller"]): r for r in csv.DictReader(open(RUN / "summary.csv"))}
    cases = sorted({c for c, k in summ if k == cand})
    better = {c: min(float(summ[(c, k)]["formation_rms_mean"]) for k in ("reference-paper", "reference-tuned")) for c in cases}
    change = {k: np.mean([float(summ[(c, k)]["formation_rms_mean"]) for c in cases]) / np.mean([better[c] for c in cases]) - 1
              for k in (base, cand)}
    fewer = [c for c in cases if int(summ[(c, cand)]["successes"]) < int(summ[(c, base)]["successes"])]
    return p5, change, fewer


@pytest.mark.parametrize("base, cand", [("switched_suite_v5", "reference-tuned"), ("reference-tuned", "switched_suite_v5")])
def test_the_three_conditions_are_those_of_a_direct_computation(base, cand):
    ok, rows = mod.read(RUN, RUN, base, cand)
    p5, change, fewer = _direct(base, cand)
    clear_ok = all(p5[(c, cand)] > p5[(c, base)] for c in mod.WAVES)
    assert [h for _, h, _ in rows] == [clear_ok, not fewer, change[cand] <= change[base] + 0.01]
    assert ok == all(h for _, h, _ in rows)
    assert f"{p5[('waves-rough', cand)]:.3f} against {p5[('waves-rough', base)]:.3f} m" in rows[0][2]
    assert f"{100 * change[cand]:+.1f} % against {100 * change[base]:+.1f} %" in rows[2][2]
    # the two directions cannot both lift the clearance in both wave cases
    assert not (clear_ok and all(p5[(c, base)] > p5[(c, cand)] for c in mod.WAVES))


def test_a_run_without_the_wave_cases_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="summary.csv"):
        mod.read(tmp_path, tmp_path, "a", "b")


def _copy(src, dst, edit_summary=None, edit_episodes=None):
    dst.mkdir()
    for name, edit in (("summary.csv", edit_summary), ("episodes.csv", edit_episodes)):
        rows = list(csv.DictReader(open(src / name)))
        for r in rows:
            if edit is not None:
                edit(r)
        with open(dst / name, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)


TEST = ROOT / "baselines" / "results" / "guard" / "floor_60000"
BASE, CAND = "switched_suite_v5", "switched_suite_v5_guard1_floor_rough_mid"


def test_the_committed_test_reads_as_recorded_and_each_condition_turns_on_its_own_figures(tmp_path):
    ok, rows = mod.read(TEST / "waves", TEST / "suite", BASE, CAND)
    assert not ok and [h for _, h, _ in rows] == [True, True, False]
    assert rows[2][2] == "-11.5 % against -13.3 %"

    def lower_moderate(r):  # the candidate's moderate-wave clearances below v5's: only that case flips
        if r["controller"] == CAND and r["case"] == "waves-moderate":
            r["closest_obstacle"] = repr(float(r["closest_obstacle"]) - 0.1)

    def fail_nominal(r):  # one success fewer in the suite block only
        if r["controller"] == CAND and r["case"] == "nominal":
            r["successes"] = str(int(r["successes"]) - 1)

    v5_random = next(float(r["formation_rms_mean"]) for r in csv.DictReader(open(TEST / "suite" / "summary.csv"))
                     if r["controller"] == BASE and r["case"] == "random")

    def fix_random(r):  # the candidate's random-fleet mean as v5's: the suite mean then within the point
        if r["controller"] == CAND and r["case"] == "random":
            r["formation_rms_mean"] = repr(v5_random)

    _copy(TEST / "waves", tmp_path / "w", edit_episodes=lower_moderate)
    _copy(TEST / "suite", tmp_path / "s", edit_summary=lambda r: (fail_nominal(r), fix_random(r)))
    ok, rows = mod.read(tmp_path / "w", tmp_path / "s", BASE, CAND)
    assert [h for _, h, _ in rows] == [False, False, True] and not ok
    assert "waves-rough: 0.473 against 0.368 m" in rows[0][2] and rows[1][2] == "suite nominal (9 against 10)"
    _copy(TEST / "suite", tmp_path / "s2", edit_summary=fix_random)
    ok, rows = mod.read(TEST / "waves", tmp_path / "s2", BASE, CAND)
    assert ok and [h for _, h, _ in rows] == [True, True, True]
    _copy(TEST / "suite", tmp_path / "s3", edit_summary=lambda r: r.update(controller="x") if r["controller"] == CAND
          and r["case"] == "noise" else None)
    with pytest.raises(SystemExit, match=r"suite block: .* did not run \['noise'\]"):
        mod.read(TEST / "waves", tmp_path / "s3", BASE, CAND)
