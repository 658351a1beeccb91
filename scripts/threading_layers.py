"""numba threading layers inside an actual SB3 training run: env-step and update throughput per layer.

    python scripts/threading_layers.py                      # workqueue, omp, omp+restore, tbb (if installed)
    python scripts/threading_layers.py --layers workqueue tbb --timesteps 655360

Each layer runs in its own process (a threading layer is fixed at the first parallel
launch): PPO on `FleetVecEnv` (256 fleets x 5 vessels, pure RL, peng2020-saturated,
MLP 64-64, n_steps 64, batch 4096, 2 epochs), torch with 2 threads. Reported per layer:
vessel-steps/s of the env step (time inside `step_wait`), seconds per PPO update (the
torch side) and the training's total vessel-steps/s. "omp+restore" is the OpenMP layer
with `torch.set_num_threads` called again after every env step (OpenMP launches from
numba change the process-wide OpenMP thread count that torch's CPU ops also use).
`pip install tbb` provides numba's TBB layer.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

LAYERS = ("workqueue", "omp", "omp+restore", "tbb")


def _child(layer: str, timesteps: int, threads: int) -> dict:
    import numpy as np
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecEnvWrapper

    from asv_envs.vec_env import FleetVecEnv

    torch.set_num_threads(threads)
    restore = layer == "omp+restore"

    class Timed(VecEnvWrapper):
        def __init__(self, v):
            super().__init__(v)
            self.t_env, self.n_env = 0.0, 0

        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            t = time.perf_counter()
            out = self.venv.step_wait()
            self.t_env += time.perf_counter() - t
            self.n_env += self.venv.num_envs
            if restore:
                torch.set_num_threads(threads)
            return out

    class Updates(BaseCallback):
        def __init__(self):
            super().__init__()
            self.t_upd, self.n_upd, self._t = 0.0, 0, None

        def _on_rollout_start(self):
            if self._t is not None:  # time since the last rollout ended = the PPO update
                self.t_upd += time.perf_counter() - self._t
                self.n_upd += 1

        def _on_rollout_end(self):
            self._t = time.perf_counter()

        def _on_step(self):
            return True

    base = FleetVecEnv(n_fleets=256, scenario="peng2020-saturated", seed=0, parallel=True)
    base.reset()
    for _ in range(5):  # compile (or load) the parallel kernel and start the layer's threads before timing
        base.step(np.zeros((base.num_envs, 3), dtype=np.float32))
    venv = Timed(base)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=4096, n_epochs=2, device="cpu", seed=0, verbose=0,
                policy_kwargs={"net_arch": [64, 64]})
    cb = Updates()
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps, callback=cb)
    wall = time.perf_counter() - t0
    import numba

    return {"layer": layer, "numba_layer": numba.threading_layer(), "torch_threads_end": torch.get_num_threads(),
            "env_steps_per_s": venv.n_env / venv.t_env, "update_s": cb.t_upd / max(cb.n_upd, 1),
            "train_steps_per_s": model.num_timesteps / wall, "timesteps": int(model.num_timesteps),
            "wall_s": wall, "mean_obs": float(np.mean(base.sim.obs))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--layers", nargs="*", default=list(LAYERS), choices=LAYERS)
    ap.add_argument("--timesteps", type=int, default=3 * 256 * 5 * 64)
    ap.add_argument("--threads", type=int, default=2, help="torch and numba threads")
    ap.add_argument("--json", default=None)
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(_child(args.child, args.timesteps, args.threads)))
        return 0
    rows = []
    for layer in args.layers:
        env = {**os.environ, "NUMBA_THREADING_LAYER": "omp" if layer.startswith("omp") else layer,
               "NUMBA_NUM_THREADS": str(args.threads)}
        r = subprocess.run([sys.executable, __file__, "--child", layer, "--timesteps", str(args.timesteps),
                            "--threads", str(args.threads)], capture_output=True, text=True, env=env)
        if r.returncode != 0:
            print(f"{layer}: failed ({r.stderr.strip().splitlines()[-1] if r.stderr.strip() else r.returncode})")
            continue
        row = json.loads(r.stdout.strip().splitlines()[-1])
        rows.append(row)
        print(f"{layer:12s} (numba: {row['numba_layer']:9s}) env step {row['env_steps_per_s']:10,.0f} vessel-steps/s  "
              f"PPO update {row['update_s']:6.2f} s  training {row['train_steps_per_s']:9,.0f} vessel-steps/s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "load_average": os.getloadavg(), "cpus": os.cpu_count()}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
