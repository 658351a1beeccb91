"""A diagnosis, not a shipped feature: would the switch win the lost-vessel case with a fallback after the loss?

Only the lost vessel's graph neighbours see a loss in their observation: the `neighbour` flag of its
slot drops to 0 (the env drops a lost vessel's edges). The fallback tried here moves a vessel on the
switch's clean side whose summed neighbour flags fall below their highest value so far to the paper's
law for the rest of the episode (the lost vessel's own flags drop too; it no longer acts, so that is moot). It runs the lost-vessel case on training seeds for `switched_suite` with
and without that fallback and for the paper's law, and prints each one's formation RMS over the
benchmark's window (t > 20 s) and over 20-100 s (before the loss at 100 s) and after 100 s.

    python training/lost_vessel_fallback.py --seed 600 --episodes 8

The finding (baselines/models/README.md, the switch's section): the fallback changes nothing that
matters, and the gap to the paper's law is before the loss.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np
from tqdm import tqdm

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "baselines"))
sys.path.insert(0, str(HERE))

import benchmark as bench  # noqa: E402
import suite as suite_mod  # noqa: E402
from paper_override import PaperOverride  # noqa: E402

from asv_envs.adapters.switched_policy import SIDES, load_switched  # noqa: E402
from asv_envs.adapters.policy_file import PolicyFileError  # noqa: E402

LOSS_TIME = suite_mod.VESSEL_LOST[0]["start"]


class LostFallback(PaperOverride):
    """`switched` with the fallback of the module docstring (the same host env and interface)."""

    def __init__(self, switched):
        super().__init__(switched, "law:after-loss")
        self.flags = self.slot_columns("neighbour")

    def reset(self):
        self.switched.reset()
        self.most = self.moved = None

    def predict(self, obs, deterministic=True):
        x = np.asarray(obs, dtype=np.float64)
        act = self.switched.predict(x)
        w = x[:, self.flags].sum(axis=1)
        self.most = w if self.most is None else np.maximum(self.most, w)
        dropped = w < self.most - 1e-9
        self.moved = dropped if self.moved is None else self.moved | dropped
        return self.with_paper(x, act, self.moved & (self.switched.choice == SIDES.index("clean")))


def phase_rms(traj) -> tuple[float, float]:
    """RMS formation error [m] over 20 s < t <= LOSS_TIME and over t > LOSS_TIME (a lost vessel left out)."""
    t, err = traj["t"], traj["formation_error"]
    before = (t > 20.0 + 1e-9) & (t <= LOSS_TIME + 1e-9)
    return (float(np.sqrt(np.nanmean(err[before] ** 2))), float(np.sqrt(np.nanmean(err[t > LOSS_TIME + 1e-9] ** 2))))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=600, help="first training seed (default 600, the switch fit's)")
    ap.add_argument("--episodes", type=int, default=8, help="episodes (seeds seed .. seed + episodes - 1)")
    ap.add_argument("--spec", default=str(bench.MODELS_DIR / "switched_suite.switch.json"), help="the switch's spec file")
    args = ap.parse_args(argv)
    if args.seed < 0 or args.episodes < 1:
        raise SystemExit(f"--seed must be >= 0 and --episodes >= 1, got {args.seed} and {args.episodes}")
    if args.seed + args.episodes > suite_mod.TRAINING_SEED_LIMIT:
        raise SystemExit(f"training seeds only: --seed + --episodes must be <= {suite_mod.TRAINING_SEED_LIMIT}")
    case = suite_mod.make_suite("default", episodes=args.episodes, seed=args.seed, cases=["vessel-lost"],
                                allow_training_seeds=True)[0]
    try:
        switched = load_switched(args.spec)
    except PolicyFileError as err:
        raise SystemExit(f"--spec: {err}")
    iface = bench._policy_interface(switched)
    runs = {"switched": (switched, "switched"), "switched + fallback": (LostFallback(switched), "fallback"),
            "paper's law": (None, None)}
    paper = next(c for c in bench.builtin_controllers() if c.name == "reference-paper")
    results = {}
    with tqdm(total=len(runs) * len(case.seeds), desc="episodes") as bar:
        for name, (pol, key) in runs.items():
            ctrl = paper
            if pol is not None:  # the benchmark's policy cache holds the object this controller's path names
                ctrl = bench.Controller(name, "policy", iface, path=f"<lost_vessel_fallback:{key}>")
                bench._POLICY_CACHE[ctrl.path] = pol
            rows = []
            for s in case.seeds:
                out = bench.run_episode(case, s, ctrl, record=True)
                rows.append((out["metrics"]["formation_rms"], *phase_rms(out["traj"])))
                bar.update()
            results[name] = np.array(rows)
    bench._POLICY_CACHE.clear()
    print(f"vessel-lost, training seeds {case.seeds[0]}-{case.seeds[-1]}: formation RMS [m], mean over episodes")
    print(f"| controller | t > 20 s | 20-{LOSS_TIME:g} s | after {LOSS_TIME:g} s | largest difference from switched "
          "in an episode, t > 20 s |")
    print("|---|---|---|---|---|")
    for name, r in results.items():
        d = np.abs(r[:, 0] - results["switched"][:, 0]).max()
        print(f"| {name} | {r[:, 0].mean():.4f} | {r[:, 1].mean():.4f} | {r[:, 2].mean():.4f} | {d:.1e} |")


if __name__ == "__main__":
    main()
