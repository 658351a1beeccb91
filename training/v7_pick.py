"""The pick of `switched_suite_v7` on training seeds: v6's switch on the narrowed pair band, two candidates.

    python training/v7_pick.py --out baselines/results/v7

Pre-registered in `baselines/results/v7/PREREGISTRATION.md` (committed before this ran). Candidate A is
`switched_suite_v6`'s spec with `"margins": benchmark.MARGIN_FACTORS` (the host law's pair band narrowed as in
`reference-paper-margins`); B is A with the clean expert the law at factor 1 in place of `gains_currents.zip`.
Both, and v6, run every suite case on training seeds 700-709, the margin sweep's, whose law rows
(`baselines/results/margins/sweep.json`) are set beside them. The rule: among A and B, those with in every case
at least as many successes as v6; of them the lowest mean over cases of the mean formation RMS; a tie goes to A.
Writes pick.md, pick.json (every episode's figures and the pick) and, unless no candidate passes, the picked
spec `switched_suite_v7.switch.json` in --out (copied to baselines/models/ by hand, with its experts there).
"""

from __future__ import annotations

import argparse
import copy
import json
import pathlib
import shutil
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "baselines"))

import benchmark as bm  # noqa: E402
import margins as M  # noqa: E402
import suite as suite_mod  # noqa: E402

BASE = "switched_suite_v6"
SEED, EPISODES = 700, 10
SWEEP = ROOT / "baselines" / "results" / "margins" / "sweep.json"
LAW_COLUMNS = (f"reference-paper x{M._ftext(bm.MARGIN_FACTORS)}", "reference-paper x(1, 1, 1)", "reference-tuned x(1, 1, 1)")
FROM = ("switched_suite_v6.switch.json with \"margins\" (benchmark.MARGIN_FACTORS, the pick of margins.py sweep); "
        "picked by training/v7_pick.py on training seeds 700-709 of every suite case (baselines/results/v7/pick.md, "
        "pre-registered in its PREREGISTRATION.md)")


def candidate_specs(base: dict) -> dict:
    """{"A": v6's spec with the margins, "B": A with the clean expert the law at factor 1}."""
    a = {**copy.deepcopy(base), "margins": list(bm.MARGIN_FACTORS)}
    b = {**copy.deepcopy(a), "clean": {"law": {}}}
    return {"A": a, "B": b}


def suite_mean(rows: list, cases: list, name: str) -> float:
    """The mean over `cases` of `name`'s mean formation RMS: the rule's score."""
    return float(np.mean([np.mean([r["formation_rms"] for r in M.case_rows(rows, c, name)]) for c in cases]))


def pick(rows: list, cases: list, names=("A", "B"), base: str = BASE) -> tuple:
    """(the picked name or None, {name: (passes, mean RMS over cases)}) by the pre-registered rule."""
    scores = {}
    for n in names:
        ok = all(M.successes(rows, c, n) >= M.successes(rows, c, base) for c in cases)
        scores[n] = (ok, suite_mean(rows, cases, n))
    passed = [n for n in names if scores[n][0]]
    return (min(passed, key=lambda n: (scores[n][1], names.index(n))) if passed else None), scores


def run_specs(base_name: str, specs: dict, extra=(), workers: int = 2) -> tuple:
    """(rows, wall s): `base_name`'s switch and each of `specs` ({name: spec}) on every suite case, seeds
    SEED..SEED+EPISODES-1, from a temporary folder holding the base's experts, the files `extra` and the specs (a
    spec names no paths). Each row keeps case, controller, seed, success, failure and formation_rms."""
    models = bm.MODELS_DIR
    base = json.loads((models / f"{base_name}.switch.json").read_text())
    with tempfile.TemporaryDirectory() as tmp:
        folder = pathlib.Path(tmp)
        for side in ("rough", "clean", "mid", "unswayed"):
            if "policy" in (base.get(side) or {}):
                shutil.copy(models / base[side]["policy"], folder)
        for src in extra:
            shutil.copy(src, folder)
        shutil.copy(models / f"{base_name}.switch.json", folder)
        for n, s in specs.items():
            (folder / f"{n}.switch.json").write_text(json.dumps(s, indent=1) + "\n")
        pols = {c.name: c for c in bm.discover_policies(folder, log=lambda *a: None)}
        ctrls = [pols[n] for n in (base_name, *specs)]
        cases = suite_mod.make_suite(episodes=EPISODES, seed=SEED, allow_training_seeds=True)
        t0 = time.perf_counter()
        rows, _ = bm.run(cases, ctrls, workers=workers)
        wall = time.perf_counter() - t0
    return [{k: r[k] for k in ("case", "controller", "seed", "success", "failure", "formation_rms")} for r in rows], wall


def suite_cases() -> list:
    """The suite's case names, in its order."""
    return [c.name for c in suite_mod.make_suite(episodes=EPISODES, seed=SEED, allow_training_seeds=True)]


def table(rows: list, names: list, columns: list) -> list:
    """Markdown lines: per case, each column's mean formation RMS (successes), then the mean over cases; `columns`
    are controller names in `rows`, then the sweep's law columns (`LAW_COLUMNS`, the same seeds). Raises
    ValueError if a column lacks a case's episodes."""
    sweep = json.loads(SWEEP.read_text())["rows"]
    seeds = set(range(SEED, SEED + EPISODES))
    cols = [(n, rows) for n in columns] + [(n, sweep) for n in LAW_COLUMNS]
    got = {(c, n): M.case_rows(src, c, n, seeds, EPISODES) for c in names for n, src in cols}
    lines = ["| case | " + " | ".join(f"`{n}`" for n, _ in cols) + " |", "|---|" + "---|" * len(cols)]
    for c in names:
        lines.append(f"| {c} | " + " | ".join(M.cell(got[(c, n)]) for n, _ in cols) + " |")
    means = {n: np.mean([np.mean([x["formation_rms"] for x in got[(c, n)]]) for c in names]) for n, _ in cols}
    lines.append("| **mean over cases** | " + " | ".join(f"{means[n]:.3f}" for n, _ in cols) + " |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    base = json.loads((bm.MODELS_DIR / f"{BASE}.switch.json").read_text())
    specs = candidate_specs(base)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, wall = run_specs(BASE, specs, workers=args.workers)
    names = suite_cases()
    chosen, scores = pick(rows, names)
    lines = [f"# The pick of switched_suite_v7, training seeds {SEED}-{SEED + EPISODES - 1}", "",
             f"Command: `python training/v7_pick.py {' '.join(sys.argv[1:] if argv is None else argv)}`; {len(rows)} "
             f"episodes, {wall:.0f} s (the laws' columns from `{SWEEP.relative_to(ROOT)}`, the same seeds). A: v6 on "
             f"the margins {tuple(bm.MARGIN_FACTORS)}; B: A with the clean expert the law at factor 1. Each cell: "
             "mean formation RMS [m] (successes).", ""]
    try:
        lines += table(rows, names, [BASE, *specs])
    except ValueError as err:
        print(err, file=sys.stderr)
        return 3
    lines += ["", "The rule (pre-registered): among A and B, those with in every case at least as many successes as "
              "v6; of them the lowest mean over cases; a tie goes to A."]
    for n, (ok, m) in scores.items():
        lines.append(f"- {n}: {'passes' if ok else 'fails'} the successes test; mean {m:.4f} m")
    lines.append(f"- **Picked: {chosen or 'none (no v7)'}**")
    (out / "pick.md").write_text("\n".join(lines) + "\n")
    (out / "pick.json").write_text(json.dumps({"picked": chosen, "scores": scores, "seed": SEED, "episodes": EPISODES,
                                               "wall_time_s": wall, "rows": rows}, indent=0) + "\n")
    if chosen:
        spec = specs[chosen]
        spec["fit"] = {"from": FROM, "candidate": chosen, "version6": base.get("fit")}
        (out / "switched_suite_v7.switch.json").write_text(json.dumps(spec, indent=1) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
