"""Regenerate the README's figures from committed code.

    python docs/make_figures.py

Writes docs/img/frame.png (a rendered env frame at t = 150 s of the paper's
scenario under the reference law) and the reproduction figures of
`asv-envs reproduce peng2020` (nominal and saturated) into docs/img/peng2020*/.
"""

import pathlib

import gymnasium as gym
import numpy as np
from matplotlib.image import imsave

import asv_envs  # noqa: F401  (registers the envs)
from asv_envs.tools.reproduce import reproduce

OUT = pathlib.Path(__file__).parent / "img"


def frame():
    env = gym.make("ASVFormationResidual-v0", render_mode="rgb_array", dt=0.5)
    env.reset(seed=0)
    for _ in range(300):  # 150 s: the fleet squeezes between the two obstacles
        env.step(np.zeros(env.action_space.shape))
    imsave(OUT / "frame.png", env.render())
    env.close()


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    frame()
    reproduce(OUT / "peng2020", progress=False, overwrite=True)
    reproduce(OUT / "peng2020-saturated", actuator_limits=(2.0, 2.0, 1.5), progress=False, overwrite=True)
    for p in OUT.rglob("trajectory.npz"):
        p.unlink()  # keep the repository small; the figures and metrics stay
    print("wrote", sorted(str(p.relative_to(OUT.parent)) for p in OUT.rglob("*.png")))
