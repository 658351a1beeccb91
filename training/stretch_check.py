"""A diagnosis, not a shipped feature: would the switch gain from the paper's law during the connectivity manoeuvre?

From about 30 s to 100 s of the paper's scenario the graph's edges are longer than the law's
connectivity radius R_m = 5 m and its connectivity term acts (spec, section 5). On training seeds the
lost-vessel case's gap lies there: over 60-100 s the paper's law is better than `switched_suite`'s clean
expert (`gains_currents`). The *stretch* rule tried here keeps `switched_suite` (version 3) and, at every
step after its gate, asks for the paper's law's gains (the host's gain filter smooths the change) for a
vessel on the clean side whose farthest graph neighbour, as its own observation has it, is more than
`--lower` metres away (and, optionally, less than `--upper`: the law's band (R_m, R_bar_m) is (5, 6) m).
The distance is that of the measured or received relative position of a slot whose `neighbour` flag is
set, stale packets included (a lost or an unfixed neighbour's last pose). It runs every suite case on
training seeds for the paper's and the tuned law, `switched_suite`, and the switch with the rule:

    python training/stretch_check.py --seed 600 --episodes 4 --out baselines/results/switch_fit/stretch_check.md
    python training/stretch_check.py --seed 600 --episodes 4 --windows --cases saturated vessel-lost gnss-outage
    python training/stretch_check.py --seed 600 --episodes 4 --upper 6 --windows --cases saturated vessel-lost gnss-outage

`--fix-hold S` switches the rule off for a vessel once it knows of a lost pose fix in its fleet (its own, or
relayed over the links: the sensor block's `fix_loss_age`), until S seconds after (inf: for the episode);
`--fleet-flag` makes every vessel know at once (an oracle); `--not-expanding` also switches it off while the
formation pattern grows. The rule is `asv_envs.adapters.switched_policy.StretchRule`, the one a spec's
"stretch" object builds:

    python training/stretch_check.py --seed 600 --episodes 4 --windows --cases saturated vessel-lost gnss-outage --fix-hold inf
    python training/stretch_check.py --seed 600 --episodes 4 --windows --fix-hold inf --not-expanding

The finding (baselines/models/README.md, the switch's section): the rule takes the lost vessel from +8.7 %
to +1.8 % against the better law and most of the saturated family 1.4-3 points lower, but the GNSS
outage from -1.8 % to +30.9 %; gated by a relayed lost fix +17.8 %; gated and off while the pattern grows,
no case is worse than version 3 (`switched_suite_v5`).
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time
from typing import NamedTuple

import numpy as np
from tqdm import tqdm

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "baselines"))
sys.path.insert(0, str(HERE))

import benchmark as bench  # noqa: E402
import suite as suite_mod  # noqa: E402
from paper_override import PaperOverride  # noqa: E402

from asv_envs.adapters.switched_policy import SIDES, StretchRule, load_switched  # noqa: E402

LAWS = ("reference-paper", "reference-tuned")
SPEC = bench.MODELS_DIR / "switched_suite.switch.json"
STRETCHED = "switched_suite + stretch"
WINDOWS = ((20.0, 60.0), (60.0, 80.0), (80.0, 100.0), (100.0, 210.0), (210.0, math.inf))  # [s], for --windows


class Rule(NamedTuple):
    """The stretch rule's settings: `Stretch`'s keyword arguments."""

    lower: float = 5.0
    upper: float = math.inf
    fix_hold: float | None = None
    fleet: bool = False
    not_expanding: bool = False


class Stretch(PaperOverride):
    """`switched` (without a rule of its own) with the stretch rule `StretchRule(lower, upper, fix_hold,
    not_expanding, fleet)` on top, in the same host env and interface (`fleet`: the rule's oracle)."""

    def __init__(self, switched, lower: float = 5.0, upper: float = math.inf, fix_hold: float | None = None,
                 fleet: bool = False, not_expanding: bool = False):
        super().__init__(switched, "law:stretch")
        if switched.stretch is not None:
            raise ValueError("the switch has a stretch rule of its own")
        self.rule = StretchRule(lower, upper, fix_hold, not_expanding, fleet)
        self.rule.bind(*self._slots)

    def reset(self):
        self.switched.reset()
        self.rule.reset()
        self.stretched = self.steps = None
        self.n_steps = 0

    def predict(self, obs, deterministic=True):
        x = np.asarray(obs, dtype=np.float64)
        act = self.switched.predict(x)
        self.stretched = self.rule.step(x, self.switched.choice == SIDES.index("clean"), self.switched.dt)
        self.steps = self.stretched.astype(np.int64) if self.steps is None else self.steps + self.stretched
        self.n_steps += 1
        return self.with_paper(x, act, self.stretched)


def _controllers(rule) -> dict:
    """The two laws, `switched_suite` and the switch with the stretch rule `rule` (a `Rule`)."""
    out = {c.name: c for c in bench.builtin_controllers() if c.name in LAWS}
    sw = load_switched(SPEC)
    iface = bench._policy_interface(sw)
    for name, pol in (("switched_suite", sw), (STRETCHED, Stretch(load_switched(SPEC), **rule._asdict()))):
        out[name] = bench.Controller(name, "policy", iface, path=f"<stretch_check:{name}:{rule}>")
        bench._POLICY_CACHE[out[name].path] = pol  # the benchmark's policy cache holds the object the path names
    return out


_CTRLS = {}  # per process: the `Rule` -> the controllers


def window_rms(t, err) -> list:
    """RMS formation error [m] over each of `WINDOWS` (a < t <= b; NaN where the episode has no step: a window's
    mean over episodes in `window_table` covers the episodes still running then)."""
    out = []
    for a, b in WINDOWS:
        m = (t > a + 1e-9) & (t <= b + 1e-9)
        out.append(float(np.sqrt(np.nanmean(err[m] ** 2))) if m.any() else math.nan)
    return out


def _task(args):
    case, seed, name, rule, windows = args
    if rule not in _CTRLS:
        _CTRLS[rule] = _controllers(rule)
    ctrl = _CTRLS[rule][name]
    res = bench.run_episode(case, seed, ctrl, record=windows)
    out = res["metrics"]
    if windows:
        out["windows"] = window_rms(res["traj"]["t"], res["traj"]["formation_error"])
    pol = bench._POLICY_CACHE[ctrl.path] if ctrl.kind == "policy" else None
    if isinstance(pol, Stretch):
        out["stretch_share"] = float(np.mean(pol.steps)) / pol.n_steps
    return out


def table(rows, cases, names) -> str:
    """Markdown: per case each controller's mean RMS and the switches' change against the better law."""
    rms = {}
    for m in rows:
        rms.setdefault((m["case"], m["controller"]), []).append(m["formation_rms"])
    mean = {k: float(np.mean(v)) for k, v in rms.items()}
    switches = [n for n in names if n not in LAWS]
    head = ["case", *names, *(f"{s} vs better law" for s in switches)]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    change = {s: [] for s in switches}
    for c in cases:
        best = min(mean[(c, k)] for k in LAWS)
        cells = [c, *(f"{mean[(c, k)]:.4f}" for k in names)]
        for s in switches:
            change[s].append(mean[(c, s)] / best - 1.0)
            cells.append(f"{100 * change[s][-1]:+.1f} %")
        out.append("| " + " | ".join(cells) + " |")
    share = [m["stretch_share"] for m in rows if "stretch_share" in m]
    if share:
        out.append(f"\nWith the rule a vessel took the paper's law in {100 * np.mean(share):.1f} % of the agent steps "
                   "(mean over episodes and vessels).")
    for s in switches:
        d = np.array(change[s])
        out.append(f"\n{s}: mean change over cases {100 * d.mean():+.1f} % (worst {100 * d.max():+.1f} %, "
                   f"{int((d > 0.05).sum())} cases more than 5 % worse)")
    return "\n".join(out)


def window_table(rows, cases, names) -> str:
    """Markdown: per case and controller the mean over episodes of each window's RMS."""
    heads = [f"{a:g}-{b:g} s" if math.isfinite(b) else f"> {a:g} s" for a, b in WINDOWS]
    out = ["Formation RMS by window [m], mean over episodes:\n", "| case | controller | " + " | ".join(heads) + " |",
           "|---|---|" + "---|" * len(heads)]
    for c in cases:
        for k in names:
            w = np.array([m["windows"] for m in rows if m["case"] == c and m["controller"] == k])
            means = [np.nanmean(col) if not np.isnan(col).all() else np.nan for col in w.T]  # NaN: after a termination
            cells = ["-" if np.isnan(v) else f"{v:.3f}" for v in means]
            out.append(f"| {c} | {k} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=600, help="first training seed (default 600, the switch fit's)")
    ap.add_argument("--episodes", type=int, default=4, help="episodes per case (seeds seed .. seed + episodes - 1)")
    ap.add_argument("--lower", type=float, default=5.0, help="stretched beyond this neighbour distance [m] (R_m)")
    ap.add_argument("--upper", type=float, default=math.inf, help="and below this one [m] (default: no bound)")
    ap.add_argument("--fix-hold", type=float, default=None, help="the rule is off for a vessel once it knows of a "
                    "lost pose fix in its fleet (its own, or relayed over the links: the sensor block's fix_loss_age) "
                    "until this many seconds after that fix was lost (inf: for the rest of the episode; default: no such gate)")
    ap.add_argument("--fleet-flag", action="store_true", help="with --fix-hold: every vessel knows at once of any "
                    "vessel's lost fix (an oracle, not an observation: a relay that reaches every vessel at once)")
    ap.add_argument("--not-expanding", action="store_true", help="the rule is off while the formation pattern "
                    "grows (the longest desired offset to a graph neighbour lengthens)")
    ap.add_argument("--cases", nargs="*", default=None, help="only these cases (default: every suite case)")
    ap.add_argument("--windows", action="store_true", help="also each controller's RMS over the windows of the "
                    "paper's scenario (WINDOWS)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=None, help="also write the table to this Markdown file")
    args = ap.parse_args(argv)
    if args.seed < 0 or args.episodes < 1 or args.workers < 1:
        raise SystemExit(f"--seed must be >= 0, --episodes and --workers >= 1, got {args.seed}, {args.episodes}, "
                         f"{args.workers}")
    if args.seed + args.episodes > suite_mod.TRAINING_SEED_LIMIT:
        raise SystemExit(f"training seeds only: --seed + --episodes must be <= {suite_mod.TRAINING_SEED_LIMIT}")
    if args.fix_hold is not None and not args.fix_hold >= 0.0:
        raise SystemExit(f"--fix-hold must be >= 0 seconds, got {args.fix_hold}")
    if args.fleet_flag and args.fix_hold is None:
        raise SystemExit("--fleet-flag needs --fix-hold")
    if not (0.0 < args.lower < args.upper):
        raise SystemExit(f"need 0 < --lower < --upper, got {args.lower} and {args.upper}")
    try:
        cases = suite_mod.make_suite("default", episodes=args.episodes, seed=args.seed, cases=args.cases,
                                     allow_training_seeds=True)
    except ValueError as err:
        raise SystemExit(f"--cases: {err}")
    names = [*LAWS, "switched_suite", STRETCHED]
    rule = Rule(args.lower, args.upper, args.fix_hold, args.fleet_flag, args.not_expanding)
    tasks = [(c, s, k, rule, args.windows) for c in cases for s in c.seeds for k in names]
    t0 = time.time()
    rows = []
    with tqdm(total=len(tasks), desc="episodes") as bar:
        if args.workers == 1:
            for t in tasks:
                rows.append(_task(t))
                bar.update()
        else:
            import multiprocessing as mp

            with mp.get_context("spawn").Pool(args.workers) as pool:
                for r in pool.imap_unordered(_task, tasks, chunksize=1):
                    rows.append(r)
                    bar.update()
    bound = f" and below {args.upper:g} m" if math.isfinite(args.upper) else ""
    if args.fix_hold is not None:
        bound += (", off from a lost fix it knows of (its own, or relayed over the links) until "
                  + ("the episode ends" if math.isinf(args.fix_hold) else f"{args.fix_hold:g} s after it")
                  + (" (an oracle: every vessel at once)" if args.fleet_flag else ""))
    if args.not_expanding:
        bound += ", and not while the formation pattern grows"
    cmd = "python training/stretch_check.py " + " ".join(sys.argv[1:] if argv is None else argv)
    doc = (f"# The stretch rule on training seeds\n\nCommand: `{cmd}`; seeds {args.seed}-{args.seed + args.episodes - 1}, "
           f"{len(rows)} episodes, {time.time() - t0:.0f} s. `{STRETCHED}`: the paper's law for a clean-side vessel "
           f"whose farthest graph neighbour is beyond {args.lower:g} m{bound}. Formation RMS after 20 s [m], mean over "
           f"episodes.\n\n{table(rows, [c.name for c in cases], names)}\n")
    if args.windows:
        doc += "\n" + window_table(rows, [c.name for c in cases], names) + "\n"
    print(doc)
    if args.out:
        pathlib.Path(args.out).write_text(doc)


if __name__ == "__main__":
    main()
