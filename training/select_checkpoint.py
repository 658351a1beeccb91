"""Pick a training run's checkpoint on validation seeds, by a rule fixed before training.

    python training/select_checkpoint.py /work/runs/gen/seed0/*.zip --json /work/runs/gen/seed0/validation.json

The rule (fixed in advance; the held-out benchmark seeds >= 10,000 are never used here):

1. Validation episodes: the benchmark's cases (`baselines/suite.py`) of the kinds the training
   distribution covers (`VALIDATION_CASES`; the wave and actuator cases are left out)
   on seeds `VALIDATION_SEEDS` (500, 501: below the training limit of 1000, but not a
   training env's fleet seed, which is seed + b < 100; the training draws' initial-pose
   jitters come from seeds < 1000 and may coincide), full durations.
2. On the same episodes, the paper's and the tuned law (`baselines/benchmark.py`); per
   case, the *better law* is the one with the lower mean formation RMS (t > 20 s).
3. A checkpoint is *eligible* if in no case it has fewer successful episodes than the
   better law. Its *score* is the mean over cases of (its RMS / the better law's RMS).
4. The pick is the eligible checkpoint with the lowest score; if none is eligible, the one
   with the fewest missing successes, then the lowest score.

With `--objective static` (the static-line goal; needs the cases `noise` and `saturated`), rule 3
becomes: a checkpoint is eligible if in no case it has fewer successful episodes than the better
law *and* its mean 20-210 s RMS on `noise` is no worse than the paper's law's on `saturated`
(without noise, the same seeds); its score is its mean static-line RMS (t > 210 s) on `noise`.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "baselines"))

import benchmark as bm  # noqa: E402
import suite as suite_mod  # noqa: E402

VALIDATION_SEEDS = (500, 501)
VALIDATION_CASES = ("nominal", "saturated", "noise", "mismatch-heavy", "mismatch-light", "currents", "low-rate", "random",
                    "comm-loss", "comm-burst", "gnss-outage", "thrust-loss", "vessel-lost", "current-step")


def validation_seeds(episodes=None) -> tuple:
    """VALIDATION_SEEDS, or `episodes` consecutive seeds from its first (a run's rule, fixed before it trains)."""
    if episodes is None:
        return VALIDATION_SEEDS
    if isinstance(episodes, bool) or not isinstance(episodes, int) or not 1 <= episodes <= 400:
        raise ValueError(f"validation episodes must be a whole number in 1..400 (seeds from {VALIDATION_SEEDS[0]} "
                         f"stay below 1000), got {episodes!r}")
    return tuple(range(VALIDATION_SEEDS[0], VALIDATION_SEEDS[0] + episodes))


def validation_cases(cases=None, episodes=None):
    seeds = validation_seeds(episodes)
    return suite_mod.make_suite("default", episodes=len(seeds), seed=seeds[0],
                                allow_training_seeds=True, cases=cases or VALIDATION_CASES)


def _per_case(rows, name):
    out = {}
    for r in rows:
        if r["controller"] != name:
            continue
        c = out.setdefault(r["case"], {"rms": [], "mid": [], "static": [], "success": 0})
        c["rms"].append(r.get("formation_rms", math.nan))
        c["mid"].append(r.get("formation_rms_mid", math.nan))
        c["static"].append(r.get("formation_rms_static", math.nan))
        c["success"] += int(r.get("success", 0))
    return {k: {"rms": float(np.mean(v["rms"])), "rms_mid": float(np.mean(v["mid"])),
                "rms_static": float(np.mean(v["static"])), "success": v["success"]} for k, v in out.items()}


def score(cand: dict, laws: dict) -> dict:
    """Score of one candidate's per-case figures against the per-case better law (rule 2-3)."""
    ratios, missing = [], 0
    for case, c in cand.items():
        best = min((law[case] for law in laws.values()), key=lambda x: x["rms"])
        ratios.append(c["rms"] / best["rms"] if best["rms"] > 0 else math.inf)
        missing += max(0, best["success"] - c["success"])
    return {"score": float(np.mean(ratios)) if ratios else math.inf, "missing_successes": int(missing),
            "eligible": missing == 0}


def score_static(cand: dict, laws: dict) -> dict:
    """`--objective static`: the static-line RMS on noise, eligible with the 20-210 s RMS there no worse than the
    noise-free paper law's and no fewer successes than the better law in any case."""
    base = score(cand, laws)
    bar = laws["reference-paper"]["saturated"]["rms_mid"]
    mid, static = cand["noise"]["rms_mid"], cand["noise"]["rms_static"]
    ok = base["eligible"] and mid <= bar
    return {"score": static if math.isfinite(static) else math.inf, "missing_successes": base["missing_successes"],
            "rms_ratio": base["score"], "mid": mid, "mid_bar": bar, "eligible": bool(ok)}


def pick_candidate(cands, objective="rms") -> dict:
    """Rule 4: the fewest missing successes, then the lowest score; with objective "static" the eligible
    ones (the 20-210 s bar and no missing success) first."""
    if objective == "static":
        return min(cands, key=lambda x: (not x["eligible"], x["missing_successes"], x["score"]))
    return min(cands, key=lambda x: (x["missing_successes"], x["score"]))


def select(paths, workers=2, cases=None, progress=True, episodes=None, objective="rms") -> dict:
    if objective == "static" and not {"noise", "saturated"} <= set(cases or VALIDATION_CASES):
        raise ValueError("--objective static needs the cases noise and saturated")
    cs = validation_cases(cases, episodes)
    laws = [c for c in bm.builtin_controllers() if c.name in ("reference-paper", "reference-tuned")]
    ctrls = list(laws)
    for p in paths:
        policy = bm._get_policy(str(p))
        ctrls.append(bm.Controller(pathlib.Path(p).stem, "policy", bm._policy_interface(policy), path=str(p)))
    t0 = time.time()
    rows, _ = bm.run(cs, ctrls, workers=workers, progress=progress)
    law_fig = {c.name: _per_case(rows, c.name) for c in laws}
    cands = []
    for c in ctrls[len(laws):]:
        fig = _per_case(rows, c.name)
        cands.append({"name": c.name, "path": c.path, "cases": fig,
                      **(score_static(fig, law_fig) if objective == "static" else score(fig, law_fig))})
    pick = pick_candidate(cands, objective)
    seeds = validation_seeds(episodes)
    rule = __doc__.split("The rule")[1].strip()
    if seeds != VALIDATION_SEEDS:
        rule += f"\n\nThis run: validation seeds {list(seeds)} instead of VALIDATION_SEEDS (--episodes {len(seeds)})."
    if objective == "static":
        rule += "\n\nThis run: --objective static."
    return {"rule": rule, "objective": objective, "validation_seeds": list(seeds),
            "laws": law_fig, "candidates": cands, "pick": pick["path"], "wall_s": round(time.time() - t0, 1)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("policies", nargs="+", type=pathlib.Path, help="checkpoint policy files of one run")
    ap.add_argument("--json", type=pathlib.Path, default=None, help="write every figure and the pick here")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cases", nargs="*", default=None, help="subset of the suite's cases (default: all)")
    ap.add_argument("--episodes", type=int, default=None,
                    help=f"validation episodes per case: seeds {VALIDATION_SEEDS[0]}, {VALIDATION_SEEDS[0] + 1}, ... "
                         f"(default {len(VALIDATION_SEEDS)}: VALIDATION_SEEDS)")
    ap.add_argument("--objective", choices=["rms", "static"], default="rms",
                    help="rms: the mean RMS ratio to the better law; static: the static-line RMS on noise, with the "
                         "20-210 s RMS no worse than the noise-free paper law's (see the rule)")
    args = ap.parse_args(argv)
    missing = [str(p) for p in args.policies if not p.is_file()]
    if missing:
        raise SystemExit(f"select_checkpoint: policy file(s) not found: {missing}")
    if args.json is not None and not args.json.absolute().parent.is_dir():
        raise SystemExit(f"select_checkpoint: --json {args.json}: its directory does not exist")
    try:
        out = select(args.policies, args.workers, args.cases, episodes=args.episodes, objective=args.objective)
    except ValueError as err:
        raise SystemExit(f"select_checkpoint: {err}") from None
    for c in out["candidates"]:
        what = "static-line RMS on noise [m]" if args.objective == "static" else "RMS / better law, mean over cases"
        extra = f", 20-210 s {c['mid']:.4f} (bar {c['mid_bar']:.4f})" if args.objective == "static" else ""
        print(f"{c['name']}: score {c['score']:.4f} ({what}), missing successes {c['missing_successes']}{extra}, "
              f"eligible {c['eligible']}")
    print(f"pick: {out['pick']}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
