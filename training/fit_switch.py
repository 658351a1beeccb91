"""Fit the thresholds of a `SwitchedGainsPolicy` on training seeds, and write its spec file.

The rule (steps 1-3 fixed before the first fit; the receiver period was added after it, when the
low-rate case's roughness turned out the same as a fast receiver's, and the actuation mismatch and the
unswayed side after the first held-out run, the mid side after the second, see baselines/models/README.md):

1. Run every case of the benchmark suite on `--episodes` training seeds from `--seed` (default
   600-603: below 1,000, apart from the checkpoint validation's 500-501 and the held-out 10000+)
   once per side (rough, clean and, if given, unswayed and mid) with every vessel latched to that side
   after the gate (all run the rough expert until `--gate-time`, so all measure the same statistics).
2. Each episode j has each vessel's roughness, receiver period, actuation mismatch and sway ratio at
   the gate and, for each side e, a cost
   c_ej = RMS_ej / min over the sides of RMS_j + 1 if side e failed the episode and another did not
   (formation RMS after 20 s; a side without one costs 10 in place of the ratio, plus the 1).
3. A vessel of an episode takes the unswayed side where its sway ratio is below
   `SWAY_RATIO` (fixed, not fitted; only with an unswayed side), else the clean side where
   its roughness r <= threshold, period p <= period threshold and mismatch m <= mismatch threshold,
   else the rough one; with a mid side, a vessel that would take the clean side by the period and
   mismatch tests takes the mid side where threshold < r <= rough threshold and the rough one above
   it (the policy's `latch`, on each vessel's own statistics at the gate). An episode costs its side's
   c_ej where all its vessels take side e; where they split, the worst c_ej of the sides they take
   (the forced runs measured no mixed fleet, and a mixed one can be worse than either: rule v3, fixed
   after the second held-out run, before the third). The thresholds are the candidates (for the
   roughness, and the rough threshold at or above it, every midpoint between consecutive sorted
   per-vessel r, 0 below them all and one above; for the period and the mismatch every midpoint
   between consecutive distinct per-vessel values and none) whose choices have the least total cost;
   among equal costs the widest narrower roughness gap of the two, then the widest wider one (the
   roughness gap alone without a mid side), then no period test, then no mismatch test, then the
   widest mismatch gap.

The costs are those of whole fleets on one side; a fleet whose vessels straddle a threshold splits,
which the worst-side cost penalises (the fit prints how many training episodes split).

    python training/fit_switch.py --rough gains_suite_v9.zip --clean gains_currents.zip \\
        --unswayed-law paper --mid gains_suite_v8.zip --out baselines/models/switched_suite.switch.json
    python training/fit_switch.py --rough-law tuned --clean-law paper --unswayed-law paper \\
        --out baselines/models/switched_laws.switch.json      # the same switch between the two laws
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import shutil
import sys
import tempfile
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "baselines"))

import benchmark as bench  # noqa: E402
import suite as suite_mod  # noqa: E402

from asv_envs.adapters.switched_policy import SIDES, SPEC_FORMAT, SPEC_VERSION, latch  # noqa: E402

MISSING_COST = 10.0


def _law(name: str) -> dict:
    if name == "paper":
        return {}
    if name == "tuned":
        return {k: list(v) if isinstance(v, tuple) else v for k, v in bench.TUNED_GAINS.items()}
    raise ValueError(f"unknown law {name!r}: 'paper' or 'tuned'")


def _side(policy, law, models: pathlib.Path, what: str, optional=False) -> dict | None:
    if policy is None and law is None and optional:
        return None
    if (policy is None) == (law is None):
        raise SystemExit(f"give exactly one of --{what} and --{what}-law")
    if policy is not None:
        if pathlib.PurePath(policy).name != policy:
            raise SystemExit(f"--{what} {policy}: give a file name in --models ({models}), not a path")
        if not (models / policy).is_file():
            raise SystemExit(f"--{what} {policy}: no such file in {models}")
        return {"policy": policy}
    return {"law": _law(law)}


def spec_of(sides: dict, gate_time: float, thresholds=(0.0, None, None, None), fit: dict | None = None,
            force=None) -> dict:
    thr, pthr, mthr, rthr = thresholds
    if sides.get("mid") is not None and rthr is None:  # a forced run: the band's bounds are never read
        rthr = thr
    out = {"format": SPEC_FORMAT, "version": SPEC_VERSION, "gate_time": gate_time, "threshold": thr,
           "period_threshold": pthr, "mismatch_threshold": mthr, **{k: v for k, v in sides.items() if v is not None}}
    if rthr is not None:
        out["rough_threshold"] = rthr
    if force is not None:
        out["force"] = force
    if fit is not None:
        out["fit"] = fit
    return out


def costs(rows_by_side: dict) -> list:
    """[{r, p, m, s, vessels, cost: {side: c}, case, seed}] of the episodes every side ran (step 2 of the rule):
    r, p, m, s the fleet's means, vessels {"r", "p", "m", "s": per-vessel lists} the statistics each vessel latches on."""
    sides = list(rows_by_side)
    keyed = {e: {(m["case"], m["seed"]): m for m in rows} for e, rows in rows_by_side.items()}
    out = []
    for key, a in keyed[sides[0]].items():
        ms = {e: keyed[e][key] for e in sides}
        rms = {e: ms[e].get("formation_rms") for e in sides}
        ok = {e: rms[e] is not None and math.isfinite(rms[e]) for e in sides}
        best = min((rms[e] for e in sides if ok[e]), default=None)
        won = {e: int(ms[e].get("success", 0)) for e in sides}
        cost = {}
        for e in sides:
            c = rms[e] / best if ok[e] and best else MISSING_COST
            cost[e] = c + (1.0 if not won[e] and any(won.values()) else 0.0)
        if any("switch_roughness" in ms[e] and "switch_vessels" not in ms[e] for e in sides):
            raise SystemExit(f"{key[0]} seed {key[1]}: the record has no per-vessel statistics (switch_vessels), "
                             "which rule v3 fits on: a record of an earlier version; run the fit again")
        if any("switch_roughness" not in ms[e] for e in sides):
            raise SystemExit(f"{key[0]} seed {key[1]} ended before the gate ({ms[sides[0]].get('failure')}): no statistics "
                             "to fit on; use a shorter --gate-time or leave the case out")
        out.append({"r": float(a["switch_roughness"]), "p": float(a["switch_fix_period"]),
                    "m": float(a["switch_mismatch"]), "s": float(a["switch_sway_ratio"]), "vessels": a["switch_vessels"],
                    "cost": cost, "case": key[0], "seed": key[1]})
    return out


def _cands(values, with_bounds: bool):
    v = sorted(set(values))
    mids = [((a + b) / 2, b - a) for a, b in zip(v, v[1:])]
    if with_bounds:
        return [(0.0, v[0])] + mids + [(v[-1] * 2 + 1.0, math.inf)]
    return [(None, math.inf)] + mids


def _limit(t):
    return math.inf if t is None else t


def vessel_sides(ep: dict, thr: float, pthr, mthr, rthr=None) -> set:
    """The side codes the vessels of one episode take under the thresholds (the policy's `latch` on each
    vessel's statistics)."""
    v = ep["vessels"]
    return set(latch(*(np.asarray(v[k], dtype=np.float64) for k in ("r", "p", "m", "s")), thr, _limit(pthr),
                     _limit(mthr), "unswayed" in ep["cost"], rthr).tolist())


def choose(ep: dict, thr: float, pthr, mthr, rthr=None) -> str:
    """The side of one episode under the thresholds, or "split" where its vessels take different sides."""
    codes = vessel_sides(ep, thr, pthr, mthr, rthr)
    return SIDES[codes.pop()] if len(codes) == 1 else "split"


def episode_cost(ep: dict, thr: float, pthr, mthr, rthr=None) -> float:
    """The cost of one episode under the thresholds (step 3): its side's, or a split fleet's worst side's."""
    return max(ep["cost"][SIDES[k]] for k in vessel_sides(ep, thr, pthr, mthr, rthr))


def case_table(eps: list, thresholds) -> str:
    """A markdown table per case: each side's mean cost, the sides chosen (episodes), the chosen cost."""
    sides = [s for s in SIDES if s in eps[0]["cost"]]
    lines = ["| case | " + " | ".join(f"mean cost: {s}" for s in sides) + " | chosen (episodes) | chosen cost |",
             "|---|" + "---|" * (len(sides) + 2)]
    for case in dict.fromkeys(e["case"] for e in eps):
        mine = [e for e in eps if e["case"] == case]
        chosen = [choose(e, *thresholds) for e in mine]
        counts = ", ".join(f"{k} {chosen.count(k)}" for k in dict.fromkeys(sorted(chosen)))
        cost = np.mean([episode_cost(e, *thresholds) for e in mine])
        lines.append(f"| {case} | " + " | ".join(f"{np.mean([e['cost'][s] for e in mine]):.3f}" for s in sides)
                     + f" | {counts} | {cost:.3f} |")
    return "\n".join(lines)


def fit_thresholds(eps: list) -> tuple[tuple, float]:
    """((roughness, period or None, mismatch or None, rough or None) thresholds, total cost) by step 3 of
    the rule; the rough threshold (the mid band's top) only with a mid side, never below the roughness one."""
    width = max(len(e["vessels"]["r"]) for e in eps)

    def padded(k):  # (episode, vessel), NaN past a fleet's size
        return np.array([e["vessels"][k] + [np.nan] * (width - len(e["vessels"][k])) for e in eps], dtype=np.float64)
    stats = [padded(k) for k in ("r", "p", "m", "s")]
    real = ~np.isnan(stats[0])
    has_unswayed, has_mid = "unswayed" in eps[0]["cost"], "mid" in eps[0]["cost"]
    c = np.array([[e["cost"].get(k, np.nan) for e in eps] for k in SIDES])  # (side code, episode)
    c = np.where(np.isnan(c), -np.inf, c)[:, None, :]  # (side, 1, episode): an absent side never counts
    r_c, p_c, m_c = (_cands(x[real], b) for x, b in ((stats[0], True), (stats[1], False), (stats[2], False)))
    thr_c, gaps = np.array([t for t, _ in r_c])[:, None], np.array([g for _, g in r_c])
    best = None
    for rthr, rgap in (r_c if has_mid else [(None, math.inf)]):
        for pthr, _ in p_c:
            for mthr, mgap in m_c:
                # a vessel's side depends on the roughness threshold only where the rule's codes at thresholds
                # above and below every value differ: it takes the `below` side up to its roughness, `above` past it
                below, above = (latch(*stats, t, _limit(pthr), _limit(mthr), has_unswayed, rthr)
                                for t in (math.inf, -math.inf))
                free = real & (below != above)
                first = free.argmax(axis=1)  # a free vessel of each episode (any: they all take the same two sides)
                rows = np.arange(len(eps))
                side_lo, side_hi = below[rows, first], above[rows, first]
                assert ((below == side_lo[:, None]) & (above == side_hi[:, None]) | ~free).all(), "free vessels differ"
                fixed = [((below == k) & real & ~free).any(axis=1) for k in range(len(SIDES))]  # (episode,) per side
                base = np.max([np.where(f, c[k, 0], -np.inf) for k, f in enumerate(fixed)], axis=0)
                least = np.where(free, stats[0], np.inf).min(axis=1)  # inf where no vessel is free
                most = np.where(free, stats[0], -np.inf).max(axis=1)
                below_cost = np.where(least[None] <= thr_c, c[side_lo, 0, rows][None], -np.inf)  # (cand, episode)
                above_cost = np.where(most[None] > thr_c, c[side_hi, 0, rows][None], -np.inf)
                tot = np.maximum(np.maximum(base[None], below_cost), above_cost).sum(axis=1)  # split: worst side's
                ok = np.ones(len(r_c), bool) if rthr is None else thr_c[:, 0] <= rthr
                if not ok.any():
                    continue
                order = np.lexsort((-np.maximum(gaps, rgap), -np.minimum(gaps, rgap), np.round(tot, 9)))
                k = next(i for i in order if ok[i])
                key = (round(float(tot[k]), 9), -min(gaps[k], rgap), -max(gaps[k], rgap), pthr is not None,
                       mthr is not None, -mgap)
                if best is None or key < best[0]:
                    best = (key, (r_c[k][0], pthr, mthr, rthr), float(tot[k]))
    return best[1], best[2]


def run_sides_on(cases, sides: dict, run_sides: list, args) -> list:
    """Step 1 of the rule: every episode once per side, every vessel latched to that side after the gate."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        for side in sides.values():  # copies: a spec loads only regular files from its own folder
            if side is not None and "policy" in side and not (tmp / side["policy"]).exists():
                shutil.copyfile(args.models / side["policy"], tmp / side["policy"])
        ctrls = []
        for name in run_sides:  # every vessel to one side after the gate
            p = tmp / f"fit_{name}{bench.SWITCH_SUFFIX}"
            p.write_text(json.dumps(spec_of(sides, args.gate_time, force=name)))
            pol = bench._get_policy(str(p))
            iface = bench._policy_interface(pol)
            ctrls.append(bench.Controller(f"fit-{name}", "policy", iface, path=str(p)))
        rows, _ = bench.run(cases, ctrls, workers=args.workers)
        bench._POLICY_CACHE.clear()
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for side in SIDES:
        ap.add_argument(f"--{side}", help=f"policy file (in --models) of the {side} side")
        ap.add_argument(f"--{side}-law", choices=("paper", "tuned"), help=f"a law as the {side} side")
    ap.add_argument("--models", type=pathlib.Path, default=bench.MODELS_DIR)
    ap.add_argument("--gate-time", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=600)
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--cases", nargs="*", default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=pathlib.Path, required=True, help="the spec file to write (*.switch.json)")
    ap.add_argument("--json", type=pathlib.Path, help="also write every episode's metrics here")
    ap.add_argument("--refit", type=pathlib.Path, metavar="JSON",
                    help="fit again on the episodes of an earlier run's --json record (its sides, gate and seeds; "
                         "nothing is run)")
    args = ap.parse_args(argv)
    if args.refit is not None:
        given = [f"--{k.replace('_', '-')}" for k in (*SIDES, *(f"{s}_law" for s in SIDES), "cases")
                 if getattr(args, k) is not None]
        given += [f"--{k.replace('_', '-')}" for k in ("gate_time", "seed", "episodes") if getattr(args, k) != ap.get_default(k)]
        if given:
            raise SystemExit(f"--refit takes its sides, gate, seeds and cases from the record; drop {given}")
        try:
            rec = json.loads(args.refit.read_text())
            old = rec["spec"]
            old["fit"]["seeds"], old["fit"]["cases"], old["fit"]["wall_s"], old["gate_time"], rec["episodes"]  # read below
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise SystemExit(f"--refit {args.refit}: not a fit record written by --json ({type(err).__name__}: {err})")
        args.gate_time, (args.seed, last), args.cases = old["gate_time"], old["fit"]["seeds"], old["fit"]["cases"]
        args.episodes = last - args.seed + 1
        for s in SIDES:
            given = old.get(s) or {}
            setattr(args, s, given.get("policy"))
            laws = [k for k in ("paper", "tuned") if "law" in given and given["law"] == _law(k)]
            if "law" in given and not laws:
                raise SystemExit(f"--refit: the {s} side's law {given['law']} is neither 'paper' nor 'tuned'")
            setattr(args, f"{s}_law", laws[0] if laws else None)
    if not args.out.name.endswith(bench.SWITCH_SUFFIX):
        raise SystemExit(f"--out must end in {bench.SWITCH_SUFFIX}")
    if args.seed < 0 or args.episodes < 1:
        raise SystemExit(f"--seed must be >= 0 and --episodes >= 1, got {args.seed} and {args.episodes}")
    if not (math.isfinite(args.gate_time) and args.gate_time > 0):
        raise SystemExit(f"--gate-time must be a finite number of seconds > 0, got {args.gate_time}")
    if args.seed + args.episodes > suite_mod.TRAINING_SEED_LIMIT:
        raise SystemExit(f"fit on training seeds only: --seed + --episodes must be <= {suite_mod.TRAINING_SEED_LIMIT}")
    sides = {s: _side(getattr(args, s), getattr(args, f"{s}_law"), args.models, s, optional=s in ("unswayed", "mid"))
             for s in SIDES}
    run_sides = [s for s in SIDES if sides[s] is not None]
    try:
        cases = suite_mod.make_suite("default", episodes=args.episodes, seed=args.seed, cases=args.cases,
                                     allow_training_seeds=True)
    except ValueError as err:
        raise SystemExit(f"--cases: {err}") from None
    t0 = time.perf_counter()
    if args.refit is not None:
        rows = rec["episodes"]
    else:
        rows = run_sides_on(cases, sides, run_sides, args)
    wall = time.perf_counter() - t0 if args.refit is None else old["fit"]["wall_s"]
    errors = [m for m in rows if str(m.get("failure", "")).startswith("error")]
    if errors:
        raise SystemExit(f"{len(errors)} episodes failed to run, first: {errors[0]['case']} seed {errors[0]['seed']}: "
                         f"{errors[0]['failure']}\n{errors[0].get('traceback', '')}")
    eps = costs({s: [m for m in rows if m["controller"] == f"fit-{s}"] for s in run_sides})
    thresholds, cost = fit_thresholds(eps)
    fit = {"rule": "training/fit_switch.py (docstring)", "cases": [c.name for c in cases],
           "seeds": [args.seed, args.seed + args.episodes - 1], "episodes": len(eps), "total_cost": round(cost, 4),
           "split": sum(choose(e, *thresholds) == "split" for e in eps),
           **{f"cost_all_{s}": round(sum(e["cost"][s] for e in eps), 4) for s in run_sides}, "wall_s": round(wall, 1)}
    spec = spec_of(sides, args.gate_time, thresholds, fit)
    args.out.write_text(json.dumps(spec, indent=1) + "\n")
    if args.out.resolve().parent != args.models.resolve():
        print(f"note: {args.out} loads only from a folder that holds its experts ({args.models})")
    thr, pthr, mthr, rthr = thresholds
    alls = ", ".join(f"all {s} {fit['cost_all_' + s]:.3f}" for s in run_sides)
    band = "" if rthr is None else f", rough above {rthr:.4g} m/s"
    print(f"thresholds: roughness {thr:.4g} m/s{band}, period {pthr} s, mismatch {mthr}: cost {cost:.3f} over {len(eps)} "
          f"episodes, {fit['split']} split ({alls}); wrote {args.out} "
          f"({wall:.0f} s{', the recorded run' if args.refit is not None else ''})")
    for e in sorted(eps, key=lambda e: (e["r"], e["case"], e["seed"])):
        cs = " ".join(f"{s} {e['cost'][s]:.3f}" for s in run_sides)
        print(f"  {e['case']:22s} {e['seed']:4d} roughness {e['r']:.4f} period {e['p']:.3f} mismatch {e['m']:.3f} "
              f"sway {e['s']:.2f}  cost {cs}  -> {choose(e, *thresholds)}")
    print("\n" + case_table(eps, thresholds))
    if args.json:
        args.json.write_text(json.dumps({"spec": spec, "episodes": rows}, indent=1, default=float) + "\n")


if __name__ == "__main__":
    main()
