"""Residual PPO on peng2020-saturated with sensor noise (0.01 m, 0.005 rad): a preset of train.py.

    python training/train_residual.py --total-timesteps 20000      # smoke run, seconds
    python training/train_residual.py --out baselines/models/my_policy.zip --seed 1

The preset is the shipped policy's recipe (residual_scale 1.0, no effort term in
the training reward); baselines/models/README.md has the full command.

Every flag of training/train.py is accepted and overrides the preset.
"""

import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from train import main  # noqa: E402

PRESET = {
    "algo": "ppo",
    "residual": True,
    "scenario": "peng2020-saturated",
    "sensor_noise": [0.01, 0.005],
    "residual_scale": 1.0,
    "reward_weights": {"effort": 0.0},
    "out": "runs/residual_ppo_peng2020-saturated_noise.zip",
}

if __name__ == "__main__":
    sys.exit(main(preset=PRESET, description=__doc__.split("\n\n")[0], script="training/train_residual.py",
                  own_process=True))
