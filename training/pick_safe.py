"""Pick a checkpoint from `training/evaluate.py` validation results, safety first, by a rule fixed in advance.

    python training/pick_safe.py RUN/*_checkpoints/*.val.json [--markdown TABLE.md]

Each argument is the `--json` of ``python training/evaluate.py CHECKPOINT --seeds 500-519``
(validation seeds: not the training envs' fleet seeds 0..n_fleets-1, not the held-out
1000-1019). The rule, fixed before any held-out number is looked at:

1. an episode is *clean* when it runs to the end with no collision, no obstacle entry and no
   broken edge;
2. the pick has the most clean episodes; ties go to the lower formation RMS (t > 20 s).

Every result must have run the same validation seeds (refused otherwise).

Prints one row per checkpoint (grouped by the training seed in its metadata) and the pick.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import re
import sys


def clean(ep: dict) -> bool:
    """Ran to the end with no collision, obstacle entry or broken edge."""
    return bool(ep["completed"] and not ep["collision"] and not ep["obstacle"] and ep["broken_edge_steps"] == 0)


def row(path: pathlib.Path) -> dict:
    d = json.loads(path.read_text())
    pol = d["episodes"]["policy"]
    meta = d.get("policy_metadata") or {}
    steps = meta.get("total_timesteps") or meta.get("num_timesteps")
    if steps is None:
        m = re.search(r"_step(\d+)", path.name)
        steps = int(m.group(1)) if m else None
    return {"file": d.get("policy_file", str(path)), "seed": meta.get("seed"), "steps": steps, "episodes": len(pol),
            "validation_seeds": [e.get("seed") for e in pol],
            "clean": sum(clean(e) for e in pol), "collisions": sum(bool(e["collision"]) for e in pol),
            "obstacles": sum(bool(e["obstacle"]) for e in pol),
            "broken_edges": sum(e["broken_edge_steps"] > 0 for e in pol),
            "rms": d["summary"]["policy"]["rms_after_20s"], "reference_rms": d["summary"]["reference"]["rms_after_20s"]}


def same_episodes(rows: list[dict], names) -> None:
    """Raise SystemExit unless every result ran the same validation seeds (counts are compared)."""
    first = rows[0]["validation_seeds"]
    for r, name in zip(rows, names):
        if r["validation_seeds"] != first:
            raise SystemExit(f"{name} ran validation seeds {r['validation_seeds']}, not those of {names[0]} "
                             f"({first}): clean-episode counts compare only on the same episodes")


def pick(rows: list[dict]) -> dict:
    """The rule: most clean episodes, then the lowest RMS (NaN, from a run with no sample after 20 s, last)."""
    return min(rows, key=lambda r: (-r["clean"], r["rms"] if r["rms"] == r["rms"] else float("inf")))


def table(rows: list[dict], best: dict) -> str:
    out = ["| training seed | vessel steps | clean episodes | collisions | obstacle entries | broken edges | "
           "formation RMS [m] | reference law [m] |", "|---|---|---|---|---|---|---|---|"]
    def order(r):
        seed = r["seed"]
        return (0, seed, "") if isinstance(seed, int) else (1, 0, str(seed)), r["steps"] or 0

    for r in sorted(rows, key=order):
        mark = "**" if r is best else ""
        steps = f"{r['steps']:,}" if isinstance(r["steps"], int) else "?"
        out.append(f"| {r['seed']} | {mark}{steps}{mark} | {mark}{r['clean']}/{r['episodes']}{mark} | "
                   f"{r['collisions']} | {r['obstacles']} | {r['broken_edges']} | {r['rms']:.3f} | "
                   f"{r['reference_rms']:.3f} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("results", nargs="+", type=pathlib.Path, help="evaluate.py --json files of the checkpoints")
    ap.add_argument("--markdown", type=pathlib.Path, help="also write the table here")
    args = ap.parse_args(argv)
    missing = [str(p) for p in args.results if not p.is_file()]
    if missing:
        raise SystemExit(f"no such result file: {', '.join(missing)}")
    rows = [row(p) for p in args.results]
    same_episodes(rows, [str(p) for p in args.results])
    best = pick(rows)
    text = table(rows, best)
    print(text)
    print(f"\npick: {best['file']} ({best['clean']}/{best['episodes']} clean, RMS {best['rms']:.3f} m)")
    if args.markdown:
        args.markdown.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
