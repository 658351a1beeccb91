"""Figures 3-8 of Peng et al. (2020) drawn from a reproduction trajectory.

The single public entry point is :func:`write_paper_figures`. It takes the
arrays of a ``trajectory.npz`` (as a plain dict) and writes six PNG files:

=============================== ==========================================
``fig3_trajectories.png``       x-y paths, obstacles, formation snapshots
``fig4_formation_errors.png``   eta_i - eta_id per component, |e_p| (log)
``fig5_velocity_recovery.png``  nu vs nu_hat, estimation error (log)
``fig6_disturbance_estimation`` zeta vs zeta_hat, estimation error (log)
``fig7_distances.png``          pair distances, edge lengths, obstacles
``fig8_control_inputs.png``     tau_u, tau_v, tau_r
=============================== ==========================================

:func:`write_actuator_figure` draws one vessel's actuator layer over an episode
(`actuators="cybership2"`): commanded vs produced tau, the shaft speeds and rudder
angles (commanded and actual) and their rates against the rate limits.

Only :class:`matplotlib.figure.Figure` and the Agg canvas are used, so the
global pyplot state (current figure, backend) is never touched and importing
this module does not import :mod:`matplotlib.pyplot`.
"""

from __future__ import annotations

import itertools
import math
import multiprocessing
import os
import pathlib
import warnings
from typing import Mapping, Sequence

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

__all__ = ["write_paper_figures", "write_actuator_figure", "DEFAULT_RADII"]

#: Radii of the paper's scenario (m): collision R/R_bar, connectivity
#: R_m/R_bar_m, obstacle R_o/R_bar_o.
DEFAULT_RADII: dict[str, float] = {
    "R": 1.0,
    "R_bar": 2.0,
    "R_m": 5.0,
    "R_bar_m": 6.0,
    "R_o": 6.0,
    "R_bar_o": 7.0,
}

DPI = 110
HULL_LENGTH = 1.255  # CyberShip II length overall (m)
HULL_WIDTH = 0.29  # CyberShip II beam (m)
N_SNAPSHOTS = 6

_COMPONENTS_NU = (
    ("u", "m/s"),
    ("v", "m/s"),
    ("r", "rad/s"),
)
_COMPONENTS_ZETA = (
    (r"\zeta_u", "m/s$^2$"),
    (r"\zeta_v", "m/s$^2$"),
    (r"\zeta_r", "rad/s$^2$"),
)
_COMPONENTS_TAU = (
    (r"\tau_u", "N"),
    (r"\tau_v", "N"),
    (r"\tau_r", "N·m"),
)


# --------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------
def _wrap_pi(angle: np.ndarray) -> np.ndarray:
    """Wrap angles to (-pi, pi].

    Args:
        angle: array of angles in rad.

    Returns:
        Array of the same shape with values in (-pi, pi].
    """
    return np.pi - np.mod(np.pi - np.asarray(angle, dtype=float), 2.0 * np.pi)


def _finite(a: np.ndarray) -> np.ndarray:
    """Return a float copy of ``a`` with +-inf replaced by NaN (plot gaps)."""
    a = np.array(a, dtype=float, copy=True)
    a[~np.isfinite(a)] = np.nan
    return a


def _ship_colors(n: int) -> list:
    """One distinct colour per ship.

    Args:
        n: number of ships.

    Returns:
        List of ``n`` RGBA tuples (tab10 up to 10 ships, tab20/hsv beyond).
    """
    if n <= 10:
        cmap = colormaps["tab10"]
        return [cmap(i) for i in range(n)]
    if n <= 20:
        cmap = colormaps["tab20"]
        return [cmap(i) for i in range(n)]
    cmap = colormaps["hsv"]
    return [cmap(i / n) for i in range(n)]


def _new_figure(width_in: float, height_in: float, hspace: float = 0.08, top: float = 0.35) -> Figure:
    """Create a pyplot-free figure with an Agg canvas attached and fixed margins.

    Fixed margins (in inches, sized for the tick labels, y labels and title
    these figures carry) replace constrained layout, which measured every text
    extent again on each save and was about half of the drawing time.

    Args:
        width_in: figure width in inches.
        height_in: figure height in inches.
        hspace: vertical gap between stacked axes (fraction of the mean axes height).
        top: top margin in inches (title space).

    Returns:
        A :class:`~matplotlib.figure.Figure` ready for ``savefig``.
    """
    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    FigureCanvasAgg(fig)
    left, right, bottom = 0.9, 0.15, 0.5  # [in]
    fig.subplots_adjust(left=left / width_in, right=1.0 - right / width_in, bottom=bottom / height_in,
                        top=1.0 - top / height_in, hspace=hspace)
    return fig


def _save(fig: Figure, path: pathlib.Path) -> pathlib.Path:
    """Write ``fig`` to ``path`` as PNG and free its artists.

    Args:
        fig: figure to save.
        path: output file.

    Returns:
        ``path``.
    """
    fig.savefig(path, dpi=DPI)
    fig.clear()
    return path


def _log_positive(a: np.ndarray) -> np.ndarray:
    """Clamp non-negative data from below so it can be drawn on a log axis.

    Zeros (e.g. an estimation error that starts exactly at zero) would
    otherwise vanish; they are lifted to 1e-10 of the data maximum.

    Args:
        a: non-negative array (NaN allowed).

    Returns:
        Array with every finite value >= a small positive floor.
    """
    a = _finite(a)
    finite = a[np.isfinite(a)]
    top = float(finite.max()) if finite.size else 1.0
    floor = max(top * 1e-10, np.finfo(float).tiny)
    return np.where(np.isfinite(a), np.maximum(a, floor), np.nan)


def _ship_legend(ax, colors: Sequence, extra: Sequence[Line2D] = (), **kw) -> None:
    """Put a compact legend "ASV 1..N" (+ optional style proxies) on ``ax``.

    Args:
        ax: axes receiving the legend.
        colors: ship colours, index i is "ASV i+1".
        extra: additional proxy artists (e.g. "true"/"estimate" styles).
        **kw: forwarded to :meth:`Axes.legend`.
    """
    handles = [Line2D([], [], color=c, lw=1.6, label=f"ASV {i + 1}") for i, c in enumerate(colors)]
    handles += list(extra)
    kw.setdefault("loc", "best")
    kw.setdefault("ncol", min(len(handles), 8))
    kw.setdefault("fontsize", "small")
    kw.setdefault("framealpha", 0.85)
    ax.legend(handles=handles, **kw)


def _hull_vertices(x: float, y: float, psi: float, length: float) -> np.ndarray:
    """Pointed hull outline of a CyberShip II, scaled to ``length``.

    Args:
        x: east/x position of the hull centre (m).
        y: north/y position (m).
        psi: heading (rad, from the x axis).
        length: drawn length overall (m); the beam keeps the true ratio.

    Returns:
        (5, 2) array of polygon vertices in the plot frame.
    """
    half_l = 0.5 * length
    half_w = 0.5 * length * HULL_WIDTH / HULL_LENGTH
    body = np.array(
        [
            [-half_l, -half_w],
            [0.35 * half_l, -half_w],
            [half_l, 0.0],
            [0.35 * half_l, half_w],
            [-half_l, half_w],
        ]
    )
    c, s = np.cos(psi), np.sin(psi)
    rot = np.array([[c, -s], [s, c]])
    return body @ rot.T + np.array([x, y])


def _radii(radii: Mapping[str, float] | None) -> dict[str, float]:
    """Merge user radii over :data:`DEFAULT_RADII`.

    Args:
        radii: partial or complete mapping, or None.

    Returns:
        Complete dict of the six radii.
    """
    out = dict(DEFAULT_RADII)
    if radii:
        unknown = set(radii) - set(out)
        if unknown:
            warnings.warn(f"plots: ignoring unknown radii keys {sorted(unknown)}", stacklevel=3)
        out.update({k: float(v) for k, v in radii.items() if k in out})
    return out


def _obstacles(traj: Mapping) -> np.ndarray:
    """Obstacle table of a trajectory without padding slots.

    Args:
        traj: trajectory mapping; ``obstacles`` (K, 3) x, y, radius may be absent.

    Returns:
        (K', 3) array of the finite rows with radius > 0 (radius 0 marks an
        unused slot in the simulator's padded tables).
    """
    obs = np.asarray(traj.get("obstacles", np.zeros((0, 3))), dtype=float).reshape(-1, 3)
    return obs[np.all(np.isfinite(obs), axis=1) & (obs[:, 2] > 0)]


def _threshold(ax, value: float, label: str, hard: bool) -> None:
    """Draw a labelled horizontal threshold line.

    Args:
        ax: target axes.
        value: threshold (m).
        label: legend label.
        hard: True for a constraint that must never be crossed (solid black),
            False for the edge of the potential's active band (dotted black).
    """
    if hard:
        ax.axhline(value, color="k", ls="-", lw=1.8, label=label, zorder=1)
    else:
        ax.axhline(value, color="k", ls=":", lw=1.5, label=label, zorder=1)


def _shade_forbidden(ax, lo: float, hi: float) -> None:
    """Shade the forbidden distance range [lo, hi] in light red (limits kept)."""
    ylim = ax.get_ylim()
    ax.axhspan(lo, hi, color="tab:red", alpha=0.12, lw=0, zorder=0)
    ax.set_ylim(ylim)


def _symlog_if_wide(ax, data: np.ndarray) -> bool:
    """Switch ``ax`` to a symmetric-log y axis when the data span > 2 decades.

    The span is measured as peak |value| over the median non-zero |value|,
    so that a large start-up transient or chattering does not squash the
    steady-state signal into a flat line.

    Args:
        ax: axes to adjust.
        data: values drawn on ``ax``.

    Returns:
        True if symlog was applied.
    """
    a = np.abs(data[np.isfinite(data)])
    a = a[a > 0]
    if a.size == 0:
        return False
    peak = float(a.max())
    typical = float(np.median(a))
    if peak / typical <= 100.0:
        return False
    ax.set_yscale("symlog", linthresh=max(typical, peak * 1e-6))
    return True


def _time_axes(fig: Figure, nrows: int, height_ratios: Sequence[float] | None = None):
    """Stacked subplots sharing the time axis.

    Args:
        fig: target figure.
        nrows: number of rows.
        height_ratios: optional relative heights.

    Returns:
        1-D array of axes.
    """
    axes = fig.subplots(nrows, 1, sharex=True, gridspec_kw={"height_ratios": height_ratios})
    axes = np.atleast_1d(axes)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return axes


# --------------------------------------------------------------------------
# one helper per figure
# --------------------------------------------------------------------------
def _fig3_trajectories(traj: Mapping, rad: dict, path: pathlib.Path) -> pathlib.Path:
    """Figure 3: planar trajectories, obstacles and formation snapshots.

    Ships are solid lines, their formation targets eta_id dashed thin lines;
    obstacles are filled discs of their own radius, with a dashed circle at
    radius + (R_bar_o - R_o) (= R_bar_o in the paper's scenario) marking the
    outer edge of the avoidance band. At ``N_SNAPSHOTS`` evenly spaced times
    the hulls are drawn as oriented polygons linked by the graph edges.

    Args:
        traj: trajectory arrays (needs t, eta, eta_des; edges, obstacles optional).
        rad: complete radii dict.
        path: output file.

    Returns:
        ``path``.
    """
    t = np.asarray(traj["t"], dtype=float)
    eta = _finite(traj["eta"])
    eta_des = _finite(traj["eta_des"])
    edges = np.asarray(traj.get("edges", np.zeros((0, 2))), dtype=int).reshape(-1, 2)
    obstacles = _obstacles(traj)
    n_t, n = eta.shape[:2]
    colors = _ship_colors(n)

    fig = _new_figure(8.5, 8.0)
    ax = fig.subplots()
    ax.grid(True, alpha=0.3)

    # data extent -> hull scale
    xy = np.concatenate([eta[..., :2].reshape(-1, 2), eta_des[..., :2].reshape(-1, 2)])
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    lo = xy.min(axis=0) if xy.size else np.zeros(2)
    hi = xy.max(axis=0) if xy.size else np.ones(2)
    band_extra = rad["R_bar_o"] - rad["R_o"]
    for ox, oy, orad in obstacles:
        r_out = orad + max(band_extra, 0.0)
        lo = np.minimum(lo, [ox - r_out, oy - r_out])
        hi = np.maximum(hi, [ox + r_out, oy + r_out])
    extent = float(np.max(hi - lo)) if np.all(np.isfinite(hi - lo)) else 10.0
    extent = max(extent, 1.0)
    hull_len = max(HULL_LENGTH, 0.025 * extent)

    # obstacles
    for k, (ox, oy, orad) in enumerate(obstacles):
        ax.add_patch(
            Circle((ox, oy), orad, facecolor="0.55", edgecolor="0.25", alpha=0.75, zorder=2,
                   label="obstacle" if k == 0 else None)
        )
        ax.add_patch(
            Circle((ox, oy), orad + band_extra, fill=False, edgecolor="0.25", ls="--", lw=1.0,
                   zorder=2, label=r"$\bar R_o$ band" if k == 0 else None)
        )
        ax.annotate(f"O{k + 1}", (ox, oy), ha="center", va="center", fontsize="small",
                    color="white", zorder=3)

    # paths
    for i in range(n):
        ax.plot(eta_des[:, i, 0], eta_des[:, i, 1], ls="--", lw=0.8, color=colors[i], alpha=0.8,
                zorder=3)
        ax.plot(eta[:, i, 0], eta[:, i, 1], lw=1.5, color=colors[i], zorder=4)
        ax.plot(eta[0, i, 0], eta[0, i, 1], "o", ms=4, color=colors[i], zorder=5)

    # formation snapshots
    idx = np.unique(np.linspace(0, n_t - 1, N_SNAPSHOTS).round().astype(int))
    polys, poly_colors, segs = [], [], []
    for k in idx:
        p = eta[k]
        if not np.all(np.isfinite(p)):
            continue
        for a, b in edges:
            if 0 <= a < n and 0 <= b < n:
                segs.append(p[[a, b], :2])
        for i in range(n):
            polys.append(_hull_vertices(p[i, 0], p[i, 1], p[i, 2], hull_len))
            poly_colors.append(colors[i])
        top = p[np.argmax(p[:, 1]), :2]
        ax.annotate(f"t = {t[k]:.0f} s", top, xytext=(0, 8), textcoords="offset points",
                    ha="center", fontsize="x-small", color="0.15", zorder=7,
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.7})
    if segs:
        ax.add_collection(LineCollection(segs, colors="0.45", linewidths=0.9, zorder=5))
    if polys:
        ax.add_collection(PolyCollection(polys, facecolors=poly_colors, edgecolors="k",
                                         linewidths=0.6, zorder=6))

    # limits come from autoscaling (patches and lines update the data limits);
    # explicit set_xlim/ylim would fight the datalim-adjusted equal aspect.
    ax.margins(0.04)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("Fig. 3  Formation trajectories (solid: ships, dashed: formation targets $\\eta_{id}$)",
                 fontsize="medium")
    extra = [
        Line2D([], [], color="k", lw=1.5, label="ship path"),
        Line2D([], [], color="k", lw=0.8, ls="--", label=r"target $\eta_{id}$"),
    ]
    if segs:
        extra.append(Line2D([], [], color="0.45", lw=0.9, label="graph edge"))
    if len(obstacles):
        extra += [
            Line2D([], [], marker="o", ls="none", ms=9, mfc="0.55", mec="0.25", label="obstacle"),
            Line2D([], [], color="0.25", lw=1.0, ls="--", label=r"$\bar R_o$ band"),
        ]
    _ship_legend(ax, colors, extra, loc="upper left", ncol=2)
    return _save(fig, path)


def _fig4_formation_errors(traj: Mapping, path: pathlib.Path) -> pathlib.Path:
    """Figure 4: formation errors eta_i - eta_id and the position-error norm.

    Args:
        traj: trajectory arrays (needs t, eta, eta_des).
        path: output file.

    Returns:
        ``path``.
    """
    t = np.asarray(traj["t"], dtype=float)
    err = _finite(traj["eta"]) - _finite(traj["eta_des"])
    err[..., 2] = _wrap_pi(err[..., 2])
    n = err.shape[1]
    colors = _ship_colors(n)

    fig = _new_figure(9.0, 10.0)
    axes = _time_axes(fig, 4, [1, 1, 1, 1.1])
    labels = (r"$x_i - x_{id}$ (m)", r"$y_i - y_{id}$ (m)", r"$\psi_i - \psi_{id}$ (rad)")
    for c in range(3):
        for i in range(n):
            axes[c].plot(t, err[:, i, c], lw=1.1, color=colors[i])
        axes[c].set_ylabel(labels[c])
    norm = np.hypot(err[..., 0], err[..., 1])
    for i in range(n):
        axes[3].plot(t, _log_positive(norm[:, i]), lw=1.1, color=colors[i])
    axes[3].set_yscale("log")
    axes[3].set_ylabel(r"$\|p_i - p_{id}\|$ (m)")
    axes[-1].set_xlabel("t (s)")
    axes[-1].set_xlim(t[0], t[-1])
    axes[0].set_title("Fig. 4  Formation errors", fontsize="medium")
    _ship_legend(axes[0], colors, loc="upper right")
    return _save(fig, path)


def _fig_estimation(t: np.ndarray, true: np.ndarray, est: np.ndarray, components, title: str,
                    err_label: str, path: pathlib.Path) -> pathlib.Path:
    """Shared layout of Figures 5 and 6: true vs estimate and error norm.

    Args:
        t: (T,) time (s).
        true: (T, N, 3) true signal.
        est: (T, N, 3) estimate.
        components: three (symbol, unit) tuples (symbol in mathtext).
        title: figure title.
        err_label: y label of the error-norm subplot.
        path: output file.

    Returns:
        ``path``.
    """
    true = _finite(true)
    est = _finite(est)
    n = true.shape[1]
    colors = _ship_colors(n)

    fig = _new_figure(9.0, 10.0)
    axes = _time_axes(fig, 4, [1, 1, 1, 0.8])
    for c, (sym, unit) in enumerate(components):
        for i in range(n):
            axes[c].plot(t, true[:, i, c], lw=1.3, color=colors[i])
            axes[c].plot(t, est[:, i, c], lw=1.0, ls="--", color=colors[i])
        axes[c].set_ylabel(f"${sym}$ ({unit})")
    err = np.linalg.norm(true - est, axis=2)
    for i in range(n):
        axes[3].plot(t, _log_positive(err[:, i]), lw=1.0, color=colors[i])
    axes[3].set_yscale("log")
    axes[3].set_ylabel(err_label)
    axes[-1].set_xlabel("t (s)")
    axes[-1].set_xlim(t[0], t[-1])
    axes[0].set_title(title, fontsize="medium")
    styles = [
        Line2D([], [], color="k", lw=1.3, label="true"),
        Line2D([], [], color="k", lw=1.0, ls="--", label="estimate"),
    ]
    _ship_legend(axes[0], colors, styles, loc="upper right")
    return _save(fig, path)


def _fig5_velocity_recovery(traj: Mapping, path: pathlib.Path) -> pathlib.Path:
    """Figure 5: body velocities nu and their observer estimates nu_hat.

    Args:
        traj: trajectory arrays (needs t, nu, nu_hat).
        path: output file.

    Returns:
        ``path``.
    """
    return _fig_estimation(
        np.asarray(traj["t"], dtype=float), traj["nu"], traj["nu_hat"], _COMPONENTS_NU,
        r"Fig. 5  Velocity recovery: $\nu_i$ (solid) and $\hat\nu_i$ (dashed)",
        r"$\|\nu_i - \hat\nu_i\|$ (mixed)", path,
    )


def _fig6_disturbance_estimation(traj: Mapping, path: pathlib.Path) -> pathlib.Path:
    """Figure 6: lumped disturbance zeta and its estimate zeta_hat.

    Args:
        traj: trajectory arrays (needs t, zeta, zeta_hat).
        path: output file.

    Returns:
        ``path``.
    """
    return _fig_estimation(
        np.asarray(traj["t"], dtype=float), traj["zeta"], traj["zeta_hat"], _COMPONENTS_ZETA,
        r"Fig. 6  Disturbance estimation: $\zeta_i$ (solid) and $\hat\zeta_i$ (dashed)",
        r"$\|\zeta_i - \hat\zeta_i\|$ (mixed)", path,
    )


def _min_note(ax, dist: np.ndarray, t: np.ndarray, what: str) -> None:
    """Mark the global minimum of a (T, M) distance array on ``ax`` and title it."""
    if dist.size == 0 or not np.any(np.isfinite(dist)):
        ax.set_title(f"{what}   (none)", fontsize="small", loc="left")
        return
    k, j = np.unravel_index(np.nanargmin(dist), dist.shape)
    ax.plot(t[k], dist[k, j], "kv", ms=6, zorder=6)
    ax.set_title(f"{what}   (min {dist[k, j]:.2f} m at t = {t[k]:.1f} s)", fontsize="small",
                 loc="left")


def _max_note(ax, dist: np.ndarray, t: np.ndarray, what: str) -> None:
    """Mark the global maximum of a (T, M) distance array on ``ax`` and title it."""
    if dist.size == 0 or not np.any(np.isfinite(dist)):
        ax.set_title(f"{what}   (none)", fontsize="small", loc="left")
        return
    k, j = np.unravel_index(np.nanargmax(dist), dist.shape)
    ax.plot(t[k], dist[k, j], "k^", ms=6, zorder=6)
    ax.set_title(f"{what}   (max {dist[k, j]:.2f} m at t = {t[k]:.1f} s)", fontsize="small",
                 loc="left")


def _fig7_distances(traj: Mapping, rad: dict, path: pathlib.Path) -> pathlib.Path:
    """Figure 7: collision, connectivity and obstacle distances.

    (a) every pair |p_i - p_j| with R and R_bar; (b) every graph edge with
    R_m and R_bar_m; (c) every ship-to-obstacle-centre distance with lines at
    the obstacle radius (R_o) and radius + (R_bar_o - R_o) -- with obstacles of
    different radii, the clearance to each disc edge instead. Each panel notes
    its extreme value (min for a/c, max for b).

    Args:
        traj: trajectory arrays (needs t, eta; edges, obstacles optional).
        rad: complete radii dict.
        path: output file.

    Returns:
        ``path``.
    """
    t = np.asarray(traj["t"], dtype=float)
    p = _finite(traj["eta"])[..., :2]
    n = p.shape[1]
    edges = np.asarray(traj.get("edges", np.zeros((0, 2))), dtype=int).reshape(-1, 2)
    obstacles = _obstacles(traj)
    colors = _ship_colors(n)

    fig = _new_figure(9.0, 10.5, hspace=0.16, top=0.65)  # room for the panel titles and suptitle
    axes = _time_axes(fig, 3)

    # (a) all pairs
    ax = axes[0]
    pairs = list(itertools.combinations(range(n), 2))
    pair_cols = _ship_colors(len(pairs)) if pairs else []
    d_pairs = np.stack([np.linalg.norm(p[:, a] - p[:, b], axis=1) for a, b in pairs], axis=1) \
        if pairs else np.zeros((len(t), 0))
    for m, (a, b) in enumerate(pairs):
        ax.plot(t, d_pairs[:, m], lw=1.0, color=pair_cols[m], label=f"{a + 1}–{b + 1}")
    _threshold(ax, rad["R"], f"R = {rad['R']:g} m (collision)", hard=True)
    _threshold(ax, rad["R_bar"], rf"$\bar R$ = {rad['R_bar']:g} m", hard=False)
    ax.set_ylabel(r"$\|p_i - p_j\|$ (m)")
    ax.set_ylim(bottom=0)
    _shade_forbidden(ax, 0.0, rad["R"])
    _min_note(ax, d_pairs, t, "(a) inter-vessel distances, all pairs")
    ax.legend(fontsize="x-small", ncol=min(6, max(1, (len(pairs) + 2) // 2)), loc="upper right",
              framealpha=0.85)

    # (b) graph edges
    ax = axes[1]
    valid_edges = [(a, b) for a, b in edges if 0 <= a < n and 0 <= b < n]
    d_edges = np.stack([np.linalg.norm(p[:, a] - p[:, b], axis=1) for a, b in valid_edges],
                       axis=1) if valid_edges else np.zeros((len(t), 0))
    edge_cols = _ship_colors(len(valid_edges)) if valid_edges else []
    for m, (a, b) in enumerate(valid_edges):
        ax.plot(t, d_edges[:, m], lw=1.3, color=edge_cols[m], label=f"edge {a + 1}–{b + 1}")
    _threshold(ax, rad["R_m"], f"$R_m$ = {rad['R_m']:g} m", hard=False)
    _threshold(ax, rad["R_bar_m"], rf"$\bar R_m$ = {rad['R_bar_m']:g} m (connectivity)",
               hard=True)
    ax.set_ylabel(r"edge length $\|p_i - p_j\|$ (m)")
    top = np.nanmax(d_edges) if d_edges.size and np.any(np.isfinite(d_edges)) else 0.0
    ax.set_ylim(0.0, 1.12 * max(top, rad["R_bar_m"]))
    _shade_forbidden(ax, rad["R_bar_m"], ax.get_ylim()[1])
    _max_note(ax, d_edges, t, "(b) communication-graph edge lengths")
    ax.legend(fontsize="x-small", ncol=3, loc="lower right", framealpha=0.85)

    # (c) obstacles. R_o is each obstacle's own radius and the avoidance band
    # ends at radius + (R_bar_o - R_o); with one common radius the distance
    # to the centre is drawn, with mixed radii the clearance to the disc edge.
    ax = axes[2]
    styles = ["-", "--", ":", "-."]
    margin = rad["R_bar_o"] - rad["R_o"]
    mixed = len(obstacles) > 1 and np.ptp(obstacles[:, 2]) > 1e-9
    r_o = float(obstacles[0, 2]) if len(obstacles) else rad["R_o"]
    d_obs = []
    for k, (ox, oy, orad) in enumerate(obstacles):
        d = np.linalg.norm(p - np.array([ox, oy]), axis=2) - (orad if mixed else 0.0)
        d_obs.append(d)
        for i in range(n):
            ax.plot(t, d[:, i], lw=1.1, color=colors[i], ls=styles[k % len(styles)])
    d_obs_arr = np.concatenate(d_obs, axis=1) if d_obs else np.zeros((len(t), 0))
    if mixed:
        _threshold(ax, 0.0, "obstacle edge ($R_o$)", hard=True)
        _threshold(ax, margin, rf"$\bar R_o - R_o$ = {margin:g} m", hard=False)
        ax.set_ylabel("clearance to obstacle edge (m)")
        ax.set_ylim(bottom=min(0.0, float(np.nanmin(d_obs_arr)) if np.any(np.isfinite(d_obs_arr))
                               else 0.0) - 0.5)
        _shade_forbidden(ax, ax.get_ylim()[0], 0.0)
    else:
        _threshold(ax, r_o, f"$R_o$ = {r_o:g} m (obstacle)", hard=True)
        _threshold(ax, r_o + margin, rf"$\bar R_o$ = {r_o + margin:g} m", hard=False)
        ax.set_ylabel("distance to obstacle centre (m)")
        ax.set_ylim(bottom=0)
        _shade_forbidden(ax, 0.0, r_o)
    _min_note(ax, d_obs_arr, t, "(c) ship–obstacle clearances" if mixed
              else "(c) ship–obstacle-centre distances")
    handles = [Line2D([], [], color=c, lw=1.3, label=f"ASV {i + 1}") for i, c in enumerate(colors)]
    handles += [Line2D([], [], color="k", lw=1.1, ls=styles[k % len(styles)], label=f"obstacle {k + 1}")
                for k in range(len(obstacles))]
    handles += [h for h in ax.get_lines() if h.get_label() and not h.get_label().startswith("_")]
    ax.legend(handles=handles, fontsize="x-small", ncol=4, loc="upper right", framealpha=0.85)

    axes[-1].set_xlabel("t (s)")
    axes[-1].set_xlim(t[0], t[-1])
    fig.suptitle("Fig. 7  Collision avoidance, connectivity preservation, obstacle avoidance",
                 fontsize="medium")
    return _save(fig, path)


def _fig8_control_inputs(traj: Mapping, path: pathlib.Path) -> pathlib.Path:
    """Figure 8: applied forces and moment per ship.

    Each component uses a symmetric-log y axis when its peak exceeds the
    median non-zero magnitude by more than two decades, otherwise linear.

    Args:
        traj: trajectory arrays (needs t, tau).
        path: output file.

    Returns:
        ``path``.
    """
    t = np.asarray(traj["t"], dtype=float)
    tau = _finite(traj["tau"])
    n = tau.shape[1]
    colors = _ship_colors(n)

    fig = _new_figure(9.0, 8.5)
    axes = _time_axes(fig, 3)
    for c, (sym, unit) in enumerate(_COMPONENTS_TAU):
        for i in range(n):
            axes[c].plot(t, tau[:, i, c], lw=0.9, color=colors[i])
        scale = " (symlog)" if _symlog_if_wide(axes[c], tau[..., c]) else ""
        axes[c].set_ylabel(f"${sym}$ ({unit}){scale}")
    axes[-1].set_xlabel("t (s)")
    axes[-1].set_xlim(t[0], t[-1])
    axes[0].set_title("Fig. 8  Control inputs", fontsize="medium")
    _ship_legend(axes[0], colors, loc="upper right")
    return _save(fig, path)


# --------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------
_FIGURES = (
    ("fig3_trajectories.png", ("t", "eta", "eta_des")),
    ("fig4_formation_errors.png", ("t", "eta", "eta_des")),
    ("fig5_velocity_recovery.png", ("t", "nu", "nu_hat")),
    ("fig6_disturbance_estimation.png", ("t", "zeta", "zeta_hat")),
    ("fig7_distances.png", ("t", "eta")),
    ("fig8_control_inputs.png", ("t", "tau")),
)


def _thin(traj: dict, max_samples: int) -> dict:
    """Every k-th sample of the time series so at most max_samples remain (rendering
    5,000-point lines dominated the reproduction's wall time). The last sample is kept."""
    t = traj.get("t")
    if t is None or max_samples <= 0 or len(t) <= max_samples:
        return traj
    k = int(np.ceil(len(t) / max_samples))
    idx = np.unique(np.r_[np.arange(0, len(t), k), len(t) - 1])
    return {key: (v[idx] if v.ndim >= 1 and v.shape[0] == len(t) else v) for key, v in traj.items()}


def write_paper_figures(traj: Mapping[str, np.ndarray], out_dir,
                        radii: Mapping[str, float] | None = None, max_samples: int = 1300) -> list[pathlib.Path]:
    """Write the paper's Figures 3-8 as PNG files.

    Args:
        traj: mapping of numpy arrays, e.g. ``dict(np.load("trajectory.npz"))``:
            ``t`` (T,); ``eta``, ``nu``, ``nu_hat``, ``zeta``, ``zeta_hat``,
            ``tau``, ``eta_des`` (T, N, 3); ``theta`` (T,) (unused);
            ``edges`` (E, 2) 0-based vessel indices; ``obstacles`` (K, 3)
            x, y, radius. A figure whose arrays are missing is skipped with
            a warning; ``edges``/``obstacles`` may be absent or empty.
        out_dir: directory for the PNGs (created if needed).
        radii: optional overrides of ``R, R_bar, R_m, R_bar_m, R_o, R_bar_o``
            (defaults 1, 2, 5, 6, 6, 7 m).
        max_samples: plot every k-th sample so at most this many remain (0: all);
            the figures of a 250 s run at 0.05 s then show every 0.2 s.

    Returns:
        Paths of the written files, in figure order.
    """
    traj = {k: np.asarray(traj[k]) for k in traj}  # e.g. NpzFile: load each array once
    traj = _thin(traj, max_samples)
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rad = _radii(radii)
    writers = {
        "fig3_trajectories.png": lambda p: _fig3_trajectories(traj, rad, p),
        "fig4_formation_errors.png": lambda p: _fig4_formation_errors(traj, p),
        "fig5_velocity_recovery.png": lambda p: _fig5_velocity_recovery(traj, p),
        "fig6_disturbance_estimation.png": lambda p: _fig6_disturbance_estimation(traj, p),
        "fig7_distances.png": lambda p: _fig7_distances(traj, rad, p),
        "fig8_control_inputs.png": lambda p: _fig8_control_inputs(traj, p),
    }
    todo = []
    for name, needed in _FIGURES:
        missing = [k for k in needed if k not in traj]
        if missing:
            warnings.warn(f"plots: skipping {name}, trajectory lacks {missing}", stacklevel=2)
            continue
        todo.append(name)
    global _JOB
    _JOB = (writers, out)
    workers = min(len(todo), os.cpu_count() or 1, 2)
    if workers > 1 and "fork" in multiprocessing.get_all_start_methods():
        # matplotlib's per-figure layout and text cost is what the reproduction waits for: draw the
        # figures in forked workers (they inherit the loaded trajectory and modules)
        with multiprocessing.get_context("fork").Pool(workers) as pool:
            written = pool.map(_write_one, todo)
    else:
        written = [_write_one(name) for name in todo]
    _JOB = None
    return written


_JOB = None


def _write_one(name: str) -> pathlib.Path:
    writers, out = _JOB
    return writers[name](out / name)


# --------------------------------------------------------------------------
# actuator layer (not a paper figure)
# --------------------------------------------------------------------------
def write_actuator_figure(t, tau_cmd, tau, commands, state, path, actuators=None, title=None) -> pathlib.Path:
    """One vessel's actuators over an episode, next to the force they produce.

    Left column: X, Y, N commanded (tau_cmd, dashed) and produced (tau); the force not
    produced |tau_cmd - tau|. Right column: shaft speeds n1, n2, n3 [rps] and rudder angles
    delta1, delta2 [deg], actual (solid) and commanded (dotted), and their rates (finite
    differences of the actual state) against the rate limits (dashed).

    Args:
        t: (T,) times [s]; tau_cmd, tau: (T, 3) [N, N, N m]; commands, state: (T, 5)
            (n1, n2, n3 [rps], delta1, delta2 [rad]), as the infos' actuator_commands and
            actuator_state of one vessel.
        path: output PNG file.
        actuators: `asv_envs.core.actuators.Actuators` whose limits are drawn (default: CyberShip II).
        title: figure title.
    Returns:
        the written path.
    """
    from ..core.actuators import Actuators

    act = Actuators() if actuators is None else actuators
    t = np.asarray(t, dtype=float)
    tau_cmd, tau = _finite(np.asarray(tau_cmd, dtype=float)), _finite(np.asarray(tau, dtype=float))
    cmd, x = np.asarray(commands, dtype=float).copy(), np.asarray(state, dtype=float).copy()
    if not (tau_cmd.shape == tau.shape == (len(t), 3) and cmd.shape == x.shape == (len(t), 5)):
        raise ValueError("write_actuator_figure: t (T,), tau_cmd and tau (T, 3), commands and state (T, 5) expected")
    cmd[:, 3:] = np.degrees(cmd[:, 3:])
    x[:, 3:] = np.degrees(x[:, 3:])
    dt = np.diff(t)
    rate = np.diff(x, axis=0) / dt[:, None] if len(t) > 1 else np.zeros((0, 5))
    tr = t[1:]
    fig = _new_figure(13.0, 9.0, hspace=0.12)
    fig.subplots_adjust(wspace=0.28)
    axes = fig.subplots(4, 2, sharex=True)
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
    names = [("X", "N"), ("Y", "N"), ("N", "N m")]
    for c, (sym, unit) in enumerate(names):
        ax = axes[c, 0]
        ax.plot(t, tau[:, c], lw=0.9, color="C0", label="produced")
        ax.plot(t, tau_cmd[:, c], lw=0.9, ls="--", color="C3", label="commanded")
        ax.set_ylabel(f"${sym}$ ({unit})")
    axes[0, 0].legend(loc="upper right", fontsize="small")
    un = np.abs(tau_cmd - tau)
    for c, (sym, _) in enumerate(names):
        axes[3, 0].plot(t, un[:, c], lw=0.8, label=f"$|\\Delta {sym}|$")
    axes[3, 0].set_ylabel("not produced")
    axes[3, 0].legend(loc="upper right", fontsize="small", ncol=3)
    shaft = [("$n_1$", "C0"), ("$n_2$", "C1"), ("$n_3$ (bow)", "C2")]
    for j, (lab, col) in enumerate(shaft):
        axes[0, 1].plot(t, x[:, j], lw=0.9, color=col, label=lab)
        axes[0, 1].plot(t, cmd[:, j], lw=0.6, ls=":", color=col)
        axes[2, 1].plot(tr, rate[:, j], lw=0.7, color=col)
    axes[0, 1].set_ylabel("shaft (rps)")
    axes[0, 1].legend(loc="upper right", fontsize="small", ncol=3)
    for j, (lab, col) in enumerate([("$\\delta_1$", "C0"), ("$\\delta_2$", "C1")]):
        axes[1, 1].plot(t, x[:, 3 + j], lw=0.9, color=col, label=lab)
        axes[1, 1].plot(t, cmd[:, 3 + j], lw=0.6, ls=":", color=col)
        axes[3, 1].plot(tr, rate[:, 3 + j], lw=0.7, color=col)
    dmax = math.degrees(act.delta_max)
    axes[1, 1].axhline(dmax, color="k", ls="--", lw=0.6)
    axes[1, 1].axhline(-dmax, color="k", ls="--", lw=0.6)
    axes[1, 1].set_ylabel("rudder (deg)")
    axes[1, 1].legend(loc="upper right", fontsize="small", ncol=2)
    for lim, col in ((act.n_rate_max, "C0"), (act.n3_rate_max, "C2")):
        axes[2, 1].axhline(lim, color=col, ls="--", lw=0.6)
        axes[2, 1].axhline(-lim, color=col, ls="--", lw=0.6)
    axes[2, 1].set_ylabel("shaft rate (rps/s)")
    r = math.degrees(act.delta_rate_max)
    axes[3, 1].axhline(r, color="k", ls="--", lw=0.6)
    axes[3, 1].axhline(-r, color="k", ls="--", lw=0.6)
    axes[3, 1].set_ylabel("rudder rate (deg/s)")
    for ax in axes[3]:
        ax.set_xlabel("t (s)")
        ax.set_xlim(t[0], t[-1])
    if title:
        fig.suptitle(title, fontsize="medium")
    return _save(fig, pathlib.Path(path))
