"""The obstacle-guard studies in one figure: each candidate's rough-wave clearance against its suite cost.

It reads the stage-1 reports `training/guard_check.py` wrote (`baselines/results/guard/design*.md`) and plots,
for `switched_suite_v5` and every guard candidate, the 5th-percentile obstacle clearance in rough waves (seeds
600-639) against the change of the 18-case mean formation RMS from version 5's (seeds 600-603), with both laws'
clearance and the pre-registered 1 % bound as lines. The wave-trained mid expert's stage 1
(`baselines/results/mid_waves/design.md`, the same seeds and rule) is drawn beside them when its report is there:

    python training/guard_plot.py --out baselines/results/guard/guards.png
"""

from __future__ import annotations

import argparse
import pathlib
import re
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from guard_check import BASE, RMS_TOL  # noqa: E402

GUARD_DIR = pathlib.Path(__file__).resolve().parent.parent / "baselines" / "results" / "guard"
REPORTS = {"design.md": "guard: the paper's gains", "design_host.md": "guard: the host's gains (tuned law)",
           "design_floor.md": "floor guard: own gains, none below the host's",
           "design_floor_sides.md": "floor guard on the rough and mid sides only"}
MID_REPORT = GUARD_DIR.parent / "mid_waves" / "design.md"


def read_report(text: str) -> tuple:
    """({controller: rough-wave 5th-percentile clearance [m]}, {controller: 18-case mean RMS [m]}) of one
    guard_check.py report."""
    clear = {}
    num = r"-?[\d.]+"  # (a least clearance below 0 is a collision)
    for m in re.finditer(rf"^\| waves-rough \| (\S+) \| {num} \| \d+/\d+ \| {num} / ({num}) / {num} \|$", text, re.M):
        clear[m.group(1)] = float(m.group(2))
    every = text.split("## Every case, seeds", 1)[-1]  # the 18-case table: one column per controller
    head = re.search(r"^\| case \| (.+) \|$", every, re.M)
    mean = re.search(r"^\| mean over cases \| (.+) \|$", every, re.M)
    if not clear or head is None or mean is None:
        raise ValueError("not a guard_check.py report: no rough-wave table or no 18-case mean")
    names = [x.strip() for x in head.group(1).split("|")]
    return clear, dict(zip(names, (float(x) for x in mean.group(1).split("|"))))


def points(clear: dict, mean: dict) -> list:
    """[(candidate, change of the 18-case mean from the base's [%], rough-wave 5th-percentile clearance [m])]."""
    return [(k, 100.0 * (mean[k] / mean[BASE] - 1.0), clear[k]) for k in mean if k != BASE]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", type=pathlib.Path, default=GUARD_DIR, help="where the design*.md reports are")
    ap.add_argument("--mid", type=pathlib.Path, default=None,
                    help="the mid expert's stage-1 report (default: baselines/results/mid_waves/design.md, drawn "
                         "when it is there)")
    ap.add_argument("--out", type=pathlib.Path, required=True, help="the figure to write (.png)")
    args = ap.parse_args(argv)
    if args.out.is_dir() or not args.out.parent.is_dir():
        raise SystemExit(f"--out {args.out}: a directory, or its directory does not exist")
    if args.mid is not None and not args.mid.is_file():
        raise SystemExit(f"--mid {args.mid}: no such report")
    mid = args.mid or (MID_REPORT if MID_REPORT.is_file() else None)
    found = {f: args.dir / f for f in REPORTS if (args.dir / f).is_file()}
    if not found:
        raise SystemExit(f"--dir {args.dir}: none of {list(REPORTS)}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    laws = {}
    for i, (f, path) in enumerate(found.items()):
        clear, mean = read_report(path.read_text())
        laws.update({k: v for k, v in clear.items() if k.startswith("reference-")})
        pts = points(clear, mean)
        ax.plot([x for _, x, _ in pts], [y for *_, y in pts], "o-", color=f"C{i}", label=REPORTS[f])
        for k, xi, yi in pts:
            ax.annotate(re.search(r"guard(\w+?)(?:_|$)", k).group(1).replace("p", ".") + " m", (xi, yi),
                        textcoords="offset points", xytext=(6, -12 + 10 * i), fontsize=8, color=f"C{i}")
        base = clear[BASE]
    if mid is not None:
        for k, xi, yi in points(*read_report(mid.read_text())):
            ax.plot([xi], [yi], "D", color="C5", markersize=8, label=f"{BASE}, mid expert trained in waves ({k[len(BASE) + 5:]})")
    ax.plot([0.0], [base], "k*", markersize=12, label=f"{BASE} (no guard)")
    for j, (k, v) in enumerate(sorted(laws.items())):
        ax.axhline(v, color="0.5", ls=("--", ":")[j % 2], lw=1, label=f"{k} clearance")
    ax.axvline(100 * RMS_TOL, color="k", ls="-.", lw=1, label=f"rule: suite mean at most +{100 * RMS_TOL:g} %")
    ax.set_xlabel("18-case mean formation RMS against version 5 [%] (seeds 600-603)")
    ax.set_ylabel("rough waves: 5th-percentile clearance [m]\n(seeds 600-639)")
    ax.set_title("Obstacle guards and a mid expert: stage 1 on training seeds")
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
