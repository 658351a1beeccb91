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


@pytest.mark.parametrize("extra", [[], ["--actuator-limits", "2,2,1.5"]], ids=["nominal", "saturated"])
def test_cli_reproduce_exit_code_follows_the_claims(tmp_path, extra):
    out = tmp_path / "cli"
    res = subprocess.run(_cli() + ["reproduce", "peng2020", "--out", str(out), "--duration", "10", "--quiet"] + extra,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode in (0, 1), res.stderr
    claims = json.loads((out / "metrics.json").read_text())["claims"]
    assert res.returncode == (0 if all(claims.values()) else 1)
    assert (out / "trajectory.npz").exists() and all((out / f).exists() for f in FIGURES)
    assert "PASS" in res.stdout or "FAIL" in res.stdout
    assert "closest pair" in res.stdout


@pytest.mark.parametrize("limits", ["2,2", "2,2,-1", "a,b,c", "2,2,1.5,1"])
def test_cli_rejects_bad_actuator_limits(tmp_path, limits):
    out = tmp_path / "bad"
    res = subprocess.run(_cli() + ["reproduce", "peng2020", "--out", str(out), "--duration", "1", "--quiet",
                                   f"--actuator-limits={limits}"], capture_output=True, text=True, timeout=300)
    assert res.returncode != 0
    assert "actuator-limits" in res.stderr
    assert not (out / "metrics.json").exists()


def test_cli_rejects_an_unknown_paper(tmp_path):
    res = subprocess.run(_cli() + ["reproduce", "peng2021", "--out", str(tmp_path / "x"), "--duration", "1", "--quiet"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode != 0 and "peng2021" in res.stderr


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
