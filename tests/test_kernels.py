"""Compiled kernels against their own pure-Python source, and parallel against serial kernels.

`pure_python()` swaps every numba dispatcher in the package's module namespaces for its
`.py_func` while a block runs, so the code under test executes as plain Python all the
way down (the py_funcs look their callees up in those namespaces at call time). The
compiled kernels are called once before the swap, so nothing is compiled while it holds.
Sizes are tiny because the pure-Python path is slow. Speed itself is measured by
`asv-envs bench`, never here.
"""

from __future__ import annotations

import contextlib
import math
import sys

import numpy as np
import pytest
from numba.core.registry import CPUDispatcher

import importlib

from asv_envs._kernels import KERNEL_MODULES
from asv_envs.core import dynamics
from asv_envs.dynamics import VesselModel
from asv_envs.sim import step as sim_step
from asv_envs.sim.fleet_sim import FleetSim, RewardWeights, SimSettings
from asv_envs.scenarios import Disturbance, Sensor, make_scenario, random_scenario

MODULES = tuple(importlib.import_module(m) for m in KERNEL_MODULES)
TOL = 1e-9


@contextlib.contextmanager
def pure_python():
    """Every compiled kernel replaced by its Python source, in the kernel modules and in every other
    loaded asv_envs module that imported one by name (FleetSim calls the step kernels it imported)."""
    swapped = []
    users = tuple(m for name, m in sorted(sys.modules.items()) if name.startswith("asv_envs.") and m not in MODULES)
    for mod in (*MODULES, *users):
        for name, obj in list(vars(mod).items()):
            if isinstance(obj, CPUDispatcher):
                swapped.append((mod, name, obj))
                setattr(mod, name, obj.py_func)
    try:
        yield
    finally:
        for mod, name, obj in swapped:
            setattr(mod, name, obj)


def assert_close(a, b, what=""):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype, what
    if a.dtype.kind == "f":
        np.testing.assert_allclose(a, b, rtol=TOL, atol=TOL, err_msg=what)
    else:
        np.testing.assert_array_equal(a, b, err_msg=what)


def assert_step_close(r1, r2):
    obs1, rew1, term1, trunc1, terms1 = r1
    obs2, rew2, term2, trunc2, terms2 = r2
    assert_close(obs1, obs2, "obs")
    assert_close(rew1, rew2, "reward")
    assert_close(term1, term2, "terminated")
    assert_close(trunc1, trunc2, "truncated")
    assert list(terms1) == list(terms2)
    for k in terms1:
        assert_close(terms1[k], terms2[k], k)


def assert_state_close(s1, s2):
    a1, a2 = s1.arrays(), s2.arrays()
    assert sorted(a1) == sorted(a2)
    assert "state.ctrl" in a1 and "done" in a1
    for name in a1:
        assert_close(a1[name], a2[name], name)


def _random_state(shape, seed):
    rng = np.random.default_rng(seed)
    eta = rng.normal(size=shape) * np.array([5.0, 5.0, 2.0])
    nu = rng.normal(size=shape) * np.array([0.5, 0.2, 0.3])
    return eta, nu, rng.uniform(-2.0, 2.0, shape), rng.normal(size=shape) * 0.3


# ----------------------------------------------------------------------------- vessel model


@pytest.mark.parametrize("with_w", [False, True])
def test_vessel_model_step_matches_pure_python(with_w):
    model = VesselModel.cybership2()
    eta, nu, tau, w = _random_state((2, 5, 3), 0)
    w = w if with_w else None
    eta1, nu1 = model.step(eta, nu, tau, 0.01, w=w)
    with pure_python():
        eta2, nu2 = model.step(eta, nu, tau, 0.01, w=w)
        acc2 = model.accel(nu, tau, w)
    assert_close(eta1, eta2, "eta")
    assert_close(nu1, nu2, "nu")
    assert_close(model.accel(nu, tau, w), acc2, "accel")
    assert not np.allclose(eta1, eta)  # the step moved the vessels


# ----------------------------------------------------------------------------- fleet kernel


def _sims(scs, parallel=None, **kw):
    return FleetSim(scs, SimSettings(**kw), parallel=parallel), FleetSim(scs, SimSettings(**kw), parallel=parallel)


def _fleet_cases():
    base = make_scenario("peng2020")
    rs = np.random.default_rng(5)
    rnd = random_scenario(n_vessels=3, rng=rs)
    return {
        "peng2020 pure": ([base], dict(residual=False)),
        "peng2020 residual, noise, gauss_markov": (
            [base.replace(sensor=Sensor(position_noise=0.01, heading_noise=0.005),
                          disturbance=Disturbance(kind="gauss_markov"))], dict(residual=True)),
        "random x2 residual, sinusoid, sensor period": (
            [rnd.replace(disturbance=Disturbance(kind="sinusoid"), sensor=Sensor(period=0.01)),
             random_scenario(n_vessels=3, rng=rs)], dict(residual=True)),
    }


@pytest.mark.parametrize("case", list(_fleet_cases()))
def test_fleet_step_matches_pure_python(case):
    scs, kw = _fleet_cases()[case]
    compiled, reference = _sims(scs, dt=0.02, control_dt=0.005, parallel=False, **kw)
    rng1, rng2 = np.random.default_rng(9), np.random.default_rng(9)
    compiled.reset(rng1)
    with pure_python():
        reference.reset(rng2)
    assert_close(compiled.obs, reference.obs, "reset obs")
    assert_state_close(compiled, reference)
    act = np.random.default_rng(10)
    for _ in range(3):
        a = act.uniform(-1.0, 1.0, (compiled.B, compiled.N, 3))
        r1 = compiled.step(a, rng1)
        with pure_python():
            r2 = reference.step(a, rng2)
            info2 = reference.fleet_info(0)
        assert_step_close(r1, r2)
        assert_state_close(compiled, reference)
        info1 = compiled.fleet_info(0)
        assert list(info1) == list(info2)
        for k in info1:
            assert_close(info1[k], info2[k], k)


def test_pure_rl_inner_steps_write_only_the_informed_rows():
    """Pure RL computes eq. (22) between agent steps for the leader-informed vessels only (the path
    update law's q); the state, observation and reward equal those of computing every row at every
    control step (the pure-Python reference with `informed_only` ignored)."""
    rs = np.random.default_rng(12)
    scs = [make_scenario("peng2020").replace(sensor=Sensor(position_noise=0.01, heading_noise=0.005)),
           random_scenario(n_vessels=5, rng=rs)]
    compiled, reference = _sims(scs, dt=0.02, control_dt=0.005, parallel=False, residual=False)
    assert all(0 < len(sc.leader) < 5 for sc in scs)
    rng1, rng2 = np.random.default_rng(4), np.random.default_rng(4)
    compiled.reset(rng1)
    with pure_python():
        reference.reset(rng2)
    calls = []
    act = np.random.default_rng(5)
    theta0 = compiled.state.theta.copy()
    for _ in range(3):
        a = act.uniform(-1.0, 1.0, (compiled.B, compiled.N, 3))
        r1 = compiled.step(a, rng1)
        with pure_python():
            every_row = sim_step.error_terms

            def all_rows(*args):
                calls.append(args[-1])
                return every_row(*args[:-1], False)

            sim_step.error_terms = all_rows
            r2 = reference.step(a, rng2)
        assert_step_close(r1, r2)
        assert_state_close(compiled, reference)
    assert calls.count(True) == 3 * 2 * 3 and calls.count(False) == 3 * 2  # 4 inner steps, 2 fleets, 3 steps
    assert np.all(compiled.state.theta != theta0)  # the path law ran on the informed rows


@pytest.mark.parametrize("net", [False, True], ids=["perfect", "links-faults"])
@pytest.mark.parametrize("residual", [False, True])
def test_parallel_fleet_kernel_equals_serial(residual, net):
    """Every output and array of the prange step (advance, observe and reward each fleet on a thread)
    equals the serial step's, with the perfect exchange and with lossy links and faults (its own kernel)."""
    rs = np.random.default_rng(6)
    scs = [random_scenario(n_vessels=4, rng=rs) for _ in range(6)]
    scs[1] = scs[1].replace(sensor=Sensor(position_noise=0.02, heading_noise=0.01))
    scs[2] = scs[2].replace(disturbance=Disturbance(kind="gauss_markov"))
    scs[3] = scs[3].replace(disturbance=Disturbance(kind="sinusoid"))
    if net:
        lossy = {"period": 0.05, "loss": 0.3, "delay": 0.1}
        scs[0] = scs[0].replace(comm=lossy, faults=({"kind": "vessel_lost", "vessel": 2, "start": 0.3},))
        scs[4] = scs[4].replace(comm=lossy, faults=({"kind": "actuator", "vessel": 1, "start": 0.0,
                                                     "effectiveness": [0.5, 0.2, 1.0]},
                                                    {"kind": "sensor_dropout", "vessel": 0, "start": 0.4, "end": 0.9}))
    serial = FleetSim(scs, SimSettings(residual=residual), parallel=False)
    par = FleetSim(scs, SimSettings(residual=residual), parallel=True)
    assert (par.net is not None) == net
    rng1, rng2 = np.random.default_rng(3), np.random.default_rng(3)
    serial.reset(rng1)
    par.reset(rng2)
    act = np.random.default_rng(4)
    for _ in range(15):
        a = act.uniform(-1.0, 1.0, (serial.B, serial.N, 3))
        r1, r2 = serial.step(a, rng1), par.step(a, rng2)
        for x, y in zip(r1[:4], r2[:4]):
            np.testing.assert_array_equal(x, y)
        for k in r1[4]:
            np.testing.assert_array_equal(r1[4][k], r2[4][k])
        a1, a2 = serial.arrays(), par.arrays()
        for name in a1:
            np.testing.assert_array_equal(a1[name], a2[name], err_msg=name)
        done = np.flatnonzero(serial.done)
        if len(done):
            serial.reset(rng1, fleets=done)
            par.reset(rng2, fleets=done)


# ----------------------------------------------------------------------------- rewards and figures


def test_reward_terms_match_independent_numpy():
    """The compiled reward terms against a numpy transcription of the env docstrings' reward table."""
    rs = np.random.default_rng(7)
    scs = [random_scenario(n_vessels=5, rng=rs) for _ in range(4)]
    w = RewardWeights(formation=1.3, path=0.2, effort=0.05, collision=7.0, obstacle=3.0, edge=2.0, proximity=0.7,
                      clearance=0.3, stretch=1.1, precision=0.4, static_precision=0.6)
    sim = FleetSim(scs, SimSettings(reward_weights=w), parallel=False)
    rng = np.random.default_rng(8)
    sim.reset(rng)
    # static_precision acts where the pattern does not move: the constant formations (fleets 1-3 here), not a sinusoid
    still = np.array([float(sc.formation.scale == "constant") for sc in scs])
    assert 0 < still.sum() < len(scs)
    seen = {"collision": False, "edge": False, "proximity": False, "clearance": False, "stretch": False}
    for k in range(40):
        if k in (5, 20):  # hand-placed starts: fleet 0 with a pair closer than R, fleet 1 with a stretched edge
            # (broken at k = 5, halfway between R_m and R_bar_m at k = 20)
            stretched = 1.5 * sim.task.radii[1, 3] if k == 5 else 0.5 * (sim.task.radii[1, 2] + sim.task.radii[1, 3])
            for b, scale in ((0, 0.5 * sim.task.radii[0, 0]), (1, stretched)):
                i, j = sim.scenarios[b].edges[0]
                eta = sim.scenarios[b].initial_eta.copy()
                eta[j, :2] = eta[i, :2] + [scale, 0.0]
                sim.reset(rng, fleets=[b], eta=eta)
            # fleet 2 with a vessel halfway into an obstacle's margin, fleet 3 with a pair halfway into (R, R_bar)
            ob = sim.scenarios[2].obstacles[0]
            eta = sim.scenarios[2].initial_eta.copy()
            eta[0, :2] = ob[:2] + [ob[2] + 0.5 * sim.task.radii[2, 4], 0.0]
            sim.reset(rng, fleets=[2], eta=eta)
            i, j = sim.scenarios[3].edges[0]
            eta = sim.scenarios[3].initial_eta.copy()
            eta[j, :2] = eta[i, :2] + [0.5 * (sim.task.radii[3, 0] + sim.task.radii[3, 1]), 0.0]
            sim.reset(rng, fleets=[3], eta=eta)
        theta0 = sim.state.theta.copy()
        active = ~sim.done
        _, reward, term, trunc, terms = sim.step(rng.uniform(-1, 1, (sim.B, sim.N, 3)) * 1.0, rng)
        R, Rb, Rm, Rbm, margin = (sim.task.radii[:, c][:, None] for c in range(5))
        p = sim.state.eta[..., :2]
        err = np.linalg.norm(p - sim.state.eta_des[..., :2], axis=-1)
        path = np.abs((sim.state.theta - theta0) / sim.dt - sim.task.u_s) / sim.task.u_s
        col = sim.state.stats[..., 0] < R
        obs = sim.state.stats[..., 1] < 0.0
        d = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1)
        broken = ((d > Rbm[..., None]) & (sim.task.adj > 0)).sum(axis=2)
        broken = np.maximum(broken, (sim.state.stats[..., 2] > Rbm) & (broken == 0))
        expect = {
            "formation": -w.formation * np.minimum(err, 20.0),
            "path": -w.path * np.broadcast_to(np.minimum(path, 10.0)[:, None], err.shape),
            "effort": -w.effort * sim.state.stats[..., 3],
            "collision": -w.collision * col,
            "obstacle": -w.obstacle * obs,
            "edge": -w.edge * broken,
            "divergence": -w.divergence * np.broadcast_to((sim.state.diverged & active)[:, None], err.shape),
            # the band depths, squared: nearest vessel into (R, R_bar), obstacle into its margin, edge past R_m
            "proximity": -w.proximity * np.clip((Rb - sim.state.stats[..., 0]) / (Rb - R), 0, 1) ** 2,
            "clearance": -w.clearance * np.clip((margin - sim.state.stats[..., 1]) / margin, 0, 1) ** 2,
            "stretch": -w.stretch * np.clip((sim.state.stats[..., 2] - Rm) / (Rbm - Rm), 0, 1) ** 2,
            "precision": -w.precision * np.log(1.0 + np.minimum(err, 20.0) / 0.01),
            "static_precision": -w.static_precision * still[:, None] * np.log(1.0 + np.minimum(err, 20.0) / 0.01),
        }
        total = sum(expect.values())
        np.testing.assert_allclose(reward, np.where(active[:, None], total, 0.0), rtol=TOL, atol=TOL)
        for k, v in expect.items():
            np.testing.assert_allclose(terms[k], v, rtol=TOL, atol=TOL, err_msg=k)
        np.testing.assert_allclose(terms["formation_error"], err, rtol=TOL, atol=TOL)
        np.testing.assert_array_equal(terms["collision_flag"], col)
        np.testing.assert_array_equal(terms["obstacle_flag"], obs)
        np.testing.assert_array_equal(terms["broken_edges"], broken)
        np.testing.assert_array_equal(term, active & (col.any(1) | obs.any(1) | (sim.state.diverged & active)))
        np.testing.assert_array_equal(trunc, active & ~term & (sim.state.t >= sim.task.duration - 1e-9))
        seen["collision"] |= bool(col.any())
        seen["edge"] |= bool(broken.any())
        seen["proximity"] |= bool(((expect["proximity"] < 0) & (expect["proximity"] > -w.proximity)).any())
        seen["clearance"] |= bool(((expect["clearance"] < 0) & (expect["clearance"] > -w.clearance)).any())
        seen["stretch"] |= bool(((expect["stretch"] < 0) & (expect["stretch"] > -w.stretch)).any())
        for b in range(sim.B):
            info = sim.fleet_info(b)
            iu = np.triu_indices(sim.N, 1)
            assert math.isclose(info["closest_vessel"], d[b][iu].min(), rel_tol=TOL)
            assert math.isclose(info["longest_edge"], max(d[b][i, j] for i, j in sim.scenarios[b].edges),
                                rel_tol=TOL)
            np.testing.assert_allclose(info["formation_error"], err[b], rtol=TOL)
        if sim.done.any():
            sim.reset(rng, fleets=np.flatnonzero(sim.done))
    assert all(seen.values()), seen


def test_pure_python_swaps_every_kernel():
    with pure_python():
        for mod in MODULES:
            assert not any(isinstance(o, CPUDispatcher) for o in vars(mod).values()), mod.__name__
    assert isinstance(sim_step.advance_serial, CPUDispatcher) and isinstance(dynamics.rk4_vessel, CPUDispatcher)


def test_fleet_sim_takes_its_settings_as_one_object():
    from asv_envs.config import EnvConfig

    sc = make_scenario("peng2020")
    with pytest.raises(TypeError, match="SimSettings"):
        FleetSim([sc], {"residual": True})
    with pytest.raises(TypeError):
        FleetSim([sc], residual=True)  # the settings are not keywords of FleetSim
    cfg = EnvConfig(residual=True, max_vessels=6, residual_mode="gains", gain_filter=0.5)
    sim = cfg.build_sim(2)
    assert sim.settings == cfg.sim_settings()
    assert (sim.residual, sim.max_vessels, sim.residual_mode, sim.gain_filter, sim.B) == (True, 6, "gains", 0.5, 2)


def test_openmp_layer_leaves_torch_thread_count_as_it_was():
    """numba's OpenMP layer sets the process-wide OpenMP thread count that torch uses too; FleetSim.step
    restores torch's (without it this prints 2 threads on a 2-core machine)."""
    pytest.importorskip("torch")
    import os
    import subprocess
    import sys

    code = ("import torch, numpy as np, numba\n"
            "torch.set_num_threads(1)\n"
            "from asv_envs.sim.fleet_sim import FleetSim\n"
            "from asv_envs.task.presets import make_scenario\n"
            "sim = FleetSim([make_scenario('peng2020')] * 4, parallel=True)\n"
            "rng = np.random.default_rng(0); sim.reset(rng); sim.step(np.zeros((4, 5, 3)), rng)\n"
            "print(numba.threading_layer(), torch.get_num_threads())\n")
    env = {**os.environ, "NUMBA_THREADING_LAYER": "omp", "NUMBA_NUM_THREADS": "2"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    if out.returncode != 0 and "threading layer" in out.stderr.lower():
        pytest.skip("numba's OpenMP layer is not available here")
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["omp", "1"]


def _run_forking(code):
    """Run `code` in a fresh interpreter with numba's default layer choice (no user override)."""
    import os
    import subprocess
    import sys

    if not hasattr(os, "fork"):
        pytest.skip("no fork on this platform")
    env = {**os.environ, "NUMBA_NUM_THREADS": "2"}
    env.pop("NUMBA_THREADING_LAYER", None)
    env.pop("NUMBA_THREADING_LAYER_PRIORITY", None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    if out.stdout.startswith("no-omp"):
        pytest.skip("numba's OpenMP layer is not available here")
    assert out.returncode == 0, out.stderr[-2000:]
    return out


_FORK_PRELUDE = """
import os, signal, sys, warnings, numpy as np, numba
from asv_envs.sim.fleet_sim import FleetSim
from asv_envs.task.presets import make_scenario

def run(**kw):
    sim = FleetSim([make_scenario('peng2020')] * 16, **kw)
    rng = np.random.default_rng(0); sim.reset(rng)
    act = np.random.default_rng(1).uniform(-1, 1, (16, 5, 3))
    return sim, [sim.step(act, rng)[1].copy() for _ in range(3)]

def fork(child):
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        signal.alarm(60)  # a hung OpenMP launch ends the child instead of the test
        os.write(w, child().encode())
        os._exit(0)
    os.close(w)
    _, status = os.waitpid(pid, 0)
    print(os.read(r, 64).decode() or "no-answer", status)
"""


def test_a_process_forked_after_openmp_runs_the_serial_kernel_with_the_same_results():
    """GNU OpenMP terminates a forked child at its first parallel launch when the parent had launched OpenMP
    threads (numba's default layer here): such a child's FleetSim runs the serial kernel, silently by default
    and after one RuntimeWarning with parallel=True, and its results equal the parent's parallel ones."""
    code = _FORK_PRELUDE + """
sim, ref = run()
if numba.threading_layer() != "omp":
    print("no-omp", numba.threading_layer()); sys.exit(0)

def child():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        default, got = run()
        n_default = len(caught)
        forced, got2 = run(parallel=True)
    same = all(np.array_equal(a, b) for a, b in zip(ref + ref, got + got2))
    ok = same and not default.parallel and n_default == 0 and sum("forked" in str(c.message) for c in caught) == 1
    return "ok" if ok else f"bad {same} {default.parallel} {n_default} {len(caught)}"

fork(child)
"""
    out = _run_forking(code)
    assert out.stdout.split() == ["ok", "0"], (out.stdout, out.stderr[-2000:])


def test_a_process_forked_after_torch_threads_runs_the_parallel_kernel_on_workqueue():
    """torch's CPU ops start OpenMP threads (the libgomp numba's OpenMP layer would use too); a child forked
    after them hung at its first OpenMP launch. A forked child that launched no numba threads yet uses
    workqueue, and its parallel results equal the parent's."""
    pytest.importorskip("torch")
    code = """
import torch
torch.set_num_threads(2)
x = torch.randn(512, 512)
torch.tanh(x @ x)
""" + _FORK_PRELUDE + """
try:
    from numba.np.ufunc import omppool  # noqa: F401
except ImportError:
    print("no-omp"); sys.exit(0)

def child():
    sim, got = run()
    return f"{numba.threading_layer()} {sim.parallel} " + ("same" if all(np.array_equal(a, b) for a, b in zip(ref, got)) else "diff")

ref = [np.asarray(r) for r in run(parallel=False)[1]]  # the serial kernel launches no threads in the parent
fork(child)
"""
    out = _run_forking(code)
    assert out.stdout.split() == ["workqueue", "True", "same", "0"], (out.stdout, out.stderr[-2000:])
