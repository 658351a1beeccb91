"""goals.py --pool: several benchmark runs read as one paired sample, checked against direct computations."""

from __future__ import annotations

import csv
import json
import pathlib
import sys

import numpy as np
import pytest

BASELINES = pathlib.Path(__file__).resolve().parents[1] / "baselines"
sys.path.insert(0, str(BASELINES))

import goals  # noqa: E402

LAWS = ("reference-paper", "reference-tuned")
SWITCH = {"kind": "policy", "path": "m/x.switch.json", "interface": {"residual": True, "dt": 0.1},
          "description": "SwitchedGainsPolicy `x.switch.json` (sha256 aaaaaaaaaaaa): `e.zip` (sha256 bbbbbbbbbbbb)"}


def _case(name, seeds, **change):
    return {"name": name, "env_kwargs": {"scenario": "peng2020-saturated", **change}, "duration": 250.0,
            "seeds": list(seeds), "description": name, "init_jitter": [0.3, 0.1], "random_fleet": False}


def _controller(name, **change):
    base = dict(SWITCH) if name not in LAWS else {"kind": "zero", "path": None, "interface": {"residual": True},
                                                  "description": name}
    return {"name": name, "cases": None, **base, **change}


def _run(d, values, failed=(), controllers=None, cases=None):
    """A benchmark run directory: run.json and episodes.csv of {(case, controller): {seed: rms}}; `failed`: the
    (case, controller, seed) episodes that did not succeed."""
    d.mkdir()
    names = sorted({k for _, k in values})
    seeds = {c: sorted({s for (cc, _), v in values.items() if cc == c for s in v}) for c, _ in values}
    info = {"cases": cases or [_case(c, s) for c, s in seeds.items()],
            "controllers": controllers or [_controller(k) for k in names]}
    (d / "run.json").write_text(json.dumps(info))
    with open(d / "episodes.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["case", "controller", "seed", "success", "failure", "formation_rms"])
        for (c, k), v in values.items():
            for s, x in v.items():
                bad = (c, k, s) in failed
                w.writerow([c, k, s, 0 if bad else 1, "edge" if bad else "", repr(x)])
    return d


def _two_blocks(tmp_path, failed=()):
    """Case a on seeds 10-12 (block one) and 20-23 (block two), case b on block two only; x is 0.8 x the tuned law
    on block one and 1.1 x on block two; the paper's law is 2 m throughout."""
    rng = np.random.default_rng(3)
    tuned = {s: float(rng.uniform(0.5, 1.5)) for s in (*range(10, 13), *range(20, 24))}
    one = {("a", "other"): {10: 9.0},  # a controller not compared, on one seed only: left out of the pool
           ("a", "reference-tuned"): {s: tuned[s] for s in range(10, 13)},
           ("a", "x"): {s: 0.8 * tuned[s] for s in range(10, 13)},
           ("a", "reference-paper"): {s: 2.0 for s in range(10, 13)}}
    two = {("a", "reference-tuned"): {s: tuned[s] for s in range(20, 24)},
           ("a", "x"): {s: 1.1 * tuned[s] for s in range(20, 24)},
           ("a", "reference-paper"): {s: 2.0 for s in range(20, 24)},
           ("b", "reference-tuned"): {s: 1.0 for s in range(20, 24)},
           ("b", "x"): {s: 0.5 for s in range(20, 24)},
           ("b", "reference-paper"): {s: 3.0 for s in range(20, 24)}}
    return _run(tmp_path / "one", one, failed), _run(tmp_path / "two", two, failed), tuned


def test_pool_is_the_union_of_the_episodes_compared_in_pairs(tmp_path, capsys):
    one, two, tuned = _two_blocks(tmp_path, failed={("a", "x", 11), ("a", "reference-paper", 21)})
    res = goals.evaluate_pooled([one, two], "x", ci=True)
    a, b = res["rows"]
    seeds = [*range(10, 13), *range(20, 24)]
    mine = [0.8 * tuned[s] for s in range(10, 13)] + [1.1 * tuned[s] for s in range(20, 24)]
    law = [tuned[s] for s in seeds]
    # the mean over all seven seeds of each, against the tuned law (the better one); x fails one, the paper one
    assert (a["law"], a["episodes"], a["ok"], a["law_ok"]) == ("reference-tuned", 7, 6, 7)
    assert a["rms"] == pytest.approx(np.mean(mine)) and a["law_rms"] == pytest.approx(np.mean(law))
    assert a["change"] == pytest.approx(np.mean(mine) / np.mean(law) - 1.0)
    assert a["ci"] == pytest.approx(goals.paired_interval(mine, law))  # the bootstrap over the pooled seeds
    assert a["discordant"] == (1, 0)  # seed 11 against the tuned law (7/7, the first with the most)
    assert (b["episodes"], b["change"]) == (4, pytest.approx(-0.5))
    assert res["mean_change"] == pytest.approx((np.mean(mine) + 0.5) / (np.mean(law) + 1.0) - 1.0)
    assert res["mean_ci_seeds"] == 4  # only block two has both cases
    assert res["fewer_successes"] == ["a"]
    summary, _ = goals.pool([one, two], ("x", *LAWS))
    assert {r["controller"] for r in summary} == {"x", *LAWS}
    goals.main(["--pool", str(one), str(two), "x", "--ci"])
    out = capsys.readouterr().out
    assert out.startswith(f"Pooled: {one}, {two}.\n")
    assert f"| a | reference-tuned | {np.mean(law):.3f}, 7/7 | {np.mean(mine):.3f}, 6/7 |" in out
    # each run alone is the run's own reading: block one is -20 %, block two +10 %
    assert goals.evaluate_pooled([one], "x")["rows"][0]["change"] == pytest.approx(-0.2)
    assert goals.evaluate_pooled([two], "x")["rows"][0]["change"] == pytest.approx(0.1)


def test_rename_reads_a_controller_of_one_run_under_another_name(tmp_path, capsys):
    one, two, tuned = _two_blocks(tmp_path)
    rows = list(csv.DictReader(open(two / "episodes.csv")))
    with open(two / "episodes.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows({**r, "controller": "cand" if r["controller"] == "x" else r["controller"]} for r in rows)
    info = json.loads((two / "run.json").read_text())
    for k in info["controllers"]:
        if k["name"] == "x":  # the candidate's own file, with another digest
            k.update(name="cand", description=k["description"].replace("aaaaaaaaaaaa", "cccccccccccc"))
    (two / "run.json").write_text(json.dumps(info))
    with pytest.raises(SystemExit, match="not the same seeds"):  # x on block one only, its laws on both
        goals.evaluate_pooled([one, two], "x")
    res = goals.evaluate_pooled([one, two], "x", renames=[("cand", "x")])
    assert res["rows"][0]["episodes"] == 7 and res["pooled"]["renames"] == ["cand=x"]
    goals.main(["--pool", str(one), str(two), "x", "--rename", "cand=x"])
    assert "; renamed: cand=x." in capsys.readouterr().out
    with pytest.raises(SystemExit, match="no run has a controller named"):
        goals.evaluate_pooled([one, two], "x", renames=[("cand", "x"), ("nobody", "y")])
    with pytest.raises(SystemExit, match="--rename applies to --pool"):
        goals.main([str(one), "x", "--rename", "cand=x"])
    with pytest.raises(SystemExit):  # argparse: not OLD=NEW
        goals.main(["--pool", str(one), "x", "--rename", "cand"])


def test_a_rename_waives_the_digests_of_the_renamed_records_only(tmp_path):
    """Two runs whose x runs different files are refused, and a third run's rename onto x does not let them pass
    (it waived the check for every x); the renamed record itself may differ in digest."""
    one, two, _ = _two_blocks(tmp_path)
    info = json.loads((two / "run.json").read_text())
    info["controllers"] = [dict(k, description=k["description"].replace("bbbb", "dddd")) for k in info["controllers"]]
    (two / "run.json").write_text(json.dumps(info))
    three = _run(tmp_path / "three", {("a", k): {30: 1.0} for k in ("cand", *LAWS)},
                 controllers=[_controller("cand", description="`cand.switch.json` (sha256 eeeeeeeeeeee)"),
                              *(_controller(k) for k in LAWS)])
    with pytest.raises(SystemExit, match="controller 'x' is defined differently"):
        goals.evaluate_pooled([one, two, three], "x", renames=[("cand", "x")])
    res = goals.evaluate_pooled([one, three], "x", renames=[("cand", "x")])
    assert res["rows"][0]["episodes"] == 4


def test_pairing_compares_the_seeds_not_their_number(tmp_path):
    """x on seeds 20-23 of case b and the laws on 20-22 and 24: as many seeds, not the same ones."""
    one, two, _ = _two_blocks(tmp_path)
    rows = list(csv.DictReader(open(two / "episodes.csv")))
    for r in rows:
        if r["case"] == "b" and r["controller"] != "x" and r["seed"] == "23":
            r["seed"] = "24"
    with open(two / "episodes.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    with pytest.raises(SystemExit, match="in b, .* not the same seeds"):
        goals.evaluate_pooled([one, two], "x")


@pytest.mark.parametrize("what", ["seed twice", "case", "controller digest", "unpaired", "not a run"])
def test_pool_refuses_what_would_not_be_one_paired_sample(tmp_path, what):
    one, two, _ = _two_blocks(tmp_path)
    info = json.loads((two / "run.json").read_text())
    if what == "seed twice":  # block one again under another directory
        two = _run(tmp_path / "again", {("a", k): {10: 1.0} for k in ("x", *LAWS)})
        match = "seed 10 is in both"
    elif what == "case":
        info["cases"][0]["env_kwargs"]["sensor_noise"] = [0.01, 0.005]
        match = "case 'a' is defined differently"
    elif what == "controller digest":
        info["controllers"] = [dict(k, description=k["description"].replace("bbbb", "dddd")) for k in info["controllers"]]
        match = "controller 'x' is defined differently"
    elif what == "unpaired":
        with open(two / "episodes.csv", "a", newline="") as f:
            csv.writer(f).writerow(["b", "x", 24, 1, "", "0.5"])
        match = "in b, .* not the same seeds"
    else:
        (two / "run.json").write_text("{")
        match = "not a readable benchmark run"
    if what in ("case", "controller digest"):
        (two / "run.json").write_text(json.dumps(info))
    with pytest.raises(SystemExit, match=match):
        goals.main(["--pool", str(one), str(two), "x"])


def test_against_compares_with_one_named_controller_with_paired_intervals_and_no_goals(tmp_path, capsys):
    """--against v: every case against v alone (not the laws, even where a law is lower), the change and the mean
    of hand-computed figures, intervals read against 0 %, no goal lines; bad combinations and names refused."""
    rng = np.random.default_rng(5)
    v = {s: float(rng.uniform(0.5, 1.5)) for s in range(30, 34)}
    d = _run(tmp_path / "r", {("a", "v"): v, ("a", "x"): {s: 0.9 * v[s] for s in v},
                              ("a", "reference-tuned"): {s: 0.1 for s in v},
                              ("b", "v"): {s: 1.0 for s in v}, ("b", "x"): {s: 1.2 for s in v}},
             failed={("b", "x", 31)})
    with open(d / "episodes.csv", newline="") as f:  # the run's summary.csv, as the benchmark writes it
        eps = list(csv.DictReader(f))
    with open(d / "summary.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["case", "controller", "formation_rms_mean", "successes", "episodes"])
        for c, k in dict.fromkeys((r["case"], r["controller"]) for r in eps):
            mine = [r for r in eps if (r["case"], r["controller"]) == (c, k)]
            w.writerow([c, k, repr(float(np.mean([float(r["formation_rms"]) for r in mine]))),
                        sum(int(r["success"]) for r in mine), len(mine)])
    goals.main([str(d), "x", "--against", "v", "--ci"])
    out = capsys.readouterr().out
    mean_v = np.mean(list(v.values()))
    assert f"| a | v | {mean_v:.3f}, 4/4 | {0.9 * mean_v:.3f}, 4/4 | -10.0 % | -10.0 % to -10.0 % |" in out
    assert "| b | v | 1.000, 4/4 | 1.200, 3/4 | +20.0 % |" in out
    both = (0.9 * mean_v + 1.2) / 2
    assert f"Mean over cases: {both:.3f} m against {(mean_v + 1.0) / 2:.3f} m" in out and "fewer successes in: b" in out
    assert "wholly above +0 %: b" in out and "met" not in out.replace("Mean", "")
    for bad, match in ((["--against", "v", "--all-laws"], "one controller"), (["--against", "w"], "not in"),
                       (["--against", "x"], "the controller itself")):
        with pytest.raises(SystemExit, match=match):
            goals.main([str(d), "x", *bad])
    with pytest.raises(ValueError, match="one named controller"):
        goals.comparators(comm_goal=True, against="v")
    assert goals.comparators(against="v") == ("v",)
