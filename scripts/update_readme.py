"""Regenerate the README's generated tables from the code (observation layout, reward terms, env keywords)
and the committed benchmark results (baselines/results/results.md).

    python scripts/update_readme.py          # rewrite README.md in place
    python scripts/update_readme.py --check  # exit 1 if README.md is out of date (tests/test_docs.py does this)

Each table sits between `<!-- generated:NAME -->` and `<!-- end:NAME -->` markers.
"""

from __future__ import annotations

import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def tables() -> dict:
    from asv_envs.config import kwargs_table
    from asv_envs.task.observation import observation_table
    from asv_envs.task.reward import reward_table

    return {"observation": observation_table(), "reward": reward_table(), "kwargs": kwargs_table(),
            "benchmark": benchmark_table(), "dead_reckoning": dead_reckoning_table(), "bound": bound_table()}


RESULTS = ROOT / "baselines" / "results" / "results.md"
SUMMARY = ROOT / "baselines" / "results" / "summary.csv"
DEAD_RECKONING_ROWS = (("reference-paper", "paper's gains"), ("reference-dead-reckoning", "paper's gains, dead reckoning"),
                       ("reference-tuned", "tuned gains"), ("reference-tuned-dead-reckoning", "tuned gains, dead reckoning"))


def dead_reckoning_table() -> str:
    """The GNSS outage with and without `ControlParams.dead_reckoning`, from the committed benchmark's summary.csv."""
    import csv

    with open(SUMMARY, newline="") as f:
        got = {r["controller"]: r for r in csv.DictReader(f) if r["case"] == "gnss-outage"}
    missing = [c for c, _ in DEAD_RECKONING_ROWS if c not in got]
    if missing:
        raise SystemExit(f"{SUMMARY} has no gnss-outage rows of {missing}")
    out = ["| law | successes | formation RMS (t > 20 s) | longest edge | closest pair |", "|---|---|---|---|---|"]
    for name, label in DEAD_RECKONING_ROWS:
        r = got[name]
        out.append(f"| {label} | {r['successes']}/{r['episodes']} | {float(r['formation_rms_mean']):.3f} m | "
                   f"{float(r['longest_edge_mean']):.2f} m | {float(r['closest_pair_mean']):.2f} m |")
    return "\n".join(out)


BOUND = ROOT / "baselines" / "results" / "margins" / "bound.md"
BOUND_ROWS = ("reference-paper", "reference-filtered-still", "reference-paper-margins", "switched_suite_v6")
BOUND_COLUMNS = (("t > 20 s", "t > 20 s"), ("45-100 s", "45-100 s (edges)"), ("130-190 s", "130-190 s (obstacles)"),
                 ("190-210 s", "190-210 s"))


def bound_table() -> str:
    """The saturated case's rows of `margins.py bound` (baselines/results/margins/bound.md), four phases."""
    rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in BOUND.read_text().splitlines()
            if line.startswith("| ")]
    head, body = rows[0], {r[1]: r for r in rows[1:] if r[0] == "saturated"}
    missing = [k for k in BOUND_ROWS if k not in body]
    if missing:
        raise SystemExit(f"{BOUND} has no saturated rows of {missing}")
    cols = [head.index(c) for c, _ in BOUND_COLUMNS]
    out = ["| saturated [m] (RMS / bound) | " + " | ".join(label for _, label in BOUND_COLUMNS) + " |",
           "|---|" + "---|" * len(cols)]
    for k in BOUND_ROWS:
        out.append(f"| `{k}` | " + " | ".join(body[k][i] for i in cols) + " |")
    return "\n".join(out)


def benchmark_table() -> str:
    """The success / formation-RMS pivot table of the committed benchmark run (baselines/results/results.md)."""
    lines = RESULTS.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("### Success and formation error RMS"))
    rows = []
    for line in lines[start + 1:]:
        if line.startswith("|"):
            rows.append(line)
        elif rows:
            break
    if not rows:
        raise SystemExit(f"{RESULTS} has no success / formation RMS table")
    return "\n".join(rows)


def render(text: str) -> str:
    for name, table in tables().items():
        pat = re.compile(rf"(<!-- generated:{name} -->\n).*?(\n<!-- end:{name} -->)", re.S)
        if not pat.search(text):
            raise SystemExit(f"README.md has no <!-- generated:{name} --> ... <!-- end:{name} --> block")
        text = pat.sub(lambda m: m.group(1) + table + m.group(2), text)
    return text


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    old = README.read_text()
    new = render(old)
    if "--check" in argv:
        if new != old:
            print("README.md tables are out of date: run python scripts/update_readme.py", file=sys.stderr)
            return 1
        return 0
    README.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
