"""The per-seed checkpoint table of baselines/models/README.md, from `select_checkpoint.py --json` files.

    python training/seed_table.py runs/gen3/seed0/validation.json runs/gen3/seed1/validation.json ...

One row per checkpoint of each seed (in the order given): its score (mean over the validation
cases of its RMS / the better law's), missing successes, the cases more than 5 % worse than the
better law, and whether the fixed rule picked it for that seed.
"""

from __future__ import annotations

import argparse
import json
import math
import re


def rows(path: str) -> list[str]:
    with open(path) as f:
        v = json.load(f)
    laws = v["laws"]
    out = []
    for c in v["candidates"]:
        m_seed, m_step = re.search(r"seed(\d+)", c["name"]), re.search(r"step(\d+)", c["name"])
        seed = m_seed.group(1) if m_seed else c["name"]
        step = f"{int(m_step.group(1)):,}" if m_step else "final"
        worse = [k for k, r in c["cases"].items()
                 if not r["rms"] <= 1.05 * min(laws[name][k]["rms"] for name in laws)]
        score = f"{c['score']:.3f}" if math.isfinite(c["score"]) else "nan (an episode ended before 20 s)"
        picked = "**yes**" if c["path"] == v["pick"] else ""
        out.append(f"| {seed} | {step} | {score} | {c['missing_successes']} | {len(worse)}: {', '.join(worse)} | {picked} |")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("validation", nargs="+", help="select_checkpoint.py --json files, one per training seed")
    args = ap.parse_args(argv)
    with open(args.validation[0]) as f:
        n_cases = len(next(iter(json.load(f)["laws"].values())))
    print(f"| training seed | checkpoint [vessel steps] | score (mean over {n_cases} cases of RMS / better law's) "
          "| missing successes | cases worse than the better law by > 5 % | picked |")
    print("|---|---|---|---|---|---|")
    for p in args.validation:
        print("\n".join(rows(p)))


if __name__ == "__main__":
    main()
