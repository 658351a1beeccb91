"""training/guard_factors.py: the geometric means and percentiles by side and clearance band, by hand."""

import math
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "training"))

import guard_factors as mod  # noqa: E402


def test_table_groups_by_side_then_band_with_geometric_means():
    rec = np.array([  # clearance, side, omega, K1, K2
        [0.7, 3, 1.0, 0.5, 2.0], [0.75, 3, 4.0, 2.0, 0.5],  # mid, 0.6-0.8: geometric means 2, 1, 1
        [-0.1, 3, 1.0, 1.0, 1.0],  # inside an obstacle: the first band
        [math.inf, -1, 2.0, 2.0, 2.0],  # the gate, none in range: the last band
    ])
    rows = mod.table(rec)
    assert rows[0].startswith("| gate | 3-inf | 1 | 2.000 / 2.000 / 2.000 |")
    assert rows[1].startswith("| mid | 0-0.6 | 1 | 1.000 / 1.000 / 1.000 |")
    # 10th percentiles (numpy's linear) of K1 (0.5, 2) and K2 (2, 0.5): 0.5 + 0.1 x 1.5 = 0.65
    assert rows[2] == "| mid | 0.6-0.8 | 2 | 2.000 / 1.000 / 1.000 | 0.650 / 0.650 |"
    assert len(rows) == 3


def test_only_training_seeds_and_at_least_one_episode_before_any_episode_runs():
    import pytest

    for argv, match in ((["--seed", "995"], "training seeds only"), (["--seed", "-1"], "training seeds only"),
                        (["--episodes", "0"], "--episodes must be >= 1")):
        with pytest.raises(SystemExit, match=match):
            mod.main(argv)
