"""Formation error by phase of the paper's scenario, per controller, on held-out seeds.

    python baselines/phases.py --out baselines/results/phases.md
    python baselines/phases.py --cases noise saturated --controllers reference-paper reference-tuned gains_suite

The 250 s paper cases have two phases with different difficulty: 20-210 s, where the
designed obstacle and connectivity manoeuvre dominates the error, and t > 210 s, where
the formation is a static line and the error is what noise and disturbances leave
(`asv_envs.metrics`: formation_rms_mid, formation_rms_static; STATIC_PHASE in
asv_envs/config.py). The controllers are the benchmark's (`baselines/benchmark.py`:
the laws and every policy in baselines/models); the episodes are the benchmark's own
(same cases, seeds and harness), so these figures sit beside the benchmark's.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import benchmark as bm  # noqa: E402
import suite as suite_mod  # noqa: E402

PHASES = (("formation_rms", "t > 20 s"), ("formation_rms_mid", "20-210 s"), ("formation_rms_static", "t > 210 s"))


def table(rows, cases, controllers) -> str:
    out = ["| case | controller | success | " + " | ".join(f"RMS {label} [m] mean (median)" for _, label in PHASES)
           + " |", "|---|---|---|" + "---|" * len(PHASES)]
    for c in cases:
        for k in controllers:
            sel = [r for r in rows if r["case"] == c.name and r["controller"] == k.name]
            if not sel:
                continue
            cells = []
            for key, _ in PHASES:
                v = np.array([r.get(key, math.nan) for r in sel], dtype=float)
                v = v[np.isfinite(v)]
                cells.append(f"{v.mean():.4f} ({np.median(v):.4f})" if v.size else "-")
            ok = sum(int(r.get("success", 0)) for r in sel)
            out.append(f"| {c.name} | {k.name} | {ok}/{len(sel)} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="*", default=["saturated", "noise"])
    ap.add_argument("--controllers", nargs="*", default=None, help="names (default: every benchmark controller)")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=suite_mod.EVAL_SEED_BASE)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--models", nargs="*", default=[str(bm.MODELS_DIR)], help="directories of policy files")
    ap.add_argument("--out", default=None, help="write the Markdown table here")
    args = ap.parse_args(argv)
    try:
        cases = suite_mod.make_suite("default", episodes=args.episodes, seed=args.seed, cases=args.cases)
    except ValueError as err:
        ap.error(str(err))
    if args.workers < 1:
        ap.error(f"--workers must be >= 1, got {args.workers}")
    if args.out and not pathlib.Path(args.out).absolute().parent.is_dir():
        ap.error(f"--out {args.out}: its directory does not exist")
    ctrls = bm.builtin_controllers() + [k for d in args.models for k in bm.discover_policies(d, log=lambda *a: None)]
    if args.controllers:
        missing = sorted(set(args.controllers) - {k.name for k in ctrls})
        if missing:
            ap.error(f"--controllers: unknown or unavailable {missing}")
        ctrls = [k for k in ctrls if k.name in args.controllers]
    t0 = time.time()
    rows, _ = bm.run(cases, ctrls, workers=args.workers)
    text = table(rows, cases, [k for k in ctrls if any(k.runs(c) for c in cases)] if hasattr(ctrls[0], "runs") else ctrls)
    cmd = "python baselines/phases.py " + " ".join(sys.argv[1:] if argv is None else argv)
    doc = (f"# Formation error by phase\n\nCommand: `{cmd}`; {len(rows)} episodes, {time.time() - t0:.0f} s.\n"
           f"Seeds {args.seed}-{args.seed + args.episodes - 1} (held out).\n\n{text}\n")
    print(doc)
    if args.out:
        pathlib.Path(args.out).write_text(doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
