"""baselines/margins.py: the design radii, the kinematic bound against independent computations, the rule."""

import math
import pathlib
import sys

import numpy as np
import pytest
from scipy.optimize import minimize

BASELINES = pathlib.Path(__file__).resolve().parents[1] / "baselines"
sys.path.insert(0, str(BASELINES))

import benchmark as bm  # noqa: E402
import margins as M  # noqa: E402
import suite as suite_mod  # noqa: E402

from asv_envs.task.scenario import Radii  # noqa: E402


def test_design_radii_shrink_each_band_toward_its_barrier():
    assert M.design_radii((1, 1, 1)) == {k: getattr(Radii(), k) for k in
                                         ("R", "R_bar", "R_m", "R_bar_m", "obstacle_margin", "detection")}
    r = M.design_radii((0.5, 0.2, 0.25))
    assert (r["R"], r["R_bar"], r["R_m"], r["R_bar_m"], r["obstacle_margin"]) == (1.0, 1.5, 5.8, 6.0, 0.25)
    Radii(**r)  # valid radii
    r2 = Radii(R=0.5, R_bar=1.5, R_m=4.0, R_bar_m=7.0, obstacle_margin=2.0).narrowed(0.5, 0.5, 0.5)
    assert (r2.R, r2.R_bar, r2.R_m, r2.R_bar_m, r2.obstacle_margin) == (0.5, 1.0, 5.5, 7.0, 1.0)
    with pytest.raises(TypeError, match="pair factor"):
        Radii().narrowed(pair=True)
    with pytest.raises(TypeError, match="conn factor"):
        Radii().narrowed(conn="0.5")


def test_every_suite_case_uses_the_default_radii():
    """The margins law sets absolute radii (narrowed from Radii()): right only if no case has its own."""
    from asv_envs.task.presets import make_scenario
    from asv_envs.task.random_scenario import random_scenario

    for case in suite_mod.make_suite(episodes=1):
        assert "radii" not in (case.env_kwargs.get("scenario_overrides") or {}), case.name
        if case.env_kwargs["scenario"] != "random":
            assert make_scenario(case.env_kwargs["scenario"]).radii == Radii(), case.name
    for seed in range(5):
        assert random_scenario(seed).radii == Radii()


def test_the_benchmark_law_is_the_sweeps_pick():
    """reference-paper-margins is the committed sweep's pick for the paper's law, as design_radii builds it."""
    import json

    picked = json.loads((BASELINES / "results" / "margins" / "sweep.json").read_text())["picked"]
    assert tuple(picked["reference-paper"]) == bm.MARGIN_FACTORS
    law = {c.name: c for c in bm.builtin_controllers()}["reference-paper-margins"]
    assert law.interface["scenario_overrides"] == {"radii": M.design_radii(bm.MARGIN_FACTORS)}
    assert picked["reference-tuned"] == [1.0, 1.0, 1.0]  # the rule kept the tuned law's bands: no margin law for it
    for bad in ((0, 1, 1), (1, 1.5, 1), (1, 1, -0.1), (1, float("nan"), 1)):
        with pytest.raises(ValueError, match=r"factor must be a (finite )?number in"):
            M.design_radii(bad)
    assert Radii().narrowed(np.float32(0.5)).R_bar == 1.5


def test_edge_projection_of_a_stretched_chain():
    # 0 --7-- 7 --7-- 14 on a line, edges at most 6: the middle stays, the ends move 1 m in (cost 2)
    q = np.array([[0.0, 0.0], [7.0, 0.0], [14.0, 0.0]])
    p = M.edge_projection(q, [(0, 1), (1, 2)], 6.0)
    np.testing.assert_allclose(p, [[1.0, 0.0], [7.0, 0.0], [13.0, 0.0]], atol=1e-9)


def test_edge_projection_meets_the_optimality_conditions():
    """The problem is convex, so the KKT conditions certify the projection: p - q = sum of lam_e (u_e at i, -u_e
    at j) over the edges at their limit (u_e the unit vector from i to j), with every lam_e >= 0."""
    rng = np.random.default_rng(3)
    edges = [(0, 1), (0, 2), (2, 4), (1, 3)]
    checked = 0
    for _ in range(20):
        q = rng.uniform(-8, 8, size=(5, 2))
        p = M.edge_projection(q, edges, 6.0)
        lengths = [math.hypot(*(p[j] - p[i])) for i, j in edges]
        assert max(lengths) <= 6.0 + 1e-9
        active = [e for e, n in zip(edges, lengths) if n > 6.0 - 1e-7]
        if not active:
            np.testing.assert_allclose(p, q, atol=1e-12)
            continue
        cols = []
        for i, j in active:
            u = (p[j] - p[i]) / math.hypot(*(p[j] - p[i]))
            g = np.zeros((5, 2))
            g[i], g[j] = u, -u
            cols.append(g.ravel())
        a = np.array(cols).T
        lam, *_ = np.linalg.lstsq(a, (p - q).ravel(), rcond=None)
        np.testing.assert_allclose(a @ lam, (p - q).ravel(), atol=1e-7)
        assert np.all(lam >= -1e-9)
        checked += 1
    assert checked >= 5
    # and an independent solver finds the same cost from the projection's neighbourhood
    q = rng.uniform(-8, 8, size=(5, 2))
    p = M.edge_projection(q, edges, 6.0)
    cons = [{"type": "ineq", "fun": (lambda x, i=i, j=j: 6.0 - math.hypot(*(x.reshape(5, 2)[j] - x.reshape(5, 2)[i])))}
            for i, j in edges]
    ref = minimize(lambda x: np.sum((x - q.ravel()) ** 2), q.ravel(), constraints=cons, method="trust-constr",
                   options={"gtol": 1e-12, "xtol": 1e-14, "maxiter": 5000})
    assert np.sum((p - q) ** 2) <= ref.fun + 1e-6
    assert np.sum((p - q) ** 2) == pytest.approx(ref.fun, rel=1e-4)


def test_obstacle_depth_is_the_deepest_disc():
    ob = np.array([[0.0, 0.0, 6.0], [10.0, 0.0, 6.0]])
    d = M.obstacle_depth(np.array([[4.0, 0.0], [0.0, 7.0], [5.0, 0.0], [-1.0, 0.0]]), ob)
    np.testing.assert_allclose(d, [2.0, 0.0, 1.0, 5.0])
    assert M.obstacle_depth(np.zeros((2, 2)), np.zeros((0, 3))).tolist() == [0.0, 0.0]


def _traj(q, edges, obstacles):
    q = np.asarray(q, dtype=float)
    eta_des = np.concatenate([q, np.zeros(q.shape[:-1] + (1,))], axis=-1)
    return {"t": np.arange(len(q)) * 0.1, "eta_des": eta_des, "edges": np.array(edges), "obstacles": np.array(obstacles)}


def test_lower_bound_is_the_larger_relaxation_and_below_a_feasible_placement():
    edges = [(0, 1)]
    ob = [[20.0, 0.0, 6.0]]
    q = [[[0.0, 0.0], [8.0, 0.0]],      # an edge 2 m too long: cost 2 x 1^2
         [[0.0, 0.0], [17.0, 0.0]],     # vessel 1 3 m inside the disc: 9, and the edge 11 m too long: 2 x 5.5^2
         [[0.0, 0.0], [3.0, 0.0]]]      # feasible: 0
    b = M.lower_bound(_traj(q, edges, ob))
    np.testing.assert_allclose(b["edges"], [2.0, 60.5, 0.0], atol=1e-9)
    np.testing.assert_allclose(b["obstacles"], [0.0, 9.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(b["lower"], [2.0, 60.5, 0.0], atol=1e-9)
    assert np.all(b["upper"] >= b["lower"] - 1e-9)
    assert b["upper"][2] == 0.0
    # the placement behind `upper` keeps every constraint, checked here directly
    f = M.feasible_placement(np.array(q[1]), edges, np.array(ob), Radii())
    assert math.hypot(*(f[1] - f[0])) <= 6.0
    assert math.hypot(*(f[1] - [20.0, 0.0])) >= 6.0 and math.hypot(*(f[0] - [20.0, 0.0])) >= 6.0
    assert math.hypot(*(f[1] - f[0])) >= 1.0
    # both vessels inside one disc, pushed apart by it and pulled together by their edge: the projections alternate
    # until all hold
    disc = np.array([[3.0, 0.5, 6.0]])
    f = M.feasible_placement(np.array([[0.0, 0.0], [5.9, 0.0]]), edges, disc, Radii())
    assert math.hypot(*(f[1] - f[0])) <= 6.0
    assert min(math.hypot(*(v - disc[0, :2])) for v in f) >= 6.0


def test_a_successful_episode_never_beats_the_bound():
    """A successful episode's poses keep every constraint, so at every step its squared error is at least the bound."""
    case = suite_mod.make_suite(episodes=1, seed=0, cases=["saturated"], allow_training_seeds=True)[0]
    law = {c.name: c for c in bm.builtin_controllers()}["reference-paper"]
    r = bm.run_episode(case, 0, law, record=True)
    assert r["metrics"]["success"] == 1
    tr = r["traj"]
    b = M.lower_bound(tr, upper=False)
    sq = np.sum(np.asarray(tr["formation_error"]) ** 2, axis=1)
    assert np.all(sq >= b["lower"] - 1e-9)
    assert b["lower"].max() > 1.0  # the bound binds: the paper's formation is infeasible in two phases
    # the bound's RMS over t > 20 s is well below the law's (0.18 against 0.68 m on seed 10000)
    n = np.asarray(tr["formation_error"]).shape[1]
    lb = M.window_rms(np.asarray(tr["t"]), b["lower"], n, 20.0, math.inf)
    assert 0.1 < lb < 0.5 * r["metrics"]["formation_rms"]
    assert M.window_rms(np.asarray(tr["t"]), sq, n, 20.0, math.inf) == pytest.approx(r["metrics"]["formation_rms"], rel=1e-12)


def test_a_controllers_scenario_overrides_merge_with_the_cases():
    case = suite_mod.make_suite(episodes=1, seed=0, cases=["saturated"], allow_training_seeds=True, duration=30.0)[0]
    law = {c.name: c for c in bm.builtin_controllers()}["reference-paper"]
    k = M.margin_controller(law, (0.5, 0.2, 0.5))
    kw, _ = bm.episode_env_kwargs(case, 0, k)
    assert kw["scenario_overrides"]["duration"] == 30.0
    assert kw["scenario_overrides"]["radii"]["R_bar"] == 1.5
    assert "scenario_overrides" in k.interface and "scenario_overrides" not in law.interface
    kw0, _ = bm.episode_env_kwargs(case, 0, law)
    assert kw0["scenario_overrides"] == {"duration": 30.0}


def _rows(spec):
    return [{"case": c, "controller": n, "seed": s, "success": ok, "formation_rms": rms}
            for (c, n), eps in spec.items() for s, (ok, rms) in enumerate(eps)]


def test_pick_refuses_fewer_successes_and_breaks_ties_to_larger_factors():
    grid = ((1.0, 1.0, 1.0), (0.5, 1.0, 1.0), (1.0, 0.2, 1.0), (0.5, 0.2, 1.0))
    name = {f: f"law x{M._ftext(f)}" for f in grid}
    rows = _rows({("a", name[grid[0]]): [(1, 1.0), (1, 1.0)], ("b", name[grid[0]]): [(1, 2.0), (1, 2.0)],
                  ("a", name[grid[1]]): [(1, 0.5), (1, 0.5)], ("b", name[grid[1]]): [(1, 1.5), (1, 1.5)],
                  ("a", name[grid[2]]): [(1, 0.5), (1, 0.5)], ("b", name[grid[2]]): [(1, 1.5), (1, 1.5)],
                  ("a", name[grid[3]]): [(1, 0.1), (1, 0.1)], ("b", name[grid[3]]): [(0, 0.1), (1, 0.1)]})
    f, summary = M.pick(rows, ["a", "b"], "law", grid)
    assert summary[3]["fewer"] == ["b"]  # the lowest RMS, but one success fewer in b: excluded
    assert f == (0.5, 1.0, 1.0)  # ties (1.0 m) with (1, 0.2, 1); the larger sum of factors wins
    assert summary[0]["mean_rms"] == pytest.approx(1.5)
