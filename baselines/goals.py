"""A controller against the better of the paper's and the tuned law, case by case, from a benchmark run.

    python baselines/goals.py baselines/results gains_suite
    python baselines/goals.py baselines/results gains_suite_v4 --comm-goal     # the communication and fault cases
    python baselines/goals.py baselines/results switched_suite_v5 --comm-goal --fault-cost   # ... and their cost
    python baselines/goals.py baselines/results baselines/results/heldout_30000 switched_suite_v5 --ci --plot ci.png

Reads the run's summary.csv. Per case the *better law* is whichever of reference-paper and
reference-tuned has the lower mean formation RMS (t > 20 s). The goals (the training issue's):
the controller's mean over cases at least 10 % below the better laws' mean, no case more than
5 % worse, and no case with fewer successful episodes than any of the laws compared (the most
successes among them, which need not be the better law's). Cases the controller did not run are
listed and left out of the means. `--comm-goal` checks the issue's other goal instead: in the
communication and fault cases (COMM_CASES), every case at least 25 % below the *best analytic law*
(`ANALYTIC_LAWS`: the paper's and the tuned law, each also with link prediction and with dead reckoning,
the filter-controller, its rule-based schedule, `switched_laws`, the switch between the tuned and the
paper's law on measurement quality, and `reference-paper-margins`, the paper's law with a narrower pair
band), with no fewer successes than any of them; `--all-laws` takes the same laws in every case.
`--margin-laws` (with either) adds `MARGIN_LAWS`: the predictive, dead-reckoning and filter laws on the same
narrowed bands (`benchmark.MARGIN_LAWS`), a stronger set. `--fault-cost` (with
`--comm-goal`) adds what each fault costs: every such case is the saturated case plus its fault on the same
seeds, so the paired difference of a controller's RMS with and without the fault is the fault's cost to it,
and where the best law pays nothing for a fault the -25 % bound lies below that law's RMS without any fault.

`--ci` also reads the run's episodes.csv and gives each case's change a 95 % interval: a percentile
bootstrap over the seeds, resampled in pairs (the controller's and the law's episode of one seed stay
together, as the benchmark runs every controller on the same seeds), of the ratio of the two mean RMS,
with the better law as chosen on the whole sample. The suite mean's interval resamples the seeds jointly
across cases. The interval takes the seeds on which both RMS are finite (an episode that ended before
20 s has none); where those are fewer than the seeds that ran the table says "k of N seeds", while the
change itself is still of the summary's means. A 10-seed block gives wide intervals: a case whose interval
straddles +5 % is not shown to be more than 5 % worse, nor shown not to be, and a percentile bootstrap on
few seeds tends to be narrower than its nominal level. Several runs give a table each; `--plot` draws
every case's change and interval and the suite mean's, one marker per run.

`--pool` reads several runs as one sample instead, one table: their episodes are pooled (a case, controller
and seed in two runs is refused, as is a case or controller defined differently in two runs, or, within a
case, the compared controllers run on different seeds; other controllers are left out) and each case's
summary is recomputed from them by the benchmark's `report.summarise`; everything above then applies to the
pooled seeds. `--rename OLD=NEW` reads a controller
of a run under another name (a candidate's, in its own test), and the output says so:

    python baselines/goals.py --pool RUN1 RUN2 switched_suite_v6 --ci --rename switched_suite_v5_mid_gains_waves=switched_suite_v6
"""

from __future__ import annotations

import argparse
import csv
import math
import pathlib
import re
import sys
import types

import numpy as np

LAWS = ("reference-paper", "reference-tuned")
ANALYTIC_LAWS = ("reference-paper", "reference-tuned", "reference-predictive", "reference-tuned-predictive",
                 "reference-dead-reckoning", "reference-tuned-dead-reckoning", "reference-filtered",
                 "reference-filtered-still", "switched_laws", "reference-paper-margins")
# --margin-laws: the other law families on the margins too (benchmark.MARGIN_LAWS), a stronger comparator set
MARGIN_LAWS = ("reference-predictive-margins", "reference-dead-reckoning-margins", "reference-filtered-margins",
               "reference-filtered-still-margins")
COMM_CASES = ("comm-loss", "comm-burst", "gnss-outage", "thrust-loss", "vessel-lost", "current-step")
FAULT_BASE = "saturated"  # every COMM_CASE is this case plus its fault, on the same seeds (suite.py)
# laws the benchmark runs only where their addition acts: on the saturated case, whose links are perfect and
# whose fixes all arrive, each is the law named here (tests/test_benchmark_reuse.py checks it on one episode)
SAME_WITHOUT_FAULT = {"reference-predictive": "reference-paper", "reference-tuned-predictive": "reference-tuned",
                      "reference-dead-reckoning": "reference-paper", "reference-tuned-dead-reckoning": "reference-tuned",
                      "reference-predictive-margins": "reference-paper-margins",
                      "reference-dead-reckoning-margins": "reference-paper-margins"}
OTHER_FLEET = ("vessel-lost",)  # its formation RMS leaves the lost vessel out (asv_envs.metrics): not FAULT_BASE's fleet
CI_LEVEL, CI_RESAMPLES, CI_SEED = 0.95, 10_000, 0  # --ci: a 95 % interval from 10,000 resamples, a fixed RNG seed


def paired_interval(mine, law, level: float = CI_LEVEL, resamples: int = CI_RESAMPLES, seed: int = CI_SEED):
    """Percentile bootstrap interval of mean(mine) / mean(law) - 1 over the seeds, resampled in pairs.

    mine, law: (S,) per-seed values, or (C, S) for C cases on the same S seeds (the ratio is then of the
    means over cases and seeds, the suite mean's, and a resample takes whole seeds across every case).
    """
    a, b = np.asarray(mine, dtype=np.float64), np.asarray(law, dtype=np.float64)
    if a.shape != b.shape or a.ndim not in (1, 2) or a.shape[-1] < 2:
        raise ValueError(f"need paired (S,) or (C, S) values with S >= 2 seeds, got shapes {a.shape} and {b.shape}")
    if not (np.isfinite(a).all() and np.isfinite(b).all() and (b > 0).all()):
        raise ValueError("the paired values must be finite and the law's positive")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    idx = np.random.default_rng(seed).integers(0, a.shape[-1], size=(resamples, a.shape[-1]))
    a2, b2 = a.reshape(-1, a.shape[-1]), b.reshape(-1, b.shape[-1])
    ratio = a2[:, idx].mean(axis=(0, 2)) / b2[:, idx].mean(axis=(0, 2)) - 1.0
    lo, hi = np.quantile(ratio, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return float(lo), float(hi)


EPISODE_KEYS = ("case", "controller", "seed")


def by_seed(episode_rows, column: str, parse=float) -> dict:
    """{(case, controller): {seed: parse(cell)}} of one column of `report.read_episodes_csv` rows (or of rows
    as read); ValueError naming the columns missing."""
    out = {}
    for r in episode_rows:
        missing = [c for c in (*EPISODE_KEYS, column) if c not in r]
        if missing:
            raise ValueError(f"episodes.csv lacks the columns {missing}")
        out.setdefault((str(r["case"]), str(r["controller"])), {})[int(r["seed"])] = parse(r[column])
    return out


def _number(v) -> float:
    return math.nan if v == "" else float(v)  # an empty cell: an episode without the figure


def _success(v) -> bool:
    if str(v) not in ("0", "1"):  # parsed (read_episodes_csv) or as read
        raise ValueError(f"episodes.csv: success must be 0 or 1, got {v!r}")
    return str(v) == "1"


def sign_test(a: int, b: int) -> float:
    """Two-sided exact sign test of a discordant pairs one way against b the other (p = 1 with none)."""
    n, k = a + b, min(a, b)
    return min(1.0, 2.0 * sum(math.comb(n, i) for i in range(k + 1)) / 2.0 ** n) if n else 1.0


def successes_by_seed(episode_rows) -> dict:
    """{(case, controller): {seed: success (bool)}}; ValueError without the column or with a value but 0/1."""
    return by_seed(episode_rows, "success", _success)


def per_seed(episode_rows) -> dict:
    """{(case, controller): {seed: formation_rms}} (an empty cell: NaN); ValueError naming a missing column."""
    return by_seed(episode_rows, "formation_rms", _number)


def add_intervals(res: dict, controller: str, episode_rows) -> dict:
    """`res` (from `compare`) with, for each case run, the paired-bootstrap interval of its change ("ci"; None
    with fewer than two seeds on which both the controller's and the law's RMS are finite), the number of those
    seeds ("ci_seeds", of "n_seeds": the seeds either ran) and the suite mean's interval ("mean_ci", on the
    seeds finite in every case: "mean_ci_seeds"). "seeds": the (first, last) seed the controller ran."""
    eps, done = per_seed(episode_rows), successes_by_seed(episode_rows)
    mine = [s for (c, k), v in eps.items() if k == controller for s in v]
    res["seeds"] = (min(mine), max(mine)) if mine else None
    pairs = []
    for r in res["rows"]:
        if not r["ran"]:
            continue
        me, law = eps.get((r["case"], controller), {}), eps.get((r["case"], r["law"]), {})
        ok = {s for s in set(me) & set(law) if math.isfinite(me[s]) and math.isfinite(law[s])}
        seeds = sorted(ok)
        r["ci_seeds"], r["n_seeds"] = len(seeds), len(set(me) | set(law))
        r["ci"] = paired_interval([me[s] for s in seeds], [law[s] for s in seeds]) if len(seeds) >= 2 else None
        a, b = done.get((r["case"], controller), {}), done.get((r["case"], r["most_ok_law"]), {})
        both = set(a) & set(b)  # the seeds the controller fails and the law with the most successes completes, and back
        r["discordant"] = (sum(1 for s in both if b[s] and not a[s]), sum(1 for s in both if a[s] and not b[s]))
        pairs.append((ok, me, law))
    common = sorted(set.intersection(*(ok for ok, _, _ in pairs))) if pairs else []
    res["mean_ci_seeds"] = len(common)
    res["mean_ci"] = (paired_interval([[me[s] for s in common] for _, me, _ in pairs],
                                      [[law[s] for s in common] for _, _, law in pairs]) if len(common) >= 2 else None)
    return res


def comparators(comm_goal=False, all_laws=False, margin_laws=False, against=None) -> tuple:
    """The laws a reading compares with: `LAWS`; every analytic law (`ANALYTIC_LAWS`) with comm_goal or all_laws;
    and with margin_laws `MARGIN_LAWS` as well (which needs one of the two); with `against`, that one controller
    alone (e.g. a learned controller's previous version), which takes none of the others."""
    if against is not None:
        if comm_goal or all_laws or margin_laws:
            raise ValueError("against compares with one named controller: give none of comm_goal, all_laws, margin_laws")
        return (against,)
    if margin_laws and not (comm_goal or all_laws):
        raise ValueError("margin_laws widens the comparison with every analytic law: give comm_goal or all_laws")
    return (ANALYTIC_LAWS + (MARGIN_LAWS if margin_laws else ())) if comm_goal or all_laws else LAWS


def add_fault_cost(res: dict, controller: str, episode_rows, base: str = FAULT_BASE, laws=ANALYTIC_LAWS) -> dict:
    """`res` (from `compare` on COMM_CASES) with each case's cost of its fault: for the case's best law and for
    the controller, the mean RMS without the fault (the `base` case's episodes on the seeds both ran and
    finished; a law of SAME_WITHOUT_FAULT not run there takes that law's), its "cost" (the mean of the paired
    differences with minus without) and the seeds used. "best_base": the analytic law with the lowest mean
    RMS on `base` and that RMS (the floor the -25 % goal is set against once a law pays nothing for the fault),
    among `laws`."""
    eps = per_seed(episode_rows)

    def cost(case, who):
        src = who if (base, who) in eps else SAME_WITHOUT_FAULT.get(who)
        with_, without = eps.get((case, who), {}), eps.get((base, src), {})
        seeds = [s for s in sorted(set(with_) & set(without)) if math.isfinite(with_[s]) and math.isfinite(without[s])]
        if not seeds:
            return {"from": src, "seeds": 0, "without": math.nan, "cost": math.nan}
        return {"from": src, "seeds": len(seeds), "without": float(np.mean([without[s] for s in seeds])),
                "cost": float(np.mean([with_[s] - without[s] for s in seeds]))}

    for r in res["rows"]:
        if r["ran"]:
            r["law_fault"], r["fault"] = cost(r["case"], r["law"]), cost(r["case"], controller)
    means = {k: float(np.mean(v)) for (c, k), d in eps.items() if c == base
             for v in [[x for x in d.values() if math.isfinite(x)]] if v}
    found = [(m, k) for k, m in means.items() if k in laws]
    res["best_base"] = min(found)[::-1] if found else None
    res["base"] = means.get(controller, math.nan)
    return res


def fault_markdown(res: dict, controller: str) -> str:
    """The table of `add_fault_cost`, with what the -25 % goal asks of each case against the saturated floor."""
    lines = [f"Each case without its fault is `{FAULT_BASE}` on the same seeds; the goal's bound is 0.75 x the best law's RMS.",
             "", f"| case | best law | its RMS with the fault / without [m] | the fault's cost to it [m] | the goal's bound [m] "
                 f"| {controller} with / without [m] | its fault's cost [m] |", "|---|---|---|---|---|---|---|"]
    below = []
    floor = res.get("best_base")
    for r in res["rows"]:
        if not r["ran"]:
            lines.append(f"| {r['case']} | - | - | - | - | not run | - |")
            continue
        lf, f = r["law_fault"], r["fault"]
        via = "" if lf["from"] == r["law"] else f" (without: {lf['from']})"
        bound = 0.75 * r["law_rms"]
        lines.append(f"| {r['case']} | {r['law']}{via} | {r['law_rms']:.3f} / {lf['without']:.3f} | {lf['cost']:+.3f} | "
                     f"{bound:.3f} | {r['rms']:.3f} / {f['without']:.3f} | {f['cost']:+.3f} |")
        if floor is not None and bound < floor[1] and r["case"] not in OTHER_FLEET:
            below.append(f"{r['case']} ({100 * (bound / floor[1] - 1):+.1f} %)")
    if floor is not None:
        mine = res["base"]
        lines += ["", f"The best analytic law without any fault ({FAULT_BASE}): {floor[0]}, {floor[1]:.3f} m"
                      + (f"; {controller} there: {mine:.3f} m ({100 * (mine / floor[1] - 1):+.1f} %)."
                         if math.isfinite(mine) else "."),
                  "- cases whose goal bound is below that floor (there the goal asks for more than removing the fault's "
                  "cost): " + (", ".join(below) or "none")]
        other = [r["case"] for r in res["rows"] if r["ran"] and r["case"] in OTHER_FLEET]
        if other:
            lines.append(f"- not set against it: {', '.join(other)} (its RMS leaves the lost vessel out)")
    return "\n".join(lines)


def _rms(row, missing=math.nan) -> float:
    """A summary row's mean formation RMS; `missing` for a NaN or infinite one, ValueError for text or an empty cell."""
    try:
        v = float(row["formation_rms_mean"])
    except ValueError:
        raise ValueError(f"summary.csv: formation_rms_mean of {row['case']} / {row['controller']} is not a number: "
                         f"{row['formation_rms_mean']!r}") from None
    return v if math.isfinite(v) else missing


def clearance_quantiles(values) -> tuple:
    """(least, 5th percentile (numpy's linear), median) of the finite values; NaNs without any."""
    v = [float(x) for x in values if math.isfinite(float(x))]
    return tuple(float(x) for x in (np.min(v), *np.quantile(v, [0.05, 0.5]))) if v else (math.nan,) * 3


def clearance(episode_rows, controller: str, laws=LAWS) -> list:
    """Per case of the run (with obstacles), each of `laws` and `controller`'s least obstacle clearance over its
    episodes, the 5th percentile (numpy's linear) and the median [m]: [(case, {name: (min, p5, median)})]."""
    eps = by_seed(episode_rows, "closest_obstacle", _number)
    out = []
    for case in dict.fromkeys(c for c, _ in eps):
        got = {k: clearance_quantiles(eps[(case, k)].values()) for k in (*laws, controller)
               if any(math.isfinite(v) for v in eps.get((case, k), {}).values())}  # (inf: no obstacle there)
        if controller in got:
            out.append((case, got))
    return out


def clearance_markdown(rows, controller: str, laws=LAWS) -> str:
    names = [*laws, controller]
    lines = ["Obstacle clearance over each case's episodes [m]: least / 5th percentile / median.", "",
             "| case | " + " | ".join(names) + " | lowest median |", "|---|" + "---|" * (len(names) + 1)]
    for case, got in rows:
        cells = [" / ".join(f"{x:.3f}" for x in got[k]) if k in got else "-" for k in names]
        low = min(got, key=lambda k: got[k][2])
        lines.append(f"| {case} | " + " | ".join(cells) + f" | {low} |")
    below = [case for case, got in rows if len(got) > 1 and all(got[controller][2] < got[k][2] for k in got if k != controller)]
    lines += ["", f"- cases where {controller}'s median is below every law's: {', '.join(below) or 'none'}"]
    return "\n".join(lines)


def compare(summary_rows, controller: str, laws=LAWS, cases=None) -> dict:
    """The controller against the better of `laws` in each case (every case of the run, or `cases`)."""
    by = {(r["case"], r["controller"]): r for r in summary_rows}
    cases = [c for c in dict.fromkeys(r["case"] for r in summary_rows) if cases is None or c in cases]
    out, mine, best = [], [], []
    for c in cases:
        found = [by[(c, k)] for k in laws if (c, k) in by]
        me = by.get((c, controller))
        if not found or me is None:
            out.append({"case": c, "ran": False})
            continue
        law = min(found, key=lambda r: _rms(r, missing=math.inf))  # a law without a finite RMS is not the better one
        most = max(found, key=lambda r: int(r["successes"]))  # the first of the laws with the most successes
        lr, cr = _rms(law), _rms(me)
        out.append({"case": c, "ran": True, "law": law["controller"], "law_rms": lr, "law_ok": int(law["successes"]),
                    "most_ok": int(most["successes"]), "most_ok_law": most["controller"],
                    "rms": cr, "ok": int(me["successes"]), "episodes": int(me["episodes"]),
                    "change": (cr - lr) / lr if lr > 0 else math.nan})
        if math.isfinite(cr) and math.isfinite(lr):
            mine.append(cr)
            best.append(lr)
    ran = [r for r in out if r["ran"]]
    mean_me = sum(mine) / len(mine) if mine else math.nan
    mean_law = sum(best) / len(best) if best else math.nan
    return {"rows": out, "mean": mean_me, "mean_law": mean_law,
            "mean_change": (mean_me - mean_law) / mean_law if mean_law else math.nan,
            "worst_change": max((r["change"] for r in ran if math.isfinite(r["change"])), default=math.nan),
            "fewer_successes": [r["case"] for r in ran if r["ok"] < r["most_ok"]],
            "unfinished": [r["case"] for r in ran if not math.isfinite(r["rms"])]}


def _p(p: float) -> str:
    return "< 0.01" if p < 0.01 else f"= {p:.2f}"


def _interval(ci, k=None, n=None) -> str:
    text = "-" if ci is None else f"{100 * ci[0]:+.1f} % to {100 * ci[1]:+.1f} %"
    return text + (f" ({k} of {n} seeds)" if k is not None and k < n else "")


def markdown(res: dict, controller: str, comm_goal: bool = False, against: str | None = None) -> str:
    """The table, the means and the issue's goals (none with `against`: a comparison of two controllers)."""
    ci = "mean_ci" in res  # add_intervals ran
    lines = [f"| case | {'against' if against else 'better law'} | its RMS [m], successes | {controller} RMS [m], successes | change |"
             + (f" {100 * CI_LEVEL:g} % interval |" if ci else ""), "|---|---|---|---|---|" + ("---|" if ci else "")]
    for r in res["rows"]:
        if not r["ran"]:
            lines.append(f"| {r['case']} | - | - | not run | - |" + (" - |" if ci else ""))
            continue
        most = (f" ({r['most_ok_law']}: {r['most_ok']}/{r['episodes']})" if r["most_ok"] > r["law_ok"] else "")
        lines.append(f"| {r['case']} | {r['law']} | {r['law_rms']:.3f}, {r['law_ok']}/{r['episodes']}{most} | "
                     f"{r['rms']:.3f}, {r['ok']}/{r['episodes']} | {100 * r['change']:+.1f} % |"
                     + (f" {_interval(r['ci'], r['ci_seeds'], r['n_seeds'])} |" if ci else ""))
    done = not res["unfinished"]  # a case without the controller's RMS cannot be shown within any bound
    goals = [("mean over cases at least 10 % lower", res["mean_change"] <= -0.10),
             ("no case more than 5 % worse", res["worst_change"] <= 0.05 and done),
             ("no case with fewer successes", not res["fewer_successes"])]
    if comm_goal:
        goals = [("every case at least 25 % lower than the best analytic law", res["worst_change"] <= -0.25 and done),
                 ("no case with fewer successes", not res["fewer_successes"])]
    if against:
        goals = []
    lines.append("")
    lines.append(f"Mean over cases: {res['mean']:.3f} m against {res['mean_law']:.3f} m ({100 * res['mean_change']:+.1f} %); "
                 f"worst case {100 * res['worst_change']:+.1f} %; fewer successes in: "
                 f"{', '.join(res['fewer_successes']) or 'none'}."
                 + (f" No finite RMS of {controller} (left out of the means and the worst case) in: "
                    f"{', '.join(res['unfinished'])}." if res["unfinished"] else ""))
    lines += [f"- {'met' if ok else 'NOT met'}: {g}" for g, ok in goals]
    if ci:
        ran = [r for r in res["rows"] if r["ran"] and r["ci"] is not None]
        bound = -0.25 if comm_goal else 0.0 if against else 0.05
        lines += ["", f"Paired bootstrap over the seeds ({CI_RESAMPLES} resamples): the mean over cases "
                      f"{_interval(res['mean_ci'])}" + (f" (on the {res['mean_ci_seeds']} seeds finite in every case)"
                                                         if res["mean_ci"] is not None else
                                                         " (fewer than two seeds are finite in every case)") + ".",
                  f"- interval wholly above {100 * bound:+g} %: {', '.join(r['case'] for r in ran if r['ci'][0] > bound) or 'none'}",
                  f"- interval straddling {100 * bound:+g} %: "
                  f"{', '.join(r['case'] for r in ran if r['ci'][0] <= bound <= r['ci'][1]) or 'none'}"]
        odd = [r for r in res["rows"] if r["ran"] and sum(r.get("discordant", (0, 0)))]
        lines.append("- successes, seeds failed where the law with the most completes against the other way (exact "
                     "sign test): " + ("; ".join(f"{r['case']} {r['discordant'][0]} to {r['discordant'][1]} against "
                                                 f"{r['most_ok_law']} (p {_p(sign_test(*r['discordant']))})" for r in odd)
                                        or "none"))
    return "\n".join(lines)


def _read(path: pathlib.Path) -> list:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def evaluate(run: pathlib.Path, controller: str, comm_goal=False, all_laws=False, ci=False, fault_cost=False,
             clearances=False, margin_laws=False, against=None) -> dict:
    """`compare` (and, with ci, `add_intervals`; with fault_cost, `add_fault_cost`; with clearances, `clearance`
    of the paper's and the tuned law as "clearance") of one benchmark run directory; SystemExit naming the problem."""
    try:
        rows = _read(run / "summary.csv")
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise SystemExit(f"{run}: not a benchmark run with a readable summary.csv ({err})") from None

    def episodes():
        from report import read_episodes_csv

        try:
            return read_episodes_csv(run / "episodes.csv")
        except (OSError, UnicodeDecodeError, csv.Error, TypeError, ValueError) as err:  # (a ragged row: TypeError)
            raise SystemExit(f"{_episode_flags(ci, fault_cost, clearances)}: {run}/episodes.csv is not readable "
                             f"({type(err).__name__}: {err})") from None

    return _analyse(rows, episodes, f"{run}/summary.csv", f"{run}/episodes.csv", controller, comm_goal, all_laws, ci,
                    fault_cost, clearances, margin_laws, against)


def _episode_flags(ci, fault_cost, clearances) -> str:
    return "/".join(f for f, on in (("--ci", ci), ("--fault-cost", fault_cost), ("--clearance", clearances)) if on)


def _analyse(rows, episodes, summary_name, episodes_name, controller, comm_goal, all_laws, ci, fault_cost,
             clearances, margin_laws=False, against=None) -> dict:
    """`evaluate` on summary rows and a callable giving the episode rows (read only if a flag needs them)."""
    need = {"case", "controller", "formation_rms_mean", "successes"}
    if not rows or not need <= set(rows[0]):
        raise SystemExit(f"{summary_name} lacks the columns {sorted(need - set(rows[0] if rows else ()))}")
    if not any(r["controller"] == controller for r in rows):
        raise SystemExit(f"{controller!r} is not in {summary_name}; controllers: "
                         f"{sorted({r['controller'] for r in rows})}")
    if against is not None and (against == controller or not any(r["controller"] == against for r in rows)):
        raise SystemExit(f"--against {against!r}: " + ("the controller itself" if against == controller else
                                                       f"not in {summary_name}"))
    if margin_laws and not any(r["controller"] in MARGIN_LAWS for r in rows):
        raise SystemExit(f"--margin-laws: none of the margin laws {list(MARGIN_LAWS)} is in {summary_name}")
    try:
        res = compare(rows, controller, laws=comparators(comm_goal, all_laws, margin_laws, against),
                      cases=COMM_CASES if comm_goal else None)
    except ValueError as err:
        raise SystemExit(f"{summary_name}: {err}") from None
    if not any(r["ran"] for r in res["rows"]):
        raise SystemExit(f"{summary_name}: no case of this comparison has both {controller!r} and a law to compare with"
                         + (f" (--comm-goal: the cases {list(COMM_CASES)})" if comm_goal else ""))
    if ci or fault_cost or clearances:
        eps = episodes()
        try:
            if ci:
                res = add_intervals(res, controller, eps)
            if fault_cost:
                res = add_fault_cost(res, controller, eps, laws=comparators(comm_goal, all_laws, margin_laws))
            if clearances:
                res["clearance"] = clearance(eps, controller)
        except (ValueError, TypeError) as err:
            raise SystemExit(f"{_episode_flags(ci, fault_cost, clearances)}: {episodes_name}: {err}") from None
    return res


def parse_rename(text: str) -> tuple:
    """An argparse type: "OLD=NEW", two controller names."""
    old, sep, new = text.partition("=")
    if not sep or not old or not new or "=" in new or old == new:
        raise argparse.ArgumentTypeError(f"expected OLD=NEW, two different controller names, got {text!r}")
    return old, new


def _definition(record: dict, renamed: bool) -> dict:
    """What must agree for one name in two runs: a case's record but its seeds; a controller's kind, interface
    (control_params at their defaults left out, as `--reuse` compares) and case filter, and the sha256 digests its
    description names (the files it runs; not its path, which a copied folder changes), but for a record that was
    renamed (its digests differ by construction: the caller said it is the same controller)."""
    if "seeds" in record:
        return {k: v for k, v in record.items() if k != "seeds"}
    from benchmark import _without_defaults

    out = {k: _without_defaults(record).get(k) for k in ("kind", "interface", "cases")}
    out["sha256"] = None if renamed else re.findall(r"sha256 ([0-9a-f]+)", record.get("description", ""))
    return out


def _same(a: dict, b: dict) -> bool:
    """Two controller `_definition`s agree (a renamed record's digests, None, agree with any)."""
    if a.keys() != b.keys() or any(a[k] != b[k] for k in a if k != "sha256"):
        return False
    return a["sha256"] is None or b["sha256"] is None or a["sha256"] == b["sha256"]


def pool(runs, names, renames=()) -> tuple:
    """(summary rows, episode rows) of the controllers `names` in several benchmark runs taken as one sample, the
    summary recomputed from the pooled episodes by `report.summarise`; renames: (old, new) controller names
    applied in every run (before `names` selects). Other controllers are left out.

    SystemExit if a run is not readable, a rename names no controller, a case or a controller is defined
    differently in two runs, the same case, controller and seed is in two runs, or, in one case, two controllers
    ran on different seeds (the comparison is paired)."""
    from report import ControllerInfo, load_run, summarise

    mapping = dict(renames)
    if len(mapping) < len(renames) or set(mapping) & set(mapping.values()):
        raise SystemExit(f"--rename: each old name once, and no name both old and new: {list(renames)}")
    used, cases, ctrls, seen, rows = set(), {}, {}, {}, []
    for run in runs:
        try:
            info, _, _, eps = load_run(run)
        except (OSError, UnicodeDecodeError, csv.Error, KeyError, TypeError, ValueError) as err:
            raise SystemExit(f"--pool: {run} is not a readable benchmark run (run.json, episodes.csv): "
                             f"{type(err).__name__}: {err}") from None
        for c in info["cases"]:
            d = _definition(c, False)
            if cases.setdefault(c["name"], (d, run))[0] != d:
                raise SystemExit(f"--pool: case {c['name']!r} is defined differently in {cases[c['name']][1]} and {run}")
        for k in info["controllers"]:
            name = mapping.get(k["name"], k["name"])
            used.update({k["name"]} & set(mapping))
            if name not in names:
                continue
            d = _definition(k, k["name"] in mapping)
            first = ctrls.setdefault(name, (d, run, k))
            if not _same(first[0], d):
                raise SystemExit(f"--pool: controller {name!r} is defined differently in {first[1]} and {run}")
            if first[0]["sha256"] is None and d["sha256"] is not None:  # the digests to hold the later runs to
                ctrls[name] = (d, run, k)
        for r in eps:
            r = {**r, "controller": mapping.get(r["controller"], r["controller"])}
            if r["controller"] not in names:
                continue
            key = (r["case"], r["controller"], int(r["seed"]))
            if key in seen:
                raise SystemExit(f"--pool: {key[0]} / {key[1]} / seed {key[2]} is in both {seen[key]} and {run}: "
                                 "a seed would count twice")
            seen[key] = run
            rows.append(r)
    unused = sorted(set(mapping) - used)
    if unused:
        raise SystemExit(f"--rename: no run has a controller named {unused}")
    seeds = {}
    for case, ctrl, s in seen:
        seeds.setdefault(case, {}).setdefault(ctrl, set()).add(s)
    for case, by in seeds.items():
        ref = next(iter(by))
        for ctrl, ss in by.items():
            if ss != by[ref]:
                raise SystemExit(f"--pool: in {case}, {ctrl} ran on {len(ss)} seeds and {ref} on {len(by[ref])}, "
                                 f"not the same seeds ({sorted(ss ^ by[ref])[:5]} ...): the comparison is paired")
    case_list = [types.SimpleNamespace(name=name) for name in cases if name in seeds]  # summarise reads the name
    infos = [ControllerInfo(n, k.get("description", ""), tuple(k["cases"]) if k.get("cases") is not None else None)
             for n, (_, _, k) in ctrls.items()]
    return summarise(rows, case_list, infos), rows


def evaluate_pooled(runs, controller: str, renames=(), comm_goal=False, all_laws=False, ci=False, fault_cost=False,
                    clearances=False, margin_laws=False, against=None) -> dict:
    """`evaluate` on the pooled sample of `runs` (`pool`); "pooled": the runs and the renames."""
    rows, eps = pool(runs, (controller, *comparators(comm_goal, all_laws, margin_laws, against)), renames)
    res = _analyse(rows, lambda: eps, "the pooled summary", "the pooled episodes", controller, comm_goal, all_laws,
                   ci, fault_cost, clearances, margin_laws, against)
    res["pooled"] = {"runs": [str(r) for r in runs], "renames": [f"{a}={b}" for a, b in renames]}
    return res


MEAN_ROW = "mean over cases"


def plot_rows(results: dict) -> tuple:
    """(row labels, {run label: [(row, change, interval or None), ...]}) of `plot`: every case any run ran, then
    the suite mean; changes and intervals in per cent."""
    cases = list(dict.fromkeys(r["case"] for res in results.values() for r in res["rows"] if r["ran"]))
    rows = [*cases, MEAN_ROW]
    out = {}
    for label, res in results.items():
        by = {r["case"]: (r["change"], r.get("ci")) for r in res["rows"] if r["ran"]}
        by[MEAN_ROW] = (res["mean_change"], res.get("mean_ci"))
        out[label] = [(i, 100 * ch, None if ci is None else (100 * ci[0], 100 * ci[1]))
                      for i, name in enumerate(rows) if name in by for ch, ci in [by[name]] if math.isfinite(ch)]
    return rows, out


def plot(results: dict, controller: str, path: pathlib.Path, comm_goal: bool = False) -> None:
    """Each case's change and the suite mean's, with their intervals, one marker per run ({run label: res
    with intervals}); a hollow marker has no interval (fewer than two paired finite seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, data = plot_rows(results)
    k = len(data)
    fig, ax = plt.subplots(figsize=(8.0, 0.28 * len(rows) * max(1, k) ** 0.5 + 1.3))
    for j, (label, pts) in enumerate(data.items()):
        color = f"C{j % 10}"
        ys = [i + (j - (k - 1) / 2) * 0.22 for i, _, _ in pts]
        for y, (_, x, ci) in zip(ys, pts):
            if ci is not None:
                ax.plot(ci, (y, y), color=color, lw=1)
        ax.scatter([x for _, x, ci in pts if ci is not None], [y for y, (_, _, ci) in zip(ys, pts) if ci is not None],
                   s=16, color=color, label=label, zorder=3)
        ax.scatter([x for _, x, ci in pts if ci is None], [y for y, (_, _, ci) in zip(ys, pts) if ci is None],
                   s=16, facecolors="none", edgecolors=color, zorder=3)
    for x, style, name in ((0.0, "-", None), (-25.0 if comm_goal else 5.0, "--", "a case's bound"),
                           (None if comm_goal else -10.0, ":", "the mean's goal")):
        if x is not None:
            ax.axvline(x, color="k" if name is None else "tab:red", ls=style, lw=0.8, label=name)
    ax.axhline(len(rows) - 1.5, color="0.6", lw=0.6)
    ax.set_yticks(range(len(rows)), rows)
    ax.invert_yaxis()
    ax.set_xlabel(f"change of formation RMS against the {'best analytic' if comm_goal else 'better'} law [%]")
    ax.set_title(f"{controller}, {100 * CI_LEVEL:g} % paired-bootstrap intervals over the seeds", fontsize=9)
    ax.grid(axis="x", alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, loc="lower center", ncol=2, frameon=False)
    legend_in = 0.16 * math.ceil(len(labels) / 2) + 0.1  # [inch] below the axes for the legend's rows
    fig.tight_layout(rect=(0.0, legend_in / fig.get_figheight(), 1.0, 1.0))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def check_plot_path(path: pathlib.Path) -> None:
    """SystemExit unless matplotlib can write a figure to `path` (an existing, writable directory; a known type)."""
    import os

    from matplotlib.figure import Figure

    kinds = Figure().canvas.get_supported_filetypes()
    if path.suffix.lstrip(".").lower() not in kinds:
        raise SystemExit(f"--plot {path}: give a file name ending in one of {sorted('.' + x for x in kinds)}")
    if path.is_dir():
        raise SystemExit(f"--plot {path}: is a directory")
    if not path.parent.is_dir():
        raise SystemExit(f"--plot: the directory {path.parent} does not exist")
    if not os.access(path.parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise SystemExit(f"--plot {path}: not writable")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=pathlib.Path, nargs="+", metavar="RUN",
                    help="benchmark output directories (their summary.csv); each gets its own table")
    ap.add_argument("controller")
    ap.add_argument("--comm-goal", action="store_true",
                    help="the communication and fault cases against the best analytic law (predictive included)")
    ap.add_argument("--all-laws", action="store_true",
                    help="every case against the best of every analytic law (ANALYTIC_LAWS), not only the paper's "
                         "and the tuned law")
    ap.add_argument("--margin-laws", action="store_true",
                    help="with --all-laws or --comm-goal: also the laws of MARGIN_LAWS (the predictive, dead-reckoning "
                         "and filter laws on the narrowed bands)")
    ap.add_argument("--against", default=None, metavar="CONTROLLER",
                    help="compare with this one controller of the run instead of the laws (e.g. a previous version; "
                         "no goals are read, intervals against 0 %%)")
    ap.add_argument("--fault-cost", action="store_true",
                    help=f"with --comm-goal: each case's cost of its fault to the best law and to the controller, "
                         f"against the case without it ({FAULT_BASE}, same seeds), from the run's episodes.csv")
    ap.add_argument("--clearance", action="store_true",
                    help="also every case's obstacle clearance (least, 5th percentile, median) for the controller and the "
                         "paper's and the tuned law, from the run's episodes.csv")
    ap.add_argument("--ci", action="store_true",
                    help=f"also a {100 * CI_LEVEL:g} %% paired-bootstrap interval of each case's change and of the mean "
                         "over cases, from the run's episodes.csv")
    ap.add_argument("--pool", action="store_true",
                    help="take the runs as one sample (their episodes pooled, each case's summary recomputed from them; "
                         "a seed in two runs, a case or controller defined differently, or unpaired seeds are refused): "
                         "one table")
    ap.add_argument("--rename", type=parse_rename, action="append", default=[], metavar="OLD=NEW",
                    help="with --pool: read the controller OLD of any run as NEW (the same controller under another "
                         "name, e.g. a candidate's in its own test); listed in the output")
    ap.add_argument("--plot", type=pathlib.Path, default=None, metavar="PNG",
                    help="also draw each case's change and interval, one marker per run, to this file (needs --ci)")
    args = ap.parse_args(argv)
    if args.comm_goal and args.all_laws:
        raise SystemExit("--comm-goal already compares against every analytic law; give one of the two")
    if args.margin_laws and not (args.all_laws or args.comm_goal):
        raise SystemExit("--margin-laws widens the comparison with every analytic law: give --all-laws or --comm-goal")
    if args.against is not None and (args.comm_goal or args.all_laws or args.margin_laws):
        raise SystemExit("--against compares with one controller: give none of --comm-goal, --all-laws, --margin-laws")
    if args.fault_cost and not args.comm_goal:
        raise SystemExit("--fault-cost is of the communication and fault cases: give --comm-goal as well")
    if args.rename and not args.pool:
        raise SystemExit("--rename applies to --pool: give --pool as well")
    if args.plot is not None and not args.ci:
        raise SystemExit("--plot draws the intervals: give --ci as well")
    if args.plot is not None:
        check_plot_path(args.plot)
    real = [r.resolve() for r in args.runs]
    twice = sorted({str(r) for r, x in zip(args.runs, real) if real.count(x) > 1})
    if twice:
        raise SystemExit(f"a run directory is given twice: {twice}")
    # every run is read and checked before anything is printed or drawn
    results = {}
    if args.pool:
        res = evaluate_pooled(args.runs, args.controller, args.rename, args.comm_goal, args.all_laws, args.ci,
                              args.fault_cost, args.clearance, args.margin_laws, args.against)
        results[f"pooled: {len(args.runs)} runs"] = res
        print(f"Pooled: {', '.join(res['pooled']['runs'])}"
              + (f"; renamed: {', '.join(res['pooled']['renames'])}" if args.rename else "") + ".\n")
    for run in () if args.pool else args.runs:
        res = evaluate(run, args.controller, args.comm_goal, args.all_laws, args.ci, args.fault_cost, args.clearance,
                       args.margin_laws, args.against)
        seeds = res.get("seeds")
        results[f"{run}" + (f" (seeds {seeds[0]}-{seeds[1]})" if seeds else "")] = res
    for label, res in results.items():
        if len(results) > 1:
            print(f"## {label}\n")
        print(markdown(res, args.controller, comm_goal=args.comm_goal, against=args.against))
        if args.fault_cost:
            print("\n" + fault_markdown(res, args.controller))
        if args.clearance:
            print("\n" + clearance_markdown(res["clearance"], args.controller))
        if len(results) > 1:
            print()
    if args.plot is not None:
        plot(results, args.controller, args.plot, comm_goal=args.comm_goal)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
