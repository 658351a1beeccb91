"""training/compare_fits.py: a side's RMS and successes per case across fit records, against hand figures."""

import importlib.util
import json
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _module():
    spec = importlib.util.spec_from_file_location("compare_fits", ROOT / "training" / "compare_fits.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _ep(case, side, rms, success):
    return {"case": case, "controller": f"fit-{side}", "formation_rms": rms, "success": success}


def _write(path, episodes):
    path.write_text(json.dumps({"spec": {}, "episodes": episodes}))
    return path


def test_the_table_against_hand_figures(tmp_path, capsys):
    a = _write(tmp_path / "a.json", [_ep("lost", "clean", 0.4, 1), _ep("lost", "clean", 0.2, 0), _ep("lost", "clean", 0.9, 1),
                                     _ep("lost", "rough", 9.0, 1), _ep("gnss", "clean", 0.7, 1)])
    b = _write(tmp_path / "b.json", [_ep("lost", "clean", 0.3, 1), _ep("lost", "clean", 0.5, 1)])
    assert _module().main([str(a), str(b), "--names", "old", "new"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "| case | old clean: RMS [m], successes | new clean: RMS [m], successes |"
    # the mean of the side's own episodes only (the rough one's 9.0 m is left out), successes counted
    assert lines[2] == "| lost | 0.500, 2/3 | 0.400, 2/2 |"  # the mean, not the median (0.4) or a pooled RMS
    assert lines[3] == "| gnss | 0.700, 1/1 | - |"  # a case one record lacks
    assert len(lines) == 4


def test_the_committed_fits_give_the_committed_table():
    """The table in baselines/results/clean_expert/README.md is what the script makes of the committed records."""
    mod = _module()
    fits = {n: json.loads((ROOT / "baselines" / "results" / "switch_fit" / p).read_text())
            for n, p in (("v3", "fit_suite.json"), ("v4", "v4/fit.json"))}
    got = mod.table(fits, ["clean", "unswayed"])
    assert got in (ROOT / "baselines" / "results" / "clean_expert" / "README.md").read_text()


@pytest.mark.parametrize("argv, match", [(["--names", "x", "y"], "one distinct name"), ([], "not a fit_switch")])
def test_bad_options_are_refused_by_name(tmp_path, capsys, argv, match):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"episodes": 3}))
    with pytest.raises(SystemExit) as e:
        _module().main([str(bad), *argv])
    assert e.value.code == 2 and match in capsys.readouterr().err


def test_repeated_names_and_episodes_without_fields_are_refused(tmp_path, capsys):
    good = _write(tmp_path / "good.json", [_ep("lost", "clean", 0.4, 1)])
    bare = _write(tmp_path / "bare.json", [{"case": "lost", "formation_rms": 0.4}])
    for argv, match in (([str(good), str(good), "--names", "x", "x"], "one distinct name"),
                        ([str(bare)], "without its case, controller or success"),
                        ([str(good), "--sides", "mid"], "no episode of the sides")):
        with pytest.raises(SystemExit) as e:
            _module().main(argv)
        assert e.value.code == 2 and match in capsys.readouterr().err
