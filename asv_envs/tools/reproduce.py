"""Reproduction of the simulation of Peng et al. (2020), section V (spec section 5)."""

from __future__ import annotations

import json
import math
import os
import pathlib
import shutil
import time
import uuid

import numpy as np

from ..core.dynamics import accel_batch
from ..core.state import DIST_SINUSOID, NU_HAT, ST_MAX_EDGE, ST_MIN_CLEARANCE, ST_MIN_PAIR, ZETA_HAT
from ..sim.fleet_sim import FleetSim, SimSettings
from ..task.presets import make_scenario

PHASES = ((0.0, 30.0, "convergence"), (30.0, 100.0, "connectivity"), (100.0, 130.0, "cruise"),
          (130.0, 180.0, "obstacles"), (180.0, 210.0, "reshaping"), (210.0, math.inf, "static line"))

SAMPLE_DT = 0.05  # [s] recording interval of simulate()'s default (trajectory.npz rows)
#: a run may last at most this many times its scenario's duration (peng2020: 2500 s, about 50 MB of arrays);
#: it bounds memory (7 arrays of duration/SAMPLE_DT x N x 3 floats) and run time (about 1.3 s per 1000 s)
MAX_DURATION_FACTOR = 10.0


def simulate(scenario="peng2020", actuator_limits=None, duration=None, control_dt=0.005, sample_dt=0.05,
             control_params=None, progress=True, seed=0):
    """Run the reference law on a scenario and record the trajectory.

    The law runs at control_dt inside the residual simulator with a zero
    residual, i.e. exactly the sampled-data loop of the spec's section 5;
    states are recorded every sample_dt.

    Args:
        scenario: preset name or Scenario.
        actuator_limits: None for no limit, or (3,) [N, N, N m].
        duration: [s], default the scenario's.
        control_params: ControlParams (default: the paper's gains).
    Returns:
        (traj dict of arrays as in trajectory.npz, wall time [s] of the simulation loop,
        the Scenario that was run, with the limits that were applied).
    """
    sc = make_scenario(scenario) if isinstance(scenario, str) else scenario
    if duration is not None:
        if not duration > 0:
            raise ValueError(f"duration must be positive, got {duration}")
        sc = sc.replace(duration=float(duration))
    if actuator_limits is None:
        actuator_limits = sc.actuator_limits  # the scenario's own limits (None for peng2020)
    else:
        actuator_limits = tuple(float(x) for x in actuator_limits)
        sc = sc.replace(actuator_limits=actuator_limits)
    limits = "none" if actuator_limits is None else actuator_limits
    sim = FleetSim([sc], SimSettings(dt=sample_dt, control_dt=control_dt, actuator_limits=limits, residual=True,
                                     control_params=control_params), parallel=False)
    rng = np.random.default_rng(seed)
    n_steps = int(round(sc.duration / sample_dt))
    N = sc.n_vessels
    rec = {k: np.zeros((n_steps + 1, N, 3)) for k in ("eta", "nu", "nu_hat", "zeta_hat", "zeta", "tau", "eta_des")}
    t_rec, th_rec = np.zeros(n_steps + 1), np.zeros(n_steps + 1)
    min_pair, max_edge, min_clear = np.full(n_steps + 1, np.inf), np.zeros(n_steps + 1), np.full(n_steps + 1, np.inf)
    sim.reset(rng)
    zero = np.zeros((1, N, 3))

    st = sim.state

    def record(k):
        t_rec[k], th_rec[k] = st.t[0], st.theta[0]
        rec["eta"][k], rec["nu"][k], rec["tau"][k] = st.eta[0], st.nu[0], st.tau[0]
        rec["nu_hat"][k] = st.ctrl[0, :, NU_HAT:NU_HAT + 3]
        rec["zeta_hat"][k], rec["eta_des"][k] = st.ctrl[0, :, ZETA_HAT:ZETA_HAT + 3], st.eta_des[0]

    record(0)
    min_pair[0], max_edge[0] = st.stats[0, :, ST_MIN_PAIR].min(), st.stats[0, :, ST_MAX_EDGE].max()
    min_clear[0] = st.stats[0, :, ST_MIN_CLEARANCE].min()
    bar = _progress(n_steps, progress, f"{sc.name} ({sc.duration:g} s)")
    t0 = time.perf_counter()
    for k in range(1, n_steps + 1):
        _, _, term, trunc, _ = sim.step(zero, rng)
        record(k)
        min_pair[k] = st.stats[0, :, ST_MIN_PAIR].min()
        max_edge[k] = st.stats[0, :, ST_MAX_EDGE].max()
        min_clear[k] = st.stats[0, :, ST_MIN_CLEARANCE].min()
        if bar is not None and k % 100 == 0:
            bar.update(100)
        if term[0]:
            n_steps = k
            break
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    sl = slice(0, n_steps + 1)
    traj = {k: v[sl] for k, v in rec.items()}
    traj["t"], traj["theta"] = t_rec[sl], th_rec[sl]
    # the true lumped term zeta = M^-1 (w - C nu - D nu) of the plant at the sample instants
    from ..core.disturbances import sinusoid

    tk = sim.task
    w = sinusoid(traj["t"], tk.dist_scale[0]) if tk.dist_kind[0] == DIST_SINUSOID else np.zeros((len(traj["t"]), 3))
    T = len(traj["t"])
    f = np.ascontiguousarray((w[:, None, :] + st.bias[0][None]).reshape(-1, 3))
    plant = np.ascontiguousarray(np.broadcast_to(tk.plant[0][None], (T, N, tk.plant.shape[-1])).reshape(T * N, -1))
    zeta = np.empty((T * N, 3))
    accel_batch(np.ascontiguousarray(traj["nu"]).reshape(-1, 3), f, plant, zeta)
    traj["zeta"] = zeta.reshape(T, N, 3)
    traj["edges"] = np.array(sc.edges, dtype=np.int64).reshape(-1, 2)
    traj["obstacles"] = np.array(sc.obstacles).reshape(-1, 3)
    traj["min_pair"], traj["max_edge"], traj["min_obstacle_clearance"] = min_pair[sl], max_edge[sl], min_clear[sl]
    traj["diverged"] = np.array(bool(st.diverged[0]))
    return traj, wall, sc


def _progress(total, enabled, desc):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # tqdm is a core dependency; stay usable without it
        return None
    return tqdm(total=total, desc=desc, unit="step", leave=False)


def metrics(traj, sc, wall) -> dict:
    """Safety, formation, observer and force figures of a recorded run (spec section 5).

    Args:
        traj: the arrays of simulate() (t at a fixed sample interval).
        sc: the Scenario that was run (its duration is the requested one).
        wall: simulation wall time [s].
    Returns:
        dict as in metrics.json. "completed" means the run recorded every sample it
        was asked for (round(duration / sample interval) steps), i.e. it was not cut
        short by divergence or termination -- a run shorter than the paper's 250 s
        is complete if it ran its own requested duration. Figures that the run is
        too short to have (no sample after 5 s, 30 s or 210 s) are None.
    """
    t = traj["t"]
    err = np.linalg.norm(traj["eta"][..., :2] - traj["eta_des"][..., :2], axis=-1).max(axis=1)
    after5 = t >= 5.0
    ev = traj["nu"][after5] - traj["nu_hat"][after5]
    ez = traj["zeta"][after5] - traj["zeta_hat"][after5]
    have5 = bool(after5.any())
    phases = {}
    for a, b, name in PHASES:
        m = (t >= a) & (t < b)
        if m.any():
            phases[name] = {"from_s": a, "to_s": min(b, float(t[-1])), "max_m": float(err[m].max()),
                            "rms_m": float(np.sqrt(np.mean(err[m] ** 2)))}
    i30 = int(np.searchsorted(t, 30.0))
    obst = traj["obstacles"]
    dt = float(t[1] - t[0]) if len(t) > 1 else SAMPLE_DT  # [s] sample interval
    planned_steps = int(round(sc.duration / dt))  # as simulate() computes its step count
    out = {
        "scenario": sc.name,
        "duration_s": float(t[-1]),
        "requested_duration_s": float(sc.duration),
        "completed": bool(len(t) - 1 >= planned_steps),
        "diverged": bool(traj["diverged"]),
        "closest_pair_m": float(traj["min_pair"].min()),
        "collision_radius_R_m": sc.radii.R,
        "longest_edge_m": float(traj["max_edge"].max()),
        "connectivity_bound_R_bar_m_m": sc.radii.R_bar_m,
        "closest_obstacle_clearance_m": float(traj["min_obstacle_clearance"].min()) if len(obst) else None,
        "closest_obstacle_centre_distance_m": (float(traj["min_obstacle_clearance"].min() + obst[0, 2])
                                               if len(obst) and np.all(obst[:, 2] == obst[0, 2]) else None),
        "formation_error_at_30s_m": float(err[i30]) if i30 < len(err) else None,
        "formation_error_max_after_210s_m": float(err[t >= 210.0].max()) if np.any(t >= 210.0) else None,
        "formation_error_by_phase": phases,
        "observer_velocity_error_rms_after_5s": ([float(x) for x in np.sqrt(np.mean(ev**2, axis=(0, 1)))]
                                                 if have5 else None),
        "observer_velocity_error_rms_after_5s_total": float(np.sqrt(np.mean(ev**2))) if have5 else None,
        "disturbance_estimate_error_rms_after_5s": ([float(x) for x in np.sqrt(np.mean(ez**2, axis=(0, 1)))]
                                                    if have5 else None),
        "peak_forces": [float(x) for x in np.abs(traj["tau"]).max(axis=(0, 1))],
        "actuator_limits": list(sc.actuator_limits) if sc.actuator_limits else None,
        "wall_time_s": wall,
    }
    return out


def check_claims(m: dict) -> tuple[dict, dict]:
    """The paper's claims (spec section 5) as pass/fail.

    A claim about a time the run did not reach (30 s, 210 s, after 5 s) is left
    out rather than failed.

    Returns:
        (claims, informational): with actuator limits the paper makes only the
        safety claims (the issue asks for the same safety results), so the
        formation-timing and observer checks are reported as informational.
    """
    checks = {
        "no pair closer than R": m["closest_pair_m"] > m["collision_radius_R_m"],
        "every edge shorter than R_bar_m": m["longest_edge_m"] < m["connectivity_bound_R_bar_m_m"],
        "every ship outside the obstacles": m["closest_obstacle_clearance_m"] is None or m["closest_obstacle_clearance_m"] > 0,
        "completed without divergence": m["completed"] and not m["diverged"],
    }
    if m["formation_error_at_30s_m"] is not None:
        checks["formation error < 0.01 m at 30 s"] = m["formation_error_at_30s_m"] < 0.01
    if m["formation_error_max_after_210s_m"] is not None:
        checks["formation error < 0.01 m after 210 s"] = m["formation_error_max_after_210s_m"] < 0.01
    if m["observer_velocity_error_rms_after_5s_total"] is not None:
        checks["observer velocity error RMS < 1e-3 m/s after 5 s"] = m["observer_velocity_error_rms_after_5s_total"] < 1e-3
    safety = ("no pair closer than R", "every edge shorter than R_bar_m", "every ship outside the obstacles",
              "completed without divergence")
    if m["actuator_limits"] is None:
        return checks, {}
    return {k: checks[k] for k in safety}, {k: v for k, v in checks.items() if k not in safety}


def check_arguments(scenario="peng2020", actuator_limits=None, duration=None):
    """Validate reproduce()'s run arguments without running or writing anything.

    Args:
        scenario: preset name or Scenario.
        actuator_limits: None, or three finite positive limits [N, N, N m].
        duration: None, or [s] finite, at least SAMPLE_DT (one recorded sample) and at
            most MAX_DURATION_FACTOR times the scenario's own duration.
    Returns:
        the Scenario (before duration/limits are applied).
    Raises:
        ValueError / TypeError naming the argument.
    """
    sc = make_scenario(scenario) if isinstance(scenario, str) else scenario
    if duration is not None:
        if isinstance(duration, bool) or not isinstance(duration, (int, float, np.integer, np.floating)):
            raise TypeError(f"duration must be a number of seconds or None, got {type(duration).__name__}")
        d, cap = float(duration), MAX_DURATION_FACTOR * sc.duration
        if not (math.isfinite(d) and SAMPLE_DT <= d <= cap):
            raise ValueError(f"duration must be a finite number of seconds from {SAMPLE_DT:g} (one sample) to "
                             f"{cap:g} ({MAX_DURATION_FACTOR:g} x the scenario's {sc.duration:g} s), got {duration!r}")
    if actuator_limits is not None:
        try:
            lim = np.asarray(actuator_limits, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"actuator_limits must be None or three numbers [N, N, N m], got {actuator_limits!r}") from None
        if lim.shape != (3,) or not np.all(np.isfinite(lim)) or np.any(lim <= 0):
            raise ValueError(f"actuator_limits must be three finite positive numbers [N, N, N m], got {actuator_limits!r}")
    return sc


def _is_result_file(path: pathlib.Path) -> bool:
    """True for a file reproduce() writes: trajectory.npz, metrics.json, fig*.png."""
    return path.is_file() and (path.name in ("trajectory.npz", "metrics.json")
                               or (path.name.startswith("fig") and path.suffix == ".png"))


def nearest_existing(path) -> pathlib.Path:
    """`path` itself if it exists, else its nearest existing ancestor (absolute)."""
    p = pathlib.Path(path).absolute()
    return next(q for q in (p, *p.parents) if q.exists())


def writable_dir(path) -> bool:
    """Whether `path` is a directory this process can create entries in."""
    p = pathlib.Path(path)
    return p.is_dir() and os.access(p, os.W_OK | os.X_OK)


def check_output_dir(out_dir, overwrite=False) -> pathlib.Path:
    """Check that out_dir can become the result directory, without touching the disk.

    It must be absent (its nearest existing ancestor a directory) or an existing
    empty directory. With overwrite it may also be an earlier result directory:
    one holding only files reproduce() writes (trajectory.npz, metrics.json,
    fig*.png), so that a mistyped --out (a home or source directory) is never
    deleted; the current directory is never replaced.

    Returns:
        out_dir as a Path.
    Raises:
        ValueError naming out_dir; OSError if the path cannot even be inspected.
    """
    if str(out_dir).strip() == "":
        raise ValueError("the output directory is an empty string: give a path")
    out = pathlib.Path(out_dir)
    _check_name_lengths(out)  # first: a name too long makes every look-up below an OSError
    if out.is_symlink() and not out.exists():
        raise ValueError(f"output directory {str(out)!r} is a symbolic link to nothing (dangling, or a loop)")
    if out.exists():
        if not out.is_dir():
            raise ValueError(f"output directory {str(out)!r} exists and is not a directory")
        cwd, real = pathlib.Path.cwd().resolve(), out.resolve()
        if cwd == real or real in cwd.parents:  # the result directory is renamed into place: never this one
            raise ValueError(f"output directory {str(out)!r} is or contains the current directory; refusing to "
                             f"replace it (give a new subdirectory, e.g. --out results)")
        entries = list(out.iterdir())
        if entries and not overwrite:
            raise ValueError(f"output directory {str(out)!r} is not empty; pass --overwrite (overwrite=True) "
                             f"to replace an earlier result there")
        if entries:
            other = sorted(e.name for e in entries if not _is_result_file(e))
            if other:
                raise ValueError(f"output directory {str(out)!r} holds files reproduce does not write "
                                 f"({', '.join(other[:5])}{', ...' if len(other) > 5 else ''}); "
                                 f"refusing to replace it even with --overwrite")
    else:
        anc = nearest_existing(out)
        if not anc.is_dir():
            raise ValueError(f"cannot create output directory {str(out)!r}: {str(anc)!r} is not a directory")
        if not writable_dir(anc):
            raise ValueError(f"cannot create output directory {str(out)!r}: {str(anc)!r} is not writable")
    if out.exists() and not writable_dir(out):
        raise ValueError(f"output directory {str(out)!r} is not writable")
    return out


def _side_name(name: str, kind: str, tag: str) -> str:
    """The name of _write_atomically's temporary ("tmp") or replaced ("old") directory beside `name`."""
    return f".{name}.{kind}-{tag}"


TMP_NAME_EXTRA = len(_side_name("", "tmp", "9" * 7 + "-" + "f" * 8))  # a pid of up to 7 digits, 8 hex digits


def _check_name_lengths(out: pathlib.Path) -> None:
    """ValueError if a name along out, or the temporary directory beside it, is longer than the file system takes
    (checked before a run, which would otherwise end in an OSError after the simulation, with folders made)."""
    absolute = out.absolute()
    try:
        if out.is_symlink():  # _write_atomically replaces the link's target: its name makes the temporary one
            absolute = pathlib.Path(os.path.realpath(out))  # (never raises: a loop or a dangling link is refused later)
    except OSError:
        pass

    def exists(q):
        try:
            return q.exists()
        except OSError:  # a name too long to even look up
            return False

    anc = next(q for q in (absolute, *absolute.parents) if exists(q))
    try:
        name_max = os.pathconf(anc if anc.is_dir() else anc.parent, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):
        name_max = 255

    def size(name):  # the limit is in bytes: UTF-8 takes up to 4 a character
        return len(os.fsencode(name))

    for part in absolute.relative_to(anc).parts if absolute != anc else ():
        if size(part) > name_max:
            raise ValueError(f"output directory {str(out)!r}: the name {part[:40]!r}... is {size(part)} bytes, "
                             f"longer than this file system's {name_max}")
    if size(absolute.name) + TMP_NAME_EXTRA > name_max:
        raise ValueError(f"output directory {str(out)!r}: its name is {size(absolute.name)} bytes; at most "
                         f"{name_max - TMP_NAME_EXTRA} here (the temporary directory beside it adds "
                         f"{TMP_NAME_EXTRA})")


def _write_atomically(out: pathlib.Path, write, overwrite: bool) -> None:
    """Fill a fresh directory beside out with write(tmp_dir), then rename it to out.

    Either out ends up holding exactly what write() produced, or (on any error)
    out is left as it was and the temporary directory is removed.
    """
    out = out.resolve() if out.is_symlink() else out.absolute()  # replace the directory, not a link to it
    parent = out.parent
    parent.mkdir(parents=True, exist_ok=True)
    tag = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp = parent / _side_name(out.name, "tmp", tag)
    tmp.mkdir()  # same filesystem as out, so the renames below are atomic
    try:
        write(tmp)
        if out.exists():
            check_output_dir(out, overwrite)  # again: it may have changed while the simulation ran
            old = parent / _side_name(out.name, "old", tag)
            os.rename(out, old)
            try:
                os.rename(tmp, out)
            except BaseException:
                os.rename(old, out)
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def reproduce(out_dir, scenario="peng2020", actuator_limits=None, duration=None, progress=True, figures=True,
              overwrite=False):
    """Run, write trajectory.npz, metrics.json and (figures=True) the paper's Figures 3-8 to out_dir.

    Every argument is checked before anything runs or is written (check_arguments,
    check_output_dir). The files are written into a temporary directory beside
    out_dir that is then renamed to out_dir, so a failure leaves out_dir as it was.

    Args:
        out_dir: result directory; must be absent or empty unless overwrite.
        scenario, actuator_limits, duration: as in simulate() (see check_arguments for the ranges).
        progress: show a progress bar.
        figures: also draw fig3..fig8 PNGs (about 1-2 s).
        overwrite: replace an earlier result in out_dir (see check_output_dir; its old files are removed).
    Returns:
        the metrics dict (with "claims" and "informational" pass/fail entries, as in
        metrics.json, and "figures", the paths of the written PNGs).
    """
    check_arguments(scenario, actuator_limits, duration)
    out = check_output_dir(out_dir, overwrite)
    traj, wall, sc = simulate(scenario, actuator_limits=actuator_limits, duration=duration, progress=progress)
    if actuator_limits is not None and sc.name == "peng2020":
        sc = sc.replace(name=f"{sc.name} (limits {','.join(f'{x:g}' for x in actuator_limits)})")
    m = metrics(traj, sc, wall)
    m["claims"], m["informational"] = check_claims(m)
    names = []

    def write(tmp):
        np.savez(tmp / "trajectory.npz", **traj)  # uncompressed: 4.4 MB instead of 3.8 MB, 0.15 s faster
        (tmp / "metrics.json").write_text(json.dumps(m, indent=2))
        if figures:
            from .plots import write_paper_figures

            r = sc.radii
            names.extend(p.name for p in write_paper_figures(traj, tmp, {
                "R": r.R, "R_bar": r.R_bar, "R_m": r.R_m, "R_bar_m": r.R_bar_m,
                "R_o": float(sc.obstacles[0, 2]) if len(sc.obstacles) else 6.0,
                "R_bar_o": float(sc.obstacles[0, 2] + r.obstacle_margin) if len(sc.obstacles) else 7.0}))

    _write_atomically(out, write, overwrite)
    m["figures"] = [str(out / name) for name in names]
    return m
