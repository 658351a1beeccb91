"""A diagnosis, nothing shipped: the episodes a controller fails where a reference law completes, on training seeds.

The 40-seed run of `baselines/results/fresh_40000/` found the switch with fewer successes on random fleets
than the paper's law (36/40 against 38/40). This runs one suite case on training seeds (below 1000, so no
held-out seed is used) for the controllers named, counts their successes and lists every episode the first
controller fails while the reference (`--reference`, default the paper's law) completes and every episode the
other way, with the fleet size, the failure and, for a switch, each vessel's side, and an exact sign test on
the two counts:

    python training/success_check.py --case random --seed 600 --episodes 200 \\
        --out baselines/results/switch_fit/random_successes.md
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "baselines"))
sys.path.insert(0, str(HERE))

import benchmark as bench  # noqa: E402,F401  (the tests reach the benchmark through it)
import diagnosis as diag  # noqa: E402
from goals import sign_test  # noqa: E402
import suite as suite_mod  # noqa: E402


def by_seed(rows) -> dict:
    """{seed: {controller: metrics row}}."""
    out = {}
    for r in rows:
        out.setdefault(r["seed"], {})[r["controller"]] = r
    return out


def failures_table(rows, controller: str, reference: str) -> list:
    """The seeds where `controller` failed and `reference` succeeded, in order."""
    return [s for s, d in sorted(by_seed(rows).items())
            if controller in d and reference in d and not d[controller]["success"] and d[reference]["success"]]


def markdown(rows, names, controller, reference, command, wall) -> str:
    seeds = by_seed(rows)
    ok = {k: sum(1 for r in rows if r["controller"] == k and r["success"]) for k in names}
    lines = ["# Successes on training seeds", "",
             f"Command: `{command}`; seeds {min(seeds)}-{max(seeds)}, {len(rows)} episodes, {wall:.0f} s.", "",
             "| controller | successes |", "|---|---|"]
    lines += [f"| {k} | {ok[k]}/{len(seeds)} |" for k in names]
    others = [k for k in names if k not in (controller, reference)]
    found = []
    for who, against in ((controller, reference), (reference, controller)):
        fails = failures_table(rows, who, against)
        found.append(len(fails))
        lines += ["", f"Episodes `{who}` fails where `{against}` completes: {len(fails)}", ""]
        if fails:
            head = ["seed", "vessels", "failure", "formation RMS [m]", "sides", *others]
            lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for s in fails:
            r = seeds[s][who]
            sides = seeds[s][controller].get("switch_sides") or "-"  # the switch's sides, whichever failed
            cells = [str(s), str(r["n_vessels"]), r["failure"], f"{r['formation_rms']:.3f}", sides,
                     *("ok" if seeds[s][k]["success"] else seeds[s][k]["failure"] for k in others)]
            lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"Exact sign test on these {found[0]} against {found[1]} episodes: p = {sign_test(*found):.2f} (two-sided)."]
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default="random", help="one case of the default suite")
    ap.add_argument("--seed", type=int, default=600, help="first training seed")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--controllers", nargs="+", default=["switched_suite_v5", "reference-tuned"],
                    help="benchmark controller names; the first is the one whose failures are listed")
    ap.add_argument("--reference", default="reference-paper", help="the law whose successes the failures are set against")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=pathlib.Path, default=None, help="also write the tables to this Markdown file")
    args = ap.parse_args(argv)
    if args.workers < 1:
        raise SystemExit(f"--workers must be >= 1, got {args.workers}")
    diag.check_training_seeds(args.seed, args.episodes)
    diag.check_out(args.out)
    if args.reference == args.controllers[0]:
        raise SystemExit(f"--reference {args.reference!r} is the controller whose failures are listed: name another")
    try:
        (case,) = suite_mod.make_suite("default", episodes=args.episodes, seed=args.seed, cases=[args.case],
                                       allow_training_seeds=True)
    except ValueError as err:
        raise SystemExit(f"--case: {err}") from None
    known = diag.known_controllers()
    names = list(dict.fromkeys([*args.controllers, args.reference]))
    bad = [k for k in names if k not in known]
    if bad:
        raise SystemExit(f"unknown controller(s) {bad}; known: {sorted(known)}")
    idle = [k for k in names if not known[k].runs(case)]
    if idle:
        raise SystemExit(f"controller(s) {idle} do not run the case {args.case!r}")
    t0 = time.perf_counter()
    rows = diag.run([case], [known[k] for k in names], args.workers)
    text = markdown(rows, names, args.controllers[0], args.reference, diag.command("success_check.py", argv),
                    time.perf_counter() - t0)
    diag.emit(text, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
