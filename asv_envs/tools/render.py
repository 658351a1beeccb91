"""Single-frame rendering of the multi-ASV scene to an RGB array.

:class:`FrameRenderer` backs Gymnasium's ``render_mode="rgb_array"``; it keeps
one :class:`matplotlib.figure.Figure` with an Agg canvas and updates the same
artists on every call, so a 640x640 frame costs ~10-20 ms. :func:`show_human`
puts such a frame in an interactive window for ``render_mode="human"``.

Importing this module does not import :mod:`matplotlib.pyplot`; only
:func:`show_human` does, lazily.
"""

from __future__ import annotations

import os
import sys

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection, PolyCollection
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure

__all__ = ["FrameRenderer", "show_human", "close_human"]

HULL_LENGTH = 1.255  # CyberShip II length overall (m)
HULL_WIDTH = 0.29  # CyberShip II beam (m)
MIN_VIEW = 20.0  # smallest view extent (m)
SPREAD_FACTOR = 1.6  # view extent / fleet spread
HULL_FRACTION = 0.04  # drawn hull length / view extent (never below true size)
LEADER_EDGE = "#d4a000"  # hull outline of vessels that receive the leader
WATER = "#e4eef7"  # background colour
OBSTACLE_NEAR = 0.5  # obstacles within this many view extents of the view are included

# Pointed hull outline in body coordinates for length 1 (x forward, y starboard).
_HULL_UNIT = np.array(
    [
        [-0.5, -0.5 * HULL_WIDTH / HULL_LENGTH],
        [0.18, -0.5 * HULL_WIDTH / HULL_LENGTH],
        [0.5, 0.0],
        [0.18, 0.5 * HULL_WIDTH / HULL_LENGTH],
        [-0.5, 0.5 * HULL_WIDTH / HULL_LENGTH],
    ]
)


MAX_LABELLED = 32  # larger fleets are drawn without ship numbers (they would cover the hulls; colours still differ)


MIN_HULL_FRACTION = 0.012  # ... but at least this fraction of the view (a few pixels), never below true size


def _typical_spacing(eta: np.ndarray) -> float:
    """Median distance from each vessel to its nearest other vessel [m] (finite poses only; inf for < 2)."""
    p = eta[np.all(np.isfinite(eta), axis=1), :2]
    if len(p) < 2:
        return float("inf")
    d = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])  # drawing only: all pairs is fine
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(axis=1)))


def _nice_step(raw: float) -> float:
    """Smallest 1/2/5 x 10^k spacing that is >= ``raw`` (> 0)."""
    if not np.isfinite(raw) or raw <= 0:
        return 1.0
    mag = 10.0 ** np.floor(np.log10(raw))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * mag >= raw:
            return float(m * mag)
    return float(10.0 * mag)


def _ship_colors(n: int) -> np.ndarray:
    """(n, 4) RGBA colours, one per ship (tab10, tab20 or hsv by count)."""
    if n <= 10:
        cmap, xs = colormaps["tab10"], np.arange(n)
    elif n <= 20:
        cmap, xs = colormaps["tab20"], np.arange(n)
    else:
        cmap, xs = colormaps["hsv"], np.arange(n) / n
    return np.array([cmap(x) for x in xs]).reshape(n, 4)


def _hulls(eta: np.ndarray, length: float) -> np.ndarray:
    """Hull polygons of all vessels.

    Args:
        eta: (N, 3) poses x, y, psi.
        length: drawn hull length (m).

    Returns:
        (N, 5, 2) vertices.
    """
    c, s = np.cos(eta[:, 2]), np.sin(eta[:, 2])
    bx, by = _HULL_UNIT[:, 0] * length, _HULL_UNIT[:, 1] * length
    x = eta[:, None, 0] + c[:, None] * bx - s[:, None] * by
    y = eta[:, None, 1] + s[:, None] * bx + c[:, None] * by
    return np.stack([x, y], axis=-1)


class FrameRenderer:
    """Draw the fleet, targets, graph, obstacles and path into an RGB array.

    The figure and its artists are created once and updated in place; a new
    vessel or obstacle count is handled transparently. The frame has no axis
    ticks (too slow): a white metre grid at a 1-2-5 spacing and a labelled
    scale bar (bottom right) give the scale; time and theta are printed top
    left, the optional title top centre, ship numbers beside the hulls.

    Args:
        width: frame width in pixels.
        height: frame height in pixels.
    """

    _DPI = 100

    def __init__(self, width: int = 640, height: int = 640):
        self.width = int(width)
        self.height = int(height)
        if self.width < 64 or self.height < 64:
            raise ValueError("FrameRenderer needs at least 64x64 pixels")
        self._fig = Figure(figsize=(self.width / self._DPI, self.height / self._DPI),
                           dpi=self._DPI)
        self._canvas = FigureCanvasAgg(self._fig)
        # The axes fill the frame and have no tick machinery (tick layout
        # would cost ~2/3 of the frame time); a metre grid and a scale bar
        # are drawn by hand instead.
        self._fig.set_facecolor(WATER)
        self._ax = self._fig.add_axes((0.0, 0.0, 1.0, 1.0))
        self._ax.set_axis_off()
        self._ax_px = (float(self.width), float(self.height))
        self._build_artists()
        self._n_ships = -1
        self._labels: list = []
        self._title = None

    # ------------------------------------------------------------------
    def _build_artists(self) -> None:
        """Create every artist once (with empty data)."""
        ax = self._ax
        ax.set_autoscale_on(False)
        self._grid = LineCollection([], colors="white", linewidths=0.9, zorder=0)
        ax.add_collection(self._grid)
        (self._scalebar,) = ax.plot([], [], color="k", lw=2.5, solid_capstyle="butt", zorder=6)
        self._scale_text = ax.text(0.0, 0.0, "", ha="center", va="bottom", fontsize=8, zorder=6)
        self._title_text = ax.text(0.5, 0.985, "", transform=ax.transAxes, ha="center", va="top",
                                   fontsize=10, zorder=6)
        self._obstacles = EllipseCollection(
            [], [], [], units="xy", offsets=np.zeros((0, 2)), offset_transform=ax.transData,
            facecolors="0.55", edgecolors="0.25", linewidths=0.8, zorder=1,
        )
        ax.add_collection(self._obstacles)
        (self._path,) = ax.plot([], [], ls="--", lw=1.0, color="0.35", zorder=2)
        self._edges = LineCollection([], colors="0.4", linewidths=0.9, zorder=3)
        ax.add_collection(self._edges)
        self._errors = LineCollection([], colors="0.6", linewidths=0.6, linestyles=":", zorder=3)
        ax.add_collection(self._errors)
        self._targets = ax.scatter([], [], s=30, marker="o", facecolors="none", linewidths=1.0,
                                   zorder=4)
        self._hull_coll = PolyCollection([], linewidths=0.7, zorder=5)
        ax.add_collection(self._hull_coll)
        self._text = ax.text(
            0.015, 0.985, "", transform=ax.transAxes, ha="left", va="top", fontsize=9,
            family="DejaVu Sans Mono", zorder=6,
            bbox={"boxstyle": "round,pad=0.3", "fc": "white", "ec": "0.6", "alpha": 0.85},
        )

    # ------------------------------------------------------------------
    def _view(self, eta: np.ndarray, eta_des: np.ndarray, obstacles: np.ndarray):
        """Choose the view centre and extent.

        Centred on the fleet centroid with extent max(MIN_VIEW, 1.6 x the
        spread of ships and targets); obstacles whose disc comes within
        OBSTACLE_NEAR x extent of the view are included in full.

        Returns:
            (xmin, xmax, ymin, ymax) with equal metres per pixel on both axes.
        """
        pts = np.concatenate([eta[:, :2], eta_des[:, :2]])
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        ships = eta[np.all(np.isfinite(eta[:, :2]), axis=1), :2]
        if ships.size:
            centre = ships.mean(axis=0)
        elif pts.size:
            centre = pts.mean(axis=0)
        else:
            centre = np.zeros(2)
        if pts.size:
            half = 0.5 * max(MIN_VIEW, SPREAD_FACTOR * float(np.max(pts.max(0) - pts.min(0))))
            # the centroid need not be the box centre: keep every point inside
            half = max(half, float(np.max(np.abs(pts - centre))) * 1.1)
        else:
            half = 0.5 * MIN_VIEW
        lo, hi = centre - half, centre + half
        if len(obstacles):
            for ox, oy, r in obstacles:
                gap = max(abs(ox - centre[0]), abs(oy - centre[1])) - r - half
                if gap < OBSTACLE_NEAR * 2.0 * half:
                    lo = np.minimum(lo, [ox - r - 1.0, oy - r - 1.0])
                    hi = np.maximum(hi, [ox + r + 1.0, oy + r + 1.0])
        # equal aspect in pixels
        mid, span = 0.5 * (lo + hi), hi - lo
        mpp = max(span[0] / self._ax_px[0], span[1] / self._ax_px[1])
        hx, hy = 0.5 * mpp * self._ax_px[0], 0.5 * mpp * self._ax_px[1]
        return mid[0] - hx, mid[0] + hx, mid[1] - hy, mid[1] + hy

    # ------------------------------------------------------------------
    def draw(self, eta, eta_des, path_xy, obstacles, edges, t, theta, leader=None,
             title=None) -> np.ndarray:
        """Render one frame.

        Args:
            eta: (N, 3) true poses x, y (m), psi (rad).
            eta_des: (N, 3) formation targets (drawn as hollow circles, with a
                dotted line from each ship to its target).
            path_xy: (P, 2) polyline of the leader path (dashed); P may be 0.
            obstacles: (K, 3) x, y, radius (filled discs); K may be 0; rows
                with radius <= 0 (padding slots) are ignored.
            edges: (E, 2) 0-based vessel index pairs (thin lines); E may be 0.
            t: simulation time (s).
            theta: path parameter.
            leader: optional (N,) bool, vessels receiving the leader get a
                gold hull outline.
            title: optional title above the axes.

        Returns:
            (height, width, 3) uint8 RGB array (a fresh copy).
        """
        eta = np.asarray(eta, dtype=float).reshape(-1, 3)
        eta_des = np.asarray(eta_des, dtype=float).reshape(-1, 3)
        path_xy = np.asarray(path_xy if path_xy is not None else np.zeros((0, 2)),
                             dtype=float).reshape(-1, 2)
        obstacles = np.asarray(obstacles if obstacles is not None else np.zeros((0, 3)),
                               dtype=float).reshape(-1, 3)
        # drop padding slots (radius 0) and non-finite rows
        obstacles = obstacles[np.all(np.isfinite(obstacles), axis=1) & (obstacles[:, 2] > 0)]
        edges = np.asarray(edges if edges is not None else np.zeros((0, 2)),
                           dtype=int).reshape(-1, 2)
        n = eta.shape[0]

        x0, x1, y0, y1 = self._view(eta, eta_des, obstacles)
        self._ax.set_xlim(x0, x1)
        self._ax.set_ylim(y0, y1)
        hull_len = max(HULL_LENGTH, HULL_FRACTION * (x1 - x0))
        if n > MAX_LABELLED:  # a large fleet: enlarged hulls would overlap; keep them below the typical spacing
            hull_len = max(HULL_LENGTH, min(hull_len, 0.8 * _typical_spacing(eta), MIN_HULL_FRACTION * (x1 - x0)))

        colors = _ship_colors(n)
        if n != self._n_ships:
            self._targets.set_edgecolors(colors)
            self._hull_coll.set_facecolors(colors)
            for lab in self._labels:
                lab.remove()
            self._labels = [
                self._ax.text(0.0, 0.0, str(i + 1), fontsize=8, ha="center", va="center",
                              color=colors[i] * [0.6, 0.6, 0.6, 1.0], zorder=6)
                for i in range(n if n <= MAX_LABELLED else 0)
            ]
            self._n_ships = n
        label_off = 0.9 * hull_len
        for i, lab in enumerate(self._labels):
            # ship number beside the hull, on its port side
            lab.set_position((eta[i, 0] - label_off * np.sin(eta[i, 2]),
                              eta[i, 1] + label_off * np.cos(eta[i, 2])))
            lab.set_visible(bool(np.all(np.isfinite(eta[i]))))
        if leader is None:
            edge_cols = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
            widths = np.full(n, 0.7)
        else:
            lead = np.asarray(leader, dtype=bool).reshape(-1)
            if lead.size != n:
                raise ValueError(f"leader has {lead.size} entries for {n} vessels")
            edge_cols = np.where(lead[:, None], np.array(to_rgba(LEADER_EDGE)),
                                 np.array([0.0, 0.0, 0.0, 1.0]))
            widths = np.where(lead, 1.5, 0.7)
        self._hull_coll.set_verts(list(_hulls(eta, hull_len)))
        self._hull_coll.set_edgecolors(edge_cols)
        large = n > MAX_LABELLED
        self._hull_coll.set_linewidths(widths * (0.3 if large else 1.0))  # thin outlines on small drawn hulls

        self._targets.set_offsets(eta_des[:, :2])
        self._targets.set_sizes([8.0 if large else 30.0])
        self._errors.set_segments(list(np.stack([eta[:, :2], eta_des[:, :2]], axis=1)))
        ok = (edges >= 0).all(axis=1) & (edges < n).all(axis=1)
        self._edges.set_segments(list(eta[edges[ok]][:, :, :2]))
        self._path.set_data(path_xy[:, 0], path_xy[:, 1])

        diam = 2.0 * obstacles[:, 2]
        self._obstacles.set_widths(diam)
        self._obstacles.set_heights(diam)
        self._obstacles.set_angles(np.zeros(len(obstacles)))
        self._obstacles.set_offsets(obstacles[:, :2])

        self._text.set_text(f"t = {float(t):7.2f} s\n\u03b8 = {float(theta):7.2f}")
        if title != self._title:
            self._title_text.set_text(title or "")
            self._title = title
        self._update_grid(x0, x1, y0, y1)

        self._canvas.draw()
        buf = np.asarray(self._canvas.buffer_rgba())
        frame = np.ascontiguousarray(buf[..., :3])
        if frame.shape[:2] != (self.height, self.width):  # guard against dpi rounding
            out = np.full((self.height, self.width, 3), 255, dtype=np.uint8)
            h, w = min(self.height, frame.shape[0]), min(self.width, frame.shape[1])
            out[:h, :w] = frame[:h, :w]
            frame = out
        return frame

    # ------------------------------------------------------------------
    def _update_grid(self, x0: float, x1: float, y0: float, y1: float) -> None:
        """Metre grid at a 1-2-5 spacing (~5 cells across) and a scale bar."""
        step = _nice_step(min(x1 - x0, y1 - y0) / 5.0)
        xs = np.arange(np.ceil(x0 / step), np.floor(x1 / step) + 1) * step
        ys = np.arange(np.ceil(y0 / step), np.floor(y1 / step) + 1) * step
        segs = [((x, y0), (x, y1)) for x in xs] + [((x0, y), (x1, y)) for y in ys]
        self._grid.set_segments(segs)
        right = x1 - 0.04 * (x1 - x0)
        bottom = y0 + 0.04 * (y1 - y0)
        self._scalebar.set_data([right - step, right], [bottom, bottom])
        self._scale_text.set_position((right - 0.5 * step, bottom + 0.008 * (y1 - y0)))
        self._scale_text.set_text(f"{step:g} m")

    # ------------------------------------------------------------------
    def close(self) -> None:
        """Release the figure; the renderer must not be used afterwards."""
        if self._fig is not None:
            self._fig.clear()
        self._fig = None
        self._canvas = None
        self._ax = None


# ----------------------------------------------------------------------
# human mode
# ----------------------------------------------------------------------
_HUMAN: dict = {"fig": None, "image": None}


def _non_interactive_backends() -> set:
    """Lower-case names of matplotlib's non-interactive backends."""
    try:
        from matplotlib.backends import BackendFilter, backend_registry

        return {b.lower() for b in backend_registry.list_builtin(BackendFilter.NON_INTERACTIVE)}
    except ImportError:  # matplotlib < 3.9
        return {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}


def show_human(frame) -> None:
    """Show an RGB frame in an interactive matplotlib window.

    The window is created on the first call and updated in place afterwards
    (re-created if the user closed it). Imports :mod:`matplotlib.pyplot`.

    Args:
        frame: (H, W, 3) uint8 array, e.g. from :meth:`FrameRenderer.draw`.

    Raises:
        RuntimeError: if no display is available or matplotlib is using a
            non-interactive backend.
    """
    need = ("render_mode='human' needs a display and an interactive matplotlib backend; "
            "use render_mode='rgb_array' instead")
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise RuntimeError(f"{need} (neither DISPLAY nor WAYLAND_DISPLAY is set)")
    frame = np.asarray(frame)
    try:
        import matplotlib
        import matplotlib.pyplot as plt

        backend = str(matplotlib.get_backend())
    except Exception as exc:  # backend import failures (Tk/Qt missing, ...)
        raise RuntimeError(f"{need} ({exc})") from exc
    if backend.lower() in _non_interactive_backends() or backend.lower().startswith(
        "module://matplotlib_inline"
    ):
        raise RuntimeError(f"{need} (matplotlib backend is {backend!r})")
    try:
        fig = _HUMAN["fig"]
        if fig is None or not plt.fignum_exists(fig.number):
            fig = plt.figure("asv_envs", figsize=(frame.shape[1] / 100, frame.shape[0] / 100))
            ax = fig.add_axes((0, 0, 1, 1))
            ax.set_axis_off()
            _HUMAN["image"] = ax.imshow(frame, interpolation="nearest")
            _HUMAN["fig"] = fig
            plt.show(block=False)
        else:
            image = _HUMAN["image"]
            if image.get_array().shape[:2] != frame.shape[:2]:
                h, w = frame.shape[:2]
                image.set_extent((-0.5, w - 0.5, h - 0.5, -0.5))
                image.axes.set_xlim(-0.5, w - 0.5)
                image.axes.set_ylim(h - 0.5, -0.5)
            image.set_data(frame)
        plt.pause(0.001)
    except Exception as exc:
        _HUMAN["fig"] = _HUMAN["image"] = None
        raise RuntimeError(f"{need} ({type(exc).__name__}: {exc})") from exc


def close_human() -> None:
    """Close the window opened by :func:`show_human`, if any."""
    fig = _HUMAN["fig"]
    _HUMAN["fig"] = _HUMAN["image"] = None
    if fig is not None and "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close(fig)
