"""The gain factors `switched_suite_v5` asks for, by the obstacle clearance its vessels observe, on training seeds.

What motivated the floor guard (`baselines/results/guard/PREREGISTRATION_floor.md`): the factors on the host's
base gains (the tuned law: factor 1) that each side of the switch chooses, as geometric means over the
vessel-steps whose nearest observed obstacle clearance (`nearest_clearance`, inf with none in range) falls in
each band (the last: 3 m or more, or none in range), and the 10th percentiles of K1 and K2. They are the factors
the switch asks for, before the host env's gain filter:

    python training/guard_factors.py --out baselines/results/guard/factors_rough.md
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "baselines"))
sys.path.insert(0, str(HERE))

import benchmark as bench  # noqa: E402
import diagnosis as diag  # noqa: E402
import suite as suite_mod  # noqa: E402
from guard_check import BASE  # noqa: E402
from asv_envs.adapters.switched_policy import SIDES, nearest_clearance  # noqa: E402
from asv_envs.sim.fleet_sim import gain_factors  # noqa: E402

BANDS = (-np.inf, 0.6, 0.8, 1.0, 1.5, 3.0, np.inf)  # [m] of observed clearance (below 0: inside); the last takes none


def episode_factors(case, seed: int, ctrl) -> np.ndarray:
    """(vessel-steps, 5): observed clearance [m], side code (-1 at the gate), and the host factors omega, K1, K2
    of the switch's actions over one episode of `case` (the benchmark's episode, observed at every step)."""
    out = []

    def observe(x, a, pol):
        f = gain_factors(np.clip(a, -1.0, 1.0), pol.gain_range)
        out.append(np.column_stack([nearest_clearance(x, *pol._obstacle_cols), pol.choice, f]))

    bench.run_episode(case, seed, ctrl, observe=observe)
    return np.concatenate(out)


def table(rec: np.ndarray) -> list:
    """Markdown rows: side, clearance band, vessel-steps, geometric-mean factors, 10th percentiles of K1 and K2."""
    rows = []
    for code in sorted(set(rec[:, 1].astype(int))):
        for lo, hi in zip(BANDS[:-1], BANDS[1:]):
            m = (rec[:, 1] == code) & (rec[:, 0] >= lo) & ((rec[:, 0] < hi) | (hi == np.inf))  # inf: none in range
            if m.any():
                g = np.exp(np.log(rec[m, 2:]).mean(axis=0))
                p10 = np.percentile(rec[m, 3:], 10, axis=0)
                rows.append(f"| {SIDES[code] if code >= 0 else 'gate'} | {max(lo, 0.0):g}-{hi:g} | {int(m.sum())} | "
                            + " / ".join(f"{v:.3f}" for v in g) + " | " + " / ".join(f"{v:.3f}" for v in p10) + " |")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default="waves-rough")
    ap.add_argument("--seed", type=int, default=600)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--out", type=pathlib.Path, default=None, help="also write the table to this Markdown file")
    args = ap.parse_args(argv)
    diag.check_out(args.out)
    diag.check_training_seeds(args.seed, args.episodes)
    t0 = time.perf_counter()
    case = suite_mod.make_suite("default", episodes=args.episodes, seed=args.seed, cases=[args.case],
                                allow_training_seeds=True)[0]
    ctrl = diag.known_controllers()[BASE]
    rec = np.concatenate([episode_factors(case, s, ctrl) for s in case.seeds])
    text = "\n".join([f"# The factors `{BASE}` asks for by observed obstacle clearance: {args.case}, seeds "
                      f"{args.seed}-{args.seed + args.episodes - 1}", "",
                      f"Command: `{diag.command('guard_factors.py', argv)}`; {time.perf_counter() - t0:.0f} s. Factors on "
                      "the host's base gains (the tuned law: 1).", "",
                      "| side | clearance [m] | vessel-steps | geometric mean omega / K1 / K2 | 10th pct K1 / K2 |",
                      "|---|---|---|---|---|", *table(rec)]) + "\n"
    diag.emit(text, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
