"""Figure of the law's link prediction: formation error under delayed, lossy links, with and without it.

    python docs/make_prediction_figure.py        # writes docs/img/link_prediction.png

The paper's law (the residual env with a zero action) on peng2020-saturated, episode seed 0, three ways:
the paper's perfect exchange; the benchmark's comm-loss links (10 Hz, 0.2 s delay, 30 % loss) used as
received; the same links with ControlParams(link_prediction=1.0). Top: the fleet's formation error RMS
over vessels at each agent step; bottom: vessel 4's (the far end of the tree 0-2-4) along-track lag behind
its target, the bias the delay leaves on every consensus edge and the graph adds up.
"""

from __future__ import annotations

import pathlib

import gymnasium as gym
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import asv_envs  # noqa: F401
from asv_envs.control.params import ControlParams

OUT = pathlib.Path(__file__).resolve().parent / "img" / "link_prediction.png"
COMM = {"period": 0.1, "delay": 0.2, "loss": 0.3}  # the benchmark's comm-loss case


def run(**kw):
    env = gym.make("ASVFormationResidual-v0", scenario="peng2020-saturated", disable_env_checker=True, **kw)
    env.reset(seed=0)
    t, rms, lag = [], [], []
    prev = env.unwrapped.sim.state.eta_des[0, 4, :2].copy()  # vessel 4's target at the reset
    done = False
    while not done:
        _, _, term, trunc, info = env.step(np.zeros(env.action_space.shape, np.float32))
        done = term or trunc
        e = info["eta"][4, :2] - info["eta_des"][4, :2]
        d = info["eta_des"][4, :2] - prev  # the target's motion: along track
        prev = info["eta_des"][4, :2].copy()
        tangent = d / max(np.linalg.norm(d), 1e-12)
        t.append(info["t"])
        rms.append(np.sqrt(np.mean(info["formation_error"] ** 2)))
        lag.append(-float(e @ tangent))
    return np.array(t), np.array(rms), np.array(lag)


def main():
    runs = [("perfect exchange (the paper)", {}),
            ("10 Hz, 0.2 s delay, 30 % loss: as received", {"comm": COMM}),
            ("the same links, link_prediction = 1 s", {"comm": COMM, "control_params": ControlParams(link_prediction=1.0)})]
    fig = Figure(figsize=(9, 5.5), dpi=110)
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for label, kw in runs:
        t, rms, lag = run(**kw)
        after = t > 20.0
        ax1.plot(t, rms, lw=0.8, label=f"{label}: RMS after 20 s {np.sqrt(np.mean(rms[after] ** 2)):.3f} m")
        ax2.plot(t, lag, lw=0.8, label=label)
    ax1.set_ylabel("formation error RMS [m]")
    ax1.legend(fontsize=8, loc="upper left")
    ax1.set_title("the paper's law on peng2020-saturated, episode seed 0", fontsize=10)
    ax2.set_ylabel("vessel 4 behind its target [m]")
    ax2.set_xlabel("t [s]")
    ax2.axhline(0.0, color="k", lw=0.5)
    ax2.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
