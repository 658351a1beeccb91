"""Reproduction of the paper's simulation (asv_envs.reproduce, the `asv-envs reproduce` CLI).

Figures of merit are recomputed here from the recorded trajectory with the spec's formulas
(conftest), not read from the package's metrics, and then compared with those metrics.
"""

import json
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from asv_envs.tools.reproduce import check_claims, metrics, reproduce, simulate

LIMITS = (2.0, 2.0, 1.5)
TRAJ_KEYS_TN3 = ("eta", "nu", "nu_hat", "zeta_hat", "zeta", "tau", "eta_des")
FIGURES = ("fig3_trajectories.png", "fig4_formation_errors.png", "fig5_velocity_recovery.png",
           "fig6_disturbance_estimation.png", "fig7_distances.png", "fig8_control_inputs.png")


def figures_of_merit(spec, traj):
    """Safety, formation and observer figures from the trajectory alone, with the spec's formulas."""
    t, eta = traj["t"], traj["eta"]
    p = eta[..., :2]
    d = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1)
    iu = np.triu_indices(eta.shape[1], 1)
    eta_des = np.array([spec.eta_des(tk, th) for tk, th in zip(t, traj["theta"])])
    err = np.linalg.norm(eta[..., :2] - eta_des[..., :2], axis=-1).max(axis=1)
    centre = np.min([np.hypot(p[..., 0] - ox, p[..., 1] - oy) for ox, oy, _ in spec.obstacles])
    after5 = t >= 5.0
    return {
        "min_pair": d[:, iu[0], iu[1]].min(),
        "max_edge": max(d[:, i, j].max() for i, j in spec.edges),
        "min_centre_distance": centre,
        "err": err,
        "eta_des": eta_des,
        "observer_rms": math.sqrt(np.mean((traj["nu"][after5] - traj["nu_hat"][after5]) ** 2)),
    }


def _at(t, when):
    return int(np.argmin(np.abs(t - when)))


@pytest.fixture(scope="module", params=[None, LIMITS], ids=["nominal", "saturated"])
def short_run(request):
    traj, wall, sc = simulate("peng2020", actuator_limits=request.param, duration=40.0, progress=False)
    return request.param, traj, wall, sc


def test_short_run_records_the_documented_arrays(short_run):
    _, traj, _, sc = short_run
    T = len(traj["t"])
    assert T == 801  # 40 s at 0.05 s, both ends included
    np.testing.assert_allclose(np.diff(traj["t"]), 0.05, rtol=0, atol=1e-9)
    assert traj["t"][0] == 0.0 and traj["t"][-1] == pytest.approx(40.0, abs=1e-9)
    for k in TRAJ_KEYS_TN3:
        assert traj[k].shape == (T, 5, 3), k
        assert np.all(np.isfinite(traj[k])), k
    assert traj["theta"].shape == (T,)
    np.testing.assert_array_equal(traj["edges"], [[0, 1], [0, 2], [2, 4]])
    np.testing.assert_array_equal(traj["obstacles"], [[23, 35, 6], [35, 23, 6]])
    assert not bool(traj["diverged"])
    np.testing.assert_array_equal(traj["eta"][0], sc.initial_eta)


def test_short_run_meets_the_papers_claims(spec, short_run):
    limits, traj, wall, sc = short_run
    f = figures_of_merit(spec, traj)
    assert f["min_pair"] > 1.0  # no pair closer than R
    assert f["max_edge"] < 6.0  # no edge beyond R_bar_m
    assert f["observer_rms"] < 1e-3
    if limits is None:
        assert f["err"][_at(traj["t"], 30.0)] < 0.01
    # the kernel's per-step extrema agree (they see every control step, the samples only every 10th)
    assert traj["min_pair"].min() > 1.0 and traj["min_pair"].min() <= f["min_pair"] + 1e-12
    assert traj["max_edge"].max() < 6.0 and traj["max_edge"].max() >= f["max_edge"] - 1e-12
    # formation errors really went through the connectivity phase (not a trivially static run)
    assert f["err"][_at(traj["t"], 20.0)] > 0.1 or f["err"].max() > 1.0


def test_recorded_targets_and_lumped_disturbance_are_the_spec_formulas(spec, short_run):
    _, traj, _, _ = short_run
    f = figures_of_merit(spec, traj)
    np.testing.assert_allclose(traj["eta_des"], f["eta_des"], rtol=0, atol=1e-12)
    for k in range(0, len(traj["t"]), 37):
        for i in range(5):
            nu = traj["nu"][k, i]
            ref = spec.Minv @ (spec.w(traj["t"][k]) - spec.C(nu) @ nu - spec.D(nu) @ nu)
            np.testing.assert_allclose(traj["zeta"][k, i], ref, rtol=1e-12, atol=1e-13)
    after5 = traj["t"] >= 5.0
    assert np.sqrt(np.mean((traj["zeta"][after5] - traj["zeta_hat"][after5]) ** 2)) < 0.02


def test_short_run_respects_the_actuator_limits(short_run):
    limits, traj, _, _ = short_run
    peak = np.abs(traj["tau"]).max(axis=(0, 1))
    if limits is None:
        assert np.all(peak > np.array(LIMITS))  # the paper's unlimited law uses far more
    else:
        assert np.all(peak <= np.array(limits) + 1e-12)
        np.testing.assert_allclose(peak, limits)  # and it does saturate


def test_metrics_agree_with_the_independent_figures(spec, short_run):
    limits, traj, wall, sc = short_run
    m = metrics(traj, sc, wall)
    f = figures_of_merit(spec, traj)
    assert m["closest_pair_m"] == pytest.approx(traj["min_pair"].min(), abs=1e-12)
    assert m["longest_edge_m"] == pytest.approx(traj["max_edge"].max(), abs=1e-12)
    assert m["observer_velocity_error_rms_after_5s_total"] == pytest.approx(f["observer_rms"], rel=1e-9)
    assert m["formation_error_at_30s_m"] == pytest.approx(f["err"][_at(traj["t"], 30.0)], abs=1e-3)
    assert m["formation_error_max_after_210s_m"] is None  # a 40 s run has no static-line phase
    assert m["completed"] and not m["diverged"]
    claims, informational = check_claims(m)
    assert claims["no pair closer than R"] and claims["every edge shorter than R_bar_m"]
    both = {**claims, **informational}
    assert both["formation error < 0.01 m at 30 s"] == (m["formation_error_at_30s_m"] < 0.01)
    assert both["observer velocity error RMS < 1e-3 m/s after 5 s"]


def test_with_actuator_limits_only_the_safety_claims_count(short_run):
    limits, traj, wall, sc = short_run
    m = metrics(traj, sc.replace(actuator_limits=LIMITS), wall)
    claims, informational = check_claims(m)
    assert set(claims) == {"no pair closer than R", "every edge shorter than R_bar_m",
                           "every ship outside the obstacles", "completed without divergence"}
    assert all(claims.values())
    assert "formation error < 0.01 m at 30 s" in informational


def test_simulating_the_saturated_preset_applies_its_limits():
    traj, wall, sc = simulate("peng2020-saturated", duration=5.0, progress=False)
    assert np.all(np.abs(traj["tau"]).max(axis=(0, 1)) <= np.array(LIMITS) + 1e-12)


def test_simulate_rejects_a_bad_duration():
    with pytest.raises(ValueError, match="duration"):
        simulate("peng2020", duration=0.0, progress=False)


def test_reproduce_writes_trajectory_metrics_and_figures(tmp_path):
    out = tmp_path / "run"
    m = reproduce(out, duration=20.0, progress=False)
    with np.load(out / "trajectory.npz") as z:
        data = {k: z[k] for k in z.files}
    T = len(data["t"])
    assert data["t"].shape == (T,) and T >= 401
    assert np.all(np.diff(data["t"]) <= 0.05 + 1e-9) and data["t"][-1] == pytest.approx(20.0, abs=1e-9)
    for k in TRAJ_KEYS_TN3:
        assert data[k].shape == (T, 5, 3), k
    assert data["theta"].shape == (T,)
    assert data["edges"].shape == (3, 2) and data["obstacles"].shape == (2, 3)
    on_disk = json.loads((out / "metrics.json").read_text())
    assert on_disk["scenario"] == "peng2020" and on_disk["duration_s"] == pytest.approx(20.0)
    assert on_disk["claims"] == m["claims"] and all(isinstance(v, bool) for v in on_disk["claims"].values())
    assert on_disk["claims"]["no pair closer than R"] and on_disk["claims"]["every edge shorter than R_bar_m"]
    assert on_disk["closest_pair_m"] == pytest.approx(data["min_pair"].min())
    names = sorted(pathlib.Path(p).name for p in m["figures"])
    assert names == sorted(FIGURES)
    import matplotlib.image

    for name in FIGURES:
        raw = (out / name).read_bytes()
        assert raw[:8] == b"\x89PNG\r\n\x1a\n", name
        img = matplotlib.image.imread(out / name)
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100 and img.std() > 0.01, name


# ----------------------------------------------------------------------------- the CLI


def _cli():
    exe = pathlib.Path(sys.executable).with_name("asv-envs")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "asv_envs.tools.cli"]


def _run(*args, timeout=600):
    return subprocess.run(_cli() + list(args), capture_output=True, text=True, timeout=timeout)


def _no_traceback(res):
    assert "Traceback" not in res.stderr, res.stderr


def test_cli_reproduce_passing_run_exits_0_and_writes_figures_only_on_request(tmp_path):
    out = tmp_path / "cli"
    res = _run("reproduce", "peng2020", "--out", str(out), "--duration", "10", "--quiet")
    assert res.returncode == 0, res.stderr
    claims = json.loads((out / "metrics.json").read_text())["claims"]
    assert claims and all(claims.values())
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "trajectory.npz"]  # no figures by default
    assert "closest pair" in res.stdout and "[PASS] completed without divergence" in res.stdout
    res = _run("reproduce", "peng2020", "--out", str(tmp_path / "fig"), "--duration", "10", "--quiet", "--figures",
               "--actuator-limits", "2,2,1.5")
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in (tmp_path / "fig").iterdir()) == sorted(FIGURES + ("metrics.json", "trajectory.npz"))
    assert "6 figures" in res.stdout


def test_cli_failed_claim_exits_1(tmp_path):
    # with 0.05 N limits the fleet cannot keep up with the leader: an edge stretches beyond R_bar_m = 6 m
    out = tmp_path / "weak"
    res = _run("reproduce", "peng2020", "--out", str(out), "--duration", "60", "--quiet",
               "--actuator-limits", "0.05,0.05,0.05")
    assert res.returncode == 1, res.stderr
    _no_traceback(res)
    with np.load(out / "trajectory.npz") as z:
        p = z["eta"][..., :2]
        edge = max(np.linalg.norm(p[:, i] - p[:, j], axis=-1).max() for i, j in z["edges"])
    assert edge > 6.0  # independent of the package's metrics
    claims = json.loads((out / "metrics.json").read_text())["claims"]
    assert claims["every edge shorter than R_bar_m"] is False
    assert "[FAIL] every edge shorter than R_bar_m" in res.stdout


@pytest.mark.parametrize("limits", ["2,2", "2,2,-1", "a,b,c", "2,2,1.5,1", "nan,2,2", "inf,2,2", "2,0,2"])
def test_cli_rejects_bad_actuator_limits_before_touching_the_disk(tmp_path, limits):
    out = tmp_path / "bad"
    res = _run("reproduce", "peng2020", "--out", str(out), "--duration", "1", "--quiet", f"--actuator-limits={limits}")
    assert res.returncode == 2
    _no_traceback(res)
    assert "actuator-limits" in res.stderr
    assert not out.exists()


@pytest.mark.parametrize("duration", ["0", "-5", "nan", "inf", "1e12", "2500.1", "0.01", "ten"])
def test_cli_rejects_bad_durations_before_touching_the_disk(tmp_path, duration):
    out = tmp_path / "bad"
    res = _run("reproduce", "peng2020", "--out", str(out), f"--duration={duration}", "--quiet")
    assert res.returncode == 2, res.stderr
    _no_traceback(res)
    assert "duration" in res.stderr
    assert not out.exists()


def test_cli_rejects_an_unknown_paper(tmp_path):
    res = _run("reproduce", "peng2021", "--out", str(tmp_path / "x"), "--duration", "1", "--quiet")
    assert res.returncode == 2 and "peng2021" in res.stderr
    assert not (tmp_path / "x").exists()


def test_cli_rejects_an_out_that_is_a_file_or_under_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("keep")
    for out in (f, f / "sub"):
        res = _run("reproduce", "peng2020", "--out", str(out), "--duration", "1", "--quiet")
        assert res.returncode == 2, res.stderr
        _no_traceback(res)
        assert "not a directory" in res.stderr
    assert f.read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_cli_refuses_a_non_empty_out_unless_overwrite(tmp_path):
    out = tmp_path / "run"
    assert _run("reproduce", "peng2020", "--out", str(out), "--duration", "1", "--quiet", "--figures").returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert len(before) == 8
    res = _run("reproduce", "peng2020", "--out", str(out), "--duration", "2", "--quiet")
    assert res.returncode == 2 and "--overwrite" in res.stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # not silently overwritten
    res = _run("reproduce", "peng2020", "--out", str(out), "--duration", "2", "--quiet", "--overwrite")
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "trajectory.npz"]  # replaced, not merged
    assert json.loads((out / "metrics.json").read_text())["duration_s"] == pytest.approx(2.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no temporary directory left behind
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _run("reproduce", "peng2020", "--out", str(empty), "--duration", "1", "--quiet").returncode == 0


def test_overwrite_never_replaces_a_directory_that_is_not_an_earlier_result(tmp_path, monkeypatch):
    other = tmp_path / "home"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    (other / "metrics.json").write_text("{}")
    res = _run("reproduce", "peng2020", "--out", str(other), "--duration", "1", "--quiet", "--overwrite")
    assert res.returncode == 2 and "notes.txt" in res.stderr
    assert sorted(p.name for p in other.iterdir()) == ["metrics.json", "notes.txt"]
    from asv_envs.tools.reproduce import check_output_dir

    (other / "notes.txt").unlink()
    monkeypatch.chdir(other)  # an earlier result, but the current directory
    with pytest.raises(ValueError, match="current directory"):
        check_output_dir(".", overwrite=True)
    monkeypatch.chdir(tmp_path)
    assert check_output_dir(other, overwrite=True) == other  # the same directory, from elsewhere
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.chdir(empty)  # an empty current directory is not replaced either (it would be renamed away)
    with pytest.raises(ValueError, match="current directory"):
        check_output_dir(".")
    monkeypatch.chdir(tmp_path)
    for name, target in (("loop", "loop"), ("dangling", "nowhere/deep/out")):
        (tmp_path / name).symlink_to(target)
        with pytest.raises(ValueError, match="symbolic link to nothing"):
            check_output_dir(tmp_path / name)
    assert not (tmp_path / "nowhere").exists()


def test_cli_refuses_a_name_too_long_for_the_file_system_before_running(tmp_path):
    """A name the file system takes but whose temporary directory beside it (".<name>.tmp-<pid>-<hex>") it does
    not, and a name it does not take at all: exit 2 before the simulation, nothing created (the first ran the
    whole simulation, then failed with an OSError and left newdir/ behind; the second was an OSError, exit 3)."""
    for name, match in (("b" * 245, "245 bytes; at most"), ("b" * 300, "300 bytes, longer than"),
                        ("\u6587" * 80, "240 bytes; at most"),  # 80 characters of 3 bytes each: the limit is bytes
                        ("\u6587" * 90, "270 bytes, longer than")):
        res = _run("reproduce", "peng2020", "--out", str(tmp_path / "newdir" / name), "--duration", "1", "--quiet")
        assert res.returncode == 2 and match in res.stderr, res.stderr
        _no_traceback(res)
    assert list(tmp_path.iterdir()) == []
    target = tmp_path / ("t" * 245)  # a short link to a long name: the temporary directory takes the target's
    target.mkdir()
    (tmp_path / "short").symlink_to(target)
    res = _run("reproduce", "peng2020", "--out", str(tmp_path / "short"), "--duration", "1", "--quiet")
    assert res.returncode == 2 and "245 bytes; at most" in res.stderr, res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["short", target.name] and not any(target.iterdir())


def test_cli_io_error_while_writing_exits_3_with_one_line_and_leaves_nothing(tmp_path, monkeypatch, capsys):
    # the checks pass, then writing the result fails (a full disk): one line, exit 3, no directory left
    import asv_envs.tools.reproduce as rep
    from asv_envs.tools import cli

    def full(path, **arrays):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(rep.np, "savez", full)
    out = tmp_path / "run"
    argv = ["reproduce", "peng2020", "--out", str(out), "--duration", "1", "--quiet"]
    assert cli.main(argv) == cli.EXIT_ERROR == 3
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("asv-envs: error: OSError") and "--debug" in lines[0]
    assert list(tmp_path.iterdir()) == []
    assert cli.main([*argv, "--debug"]) == 3 and "Traceback" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_cli_crash_exits_3_one_line_and_debug_shows_the_traceback(tmp_path, monkeypatch, capsys):
    import asv_envs.tools.reproduce as rep
    from asv_envs.tools import cli

    def boom(*a, **k):
        raise RuntimeError("kernel exploded\nsecond line")

    monkeypatch.setattr(rep, "simulate", boom)
    argv = ["reproduce", "peng2020", "--out", str(tmp_path / "o"), "--duration", "1", "--quiet"]
    assert cli.main(argv) == cli.EXIT_ERROR == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "RuntimeError: kernel exploded second line" in err and "Traceback" not in err
    assert cli.main(argv + ["--debug"]) == 3
    err = capsys.readouterr().err
    assert "Traceback" in err and "kernel exploded" in err
    assert not (tmp_path / "o").exists()


def test_cli_help_documents_the_exit_codes():
    res = _run("reproduce", "--help")
    assert res.returncode == 0
    text = " ".join(res.stdout.split())
    for code, what in (("0", "ok"), ("1", "a claim failed"), ("2", "usage error"), ("3", "crash or I/O error")):
        assert f"{code} {what}" in text, text
    assert "--overwrite" in text and "--figures" in text and "--debug" in text


def test_cli_short_run_is_complete_when_it_ran_its_requested_duration(tmp_path):
    # 0.07 s rounds to one 0.05 s sample step; nothing diverged, so the run is complete
    out = tmp_path / "short"
    res = _run("reproduce", "peng2020", "--out", str(out), "--duration", "0.07", "--quiet")
    assert res.returncode == 0, res.stdout
    assert "[PASS] completed without divergence" in res.stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is True and m["diverged"] is False
    assert m["duration_s"] == pytest.approx(0.05) and m["requested_duration_s"] == pytest.approx(0.07)
    # no sample after 5 s: the observer claim is left out, not failed
    assert m["observer_velocity_error_rms_after_5s_total"] is None
    assert set(m["claims"]) == {"no pair closer than R", "every edge shorter than R_bar_m",
                                "every ship outside the obstacles", "completed without divergence"}


def test_a_run_cut_short_is_not_complete(short_run):
    _, traj, wall, sc = short_run  # 40 s requested
    cut = {k: (v[:400] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == len(traj["t"]) else v)
           for k, v in traj.items()}  # as if the loop had stopped at 19.95 s
    m = metrics(cut, sc, wall)
    assert m["completed"] is False and m["duration_s"] == pytest.approx(19.95)
    claims, informational = check_claims(m)
    assert claims["completed without divergence"] is False
    assert metrics(traj, sc, wall)["completed"] is True


@pytest.mark.parametrize("kw, name", [({"duration": math.inf}, "duration"), ({"duration": math.nan}, "duration"),
                                      ({"duration": 1e12}, "duration"), ({"duration": -1.0}, "duration"),
                                      ({"actuator_limits": (math.nan, 2, 2)}, "actuator_limits"),
                                      ({"actuator_limits": (2, 2)}, "actuator_limits")])
def test_reproduce_validates_before_creating_the_directory(tmp_path, kw, name):
    out = tmp_path / "a" / "b"
    with pytest.raises(ValueError, match=name):
        reproduce(out, progress=False, figures=False, **kw)
    assert not (tmp_path / "a").exists()


def test_a_failed_write_leaves_the_old_results_untouched(tmp_path, monkeypatch):
    import asv_envs.tools.reproduce as rep

    out = tmp_path / "run"
    reproduce(out, duration=1.0, progress=False, figures=False)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real = pathlib.Path.write_text

    def unwritable(self, *a, **k):
        if self.name == "metrics.json":
            raise PermissionError(13, "Permission denied", str(self))
        return real(self, *a, **k)

    monkeypatch.setattr(pathlib.Path, "write_text", unwritable)
    with pytest.raises(PermissionError):
        rep.reproduce(out, duration=2.0, progress=False, figures=False, overwrite=True)  # trajectory.npz was written first
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # the temporary directory is gone
    monkeypatch.undo()
    m = rep.reproduce(out, duration=2.0, progress=False, figures=False, overwrite=True)
    with np.load(out / "trajectory.npz") as z:
        assert z["t"][-1] == pytest.approx(2.0) and m["duration_s"] == pytest.approx(2.0)


# ----------------------------------------------------------------------------- the full run


@pytest.mark.slow
@pytest.mark.parametrize("limits", [None, LIMITS], ids=["nominal", "saturated"])
def test_full_250s_run_meets_every_claim_of_spec_section_5(spec, limits):
    traj, wall, sc = simulate("peng2020", actuator_limits=limits, progress=False)
    t = traj["t"]
    assert t[-1] == pytest.approx(250.0, abs=1e-6) and not bool(traj["diverged"])
    f = figures_of_merit(spec, traj)
    assert f["min_pair"] > 1.0 and traj["min_pair"].min() > 1.0  # collision avoidance
    assert f["max_edge"] < 6.0 and traj["max_edge"].max() < 6.0  # connectivity preservation
    assert f["min_centre_distance"] > 6.0  # outside both obstacles (R_o = 6)
    assert traj["min_obstacle_clearance"].min() > 0.0
    assert f["err"][t >= 210.0].max() < 0.01  # static line
    assert f["observer_rms"] < 1e-3
    if limits is None:
        assert f["err"][_at(t, 30.0)] < 0.01
        # the narrative's margins: pairs stay beyond 1.7 m, edges below 5.8 m, centres beyond 6.7 m
        assert f["min_pair"] > 1.7 and f["max_edge"] < 5.8 and f["min_centre_distance"] > 6.7
    else:
        assert np.abs(traj["tau"]).max(axis=(0, 1)) == pytest.approx(LIMITS)
    # the fleet actually met the obstacles (clearance band R_o..R_bar_o entered) and stretched its edges
    assert f["min_centre_distance"] < 7.0 and f["max_edge"] > 5.0
    m = metrics(traj, sc if limits is None else sc.replace(actuator_limits=limits), wall)
    claims, informational = check_claims(m)
    assert claims and all(claims.values()), claims
    if limits is None:
        assert len(claims) == 7 and informational == {}
    else:  # under saturation the 30 s timing is missed (about 0.014 m), as reported
        assert {k for k, v in informational.items() if not v} == {"formation error < 0.01 m at 30 s"}
