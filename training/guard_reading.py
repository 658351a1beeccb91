"""Stage 2 of the guard pre-registrations: the reading of a candidate's test on fresh seeds.

It applies the three conditions of `baselines/results/guard/PREREGISTRATION.md`'s stage 2 (unchanged in
`PREREGISTRATION_floor.md` and `PREREGISTRATION_floor_sides.md`) to the two benchmark runs of the test, the
waves block and the suite block. The candidate is recommended over the base only if all three hold:
- in the waves block, its 5th-percentile obstacle clearance is above the base's in both wave cases;
- it has no fewer successes than the base in any case of either block;
- its suite mean against the better law (`goals.py`, the suite block) is at most 1 percentage point above the
  base's.

    python training/guard_reading.py baselines/results/guard/floor_60000/waves baselines/results/guard/floor_60000/suite \\
        switched_suite_v5 switched_suite_v5_guard1_floor_rough_mid --out baselines/results/guard/floor_60000/reading.md
"""

from __future__ import annotations

import argparse
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "baselines"))
sys.path.insert(0, str(HERE))

import diagnosis as diag  # noqa: E402
import goals  # noqa: E402
from guard_check import WAVES  # noqa: E402
MEAN_TOL = 0.01  # the suite mean's change may be at most 1 percentage point above the base's


def successes(res: dict) -> dict:
    """{case: successes} of a `goals.compare` result (the cases the controller ran)."""
    return {r["case"]: r["ok"] for r in res["rows"] if r["ran"]}


def read(waves: pathlib.Path, suite: pathlib.Path, base: str, cand: str) -> tuple:
    """(recommended, [(condition, holds, the figures)]) of the three pre-registered conditions."""
    wb, wc = (goals.evaluate(waves, k, clearances=True) for k in (base, cand))
    sb, sc = (goals.evaluate(suite, k) for k in (base, cand))
    p5 = {k: {case: got[k][1] for case, got in res["clearance"]} for k, res in ((base, wb), (cand, wc))}
    missing = [c for c in WAVES if c not in p5[base] or c not in p5[cand]]
    if missing:
        raise SystemExit(f"{waves}: no clearance of both controllers in {missing}")
    clear_ok = all(p5[cand][c] > p5[base][c] for c in WAVES)
    fewer = []
    for block, of_base, of_cand in (("waves", successes(wb), successes(wc)), ("suite", successes(sb), successes(sc))):
        unrun = sorted(set(of_base) - set(of_cand))
        if unrun:
            raise SystemExit(f"{block} block: {cand} did not run {unrun}, which {base} ran")
        fewer += [f"{block} {c} ({of_cand[c]} against {of_base[c]})" for c in of_base if of_cand[c] < of_base[c]]
    mb, mc = sb["mean_change"], sc["mean_change"]
    mean_ok = mc <= mb + MEAN_TOL  # (a NaN fails)
    rows = [("5th-percentile clearance above the base's in both wave cases", clear_ok,
             "; ".join(f"{c}: {p5[cand][c]:.3f} against {p5[base][c]:.3f} m" for c in WAVES)),
            ("no fewer successes in any case of either block", not fewer, "; ".join(fewer) or "none fewer"),
            (f"suite mean against the better law at most {100 * MEAN_TOL:g} point above the base's", mean_ok,
             f"{100 * mc:+.1f} % against {100 * mb:+.1f} %")]
    return all(ok for _, ok, _ in rows), rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("waves", type=pathlib.Path, help="the waves block's benchmark run")
    ap.add_argument("suite", type=pathlib.Path, help="the suite block's benchmark run")
    ap.add_argument("base")
    ap.add_argument("candidate")
    ap.add_argument("--out", type=pathlib.Path, default=None, help="also write the reading to this Markdown file")
    args = ap.parse_args(argv)
    diag.check_out(args.out)
    ok, rows = read(args.waves, args.suite, args.base, args.candidate)
    text = "\n".join([f"# Stage 2: {args.candidate} against {args.base} on fresh seeds", "",
                      f"Command: `{diag.command('guard_reading.py', argv)}`", "",
                      "| condition | holds | figures |", "|---|---|---|",
                      *(f"| {c} | {'yes' if h else '**no**'} | {f} |" for c, h, f in rows), "",
                      f"**{'Recommended' if ok else 'Not recommended'} over {args.base}.**"]) + "\n"
    diag.emit(text, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
