"""Compare today's reproduction with the first release's golden trajectories (to 1e-9).

    python scripts/check_golden.py [--golden ../shared/golden]

Runs `simulate` for peng2020 and peng2020 with limits 2, 2, 1.5 and compares every
array present in both the golden file and today's trajectory. Exit 0 when all match.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

from asv_envs.tools.reproduce import simulate

CASES = {"peng2020_2710a36.npz": None, "peng2020-saturated_2710a36.npz": (2.0, 2.0, 1.5)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--golden", default=str(pathlib.Path(__file__).resolve().parents[2] / "shared" / "golden"))
    p.add_argument("--tol", type=float, default=1e-9)
    args = p.parse_args(argv)
    ok = True
    for name, limits in CASES.items():
        gold = np.load(pathlib.Path(args.golden) / name)
        traj, _, _ = simulate("peng2020", actuator_limits=limits, progress=False)
        worst = 0.0
        for k in gold.files:
            if k not in traj:
                continue
            a, b = np.asarray(traj[k]), gold[k]
            if a.shape != b.shape:
                print(f"{name}: {k} shape {a.shape} != golden {b.shape}")
                ok = False
                continue
            if a.dtype.kind in "fc":
                d = float(np.max(np.abs(a - b))) if a.size else 0.0
                worst = max(worst, d)
                if not d <= args.tol:
                    print(f"{name}: {k} differs by {d:.3e}")
                    ok = False
            elif not np.array_equal(a, b):
                print(f"{name}: {k} differs")
                ok = False
        print(f"{name}: max abs difference {worst:.3e}")
    print("golden: OK" if ok else "golden: MISMATCH")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
