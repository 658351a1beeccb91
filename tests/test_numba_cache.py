"""The parallel kernel loaded from numba's on-disk cache, in states a user's cache really reaches.

numba caches `step_parallel` (not itself parallel) with the thread-pool start of the parallel
kernels it calls only when those were compiled in the same process. Compiled against a cached
parallel callee (a new observation layout or reward bundle, a cache written by two processes), the
entry lacks it, and a later process that loads it segfaulted at its first parallel launch.
Each stage runs in its own process over a private cache directory (about 40 s: one cold compile).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

STEP = """
import numpy as np
from asv_envs.scenarios import make_scenario
from asv_envs.sim.fleet_sim import FleetSim
sim = FleetSim([make_scenario("peng2020")] * 4, parallel=True)
rng = np.random.default_rng(0)
sim.reset(rng)
obs, reward, *_ = sim.step(np.zeros((4, sim.N, sim.act_dim)), rng)
assert np.isfinite(obs).all() and np.isfinite(reward).all()
print("stepped")
"""


def _run(cache: Path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    return subprocess.run([sys.executable, "-c", STEP], env=env, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_parallel_step_recompiled_against_a_cached_parallel_callee_loads_and_runs(tmp_path):
    cold = _run(tmp_path)  # compiles and caches every kernel
    assert cold.returncode == 0, cold.stderr
    wrappers = [p for p in tmp_path.rglob("step.step_parallel-*")]
    assert wrappers, "the parallel kernel was not cached where expected"
    for p in wrappers:  # the wrapper alone recompiles next time, against the cached _step_parallel_perfect
        p.unlink()
    rebuilt = _run(tmp_path)
    assert rebuilt.returncode == 0, rebuilt.stderr
    assert any(p.name.startswith("step.step_parallel-") for p in tmp_path.rglob("step.*"))
    loaded = _run(tmp_path)  # loads that entry: crashed with SIGSEGV (returncode -11) before the fix
    assert loaded.returncode == 0, f"returncode {loaded.returncode}\n{loaded.stderr[-2000:]}"
    assert loaded.stdout.strip() == "stepped"
