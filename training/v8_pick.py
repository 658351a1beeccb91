"""The pick of `switched_suite_v8` on training seeds: v7 with its rough expert trained on the narrowed band.

    python training/v8_pick.py --picks /work/runs/gen11/seed0/<pick>.zip /work/runs/gen11/seed1/<pick>.zip \
        /work/runs/gen11/seed2/<pick>.zip --generalist 2 --out baselines/results/v8

Pre-registered in `baselines/results/v8/PREREGISTRATION.md` (committed before any training). Candidate Ck is
`switched_suite_v7`'s spec with the rough expert recipe v11's seed-k pick (`--picks`, in seed order; copied as
`gains_suite_v11_seedK.zip`). v7 and every candidate run every suite case on training seeds 700-709; v7's episodes
are checked against its record `baselines/results/v7/pick.json` (candidate A there), which they must equal. The
rule: among the candidates, those with in every case at least as many successes as v7; of them the lowest mean over
cases of the mean formation RMS, a tie to the lower seed; shipped only if that mean is below v7's. Writes pick.md,
pick.json and, if a candidate is picked, `switched_suite_v8.switch.json` in --out, whose rough expert is named
`gains_suite_v11.zip` when the pick's seed is the shipped generalist's (`--generalist`), else
`gains_suite_v11_seedK.zip` (copied to baselines/models/ by hand, with that file).
"""

from __future__ import annotations

import argparse
import copy
import json
import pathlib
import shutil
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "baselines"))
sys.path.insert(0, str(ROOT / "training"))

import benchmark as bm  # noqa: E402
import v7_pick as V7  # noqa: E402

BASE = "switched_suite_v7"
V7_RECORD = ROOT / "baselines" / "results" / "v7" / "pick.json"
FROM = ("switched_suite_v7.switch.json with the rough expert recipe v11's seed pick (v9's recipe trained with "
        "--margins 0.5,1,1); picked by training/v8_pick.py on training seeds 700-709 of every suite case "
        "(baselines/results/v8/pick.md, pre-registered in its PREREGISTRATION.md)")


def expert_name(seed: int) -> str:
    return f"gains_suite_v11_seed{seed}.zip"


def candidate_specs(base: dict, seeds) -> dict:
    """{"C<k>": v7's spec with the rough expert `expert_name(k)`} for each training seed k."""
    return {f"C{k}": {**copy.deepcopy(base), "rough": {"policy": expert_name(k)}} for k in seeds}


def pick(rows: list, cases: list, names: list, base: str = BASE) -> tuple:
    """(the picked name or None, {name: (passes the successes test, mean RMS)}, the base's mean RMS): v7's rule
    (`v7_pick.pick`, a tie to the earlier name), then the pick only if its mean is below the base's."""
    chosen, scores = V7.pick(rows, cases, names=tuple(names), base=base)
    base_mean = V7.suite_mean(rows, cases, base)
    if chosen is not None and not scores[chosen][1] < base_mean:
        chosen = None
    return chosen, scores, base_mean


def same_as_record(rows: list, record: list, controller: str = BASE, recorded_as: str = "A") -> list:
    """The (case, seed) keys where `rows`' episodes of `controller` differ from `record`'s of `recorded_as`
    (success, failure or formation RMS; two NaN RMS are the same), or are missing from either."""
    def key(r):
        x = r["formation_rms"]
        return r["success"], r["failure"], "nan" if x != x else x

    mine = {(r["case"], r["seed"]): key(r) for r in rows if r["controller"] == controller}
    theirs = {(r["case"], r["seed"]): key(r) for r in record if r["controller"] == recorded_as}
    return sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--picks", nargs="+", required=True, type=pathlib.Path,
                    help="each training seed's pick (select_checkpoint.py), in seed order 0, 1, ...")
    ap.add_argument("--generalist", type=int, required=True, help="the seed whose pick is gains_suite_v11.zip")
    ap.add_argument("--out", required=True, type=pathlib.Path)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    seeds = list(range(len(args.picks)))
    missing = [str(p) for p in args.picks if not p.is_file()]
    if missing or args.generalist not in seeds:
        raise SystemExit(f"--picks must be files ({missing} are not) and --generalist one of {seeds}")
    base = json.loads((bm.MODELS_DIR / f"{BASE}.switch.json").read_text())
    specs = candidate_specs(base, seeds)
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        extra = []
        for k, p in zip(seeds, args.picks):
            extra.append(pathlib.Path(tmp) / expert_name(k))
            shutil.copy(p, extra[-1])
        rows, wall = V7.run_specs(BASE, specs, extra, workers=args.workers)
    names = V7.suite_cases()
    differ = same_as_record(rows, json.loads(V7_RECORD.read_text())["rows"])
    chosen, scores, base_mean = pick(rows, names, list(specs))
    if differ:  # v7 must reproduce its record: otherwise nothing is picked for shipping
        chosen = None
    lines = [f"# The pick of switched_suite_v8, training seeds {V7.SEED}-{V7.SEED + V7.EPISODES - 1}", "",
             f"Command: `python training/v8_pick.py {' '.join(sys.argv[1:] if argv is None else argv)}`; {len(rows)} "
             f"episodes, {wall:.0f} s (the laws' columns from `{V7.SWEEP.relative_to(ROOT)}`, the same seeds). Ck: v7 "
             "with the rough expert recipe v11's seed-k pick. Each cell: mean formation RMS [m] (successes).", ""]
    try:
        lines += V7.table(rows, names, [BASE, *specs])
    except ValueError as err:
        print(err, file=sys.stderr)
        return 3
    lines += ["", f"v7's {sum(r['controller'] == BASE for r in rows)} episodes against its record "
              f"(`{V7_RECORD.relative_to(ROOT)}`, candidate A): "
              + ("identical." if not differ else f"**{len(differ)} differ**: {differ[:5]}"), "",
              "The rule (pre-registered): among the candidates, those with in every case at least as many successes "
              "as v7; of them the lowest mean over cases (a tie to the lower seed), shipped only if below v7's "
              f"({base_mean:.4f} m)."]
    for n, (ok, m) in scores.items():
        lines.append(f"- {n}: {'passes' if ok else 'fails'} the successes test; mean {m:.4f} m")
    lines.append(f"- **Picked: {chosen or 'none (no v8)'}**" + (" (v7 did not reproduce its record)" if differ else ""))
    (args.out / "pick.md").write_text("\n".join(lines) + "\n")
    (args.out / "pick.json").write_text(json.dumps({
        "picked": chosen, "scores": scores, "v7_mean": base_mean, "v7_differs_from_record": differ,
        "picks": [str(p) for p in args.picks], "generalist": args.generalist, "seed": V7.SEED,
        "episodes": V7.EPISODES, "wall_time_s": wall, "rows": rows}, indent=0) + "\n")
    if chosen:
        k = int(chosen[1:])
        spec = specs[chosen]
        if k == args.generalist:
            shipped = bm.MODELS_DIR / "gains_suite_v11.zip"
            if shipped.is_file() and shipped.read_bytes() != args.picks[k].read_bytes():
                raise SystemExit(f"--generalist {k}: {args.picks[k]} is not the shipped {shipped}")
            spec["rough"] = {"policy": "gains_suite_v11.zip"}
        spec["fit"] = {"from": FROM, "candidate": chosen, "version7": base.get("fit")}
        (args.out / "switched_suite_v8.switch.json").write_text(json.dumps(spec, indent=1) + "\n")
    print("\n".join(lines))
    return 3 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
