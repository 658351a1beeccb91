"""training/success_check.py: the episodes a controller fails where the reference law completes, against hand rows."""

import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "training"))

import success_check as mod  # noqa: E402


def _row(seed, controller, success, failure="", rms=1.0, sides=""):
    return {"seed": seed, "controller": controller, "success": success, "failure": failure, "formation_rms": rms,
            "n_vessels": 5, "switch_sides": sides}


ROWS = [_row(1, "sw", 0, "edge", 2.5, "rough rough"), _row(1, "law", 1), _row(1, "tuned", 0, "obstacle"),
        _row(2, "sw", 0, "edge"), _row(2, "law", 0, "edge"), _row(2, "tuned", 1),  # the law fails too: not listed
        _row(3, "sw", 1), _row(3, "law", 1), _row(3, "tuned", 1),
        _row(4, "sw", 0, "obstacle", 0.8, "clean clean"), _row(4, "law", 1), _row(4, "tuned", 1)]


def test_lists_only_the_failures_the_reference_completes():
    assert mod.failures_table(ROWS, "sw", "law") == [1, 4]
    assert mod.failures_table(ROWS, "law", "sw") == []  # the law fails only where sw fails too
    assert mod.failures_table(ROWS, "tuned", "law") == [1]
    text = mod.markdown(ROWS, ["sw", "tuned", "law"], "sw", "law", "cmd", 1.0)
    assert "| sw | 1/4 |" in text and "| tuned | 3/4 |" in text and "| law | 3/4 |" in text
    assert "Episodes `sw` fails where `law` completes: 2" in text
    assert "| 1 | 5 | edge | 2.500 | rough rough | obstacle |" in text
    assert "| 4 | 5 | obstacle | 0.800 | clean clean | ok |" in text
    assert "Episodes `law` fails where `sw` completes: 0" in text
    assert "Exact sign test on these 2 against 0 episodes: p = 0.50 (two-sided)." in text
    # the other way: tuned against law lists seed 1 one way and seed 2 (the law's edge, its sw failed too) the other
    text = mod.markdown(ROWS, ["tuned", "sw", "law"], "tuned", "law", "cmd", 1.0)
    assert "Episodes `law` fails where `tuned` completes: 1" in text
    assert "| 2 | 5 | edge | 1.000 | - | edge |" in text


def test_sign_test_is_the_exact_binomial():  # (goals.sign_test, which success_check.py imports)
    # 5 against 0: 2 x 0.5^5; 5 against 2: 2 x (1 + 7 + 21) / 2^7; equal counts and none: 1
    assert mod.sign_test(5, 0) == pytest.approx(0.0625) and mod.sign_test(0, 5) == pytest.approx(0.0625)
    assert mod.sign_test(5, 2) == pytest.approx(58 / 128)
    assert mod.sign_test(3, 3) == 1.0 and mod.sign_test(0, 0) == 1.0


def test_refuses_held_out_seeds_and_unknown_names(capsys):
    with pytest.raises(SystemExit, match="training seeds only"):
        mod.main(["--seed", "990", "--episodes", "20"])
    with pytest.raises(SystemExit, match="unknown case"):
        mod.main(["--case", "nope", "--episodes", "1"])
    with pytest.raises(SystemExit, match="unknown controller"):
        mod.main(["--episodes", "1", "--controllers", "no-such-controller"])
    with pytest.raises(SystemExit, match="is the controller whose failures"):
        mod.main(["--episodes", "1", "--controllers", "reference-paper"])
    with pytest.raises(SystemExit, match="do not run the case"):
        mod.main(["--episodes", "1", "--controllers", "reference-dead-reckoning", "reference-tuned"])
    with pytest.raises(SystemExit, match="a directory"):
        mod.main(["--episodes", "1", "--out", str(pathlib.Path(__file__).parent)])


def test_runs_each_name_once_on_the_last_training_seed_and_stops_on_an_error(monkeypatch, capsys):
    calls = []

    def fake_run(cases, controllers, workers=2):
        (case,) = cases
        calls.append((case.seeds, [k.name for k in controllers]))
        return [_row(s, k.name, 1) for s in case.seeds for k in controllers], {}

    monkeypatch.setattr(mod.bench, "run", fake_run)
    assert mod.main(["--seed", "999", "--episodes", "1", "--controllers", "reference-tuned", "reference-tuned"]) == 0
    assert calls == [((999,), ["reference-tuned", "reference-paper"])]  # the last training seed; a name once
    assert "| reference-tuned | 1/1 |" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="training seeds only"):
        mod.main(["--seed", "990", "--episodes", "11"])
    monkeypatch.setattr(mod.bench, "run", lambda cases, controllers, workers=2: (
        [dict(_row(1, k.name, 0), failure="error: boom") for k in controllers], {}))
    with pytest.raises(SystemExit, match="episodes raised"):  # an error is not a failure
        mod.main(["--episodes", "1"])
