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
