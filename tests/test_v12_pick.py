"""The shipped gains_suite_v12 (recipe v12, baselines/results/v12/PREREGISTRATION.md): the committed pick of its
seeds' validation records, its narrowed bands in the file and the benchmark, and its seed table in the models README."""

import hashlib
import json
import pathlib
import re
import sys
import zipfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "baselines"))
sys.path.insert(0, str(ROOT / "training"))

import benchmark as bm  # noqa: E402

SEEDS = ROOT / "baselines" / "generalist_seeds_v12"
FACTORS = (0.5, 0.2, 0.5)  # the pre-registered --margins


def _validations():
    return [json.loads((SEEDS / f"gains_suite_v12_seed{k}.validation.json").read_text()) for k in range(3)]


def test_the_shipped_v12_is_the_seed_pick_the_rule_takes_from_the_validation_records():
    import select_checkpoint as sel

    vals = _validations()
    picks = [next(c for c in v["candidates"] if c["path"] == v["pick"]) for v in vals]
    for v, p in zip(vals, picks):  # each seed's pick is the rule's over that seed's checkpoints
        assert p == sel.pick_candidate(v["candidates"])
    best = sel.pick_candidate(picks)
    k = picks.index(best)
    assert k == 0 and best["missing_successes"] == 0  # the only checkpoint of the twelve with none missing
    assert sum(c["missing_successes"] == 0 for v in vals for c in v["candidates"]) == 1

    def digest(p):
        return hashlib.sha256(p.read_bytes()).hexdigest()

    assert digest(bm.MODELS_DIR / "gains_suite_v12.zip") == digest(SEEDS / f"gains_suite_v12_seed{k}.zip")
    assert json.loads((bm.MODELS_DIR / "gains_suite_v12.validation.json").read_text()) == vals[k]
    # each committed seed file is the checkpoint its record picked: that seed, that step, the recipe's margins
    for s, v in enumerate(vals):
        meta = json.loads(zipfile.ZipFile(SEEDS / f"gains_suite_v12_seed{s}.zip").read("metadata.json"))
        step = int(re.search(r"step(\d+)", v["pick"]).group(1))
        assert (meta["seed"], meta["checkpoint"]) == (s, True) and abs(meta["total_timesteps"] - step) < 20_000
        assert f"--seed {s} " in meta["command"] and "--margins 0.5,0.2,0.5" in meta["command"]


def test_the_recorded_runs_ran_v12_and_its_base_law_on_the_narrowed_band():
    want = {"radii": bm.design_radii(FACTORS)}
    for run in (ROOT / "baselines" / "results" / "fresh_80020" / "run.json",
                ROOT / "baselines" / "results" / "runs" / "run_bm_v28.json"):
        ctrls = {c["name"]: c for c in json.loads(run.read_text())["controllers"]}
        for name in ("gains_suite_v12", "zero-residual:gains_suite_v12"):
            assert ctrls[name]["interface"]["scenario_overrides"] == want, (run.name, name)


def test_v12_and_its_base_law_run_on_every_band_narrowed():
    from asv_envs.rl import load_policy

    want = {"radii": bm.design_radii(FACTORS)}
    r = want["radii"]
    assert (r["R_bar"], r["R_m"], r["obstacle_margin"]) == (1.5, 5.8, 0.5)  # 1 + 0.5 (2 - 1), 6 - 0.2 (6 - 5), 0.5 x 1
    assert (r["R"], r["R_bar_m"]) == (1.0, 6.0)  # the constraints unchanged
    ks = {c.name: c for c in bm.discover_policies(log=lambda *a: None)}
    for name in ("gains_suite_v12", "zero-residual:gains_suite_v12"):
        assert ks[name].interface["scenario_overrides"] == want, name
    p = load_policy(bm.MODELS_DIR / "gains_suite_v12.zip")
    assert p.env_kwargs["scenario_overrides"] == want
    env = p.make_env()
    env.reset(seed=0)
    sc = env.unwrapped.scenario.radii
    assert (sc.R_bar, sc.R_m, sc.obstacle_margin) == (1.5, 5.8, 0.5)


def test_the_models_readme_seed_table_is_the_validation_records():
    import seed_table

    rows = []
    for k in range(3):
        rows += seed_table.rows(str(SEEDS / f"gains_suite_v12_seed{k}.validation.json"))
    text = (ROOT / "baselines" / "models" / "README.md").read_text()
    start = text.index("## The generalist, recipe v12")
    section = text[start:text.index("\n## ", start + 1)]
    assert "\n".join(rows) in section
    assert sum("**yes**" in r for r in rows) == 3
