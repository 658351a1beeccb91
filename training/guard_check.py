"""Stage 1 of `baselines/results/guard/PREREGISTRATION.md`: the obstacle guard's candidates on training seeds.

Each candidate is `switched_suite_v5` with a `"guard"` clearance. Two sets run: rough and moderate waves,
seeds 600-639, with both laws for reference; and every case of the suite, seeds 600-603. The script prints
and writes the tables and applies the pre-registered selection rule:

    python training/guard_check.py --out baselines/results/guard/design.md
    python training/guard_check.py --gains host --out baselines/results/guard/design_host.md
    python training/guard_check.py --gains floor --out baselines/results/guard/design_floor.md
    python training/guard_check.py --gains floor --sides rough mid --guards 1.0 \
        --out baselines/results/guard/design_floor_sides.md

With `--mid POLICY` the one candidate is instead `switched_suite_v5` with its mid expert replaced by POLICY and
no guard (`baselines/results/mid_waves/PREREGISTRATION.md`), run on the same seeds under the same rule.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import shutil
import sys
import tempfile
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "baselines"))
sys.path.insert(0, str(HERE))

import benchmark as bench  # noqa: E402
import diagnosis as diag  # noqa: E402
import suite as suite_mod  # noqa: E402
from asv_envs.adapters.switched_policy import GUARD_GAINS, SIDES  # noqa: E402
from asv_envs.rl import load_policy  # noqa: E402
from goals import clearance_quantiles  # noqa: E402

BASE = "switched_suite_v5"
GUARDS = (0.6, 1.0)  # [m] the pre-registered candidates
WAVES = ("waves-rough", "waves-moderate")
LAWS = ("reference-paper", "reference-tuned")
RMS_TOL = 0.01  # a candidate's 18-case mean RMS may be at most 1 % above the base's


def name_of(guard: float, gains: str = "paper", sides=None) -> str:
    return (f"{BASE}_guard{guard:g}".replace(".", "p") + ("" if gains == "paper" else f"_{gains}")
            + ("" if sides is None else "_" + "_".join(sides)))


def mid_name(mid: pathlib.Path) -> str:
    return f"{BASE}_mid_{mid.stem}"


def experts(spec: dict) -> list:
    """The policy files a switch spec names, side by side."""
    return [spec[side]["policy"] for side in SIDES if isinstance(spec.get(side), dict) and "policy" in spec[side]]


def check_mid(spec: dict, mid: pathlib.Path) -> None:
    """ValueError unless `mid` is a gain-scheduling policy file (.zip) that overwrites none of the base's files
    beside it (an expert of the same name would make the base run it too)."""
    if mid.suffix != ".zip":
        raise ValueError(f"--mid {mid}: not a policy file (.zip)")
    if mid.name in experts(spec):
        raise ValueError(f"--mid {mid}: {BASE} already has an expert file named {mid.name}; rename the candidate")
    try:
        policy = load_policy(mid)
    except (OSError, ValueError) as err:  # (a PolicyFileError is a ValueError)
        raise ValueError(f"--mid {mid}: {err}") from None
    if policy.env_kwargs.get("residual_mode") != "gains":
        raise ValueError(f"--mid {mid}: a switch's expert schedules gains; this policy's env is {policy.env_id} "
                         f"(residual_mode {policy.env_kwargs.get('residual_mode')!r})")


def write_candidates(models: pathlib.Path, out: pathlib.Path, guards=GUARDS, gains: str = "paper", sides=None,
                     mid: pathlib.Path | None = None) -> None:
    """The base spec and its experts copied to `out`, plus one spec per guard (the base's fields, "guard" and,
    but for the paper's gains, "guard_gains"; with `sides`, "guard_sides"); with `mid`, instead one spec, the
    base's with that policy file (copied beside it) as its mid expert."""
    spec = json.loads((models / f"{BASE}.switch.json").read_text())
    if mid is not None:
        check_mid(spec, mid)  # before anything is written
    for f in experts(spec):
        shutil.copyfile(models / f, out / f)
    shutil.copyfile(models / f"{BASE}.switch.json", out / f"{BASE}.switch.json")
    if mid is not None:
        shutil.copyfile(mid, out / mid.name)
        (out / f"{mid_name(mid)}.switch.json").write_text(json.dumps({**spec, "mid": {"policy": mid.name}}, indent=1))
        return
    extra = ({} if gains == "paper" else {"guard_gains": gains}) | ({} if sides is None else {"guard_sides": list(sides)})
    for g in guards:
        (out / f"{name_of(g, gains, sides)}.switch.json").write_text(json.dumps({**spec, "guard": g, **extra}, indent=1))


def summarise(rows) -> dict:
    """{(case, controller): {"rms": mean finite formation RMS, "ok": successes, "n": episodes, "clear": quantiles}}."""
    out = {}
    for r in rows:
        d = out.setdefault((r["case"], r["controller"]), {"rms": [], "ok": 0, "n": 0, "clear": []})
        d["n"] += 1
        d["ok"] += int(bool(r["success"]))
        if math.isfinite(float(r["formation_rms"])):
            d["rms"].append(float(r["formation_rms"]))
        d["clear"].append(float(r["closest_obstacle"]))
    for d in out.values():
        d["rms"] = float(np.mean(d["rms"])) if d["rms"] else math.nan
        d["clear"] = clearance_quantiles(d["clear"])
    return out


def select(waves: dict, suite: dict, candidates, base: str = BASE) -> tuple:
    """(the chosen candidate or None, {candidate: reasons it fails}) by the pre-registered rule."""
    cases = sorted({c for c, _ in suite})
    mean = {k: float(np.mean([suite[(c, k)]["rms"] for c in cases])) for k in (base, *candidates)}
    why = {}
    for k in candidates:
        no = []
        if not mean[k] <= (1.0 + RMS_TOL) * mean[base]:  # (a NaN mean fails too)
            no.append(f"18-case mean RMS {mean[k]:.4f} m > {1.0 + RMS_TOL:g} x {mean[base]:.4f} m")
        fewer = [c for block in (waves, suite) for (c, kk) in block if kk == k and block[(c, k)]["ok"] < block[(c, base)]["ok"]]
        if fewer:
            no.append(f"fewer successes than {base} in {fewer}")
        why[k] = no
    ok = [k for k in candidates if not why[k]]
    best = max(ok, key=lambda k: waves[("waves-rough", k)]["clear"][1], default=None)
    if best is not None and not waves[("waves-rough", best)]["clear"][1] > waves[("waves-rough", base)]["clear"][1]:
        why[best] = [f"its rough-wave 5th-percentile clearance is not above {base}'s"]
        best = None
    return best, why, mean


def case_order() -> list:
    """The default suite's case names in its order (the tables' row order)."""
    return [x.name for x in suite_mod.make_suite("default")]


def per_seed(rows, names) -> list:
    """Markdown rows of each episode's formation RMS [m] in the every-case set: case, seed, one column per name."""
    rms = {(r["case"], int(r["seed"]), r["controller"]): float(r["formation_rms"]) for r in rows}
    order = case_order()
    keys = sorted({(c, s) for c, s, _ in rms}, key=lambda k: (order.index(k[0]), k[1]))
    return [f"| {c} | {s} | " + " | ".join(f"{rms[(c, s, k)]:.4f}" for k in names) + " |" for c, s in keys]


def markdown(waves, suite, names, chosen, why, mean, command, wall, rows_s=None,
             title="The obstacle guard on training seeds (stage 1)") -> str:
    lines = [f"# {title}", "",
             f"Command: `{command}`; {wall:.0f} s.", "",
             "## Rough and moderate waves, seeds 600-639", "",
             "| case | controller | formation RMS [m] | successes | clearance least / 5th pct / median [m] |",
             "|---|---|---|---|---|"]
    for c in WAVES:
        for k in (*LAWS, *names):
            d = waves[(c, k)]
            lines.append(f"| {c} | {k} | {d['rms']:.4f} | {d['ok']}/{d['n']} | " + " / ".join(f"{x:.3f}" for x in d["clear"]) + " |")
    order = case_order()
    cases = sorted({c for c, _ in suite}, key=order.index)
    lines += ["", "## Every case, seeds 600-603: mean formation RMS [m] (successes)", "",
              "| case | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for c in cases:
        lines.append(f"| {c} | " + " | ".join(f"{suite[(c, k)]['rms']:.4f} ({suite[(c, k)]['ok']}/{suite[(c, k)]['n']})"
                                            for k in names) + " |")
    lines.append("| mean over cases | " + " | ".join(f"{mean[k]:.4f}" for k in names) + " |")
    if rows_s is not None:
        lines += ["", "## Every case, each episode's formation RMS [m]", "",
                  "| case | seed | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names), *per_seed(rows_s, names)]
    lines += ["", "## The pre-registered rule", ""]
    lines += [f"- {k}: " + ("passes" if not why[k] else "; ".join(why[k])) for k in names[1:]]
    lines += ["", f"**Chosen: {chosen}**" if chosen else "**None chosen: no version 6.**"]
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", type=pathlib.Path, default=bench.MODELS_DIR)
    ap.add_argument("--gains", choices=GUARD_GAINS, default=None,
                    help="the guard's gains: the paper's (PREREGISTRATION.md), the host's base (PREREGISTRATION_host.md) "
                         "or the side's own raised to the host's (PREREGISTRATION_floor.md); default the paper's")
    ap.add_argument("--sides", nargs="+", choices=SIDES, default=None,
                    help="the guard acts only on these sides (PREREGISTRATION_floor_sides.md; default every side)")
    ap.add_argument("--guards", nargs="+", type=float, default=None, metavar="C",
                    help=f"the candidates' guard clearances [m] (default {' '.join(f'{g:g}' for g in GUARDS)})")
    ap.add_argument("--mid", type=pathlib.Path, default=None, metavar="POLICY",
                    help="instead of guards, one candidate: the base with this policy file as its mid expert "
                         "(baselines/results/mid_waves/PREREGISTRATION.md)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=pathlib.Path, default=None, help="also write the tables to this Markdown file")
    ap.add_argument("--write", type=pathlib.Path, default=None, metavar="DIR",
                    help="only write the base's and the candidates' specs, with their experts, to DIR (a test's --models)")
    args = ap.parse_args(argv)
    if args.workers < 1:
        raise SystemExit(f"--workers must be >= 1, got {args.workers}")
    diag.check_out(args.out)
    if not (args.models / f"{BASE}.switch.json").is_file():
        raise SystemExit(f"--models {args.models}: no {BASE}.switch.json")
    if args.mid is not None:
        given = [flag for flag, v in (("--guards", args.guards), ("--gains", args.gains),
                                      ("--sides", args.sides)) if v is not None]
        if given:
            raise SystemExit(f"--mid runs one candidate without a guard; drop {' '.join(given)}")
        if not args.mid.is_file():
            raise SystemExit(f"--mid {args.mid}: no such policy file")
        try:
            check_mid(json.loads((args.models / f"{BASE}.switch.json").read_text()), args.mid)
        except ValueError as err:
            raise SystemExit(str(err)) from None
        cands = [mid_name(args.mid)]
    else:
        args.guards = list(GUARDS) if args.guards is None else args.guards
        args.gains = args.gains or "paper"
        if not args.guards or not all(0.0 < g < 100.0 for g in args.guards) or len(set(args.guards)) != len(args.guards):
            raise SystemExit(f"--guards must be distinct clearances in (0, 100) m, got {args.guards}")
        if args.sides is not None and len(set(args.sides)) != len(args.sides):
            raise SystemExit(f"--sides must be distinct, got {args.sides}")
        cands = [name_of(g, args.gains, args.sides) for g in args.guards]

    def write(folder):
        write_candidates(args.models, folder, args.guards, args.gains, args.sides, args.mid)

    if args.write is not None:
        args.write.mkdir(parents=True, exist_ok=True)
        write(args.write)
        print(f"wrote {BASE} and {cands} to {args.write}")
        return 0
    names = [BASE, *cands]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        write(pathlib.Path(tmp))
        known = diag.known_controllers(tmp)
        missing = [k for k in names if k not in known]
        if missing:
            raise SystemExit(f"could not load {missing}")
        wave_cases = suite_mod.make_suite("default", episodes=40, seed=600, cases=list(WAVES), allow_training_seeds=True)
        rows_w = diag.run(wave_cases, [known[k] for k in (*LAWS, *names)], args.workers)
        all_cases = suite_mod.make_suite("default", episodes=4, seed=600, allow_training_seeds=True)
        rows_s = diag.run(all_cases, [known[k] for k in names], args.workers)
    waves, suite = summarise(rows_w), summarise(rows_s)
    chosen, why, mean = select(waves, suite, names[1:])
    title = ("A mid expert for the switch on training seeds (stage 1)" if args.mid is not None
             else "The obstacle guard on training seeds (stage 1)")
    text = markdown(waves, suite, names, chosen, why, mean, diag.command("guard_check.py", argv),
                    time.perf_counter() - t0, rows_s, title)
    diag.emit(text, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
