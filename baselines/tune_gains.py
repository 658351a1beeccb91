"""Retune the reference law's gains for sensor noise and saturation (small, documented search).

    python baselines/tune_gains.py --out baselines/results/tuning

Search space (everything else keeps the paper's values: Delta1 = Delta2 = 1,
gamma = 10, TD k1 = k2 = 1, rho1 = 1/2):

- omega: observer bandwidth [rad/s] (paper 20);
- K2 scale: K2 = scale x (129, 169, 13.8) (paper scale 1);
- K1: K1 = (k, k, k) (paper 0.2).

Stage 1 is a full grid; stage 2 a seeded log-uniform random search around the
best `--top` grid points (each factor within x/÷ `--spread`). Every candidate runs
the `noise` case of the suite (peng2020-saturated, pose noise 0.01 m / 0.005 rad,
250 s, the same initial-pose jitter) on *training* seeds (default 0, 1, 2; all
< 1000, disjoint from the benchmark's >= 10_000).

Objective: mean over the seeds of the formation error RMS after 20 s (the
benchmark's `formation_rms`). Safety constraint: every seed a success (no pair
closer than R, no obstacle entry, no edge longer than R_bar_m, no divergence)
with a closest-pair margin of at least `--min-pair` (default 1.5 m, i.e. never
deep inside the collision band R..R_bar). Infeasible candidates are ranked after
all feasible ones.

Stage 3 (robustness check): walking down the ranking, the chosen gains are the
first feasible candidate that is also safe (same constraint) on the
`--check-cases` (default: nominal, i.e. no actuator limit, and saturated without
noise) on the same training seeds. Without it the search picks gains that only
work *because* the actuators saturate: with omega ~ 1 and K1 ~ 0.07 the
unclipped law lets the graph edges stretch into the connectivity band, where
the potential's gradient and hence tau grow without bound and the nominal run
diverges within 50 s.

Writes tuning.csv (every candidate) and best.json to --out and prints the
`TUNED_GAINS` line for benchmark.py.

The filter-controller (`--observer-pose`: `ControlParams(observer_pose=True)`, the law reads its
observer's pose estimates) is tuned with the same stages and `--objective static`: the
objective is then the mean static-line RMS (t > 210 s, `formation_rms_static`), and a candidate
is feasible only if, besides the safety constraint, its mean 20-210 s RMS is no worse than that
of the paper's law *without noise* (the `saturated` case) on the same seeds, computed here first
(the issue's bar for that phase):

    python baselines/tune_gains.py --observer-pose --objective static --out baselines/results/tuning_filtered
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import itertools
import json
import math
import pathlib
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import benchmark as bench  # noqa: E402
import suite as suite_mod  # noqa: E402
from asv_envs.control import ControlParams  # noqa: E402

PAPER_K2 = (129.0, 169.0, 13.8)
GRID = {"omega": (1.0, 2.0, 4.0, 7.0, 12.0, 20.0), "k2_scale": (0.03, 0.1, 0.3, 1.0), "k1": (0.05, 0.1, 0.2, 0.4)}


OBSERVER_POSE = False  # set by --observer-pose: every candidate is the filter-controller


def params_of(omega, k2_scale, k1) -> ControlParams:
    return ControlParams(K1=(k1, k1, k1), K2=tuple(k2_scale * g for g in PAPER_K2), omega=omega,
                         observer_pose=OBSERVER_POSE)


def gains_dict(omega, k2_scale, k1) -> dict:
    return {"K1": (round(float(k1), 4),) * 3, "K2": tuple(round(float(k2_scale) * g, 4) for g in PAPER_K2),
            "omega": round(float(omega), 4)}


def candidate(name, omega, k2_scale, k1):
    return bench.Controller(name, "zero", {"residual": True, "control_params": params_of(omega, k2_scale, k1)},
                            description=f"omega={omega:.4g}, K2 scale={k2_scale:.4g}, K1={k1:.4g}")


def evaluate(cands, case_name, seeds, workers, min_pair, progress=True, objective="rms", mid_bound=math.inf):
    """Run every candidate (name -> (omega, k2_scale, k1)) on the case; returns rows sorted best first.

    objective "rms": the mean formation_rms; "static": the mean formation_rms_static, feasible only
    with a mean formation_rms_mid <= mid_bound."""
    cases = suite_mod.make_suite("default", episodes=len(seeds), seed=seeds[0], cases=[case_name],
                                 allow_training_seeds=True)
    cases = [dataclasses.replace(c, seeds=tuple(seeds)) for c in cases]
    ctrls = [candidate(n, *g) for n, g in cands.items()]
    rows, _ = bench.run(cases, ctrls, workers=workers, progress=progress)
    out = []
    for n, (om, ks, k1) in cands.items():
        sel = [r for r in rows if r["controller"] == n]
        rms = np.array([r.get("formation_rms", math.nan) for r in sel], dtype=float)
        mid = float(np.mean([r.get("formation_rms_mid", math.nan) for r in sel]))
        static = np.array([r.get("formation_rms_static", math.nan) for r in sel], dtype=float)
        ok = all(r.get("success", 0) for r in sel) and min(r.get("closest_pair", 0.0) for r in sel) >= min_pair
        if objective == "static":  # the 20-210 s bar (a NaN mid, an episode ended early, fails it)
            ok = ok and mid <= mid_bound
        target = static if objective == "static" else rms
        out.append({"name": n, "omega": om, "k2_scale": ks, "k1": k1, "feasible": int(ok),
                    "objective": float(np.mean(target)) if np.all(np.isfinite(target)) else math.inf,
                    "rms_per_seed": " ".join(f"{x:.4f}" for x in rms), "rms_mid": mid,
                    "rms_static": float(np.mean(static)),
                    "successes": sum(r.get("success", 0) for r in sel),
                    "closest_pair": min(r.get("closest_pair", math.nan) for r in sel),
                    "longest_edge": max(r.get("longest_edge", math.nan) for r in sel),
                    "closest_obstacle": min(r.get("closest_obstacle", math.nan) for r in sel),
                    "saturation": float(np.mean([r.get("saturation", math.nan) for r in sel])),
                    "failures": ";".join(sorted({r["failure"] for r in sel if r.get("failure")}))})
    out.sort(key=lambda r: (-r["feasible"], r["objective"]))
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True)
    p.add_argument("--case", default="noise", help="suite case to tune on (default: noise)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds (< 1000)")
    p.add_argument("--random", type=int, default=30, help="stage-2 random candidates")
    p.add_argument("--top", type=int, default=3, help="stage 2 samples around the best this many grid points")
    p.add_argument("--spread", type=float, default=1.6, help="stage-2 factor range (x/÷)")
    p.add_argument("--min-pair", type=float, default=1.5, help="closest-pair safety margin [m]")
    p.add_argument("--check-cases", nargs="*", default=["nominal", "saturated"],
                   help="stage 3: the chosen gains must also be safe on these cases")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--search-seed", type=int, default=0, help="seed of the stage-2 sampler")
    p.add_argument("--observer-pose", action="store_true",
                   help="tune the filter-controller: ControlParams(observer_pose=True)")
    p.add_argument("--objective", choices=["rms", "static"], default="rms",
                   help="rms: mean RMS after 20 s; static: mean static-line RMS with the 20-210 s RMS no worse "
                        "than the noise-free paper law's")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    global OBSERVER_POSE
    OBSERVER_POSE = bool(args.observer_pose)
    if any(s >= suite_mod.TRAINING_SEED_LIMIT for s in args.seeds):
        p.error(f"tuning seeds must be training seeds (< {suite_mod.TRAINING_SEED_LIMIT})")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    mid_bound = math.inf
    if args.objective == "static":  # the bar of the 20-210 s phase: the paper's law without noise, these seeds
        cases = [dataclasses.replace(c, seeds=tuple(args.seeds)) for c in suite_mod.make_suite(
            "default", episodes=len(args.seeds), seed=args.seeds[0], cases=["saturated"], allow_training_seeds=True)]
        ref, _ = bench.run(cases, [bench.builtin_controllers()[0]], workers=args.workers, progress=False)
        mid_bound = float(np.mean([r["formation_rms_mid"] for r in ref]))
        print(f"20-210 s bar (the paper's law, saturated, no noise, seeds {args.seeds}): {mid_bound:.4f} m")
    ev = dict(objective=args.objective, mid_bound=mid_bound)
    grid = {f"g{i:03d}": g for i, g in enumerate(itertools.product(GRID["omega"], GRID["k2_scale"], GRID["k1"]))}
    print(f"stage 1: {len(grid)} grid candidates x {len(args.seeds)} seeds on case {args.case!r}")
    rows = evaluate(grid, args.case, args.seeds, args.workers, args.min_pair, not args.quiet, **ev)
    for r in rows:
        r["stage"] = 1
    rng = np.random.default_rng(args.search_seed)
    rand = {}
    best = [r for r in rows if r["feasible"]][: args.top] or rows[: args.top]
    for i in range(args.random):
        b = best[i % len(best)]
        f = np.exp(rng.uniform(-math.log(args.spread), math.log(args.spread), size=3))
        rand[f"r{i:03d}"] = tuple(float(x) for x in (b["omega"] * f[0], b["k2_scale"] * f[1], b["k1"] * f[2]))
    if rand:
        print(f"stage 2: {len(rand)} random candidates around {[b['name'] for b in best]}")
        rows2 = evaluate(rand, args.case, args.seeds, args.workers, args.min_pair, not args.quiet, **ev)
        for r in rows2:
            r["stage"] = 2
        rows += rows2
    rows.sort(key=lambda r: (-r["feasible"], r["objective"]))
    top = None
    feasible = [r for r in rows if r["feasible"]]
    for start in range(0, len(feasible), 4):  # stage 3, four candidates at a time
        batch = feasible[start:start + 4]
        ok = {r["name"]: True for r in batch}
        for case in args.check_cases:
            print(f"stage 3: checking {[r['name'] for r in batch]} on case {case!r}")
            res = evaluate({r["name"]: (r["omega"], r["k2_scale"], r["k1"]) for r in batch}, case, args.seeds,
                           args.workers, args.min_pair, not args.quiet)
            for r in res:
                ok[r["name"]] &= bool(r["feasible"])
                for r0 in batch:
                    if r0["name"] == r["name"]:
                        r0[f"check_{case}"] = f"{'ok' if r['feasible'] else 'FAIL'} rms={r['objective']:.4f} {r['failures']}".strip()
        top = next((r for r in batch if ok[r["name"]]), None)
        if top is not None:
            break
    if top is None:
        print("stage 3: no candidate passed the robustness check; keeping the stage-1/2 best")
        top = rows[0]
    paper = next((r for r in rows if r["omega"] == 20.0 and r["k2_scale"] == 1.0 and r["k1"] == 0.2), None)
    checks = [f"check_{c}" for c in args.check_cases]
    with open(out / "tuning.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["stage", *[k for k in rows[0] if k not in ["stage", *checks]], *checks],
                           restval="")
        w.writeheader()
        w.writerows(rows)
    wall = time.perf_counter() - t0
    gd = gains_dict(top["omega"], top["k2_scale"], top["k1"])
    if OBSERVER_POSE:
        gd["observer_pose"] = True
    res = {"command": "python baselines/tune_gains.py " + " ".join(sys.argv[1:] if argv is None else argv),
           "objective": args.objective, "mid_bound": mid_bound, "case": args.case, "seeds": args.seeds, "best": top, "tuned_gains": gd, "paper": paper,
           "candidates": len(rows), "wall_time_s": wall, "machine": bench.machine_info(), "code": bench.code_version()}
    (out / "best.json").write_text(json.dumps(res, indent=1, default=float))
    print("\nbest 10 (feasible first):")
    for r in rows[:10]:
        print(f"  {r['name']}: omega={r['omega']:.3g} K2x{r['k2_scale']:.3g} K1={r['k1']:.3g}  "
              f"objective={r['objective']:.4f} mid={r['rms_mid']:.4f}  feasible={r['feasible']}  closest pair={r['closest_pair']:.3f}  "
              f"saturated={r['saturation']:.2f}  " + " ".join(f"{c}: {r[c]}" for c in checks if c in r))
    print(f"chosen (best that passes stage 3): {top['name']}")
    if paper:
        print(f"paper's gains: rms={paper['objective']:.4f} feasible={paper['feasible']}")
    print(f"\nTUNED_GAINS = {gd}\n({len(rows)} candidates, {wall:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
