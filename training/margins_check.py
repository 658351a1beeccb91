"""A diagnosis on training seeds: the switch `switched_suite_v6` on the narrowed pair band of `reference-paper-margins`.

    python training/margins_check.py --out baselines/results/margins/v6_on_margins.md

The switch's experts schedule the gains of a host law built on the paper's bands. This runs the switch
unchanged on the host law with `benchmark.MARGIN_FACTORS` (`margins.margin_controller`) and on its own bands,
on training seeds 700-704 of eight suite cases, and sets both beside the margin sweep's episodes of the paper's
law with and without the narrowed band (`baselines/results/margins/sweep.json`, the same seeds). Not a held-out
result: it says whether learning on the narrowed bands is worth a candidate.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time


ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "baselines"))

import benchmark as bm  # noqa: E402
import margins as M  # noqa: E402
import suite as suite_mod  # noqa: E402

CASES = ("saturated", "noise", "currents", "random", "comm-loss", "thrust-loss", "waves-rough", "underactuated")
SWITCH = "switched_suite_v6"
SEED, EPISODES = 700, 5
SWEEP = ROOT / "baselines" / "results" / "margins" / "sweep.json"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args(argv)
    pols = {c.name: c for c in bm.discover_policies(log=lambda *a: None)}
    if SWITCH not in pols:
        print(f"{SWITCH} not found in {bm.MODELS_DIR}", file=sys.stderr)
        return 2
    ctrls = [pols[SWITCH], M.margin_controller(pols[SWITCH], bm.MARGIN_FACTORS)]
    cases = suite_mod.make_suite(episodes=EPISODES, seed=SEED, allow_training_seeds=True, cases=list(CASES))
    t0 = time.perf_counter()
    rows, _ = bm.run(cases, ctrls, workers=args.workers)
    wall = time.perf_counter() - t0
    sweep = json.loads(SWEEP.read_text())["rows"]
    seeds = set(range(SEED, SEED + EPISODES))
    cols = ((SWITCH, rows), (f"{SWITCH}-margins", rows), (f"reference-paper x{M._ftext(bm.MARGIN_FACTORS)}", sweep),
            ("reference-paper x(1, 1, 1)", sweep))
    lines = [f"# {SWITCH} on the narrowed pair band, training seeds {SEED}-{SEED + EPISODES - 1}", "",
             f"Command: `python training/margins_check.py {' '.join(sys.argv[1:] if argv is None else argv)}`; "
             f"{len(rows)} episodes, {wall:.0f} s (the laws' columns from `sweep.json`). Each cell: mean formation "
             f"RMS [m] (successes).", "", "| case | " + " | ".join(f"`{n}`" for n, _ in cols) + " |",
             "|---|" + "---|" * len(cols)]
    try:
        for c in cases:
            lines.append(f"| {c.name} | " + " | ".join(M.cell(M.case_rows(src, c.name, name, seeds, EPISODES))
                                                       for name, src in cols) + " |")
    except ValueError as err:
        print(err, file=sys.stderr)
        return 3
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
