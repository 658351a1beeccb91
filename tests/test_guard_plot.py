"""training/guard_plot.py reads the stage-1 reports guard_check.py writes: the right column of the right table."""

import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "training"))

import guard_plot as mod  # noqa: E402


@pytest.mark.parametrize("report", sorted(str(mod.GUARD_DIR / f) for f in mod.REPORTS if (mod.GUARD_DIR / f).is_file())
                         + [str(mod.MID_REPORT)] * mod.MID_REPORT.is_file())
def test_each_committed_report_gives_the_5th_percentile_and_the_18_case_mean(report):
    clear, mean = mod.read_report(pathlib.Path(report).read_text())
    # the same training seeds in every study: v5's rough-wave clearance quantiles 0.320 / 0.443 / 0.576 m and
    # its 18-case mean 0.7301 m; the laws' 5th percentiles 0.508 (paper) and 0.535 m (tuned)
    assert clear[mod.BASE] == 0.443 and mean[mod.BASE] == 0.7301
    assert (clear["reference-paper"], clear["reference-tuned"]) == (0.508, 0.535)
    assert 2 <= len(mean) <= 3 and set(mean) <= set(clear)  # v5 and its candidates, each also in the waves table


def test_a_file_that_is_not_a_report_is_refused(tmp_path):
    with pytest.raises(ValueError, match="not a guard_check.py report"):
        mod.read_report("# something else\n| a | b |\n")
    with pytest.raises(SystemExit, match="none of"):
        mod.main(["--dir", str(tmp_path), "--out", str(tmp_path / "g.png")])


def test_points_are_the_percent_change_of_the_mean_and_the_clearance():
    clear = {mod.BASE: 0.4, "c1": 0.5, "c2": 0.3, "reference-paper": 0.6}
    xs = mod.points(clear, {mod.BASE: 0.8, "c1": 0.82, "c2": 0.76})
    assert [(k, round(x, 9), y) for k, x, y in xs] == [("c1", 2.5, 0.5), ("c2", -5.0, 0.3)]


def test_a_negative_least_clearance_is_read():
    text = (mod.GUARD_DIR / "design.md").read_text().replace("| 0.472 / 0.508 / 0.662 |", "| -0.003 / 0.508 / 0.662 |")
    assert "-0.003" in text and mod.read_report(text)[0]["reference-paper"] == 0.508


def test_the_mid_expert_report_gives_its_point_and_a_missing_one_is_refused(tmp_path):
    if not mod.MID_REPORT.is_file():
        pytest.skip("no mid_waves/design.md")
    (name, x, y), = mod.points(*mod.read_report(mod.MID_REPORT.read_text()))
    # design.md: 18-case means 0.7290 against v5's 0.7301 m, rough-wave 5th percentile 0.530 m
    assert name == "switched_suite_v5_mid_gains_waves" and y == 0.530
    assert x == pytest.approx(100 * (0.7290 / 0.7301 - 1)) and x < 0
    with pytest.raises(SystemExit, match="no such report"):
        mod.main(["--mid", str(tmp_path / "none.md"), "--out", str(tmp_path / "g.png")])
    assert not (tmp_path / "g.png").exists()
