"""`asv-envs bench`: throughput of the physics, the environments and the reproduction.

    asv-envs bench                 # Markdown table of every figure against its target
    asv-envs bench --quick         # shorter measurements (a smoke run, figures are noisier)
    asv-envs bench --peers         # also VMAS navigation and MPE2 simple_spread, same process
    asv-envs bench --json          # the same figures as JSON
    asv-envs bench --compare 2710a36   # also run another commit's own `bench --json`, side by side

Method. Every figure is measured after a warm-up (so numba compilation, or loading the
compiled kernels from numba's cache, is excluded) as `reps` repetitions of a timed
block. The table gives the best repetition, which is the pass/fail verdict, and the
median: the machine is shared, and other processes only ever make a repetition slower,
so the best one is the closest to what the code can do and the median shows the noise.
Random actions are drawn up front (uniform in [-1, 1]) and cycled, so drawing them is not
timed; episode ends are handled (reset) inside the timed loop, as a user's loop would.

The one-time compilation is measured apart, in fresh interpreters: cold with an empty
NUMBA_CACHE_DIR (everything compiled), then warm with that cache (what every later run
pays): import, first reset and first step of each env.

Fleet size. The per-vessel cost of `FleetSim.step` is measured at N = 5, 16, 64 and 128
vessels (random scenarios, `make_scenario("random", seed=0, n_vessels=N)` copied into
B = 1280 / N fleets, so every figure steps about 1,280 vessels), serial kernel, pure RL and
residual; the target is that N = 128 keeps at least half the per-vessel throughput of N = 5.

Comparing commits. `--compare REV` extracts the tree of commit REV (`git archive`, so the
repository's worktree list is not touched) into a temporary directory and runs that
commit's own `bench --json` there in a subprocess (`python -m asv_envs.tools.cli` for this
layout, `python -m asv_envs.cli` for the first release's), after this commit's figures, in
the same run; the two sets of rows are merged by key into one side-by-side table.

`main` returns 0 when every target is met and 1 otherwise; tests never assert times.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

N_VESSELS = 5  # the targets' fleet size (peng2020)
VEC_FLEETS = 256  # fleets of the parameter-sharing figures


# ----------------------------------------------------------------------------- timing helpers


def _repeat(block, n, reps):
    """Run block(n) reps times; block returns the elapsed seconds of n iterations. Returns per-iteration seconds."""
    return [block(n) / n for _ in range(reps)]


def _row(key, figure, per_iter, unit, scale, target, op, note=""):
    """A result row from per-iteration seconds; value = scale / per_iter (a rate) or per_iter * scale (a time)."""
    if op == ">=":  # a rate: higher is better
        vals = [scale / t for t in per_iter]
        best = max(vals)
    else:  # a time: lower is better
        vals = [t * scale for t in per_iter]
        best = min(vals)
    passed = None if target is None else (best >= target if op == ">=" else best <= target)
    return {"key": key, "figure": figure, "unit": unit, "best": best, "median": statistics.median(vals),
            "reps": len(vals), "target": target, "op": op, "pass": passed, "note": note}


def _cycle(items):
    """items[k % len(items)] without the modulo in the caller's loop."""
    n = len(items)
    return lambda k: items[k % n]


def _time_parallel_env(env, acts, q):
    """Seconds per step of a PettingZoo parallel env cycling through `acts`, resets inside the loop."""
    act = _cycle(acts)

    def block(n):
        t0 = time.perf_counter()
        for k in range(n):
            env.step(act(k))
            if not env.agents:
                env.reset()
        return time.perf_counter() - t0

    block(50)
    return _repeat(block, max(50, int(1_000 * q["scale"])), q["reps"])


# ----------------------------------------------------------------------------- this package


def _vessel_model(q):
    from ..core.dynamics import VesselModel

    m = VesselModel.cybership2()
    rng = np.random.default_rng(0)
    rows = []
    for n_vessels, key in ((N_VESSELS, None), (1_000, "rk4_batched_1000"), (10_000, "rk4_batched_10000")):
        shape = (n_vessels // N_VESSELS, N_VESSELS, 3) if n_vessels > N_VESSELS else (N_VESSELS, 3)
        eta = rng.normal(size=shape) * np.array([10.0, 10.0, 1.0])
        nu = rng.normal(size=shape) * np.array([0.5, 0.1, 0.1])
        tau = rng.uniform(-2.0, 2.0, shape)
        m.step(eta, nu, tau, 0.005)  # warm-up (compile or cache load)

        def block(n):
            t0 = time.perf_counter()
            for _ in range(n):
                m.step(eta, nu, tau, 0.005)
            return time.perf_counter() - t0

        calls = max(20, int((20_000 if n_vessels == N_VESSELS else 2_000_000 // n_vessels) * q["scale"]))
        per = _repeat(block, calls, q["reps"])
        if key is None:
            rows.append(_row("vessel_model_step", "`VesselModel.step` RK4, one fleet of 5 vessels", per, "µs/step",
                             1e6, 5.0, "<="))
        else:
            rows.append(_row(key, f"RK4 physics batched (`VesselModel.step`), {n_vessels:,} vessels", per,
                             "vessel-steps/s", n_vessels, 10e6, ">=", "single-threaded kernel"))
    return rows


def _gym_env(env_id, target, q):
    import gymnasium as gym

    import asv_envs  # noqa: F401  (registers the ids)

    env = gym.make(env_id)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    act = _cycle(list(rng.uniform(-1.0, 1.0, (512, 3 * N_VESSELS)).astype(np.float32)))
    resets = [0]

    def block(n):
        t0 = time.perf_counter()
        for k in range(n):
            _, _, term, trunc, _ = env.step(act(k))
            if term or trunc:
                env.reset()
                resets[0] += 1
        return time.perf_counter() - t0

    block(50)  # warm-up
    per = _repeat(block, max(50, int(2_000 * q["scale"])), q["reps"])
    u = env.unwrapped
    note = f"dt {u.dt:g} s = {round(u.dt / u.control_dt)} inner steps; {resets[0]} episode resets in the loops"
    env.close()
    return _row(env_id, f"`{env_id}`, 5 vessels, random actions (gym.make, wrappers included)", per, "env steps/s",
                1.0, target, ">=", note)


def _parallel_env(q):
    import asv_envs

    env = asv_envs.parallel_env()
    env.reset(seed=0)
    rng = np.random.default_rng(2)
    acts = [{a: rng.uniform(-1.0, 1.0, 3).astype(np.float32) for a in env.possible_agents} for _ in range(256)]
    per = _time_parallel_env(env, acts, q)
    return _row("parallel_env", "`asv_envs.parallel_env()` (PettingZoo), 5 agents, random actions", per,
                "env steps/s", 1.0, None, ">=", "no target; the reference for the MPE2 ratio")


def _time_fleet_sim(sim, seed, steps, q):
    """Per-step seconds of `sim.step` on random actions, resets of finished fleets inside the timed loop."""
    rng = np.random.default_rng(seed)
    sim.reset(rng)
    act = _cycle([rng.uniform(-1.0, 1.0, (VEC_FLEETS, N_VESSELS, 3)) for _ in range(8)])

    def block(n):
        t0 = time.perf_counter()
        for k in range(n):
            sim.step(act(k), rng)
            if sim.done.any():
                sim.reset(rng, fleets=np.flatnonzero(sim.done))
        return time.perf_counter() - t0

    block(3)
    return _repeat(block, max(5, int(steps * q["scale"])), q["reps"])


def _fleet_sim(residual, target, q, parallel=None):
    from ..sim.fleet_sim import FleetSim, SimSettings
    from ..task.presets import make_scenario

    sim = FleetSim([make_scenario("peng2020")] * VEC_FLEETS, SimSettings(residual=residual), parallel=parallel)
    per = _time_fleet_sim(sim, 3, 60 if residual else 120, q)
    mode = "residual" if residual else "pure RL"
    if parallel is False:
        return _row(f"fleet_sim_{'residual' if residual else 'pure'}_serial",
                    f"`FleetSim.step`, {VEC_FLEETS} fleets × 5 vessels, {mode}, `parallel=False`", per,
                    "vessel-steps/s", VEC_FLEETS * N_VESSELS, None, ">=", "no target; single-threaded kernel")
    kernel = "prange over fleets" if sim.parallel else "serial"
    return _row(f"fleet_sim_{'residual' if residual else 'pure'}",
                f"`FleetSim.step` (the vec env's inner call), {VEC_FLEETS} fleets × 5 vessels, {mode}", per,
                "vessel-steps/s", VEC_FLEETS * N_VESSELS, target, ">=", f"default: {kernel} kernel")


def _fleet_sim_links(q):
    """`FleetSim.step` through the link model and the fault table: the comm-loss case's links (10 Hz, 0.2 s
    delay, 30 % loss), a pose-fix dropout and a lost link all along, with the sensor block (what the
    default rows, on the paper's perfect exchange, never run)."""
    from ..core.comm import Comm
    from ..sim.fleet_sim import FleetSim, SimSettings
    from ..task.presets import make_scenario

    faults = ({"kind": "sensor_dropout", "vessel": 1, "start": 0.0, "end": 1e6},
              {"kind": "link_down", "edge": [0, 1], "start": 0.0, "end": 1e6})
    sc = make_scenario("peng2020", comm=Comm(period=0.1, delay=0.2, loss=0.3), faults=faults)
    per = _time_fleet_sim(FleetSim([sc] * VEC_FLEETS, SimSettings(residual=True, sensor_obs=True)), 4, 60, q)
    return _row("fleet_sim_links", f"`FleetSim.step`, {VEC_FLEETS} fleets × 5 vessels, residual, comm-loss links, "
                "a fix dropout and a link down, sensor block", per, "vessel-steps/s", VEC_FLEETS * N_VESSELS, None, ">=",
                "no target; the link model's and the fault table's cost against the residual row above")


def _vec_env(residual, target, q):
    try:
        from ..adapters.sb3_vec_env import FleetVecEnv
    except ImportError as err:  # not written yet, or stable-baselines3 missing
        return {"key": f"vec_env_{'residual' if residual else 'pure'}", "skipped": f"asv_envs.vec_env: {err}"}
    venv = FleetVecEnv(n_fleets=VEC_FLEETS, residual=residual, seed=0)
    venv.reset()
    rng = np.random.default_rng(4)
    act = _cycle([rng.uniform(-1.0, 1.0, (venv.num_envs, 3)).astype(np.float32) for _ in range(8)])

    def block(n):
        t0 = time.perf_counter()
        for k in range(n):
            venv.step(act(k))
        return time.perf_counter() - t0

    block(3)
    per = _repeat(block, max(5, int((60 if residual else 120) * q["scale"])), q["reps"])
    mode = "residual" if residual else "pure RL"
    venv.close()
    return _row(f"vec_env_{'residual' if residual else 'pure'}",
                f"parameter-sharing vec env (`FleetVecEnv`), {VEC_FLEETS} fleets × 5 vessels, {mode}", per,
                "vessel-steps/s", venv.num_envs, target, ">=", "SB3 VecEnv.step, agent steps")

SCALE_SIZES = (5, 16, 64, 128)  # fleet sizes N of the cost-against-fleet-size figures
SCALE_VESSELS = 1280  # B * N ~ this many vessels per step in each of them


def _time_vector_env(residual, mode, n_actions, warm, steps, reps):
    """Seconds per step of `gym.make_vec(..., vectorization_mode=mode)` with VEC_FLEETS sub-envs.

    Random actions cycled from n_actions draws; `warm` untimed steps first; autoreset inside.
    """
    import gymnasium as gym

    import asv_envs  # noqa: F401  (registers the ids)

    env_id = "ASVFormationResidual-v0" if residual else "ASVFormation-v0"
    venv = gym.make_vec(env_id, num_envs=VEC_FLEETS, vectorization_mode=mode)
    venv.reset(seed=0)
    rng = np.random.default_rng(6)
    act = _cycle([rng.uniform(-1.0, 1.0, venv.action_space.shape).astype(np.float32) for _ in range(n_actions)])

    def block(n):
        t0 = time.perf_counter()
        for k in range(n):
            venv.step(act(k))  # next-step autoreset inside
        return time.perf_counter() - t0

    block(warm)
    per = _repeat(block, steps, reps)
    venv.close()
    return per


def _gym_vector_env(residual, q):
    """The native Gymnasium vector env (`gym.make_vec`, vector entry point), VEC_FLEETS sub-envs."""
    per = _time_vector_env(residual, "vector_entry_point", 8, 3, max(5, int((60 if residual else 120) * q["scale"])),
                           q["reps"])
    mode = "residual" if residual else "pure RL"
    row = _row(f"gym_vector_env_{'residual' if residual else 'pure'}",
               f"Gymnasium vector env (`gym.make_vec`, vector entry point), {VEC_FLEETS} sub-envs × 5 vessels, {mode}",
               per, "vessel-steps/s", VEC_FLEETS * N_VESSELS, None, ">=", "")
    row["env_steps_per_s"] = row["best"] / N_VESSELS
    row["note"] = f"{_fmt(row['env_steps_per_s'], '/s')} env steps/s (sub-env = one fleet); infos included"
    return row


def _sync_vector_env(residual, q, native=None):
    """SyncVectorEnv of VEC_FLEETS single envs (`gym.make_vec(..., vectorization_mode="sync")`), fewer steps."""
    per = _time_vector_env(residual, "sync", 4, 1, max(2, int((10 if residual else 20) * q["scale"])),
                           max(2, q["reps"] - 2))
    mode = "residual" if residual else "pure RL"
    row = _row(f"sync_vector_env_{'residual' if residual else 'pure'}",
               f"`SyncVectorEnv` of {VEC_FLEETS} × `gym.make`, 5 vessels each, {mode}", per, "vessel-steps/s",
               VEC_FLEETS * N_VESSELS, None, ">=", "")
    row["env_steps_per_s"] = row["best"] / N_VESSELS
    row["note"] = f"{_fmt(row['env_steps_per_s'], '/s')} env steps/s; fewer steps ({row['reps']} reps)"
    if native is not None and "best" in native:
        row["note"] += f"; the native vector env is {native['best'] / row['best']:.1f}× faster"
    return row


def _fleet_size_scaling(residual, q):
    """Per-vessel throughput of `FleetSim.step` (serial kernel) at fleet sizes SCALE_SIZES, and the N=128/N=5 verdict."""
    from ..sim.fleet_sim import FleetSim, SimSettings
    from ..task.presets import make_scenario

    mode = "residual" if residual else "pure"
    rows = []
    for n_vessels in SCALE_SIZES:
        n_fleets = max(1, round(SCALE_VESSELS / n_vessels))
        sc = make_scenario("random", seed=0, n_vessels=n_vessels)
        sim = FleetSim([sc] * n_fleets, SimSettings(residual=residual), parallel=False)
        rng = np.random.default_rng(3)
        sim.reset(rng)
        act = _cycle([rng.uniform(-1.0, 1.0, (n_fleets, n_vessels, 3)) for _ in range(4)])

        def block(n, sim=sim, act=act, rng=rng):
            t0 = time.perf_counter()
            for k in range(n):
                sim.step(act(k), rng)
                if sim.done.any():
                    sim.reset(rng, fleets=np.flatnonzero(sim.done))
            return time.perf_counter() - t0

        block(2)
        per = _repeat(block, max(3, int((15 if residual else 30) * q["scale"])), q["reps"])
        rows.append(_row(f"fleet_size_{mode}_N{n_vessels}",
                         f"`FleetSim.step` per vessel, N = {n_vessels} (random scenario) × {n_fleets} fleets, "
                         f"{'residual' if residual else 'pure RL'}", per, "vessel-steps/s", n_fleets * n_vessels, None,
                         ">=", f"serial kernel; {len(sc.obstacles)} obstacles, {len(sc.edges)} edges"))
    rows.append(_ratio_row(f"fleet_size_{mode}_ratio", f"fleet size cost, {'residual' if residual else 'pure RL'}: "
                           f"per-vessel throughput N = {SCALE_SIZES[-1]} / N = {SCALE_SIZES[0]}", rows[-1], rows[0],
                           0.5, f"target: N = {SCALE_SIZES[-1]} keeps at least half the per-vessel throughput of "
                           f"N = {SCALE_SIZES[0]}"))
    return rows


def _ratio_row(key, figure, num, den, target, note):
    """A verdict row: num / den of two rate rows (best over best; median over median)."""
    best = num["best"] / den["best"]
    return {"key": key, "figure": figure, "unit": "ratio", "best": best, "median": num["median"] / den["median"],
            "reps": min(num["reps"], den["reps"]), "target": target, "op": ">=", "pass": best >= target, "note": note}


def _reproduce(q):
    from .reproduce import simulate

    simulate("peng2020", duration=1.0, progress=False)  # warm-up
    loop, total = [], []
    for _ in range(q["reps_long"]):
        t0 = time.perf_counter()
        _, wall, _ = simulate("peng2020", progress=False)
        total.append(time.perf_counter() - t0)
        loop.append(wall)
    rows = [_row("reproduce_sim", "`asv-envs reproduce peng2020`: the simulation (250 s at 200 Hz, the "
                 "'simulation wall time' it prints)", loop, "s", 1.0, 2.0, "<=",
                 f"whole simulate() call incl. recording and zeta: best {min(total):.2f} s")]
    if not q["quick"]:
        with tempfile.TemporaryDirectory() as out:
            cmd = [sys.executable, "-m", "asv_envs.tools.cli", "reproduce", "peng2020", "--out", out, "--quiet"]
            t0 = time.perf_counter()
            res = subprocess.run(cmd, capture_output=True, text=True)
            wall = time.perf_counter() - t0
        note = "one run, warm numba cache: interpreter start, imports, simulation, trajectory.npz, 6 figures"
        if res.returncode not in (0, 1):
            note += f"; exit code {res.returncode}: {res.stderr.strip()[-200:]}"
        rows.append(_row("reproduce_command", "`asv-envs reproduce peng2020`, the whole command", [wall], "s", 1.0,
                         2.0, "<=", note))
    return rows


# ----------------------------------------------------------------------------- one-time compilation

_FIRST_USE = r"""
import json, sys, time
T = {}
t0 = time.perf_counter()
import gymnasium as gym
import asv_envs
T["import asv_envs"] = time.perf_counter() - t0
t = time.perf_counter()
import numba
from numba.core.registry import CPUDispatcher
from asv_envs.adapters import envs
from asv_envs.control import law, potentials
from asv_envs.core import disturbances, dynamics, kinematics
from asv_envs.sim import fleet_sim
from asv_envs.task import guidance
mods = (law, potentials, disturbances, dynamics, kinematics, envs, fleet_sim, guidance)
T["import asv_envs.envs (numba and the kernels' modules)"] = time.perf_counter() - t
disp = [o for m in mods for o in vars(m).values() if isinstance(o, CPUDispatcher)]
compiled_at_import = sum(len(d.signatures) for d in disp)
import numpy as np
a = np.zeros(15, np.float32)
t = time.perf_counter(); env = gym.make("ASVFormation-v0"); env.reset(seed=0)
T["ASVFormation-v0: make + first reset"] = time.perf_counter() - t
t = time.perf_counter(); env.step(a); T["ASVFormation-v0: first step"] = time.perf_counter() - t
t = time.perf_counter(); env.step(a); T["ASVFormation-v0: second step"] = time.perf_counter() - t
t = time.perf_counter(); env = gym.make("ASVFormationResidual-v0"); env.reset(seed=0); env.step(a)
T["ASVFormationResidual-v0: make + reset + first step"] = time.perf_counter() - t
from asv_envs.sim.fleet_sim import FleetSim
from asv_envs.task.presets import make_scenario
t = time.perf_counter()
sim = FleetSim([make_scenario("peng2020")] * 256); rng = np.random.default_rng(0); sim.reset(rng)
sim.step(np.zeros((256, 5, 3)), rng)
T["FleetSim 256 fleets (parallel kernel): build + reset + first step"] = time.perf_counter() - t
t = time.perf_counter()
m = dynamics.VesselModel.cybership2(); m.step(np.zeros((5, 3)), np.zeros((5, 3)), np.ones((5, 3)), 0.005)
m.step(np.zeros((1000, 3)), np.zeros((1000, 3)), np.ones((1000, 3)), 0.005)
T["VesselModel.step: first call, 5 and 1,000 vessels"] = time.perf_counter() - t
T["total"] = time.perf_counter() - t0
hits = sum(sum(d.stats.cache_hits.values()) for d in disp)
misses = sum(sum(d.stats.cache_misses.values()) for d in disp)
print(json.dumps({"times_s": T, "cache_hits": hits, "cache_misses": misses,
                  "compiled_at_import": compiled_at_import}))
"""


def _first_use(cache_dir):
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", _FIRST_USE], capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        return {"error": res.stderr.strip()[-500:]}
    out = json.loads(res.stdout.strip().splitlines()[-1])
    out["process_wall_s"] = wall
    return out


def _compile_cost(q):
    """Cold (empty NUMBA_CACHE_DIR) and warm (same cache) first use, each in a fresh interpreter."""
    if q["quick"]:  # a cold compile takes a while; --quick reports the warm-cache figures only
        return {"cold": None, "warm": _first_use(None), "warm_cache": "the default numba cache"}
    with tempfile.TemporaryDirectory(prefix="asv_numba_cache_") as d:
        cold = _first_use(d)
        warm = _first_use(d)
    return {"cold": cold, "warm": warm, "warm_cache": "the cold run's NUMBA_CACHE_DIR"}


# ----------------------------------------------------------------------------- peers


def _vmas(batch, q):
    import torch
    import vmas

    env = vmas.make_env("navigation", num_envs=batch, device="cpu", continuous_actions=True,
                        n_agents=N_VESSELS, seed=0)
    env.reset()
    g = torch.Generator().manual_seed(0)
    act = _cycle([[torch.rand(batch, 2, generator=g) * 2 - 1 for _ in range(N_VESSELS)] for _ in range(8)])

    def block(n):
        t0 = time.perf_counter()
        for k in range(n):
            _, _, done, _ = env.step(act(k))
            if done.any():
                for i in torch.nonzero(done).flatten().tolist():
                    env.reset_at(i)
        return time.perf_counter() - t0

    block(3)
    n = max(3, int((200 if batch == 1 else 8) * q["scale"]))
    per = _repeat(block, n, q["reps"] if batch == 1 else max(2, q["reps"] - 2))
    return _row(f"vmas_navigation_{batch}", f"VMAS {vmas.__version__} `navigation`, 5 agents, CPU, batch {batch}",
                per, "agent-steps/s", batch * N_VESSELS, None, ">=",
                f"dt {env.world.dt} s, {getattr(env.world, '_substeps', '?')} substeps, 12-ray lidar; torch {torch.__version__}, "
                f"{torch.get_num_threads()} threads")


def _mpe2(q):
    import mpe2
    from mpe2 import simple_spread_v3

    env = simple_spread_v3.parallel_env(N=N_VESSELS)
    env.reset(seed=0)
    rng = np.random.default_rng(5)
    acts = [{a: int(x) for a, x in zip(env.possible_agents, rng.integers(0, 5, N_VESSELS))} for _ in range(256)]
    per = _time_parallel_env(env, acts, q)
    return _row("mpe2_simple_spread", f"MPE2 {getattr(mpe2, '__version__', '')} `simple_spread_v3`, 5 agents, "
                "batch 1 (PettingZoo parallel)", per, "agent-steps/s", N_VESSELS, None, ">=",
                "discrete actions, max_cycles 25 (resets inside the loop), one Euler step per env step")


def _peers(rows, q):
    by_key = {r["key"]: r for r in rows if "best" in r}

    def ours(key):
        r = by_key.get(key)
        return None if r is None else (r["best"] * (N_VESSELS if r["unit"] == "env steps/s" else 1), r["figure"])

    out = []
    vec = ours("vec_env_pure") or ours("fleet_sim_pure")
    plan = (("vmas_1", lambda: _vmas(1, q), ours("ASVFormation-v0")),
            ("vmas_256", lambda: _vmas(VEC_FLEETS, q), vec),
            ("mpe2", lambda: _mpe2(q), ours("parallel_env")))
    for name, run, ref in plan:
        try:
            r = run()
        except ImportError as err:
            out.append({"key": name, "skipped": f"not installed ({err}); pip install 'asv-envs[bench]'"})
            continue
        except Exception as err:  # a peer's failure must not lose our own figures
            out.append({"key": name, "skipped": f"{type(err).__name__}: {err}"})
            continue
        if ref is not None:
            r["asv_agent_steps_per_s"], r["asv_reference"] = ref
            r["ratio_asv_over_peer"] = ref[0] / r["best"]
        out.append(r)
    return out


# ----------------------------------------------------------------------------- another commit


def _package_root():
    """The repository directory that holds this package (for git)."""
    return os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _resolve_commit(rev) -> str:
    """The full hash of commit `rev` of the package's repository; ValueError naming it if there is none."""
    root = _package_root()
    try:
        res = subprocess.run(["git", "-C", root, "rev-parse", "--verify", f"{rev}^{{commit}}"], capture_output=True,
                             text=True, check=False)
    except OSError as err:
        raise ValueError(f"--compare needs git: {err}") from None
    if res.returncode != 0:
        raise ValueError(f"--compare: {rev!r} is not a commit of the repository at {root}: {res.stderr.strip()}")
    return res.stdout.strip()


def _run_other_commit(rev, quick):
    """Run commit rev's own `bench --json` in a temporary copy of its tree; returns its JSON (or {"error"})."""
    root = _package_root()
    sha = _resolve_commit(rev)
    with tempfile.TemporaryDirectory(prefix="asv_bench_compare_") as tree:
        archive = subprocess.run(["git", "-C", root, "archive", "--format=tar", sha], capture_output=True, check=False)
        if archive.returncode != 0:
            return {"commit": sha, "error": f"git archive failed: {archive.stderr.decode(errors='replace')[-300:]}"}
        subprocess.run(["tar", "-x", "-C", tree], input=archive.stdout, check=True)
        # the first release had asv_envs/cli.py; this layout has asv_envs/tools/cli.py
        module = "asv_envs.tools.cli" if os.path.exists(os.path.join(tree, "asv_envs", "tools", "cli.py")) else "asv_envs.cli"
        cmd = [sys.executable, "-m", module, "bench", "--json"] + (["--quick"] if quick else [])
        env = dict(os.environ, PYTHONPATH=tree)
        t0 = time.perf_counter()
        out = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
    if not out.stdout.strip():
        return {"commit": sha, "command": " ".join(cmd[1:]), "error": f"exit code {out.returncode}: "
                f"{out.stderr.strip()[-500:]}"}
    try:
        data = json.loads(out.stdout[out.stdout.index("{"):])
    except ValueError as err:
        return {"commit": sha, "command": " ".join(cmd[1:]), "error": f"unreadable JSON ({err}): {out.stdout[-300:]}"}
    data.update({"commit": sha, "command": " ".join(cmd[1:]), "exit_code": out.returncode, "wall_s": wall})
    return data


def _compare_table(rows, other, rev):
    """Rows of this run and of commit rev merged by key: best and median of each, and this / rev of the bests."""
    theirs = {r["key"]: r for r in other.get("results", [])}
    ours = {r["key"]: r for r in rows}
    keys = [r["key"] for r in rows] + [k for k in theirs if k not in ours]
    lines = [f"| figure | unit | this: best | median | {rev}: best | median | this / {rev} (best) |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for k in keys:
        a, b = ours.get(k, {}), theirs.get(k, {})
        ref = a if "best" in a else b
        unit = ref.get("unit", "")
        if unit and "best" in b and b.get("unit") != unit:
            lines.append(f"| {ref.get('figure', k)} | {unit} vs {b.get('unit')} | | | | | units differ |")
            continue
        ratio = "—"
        if "best" in a and "best" in b and b["best"]:
            r = a["best"] / b["best"]
            ratio = f"{r:.2f}×" + ("" if unit.endswith("/s") or unit == "ratio" else " (time: lower is better)")
        lines.append(f"| {ref.get('figure', k)} | {unit} | {_fmt(a.get('best'), unit)} | {_fmt(a.get('median'), unit)} "
                     f"| {_fmt(b.get('best'), unit)} | {_fmt(b.get('median'), unit)} | {ratio} |")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- report


def _machine():
    model = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import numba

    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = os.cpu_count()
    return {"nproc": affinity, "cpu_count": os.cpu_count(), "cpu_model": model, "python": platform.python_version(),
            "numpy": np.__version__, "numba": numba.__version__, "numba_threads": numba.get_num_threads(),
            "load_avg_start": os.getloadavg()[0] if hasattr(os, "getloadavg") else None}


def _fmt(v, unit):
    if v is None:
        return "—"
    if unit.endswith("/s"):
        return f"{v:,.0f}" if v < 1e6 else f"{v / 1e6:,.2f} M"
    return f"{v:.3g}" if v < 100 else f"{v:,.0f}"


def _fmt_load(v):
    return "?" if v is None else f"{v:.2f}"


def _table(rows):
    lines = ["| figure | best | median | unit | target | result | note |", "|---|---:|---:|---|---|---|---|"]
    for r in rows:
        if "skipped" in r:
            lines.append(f"| {r['key']} | — | — | | | skipped | {r['skipped']} |")
            continue
        target = "—" if r["target"] is None else f"{r['op']} {_fmt(r['target'], r['unit'])}"
        verdict = "—" if r["pass"] is None else ("pass" if r["pass"] else "**FAIL**")
        lines.append(f"| {r['figure']} | {_fmt(r['best'], r['unit'])} | {_fmt(r['median'], r['unit'])} | {r['unit']} "
                     f"| {target} | {verdict} | {r['note']} |")
    return "\n".join(lines)


def _peer_table(peers):
    lines = ["| peer | agent-steps/s (best) | median | asv_envs agent-steps/s | asv_envs / peer | compared with | note |",
             "|---|---:|---:|---:|---:|---|---|"]
    for r in peers:
        if "skipped" in r:
            lines.append(f"| {r['key']} | — | — | — | — | skipped | {r['skipped']} |")
            continue
        ref = r.get("asv_agent_steps_per_s")
        lines.append(f"| {r['figure']} | {_fmt(r['best'], r['unit'])} | {_fmt(r['median'], r['unit'])} | "
                     f"{_fmt(ref, r['unit'])} | {r['ratio_asv_over_peer']:.1f}× | {r['asv_reference']} | {r['note']} |"
                     if ref is not None else
                     f"| {r['figure']} | {_fmt(r['best'], r['unit'])} | {_fmt(r['median'], r['unit'])} | — | — | — | "
                     f"{r['note']} |")
    return "\n".join(lines)


def _compile_table(c):
    runs = [(name, c[name]) for name in ("cold", "warm") if c.get(name)]
    if not runs:
        return "(compile cost not measured)"
    keys = list(next(iter(r for _, r in runs if "times_s" in r), {"times_s": {}})["times_s"])
    head = "| first use (fresh interpreter) | " + " | ".join(
        "cold: empty NUMBA_CACHE_DIR [s]" if n == "cold" else f"warm: {c['warm_cache']} [s]" for n, _ in runs) + " |"
    lines = [head, "|---|" + "---:|" * len(runs)]
    for k in keys:
        lines.append(f"| {k} | " + " | ".join(f"{r['times_s'][k]:.2f}" if "times_s" in r else "error" for _, r in runs)
                     + " |")
    lines.append("| numba cache hits / misses (compilations) | " + " | ".join(
        f"{r['cache_hits']} / {r['cache_misses']}" if "times_s" in r else r.get("error", "") for _, r in runs) + " |")
    lines.append("| kernels compiled by `import asv_envs.envs` | " + " | ".join(
        str(r.get("compiled_at_import", "error")) for _, r in runs) + " |")
    return "\n".join(lines)


def main(args=None) -> int:
    """Run the benchmark; args has .json, .peers, .quick, .compare (the `asv-envs bench` options) or is an argv list.

    Returns:
        0 if every figure meets its target, 1 otherwise.
    """
    parser = getattr(args, "parser", None)  # the CLI's subparser, for errors in its format
    if args is None or isinstance(args, (list, tuple)):
        import argparse

        p = argparse.ArgumentParser(prog="asv-envs bench", description=__doc__.splitlines()[0])
        p.add_argument("--json", action="store_true")
        p.add_argument("--peers", action="store_true")
        p.add_argument("--quick", action="store_true")
        p.add_argument("--compare", metavar="REV", default=None)
        args = p.parse_args(args)
        parser = p
    rev = getattr(args, "compare", None)
    if rev is not None:  # a bad commit (an empty one too) is refused before the benchmark runs
        try:
            if not rev.strip():
                raise ValueError("--compare needs a git revision, got an empty string")
            _resolve_commit(rev)
        except ValueError as err:
            if parser is not None:
                parser.error(str(err))
            raise
    from ..sim import fleet_sim  # noqa: F401  (the package's numba threading-layer default, as every env user gets it)

    quick = bool(getattr(args, "quick", False))
    q = {"quick": quick, "scale": 0.2 if quick else 1.0, "reps": 3 if quick else 7, "reps_long": 1 if quick else 3}
    machine = _machine()
    log = (lambda *a: None) if args.json else (lambda msg: print(msg, file=sys.stderr, flush=True))
    rows = []
    log("bench: VesselModel RK4 ...")
    rows += _vessel_model(q)
    log("bench: Gymnasium envs ...")
    rows.append(_gym_env("ASVFormation-v0", 5_000.0, q))
    rows.append(_gym_env("ASVFormationResidual-v0", 2_000.0, q))
    rows.append(_parallel_env(q))
    log("bench: batched fleets ...")
    for residual, target in ((False, 400_000.0), (True, 100_000.0)):  # pure: the fleets issue's target
        rows.append(_vec_env(residual, target, q))
        rows.append(_fleet_sim(residual, target, q))
        rows.append(_fleet_sim(residual, None, q, parallel=False))
    rows.append(_fleet_sim_links(q))
    log("bench: Gymnasium vector env and SyncVectorEnv ...")
    for residual in (False, True):
        native = _gym_vector_env(residual, q)
        rows.append(native)
        rows.append(_sync_vector_env(residual, q, native))
    log("bench: cost against fleet size ...")
    for residual in (False, True):
        rows += _fleet_size_scaling(residual, q)
    log("bench: reproduction ...")
    rows += _reproduce(q)
    import numba

    machine["numba_threading_layer"] = numba.threading_layer()
    peers = []
    if getattr(args, "peers", False):
        log("bench: peers (VMAS, MPE2) ...")
        peers = _peers(rows, q)
    log("bench: one-time compilation (fresh interpreters) ...")
    compile_cost = _compile_cost(q)
    machine["load_avg_end"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    other = None
    if rev is not None:
        log(f"bench: commit {rev}'s own benchmark in a subprocess (this takes a while: it compiles its kernels) ...")
        other = _run_other_commit(rev, quick)
    scored = [r for r in rows if r.get("pass") is not None]
    ok = all(r["pass"] for r in scored)
    if args.json:
        print(json.dumps({"machine": machine, "quick": quick, "method": "best and median of reps timed repetitions "
                          "after warm-up; pass/fail on the best", "results": rows, "peers": peers,
                          "compile": compile_cost, "all_targets_met": ok,
                          **({"compare": {"rev": rev, **other}} if other is not None else {})}, indent=2))
    else:
        print(f"## asv_envs benchmark{' (--quick)' if quick else ''}\n")
        print(f"Machine: {machine['nproc']} cores ({machine['cpu_model']}), Python {machine['python']}, numpy "
              f"{machine['numpy']}, numba {machine['numba']} ({machine['numba_threads']} threads, "
              f"{machine['numba_threading_layer']} layer); load average {machine['load_avg_start']:.2f} at start, "
              f"{machine['load_avg_end']:.2f} at end.\n")
        print(f"Best and median of {q['reps']} timed repetitions after warm-up ({q['reps_long']} for the "
              "reproduction); pass/fail on the best.\n")
        print(_table(rows))
        if peers:
            print("\n### Peers (same process, same method)\n")
            print(_peer_table(peers))
        print("\n### One-time compilation\n")
        print(_compile_table(compile_cost))
        if other is not None:
            print(f"\n### Against {rev}\n")
            if "error" in other:
                print(f"Commit {other.get('commit', rev)} could not be measured: {other['error']}")
            else:
                m = other.get("machine", {})
                print(f"`{other['command']}` of commit {other['commit'][:10]}, run after this one in a copy of its tree "
                      f"({other['wall_s']:.0f} s, exit code {other['exit_code']}); load average "
                      f"{_fmt_load(m.get('load_avg_start'))} at its start, {_fmt_load(m.get('load_avg_end'))} at its "
                      "end. Rows merged by key; — where a commit has no such figure.\n")
                print(_compare_table(rows, other, rev))
        print(f"\n{len([r for r in scored if r['pass']])}/{len(scored)} targets met.")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
