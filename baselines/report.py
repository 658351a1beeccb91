"""Benchmark report: the tables, CSV files and figures of a controller benchmark run.

    python baselines/report.py baselines/results               # regenerate results.md, summary.csv, bars_*.png
    python baselines/report.py baselines/results --out /tmp/r  # the same into another directory
    python baselines/report.py baselines/results --no-plots

`baselines/benchmark.py` runs the episodes and writes ``episodes.csv`` and ``run.json``;
everything else in its output directory is derived from those two files by the
functions here, so a report can be rebuilt (or its format changed) without running an
episode: the cases and controllers (names, descriptions, case filters) come from
run.json, the per-episode metrics from episodes.csv. ``trajectories_<case>.png`` are
re-plotted only if the run saved ``trajectories.npz`` (--save-trajectories or
--record-all); otherwise the existing figures are kept.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import pathlib
import platform
import sys

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import suite as suite_mod

from asv_envs.metrics import TRANSIENT

METRICS = {  # name: (label, unit, aggregate shown in the table)
    "success": ("success", "-", "mean"),
    "formation_rms": (f"formation error RMS, t > {TRANSIENT:g} s", "m", "mean"),
    "formation_max": (f"formation error max, t > {TRANSIENT:g} s", "m", "mean"),
    "path_speed_error": ("mean |theta_dot - u_s|", "1/s", "mean"),
    "closest_pair": ("closest vessel pair", "m", "min"),
    "closest_obstacle": ("closest obstacle clearance", "m", "min"),
    "longest_edge": ("longest graph edge", "m", "max"),
    "effort": ("control effort mean (tau/limit)^2", "-", "mean"),
    "saturation": ("fraction of time saturated", "-", "mean"),
}


# ----------------------------------------------------------------------------- CSV

def _parse_csv_value(v: str):
    if v == "":
        return ""
    for f in (int, float):
        try:
            return f(v)
        except ValueError:
            pass
    return v


EPISODE_COLUMNS = ["case", "controller", "seed", "n_vessels", "success", "failure", "duration", "terminated",
                   *[k for k in METRICS if k != "success"], "wall_s",
                   "switch_sides"]  # a switch's per-vessel sides, space-separated (empty for other controllers)


def write_episodes_csv(rows, path):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=EPISODE_COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: _fmt_csv(r.get(k, "")) for k in EPISODE_COLUMNS})


def _fmt_csv(v):
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    return v


def summarise(rows, cases, controllers) -> list:
    """Per case x controller: n, successes and mean/std/median/min/max of every metric (finite values only).

    Combinations a controller does not run (`Controller.runs`) have no row."""
    out = []
    for c in cases:
        for k in controllers:
            if not k.runs(c):
                continue
            sel = [r for r in rows if r["case"] == c.name and r["controller"] == k.name]
            s = {"case": c.name, "controller": k.name, "episodes": len(sel),
                 "successes": int(sum(r.get("success", 0) for r in sel)),
                 "errors": sum(1 for r in sel if str(r.get("failure", "")).startswith("error")),
                 "failures": ";".join(sorted({r["failure"] for r in sel if r.get("failure")}))}
            for m in METRICS:
                v = np.array([_num(r.get(m, math.nan)) for r in sel], dtype=np.float64)
                fin = v[np.isfinite(v)]
                s[f"{m}_n"] = int(fin.size)
                for agg, fn in (("mean", np.mean), ("std", np.std), ("median", np.median), ("min", np.min), ("max", np.max)):
                    s[f"{m}_{agg}"] = float(fn(fin)) if fin.size else (math.inf if m == "closest_obstacle" and v.size else math.nan)
            out.append(s)
    return out


def _num(v):
    """A metric value of a row; an empty CSV cell (a crashed episode read back) is NaN."""
    return math.nan if v == "" else v


def write_summary_csv(summary, path):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(summary[0]))
        w.writeheader()
        for s in summary:
            w.writerow({k: _fmt_csv(v) for k, v in s.items()})


def _f(x, nd=3):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    if isinstance(x, float) and math.isinf(x):
        return "∞" if x > 0 else "-∞"
    if abs(x) >= 1000:
        return f"{x:.3g}"
    return f"{x:.{nd}f}"


def markdown_tables(summary, cases, controllers) -> str:
    """The main table (per case x controller) and a compact pivot of success and formation RMS."""
    lines = ["| case | controller | success | formation RMS [m] mean ± std (median) | formation max [m] mean | "
             "path speed err [1/s] | closest pair [m] min | closest obstacle [m] min | longest edge [m] max | "
             "effort mean | saturated | failures |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in summary:
        rms = (f"{_f(s['formation_rms_mean'])} ± {_f(s['formation_rms_std'])} ({_f(s['formation_rms_median'])})"
               + (f" (n={s['formation_rms_n']})" if s["formation_rms_n"] != s["episodes"] else ""))
        lines.append(
            f"| {s['case']} | {s['controller']} | {s['successes']}/{s['episodes']} | {rms} | {_f(s['formation_max_mean'])} | "
            f"{_f(s['path_speed_error_mean'])} | {_f(s['closest_pair_min'])} | {_f(s['closest_obstacle_min'])} | "
            f"{_f(s['longest_edge_max'])} | {_f(s['effort_mean'])} | {_f(s['saturation_mean'], 2)} | "
            f"{s['failures'] or '–'} |")
    by = {(s["case"], s["controller"]): s for s in summary}
    piv = ["| case | " + " | ".join(k.name for k in controllers) + " |", "|---|" + "---|" * len(controllers)]
    for c in cases:
        cells = []
        for k in controllers:
            s = by.get((c.name, k.name))
            if s is None:  # this controller does not run this case
                cells.append("–")
                continue
            cells.append(f"{s['successes']}/{s['episodes']}, {_f(s['formation_rms_mean'])} ({_f(s['formation_rms_median'])})")
        piv.append(f"| {c.name} | " + " | ".join(cells) + " |")
    return ("### Success and formation error RMS after 20 s [m]\n\nEach cell: successful episodes / episodes, "
            "formation RMS mean over episodes (median). Failed episodes count in both; an episode that ends "
            "before 20 s has no formation figure (n in the full table).\n\n" + "\n".join(piv)
            + "\n\n### All metrics\n\n" + "\n".join(lines) + "\n")


def plot_bars(summary, cases, controllers, out_dir) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by = {(s["case"], s["controller"]): s for s in summary}
    files = []
    x = np.arange(len(cases))
    wdt = 0.8 / max(1, len(controllers))
    colors = plt.get_cmap("tab10")
    for m, (label, unit, agg) in METRICS.items():
        fig, ax = plt.subplots(figsize=(max(7, 1.2 * len(cases)) + 2.2, 3.6))
        for j, k in enumerate(controllers):
            none = {"successes": math.nan, "episodes": 1, f"{m}_{agg}": math.nan, f"{m}_std": math.nan}  # not run
            cell = [by.get((c.name, k.name), none) for c in cases]
            if m == "success":
                vals = [s["successes"] / max(1, s["episodes"]) for s in cell]
                errs = None
            else:
                vals = [s[f"{m}_{agg}"] for s in cell]
                errs = [s[f"{m}_std"] for s in cell] if agg == "mean" else None
            vals = [v if math.isfinite(v) else np.nan for v in vals]
            ax.bar(x + (j - (len(controllers) - 1) / 2) * wdt, vals, wdt, yerr=errs, capsize=2, label=k.name,
                   color=colors(j % 10))
        if m in ("formation_rms", "formation_max", "effort"):
            ax.set_yscale("log")
        if m == "closest_pair":
            ax.axhline(1.0, color="k", lw=0.8, ls="--")
        if m == "longest_edge":
            ax.axhline(6.0, color="k", lw=0.8, ls="--")
        if m == "closest_obstacle":
            ax.axhline(0.0, color="k", lw=0.8, ls="--")
        ax.set_xticks(x, [c.name for c in cases], rotation=20)
        what = {"mean": "mean ± std over episodes", "min": "worst episode (min)", "max": "worst episode (max)"}[agg]
        ax.set_title(f"{label} [{unit}]" + ("" if m == "success" else f" — {what}"), fontsize=10)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
        ax.grid(axis="y", alpha=0.3)
        fig.tight_layout()
        f = pathlib.Path(out_dir) / f"bars_{m}.png"
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(f.name)
    return files


def plot_trajectories(trajs, case_name, seed, controllers, out_dir):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sel = [(k, trajs[(case_name, k.name, seed)]) for k in controllers if (case_name, k.name, seed) in trajs]
    if not sel:
        return None
    ncol = min(4, len(sel))
    nrow = math.ceil(len(sel) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 3.6 * nrow), squeeze=False)
    cmap = plt.get_cmap("tab10")
    for ax, (k, tr) in zip(axes.ravel(), sel):
        eta, des = tr["eta"], tr["eta_des"]
        for (ox, oy, r) in tr["obstacles"]:
            ax.add_patch(plt.Circle((ox, oy), r, color="0.6", alpha=0.6))
        lead = des.mean(axis=1)
        ax.plot(lead[:, 0], lead[:, 1], color="0.3", lw=0.8, ls=":")
        for i in range(eta.shape[1]):
            ax.plot(eta[:, i, 0], eta[:, i, 1], color=cmap(i % 10), lw=0.9)
            ax.plot(eta[-1, i, 0], eta[-1, i, 1], "o", color=cmap(i % 10), ms=3)
            ax.plot(des[-1, i, 0], des[-1, i, 1], "x", color="k", ms=4)
        for i, j in tr["edges"]:
            ax.plot(eta[-1, [i, j], 0], eta[-1, [i, j], 1], color="k", lw=0.5)
        rms = tr["formation_error"][tr["t"] > TRANSIENT + 1e-6]
        rms = float(np.sqrt(np.mean(rms ** 2))) if rms.size else math.nan
        ax.set_title(f"{k.name}\nRMS {rms:.3f} m, t_end {tr['t'][-1]:.0f} s", fontsize=8)
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(sel):]:
        ax.axis("off")
    fig.suptitle(f"case {case_name}, seed {seed}: x-y [m] (dots: final poses, x: final targets, black lines: graph, dotted: target centroid)", fontsize=9)
    fig.tight_layout()
    f = pathlib.Path(out_dir) / f"trajectories_{case_name}.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    return f.name


def save_trajectories(trajs, path):
    flat = {}
    for (case, ctrl, seed), tr in trajs.items():
        for k, v in tr.items():
            flat[f"{case}/{ctrl}/{seed}/{k}"] = v
    np.savez_compressed(path, **flat)


def _jsonable(x):
    if dataclasses.is_dataclass(x) and not isinstance(x, type):  # ControlParams, LOSParams
        return dataclasses.asdict(x)
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


def short_commit(commit: str) -> str:
    """A 40-hex commit as its first 12 digits; anything else (e.g. "unknown (not a git checkout)") whole."""
    return commit[:12] if len(commit) == 40 and all(c in "0123456789abcdefABCDEF" for c in commit) else commit


def code_version() -> dict:
    """Git commit of the checkout and whether asv_envs/ differs from it (results depend on the env's semantics)."""
    import subprocess

    root = HERE.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "asv_envs"], cwd=root, capture_output=True, text=True,
                               check=True).stdout.strip()
        return {"commit": commit, "asv_envs_modified": bool(dirty)}
    except (OSError, subprocess.CalledProcessError):
        given = os.environ.get("ASV_ENVS_COMMIT", "").strip()  # a run from `git archive <commit>` names it
        if given:
            return {"commit": given, "asv_envs_modified": None,
                    "commit_source": "ASV_ENVS_COMMIT: the run's directory was not a git checkout"}
        return {"commit": "unknown (not a git checkout)", "asv_envs_modified": None}


def machine_info() -> dict:
    cpu = platform.processor() or ""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}


def read_episodes_csv(path) -> list:
    """The rows of an episodes.csv (numbers parsed back: ints, floats with inf/nan; empty cells stay "")."""
    with open(path, newline="") as f:
        return [{k: _parse_csv_value(v) for k, v in r.items()} for r in csv.DictReader(f)]


def load_trajectories(path) -> dict:
    """{(case, controller, seed): traj} of a trajectories.npz written by `save_trajectories`."""
    out: dict = {}
    with np.load(path) as z:
        for key in z.files:
            parts = key.split("/")  # case/controller/seed/array; a controller name may hold "/"
            case, ctrl, seed, k = parts[0], "/".join(parts[1:-2]), int(parts[-2]), parts[-1]
            out.setdefault((case, ctrl, seed), {})[k] = z[key]
    return out


def verify_phrase(tol: float) -> str:
    """How re-run reused episodes were compared (`benchmark.py --verify-tol`): results.md and the run's log."""
    return "identical metrics" if not tol else f"metrics within {tol:g} (relative above 1, absolute below)"


def results_header(command, wall, machine, n_episodes, n_errors, version, cases, controllers, reused=0,
                   reused_from=None, verified=0, verify_tol=0.0) -> str:
    """The head of results.md: command, wall time, machine, code version, the case and controller lists."""
    if isinstance(reused_from, (list, tuple)):
        reused_from = "`, `".join(str(x) for x in reused_from)
    return (f"# Controller benchmark results\n\nCommand: `{command}`  \n"
            f"Wall time: {wall:.0f} s on {machine['cores']} cores ({machine['cpu']}), {n_episodes} episodes, "
            f"{n_errors} errors"
            + (f" ({reused} episodes reused from `{reused_from}`, whose case and controller definitions are "
               f"unchanged; {verified} of them re-run with "
               + verify_phrase(verify_tol) + "; the wall time is this run's)"
               if reused else "")
            + f". Code: commit {short_commit(version['commit'])}"
            + (f" ({version['commit_source']})" if version.get("commit_source") else "")
            + (" with local changes in asv_envs/" if version["asv_envs_modified"] else "")
            + (f" (at the start; {short_commit(version['changed_during_run']['commit'])}"
               f"{' with local changes in asv_envs/' if version['changed_during_run'].get('asv_envs_modified') else ''}"
               " at the end)" if version.get("changed_during_run") else "")
            + f".\n\nCases:\n\n{suite_mod.case_table(cases)}\n\nControllers:\n\n"
            + "\n".join(f"- `{k.name}`: {k.description}" for k in controllers) + "\n\n")


def results_markdown(header, tables, figures) -> str:
    return header + tables + "\n" + "\n".join(f"![{f}]({f})" for f in figures) + "\n"


@dataclasses.dataclass(frozen=True)
class ControllerInfo:
    """What the report needs of a controller (as run.json records it): name, description, case filter."""

    name: str
    description: str = ""
    cases: tuple | None = None

    def runs(self, case) -> bool:
        return self.cases is None or getattr(case, "name", case) in self.cases


def load_run(run_dir):
    """(run.json dict, cases as suite.Case, controllers as ControllerInfo, episode rows) of a benchmark output."""
    run_dir = pathlib.Path(run_dir)
    info = json.loads((run_dir / "run.json").read_text())
    cases = [suite_mod.Case(**{**c, "init_jitter": tuple(c["init_jitter"]) if c.get("init_jitter") is not None else None})
             for c in info["cases"]]
    controllers = [ControllerInfo(k["name"], k.get("description", ""),
                                  tuple(k["cases"]) if k.get("cases") is not None else None) for k in info["controllers"]]
    return info, cases, controllers, read_episodes_csv(run_dir / "episodes.csv")


def regenerate(run_dir, out=None, plots=True) -> dict:
    """Rebuild summary.csv, results.md and (with `plots`) the figures of a benchmark output from its
    episodes.csv and run.json, into `out` (default: run_dir). Runs no episode. Returns the paths written."""
    run_dir = pathlib.Path(run_dir)
    out = pathlib.Path(out) if out is not None else run_dir
    out.mkdir(parents=True, exist_ok=True)
    info, cases, controllers, rows = load_run(run_dir)
    summary = summarise(rows, cases, controllers)
    write_summary_csv(summary, out / "summary.csv")
    tables = markdown_tables(summary, cases, controllers)
    figures = list(info.get("figures", []))
    written = {"summary": out / "summary.csv", "results": out / "results.md", "figures": []}
    if plots:
        written["figures"] += plot_bars(summary, cases, controllers, out)
        npz = run_dir / "trajectories.npz"
        trajs = load_trajectories(npz) if npz.is_file() else {}
        by_name = {c.name: c for c in cases}
        for f in figures:
            name = f[len("trajectories_"):-len(".png")] if f.startswith("trajectories_") and f.endswith(".png") else None
            if name in by_name and trajs:
                g = plot_trajectories(trajs, name, by_name[name].seeds[0], controllers, out)
                written["figures"] += [g] if g else []
    header = results_header(info["command"], info["wall_time_s"], info["machine"], len(rows), info.get("errors", 0),
                            info["code"], cases, controllers, reused=info.get("reused_episodes", 0),
                            reused_from=info.get("reused_from"), verified=len(info.get("verified_reruns") or ()),
                            verify_tol=info.get("verify_tol", 0.0))
    (out / "results.md").write_text(results_markdown(header, tables, figures))
    if out.resolve() != run_dir.resolve():  # the figures results.md links and this call did not redraw
        import shutil

        for f in figures:
            if f not in written["figures"] and (run_dir / f).is_file():
                shutil.copy2(run_dir / f, out / f)
    return written


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", help="a benchmark output directory (episodes.csv and run.json)")
    p.add_argument("--out", default=None, help="write here instead of run_dir")
    p.add_argument("--no-plots", action="store_true", help="tables only")
    args = p.parse_args(argv)
    w = regenerate(args.run_dir, args.out, plots=not args.no_plots)
    print(f"wrote {w['results']}, {w['summary']}, {len(w['figures'])} figures")
    return 0


if __name__ == "__main__":
    sys.exit(main())
