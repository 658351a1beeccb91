"""Controller benchmark: every controller on every held-out case of `suite.py`.

    python baselines/benchmark.py --suite default --episodes 20 --seed 10000 --out baselines/results

Controllers (same episodes, same seeds for each):

- ``reference-paper``: the Peng et al. (2020) observer-backstepping law with the
  paper's gains, run at control_dt = 5 ms inside the residual env with a zero
  residual (exactly the spec's section-5 sampled-data loop);
- ``reference-tuned``: the same law with the gains chosen by `tune_gains.py`
  (`TUNED_GAINS` below) for sensor noise and saturation;
- ``zero-action``: the pure env with tau = 0 (the floor every controller should beat);
- every policy file found in ``baselines/models/`` (loaded with
  `asv_envs.rl.load_policy`; missing or unloadable ones are skipped with a message):
  pure PPO, residual PPO, SAC, ... Each runs in the env it was trained in
  (`policy.env_id`), with its own interface keywords (dt, control_dt,
  residual_scale, observation slots) and the case's task keywords.

Metrics per episode come from the ground truth in the env's infos (see
`episode_metrics`); an episode that ends early (collision, obstacle entry,
divergence) is a failure and its metrics up to the termination are reported.
Outputs in --out: ``episodes.csv`` (one row per episode), ``summary.csv`` (per
case x controller: mean, std, min, max of every metric), ``results.md`` (the
tables), ``bars_<metric>.png``, ``trajectories_<case>.png``, ``run.json`` (command,
wall time, machine, code commit) and, with --save-trajectories or --record-all,
``trajectories.npz`` (the recorded example episodes).

This module is the runner (controllers, policy discovery, episodes, --reuse, the CLI);
`report.py` writes the CSV files, tables and figures, and rebuilds them from an
existing ``episodes.csv`` + ``run.json`` without running anything
(``python baselines/report.py baselines/results``). Its public names are re-exported here.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):  # one thread per worker process
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import pathlib  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import suite as suite_mod  # noqa: E402
from asv_envs.adapters.switched_policy import SIDES, SWAY_RATIO  # noqa: E402
from asv_envs.control import ControlParams  # noqa: E402
from asv_envs.adapters.envs import ASVFormationEnv  # noqa: E402
from asv_envs.metrics import TRANSIENT, episode_metrics, stack, step_record  # noqa: E402,F401
from asv_envs.task.scenario import Radii, margin_radii  # noqa: E402
from asv_envs.tools.reproduce import nearest_existing, writable_dir  # noqa: E402
from report import (  # noqa: E402,F401  (re-exported: the tests, tune_gains.py and select_checkpoint.py use bench.*)
    EPISODE_COLUMNS, METRICS, _f, _fmt_csv, _jsonable, _parse_csv_value, code_version, machine_info, markdown_tables,
    plot_bars, plot_trajectories, read_episodes_csv, results_header, results_markdown, save_trajectories, summarise,
    verify_phrase, write_episodes_csv, write_summary_csv)

MODELS_DIR = HERE / "models"

# Gains of `reference-tuned`: the result of `python baselines/tune_gains.py` (see baselines/README.md).
# Search: omega, K2 scale, K1 on the noise case, training seeds 0-2, safe also on nominal and saturated;
# the paper's gains give 1.912 m RMS there, these 0.686 m.
TUNED_GAINS = {"K1": (0.0881, 0.0881, 0.0881), "K2": (58.6407, 76.8239, 6.2732), "omega": 0.7539}
# Gains of `reference-filtered`, the filter-controller (ControlParams.observer_pose: the law reads its
# observer's pose estimates): `python baselines/tune_gains.py --observer-pose --objective static` (results in
# baselines/results/tuning_filtered): the lowest static-line RMS on the noise case (training seeds 0-2) with
# the 20-210 s RMS no worse than the noise-free paper law's. No candidate of that search is safe without
# actuator limits (stage 3, the nominal case, diverges in every one): it is a law for saturated actuators.
FILTERED_GAINS = {"K1": (0.1504, 0.1504, 0.1504), "K2": (55.8104, 73.116, 5.9704), "omega": 1.9735, "observer_pose": True}
# `reference-filtered-still`: the filter-controller in the gain-scheduling env with the rule-based schedule
# `still_gains` (factors on omega, K1, K2 where a vessel's observed formation-offset rate is 0, the law
# elsewhere) at a zero action. Factors from the schedule probe `python baselines/static_schedule.py`
# (training seeds 0-2), with the specialists' gain range and gain filter; fixed before the held-out run.
STILL_FACTORS = (0.7, 3.0, 1.0)
# the paper's law with its vessel-pair band halved (R_bar 2 -> 1.5 m; `Radii.narrowed` (pair, conn, obstacle)): the
# pick of `margins.py sweep` on training seeds 700-709 by its pre-registered rule (baselines/results/margins/)
MARGIN_FACTORS = (0.5, 1.0, 1.0)
SPECIALIST_GAIN_RANGE = ((0.5, 2.0), (0.25, 4.0), (0.125, 4.0))

# Keywords a policy brings from its training env (the rest comes from the case).
INTERFACE_KEYS = ("dt", "control_dt", "residual_scale", "residual_mode", "gain_range", "gain_filter", "still_gains",
                  "sensor_obs",
                  "max_vessels", "max_obstacles",
                  "control_params", "reference", "los_params")
RESIDUAL_IDS = ("ASVFormationResidual-v0", "ASVFormationGainScheduled-v0", "ASVFormationUnderactuatedResidual-v0")
PURE_IDS = ("ASVFormation-v0", "ASVFormationUnderactuated-v0")
# the cases a controller on the LOS reference law (reference="los", underactuated fleets only) runs on
UNDERACTUATED_CASES = ("underactuated",)
# the law with link prediction (ControlParams.link_prediction): run on the cases with links; where packets never age
# (no comm model and no link fault) it is the law itself
PREDICTION_HORIZON = 1.0  # [s], fixed before its first run: about twice the comm-burst case's mean outage (0.45 s)
MAX_EPISODES = 100_000  # per case: the seeds of a run are held in memory
LINK_CASES = ("comm-loss", "comm-burst", "gnss-outage", "thrust-loss", "vessel-lost", "current-step")
# the law with dead reckoning (ControlParams.dead_reckoning): run on the cases with a sensor dropout; where every
# vessel has its fix it is the law itself
DROPOUT_CASES = ("gnss-outage",)
# Policies the training issue promises; a missing one is reported, not an error.
EXPECTED_POLICIES = {
    "residual PPO, peng2020-saturated + noise": ("residual", "saturated", "noise"),
    "residual PPO, random": ("residual", "random"),
    "pure PPO, random": ("pure", "random"),
    "SAC (optional)": ("sac",),  # SB3 SAC or BenchMARL MASAC
}
POLICY_SUFFIXES = (".zip", ".pt", ".pth", ".pkl")
SWITCH_SUFFIX = ".switch.json"  # a SwitchedGainsPolicy spec (asv_envs.adapters.switched_policy)

# ----------------------------------------------------------------------------- controllers


@dataclasses.dataclass(frozen=True)
class Controller:
    """A controller of the benchmark.

    kind: "zero" (zero action; with residual=True that is the reference law) or
    "policy" (a file loaded by `asv_envs.rl.load_policy`). `interface` holds the
    env keywords the controller needs (residual, dt, control_params, reference, ...);
    the task keywords (scenario, actuators, ...) come from the case. `cases`: the names
    of the cases it can run (None: all); the others get no rows and "–" in the tables.
    """

    name: str
    kind: str
    interface: dict
    path: str | None = None
    description: str = ""
    cases: tuple | None = None

    @property
    def residual(self) -> bool:
        return bool(self.interface.get("residual", False))

    def runs(self, case) -> bool:
        """Whether this controller runs on `case` (a Case or a case name)."""
        return self.cases is None or getattr(case, "name", case) in self.cases


def design_radii(factors) -> dict:
    """`Radii.narrowed` by (f_pair, f_conn, f_obst) from the default radii (every suite case's), as the dict of
    fields `scenario_overrides` takes."""
    return dataclasses.asdict(margin_radii(factors))


def with_margins(law: Controller, factors) -> Controller:
    """`law` with its design radii shrunk by `factors` (`design_radii`), named law-margins; its own
    scenario_overrides are kept."""
    over = {**law.interface.get("scenario_overrides", {}), "radii": design_radii(factors)}
    return dataclasses.replace(law, name=f"{law.name}-margins", interface={**law.interface, "scenario_overrides": over},
                               description=f"{law.description}; design margins x{tuple(factors)} (pair, connectivity, "
                                           f"obstacle bands; margins.py)")


# laws run also with MARGIN_FACTORS (the paper family's pick, applied to the filter family unswept; the tuned
# family has none: no narrowing of the tuned law kept its successes), as `with_margins`
MARGIN_LAWS = ("reference-predictive", "reference-dead-reckoning", "reference-filtered", "reference-filtered-still")


def tuned_params() -> ControlParams:
    return dataclasses.replace(ControlParams(), **{k: tuple(v) if isinstance(v, list) else v for k, v in TUNED_GAINS.items()})


def filtered_params() -> ControlParams:
    return dataclasses.replace(ControlParams(), **FILTERED_GAINS)


def builtin_controllers() -> list:
    laws = _builtin_laws()
    by_name = {c.name: c for c in laws}
    at = [c.name for c in laws].index("reference-paper-margins") + 1  # the margin laws together
    return laws[:at] + [with_margins(by_name[n], MARGIN_FACTORS) for n in MARGIN_LAWS] + laws[at:]


def _builtin_laws() -> list:
    return [
        Controller("reference-paper", "zero", {"residual": True}, description="Peng et al. 2020 law, paper's gains"),
        Controller("reference-tuned", "zero", {"residual": True, "control_params": tuned_params()},
                   description=f"Peng et al. 2020 law, gains from tune_gains.py ({_gains_text(tuned_params())})"),
        Controller("reference-predictive", "zero",
                   {"residual": True, "control_params": ControlParams(link_prediction=PREDICTION_HORIZON)},
                   cases=LINK_CASES,
                   description=f"Peng et al. 2020 law, paper's gains, received positions and theta carried forward by "
                               f"their age (at most {PREDICTION_HORIZON:g} s) at the velocity they report"),
        Controller("reference-tuned-predictive", "zero",
                   {"residual": True, "control_params": dataclasses.replace(tuned_params(),
                                                                            link_prediction=PREDICTION_HORIZON)},
                   cases=LINK_CASES, description="the tuned law with the same link prediction"),
        Controller("reference-dead-reckoning", "zero",
                   {"residual": True, "control_params": ControlParams(dead_reckoning=True)}, cases=DROPOUT_CASES,
                   description="Peng et al. 2020 law, paper's gains; a vessel without a pose fix dead-reckons on its "
                               "observer (no innovation) and the law reads and sends that estimate; when the fix "
                               "returns, the observer's pose restarts at it"),
        Controller("reference-tuned-dead-reckoning", "zero",
                   {"residual": True, "control_params": dataclasses.replace(tuned_params(), dead_reckoning=True)},
                   cases=DROPOUT_CASES, description="the tuned law with the same dead reckoning and restart on the fix"),
        Controller("reference-filtered", "zero", {"residual": True, "control_params": filtered_params()},
                   description=f"the filter-controller: the law on its observer's pose estimates, gains from "
                               f"tune_gains.py --observer-pose --objective static ({_gains_text(filtered_params())})"),
        Controller("reference-filtered-still", "zero",
                   {"residual": True, "residual_mode": "gains", "gain_range": SPECIALIST_GAIN_RANGE, "gain_filter": 1.0,
                    "still_gains": STILL_FACTORS, "control_params": filtered_params()},
                   description=f"the filter-controller with a rule-based gain schedule (still_gains): factors "
                               f"{STILL_FACTORS} on (omega, K1, K2) where a vessel's observed formation-offset rate is "
                               f"0, the law elsewhere"),
        Controller("reference-paper-margins", "zero",
                   {"residual": True,
                    "scenario_overrides": {"radii": design_radii(MARGIN_FACTORS)}},
                   description=f"Peng et al. 2020 law, paper's gains, its potentials' bands narrowed by {MARGIN_FACTORS} "
                               f"(vessel pairs, connectivity, obstacles; R_bar 2 -> 1.5 m; margins.py); the "
                               f"constraints are unchanged"),
        Controller("zero-action", "zero", {"residual": False}, description="tau = 0 (floor)"),
        Controller("underactuated-los", "zero", {"residual": True, "reference": "los"}, cases=UNDERACTUATED_CASES,
                   description="the LOS formation law of the underactuated variant (asv_envs.control.los, "
                               "docs/underactuated.md) inside the residual env, zero residual; underactuated cases only"),
    ]


def _policy_cases(policy, iface) -> tuple | None:
    """The cases a policy can run: only the underactuated ones if it was trained on an underactuated fleet."""
    kw = getattr(policy, "env_kwargs", None) or {}
    under = (iface.get("reference") == "los" or "Underactuated" in str(getattr(policy, "env_id", ""))
             or str(kw.get("actuators", "force")).endswith("underactuated"))
    return UNDERACTUATED_CASES if under else None


GUARD_TEXT = {"paper": "the paper's gains", "host": "the host's base gains (every factor 1)",
              "floor": "its side's factors, none below 1 (the host's base)"}  # a switch's guard, by guard_gains


def _switch_text(pol, fname: str, sha: str) -> str:
    """A switch's description: its spec and each expert's file hash (a changed expert re-runs its rows)."""
    def side(e):
        if e.policy is None:
            return f"the law with {_gains_text(e.base)}"
        path = pathlib.Path(e.source)
        return f"`{path.name}` (sha256 {hashlib.sha256(path.read_bytes()).hexdigest()[:12]})"
    third = "" if pol.unswayed is None else (f"; {side(pol.unswayed)} where its applied sway stays below "
                                             f"{SWAY_RATIO:g} of its law's demand")
    over = f"{pol.threshold:.4g} m/s" if pol.mid is None else f"{pol.rough_threshold:.4g} m/s"
    mid = "" if pol.mid is None else f", else {side(pol.mid)} where it exceeds {pol.threshold:.4g} m/s"  # the roughness
    return (f"SwitchedGainsPolicy `{fname}` (sha256 {sha}): {side(pol.rough)} where a vessel's pose-rate roughness "
            f"over the first {pol.gate_time:g} s exceeds {over}, its receiver's period "
            f"{pol.period_threshold:g} s or its actuation mismatch {pol.mismatch_threshold:.4g}{mid}, else "
            f"{side(pol.clean)}{third}"
            + ("" if pol.stretch is None else f"; the stretch rule {pol.stretch.spec()} on the clean side")
            + ("" if pol.guard is None else f"; within {pol.guard:g} m of an observed obstacle, "
               + GUARD_TEXT[pol.guard_gains]
               + ("" if pol.guard_sides is None else f", on the {' and '.join(pol.guard_sides)} sides"))
            + ("" if getattr(pol, "margins", None) is None else f"; its host law's design margins x{pol.margins} "
               f"(pair, connectivity, obstacle bands; R_bar {design_radii(pol.margins)['R_bar']:g} m)"))


def _policy_interface(policy) -> dict:
    env_id = getattr(policy, "env_id", None)
    if env_id not in (*PURE_IDS, *RESIDUAL_IDS):
        raise ValueError(f"unknown env_id {env_id!r}")
    kw = dict(getattr(policy, "env_kwargs", None) or {})
    out = {k: kw[k] for k in INTERFACE_KEYS if k in kw}
    if isinstance(out.get("control_params"), dict):
        out["control_params"] = ControlParams(**{k: tuple(v) if isinstance(v, list) else v
                                                 for k, v in out["control_params"].items()})
    out["residual"] = bool(kw.get("residual", env_id in RESIDUAL_IDS))
    radii = (kw.get("scenario_overrides") or {}).get("radii")
    if radii is not None:  # a switch's design margins (its law's radii), merged into each case's; nothing else
        out["scenario_overrides"] = {"radii": radii}  # of a policy's scenario reaches the benchmark's cases
    if env_id == "ASVFormationGainScheduled-v0":
        out["residual_mode"] = "gains"
    if env_id == "ASVFormationUnderactuatedResidual-v0":
        out["reference"] = "los"
    return out


def discover_policies(models_dir=MODELS_DIR, log=print) -> list:
    """Controllers for every loadable policy in models_dir; reports what is missing or skipped."""
    models_dir = pathlib.Path(models_dir)
    found = []
    if not models_dir.is_dir():
        log(f"[policies] {models_dir} does not exist: no learned controllers, skipping them")
    else:
        try:
            from asv_envs.rl import load_policy, load_switched
        except ImportError as err:
            load_policy = None
            log(f"[policies] asv_envs.rl.load_policy is not available ({err}): skipping every learned controller")
        cands = sorted(p for p in models_dir.iterdir()
                       if (p.is_file() and (p.suffix in POLICY_SUFFIXES or p.name.endswith(SWITCH_SUFFIX)))
                       or (p.is_dir() and not p.name.startswith(".")))
        if not cands:
            log(f"[policies] no policy files in {models_dir}")
        for p in cands if load_policy is not None else ():
            switch = p.name.endswith(SWITCH_SUFFIX)
            try:
                pol = load_switched(str(p)) if switch else load_policy(str(p))
                iface = _policy_interface(pol)
            except Exception as err:  # a broken file must not stop the benchmark; say so
                log(f"[policies] skipping {p.name}: could not load ({type(err).__name__}: {err})")
                continue
            name = p.name[:-len(SWITCH_SUFFIX)] if switch else p.stem if p.is_file() else p.name
            sha = hashlib.sha256(p.read_bytes()).hexdigest()[:12] if p.is_file() else "dir"
            if switch:
                found.append(Controller(name, "policy", iface, path=str(p), description=_switch_text(pol, p.name, sha)))
                log(f"[policies] loaded {p.name}: {pol!r}")
                continue
            meta = getattr(pol, "metadata", {}) or {}
            found.append(Controller(name, "policy", iface, path=str(p),
                                    cases=_policy_cases(pol, iface),
                                    description=f"{getattr(pol, 'env_id', '?')} policy `{p.name}` (sha256 {sha}, "
                                                f"{meta.get('algo', '?')}, {meta.get('total_timesteps', '?')} steps; "
                                                f"trained with `{meta.get('command', '?')}`)"))
            log(f"[policies] loaded {p.name}: env {pol.env_id}, interface {_jsonable(iface)}")
    zero_defs = set()  # one zero-residual controller per interface: policies trained on the same gains share it
    for c in list(found):  # a residual policy on retuned gains: also run those gains alone, to separate the two
        cp = c.interface.get("control_params")
        if str(c.path).endswith(SWITCH_SUFFIX):  # a switch's host law is one of its experts' (run with them)
            continue
        if c.residual and cp is not None and cp not in (ControlParams(), tuned_params(), filtered_params()):  # not a builtin law again
            key = (_definition(c.interface), c.cases)
            if key in zero_defs:
                continue
            zero_defs.add(key)
            radii = (c.interface.get("scenario_overrides") or {}).get("radii")
            radii = Radii(**radii) if isinstance(radii, dict) else radii  # (some fields, or all)
            found.append(Controller(f"zero-residual:{c.name}", "zero", dict(c.interface), cases=c.cases,
                                    description=f"the reference law with the gains `{c.name}` was trained on "
                                                f"({_gains_text(cp)}), zero residual"
                                                + ("" if radii is None else f", on its design radii (R_bar "
                                                                            f"{radii.R_bar:g} m, R_m {radii.R_m:g} m, "
                                                                            f"obstacle margin {radii.obstacle_margin:g} m)")))
    names = [c.name.lower() for c in found if c.kind == "policy"]
    for what, keys in EXPECTED_POLICIES.items():
        hit = [n for n in names if all(k in n for k in keys) or (keys[0] == "pure" and "residual" not in n
                                                                  and all(k in n for k in keys[1:]) and "sac" not in n)]
        if not hit:
            log(f"[policies] expected policy missing ({what}): no file in {models_dir} whose name contains {'+'.join(keys)}")
    return found


def _gains_text(cp: ControlParams) -> str:
    d, ref = dataclasses.asdict(cp), dataclasses.asdict(ControlParams())
    return ", ".join(f"{k}={v}" for k, v in d.items() if v != ref[k]) or "paper's"


_POLICY_CACHE: dict = {}


def _get_policy(path):
    if path not in _POLICY_CACHE:
        from asv_envs.rl import load_policy, load_switched  # numpy only: no torch in the workers

        _POLICY_CACHE[path] = load_switched(path) if str(path).endswith(SWITCH_SUFFIX) else load_policy(path)
    return _POLICY_CACHE[path]


# ----------------------------------------------------------------------------- episodes


def episode_env_kwargs(case, seed, ctrl: Controller):
    """(env kwargs, reset options) of one episode of `case` for `ctrl`.

    A controller's `scenario_overrides` (the law's design radii, `Radii.narrowed`) are merged into the case's
    (which set at least its duration) rather than replacing them.
    """
    kw, options = case.episode(seed)
    iface = dict(ctrl.interface)
    over = iface.pop("scenario_overrides", None)
    kw.update(iface)
    if over:
        kw["scenario_overrides"] = {**kw.get("scenario_overrides", {}), **over}
    return kw, options


def run_episode(case, seed: int, ctrl: Controller, record: bool = False, observe=None) -> dict:
    """Run one episode and return its metrics (and, if `record`, the trajectory).

    observe: optional callable(obs (N, D), action, policy), called at every step before the env steps with the
        per-vessel observation and the policy's action as it returned it (None for a law), for diagnoses.

    Returns:
        dict with "metrics" (see `episode_metrics`) and, when recording, "traj":
        t (T,), eta, eta_des (T, N, 3), formation_error (T, N), obstacles (K, 3), edges (E, 2).
    """
    kw, options = episode_env_kwargs(case, seed, ctrl)
    t0 = time.perf_counter()
    env = ASVFormationEnv(**kw)
    obs, info = env.reset(seed=seed, options=options)
    sc = env.unwrapped.scenario
    n = env.unwrapped.n_vessels
    d = env.unwrapped.obs_dim
    policy = _get_policy(ctrl.path) if ctrl.kind == "policy" else None
    if hasattr(policy, "reset"):  # a policy with per-episode state (SwitchedGainsPolicy)
        policy.reset()
    zero = np.zeros((n, 3), dtype=np.float32)
    w_effort = env.unwrapped.sim.reward_weights.effort
    steps = [step_record(info, None, w_effort, env)]
    trajs = [(info["eta"], info["eta_des"])] if record else None
    term = trunc = False
    while not (term or trunc):
        if policy is None:
            act = zero
        else:
            pd = getattr(policy, "obs_dim", None) or d  # None: the whole per-vessel observation (a switch)
            if pd < d and ctrl.interface.get("sensor_obs"):  # its sensor block would be read from the links block
                raise ValueError(f"{ctrl.name} was trained with sensor_obs=True on {pd} entries, this case has {d}: "
                                 "the sensor block comes after the links block")
            if pd <= d:  # per vessel; with links the policy reads its own prefix of the layout (blocks appended)
                act = policy.predict(obs.reshape(n, d)[:, :pd], deterministic=True)
            else:  # a centralised policy on the joint observation
                act = policy.predict(obs, deterministic=True)
            act = act[0] if isinstance(act, tuple) else act
        if observe is not None:
            observe(obs.reshape(n, d), None if policy is None else act, policy)
        if policy is not None:
            act = np.asarray(act, dtype=np.float32).reshape(n, 3)
        obs, _, term, trunc, info = env.step(act)
        steps.append(step_record(info, info.get("reward_terms"), w_effort, env))
        if record:
            trajs.append((info["eta"], info["eta_des"]))
    wall = time.perf_counter() - t0
    env.close()
    m = episode_metrics(stack(steps), sc, env.unwrapped.dt, terminated=term)
    m.update({"case": case.name, "controller": ctrl.name, "seed": seed, "n_vessels": n, "wall_s": wall})
    if getattr(policy, "roughness", None) is not None:  # what a switch measured, and how many vessels it moved
        m.update({"switch_roughness": float(np.mean(policy.roughness)), "switch_fix_period": float(np.mean(policy.fix_period)),
                  "switch_mismatch": float(np.mean(policy.mismatch)), "switch_sway_ratio": float(np.mean(policy.sway_ratio)),
                  **{f"switch_{s}": int((policy.choice == SIDES.index(s)).sum()) for s in SIDES[1:]},
                  "switch_vessels": {k: np.asarray(getattr(policy, a), dtype=float).tolist() for k, a in  # per vessel
                                     (("r", "roughness"), ("p", "fix_period"), ("m", "mismatch"), ("s", "sway_ratio"))}})
    if getattr(policy, "choice", None) is not None:  # a switch: each vessel's side in vessel order, "gate" before its latch
        m["switch_sides"] = " ".join(SIDES[c] if c >= 0 else "gate" for c in np.atleast_1d(policy.choice))
    out = {"metrics": m}
    if record:
        st = stack(steps)
        out["traj"] = {"t": st["t"], "eta": np.array([e for e, _ in trajs]), "eta_des": np.array([e for _, e in trajs]),
                       "formation_error": st["formation_error"], "obstacles": np.array(sc.obstacles).reshape(-1, 3),
                       "edges": np.array(sc.edges, dtype=np.int64).reshape(-1, 2)}
    return out


def _task(args):
    case, seed, ctrl, record = args
    try:
        return run_episode(case, seed, ctrl, record)
    except Exception as err:  # report, never hide: a crashed episode is a row with the error
        import traceback

        return {"metrics": {"case": case.name, "controller": ctrl.name, "seed": seed, "success": 0,
                            "failure": f"error: {type(err).__name__}: {err}", "traceback": traceback.format_exc()}}


def run(cases, controllers, workers=2, record=None, progress=True):
    """Run every (case, seed, controller) episode.

    Args:
        record: set of (case name, seed) whose episodes keep their trajectory.
    Returns:
        (list of metrics dicts in a fixed order, dict {(case, controller, seed): traj}).
    """
    record = set(record or ())
    tasks = [(c, s, k, (c.name, s) in record) for c in cases for s in c.seeds for k in controllers if k.runs(c)]
    # longest first for a better load balance
    tasks.sort(key=lambda x: -x[0].duration * (1.5 if x[2].kind == "policy" else 1.0))
    try:
        from tqdm import tqdm
    except ImportError:
        tqdm = None
    bar = tqdm(total=len(tasks), desc="episodes", unit="ep", disable=not progress) if tqdm else None
    results = []
    if workers <= 1:
        for t in tasks:
            results.append(_task(t))
            if bar:
                bar.update(1)
    else:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")  # torch and numba are not fork-safe after use
        with ctx.Pool(workers) as pool:
            for r in pool.imap_unordered(_task, tasks, chunksize=1):
                results.append(r)
                if bar:
                    bar.update(1)
    if bar:
        bar.close()
    order = {(c.name, s, k.name): i for i, (c, s, k, _) in enumerate(
        (c, s, k, None) for c in cases for s in c.seeds for k in controllers if k.runs(c))}
    results.sort(key=lambda r: order[(r["metrics"]["case"], r["metrics"]["seed"], r["metrics"]["controller"])])
    trajs = {(r["metrics"]["case"], r["metrics"]["controller"], r["metrics"]["seed"]): r["traj"] for r in results if "traj" in r}
    return [r["metrics"] for r in results], trajs


def order_rows(rows, cases, controllers):
    """Rows in the fixed order case, seed, controller (as `run` returns them)."""
    order = {(c.name, s, k.name): i for i, (c, s, k) in enumerate((c, s, k) for c in cases for s in c.seeds for k in controllers)}
    return sorted(rows, key=lambda r: order[(r["case"], int(r["seed"]), r["controller"])])


def _definition(c):
    return json.dumps(_jsonable(c), sort_keys=True, default=str)


def _controller_record(k: Controller) -> dict:
    """How run.json records controller k (without its case filter); `reuse_rows` compares these records."""
    return {"name": k.name, "kind": k.kind, "path": os.path.relpath(k.path, HERE.parent) if k.path else None,
            "interface": _jsonable(k.interface), "description": k.description}


_PARAM_DEFAULTS = _jsonable(ControlParams())


def _without_defaults(ctrl: dict) -> dict:
    """A controller record whose interface's control_params leave out the fields at their defaults.

    A ControlParams field added later (link_prediction, observer_pose) defaults to the law as it was,
    so a record written before it existed defines the same controller: `reuse_rows` compares records
    this way (and `--verify` re-runs some of the reused episodes, which must come out identical)."""
    iface = dict(ctrl.get("interface") or {})
    cp = iface.get("control_params")
    if isinstance(cp, dict):
        iface["control_params"] = {k: v for k, v in cp.items() if k not in _PARAM_DEFAULTS
                                   or _definition(v) != _definition(_PARAM_DEFAULTS[k])}
    return {**ctrl, "interface": iface}


def _difference(a, b) -> float:
    """How far a re-run metric `a` is from the recorded `b`: 0 if the same (NaN as NaN, inf as inf), else
    |a - b| / max(|a|, |b|, 1): relative above 1, absolute below, so that a metric near 0 (an obstacle
    clearance, a saturation fraction) is not judged by its own tiny size (inf when only one is finite, or a
    cell is empty or not a number)."""
    try:
        a, b = float(a), float(b)
    except (TypeError, ValueError):
        return 0.0 if a == b else math.inf
    if a == b or (math.isnan(a) and math.isnan(b)):
        return 0.0
    if not (math.isfinite(a) and math.isfinite(b)):
        return math.inf
    return abs(a - b) / max(abs(a), abs(b), 1.0)


def reuse_rows(src: pathlib.Path, cases, controllers, record, verify: int, tol: float = 0.0):
    """Episodes of an earlier run to keep: (rows, verification records).

    A (case, controller) pair is reused only if the earlier run.json defines the case (env
    keywords, duration, jitter) and the controller (kind, path, interface) exactly as now and
    its episodes.csv has every seed of the case; recorded episodes are always run again.
    `verify` reused episodes are re-run here (in this process) and must give identical metrics, or with
    `tol` > 0 metrics within that `_difference` (a machine whose arithmetic differs in a last bit; each
    re-run records its largest difference).
    """
    info = json.loads((src / "run.json").read_text())
    old_cases = {c["name"]: c for c in info["cases"]}
    old_ctrls = {k["name"]: k for k in info["controllers"]}
    old_rows = read_episodes_csv(src / "episodes.csv")
    by_key = {(r["case"], r["controller"], int(r["seed"])): r for r in old_rows}
    keep = []
    for c in cases:
        oc = old_cases.get(c.name)
        same_case = oc is not None and _definition({**oc, "seeds": []}) == _definition({**dataclasses.asdict(c), "seeds": []})
        for k in controllers:
            if not k.runs(c):
                continue
            ok = old_ctrls.get(k.name)
            now = _controller_record(k)
            # the case filter ("cases" in run.json) says which pairs ran, not how: the rows below show that
            if not (same_case and ok is not None
                    and _definition(_without_defaults({f: v for f, v in ok.items() if f != "cases"}))
                    == _definition(_without_defaults(now))):
                continue
            if any((c.name, s) in record for s in c.seeds):
                continue
            rs = [by_key.get((c.name, k.name, s)) for s in c.seeds]
            if all(r is not None and not str(r.get("failure", "")).startswith("error") for r in rs):
                keep += rs
    verified = []
    if keep and verify > 0:
        pairs = sorted({(r["case"], r["controller"]) for r in keep})
        n = min(verify, len(pairs))  # spread over the pairs, each at most once (verify > pairs repeated the first)
        pick = [pairs[i * len(pairs) // n] for i in range(n)]
        probe = [next(r for r in keep if (r["case"], r["controller"]) == p) for p in pick]
        cs = {c.name: c for c in cases}
        ks = {k.name: k for k in controllers}
        for r in probe:
            c = dataclasses.replace(cs[r["case"]], seeds=(int(r["seed"]),))
            new, _ = run([c], [ks[r["controller"]]], workers=1, progress=False)
            diffs = {m: _difference(new[0].get(m, ""), r.get(m, "")) for m in METRICS}
            worst = max(diffs, key=diffs.get)
            if diffs[worst] > tol:
                made = info.get("code", {}).get("commit", "unknown")
                raise SystemExit(
                    f"--reuse: re-run of {r['case']} / {r['controller']} / seed {r['seed']} gives {worst} = "
                    f"{new[0].get(worst, '')!r}, the reused run {r.get(worst, '')!r} (difference {diffs[worst]:.3g}"
                    f"{'' if tol == 0 else f', above --verify-tol {tol:g}'}): the code or this machine's arithmetic "
                    f"moved these results. Run without --reuse, or run the episode here at the commit that computed "
                    f"it ({made}, or that of a run it was itself reused from): if that gives the new number, the "
                    f"machine differs and --verify-tol can accept the difference")
            verified.append({"case": r["case"], "controller": r["controller"], "seed": int(r["seed"]),
                             "max_difference": diffs[worst]})
    print(f"[reuse] {len(keep)} episodes from {src}; {len(verified)} re-run with {verify_phrase(tol)}"
          + (f" (largest difference {max(v['max_difference'] for v in verified):.3g})" if verified and tol > 0 else ""))
    return keep, verified


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--suite", default="default", choices=suite_mod.SUITES)
    p.add_argument("--episodes", type=int, default=20, help="episodes per case (seeds seed .. seed+episodes-1)")
    p.add_argument("--seed", type=int, default=suite_mod.EVAL_SEED_BASE, help=f"first seed (>= {suite_mod.EVAL_SEED_BASE})")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--workers", type=int, default=2, help="worker processes (1: run in this process)")
    p.add_argument("--cases", nargs="*", default=None, help="only these cases")
    p.add_argument("--controllers", nargs="*", default=None, help="only these controllers (names)")
    p.add_argument("--models", default=str(MODELS_DIR), help="directory of policy files")
    p.add_argument("--duration", type=float, default=None, help="override every case's duration [s]")
    p.add_argument("--trajectory-case", default=None,
                   help="case whose first seed is recorded and plotted (default: noise, or the first case run); "
                        "with --no-plots nothing is recorded unless --save-trajectories")
    p.add_argument("--record-all", action="store_true", help="record and plot the first seed of every case (implies --save-trajectories)")
    p.add_argument("--save-trajectories", action="store_true", help="write the recorded episodes to trajectories.npz")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--reuse", nargs="*", default=None, metavar="DIR",
                   help="take the episodes of earlier runs' DIR/episodes.csv whose case and controller are defined "
                        "exactly as now (run.json; the first DIR that has a pair wins), run only the rest; see --verify")
    p.add_argument("--skip", nargs="*", default=(), metavar="CONTROLLER:CASE,CASE",
                   help="do not run these controllers on these cases (their cells show '-'), e.g. to leave the slow "
                        "thruster and wave cases to fewer controllers")
    p.add_argument("--verify", type=int, default=4, metavar="K",
                   help="with --reuse: re-run K reused episodes (spread over cases and controllers) and stop unless their "
                        "metrics are identical (default 4)")
    p.add_argument("--verify-tol", type=float, default=0.0, metavar="T",
                   help="with --reuse and --verify: accept re-run metrics within T of the reused ones, relative above 1 "
                        "and absolute below (default 0: identical); for a machine whose arithmetic differs in a last "
                        "bit, which a chaotic episode grows. run.json records each re-run's largest difference")
    args = p.parse_args(argv)

    t_start = time.perf_counter()
    version = code_version()  # the code the episodes run, read before they start
    out = pathlib.Path(args.out)
    if out.exists() and not out.is_dir():
        p.error(f"--out {out} is a file, not a directory")
    anc = nearest_existing(out)
    if not writable_dir(anc):
        p.error(f"--out {out}: cannot write under {anc}")
    if args.workers < 1 or args.verify < 0:
        p.error(f"--workers must be >= 1 and --verify >= 0, got {args.workers} and {args.verify}")
    if not 0.0 <= args.verify_tol < 1.0:  # (NaN fails too)
        p.error(f"--verify-tol must be in [0, 1), got {args.verify_tol}")
    if args.verify_tol > 0 and (not args.reuse or args.verify == 0):
        p.error("--verify-tol applies to the re-runs of --reuse: give --reuse DIR and --verify K > 0 as well")
    if args.duration is not None and not (0.0 < args.duration < math.inf):
        p.error(f"--duration must be a positive number of seconds, got {args.duration}")
    for flag, names in (("--cases", args.cases), ("--controllers", args.controllers)):
        if names is not None and not names:
            p.error(f"{flag} was given without a name: give at least one (or leave {flag} out for all)")
    if not 1 <= args.episodes <= MAX_EPISODES:
        p.error(f"--episodes must be 1..{MAX_EPISODES}, got {args.episodes}")
    if args.duration is not None and args.duration <= TRANSIENT:
        print(f"[benchmark] note: --duration {args.duration:g} s is within the first {TRANSIENT:g} s, which the "
              f"formation figures leave out: they will be empty (NaN)", file=sys.stderr)
    try:
        cases = suite_mod.make_suite(args.suite, episodes=args.episodes, seed=args.seed, cases=args.cases,
                                     duration=args.duration)
    except ValueError as err:
        p.error(str(err))
    for src in args.reuse or ():
        if not all((pathlib.Path(src) / f).is_file() for f in ("run.json", "episodes.csv")):
            p.error(f"--reuse {src}: needs an earlier run's run.json and episodes.csv")
    controllers = builtin_controllers() + discover_policies(args.models)
    if args.controllers:
        known = {k.name for k in controllers}
        missing = sorted(set(args.controllers) - known)
        if missing:
            p.error(f"--controllers: unknown or unavailable {missing}; available: {sorted(known)}")
        controllers = [k for k in controllers if k.name in args.controllers]
    if not controllers:
        p.error("no controllers to run")
    skip = {}
    for item in args.skip:
        name, _, names = item.rpartition(":")  # controller names may contain ":"
        if not names or name not in {k.name for k in controllers}:
            p.error(f"--skip {item!r}: expected CONTROLLER:CASE[,CASE...] with a controller of this run")
        bad = sorted(set(names.split(",")) - {c.name for c in cases})
        if bad:
            p.error(f"--skip {item!r}: unknown case(s) {bad}")
        skip.setdefault(name, set()).update(names.split(","))
    controllers = [dataclasses.replace(k, cases=tuple(c.name for c in cases if k.runs(c) and c.name not in skip[k.name]))
                   if k.name in skip else k for k in controllers]
    if args.trajectory_case is not None and not any(c.name == args.trajectory_case for c in cases):
        p.error(f"--trajectory-case {args.trajectory_case!r} is not a case of this run ({[c.name for c in cases]})")
    traj_case = args.trajectory_case or ("noise" if any(c.name == "noise" for c in cases) else cases[0].name)
    record = {(c.name, c.seeds[0]) for c in cases} if args.record_all else {(traj_case, next(c for c in cases if c.name == traj_case).seeds[0])}
    if args.no_plots and not args.save_trajectories and not args.record_all:
        record = set()  # no figure and no file would use a trajectory: none is recorded, so --reuse takes every episode
    n_ep = sum(len(c.seeds) for c in cases for k in controllers if k.runs(c))
    print(f"{len(cases)} cases x {len(controllers)} controllers: {n_ep} episodes on {args.workers} worker(s); "
          f"controllers: {', '.join(k.name for k in controllers)}")
    reused, verified = [], []
    for i, src in enumerate(args.reuse or ()):
        have = {(r["case"], r["controller"]) for r in reused}
        try:
            r, v = reuse_rows(pathlib.Path(src), cases, controllers, record, args.verify if i == 0 else min(args.verify, 1),
                              args.verify_tol)
        except (OSError, ValueError, KeyError, TypeError) as err:  # json.JSONDecodeError is a ValueError
            p.error(f"--reuse {src}: not a readable benchmark run ({type(err).__name__}: {err})")
        reused += [x for x in r if (x["case"], x["controller"]) not in have]
        verified += v
    done = {(r["case"], r["controller"]) for r in reused}
    todo = [(c, [k for k in controllers if (c.name, k.name) not in done]) for c in cases]
    rows, trajs = [], {}
    for group in {tuple(k.name for k in ks) for _, ks in todo if ks}:  # one run per set of controllers still to do
        cs = [c for c, ks in todo if tuple(k.name for k in ks) == group]
        ks = [k for k in controllers if k.name in group]
        r, t = run(cs, ks, workers=args.workers, record=record, progress=not args.quiet)
        rows += r
        trajs.update(t)
    rows = order_rows(rows + reused, cases, controllers)
    errors = [r for r in rows if str(r.get("failure", "")).startswith("error")]
    for r in errors:
        print(f"[error] {r['case']} / {r['controller']} / seed {r['seed']}: {r['failure']}\n{r.get('traceback', '')}")
    out.mkdir(parents=True, exist_ok=True)  # only now: a refused run writes nothing
    write_episodes_csv(rows, out / "episodes.csv")
    summary = summarise(rows, cases, controllers)
    write_summary_csv(summary, out / "summary.csv")
    tables = markdown_tables(summary, cases, controllers)
    if args.save_trajectories or args.record_all:
        save_trajectories(trajs, out / "trajectories.npz")
    figures = []
    if not args.no_plots:
        figures = plot_bars(summary, cases, controllers, out)
        f = plot_trajectories(trajs, traj_case, next(c for c in cases if c.name == traj_case).seeds[0], controllers, out)
        figures += [f] if f else []
        if args.record_all:
            for c in cases:
                if c.name != traj_case:
                    f = plot_trajectories(trajs, c.name, c.seeds[0], controllers, out)
                    figures += [f] if f else []
    wall = time.perf_counter() - t_start
    command = "python baselines/benchmark.py " + " ".join(sys.argv[1:] if argv is None else argv)
    end = code_version()  # a commit or an edit of asv_envs/ during the run: say so, keep the code it started from
    if end != version:
        version = {**version, "changed_during_run": end}
    run_info = {"command": command, "wall_time_s": wall, "machine": machine_info(), "code": version, "episodes": len(rows),
                "reused_episodes": len(reused), "reused_from": args.reuse, "verified_reruns": verified,
                "verify_tol": args.verify_tol,
                "errors": len(errors), "cases": [dataclasses.asdict(c) for c in cases],
                "controllers": [{**_controller_record(k), "cases": k.cases} for k in controllers],
                "figures": figures}
    (out / "run.json").write_text(json.dumps(_jsonable(run_info), indent=1, default=str))
    header = results_header(command, wall, run_info["machine"], len(rows), len(errors), version, cases, controllers,
                            reused=len(reused), reused_from=args.reuse, verified=len(verified),
                            verify_tol=args.verify_tol)
    (out / "results.md").write_text(results_markdown(header, tables, figures))
    print(tables)
    print(f"wrote {out}/episodes.csv, summary.csv, results.md, run.json, {len(figures)} figures; wall time {wall:.1f} s")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
