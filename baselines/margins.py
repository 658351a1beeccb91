"""The law's design margins, and how low the formation error of the paper's cases can go.

    python baselines/margins.py sweep --out baselines/results/margins     # margin factors on training seeds
    python baselines/margins.py bound --out baselines/results/margins     # the kinematic bound beside the laws

Where does the formation error of the paper's cases (0.66-0.68 m for the best laws on the saturated
case) come from? Two readings:

**A kinematic lower bound** (`lower_bound`). At every agent step, no placement of the vessels that keeps
the success constraints (every graph edge at most R_bar_m, no vessel inside an obstacle) is closer to that
step's formation targets than the larger of two relaxations: the targets projected onto the edge
constraints alone (a convex set; Dykstra's alternating projections) and onto the obstacles' exteriors alone
(each vessel radially out of the deepest disc it is in). The targets are the episode's own: they move with
its path variable theta, so with the controller. Vessel dynamics, actuator limits and the pair constraint are
left out, so no controller can go below the bound on its own episode's targets. Alternating projections onto
all three constraints (the pairs' R included) find a feasible placement, whose cost bounds the kinematic
optimum from above.

**The law's design margins** (`design_radii`, `Radii.narrowed`). The law's potentials
(`asv_envs.control.potentials`) push inside bands that end at the constraints: a vessel pair from R_bar = 2 m
in to R = 1 m, an edge from R_m = 5 m out to R_bar_m = 6 m, an obstacle from its radius plus
obstacle_margin = 1 m in to its radius. The barriers sit at the constraints; the bands' widths are design
choices. Factors (f_pair, f_conn, f_obst) in (0, 1] shrink each band toward its barrier (1: the paper's).
They are set as the scenario's design radii (`scenario_overrides`). The law reads them, and so do the
reward's band terms (proximity, stretch, obstacle band), which the benchmark's metrics do not use. The
success constraints (R, R_bar_m, the discs), the observations (they read the detection range only) and the
random fleets' draws are unchanged. Every suite case uses the default radii (`Radii()`; tests/test_margins.py),
so one set of radii serves all.

`sweep` runs the laws with each factor triple of GRID on every suite case and training seeds, and picks
one triple per law by the rule fixed before it ran (baselines/results/margins/PREREGISTRATION.md): among
the triples whose successes are, in every case, at least the unmodified law's, the lowest mean over cases
of the mean formation RMS (t > 20 s); a tie goes to the larger sum of factors. `bound` runs
BOUND_CONTROLLERS (the laws, `reference-paper-margins` and `switched_suite_v6`) on the paper's cases with
trajectories, and writes each one's RMS beside the bound, by phase, and a figure of the error over time.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pathlib
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import benchmark as bm  # noqa: E402
import suite as suite_mod  # noqa: E402

from asv_envs.config import TRANSIENT  # noqa: E402
from asv_envs.metrics import TIME_EPS  # noqa: E402
from asv_envs.task.safety import safety_figures  # noqa: E402
from asv_envs.task.scenario import Radii  # noqa: E402

# (f_pair, f_conn, f_obst), fixed before the sweep ran; (1, 1, 1) is the paper's law
GRID = tuple((p, c, o) for p in (1.0, 0.5) for c in (1.0, 0.2) for o in (1.0, 0.5))
SWEEP_LAWS = ("reference-paper", "reference-tuned")
SWEEP_SEED = 700  # training seeds (below 1000)
SWEEP_EPISODES = 10
# the paper's scenario and its comm and fault cases (the vessel-lost case's bound would need the lost vessel's
# edges and is left out)
BOUND_CASES = ("saturated", "comm-loss", "comm-burst", "gnss-outage", "thrust-loss", "current-step")
# phases of the paper's narrative (spec section 4): the formation's own transient, connectivity, the
# approach, the obstacle passage, the end of the manoeuvre, the static line
BOUND_CONTROLLERS = ("reference-paper", "reference-tuned", "reference-filtered-still", "reference-tuned-predictive",
                     "reference-paper-margins", "switched_suite_v6")
PHASES = ((20.0, 45.0), (45.0, 100.0), (100.0, 130.0), (130.0, 190.0), (190.0, 210.0), (210.0, 250.0))
TOL = 1e-12  # [m] Dykstra's stopping change
MAX_ITER = 100_000


design_radii = bm.design_radii  # `Radii.narrowed` by (f_pair, f_conn, f_obst), as scenario_overrides takes it


margin_controller = bm.with_margins  # `law` with its design radii shrunk by `factors` (law-margins)


def edge_projection(q, edges, length, tol=TOL, max_iter=MAX_ITER):
    """The placement nearest to q (N, 2) with every edge (i, j) at most `length` long: Dykstra's algorithm.

    Each set {p : |p_j - p_i| <= length} is convex, and its projection moves both ends toward each other by
    half the excess, so Dykstra's alternating projections converge to the projection onto their intersection.
    """
    p = np.array(q, dtype=np.float64)
    if all(math.hypot(*(p[j] - p[i])) <= length for i, j in edges):
        return p
    inc = np.zeros((len(edges),) + p.shape)
    for _ in range(max_iter):
        prev = p.copy()
        for k, (i, j) in enumerate(edges):
            y = p + inc[k]
            z = y.copy()
            _shorten(z, i, j, length)
            inc[k] = y - z
            p = z
        if np.max(np.abs(p - prev)) < tol:
            return p
    raise RuntimeError(f"Dykstra's projection did not converge in {max_iter} iterations")


def _shorten(p, i, j, length) -> None:
    """The projection onto {|p_j - p_i| <= length}, in place: both ends move toward each other by half the excess."""
    d = p[j] - p[i]
    n = math.hypot(*d)
    if n > length:
        s = 0.5 * (n - length) / n
        p[i] += s * d
        p[j] -= s * d


def _figures(q, obstacles, edges=()) -> dict:
    """`asv_envs.task.safety.safety_figures` (the success constraints' figures) of planar positions q (N, 2)."""
    q = np.asarray(q, dtype=np.float64)
    adj = np.zeros((len(q), len(q)))
    for i, j in edges:
        adj[i, j] = adj[j, i] = 1.0
    return safety_figures(np.column_stack([q, np.zeros(len(q))]), adj, obstacles)


def obstacle_depth(q, obstacles) -> np.ndarray:
    """Per vessel, how far q (N, 2) lies inside the deepest obstacle disc (K, 3: x, y, radius) [m]; 0 outside."""
    return np.maximum(0.0, -_figures(q, obstacles)["closest_obstacle"])


def feasible_placement(q, edges, obstacles, radii: Radii, iters=2000, slack=1e-9):
    """A placement near q (N, 2) that keeps every constraint, by alternating projections; None if none was found."""
    p = np.array(q, dtype=np.float64)
    ob = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
    for _ in range(iters):
        for i, j in edges:
            _shorten(p, i, j, radii.R_bar_m - slack)
        for i in range(len(p)):
            for j in range(i + 1, len(p)):
                d = p[j] - p[i]
                n = math.hypot(*d)
                if n < radii.R + slack:
                    u = d / n if n > 0 else np.array([1.0, 0.0])
                    s = 0.5 * (radii.R + slack - n)
                    p[i] -= s * u
                    p[j] += s * u
        for x, y, r in ob:
            d = p - [x, y]
            n = np.hypot(d[:, 0], d[:, 1])
            inside = n < r + slack
            p[inside] = np.array([x, y]) + d[inside] / n[inside, None] * (r + slack)
        f = _figures(p, ob, edges)  # the success criteria of `asv_envs.metrics.episode_metrics`
        if not (f["min_pair"] < radii.R or f["max_edge"] > radii.R_bar_m or f["min_clearance"] < 0.0):
            return p
    return None


def lower_bound(traj, radii: Radii | None = None, upper=True) -> dict:
    """Per agent step of a recorded episode, the kinematic bound on the fleet's summed squared formation error.

    Args:
        traj: `benchmark.run_episode(..., record=True)["traj"]` (t, eta_des (T, N, 3), obstacles, edges).
        upper: also find a feasible placement per step (its summed squared error bounds the optimum from above).
    Returns:
        dict of (T,) arrays [m^2]: edges (the edge relaxation), obstacles (the obstacle one), lower (their
        maximum) and, with `upper`, upper (NaN where no feasible placement was found).
    """
    radii = radii or Radii()
    q_all = np.asarray(traj["eta_des"], dtype=np.float64)[:, :, :2]
    edges = [tuple(int(v) for v in e) for e in np.asarray(traj["edges"]).reshape(-1, 2)]
    ob = np.asarray(traj["obstacles"], dtype=np.float64).reshape(-1, 3)
    n_t = len(q_all)
    out = {"edges": np.zeros(n_t), "obstacles": np.zeros(n_t)}
    if upper:
        out["upper"] = np.zeros(n_t)
    for k, q in enumerate(q_all):
        p = edge_projection(q, edges, radii.R_bar_m)
        out["edges"][k] = float(np.sum((p - q) ** 2))
        out["obstacles"][k] = float(np.sum(obstacle_depth(q, ob) ** 2))
        if upper:
            f = feasible_placement(q, edges, ob, radii)
            out["upper"][k] = math.nan if f is None else float(np.sum((f - q) ** 2))
    out["lower"] = np.maximum(out["edges"], out["obstacles"])
    return out


def window_rms(t, sq_sum, n_vessels, lo, hi) -> float:
    """RMS per vessel of a fleet's summed squared error over lo < t <= hi (as `episode_metrics` counts steps)."""
    sel = (t > lo + TIME_EPS) & (t <= hi + TIME_EPS)
    return float(np.sqrt(np.mean(sq_sum[sel]) / n_vessels)) if sel.any() else math.nan


def _law(name: str, factors) -> bm.Controller:
    """The builtin law `name` with design-margin factors (the law itself, unchanged, at (1, 1, 1))."""
    law = {c.name: c for c in bm.builtin_controllers()}[name]
    if tuple(float(f) for f in factors) == (1.0, 1.0, 1.0):
        return dataclasses.replace(law, name=f"{name} x(1, 1, 1)")
    return dataclasses.replace(margin_controller(law, factors), name=f"{name} x{_ftext(factors)}")


def _ftext(factors) -> str:
    return "(" + ", ".join(f"{float(f):g}" for f in factors) + ")"


def pick(rows, cases, law: str, grid=GRID) -> tuple:
    """The rule (module docstring): (picked factors, per-triple summary list)."""
    base = {c: successes(rows, c, f"{law} x(1, 1, 1)") for c in cases}
    summary = []
    for f in grid:
        name = f"{law} x{_ftext(f)}"
        per_case = {c: _mean_rms(rows, c, name) for c in cases}
        succ = {c: successes(rows, c, name) for c in cases}
        fewer = [c for c in cases if succ[c] < base[c]]
        summary.append({"factors": tuple(f), "name": name, "mean_rms": float(np.mean(list(per_case.values()))),
                        "successes": sum(succ.values()), "fewer": fewer, "per_case": per_case,
                        "per_case_successes": succ})
    ok = [s for s in summary if not s["fewer"] and math.isfinite(s["mean_rms"])]
    if not ok:  # e.g. an episode that ended before 20 s has no RMS: keep the law's bands
        return (1.0, 1.0, 1.0), summary
    best = min(ok, key=lambda s: (round(s["mean_rms"], 12), -sum(s["factors"])))
    return best["factors"], summary


def case_rows(rows, case, name, seeds=None, episodes=None) -> list:
    """The episode rows of controller `name` on `case` (only those of `seeds`, if given); with `episodes`, a
    ValueError naming them unless there are that many."""
    out = [r for r in rows if r["case"] == case and r["controller"] == name
           and (seeds is None or int(r["seed"]) in seeds)]
    if episodes is not None and len(out) != episodes:
        raise ValueError(f"{name} has {len(out)} episodes of {case}"
                         + ("" if seeds is None else f" on seeds {sorted(seeds)}"))
    return out


def successes(rows, case, name) -> int:
    return sum(int(r.get("success", 0)) for r in case_rows(rows, case, name))


def cell(rows) -> str:
    """A table cell of episode rows: "mean formation RMS (successes/episodes)"."""
    return f"{np.mean([x['formation_rms'] for x in rows]):.3f} ({sum(int(x['success']) for x in rows)}/{len(rows)})"


def _mean_rms(rows, case, name) -> float:
    v = np.array([r.get("formation_rms", math.nan) for r in case_rows(rows, case, name)], dtype=float)
    return float(np.mean(v)) if v.size and np.all(np.isfinite(v)) else math.nan


def sweep(args) -> int:
    cases = suite_mod.make_suite(episodes=args.episodes, seed=args.seed, allow_training_seeds=True)
    if args.cases:
        cases = [c for c in cases if c.name in args.cases]
    ctrls = [_law(law, f) for law in args.laws for f in GRID]
    t0 = time.perf_counter()
    rows, _ = bm.run(cases, ctrls, workers=args.workers)
    wall = time.perf_counter() - t0
    errors = [r for r in rows if str(r.get("failure", "")).startswith("error")]
    if errors:
        print(f"{len(errors)} episodes crashed, first: {errors[0]['failure']}", file=sys.stderr)
        return 3
    names = [c.name for c in cases]
    lines = [f"# Design-margin sweep on training seeds {args.seed}-{args.seed + args.episodes - 1}", "",
             f"Command: `python baselines/margins.py sweep {' '.join(args.argv)}`; {len(rows)} episodes, {wall:.0f} s.",
             "Factors (f_pair, f_conn, f_obst) shrink the law's pair, connectivity and obstacle bands "
             "(1: the paper's).",
             "The rule: the lowest mean over cases of the mean formation RMS among the triples with, in every case, at "
             "least the unmodified law's successes.", ""]
    picked = {}
    for law in args.laws:
        f, summary = pick(rows, names, law)
        picked[law] = list(f)
        lines += [f"## {law}: picked {_ftext(f)}", "",
                  "| factors | mean RMS over cases [m] | successes | cases with fewer successes than x(1, 1, 1) |",
                  "|---|---|---|---|"]
        for s in summary:
            lines.append(f"| {_ftext(s['factors'])} | {s['mean_rms']:.4f} | "
                         f"{s['successes']}/{len(names) * args.episodes}"
                         f" | {', '.join(s['fewer']) or '-'} |")
        lines += ["", "| case | " + " | ".join(_ftext(s["factors"]) for s in summary) + " |",
                  "|---|" + "---|" * len(summary)]
        for c in names:
            lines.append(f"| {c} | " + " | ".join(f"{s['per_case'][c]:.3f} ({s['per_case_successes'][c]})"
                                                 for s in summary) + " |")
        lines += ["", "Each cell: mean formation RMS [m] (successes).", ""]
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.md").write_text("\n".join(lines))
    (out / "sweep.json").write_text(json.dumps({"picked": picked, "grid": [list(g) for g in GRID], "seed": args.seed,
                                                "episodes": args.episodes, "wall_time_s": wall,
                                                "rows": [{k: r.get(k) for k in ("case", "controller", "seed", "success",
                                                                                "failure", "formation_rms")}
                                                         for r in rows]}, indent=1))
    print("\n".join(lines))
    return 0


def bound(args) -> int:
    cases = suite_mod.make_suite(episodes=args.episodes, seed=args.seed, cases=list(args.cases))
    known = {c.name: c for c in bm.builtin_controllers()}
    want = list(args.controllers)
    pols = {}
    if any(n not in known for n in want):
        pols = {c.name: c for c in bm.discover_policies(args.models, log=lambda *a: None)}
    missing = [n for n in want if n not in known and n not in pols]
    if missing:
        print(f"unknown controller(s) {missing}; builtin: {sorted(known)}", file=sys.stderr)
        return 2
    ctrls = [known.get(n) or pols[n] for n in want]
    t0 = time.perf_counter()
    rows, trajs = bm.run(cases, ctrls, workers=args.workers, record={(c.name, s) for c in cases for s in c.seeds})
    errors = [r for r in rows if str(r.get("failure", "")).startswith("error")]
    if errors:
        print(f"{len(errors)} episodes crashed, first: {errors[0]['failure']}", file=sys.stderr)
        return 3
    windows = ((TRANSIENT, math.inf), *PHASES)
    cells = {}  # (case, controller) -> list of per-episode [(rms, bound) per window]
    for (case, name, seed), tr in trajs.items():
        lb = lower_bound(tr, upper=False)["lower"]
        t = np.asarray(tr["t"])
        err = np.asarray(tr["formation_error"])
        sq, n = np.sum(err ** 2, axis=1), err.shape[1]
        cells.setdefault((case, name), []).append([(window_rms(t, sq, n, lo, hi), window_rms(t, lb, n, lo, hi))
                                                   for lo, hi in windows])
    wall = time.perf_counter() - t0
    heads = ["t > 20 s"] + [f"{lo:g}-{hi:g} s" for lo, hi in PHASES]
    lines = [f"# Formation error against the kinematic lower bound, seeds {args.seed}-{args.seed + args.episodes - 1}",
             "", f"Command: `python baselines/margins.py bound {' '.join(args.argv)}`; {len(rows)} episodes, "
                 f"{wall:.0f} s.",
             "Each cell: the controller's RMS / the bound on its own episodes' targets [m], means over episodes. "
             "No placement keeping the success constraints is closer to the targets than the bound "
             "(`margins.lower_bound`). nan: an episode ended (a constraint broken) before that phase.", "",
             "| case | controller | success | " + " | ".join(heads) + " |", "|---|---|---|" + "---|" * len(heads)]
    for c in cases:
        for k in ctrls:
            eps = cells.get((c.name, k.name))
            if not eps:
                continue
            ok = sum(int(r["success"]) for r in rows if r["case"] == c.name and r["controller"] == k.name)
            a = np.array(eps)  # (episodes, windows, 2)
            lines.append(f"| {c.name} | {k.name} | {ok}/{len(eps)} | "
                         + " | ".join(f"{a[:, w, 0].mean():.3f} / {a[:, w, 1].mean():.3f}" for w in range(len(windows)))
                         + " |")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig_case = cases[0].name
    key = [(fig_case, k.name, args.seed) for k in ctrls if (fig_case, k.name, args.seed) in trajs]
    if key:
        tr = trajs[key[0]]
        b = lower_bound(tr, upper=True)
        n = np.asarray(tr["formation_error"]).shape[1]
        t = np.asarray(tr["t"])
        lo_rms = window_rms(t, b["lower"], n, TRANSIENT, math.inf)
        up_rms = window_rms(t, b["upper"], n, TRANSIENT, math.inf)
        lines += ["", f"On {fig_case}, seed {args.seed}, on the targets of {key[0][1]}'s episode: the bound "
                      f"{lo_rms:.4f} m, a feasible placement found by alternating projections {up_rms:.4f} m "
                      f"(t > 20 s; {int(np.sum(~np.isfinite(b['upper'])))} steps without one): the kinematic optimum "
                      f"lies between them."]
        fig = out / f"bound_{fig_case}.png"
        _figure(trajs, key, b, fig, fig_case, args.seed)
        lines += ["", f"![formation error over time]({fig.name})"]
    (out / "bound.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def _figure(trajs, keys, b, path, case, seed):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4))
    for key in keys:
        tr = trajs[key]
        err = np.asarray(tr["formation_error"])
        ax.plot(tr["t"], np.sqrt(np.mean(err ** 2, axis=1)), lw=1.0, label=key[1])
    t = np.asarray(trajs[keys[0]]["t"])
    n = np.asarray(trajs[keys[0]]["formation_error"]).shape[1]
    ax.fill_between(t, np.sqrt(b["lower"] / n), np.sqrt(np.nan_to_num(b["upper"], nan=0.0) / n), color="0.6",
                    alpha=0.5, lw=0, label="kinematic optimum (between bound and a feasible placement)")
    ax.plot(t, np.sqrt(b["lower"] / n), color="k", lw=1.2, label=f"lower bound (on {keys[0][1]}'s targets)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("RMS over vessels of the formation error [m]")
    ax.set_title(f"{case}, seed {seed}: formation error against the kinematic lower bound")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_xlim(0, t[-1])
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sw = sub.add_parser("sweep", help="the margin factors of GRID on training seeds, and the rule's pick")
    sw.add_argument("--laws", nargs="*", default=list(SWEEP_LAWS))
    sw.add_argument("--seed", type=int, default=SWEEP_SEED)
    sw.add_argument("--episodes", type=int, default=SWEEP_EPISODES)
    sw.add_argument("--cases", nargs="*", default=None, help="case names (default: every suite case)")
    sw.add_argument("--workers", type=int, default=2)
    sw.add_argument("--out", required=True)
    bd = sub.add_parser("bound", help="the laws' formation error beside the kinematic lower bound, by phase")
    bd.add_argument("--controllers", nargs="*", default=list(BOUND_CONTROLLERS))
    bd.add_argument("--cases", nargs="*", default=list(BOUND_CASES))
    bd.add_argument("--seed", type=int, default=suite_mod.EVAL_SEED_BASE)
    bd.add_argument("--episodes", type=int, default=10)
    bd.add_argument("--models", default=str(bm.MODELS_DIR), help="directory of policy files (for policy controllers)")
    bd.add_argument("--workers", type=int, default=2)
    bd.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    args.argv = argv[1:]
    if args.episodes < 1:
        ap.error(f"--episodes must be at least 1, got {args.episodes}")
    if args.cmd == "sweep":
        if not 0 <= args.seed < suite_mod.EVAL_SEED_BASE or args.seed + args.episodes > suite_mod.EVAL_SEED_BASE:
            ap.error(f"sweep seeds must be training seeds (below {suite_mod.EVAL_SEED_BASE})")
        known = {c.name for c in bm.builtin_controllers()}
        bad = [law for law in args.laws if law not in known]
        if bad:
            ap.error(f"unknown law(s) {bad}; known: {sorted(known)}")
        return sweep(args)
    suite = {c.name: c for c in suite_mod.make_suite(episodes=1)}
    unknown = [c for c in args.cases if c not in suite]
    if unknown or not args.cases:
        ap.error(f"unknown or no case(s) {unknown}")
    lost = [c for c in args.cases if any(f.get("kind") == "vessel_lost" for f in suite[c].env_kwargs.get("faults", ()))]
    if lost:
        ap.error(f"case(s) {lost} lose a vessel, whose edges are cut and whose error leaves the RMS: the bound "
                 f"does not model that")
    return bound(args)


if __name__ == "__main__":
    sys.exit(main())
