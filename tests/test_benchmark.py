"""Smoke test of the controller benchmark (baselines/benchmark.py) and checks of its metrics.

The harness runs end to end on the tiny "smoke" suite (2 cases, 1 episode,
30 s); its CSV and Markdown must have one row per episode / per case x
controller, and its metrics must agree with independent computations from a
separately recorded rollout of the public env.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import pathlib
import sys

import numpy as np
import pytest

BASELINES = pathlib.Path(__file__).resolve().parents[1] / "baselines"
sys.path.insert(0, str(BASELINES))

import benchmark as bench  # noqa: E402
import report  # noqa: E402
import suite as suite_mod  # noqa: E402
from asv_envs.adapters.envs import ASVFormationEnv  # noqa: E402

SEED = suite_mod.EVAL_SEED_BASE
DURATION = 30.0


ZERO_POLICY = "zero_residual_policy"


def _write_zero_policy(path):
    """A policy file in the asv_envs.rl format whose actor outputs 0: in the residual env it is the reference law."""
    import io
    import json
    import zipfile

    from asv_envs.sim.fleet_sim import observation_size

    d = observation_size(8, 4, True)
    meta = {"format_version": 1, "env_id": "ASVFormationResidual-v0", "algo": "ppo", "obs_norm": None,
            "env_kwargs": {"scenario": "peng2020-saturated", "dt": 0.1, "control_dt": 0.005, "residual_scale": 0.3},
            "actor": {"activations": ["identity"], "squash": False}}
    buf = io.BytesIO()
    np.savez(buf, W0=np.zeros((3, d)), b0=np.zeros(3), log_std=np.zeros(3))
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("metadata.json", json.dumps(meta))
        z.writestr("actor.npz", buf.getvalue())


def _controller_names():
    names = [k.name for k in bench.builtin_controllers()]
    return names + [ZERO_POLICY] if HAVE_RL else names


def _expected_pairs(cases, names):
    """(case, controller) of every episode: a controller with a `cases` filter runs only those."""
    filt = {k.name: k for k in bench.builtin_controllers()}
    return {(c.name, k) for c in cases for k in names if k not in filt or filt[k].runs(c)}


try:
    import asv_envs.rl  # noqa: F401

    HAVE_RL = True
except ImportError:
    HAVE_RL = False


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    models = tmp_path_factory.mktemp("models")  # not baselines/models: a known set of controllers
    (models / "broken_residual_policy.zip").write_bytes(b"not a policy")  # must be skipped, not fatal
    if HAVE_RL:
        _write_zero_policy(models / f"{ZERO_POLICY}.zip")
    rc = bench.main(["--suite", "smoke", "--episodes", "1", "--seed", str(SEED), "--out", str(out), "--workers", "1",
                     "--models", str(models), "--duration", str(DURATION), "--record-all", "--quiet"])
    return out, rc


def _read_csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_outputs_have_expected_rows(smoke_run):
    out, rc = smoke_run
    assert rc == 0
    cases = suite_mod.make_suite("smoke", episodes=1, seed=SEED, duration=DURATION)
    names = _controller_names()
    rows = _read_csv(out / "episodes.csv")
    pairs = _expected_pairs(cases, names)
    assert ("saturated", "underactuated-los") not in pairs  # the LOS law runs on underactuated cases only
    assert len(rows) == len(pairs)
    assert {(r["case"], r["controller"]) for r in rows} == pairs
    assert all(int(r["seed"]) == SEED for r in rows)
    assert all(not r["failure"].startswith("error") for r in rows)
    summary = _read_csv(out / "summary.csv")
    assert len(summary) == len(pairs)
    md = (out / "results.md").read_text()
    for c in cases:
        for k in names:
            n = sum(1 for line in md.splitlines() if line.startswith(f"| {c.name} | {k} |"))
            assert n == ((c.name, k) in pairs)
    for f in ("bars_formation_rms.png", "bars_success.png", f"trajectories_{cases[0].name}.png", "run.json"):
        assert (out / f).stat().st_size > 0


def test_report_regenerates_outputs(smoke_run, tmp_path):
    """report.py rebuilds results.md and summary.csv byte for byte from episodes.csv + run.json alone."""
    import report

    out, _ = smoke_run
    w = report.regenerate(out, tmp_path)
    for f in ("results.md", "summary.csv"):
        assert (tmp_path / f).read_bytes() == (out / f).read_bytes(), f
    cases = suite_mod.make_suite("smoke", episodes=1, seed=SEED, duration=DURATION)
    assert set(w["figures"]) >= {"bars_formation_rms.png", *(f"trajectories_{c.name}.png" for c in cases)}
    rows = report.read_episodes_csv(out / "episodes.csv")
    assert all(isinstance(r["seed"], int) and isinstance(r["formation_rms"], float) for r in rows)


def test_committed_results_regenerate(tmp_path):
    """The committed baselines/results/results.md is what report.py makes of its episodes.csv and run.json."""
    import report

    src = BASELINES / "results"
    report.regenerate(src, tmp_path, plots=False)
    assert (tmp_path / "results.md").read_text() == (src / "results.md").read_text()
    assert (tmp_path / "summary.csv").read_text() == (src / "summary.csv").read_text()


def test_formation_rms_matches_recorded_trajectory(smoke_run):
    """formation_rms in the CSV equals sqrt(mean |p - p_des|^2) over t > 20 s of the recorded poses."""
    out, _ = smoke_run
    rows = {(r["case"], r["controller"]): r for r in _read_csv(out / "episodes.csv")}
    npz = np.load(out / "trajectories.npz")
    checked = 0
    for (case, ctrl), r in rows.items():
        key = f"{case}/{ctrl}/{SEED}"
        t, eta, des = npz[f"{key}/t"], npz[f"{key}/eta"], npz[f"{key}/eta_des"]
        e = np.hypot(eta[..., 0] - des[..., 0], eta[..., 1] - des[..., 1])[t > 20.0 + 1e-6]
        assert float(r["formation_rms"]) == pytest.approx(np.sqrt(np.mean(e ** 2)), rel=1e-9)
        assert float(r["formation_max"]) == pytest.approx(e.max(), rel=1e-9)
        # the per-step extrema see every control step, the record only agent steps
        p = eta[..., :2]
        d = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1)
        d[:, np.arange(d.shape[1]), np.arange(d.shape[1])] = np.inf
        assert float(r["closest_pair"]) <= d.min() + 1e-9
        assert float(r["closest_pair"]) > d.min() - 0.05
        checked += 1
    assert checked == len(rows)


def test_metrics_match_independent_rollout(smoke_run):
    """The reference law on the saturated case, rolled out here through the public env API."""
    out, _ = smoke_run
    row = next(r for r in _read_csv(out / "episodes.csv") if r["case"] == "saturated" and r["controller"] == "reference-paper")
    eta0 = suite_mod.jittered_poses("peng2020-saturated", SEED)
    env = ASVFormationEnv(scenario="peng2020-saturated", residual=True, scenario_overrides={"duration": DURATION})
    obs, info = env.reset(seed=SEED, options={"eta": eta0})
    ts, thetas, errs, pairs, sats = [info["t"]], [info["theta"]], [info["formation_error"]], [info["min_pair_step"].min()], []
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        done = term or trunc
        ts.append(info["t"])
        thetas.append(info["theta"])
        errs.append(np.linalg.norm(info["eta"][:, :2] - info["eta_des"][:, :2], axis=1))
        pairs.append(info["min_pair_step"].min())
        sats.append(info["saturation"].mean())
    ts, errs = np.array(ts), np.array(errs)
    assert ts[-1] == pytest.approx(DURATION)
    assert float(row["formation_rms"]) == pytest.approx(np.sqrt(np.mean(errs[ts > 20.0 + 1e-6] ** 2)), rel=1e-9)
    u_s = env.unwrapped.scenario.u_s
    assert float(row["path_speed_error"]) == pytest.approx(np.mean(np.abs(np.diff(thetas) / env.unwrapped.dt - u_s)), rel=1e-9)
    assert float(row["saturation"]) == pytest.approx(np.mean(sats), rel=1e-9)
    assert float(row["closest_pair"]) == pytest.approx(min(pairs), rel=1e-12)
    assert int(row["success"]) == 1 and row["failure"] == ""


@pytest.mark.skipif(not HAVE_RL, reason="asv_envs.rl (policy files) not available")
def test_policy_path_zero_residual_equals_reference(smoke_run):
    """A loaded residual policy that outputs 0 must reproduce the reference law's episode exactly."""
    out, _ = smoke_run
    rows = {(r["case"], r["controller"]): r for r in _read_csv(out / "episodes.csv")}
    for case in ("saturated", "random"):
        a, b = rows[(case, ZERO_POLICY)], rows[(case, "reference-paper")]
        for m in ("formation_rms", "formation_max", "closest_pair", "longest_edge", "effort", "saturation"):
            assert float(a[m]) == float(b[m]), (case, m)


def test_failure_reasons_are_reported():
    sc = ASVFormationEnv(scenario="peng2020-saturated").unwrapped.scenario
    n, T = sc.n_vessels, 5
    st = {"t": np.arange(T) * 10.0, "theta": np.arange(T) * 20.0, "formation_error": np.ones((T, n)),
          "min_pair": np.array([3.0, 2.0, 0.9, 2.0, 2.0]), "min_clear": np.full(T, 5.0),
          "max_edge": np.array([4.0, 4.0, 4.0, 6.5, 4.0]), "saturation": np.zeros(T), "effort": np.zeros(T),
          "diverged": np.zeros(T, bool), "first": np.arange(T) == 0}
    m = bench.episode_metrics(st, sc, 10.0, terminated=True)
    assert m["success"] == 0 and m["failure"] == "collision+edge"
    assert m["closest_pair"] == 0.9 and m["longest_edge"] == 6.5
    assert m["formation_rms"] == pytest.approx(1.0)  # t = 30, 40 only
    assert m["path_speed_error"] == pytest.approx(0.0)
    st["min_pair"][:] = 3.0
    st["max_edge"][:] = 4.0
    m = bench.episode_metrics(st, sc, 10.0, terminated=False)
    assert m["success"] == 1 and m["failure"] == ""
    st["t"] = np.array([0.0, 5.0, 10.0, 15.0, 19.0])
    assert math.isnan(bench.episode_metrics(st, sc, 10.0, terminated=True)["formation_rms"])


def test_suite_seeds_are_held_out():
    cases = suite_mod.make_suite("default", episodes=3)
    assert {c.name for c in cases} >= {"nominal", "saturated", "noise", "mismatch-heavy", "mismatch-light", "currents",
                                       "low-rate", "random"}
    assert all(min(c.seeds) >= suite_mod.EVAL_SEED_BASE for c in cases)
    assert all(c.duration == suite_mod.PAPER_DURATION for c in cases if c.name != "random")
    with pytest.raises(ValueError):
        suite_mod.make_suite("default", seed=5)
    rnd = next(c for c in cases if c.name == "random")
    sizes = {rnd.episode(s)[0]["n_vessels"] for s in range(SEED, SEED + 40)}
    assert sizes <= set(range(3, 9)) and len(sizes) > 3
    # the same seed gives the same episode for every controller
    a, _ = bench.episode_env_kwargs(cases[1], SEED, bench.builtin_controllers()[0])
    b, _ = bench.episode_env_kwargs(cases[1], SEED, bench.builtin_controllers()[2])
    assert {k: v for k, v in a.items() if k not in ("residual", "control_params")} == \
        {k: v for k, v in b.items() if k not in ("residual", "control_params")}


def test_case_filter_underactuated_los_and_tables(tmp_path):
    """The LOS controller runs only on the underactuated case; the tables show "–" where it does not run,
    and its metrics equal a rollout of the public ASVFormationUnderactuatedResidual-v0 env."""
    d = 21.0
    cases = [c for c in suite_mod.make_suite("default", episodes=1, seed=SEED, duration=d)
             if c.name in ("saturated", "underactuated")]
    assert cases[1].env_kwargs["actuators"] == "underactuated"
    ctrls = [k for k in bench.builtin_controllers() if k.name in ("reference-paper", "underactuated-los")]
    rows, _ = bench.run(cases, ctrls, workers=1, progress=False)
    assert {(r["case"], r["controller"]) for r in rows} == {("saturated", "reference-paper"),
                                                          ("underactuated", "reference-paper"),
                                                          ("underactuated", "underactuated-los")}
    assert all(not str(r.get("failure", "")).startswith("error") for r in rows)
    summary = bench.summarise(rows, cases, ctrls)
    assert {(s["case"], s["controller"]) for s in summary} == {(r["case"], r["controller"]) for r in rows}
    md = bench.markdown_tables(summary, cases, ctrls)
    piv = {line.split(" | ")[0].strip("| "): line for line in md.splitlines() if line.startswith("| saturated |")
           or line.startswith("| underactuated |")}
    assert piv["saturated"].rstrip().endswith("| – |")  # pivot cell of a combination not run
    assert not any(line.startswith("| saturated | underactuated-los |") for line in md.splitlines())
    assert bench.plot_bars(summary, cases, ctrls, tmp_path)  # missing combinations plot as gaps
    # independent rollout of the public env id on the same episode
    row = next(r for r in rows if r["controller"] == "underactuated-los")
    env = __import__("gymnasium").make("ASVFormationUnderactuatedResidual-v0", scenario="peng2020-saturated",
                                       scenario_overrides={"duration": d})
    obs, info = env.reset(seed=SEED, options={"eta": suite_mod.jittered_poses("peng2020-saturated", SEED)})
    ts, errs, done = [info["t"]], [info["formation_error"]], False
    while not done:
        obs, _, term, trunc, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        done = term or trunc
        assert np.all(info["tau"][:, 1] == 0.0)
        ts.append(info["t"])
        errs.append(info["formation_error"])
    ts, errs = np.array(ts), np.array(errs)
    assert row["formation_rms"] == pytest.approx(np.sqrt(np.mean(errs[ts > 20.0 + 1e-6] ** 2)), rel=1e-9)
    # the paper's law on the underactuated case differs from it on the saturated one (it loses its sway force)
    a = next(r for r in rows if r["controller"] == "reference-paper" and r["case"] == "saturated")
    b = next(r for r in rows if r["controller"] == "reference-paper" and r["case"] == "underactuated")
    assert a["formation_rms"] != b["formation_rms"]


@pytest.mark.skipif(not HAVE_RL, reason="asv_envs.rl (policy files) not available")
def test_underactuated_residual_policy_gets_the_los_interface(tmp_path):
    import io
    import json
    import zipfile

    from asv_envs.sim.fleet_sim import observation_size

    d = observation_size(8, 4, True)
    meta = {"format_version": 1, "env_id": "ASVFormationUnderactuatedResidual-v0", "algo": "ppo", "obs_norm": None,
            "env_kwargs": {"scenario": "peng2020-saturated", "actuators": "underactuated", "residual": True,
                           "reference": "los", "residual_scale": 0.3},
            "actor": {"activations": ["identity"], "squash": False}}
    buf = io.BytesIO()
    np.savez(buf, W0=np.zeros((3, d)), b0=np.zeros(3), log_std=np.zeros(3))
    with zipfile.ZipFile(tmp_path / "under_residual.zip", "w") as z:
        z.writestr("metadata.json", json.dumps(meta))
        z.writestr("actor.npz", buf.getvalue())
    found = bench.discover_policies(tmp_path, log=lambda *_: None)
    (k,) = [c for c in found if c.kind == "policy"]
    assert k.interface["reference"] == "los" and k.interface["residual"] is True
    assert "actuators" not in k.interface  # a task keyword: the case gives it
    assert k.cases == bench.UNDERACTUATED_CASES and not k.runs("saturated") and k.runs("underactuated")


@pytest.mark.skipif(not HAVE_RL, reason="asv_envs.rl (policy files) not available")
def test_policies_on_the_same_retuned_gains_share_one_zero_residual_controller(tmp_path):
    import io
    import json
    import zipfile

    from asv_envs.sim.fleet_sim import observation_size

    d = observation_size(8, 4, True)

    def write(name, omega):
        meta = {"format_version": 1, "env_id": "ASVFormationResidual-v0", "algo": "ppo", "obs_norm": None,
                "env_kwargs": {"scenario": "peng2020-saturated", "residual": True, "residual_scale": 0.3,
                               "control_params": {"omega": omega}},
                "actor": {"activations": ["identity"], "squash": False}}
        buf = io.BytesIO()
        np.savez(buf, W0=np.zeros((3, d)), b0=np.zeros(3), log_std=np.zeros(3))
        with zipfile.ZipFile(tmp_path / name, "w") as z:
            z.writestr("metadata.json", json.dumps(meta))
            z.writestr("actor.npz", buf.getvalue())

    write("a.zip", 5.0)
    write("b.zip", 5.0)
    write("c.zip", 7.0)
    found = bench.discover_policies(tmp_path, log=lambda *_: None)
    zero = sorted(c.name for c in found if c.kind == "zero")
    assert zero == ["zero-residual:a", "zero-residual:c"]  # b's gains are a's: one controller for both


@pytest.mark.skipif(not HAVE_RL, reason="asv_envs.rl (policy files) not available")
def test_a_switch_spec_is_a_benchmark_controller_that_reports_what_it_measured(tmp_path):
    import json

    spec = {"format": "asv-envs-switched-gains", "version": 1, "gate_time": 1.0, "threshold": 0.05,
            "period_threshold": 0.05, "rough": {"law": dict(bench.TUNED_GAINS)}, "clean": {"law": {}}}
    (tmp_path / "laws.switch.json").write_text(json.dumps(spec))
    found = bench.discover_policies(tmp_path, log=lambda *_: None)
    (k,) = [c for c in found if c.kind == "policy"]
    assert k.name == "laws" and k.interface["sensor_obs"] is True and k.interface["residual_mode"] == "gains"
    assert "0.05 m/s" in k.description and "omega=0.7539" in k.description
    (smooth,) = suite_mod.make_suite("smoke", cases=["saturated"])
    noisy = dataclasses.replace(smooth, name="noisy", env_kwargs={**smooth.env_kwargs, "sensor_noise": (0.01, 0.005)})
    slow = dataclasses.replace(smooth, name="slow", env_kwargs={**smooth.env_kwargs, "sensor_period": 0.1})
    got = {c.name: bench.run_episode(c, c.seeds[0], k)["metrics"] for c in (smooth, noisy, slow)}
    assert got["saturated"]["switch_clean"] == 5 and got["saturated"]["switch_roughness"] < 0.05
    assert got["noisy"]["switch_clean"] == 0 and got["noisy"]["switch_roughness"] > 0.05  # rough: stays tuned
    assert got["slow"]["switch_clean"] == 0 and got["slow"]["switch_fix_period"] == pytest.approx(0.1)
    assert got["saturated"]["switch_sides"] == "clean clean clean clean clean"
    assert got["noisy"]["switch_sides"] == "rough rough rough rough rough"
    # a threshold between the vessels' own roughness splits the fleet: each vessel's side, in vessel order,
    # is the one its statistic asks for (the counts alone hide which vessel split)
    r = np.asarray(got["saturated"]["switch_vessels"]["r"])
    assert np.ptp(r) > 0
    cut = float(np.sort(r)[2:4].mean())

    def variant(name, **change):  # a spec file of its own (the benchmark caches loaded policies by path)
        (tmp_path / name).mkdir()
        (tmp_path / name / f"{name}.switch.json").write_text(json.dumps({**spec, **change}))
        (ctrl,) = [c for c in bench.discover_policies(tmp_path / name, log=lambda *_: None) if c.kind == "policy"]
        return bench.run_episode(smooth, smooth.seeds[0], ctrl)["metrics"]

    got["split"] = variant("split", threshold=cut)
    assert got["split"]["switch_sides"] == " ".join("clean" if x <= cut else "rough" for x in r)
    # an episode that ends before the gate: every vessel is still on it, and the column says so
    got["late"] = variant("late", gate_time=2 * smooth.duration)
    assert got["late"]["switch_sides"] == "gate gate gate gate gate" and "switch_roughness" not in got["late"]
    report.write_episodes_csv(list(got.values()), tmp_path / "episodes.csv")
    back = [r["switch_sides"] for r in report.read_episodes_csv(tmp_path / "episodes.csv")]
    assert back == [m["switch_sides"] for m in got.values()]


@pytest.mark.parametrize("end, said", [(("b" * 40, False), f"(at the start; {'b' * 12} at the end)"),
                                       (("a" * 40, True), f"(at the start; {'a' * 12} with local changes in asv_envs/ at the end)")])
def test_the_run_records_the_code_it_started_from_and_a_change_during_it(tmp_path, monkeypatch, end, said):
    """run.json's code is read before the episodes run; a commit or an edit during the run is recorded beside it."""
    import json

    seen = iter([{"commit": "a" * 40, "asv_envs_modified": False}, {"commit": end[0], "asv_envs_modified": end[1]}])
    last = {}

    def fake():
        last.update(next(seen, last))
        return dict(last)

    monkeypatch.setattr(bench, "code_version", fake)
    (tmp_path / "none").mkdir()  # an empty models folder: no policies
    rc = bench.main(["--suite", "smoke", "--episodes", "1", "--seed", str(SEED), "--out", str(tmp_path), "--workers", "1",
                     "--models", str(tmp_path / "none"), "--duration", "1", "--controllers", "zero-action", "--no-plots",
                     "--quiet"])
    assert rc == 0
    code = json.loads((tmp_path / "run.json").read_text())["code"]
    assert code["commit"] == "a" * 40 and code["asv_envs_modified"] is False
    assert code["changed_during_run"] == {"commit": end[0], "asv_envs_modified": end[1]}
    assert f"commit {'a' * 12} {said}" in (tmp_path / "results.md").read_text()
