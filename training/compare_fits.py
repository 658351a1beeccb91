"""Per case, each side's formation RMS and successes in two or more switch fits' records, nothing run.

`fit_switch.py --json` records every training episode of every side (every vessel forced to it after the
gate). Its costs are ratios to the best side of each episode, so a fit whose new expert is worse can
lower the other sides' costs; this prints the RMS itself, to compare one side's expert across fits
(`baselines/results/clean_expert/README.md`):

    python training/compare_fits.py baselines/results/switch_fit/fit_suite.json \\
        baselines/results/switch_fit/v4/fit.json --names v3 v4 --sides clean unswayed
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "baselines"))

from asv_envs.adapters.switched_policy import SIDES  # noqa: E402


def side_figures(records: dict, side: str) -> dict:
    """{case: (mean formation RMS after 20 s [m], successes, episodes)} of one side's forced episodes."""
    out: dict = {}
    for e in records["episodes"]:
        if e["controller"] == f"fit-{side}":
            out.setdefault(e["case"], []).append((float(e.get("formation_rms", math.nan)), int(e["success"])))
    return {c: (float(np.mean([r for r, _ in v])), sum(s for _, s in v), len(v)) for c, v in out.items()}


def table(fits: dict, sides) -> str:
    """Markdown: a row per case (in the first fit's order), a column per (fit, side)."""
    figs = {(n, s): side_figures(rec, s) for n, rec in fits.items() for s in sides}
    cols = [k for k in figs if figs[k]]
    if not cols:
        raise SystemExit(f"no episode of the sides {list(sides)} in any record")
    cases = list(dict.fromkeys(c for k in cols for c in figs[k]))
    lines = ["| case | " + " | ".join(f"{n} {s}: RMS [m], successes" for n, s in cols) + " |",
             "|---|" + "---|" * len(cols)]
    for c in cases:
        cells = [f"{figs[k][c][0]:.3f}, {figs[k][c][1]}/{figs[k][c][2]}" if c in figs[k] else "-" for k in cols]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("records", nargs="+", type=pathlib.Path, help="fit_switch.py --json files")
    ap.add_argument("--names", nargs="+", default=None, help="a column name per record (default: the file names)")
    ap.add_argument("--sides", nargs="+", choices=SIDES, default=["clean"])
    args = ap.parse_args(argv)
    names = args.names or [p.stem for p in args.records]
    if len(names) != len(args.records) or len(set(names)) != len(names):
        ap.error(f"--names: one distinct name per record ({len(args.records)}), got {names}")
    fits = {}
    for n, p in zip(names, args.records):
        try:
            rec = json.loads(p.read_text())
            if not isinstance(rec, dict) or not isinstance(rec.get("episodes"), list):
                raise ValueError("no 'episodes' list")
        except (OSError, ValueError) as e:
            ap.error(f"{p}: not a fit_switch.py --json record ({e})")
        fits[n] = rec
    print(table(fits, args.sides))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
