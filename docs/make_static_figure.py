"""Figure of the static line on the noisy saturated case: the tuned law, the filter-controller, the specialists.

    python docs/make_static_figure.py        # writes docs/img/static_line.png

The benchmark's `noise` case (peng2020-saturated, pose noise 1 cm / 0.005 rad at 200 Hz), held-out episode
seed 10000, run by the benchmark's own harness (`baselines/benchmark.py: run_episode`) for the tuned law,
the filter-controller `reference-filtered` (ControlParams(observer_pose=True)) and the specialists
`baselines/models/gains_noise_filtered.zip` and `gains_noise_static.zip`, the rule-based schedule `reference-filtered-still` and
the specialist on it, `gains_noise_still.zip`. Fleet formation error RMS over vessels at each agent step,
log scale; the static-line phase (t > 210 s) shaded, with the issue's 0.01 m goal.
"""

from __future__ import annotations

import pathlib
import sys

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "baselines"))

import benchmark as bm  # noqa: E402
import suite as suite_mod  # noqa: E402
from asv_envs.config import STATIC_PHASE  # noqa: E402

OUT = ROOT / "docs" / "img" / "static_line.png"
SEED = 10000
CONTROLLERS = ("reference-tuned", "reference-filtered", "gains_noise_filtered", "gains_noise_static", "reference-filtered-still",
               "gains_noise_still")


def main():
    case = suite_mod.make_suite("default", episodes=1, seed=SEED, cases=["noise"])[0]
    ctrls = {k.name: k for k in bm.builtin_controllers() + bm.discover_policies(bm.MODELS_DIR, log=lambda *a: None)}
    fig = Figure(figsize=(9, 4.5), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for name in CONTROLLERS:
        tr = bm.run_episode(case, SEED, ctrls[name], record=True)["traj"]
        t, rms = tr["t"], np.sqrt(np.mean(tr["formation_error"] ** 2, axis=1))
        static = t > STATIC_PHASE
        ax.semilogy(t, rms, lw=0.8, label=f"{name}: static line {np.sqrt(np.mean(rms[static] ** 2)):.4f} m")
    ax.axvspan(STATIC_PHASE, t[-1], color="0.9", zorder=0)
    ax.axhline(0.01, color="k", lw=0.6, ls="--", label="0.01 m (the issue's static-line goal)")
    ax.set_xlim(20.0, t[-1])
    ax.set_ylim(1e-3, 3.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("formation error RMS over vessels [m]")
    ax.set_title(f"noisy saturated case (1 cm / 0.005 rad at 200 Hz), held-out seed {SEED}", fontsize=10)
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
