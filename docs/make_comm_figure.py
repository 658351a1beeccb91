"""Figure of the communication model at work: packet ages and formation error, perfect vs lossy links.

    python docs/make_comm_figure.py        # writes docs/img/comm_loss.png

The reference law (the residual env with a zero action) on peng2020-saturated, once with the paper's
perfect exchange and once with links at 10 Hz, 0.2 s delay and 30 % bursty loss (bursts of 4), plus a
link outage of the edge 0-2 from 60 s to 80 s.
"""

from __future__ import annotations

import pathlib

import gymnasium as gym
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import asv_envs  # noqa: F401

OUT = pathlib.Path(__file__).resolve().parent / "img" / "comm_loss.png"
COMM = {"period": 0.1, "delay": 0.2, "loss": 0.3, "burst": 4.0}
FAULTS = [{"kind": "link_down", "edge": [0, 2], "start": 60.0, "end": 80.0}]
DURATION = 120.0


def run(**kw):
    env = gym.make("ASVFormationResidual-v0", scenario="peng2020-saturated", disable_env_checker=True,
                   scenario_overrides={"duration": DURATION}, **kw)
    obs, info = env.reset(seed=0)
    t, err, age = [info["t"]], [info["formation_error"].max()], [info.get("link_age", np.zeros((5, 6)))]
    done = False
    while not done:
        obs, r, term, trunc, info = env.step(np.zeros(env.action_space.shape, np.float32))
        done = term or trunc
        t.append(info["t"])
        err.append(info["formation_error"].max())
        age.append(info.get("link_age", np.zeros((5, 6))))
    return np.array(t), np.array(err), np.array(age), info


def main():
    t0, e0, _, _ = run()
    t1, e1, a1, info = run(comm=COMM, faults=FAULTS)
    fig = Figure(figsize=(9, 5.5), dpi=110)
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(t1, a1[:, 0, 2], lw=0.8, label="vessel 0 holds from vessel 2 (outage 60-80 s)")
    ax1.plot(t1, a1[:, 0, 1], lw=0.8, label="vessel 0 holds from vessel 1")
    ax1.plot(t1, a1[:, 0, 5], lw=0.8, label="vessel 0 holds theta from the leader")
    ax1.set_ylabel("age of the held packet [s]")
    ax1.set_yscale("log")
    ax1.legend(fontsize=8, loc="upper left")
    ax1.set_title(f"links at 10 Hz, 0.2 s delay, 30 % loss in bursts of 4 (delivered {info['delivered_ratio']:.0%})",
                  fontsize=10)
    ax2.plot(t0, e0, lw=0.9, label="perfect exchange (the paper)")
    ax2.plot(t1, e1, lw=0.9, label="lossy, delayed links + outage")
    ax2.set_ylabel("max formation error [m]")
    ax2.set_xlabel("t [s]")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT)
    print(f"wrote {OUT}; max error after 20 s: perfect {e0[t0 > 20].max():.3f} m, lossy {e1[t1 > 20].max():.3f} m")


if __name__ == "__main__":
    main()
