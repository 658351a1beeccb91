"""benchmark.py --reuse: earlier episodes are kept only when their definitions match, and are verified."""

from __future__ import annotations

import csv
import json
import math
import pathlib
import sys

import pytest

BASELINES = pathlib.Path(__file__).resolve().parents[1] / "baselines"
sys.path.insert(0, str(BASELINES))

import benchmark as bench  # noqa: E402

ARGS = ["--suite", "smoke", "--duration", "4", "--episodes", "2", "--controllers", "reference-paper", "zero-action",
        "--no-plots", "--quiet", "--workers", "1", "--trajectory-case", "random", "--save-trajectories"]
NOT_SAVED = [a for a in ARGS if a != "--save-trajectories"]  # with --no-plots: nothing recorded


def _rows(d):
    with open(d / "episodes.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_reuse_keeps_matching_episodes_and_verifies_them(tmp_path, capsys):
    first, second = tmp_path / "a", tmp_path / "b"
    assert bench.main([*ARGS, "--out", str(first)]) == 0
    assert bench.main([*ARGS, "--out", str(second), "--reuse", str(first), "--verify", "2"]) == 0
    info = json.loads((second / "run.json").read_text())
    # smoke: cases "saturated" and "random", 2 seeds, 2 controllers; "random" seed 0 is recorded (its trajectory is
    # saved), so that case is re-run
    assert info["reused_episodes"] == 4 and len(info["verified_reruns"]) == 2
    assert "2 re-run with identical metrics" in capsys.readouterr().out  # the log and results.md say it alike
    assert "2 of them re-run with identical metrics;" in (second / "results.md").read_text()
    assert [r["case"] for r in _rows(first)] == [r["case"] for r in _rows(second)]  # the same order
    a = {(r["case"], r["controller"], r["seed"]): r for r in _rows(first)}
    for r in _rows(second):  # same episodes, same numbers, whether reused or re-run (the code did not move)
        assert {k: v for k, v in r.items() if k != "wall_s"} == {k: v for k, v in a[r["case"], r["controller"], r["seed"]].items()
                                                                 if k != "wall_s"}


def test_verify_re_runs_each_pair_at_most_once(tmp_path):
    """--verify 4 with two reusable (case, controller) pairs re-runs two different episodes (it re-ran the first
    pair's twice)."""
    first, second = tmp_path / "a", tmp_path / "b"
    assert bench.main([*ARGS, "--out", str(first)]) == 0
    assert bench.main([*ARGS, "--out", str(second), "--reuse", str(first), "--verify", "4"]) == 0
    runs = [(r["case"], r["controller"]) for r in json.loads((second / "run.json").read_text())["verified_reruns"]]
    assert sorted(runs) == [("saturated", "reference-paper"), ("saturated", "zero-action")]


def test_without_plots_or_saved_trajectories_nothing_is_recorded_so_every_episode_is_reused(tmp_path):
    first, second = tmp_path / "a", tmp_path / "b"
    assert bench.main([*NOT_SAVED, "--out", str(first)]) == 0
    assert bench.main([*NOT_SAVED, "--out", str(second), "--reuse", str(first), "--verify", "1"]) == 0
    assert json.loads((second / "run.json").read_text())["reused_episodes"] == 8  # the trajectory case too
    assert not (second / "trajectories.npz").exists()


def test_reuse_refuses_results_the_code_no_longer_gives(tmp_path):
    first, second = tmp_path / "a", tmp_path / "b"
    assert bench.main([*ARGS, "--out", str(first)]) == 0
    rows = _rows(first)
    for r in rows:  # plant a wrong number in every reused row
        if r["case"] == "saturated":
            r["path_speed_error"] = repr(float(r["path_speed_error"]) + 0.01)  # (formation_rms is NaN in 4 s episodes)
    with open(first / "episodes.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    with pytest.raises(SystemExit, match="moved these results"):
        bench.main([*ARGS, "--out", str(second), "--reuse", str(first), "--verify", "1"])


def test_reuse_rtol_accepts_a_last_bit_difference_and_records_it(tmp_path):
    first, second, third = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert bench.main([*ARGS, "--out", str(first)]) == 0
    rows = _rows(first)
    for r in rows:  # as if another machine had run these: every reused row 1e-6 off (relative above 1, absolute below)
        if r["case"] == "saturated":
            x = float(r["path_speed_error"])
            r["path_speed_error"] = repr(x * (1 + 1e-6) if abs(x) >= 1 else x + 1e-6)
    with open(first / "episodes.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    for tol in ("1e-8", "5e-7"):  # a tolerance just under the difference refuses it
        with pytest.raises(SystemExit, match=rf"difference 1e-06, above --verify-tol {float(tol):g}"):
            bench.main([*ARGS, "--out", str(second), "--reuse", str(first), "--verify", "1", "--verify-tol", tol])
    assert bench.main([*ARGS, "--out", str(third), "--reuse", str(first), "--verify", "1", "--verify-tol", "1e-5"]) == 0
    info = json.loads((third / "run.json").read_text())
    (rerun,) = info["verified_reruns"]
    assert rerun["max_difference"] == pytest.approx(1e-6, rel=1e-3) and info["verify_tol"] == 1e-5
    assert "re-run with metrics within 1e-05" in (third / "results.md").read_text()
    import report

    report.main([str(third), "--out", str(tmp_path / "again"), "--no-plots"])  # results.md again from run.json
    assert "re-run with metrics within 1e-05" in (tmp_path / "again" / "results.md").read_text()
    for bad in (["--verify-tol", "-1e-3"], ["--verify-tol", "1"], ["--verify-tol", "nan"],
                ["--verify", "0", "--verify-tol", "1e-5"]):  # out of range, or nothing to apply it to
        with pytest.raises(SystemExit):
            bench.main([*ARGS, "--out", str(second), "--reuse", str(first), *bad])
    with pytest.raises(SystemExit):
        bench.main([*ARGS, "--out", str(second), "--verify-tol", "1e-5"])


def test_difference_is_relative_above_one_and_absolute_below():
    nan, inf, d = float("nan"), float("inf"), bench._difference
    assert d(1.0, "1.0") == 0.0 and d(nan, nan) == 0.0 and d(inf, inf) == 0.0 and d("", "") == 0.0
    assert d(4.0, 2.0) == 0.5 and d(-10.0, -8.0) == pytest.approx(0.2)  # relative: over the larger magnitude
    assert d(0.2, 0.1) == pytest.approx(0.1) and d(-0.003, -0.018) == pytest.approx(0.015)  # absolute near 0
    assert d(0.0, 1e-12) == pytest.approx(1e-12)
    assert d(1.0, inf) == inf and d(nan, 1.0) == inf and d("", 1.0) == inf


def test_reuse_skips_a_changed_case_definition(tmp_path):
    first, second = tmp_path / "a", tmp_path / "b"
    assert bench.main([*ARGS, "--out", str(first)]) == 0
    info = json.loads((first / "run.json").read_text())
    for c in info["cases"]:
        c["duration"] = 99.0  # as if the suite had changed since
    (first / "run.json").write_text(json.dumps(info))
    assert bench.main([*ARGS, "--out", str(second), "--reuse", str(first)]) == 0
    assert json.loads((second / "run.json").read_text())["reused_episodes"] == 0


def test_without_defaults_leaves_out_only_default_valued_control_params():
    """A record from before a ControlParams field existed defines the same controller; a changed value does not."""
    import dataclasses

    from asv_envs.control import ControlParams
    tuned = dataclasses.asdict(bench.tuned_params())
    old = {"name": "x", "interface": {"residual": True, "control_params": {k: v for k, v in tuned.items()
                                                                           if k != "observer_pose"}}}
    now = {"name": "x", "interface": {"residual": True, "control_params": tuned}}
    same = bench._definition(bench._without_defaults(old)) == bench._definition(bench._without_defaults(now))
    assert same
    changed = {"name": "x", "interface": {"residual": True, "control_params": {**tuned, "observer_pose": True}}}
    assert bench._definition(bench._without_defaults(changed)) != bench._definition(bench._without_defaults(old))
    paper = {"name": "x", "interface": {"residual": True, "control_params": dataclasses.asdict(ControlParams())}}
    assert bench._without_defaults(paper)["interface"]["control_params"] == {}
    # a list stored in JSON and the tuple of the dataclass are the same value
    assert bench._without_defaults({"interface": {"control_params": {"K1": [0.2, 0.2, 0.2]}}})["interface"] == {
        "control_params": {}}


def test_skip_leaves_a_pair_out_and_reuse_still_takes_the_rest(tmp_path):
    first, second = tmp_path / "a", tmp_path / "b"
    assert bench.main([*ARGS, "--out", str(first)]) == 0
    assert bench.main([*ARGS, "--out", str(second), "--reuse", str(first), "--skip", "zero-action:saturated"]) == 0
    rows = _rows(second)
    assert not [r for r in rows if r["controller"] == "zero-action" and r["case"] == "saturated"]
    assert [r for r in rows if r["controller"] == "reference-paper" and r["case"] == "saturated"]
    info = json.loads((second / "run.json").read_text())
    assert info["reused_episodes"] == 2  # reference-paper on saturated (random seed 0 is recorded: re-run)
    with pytest.raises(SystemExit):
        bench.main([*ARGS, "--out", str(second), "--skip", "zero-action:no-such-case"])


def test_goals_compare_per_case_better_law():
    import goals

    rows = [{"case": c, "controller": k, "formation_rms_mean": str(v), "successes": str(s), "episodes": "20"}
            for c, k, v, s in [("a", "reference-paper", 2.0, 20), ("a", "reference-tuned", 1.0, 18), ("a", "x", 0.8, 18),
                               ("b", "reference-paper", 1.0, 20), ("b", "reference-tuned", 3.0, 20), ("b", "x", 1.1, 19)]]
    res = goals.compare(rows, "x")
    assert [r["law"] for r in res["rows"]] == ["reference-tuned", "reference-paper"]  # the better law per case
    assert res["mean"] == pytest.approx(0.95) and res["mean_law"] == pytest.approx(1.0)
    assert res["mean_change"] == pytest.approx(-0.05) and res["worst_change"] == pytest.approx(0.1)
    # a: fewer than the paper's law (20), though the better law (tuned, lower RMS) has 18; b: fewer than both
    assert res["fewer_successes"] == ["a", "b"]
    assert (res["rows"][0]["most_ok"], res["rows"][0]["most_ok_law"]) == (20, "reference-paper")
    assert "1.000, 18/20 (reference-paper: 20/20)" in goals.markdown(res, "x")
    # a law without a finite RMS (every episode ended before 20 s) is not the better law, wherever it is listed
    nan = [dict(r, formation_rms_mean="nan") if (r["case"], r["controller"]) == ("b", "reference-paper") else r
           for r in rows]
    res = goals.compare(nan, "x")
    assert res["rows"][1]["law"] == "reference-tuned" and res["rows"][1]["change"] == pytest.approx(1.1 / 3.0 - 1)
    # the controller without a finite RMS in a case: that case is named and the 5 % goal is not claimed
    rows2 = [{"case": c, "controller": k, "formation_rms_mean": v, "successes": "20", "episodes": "20"}
             for c, k, v in [("a", "reference-paper", "1.0"), ("a", "x", "nan"), ("b", "reference-paper", "1.0"),
                             ("b", "x", "0.5")]]
    text = goals.markdown(goals.compare(rows2, "x"), "x")
    assert "- NOT met: no case more than 5 % worse" in text and "No finite RMS of x" in text and "in: a." in text
    with pytest.raises(ValueError, match="formation_rms_mean of a / reference-paper is not a number: ''"):
        goals.compare([dict(r, formation_rms_mean="") if r["controller"] == "reference-paper" else r for r in rows], "x")


def test_goals_comm_goal_takes_the_best_analytic_law_and_only_its_cases():
    import goals

    rows = [{"case": c, "controller": k, "formation_rms_mean": str(v), "successes": str(s), "episodes": "20"}
            for c, k, v, s in [("comm-loss", "reference-paper", 1.1, 20), ("comm-loss", "reference-tuned", 1.2, 20),
                               ("comm-loss", "reference-predictive", 0.75, 20),
                               ("comm-loss", "reference-tuned-predictive", 0.7, 20), ("comm-loss", "x", 0.6, 20),
                               ("noise", "reference-paper", 2.0, 20), ("noise", "x", 0.1, 20)]]
    res = goals.compare(rows, "x", laws=goals.ANALYTIC_LAWS, cases=goals.COMM_CASES)
    assert [r["case"] for r in res["rows"]] == ["comm-loss"]  # only the communication and fault cases
    assert res["rows"][0]["law"] == "reference-tuned-predictive"  # the best of the four
    assert res["worst_change"] == pytest.approx(0.6 / 0.7 - 1)  # -14 %: not the 25 % of the goal
    assert "NOT met: every case at least 25 % lower" in goals.markdown(res, "x", comm_goal=True)
    # without the predictive law the better law is the paper's, and x is 45 % better than it
    assert goals.compare(rows, "x", cases=goals.COMM_CASES)["worst_change"] == pytest.approx(0.6 / 1.1 - 1)


def test_goals_all_laws_takes_the_best_analytic_law_in_every_case(tmp_path, capsys):
    import csv

    import goals

    rows = [{"case": c, "controller": k, "formation_rms_mean": str(v), "successes": str(s), "episodes": "20"}
            for c, k, v, s in [("gnss-outage", "reference-tuned", 0.72, 0), ("gnss-outage", "reference-dead-reckoning", 0.7, 0),
                               ("gnss-outage", "x", 1.4, 0), ("noise", "reference-tuned", 0.7, 20),
                               ("noise", "reference-filtered", 0.5, 20), ("noise", "x", 0.6, 20)]]
    with open(tmp_path / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    goals.main([str(tmp_path), "x", "--all-laws"])
    out = capsys.readouterr().out
    assert "| gnss-outage | reference-dead-reckoning | 0.700, 0/20 | 1.400, 0/20 | +100.0 % |" in out
    assert "| noise | reference-filtered | 0.500, 20/20 | 0.600, 20/20 | +20.0 % |" in out
    goals.main([str(tmp_path), "x"])  # the paper's and the tuned law only
    out = capsys.readouterr().out
    assert "| noise | reference-tuned | 0.700, 20/20 | 0.600, 20/20 | -14.3 % |" in out
    with pytest.raises(SystemExit, match="one of the two"):
        goals.main([str(tmp_path), "x", "--all-laws", "--comm-goal"])


def test_goals_interval_is_paired_over_seeds():
    import numpy as np

    import goals

    law = np.array([0.4, 0.7, 1.0, 1.9, 3.0])  # seeds far apart: only a paired resample keeps the ratio fixed
    lo, hi = goals.paired_interval(1.1 * law, law)
    assert lo == pytest.approx(0.1, abs=1e-12) and hi == pytest.approx(0.1, abs=1e-12)
    assert goals.paired_interval(law, law) == pytest.approx((0.0, 0.0), abs=1e-12)
    for bad in ((law, law[:4]), (law[:1], law[:1]), (law, -law), (np.append(law, np.nan), np.append(law, 1.0))):
        with pytest.raises(ValueError):
            goals.paired_interval(*bad)
    with pytest.raises(ValueError, match="level"):
        goals.paired_interval(law, law, level=95)


def test_goals_interval_matches_the_enumerated_bootstrap():
    import itertools

    import numpy as np

    import goals

    mine, law = np.array([0.62, 0.95, 0.58, 0.71]), np.array([0.66, 0.64, 0.69, 0.70])
    # every resample of 4 seeds is equally likely: the exact bootstrap distribution of the ratio
    exact = np.array([mine[list(i)].mean() / law[list(i)].mean() - 1 for i in itertools.product(range(4), repeat=4)])
    lo, hi = goals.paired_interval(mine, law, resamples=200_000)
    # each end leaves 2.5 % of the exact distribution outside it (the 256 values are discrete: within 1 %)
    assert (exact < lo).mean() == pytest.approx(0.025, abs=0.01) and (exact > hi).mean() == pytest.approx(0.025, abs=0.01)
    assert lo < (mine.mean() / law.mean() - 1) < hi


def test_goals_suite_interval_resamples_whole_seeds_across_cases():
    import numpy as np

    import goals

    rng = np.random.default_rng(3)
    a, b = rng.uniform(0.5, 1.5, (3, 6)), rng.uniform(0.5, 1.5, (3, 6))
    # a seed's cases go together: the same as resampling the per-seed sums over cases, draw for draw
    joint = goals.paired_interval(a, b)
    assert joint == pytest.approx(goals.paired_interval(a.sum(axis=0), b.sum(axis=0)), rel=1e-12)
    assert goals.paired_interval(a.ravel(), b.ravel()) != pytest.approx(joint, rel=1e-3)  # not 18 separate samples


def _write_csv(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _goals_run(d, per, successes=3, failed=()):
    """A run directory with the summary.csv and episodes.csv of {(case, controller): {seed: rms}}; `failed`:
    the (case, controller, seed) episodes that did not succeed (the summary's successes are given)."""
    import numpy as np

    d.mkdir(exist_ok=True)
    summary = [{"case": c, "controller": k, "formation_rms_mean": str(np.nanmean(list(v.values()))),
                "successes": str(successes if isinstance(successes, int) else successes[(c, k)]),
                "episodes": str(len(v))} for (c, k), v in per.items()]
    episodes = [{"case": c, "controller": k, "seed": str(s), "formation_rms": "" if np.isnan(v) else repr(v),
                 "success": "0" if (c, k, s) in failed else "1"}
                for (c, k), vals in per.items() for s, v in vals.items()]
    _write_csv(d / "summary.csv", summary)
    _write_csv(d / "episodes.csv", episodes)
    return str(d)


def test_goals_ci_reads_the_better_laws_episodes(tmp_path, capsys):
    import goals

    seeds = (10, 11, 12)
    per = {("a", "reference-tuned"): [1.0, 0.5, 1.5], ("a", "x"): [1.2, 0.6, 1.8], ("a", "reference-paper"): [2.0] * 3,
           ("b", "reference-paper"): [1.0, 1.0, 1.0], ("b", "x"): [0.9, 0.9, 0.9], ("b", "reference-tuned"): [3.0] * 3}
    run = _goals_run(tmp_path / "r", {k: dict(zip(seeds, v)) for k, v in per.items()})
    goals.main([run, "x", "--ci"])
    out = capsys.readouterr().out
    # case a against the tuned law (x is 1.2 times it at every seed), b against the paper's (0.9 times)
    assert "| a | reference-tuned | 1.000, 3/3 | 1.200, 3/3 | +20.0 % | +20.0 % to +20.0 % |" in out
    assert "| b | reference-paper | 1.000, 3/3 | 0.900, 3/3 | -10.0 % | -10.0 % to -10.0 % |" in out
    assert "- interval wholly above +5 %: a" in out and "- interval straddling +5 %: none" in out
    assert "the mean over cases +0.0 % to +8.0 % (on the 3 seeds finite in every case)" in out
    summary, episodes = goals._read(tmp_path / "r" / "summary.csv"), goals._read(tmp_path / "r" / "episodes.csv")
    res = goals.add_intervals(goals.compare(summary, "x"), "x", episodes)
    # the suite mean per seed: 10: (1.2 + 0.9) / 2.0 - 1 = 5 %, 11: 1.5 / 1.5 - 1 = 0, 12: 2.7 / 2.5 - 1 = 8 %
    lo, hi = res["mean_ci"]
    assert lo == pytest.approx(0.0, abs=1e-12) and hi == pytest.approx(0.08, abs=1e-12)
    # a crashed episode of either side, in either case: that seed leaves its case and the mean
    for row, (case, who) in ((0, ("a", "reference-tuned")), (0, ("a", "x")), (1, ("b", "reference-paper"))):
        eps = [dict(r, formation_rms="") if (r["case"], r["controller"], r["seed"]) == (case, who, "11") else r
               for r in episodes]
        res = goals.add_intervals(goals.compare(summary, "x"), "x", eps)
        assert (res["rows"][row]["ci_seeds"], res["rows"][row]["n_seeds"], res["mean_ci_seeds"]) == (2, 3, 2)
        assert res["rows"][1 - row]["ci_seeds"] == 3
        assert res["mean_ci"][0] == pytest.approx(0.05) and res["mean_ci"][1] == pytest.approx(0.08)  # seeds 10, 12
        assert "(2 of 3 seeds)" in goals.markdown(res, "x")
    with pytest.raises(SystemExit, match="lacks the columns"):  # per_seed's check, reached through main
        _write_csv(tmp_path / "r" / "episodes.csv", [{k: v for k, v in r.items() if k != "formation_rms"} for r in episodes])
        goals.main([run, "x", "--ci"])
    (tmp_path / "r" / "episodes.csv").unlink()
    with pytest.raises(SystemExit, match="--ci"):
        goals.main([run, "x", "--ci"])
    with pytest.raises(SystemExit, match="no case of this comparison"):  # no comm case in the run
        goals.main([run, "x", "--comm-goal"])


def test_goals_several_runs_and_the_interval_plot(tmp_path, capsys):
    import goals

    runs = []
    for j, ratio in enumerate((1.2, 0.9)):
        per = {("a", "reference-paper"): {100 * j + s: 1.0 + s for s in range(2)},
               ("a", "x"): {100 * j + s: ratio * (1.0 + s) for s in range(2)}}
        if j == 1:  # the law ran one seed more: the label gives the controller's seeds
            per[("a", "reference-paper")][102] = 1.0
        runs.append(_goals_run(tmp_path / f"run{j}", per, successes=2))
    with pytest.raises(SystemExit, match="--ci"):
        goals.main([*runs, "x", "--plot", str(tmp_path / "p.png")])
    for bad, why in (("no/p.png", "does not exist"), ("p.xyz", "ending in one of"), ("run0.png/", "is a directory")):
        if bad.endswith("/"):
            (tmp_path / bad).mkdir()
        with pytest.raises(SystemExit, match=why):
            goals.main([*runs, "x", "--ci", "--plot", str(tmp_path / bad)])
    with pytest.raises(SystemExit, match="given twice"):
        goals.main([runs[0], runs[0], "x"])
    with pytest.raises(SystemExit, match="given twice"):  # the same directory by another path
        goals.main([runs[0], str(pathlib.Path(runs[0]) / ".." / "run0"), "x"])
    with pytest.raises(SystemExit, match="not a benchmark run"):  # every run is read before anything is written
        goals.main([*runs, str(tmp_path / "missing"), "x", "--ci", "--plot", str(tmp_path / "p.png")])
    assert not (tmp_path / "p.png").exists()
    capsys.readouterr()
    goals.main([*runs, "x", "--ci", "--plot", str(tmp_path / "p.png")])
    out = capsys.readouterr().out
    # one table per run, each with its own seeds and change
    assert f"## {runs[0]} (seeds 0-1)" in out and f"## {runs[1]} (seeds 100-101)" in out
    assert "| +20.0 % | +20.0 % to +20.0 % |" in out
    # run1's change is of the summary means (the law's extra seed included: 1.35 / (4 / 3) - 1), its interval of
    # the seeds both ran, and the table says so
    assert "| +1.3 % | -10.0 % to -10.0 % (2 of 3 seeds) |" in out
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # what the plot draws: each run its own change and interval, then the suite mean's
    results = {r: goals.evaluate(pathlib.Path(r), "x", ci=True) for r in runs}
    rows, data = goals.plot_rows(results)
    assert rows == ["a", goals.MEAN_ROW]
    (a0, m0), (a1, m1) = data[runs[0]], data[runs[1]]
    assert a0[0] == 0 and a0[1] == pytest.approx(20.0) and a0[2] == pytest.approx((20.0, 20.0))
    assert a1[1] == pytest.approx(-100 * (1 - 0.9 * 1.5 / (4 / 3))) and a1[2] == pytest.approx((-10.0, -10.0))
    assert m0[0] == 1 and m0[1] == pytest.approx(20.0) and m1[2] == pytest.approx((-10.0, -10.0))


def test_goals_fault_cost_pairs_each_case_with_the_saturated_case(tmp_path, capsys):
    import goals

    seeds = (10, 11, 12)
    per = {("saturated", "reference-tuned"): [1.0, 2.0, 3.0], ("saturated", "reference-paper"): [1.5, 1.5, 1.5],
           ("saturated", "x"): [0.5, 1.0, 1.5],
           # the predictive law is not run on the saturated case: its cost is against the tuned law's episodes there
           ("comm-loss", "reference-tuned-predictive"): [1.2, 2.0, 2.5], ("comm-loss", "reference-paper"): [4.0] * 3,
           ("comm-loss", "x"): [0.7, 1.0, math.nan],
           ("vessel-lost", "reference-paper"): [0.6] * 3, ("vessel-lost", "x"): [0.3] * 3}
    run = _goals_run(tmp_path / "r", {k: dict(zip(seeds, v)) for k, v in per.items()})
    goals.main([run, "x", "--comm-goal", "--fault-cost"])
    out = capsys.readouterr().out
    # the law: with 5.7 / 3 = 1.9, without 6 / 3 = 2.0 (all three seeds), cost (0.2 + 0 - 0.5) / 3 = -0.1;
    # the goal's bound 0.75 x 1.9 = 1.425; x: seeds 10 and 11 only (12 did not finish): with 0.85, without 0.75
    assert ("| comm-loss | reference-tuned-predictive (without: reference-tuned) | 1.900 / 2.000 | -0.100 | 1.425 "
            "| 0.850 / 0.750 | +0.100 |") in out
    assert "| vessel-lost | reference-paper | 0.600 / 1.500 | -0.900 | 0.450 | 0.300 / 1.000 | -0.700 |" in out
    # the floor is the best analytic law on the saturated case (the paper's 1.5 below the tuned 2.0); x there 1.0
    assert "without any fault (saturated): reference-paper, 1.500 m; x there: 1.000 m (-33.3 %)." in out
    # comm-loss's bound 1.425 is 5 % below the floor; vessel-lost's fleet is not the floor's
    assert "cost): comm-loss (-5.0 %)\n" in out and "- not set against it: vessel-lost" in out
    with pytest.raises(SystemExit, match="give --comm-goal"):
        goals.main([run, "x", "--fault-cost"])


@pytest.mark.parametrize("params", [{"link_prediction": 1.0}, {"dead_reckoning": True}])
def test_a_law_run_only_where_its_addition_acts_is_its_base_law_on_the_saturated_case(params):
    """goals.SAME_WITHOUT_FAULT: on perfect links with every fix present, prediction and dead reckoning change
    nothing, so a fault's cost to such a law is taken against its base law's saturated episodes."""
    import gymnasium as gym
    import numpy as np

    from asv_envs.control.params import ControlParams

    runs = []
    for cp in (ControlParams(**params), ControlParams()):
        env = gym.make("ASVFormationResidual-v0", scenario="peng2020-saturated", control_params=cp)
        env.reset(seed=3)
        for _ in range(300):  # 30 s, through the start's transient
            info = env.step(np.zeros(env.action_space.shape))[-1]
        runs.append((info["eta"], info["tau"], info["theta"]))
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)


def test_goals_ci_counts_the_discordant_successes_against_the_law_with_the_most(tmp_path, capsys):
    import goals

    seeds = range(10, 17)
    per = {(c, k): {s: 1.0 for s in seeds} for c in ("a", "b") for k in ("reference-paper", "reference-tuned", "x")}
    # case a: x fails 10-14, the paper's law (the most successes, 6/7) only 15; the tuned law (better RMS, 4/7)
    # is not the one compared; case b: nobody fails
    failed = {("a", "x", s) for s in range(10, 15)} | {("a", "reference-paper", 15)} | \
        {("a", "reference-tuned", s) for s in (10, 11, 12)}
    for s in seeds:
        per[("a", "reference-tuned")][s] = 0.9
    ok = {k: 7 for k in per} | {("a", "x"): 2, ("a", "reference-paper"): 6, ("a", "reference-tuned"): 4}
    run = _goals_run(tmp_path / "r", per, successes=ok, failed=failed)
    goals.main([run, "x", "--ci"])
    out = capsys.readouterr().out
    # 5 against 1: p = 2 x (1 + 6) / 2^6
    assert "(exact sign test): a 5 to 1 against reference-paper (p = 0.22)\n" in out
    res = goals.evaluate(pathlib.Path(run), "x", ci=True)
    assert [r["discordant"] for r in res["rows"]] == [(5, 1), (0, 0)]
    assert goals.sign_test(5, 1) == pytest.approx(14 / 64)


def test_goals_clearance_is_each_controllers_least_quantile_and_median(tmp_path, capsys):
    import goals

    rows = [{"case": c, "controller": k, "seed": str(s), "closest_obstacle": v}
            for c, k, vals in [("a", "reference-paper", ["0.5", "0.7", "0.9"]), ("a", "reference-tuned", ["0.6"] * 3),
                               ("a", "x", ["0.1", "0.4", "0.55"]), ("b", "x", ["inf"] * 3),  # b has no obstacle
                               ("c", "reference-paper", ["0.2"] * 3), ("c", "x", ["0.3"] * 3)]
            for s, v in enumerate(vals)]
    got = goals.clearance(rows, "x")
    assert [c for c, _ in got] == ["a", "c"]
    a = dict(got)["a"]
    # numpy's linear 5th percentile of (0.1, 0.4, 0.55): 0.1 + 0.1 x (0.4 - 0.1); the medians 0.7, 0.6, 0.4
    assert a["x"] == pytest.approx((0.1, 0.13, 0.4)) and a["reference-paper"] == pytest.approx((0.5, 0.52, 0.7))
    text = goals.clearance_markdown(got, "x")
    assert "| a | 0.500 / 0.520 / 0.700 | 0.600 / 0.600 / 0.600 | 0.100 / 0.130 / 0.400 | x |" in text
    assert text.endswith("below every law's: a")  # not c, where x keeps more than the paper's law


def test_goals_margin_laws_widen_the_all_laws_comparison_only_when_asked(tmp_path, capsys):
    import csv

    import goals

    rows = [{"case": c, "controller": k, "formation_rms_mean": str(v), "successes": str(s), "episodes": "10"}
            for c, k, v, s in [("noise", "reference-tuned", 0.7, 10), ("noise", "reference-filtered-still", 0.65, 10),
                               ("noise", "reference-filtered-still-margins", 0.5, 10), ("noise", "x", 0.6, 10),
                               ("comm-loss", "reference-paper-margins", 0.55, 10),
                               ("comm-loss", "reference-predictive-margins", 0.4, 9), ("comm-loss", "x", 0.5, 10)]]
    with open(tmp_path / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    goals.main([str(tmp_path), "x", "--all-laws"])  # the pre-registered set: no margin law but the paper's
    out = capsys.readouterr().out
    assert "| noise | reference-filtered-still | 0.650, 10/10 | 0.600, 10/10 | -7.7 % |" in out
    assert "| comm-loss | reference-paper-margins | 0.550, 10/10 | 0.500, 10/10 | -9.1 % |" in out
    goals.main([str(tmp_path), "x", "--all-laws", "--margin-laws"])
    out = capsys.readouterr().out
    assert "| noise | reference-filtered-still-margins | 0.500, 10/10 | 0.600, 10/10 | +20.0 % |" in out
    assert ("| comm-loss | reference-predictive-margins | 0.400, 9/10 (reference-paper-margins: 10/10) | 0.500, 10/10 "
            "| +25.0 % |") in out
    with pytest.raises(SystemExit, match="give --all-laws or --comm-goal"):
        goals.main([str(tmp_path), "x", "--margin-laws"])
    assert goals.comparators() == goals.LAWS and goals.comparators(all_laws=True) == goals.ANALYTIC_LAWS
    assert goals.comparators(comm_goal=True, margin_laws=True) == goals.ANALYTIC_LAWS + goals.MARGIN_LAWS


def test_the_margin_laws_are_their_laws_on_the_narrowed_radii_and_goals_names_each():
    import benchmark as bm
    import goals

    ks = {c.name: c for c in bm.builtin_controllers()}
    assert tuple(f"{n}-margins" for n in bm.MARGIN_LAWS) == goals.MARGIN_LAWS
    for n in bm.MARGIN_LAWS:
        law, m = ks[n], ks[f"{n}-margins"]
        assert m.interface == {**law.interface, "scenario_overrides": {"radii": bm.design_radii(bm.MARGIN_FACTORS)}}
        assert m.cases == law.cases and m.kind == law.kind
    assert ks["reference-paper-margins"].interface["scenario_overrides"] == ks["reference-filtered-margins"].interface[
        "scenario_overrides"]
    for k, v in goals.SAME_WITHOUT_FAULT.items():  # each law there is its base law plus an addition (or margins too)
        assert ks[k].interface.get("scenario_overrides") == ks[v].interface.get("scenario_overrides")


def test_goals_margin_laws_refuses_a_run_without_them_and_the_fault_floor_is_of_the_compared_laws(tmp_path):
    import csv

    import goals

    rows = [{"case": "noise", "controller": k, "formation_rms_mean": str(v), "successes": "10", "episodes": "10"}
            for k, v in (("reference-tuned", 0.7), ("x", 0.6))]
    with open(tmp_path / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    with pytest.raises(SystemExit, match="none of the margin laws"):
        goals.main([str(tmp_path), "x", "--all-laws", "--margin-laws"])
    eps = [{"case": "saturated", "controller": k, "seed": str(s), "formation_rms": str(v), "success": "1"}
           for k, v in (("reference-paper-margins", 0.55), ("reference-filtered-margins", 0.5), ("x", 0.52))
           for s in (1, 2)]
    res = {"rows": []}
    assert goals.add_fault_cost(dict(res), "x", eps)["best_base"] == ("reference-paper-margins", pytest.approx(0.55))
    wide = goals.add_fault_cost(dict(res), "x", eps, laws=goals.comparators(comm_goal=True, margin_laws=True))
    assert wide["best_base"] == ("reference-filtered-margins", pytest.approx(0.5)) and wide["base"] == pytest.approx(0.52)
