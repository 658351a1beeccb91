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
import collections
import json
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import select_checkpoint  # noqa: E402

from asv_envs.adapters.switched_policy import SIDES  # noqa: E402


def side_figures(records: dict, side: str) -> dict:
    """{case: (mean formation RMS after 20 s [m], successes, episodes)} of one side's forced episodes."""
    name = f"fit-{side}"
    per = select_checkpoint._per_case(records["episodes"], name)  # the validation's per-case figures
    n = collections.Counter(e["case"] for e in records["episodes"] if e["controller"] == name)
    return {c: (v["rms"], v["success"], n[c]) for c, v in per.items()}


def table(fits: dict, sides) -> str:
    """Markdown: a row per case (in the order the records first name them), a column per (fit, side) that has
    episodes (a ValueError if none has)."""
    figs = {(n, s): side_figures(rec, s) for n, rec in fits.items() for s in sides}
    cols = [k for k in figs if figs[k]]
    if not cols:
        raise ValueError(f"no episode of the sides {list(sides)} in any record")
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
    ap.add_argument("--names", nargs="+", default=None, help="a column name per record (default: the paths)")
    ap.add_argument("--sides", nargs="+", choices=SIDES, default=["clean"])
    args = ap.parse_args(argv)
    names = args.names or [str(p) for p in args.records]
    if len(names) != len(args.records) or len(set(names)) != len(names):
        ap.error(f"--names: one distinct name per record ({len(args.records)}), got {names}")
    fits = {}
    for n, p in zip(names, args.records):
        try:
            rec = json.loads(p.read_text())
            if not isinstance(rec, dict) or not isinstance(rec.get("episodes"), list):
                raise ValueError("no 'episodes' list")
            if not all(isinstance(e, dict) and {"case", "controller", "success"} <= e.keys() for e in rec["episodes"]):
                raise ValueError("an episode without its case, controller or success")
        except (OSError, ValueError) as e:
            ap.error(f"{p}: not a fit_switch.py --json record ({e})")
        fits[n] = rec
    try:
        print(table(fits, args.sides))
    except ValueError as e:
        ap.error(str(e))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
