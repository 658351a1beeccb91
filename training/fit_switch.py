"""Fit the threshold of a `SwitchedGainsPolicy` on training seeds, and write its spec file.

The rule, fixed before the first fit:

1. Run every case of the benchmark suite on `--episodes` training seeds from `--seed` (default
   600-603: below 1,000, apart from the checkpoint validation's 500-501 and the held-out 10000+)
   twice: with every vessel latched to the rough expert, and with every vessel latched to the clean
   one after the gate (both run the rough expert until `--gate-time`, so both measure the same
   roughness).
2. Each episode j has a roughness r_j and a receiver period p_j (the fleet's means at the gate) and,
   for each side e, a cost
   c_ej = RMS_ej / min(RMS_rough,j, RMS_clean,j) + 1 if side e failed the episode and the other did not
   (formation RMS after 20 s; an episode without one costs 10).
3. The thresholds are the pair of candidates (for the roughness every midpoint between consecutive
   sorted r_j, 0 below them all and one above; for the period every midpoint between consecutive
   distinct p_j and none, i.e. any period) whose choice, clean where r_j <= threshold and
   p_j <= period threshold, has the least total cost; among equal costs the one in the widest
   roughness gap, then any period over a period threshold.

    python training/fit_switch.py --rough gains_suite_v9.zip --clean gains_currents.zip \\
        --out baselines/models/switched_v9_currents.switch.json
    python training/fit_switch.py --rough-law tuned --clean-law paper \\
        --out baselines/models/switched_laws.switch.json      # the same switch between the two laws
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "baselines"))

import benchmark as bench  # noqa: E402
import suite as suite_mod  # noqa: E402

from asv_envs.adapters.switched_policy import SPEC_FORMAT, SPEC_VERSION  # noqa: E402

MISSING_COST = 10.0


def _law(name: str) -> dict:
    if name == "paper":
        return {}
    if name == "tuned":
        return {k: list(v) if isinstance(v, tuple) else v for k, v in bench.TUNED_GAINS.items()}
    raise ValueError(f"unknown law {name!r}: 'paper' or 'tuned'")


def _side(policy, law, models: pathlib.Path, what: str) -> dict:
    if (policy is None) == (law is None):
        raise SystemExit(f"give exactly one of --{what} and --{what}-law")
    if policy is not None:
        if not (models / policy).is_file():
            raise SystemExit(f"--{what} {policy}: no such file in {models}")
        return {"policy": policy}
    return {"law": _law(law)}


def spec_of(rough: dict, clean: dict, threshold: float, gate_time: float, period_threshold=None,
            fit: dict | None = None) -> dict:
    out = {"format": SPEC_FORMAT, "version": SPEC_VERSION, "gate_time": gate_time, "threshold": threshold,
           "period_threshold": period_threshold, "rough": rough, "clean": clean}
    if fit is not None:
        out["fit"] = fit
    return out


def costs(rows_rough: list, rows_clean: list) -> list:
    """[(roughness, period, cost of rough, cost of clean, case, seed)] of paired episodes (step 2 of the rule)."""
    by = {(m["case"], m["seed"]): m for m in rows_clean}
    out = []
    for a in rows_rough:
        b = by[(a["case"], a["seed"])]
        ra, rb = a.get("formation_rms"), b.get("formation_rms")
        ok = [x is not None and math.isfinite(x) for x in (ra, rb)]
        best = min(x for x, o in zip((ra, rb), ok) if o) if any(ok) else None
        sa, sb = int(a.get("success", 0)), int(b.get("success", 0))
        ca = ra / best if ok[0] and best else MISSING_COST
        cb = rb / best if ok[1] and best else MISSING_COST
        ca += 1.0 if sb and not sa else 0.0
        cb += 1.0 if sa and not sb else 0.0
        out.append((float(a["switch_roughness"]), float(a["switch_fix_period"]), ca, cb, a["case"], a["seed"]))
    return out


def fit_thresholds(pairs: list) -> tuple[float, float | None, float]:
    """(roughness threshold, period threshold or None for any, total cost) by step 3 of the rule."""
    r = sorted({p[0] for p in pairs})
    per = sorted({p[1] for p in pairs})
    r_cands = [(0.0, r[0])] + [((a + b) / 2, b - a) for a, b in zip(r, r[1:])] + [(r[-1] * 2 + 1.0, math.inf)]
    p_cands = [(None, 1)] + [((a + b) / 2, 0) for a, b in zip(per, per[1:])]
    best = None
    for thr, gap in r_cands:
        for pthr, anyp in p_cands:
            cost = sum(cc if rr <= thr and (pthr is None or pp <= pthr) else cr for rr, pp, cr, cc, *_ in pairs)
            key = (round(cost, 9), -gap, -anyp)
            if best is None or key < best[0]:
                best = (key, thr, pthr, cost)
    return best[1], best[2], best[3]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rough", help="policy file (in --models) of the rough side")
    ap.add_argument("--clean", help="policy file (in --models) of the clean side")
    ap.add_argument("--rough-law", choices=("paper", "tuned"))
    ap.add_argument("--clean-law", choices=("paper", "tuned"))
    ap.add_argument("--models", type=pathlib.Path, default=bench.MODELS_DIR)
    ap.add_argument("--gate-time", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=600)
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--cases", nargs="*", default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=pathlib.Path, required=True, help="the spec file to write (*.switch.json)")
    ap.add_argument("--json", type=pathlib.Path, help="also write every paired episode here")
    args = ap.parse_args(argv)
    if not args.out.name.endswith(bench.SWITCH_SUFFIX):
        raise SystemExit(f"--out must end in {bench.SWITCH_SUFFIX}")
    if args.seed + args.episodes > suite_mod.TRAINING_SEED_LIMIT:
        raise SystemExit(f"fit on training seeds only: --seed + --episodes must be <= {suite_mod.TRAINING_SEED_LIMIT}")
    rough = _side(args.rough, args.rough_law, args.models, "rough")
    clean = _side(args.clean, args.clean_law, args.models, "clean")
    cases = suite_mod.make_suite("default", episodes=args.episodes, seed=args.seed, cases=args.cases,
                                 allow_training_seeds=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        for side in (rough, clean):
            if "policy" in side:
                (tmp / side["policy"]).symlink_to((args.models / side["policy"]).resolve())
        ctrls = []
        for name, thr in (("rough", 0.0), ("clean", 1e9)):  # every vessel to one side after the gate
            p = tmp / f"fit_{name}{bench.SWITCH_SUFFIX}"
            p.write_text(json.dumps(spec_of(rough, clean, thr, args.gate_time, None)))
            pol = bench._get_policy(str(p))
            ctrls.append(bench.Controller(f"fit-{name}", "policy", {k: v for k, v in pol.env_kwargs.items()
                                                                    if k in bench.INTERFACE_KEYS} | {"residual": True},
                                          path=str(p)))
        rows, _ = bench.run(cases, ctrls, workers=args.workers)
        bench._POLICY_CACHE.clear()
    wall = time.perf_counter() - t0
    errors = [m for m in rows if str(m.get("failure", "")).startswith("error")]
    if errors:
        raise SystemExit(f"{len(errors)} episodes failed to run, first: {errors[0]['case']} seed {errors[0]['seed']}: "
                         f"{errors[0]['failure']}\n{errors[0].get('traceback', '')}")
    pairs = costs([m for m in rows if m["controller"] == "fit-rough"], [m for m in rows if m["controller"] == "fit-clean"])
    thr, pthr, cost = fit_thresholds(pairs)
    fit = {"rule": "training/fit_switch.py (docstring)", "cases": [c.name for c in cases],
           "seeds": [args.seed, args.seed + args.episodes - 1], "episodes": len(pairs), "total_cost": round(cost, 4),
           "cost_all_rough": round(sum(p[2] for p in pairs), 4), "cost_all_clean": round(sum(p[3] for p in pairs), 4),
           "wall_s": round(wall, 1)}
    args.out.write_text(json.dumps(spec_of(rough, clean, thr, args.gate_time, pthr, fit), indent=1) + "\n")
    print(f"threshold {thr:.4g} m/s, period threshold {pthr} s: cost {cost:.3f} over {len(pairs)} episodes (all rough {fit['cost_all_rough']:.3f}, "
          f"all clean {fit['cost_all_clean']:.3f}); wrote {args.out} ({wall:.0f} s)")
    for rr, pp, cr, cc, case, seed in sorted(pairs):
        side = "clean" if rr <= thr and (pthr is None or pp <= pthr) else "rough"
        print(f"  {case:22s} {seed:4d} roughness {rr:.4f} period {pp:.3f}  cost rough {cr:.3f} clean {cc:.3f}  -> {side}")
    if args.json:
        args.json.write_text(json.dumps({"spec": spec_of(rough, clean, thr, args.gate_time, pthr, fit),
                                         "episodes": [m for m in rows]}, indent=1, default=float) + "\n")


if __name__ == "__main__":
    main()
