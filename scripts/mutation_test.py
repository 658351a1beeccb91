#!/usr/bin/env python
"""Mutation testing of asv-envs' kernels and task code: does the test suite notice a planted bug?

Each mutant is one small source edit (a sign, weight, index, clip, comparison, wrap,
rotation, exponent, gain, off-by-one or statistic) that a careful reviewer might plant.
For every mutant the package and its tests are copied to a fresh temporary directory (so
numba compiles the mutated kernels from scratch: no stale cache can hide a mutant and the
worktree's cache is never touched), the snippet is replaced (it must occur exactly once),
and the relevant fast test files run with `pytest -x -q` under a timeout. A mutant whose
tests fail (or time out) is *killed*; one whose tests pass *survived*.

Usage:
    python scripts/mutation_test.py                 # every mutant, table and kill rate
    python scripts/mutation_test.py --only 5        # mutant 5 alone (see --list)
    python scripts/mutation_test.py --list          # the mutants, no runs
    python scripts/mutation_test.py --json out.json # also write the results as JSON
    python scripts/mutation_test.py --only 6 --tests tests/test_rl.py::test_observation_clip_is_applied
    python scripts/mutation_test.py --timeout 600 --no-baseline

Exit code: 0 if every mutant run was killed, 1 if any survived, 2 on a setup error
(a snippet not found exactly once, or the unmutated baseline failing).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]

# test sets, fastest killers first (pytest -x stops at the first failure)
OBS = ["tests/test_observation.py", "tests/test_regressions.py", "tests/test_golden.py"]
PHYS = ["tests/test_golden.py", "tests/test_regressions.py", "tests/test_dynamics.py"]
LAW = ["tests/test_golden.py", "tests/test_control.py", "tests/test_observation.py", "tests/test_regressions.py"]
TASK = ["tests/test_regressions.py", "tests/test_observation.py", "tests/test_golden.py", "tests/test_envs.py"]
POT = ["tests/test_potentials.py", "tests/test_golden.py", "tests/test_control.py"]
REPRO = ["tests/test_regressions.py", "tests/test_reproduce.py"]
RL = ["tests/test_regressions.py", "tests/test_rl.py::test_observation_clip_is_applied"]

# (file, original snippet, mutated snippet, what it plants, test files)
MUTANTS = [
    # ---- the review's planted bugs
    ("asv_envs/sim/fleet_sim.py", "plant = params.vector(sc.mismatch.mass_scale, sc.mismatch.damping_scale)",
     "plant = params.vector(1.0, sc.mismatch.damping_scale)", "mismatch: plant mass scale ignored", PHYS),
    ("asv_envs/task/observation.py", "o[g + L_HEADING] = wrap(psi0 + base[i, 2] * a - psii)",
     "o[g + L_HEADING] = psi0 + base[i, 2] * a - psii", "wrap dropped: observed leader heading error", OBS),
    ("asv_envs/control/law.py", "ep += a0[i] * wrap(pi_ - psi0 - base[i, 2] * a)",
     "ep += a0[i] * (pi_ - psi0 - base[i, 2] * a)", "wrap dropped: leader heading error in z1 (eq. 22)", OBS),
    ("asv_envs/task/observation.py", "        o[S_SIN] = s\n        o[S_COS] = c",
     "        o[S_SIN] = c\n        o[S_COS] = s", "sin and cos of own heading swapped", OBS),
    ("asv_envs/task/observation.py", "for u in range(min(m, lay.n_obstacles)):",
     "for u in range(min(m, lay.n_obstacles - 1)):", "one obstacle slot lost", OBS),
    ("asv_envs/core/actuation.py", "if abs(tau[i, d]) >= limits[d]:", "if abs(tau[i, d]) > limits[d]:",
     "saturation statistic: > for >=", TASK),
    ("asv_envs/adapters/policy_file.py",
     "return np.clip((obs - self.obs_mean) / self._obs_std, -self.clip_obs, self.clip_obs)",
     "return (obs - self.obs_mean) / self._obs_std", "Policy.normalize_obs clip dropped", RL),
    ("asv_envs/tools/reproduce.py", "float(err[t >= 210.0].max()) if np.any(t >= 210.0)",
     "float(err[t >= 210.0].mean()) if np.any(t >= 210.0)", "metric 'max after 210 s' computed as a mean", REPRO),
    # ---- kinematics and plant
    ("asv_envs/core/kinematics.py", "return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))",
     "return a - 2.0 * math.pi * math.floor(a / (2.0 * math.pi))", "wrap to [0, 2 pi) instead of [-pi, pi)", LAW),
    ("asv_envs/core/kinematics.py", "return c * x + s * y, -s * x + c * y", "return c * x - s * y, s * x + c * y",
     "to_body rotates the wrong way (R for R^T)", LAW),
    ("asv_envs/core/kinematics.py", "(m22 * f2 - m32 * f1) / det", "(m22 * f2 + m32 * f1) / det",
     "M^-1: sign of the off-diagonal term", PHYS),
    ("asv_envs/core/dynamics.py", "c23 = m11 * u", "c23 = m22 * u", "Coriolis: wrong mass entry", PHYS),
    ("asv_envs/core/dynamics.py", "d11 = p[5] + p[6] * au + p[7] * u * u", "d11 = p[5] + p[6] * au + p[7] * au",
     "damping: cubic surge term as quadratic", PHYS),
    ("asv_envs/core/dynamics.py", "eta[0] = x + s * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])",
     "eta[0] = x + s * (k1[0] + 2.0 * k2[0] + k3[0] + k4[0])", "RK4 weight of k3 in x", PHYS),
    ("asv_envs/core/dynamics.py", "k4 = _deriv(psi + dt * k3[2], u + dt * k3[3]",
     "k4 = _deriv(psi + h * k3[2], u + dt * k3[3]", "RK4 last stage: half step in psi", PHYS),
    ("asv_envs/core/plant.py", "tau[i, 1] + w1 + bias[i, 1]", "tau[i, 1] + w0 + bias[i, 1]",
     "disturbance: sway gets the surge component", PHYS),
    ("asv_envs/core/disturbances.py", "0.2 * math.sin(0.02 * t - math.pi / 6)", "0.2 * math.sin(0.02 * t + math.pi / 6)",
     "disturbance w(t): phase sign", PHYS),
    ("asv_envs/sim/step.py", "for k in range(cfg.n_inner):", "for k in range(cfg.n_inner - 1):",
     "off-by-one: one inner step missing", PHYS),
    # ---- the law (eqs. 16, 22, 25-27, 29, 31)
    ("asv_envs/control/law.py", "cs[i, ETA_HAT] += dt * (-3.0 * w * ex + c * u - s * v)",
     "cs[i, ETA_HAT] += dt * (-2.0 * w * ex + c * u - s * v)", "observer gain 2 omega for 3 omega", LAW),
    ("asv_envs/control/law.py", "cs[i, ZETA_HAT] += dt * (-w * w * w * bx)", "cs[i, ZETA_HAT] += dt * (-w * w * bx)",
     "observer: omega^2 for omega^3", LAW),
    ("asv_envs/control/law.py", "nu_c[i, 1] = (-k1v * q[i, 1] / nq - s * sx + c * sy) / a_s",
     "nu_c[i, 1] = (-k1v * q[i, 1] / nq + s * sx + c * sy) / a_s", "eq. (25): R^T sign", LAW),
    ("asv_envs/control/law.py", "g0 = -k2u * z2x / nz - a_s * q[i, 0] - cs[i, ZETA_HAT] + cs[i, NUCD_HAT]",
     "g0 = -k2u * z2x / nz - a_s * q[i, 0] + cs[i, ZETA_HAT] + cs[i, NUCD_HAT]", "eq. (29): sign of zeta_hat", LAW),
    ("asv_envs/control/law.py", "k2 * _sig(x2 / gam, rho2)", "k2 * _sig(x2 / gam, rho1)", "TD exponent rho1 for rho2", LAW),
    ("asv_envs/control/law.py", "q[i, 1] = z1[i, 1] - s * zx + c * zy", "q[i, 1] = z1[i, 1] + s * zx + c * zy",
     "q = z1 + R^T z3: rotation sign", LAW),
    ("asv_envs/control/law.py", "k = 2.0 * repulsive_factor(dx * dx + dy * dy, rad, rad + margin)",
     "k = repulsive_factor(dx * dx + dy * dy, rad, rad + margin)", "obstacle potential weight 2 dropped", LAW),
    ("asv_envs/control/law.py", "return theta + dt * (u_s - vartheta)",
     "return theta + dt * (u_s + vartheta)", "eq. (27): theta_dot sign", LAW),
    ("asv_envs/control/law.py", "vt1 = vartheta + dt * (-lam * (vartheta + mu * acc))", "vt1 = vartheta + dt * (-lam * (vartheta - mu * acc))",
     "eq. (27): vartheta sign of the formation term", LAW),
    ("asv_envs/control/law.py", "ex += adj[i, j] * (rx - (base[i, 0] - base[j, 0]) * a)",
     "ex += adj[i, j] * (rx - (base[j, 0] - base[i, 0]) * a)", "eq. (22): offset difference reversed", LAW),
    ("asv_envs/control/potentials.py", "return 4.0 * (Rb2 - R2) * (s - Rb2) / (d * d * d)",
     "return 4.0 * (Rb2 - R2) * (s - Rb2) / (d * d)", "collision gradient exponent", POT),
    ("asv_envs/control/potentials.py", "if s <= R_m * R_m or s >= R_bar_m * R_bar_m:",
     "if s <= R_m or s >= R_bar_m * R_bar_m:", "connectivity band: R_m for R_m^2", POT),
    # ---- guidance
    ("asv_envs/task/guidance.py", "-0.006 * (t - 210.0)", "0.006 * (t - 210.0)", "a_dot sign in 200-210 s", LAW),
    ("asv_envs/task/guidance.py", "yp = pp[3] + a * pp[5] * cs * pp[7]", "yp = pp[3] + a * pp[5] * cs * pp[6]",
     "path tangent: wrong normal component", OBS),
    ("asv_envs/task/guidance.py", "eta_des[i, 1] = y0 + base[i, 1] * a", "eta_des[i, 1] = y0 + base[i, 0] * a",
     "formation target: x offset in y", TASK),
    # ---- observation
    ("asv_envs/task/observation.py", "o[off + O_NEIGHBOUR] = adj[i, j]", "o[off + O_NEIGHBOUR] = 1.0",
     "is-neighbour flag always set", OBS),
    ("asv_envs/task/observation.py", "if dist[v] < dist[best]:", "if dist[v] > dist[best]:",
     "slots farthest first", OBS),
    ("asv_envs/task/observation.py", "if adj[i, j] != 0.0 or dd < det:", "if adj[i, j] != 0.0 and dd < det:",
     "other vessels: neighbours only when in range", OBS),
    ("asv_envs/task/observation.py", "o[f] = min(max(o[f], -OBS_CLIP), OBS_CLIP)", "o[f] = o[f]",
     "observation clip dropped", OBS),
    ("asv_envs/task/observation.py", "o[S_POSE_RATE + 2] = wrap(psii - eta_prev[i, 2]) / dt",
     "o[S_POSE_RATE + 2] = (psii - eta_prev[i, 2]) / dt", "heading-rate wrap dropped", OBS),
    ("asv_envs/task/observation.py", "rx, ry = to_body(c, s, base[i, 0] * adot, base[i, 1] * adot)",
     "rx, ry = to_body(c, s, base[i, 0] * a, base[i, 1] * a)", "offset rate uses a for a_dot", OBS),
    # ---- reward, safety, actuation
    ("asv_envs/task/reward.py", "out.terms[2, b, i] = -w[2] * (EFFORT_CAP if effort > EFFORT_CAP else effort)",
     "out.terms[2, b, i] = -w[2] * effort", "effort cap dropped", TASK),
    ("asv_envs/task/reward.py", "path_err = abs((st.theta[b] - theta0[b]) / agent_dt - u_s) / u_s",
     "path_err = abs((st.theta[b] - theta0[b]) / agent_dt - u_s)", "path term not relative", TASK),
    ("asv_envs/task/safety.py", "                if adj[i, j] != 0.0:\n                    stats[i, ST_MAX_EDGE]",
     "                if adj[i, j] == 0.0:\n                    stats[i, ST_MAX_EDGE]", "longest edge over non-edges", TASK),
    ("asv_envs/core/actuation.py",
     "tau[i, d] = clip(clip(tau_ref[i, d], limits[d]) + action[i, d] * residual_scale[d] * action_scale[d],",
     "tau[i, d] = clip(tau_ref[i, d] + action[i, d] * residual_scale[d] * action_scale[d],",
     "residual added before the clip of tau_ref", TASK),
    ("asv_envs/core/actuation.py", "stats[i, effort_col] += e * e / (3.0 * n_inner)",
     "stats[i, effort_col] += e * e / n_inner", "effort: sum over DOFs, not mean", TASK),
]


def mutant_dicts():
    return [{"id": k, "file": f, "original": o, "mutated": m, "what": w, "tests": t}
            for k, (f, o, m, w, t) in enumerate(MUTANTS)]


def _copy_tree(dst: pathlib.Path):
    """The package, its tests and what they read (training scripts, shipped policies, docs), no caches."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".pytest_cache", "*.nbi", "*.nbc")
    for name in ("asv_envs", "tests", "scripts", "training", "baselines", "docs"):
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, dst / name, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        if (ROOT / name).exists():
            shutil.copy2(ROOT / name, dst / name)


def check_mutant(m) -> str | None:
    """None if the mutant applies (its snippet occurs exactly once), else the reason."""
    src = (ROOT / m["file"]).read_text()
    n = src.count(m["original"])
    return None if n == 1 else f"original snippet found {n} times in {m['file']}"


def run_one(m, timeout: float, python: str, tests=None) -> dict:
    """Apply mutant m (None: the baseline) in a fresh copy and run its tests; returns the record.

    The baseline runs `tests` (default: the union of every mutant's test files).
    """
    if m is not None:
        tests = m["tests"]
    elif tests is None:
        tests = sorted({t for x in MUTANTS for t in x[4]})
    with tempfile.TemporaryDirectory(prefix="asv_mut_") as tmp:
        tmp = pathlib.Path(tmp)
        _copy_tree(tmp)
        if m is not None:
            path = tmp / m["file"]
            src = path.read_text()
            path.write_text(src.replace(m["original"], m["mutated"], 1))
        env = dict(os.environ, PYTHONPATH=str(tmp), NUMBA_NUM_THREADS=os.environ.get("NUMBA_NUM_THREADS", "1"),
                   NUMBA_CACHE_DIR=str(tmp / ".numba_cache"), PYTHONDONTWRITEBYTECODE="1")
        cmd = [python, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests]
        t0 = time.time()
        try:
            p = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True, timeout=timeout)
            rc, out = p.returncode, p.stdout + p.stderr
        except subprocess.TimeoutExpired as e:
            rc, out = "timeout", (e.stdout or b"").decode(errors="replace") if isinstance(e.stdout, bytes) else (e.stdout or "")
        wall = time.time() - t0
    failed = [ln.split(" - ")[0].replace("FAILED ", "").replace("ERROR ", "")
              for ln in out.splitlines() if ln.startswith(("FAILED ", "ERROR "))]
    status = "survived" if rc == 0 else "killed"
    rec = {"status": status, "returncode": rc, "seconds": round(wall, 1), "killed_by": failed[:3],
           "tail": out.strip().splitlines()[-1] if out.strip() else ""}
    if m is not None:
        rec.update({k: m[k] for k in ("id", "file", "what")})
    return rec


def table(results) -> str:
    rows = [f"{'id':>3}  {'status':8}  {'s':>5}  {'file':32}  what / killed by"]
    for r in results:
        by = r["killed_by"][0] if r["killed_by"] else ("timeout" if r["returncode"] == "timeout" else "")
        rows.append(f"{r['id']:>3}  {r['status']:8}  {r['seconds']:>5}  {r['file'][9:]:32}  {r['what']}"
                    + (f"  [{by}]" if by else ""))
    killed = sum(r["status"] == "killed" for r in results)
    rows.append(f"kill rate: {killed}/{len(results)} = {100.0 * killed / max(len(results), 1):.1f} %")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", type=int, action="append", help="run only mutant N (repeatable)")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--json", metavar="PATH", help="write the results as JSON (updated after every mutant)")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per mutant run (default 600)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the unmutated run of every test set")
    ap.add_argument("--tests", nargs="+", metavar="NODE", help="run these test files / node ids instead of each "
                    "mutant's own set (e.g. to see whether one test alone kills a mutant)")
    ap.add_argument("--python", default=sys.executable)
    args = ap.parse_args(argv)
    muts = mutant_dicts()
    if args.list:
        for m in muts:
            print(f"{m['id']:>3}  {m['file']:36} {m['what']}")
        return 0
    bad = [(m["id"], why) for m in muts if (why := check_mutant(m))]
    if bad:
        for k, why in bad:
            print(f"mutant {k}: {why}", file=sys.stderr)
        return 2
    if args.only:
        unknown = [k for k in args.only if not 0 <= k < len(muts)]
        if unknown:
            print(f"--only: no mutant {unknown}; 0..{len(muts) - 1}", file=sys.stderr)
            return 2
        muts = [muts[k] for k in args.only]
    if args.tests:
        muts = [dict(m, tests=list(args.tests)) for m in muts]
    if not args.no_baseline:
        base = run_one(None, args.timeout * 2, args.python, sorted({t for m in muts for t in m["tests"]}))
        print(f"baseline: {base['tail']} ({base['seconds']} s)", flush=True)
        if base["status"] != "survived":
            print("the unmutated tests fail; fix them first:", base["killed_by"], file=sys.stderr)
            return 2
    results = []
    for m in muts:
        r = run_one(m, args.timeout, args.python)
        results.append(r)
        print(f"[{m['id']:>2}] {r['status']:8} {r['seconds']:>6.1f} s  {m['what']}", flush=True)
        if args.json:
            pathlib.Path(args.json).write_text(json.dumps({"results": results, "complete": False}, indent=1))
    print(table(results))
    if args.json:
        killed = sum(r["status"] == "killed" for r in results)
        pathlib.Path(args.json).write_text(json.dumps(
            {"results": results, "complete": True, "killed": killed, "total": len(results),
             "kill_rate": killed / max(len(results), 1)}, indent=1))
    return 0 if all(r["status"] == "killed" for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
