"""The scripts' and the CLI's argument checks: a bad option is refused by name (exit 2 or a one-line
SystemExit) before anything runs or is written. Each case was a raw traceback, a silent acceptance or
an error after the work, found by an adversarial probe."""

import argparse
import importlib
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _load(rel):
    """The script as a module (its folder on sys.path, as its own imports expect)."""
    path = ROOT / rel
    if str(path.parent) not in sys.path:
        sys.path.insert(0, str(path.parent))
    return importlib.import_module(path.stem)


@pytest.mark.parametrize("argv, match", [
    (["--total-timesteps", "-5"], "--total-timesteps must be an integer >= 1"),
    (["--total-timesteps", "0"], "--total-timesteps must be an integer >= 1"),
    (["--reward-weights", "[1, 2]"], "--reward-weights must be a JSON object"),
    (["--reward-weights", '{"nope": 1}'], "bad env settings.*nope"),
    (["--residual", "--control-params", '{"omega": -5}'], "bad env settings.*omega"),
    (["--scenario", "nope"], "bad env settings.*unknown scenario"),
    (["--n-fleets", "0"], "--n-fleets"), (["--dt", "-1"], "bad env settings.*dt"),
    (["--net-arch", "0,-3"], "--net-arch"), (["--learning-rate", "-1"], "--learning-rate"),
    (["--n-vessels", "3"], "--n-vessels applies only"),
    (["--residual-scale", "0.7"], "--residual-scale .* applies only with --residual"),
])
def test_train_refuses_bad_settings_before_training(tmp_path, argv, match):
    train = _load("training/train.py")
    with pytest.raises(SystemExit, match=match):
        train.resolve(["--out", str(tmp_path / "p.zip"), *argv])
    assert list(tmp_path.iterdir()) == []


def test_train_takes_a_residual_scale_with_a_residual_from_flags_or_config(tmp_path):
    train = _load("training/train.py")
    out = ["--out", str(tmp_path / "p.zip")]
    assert train.resolve([*out, "--residual", "--residual-scale", "0.7"])["residual_scale"] == 0.7
    assert "residual_scale" not in train.env_kwargs_for(train.resolve(out), True)  # pure: none, and no refusal
    assert train.env_kwargs_for(train.resolve([*out, "--residual"]), True)["residual_scale"] == train.TRAIN_RESIDUAL_SCALE
    cfg = tmp_path / "c.json"
    cfg.write_text('{"residual_scale": 0.7}')
    with pytest.raises(SystemExit, match="residual_scale\\) applies only with --residual"):
        train.resolve([*out, "--config", str(cfg)])
    assert train.env_kwargs_for(train.resolve([*out, "--config", str(cfg), "--residual"]), True)["residual_scale"] == 0.7
    cfg.write_text('{"residual_scale": null}')  # a pure run's recorded settings feed back
    assert train.resolve([*out, "--config", str(cfg)])["residual_scale"] is None


def test_train_refuses_an_out_that_is_a_directory_and_malformed_json(tmp_path, capsys):
    train = _load("training/train.py")
    with pytest.raises(SystemExit, match="is a directory"):
        train.resolve(["--out", str(tmp_path)])
    with pytest.raises(SystemExit) as e:
        train.resolve(["--out", str(tmp_path / "p.zip"), "--reward-weights", "{bad"])
    assert e.value.code == 2 and "not valid JSON" in capsys.readouterr().err
    cfg = train.resolve(["--out", str(tmp_path / "p.zip"), "--total-timesteps", "1000"])
    assert cfg["total_timesteps"] == 1000


@pytest.mark.parametrize("argv, match", [
    (["--episodes", "0"], "--episodes must be 1.."), (["--episodes", "100000000000"], "--episodes must be 1.."),
    (["--cases"], "--cases was given without a name"), (["--controllers"], "--controllers was given without a name"),
    (["--seed", "500"], "evaluation seeds"),
    (["--cases", "nope"], "unknown case"), (["--duration", "nan"], "--duration"), (["--out", "/proc/1/x/y"], "--out"),
    (["--controllers", "zero-action", "nope"], "unknown or unavailable"), (["--verify", "-1"], "--verify"),
    (["--workers", "0"], "--workers"), (["--trajectory-case", "nope"], "--trajectory-case"),
    (["--reuse", "MISSING"], "needs an earlier run"),
])
def test_the_benchmark_refuses_bad_options_and_creates_nothing(tmp_path, capsys, argv, match):
    bench = _load("baselines/benchmark.py")
    out = tmp_path / "out"
    argv = [str(tmp_path / "missing") if a == "MISSING" else a for a in argv]
    fast = ["--suite", "smoke", "--episodes", "1", "--duration", "21", "--workers", "1", "--quiet", "--no-plots",
            "--controllers", "zero-action"]  # if a check broke, the run stays short (the case's own options come last)
    with pytest.raises(SystemExit) as e:
        bench.main(["--out", str(out), *fast, *argv])
    assert e.value.code == 2
    assert match.split(".*")[0] in capsys.readouterr().err
    assert not out.exists()


def test_the_benchmark_refuses_a_malformed_reuse_run_and_an_out_that_is_a_file(tmp_path, capsys):
    bench = _load("baselines/benchmark.py")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "run.json").write_text("{bad")
    (bad / "episodes.csv").write_text("case\n")
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as e:
        bench.main(["--out", str(out), "--reuse", str(bad), "--cases", "saturated", "--controllers", "zero-action",
                    "--episodes", "1", "--duration", "21", "--workers", "1", "--quiet", "--no-plots"])
    assert e.value.code == 2 and "not a readable benchmark run" in capsys.readouterr().err and not out.exists()
    (tmp_path / "f").write_text("")
    with pytest.raises(SystemExit) as e:
        bench.main(["--out", str(tmp_path / "f")])
    assert e.value.code == 2 and "is a file" in capsys.readouterr().err


def test_evaluate_seed_lists():
    ev = _load("training/evaluate.py")
    assert ev.seed_list("1000-1003,7") == [1000, 1001, 1002, 1003, 7]
    for bad, match in (("", "no seeds"), ("5-1", "backwards"), ("1000,1000", "each given once"), ("-3", "non-negative"),
                       ("a", "1000-1019")):
        with pytest.raises(argparse.ArgumentTypeError, match=match):
            ev.seed_list(bad)


def test_evaluate_refuses_a_missing_policy_and_a_json_in_a_missing_directory(tmp_path, capsys):
    ev = _load("training/evaluate.py")
    for argv, match in (([str(tmp_path / "none.zip")], "not found"),
                        ([str(ROOT / "baselines/models/ppo_random.zip"), "--seeds", "1000", "--quiet", "--json",
                          str(tmp_path / "no" / "x.json")],
                         "does not exist"),
                        ([str(ROOT / "README.md")], "not a zip")):
        with pytest.raises(SystemExit) as e:
            ev.main(argv)
        assert e.value.code == 2 and match in capsys.readouterr().err


def test_bench_refuses_a_commit_that_does_not_exist_before_running(capsys):
    from asv_envs.tools.bench import main

    with pytest.raises(SystemExit) as e:
        main(["--quick", "--compare", "not-a-commit-anywhere"])
    assert e.value.code == 2 and "is not a commit" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:  # an empty revision is not "no --compare"
        main(["--quick", "--compare", " "])
    assert e.value.code == 2 and "got an empty string" in capsys.readouterr().err


def test_phases_refuses_unknown_controllers_and_an_out_in_a_missing_directory(tmp_path, capsys):
    ph = _load("baselines/phases.py")
    fast = ["--episodes", "1", "--cases", "saturated", "--controllers", "zero-action", "--workers", "1"]
    for argv, match in ((["--controllers", "nope"], "unknown or unavailable"),
                        (["--out", str(tmp_path / "no" / "x.md")], "does not exist")):
        argv = [*fast, *argv]
        with pytest.raises(SystemExit) as e:
            ph.main(argv)
        assert e.value.code == 2 and match in capsys.readouterr().err


def test_goals_fit_switch_select_checkpoint_and_reproduce_name_a_bad_input(tmp_path):
    goals = _load("baselines/goals.py")
    with pytest.raises(SystemExit, match="not a benchmark run"):
        goals.main([str(tmp_path / "none"), "x"])
    (tmp_path / "summary.csv").write_text("a,b\n1,2\n")
    with pytest.raises(SystemExit, match="lacks the columns"):
        goals.main([str(tmp_path), "x"])
    fit = _load("training/fit_switch.py")
    with pytest.raises(SystemExit, match="--cases: unknown case"):
        fit.main(["--cases", "nope", "--out", str(tmp_path / "x.switch.json"), "--rough", "gains_suite_v9.zip",
                  "--clean", "gains_currents.zip"])
    sel = _load("training/select_checkpoint.py")
    with pytest.raises(SystemExit, match="not found"):
        sel.main([str(tmp_path / "none.zip")])
    from asv_envs.tools.reproduce import check_output_dir

    with pytest.raises(ValueError, match="empty string"):
        check_output_dir("")
    assert not (tmp_path / "x.switch.json").exists()
