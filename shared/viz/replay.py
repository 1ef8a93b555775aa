"""Episode replays: one recorded episode as an animation (GIF, or MP4 through ffmpeg).

A replay is drawn from the trajectory that :class:`arl.shared.runs.evaluation.TrajectoryRecorder`
records, never from a simulator, so both stages share one renderer. Each frame shows

* the arm, coloured by the layer that acted in that state (:data:`LAYER_COLORS`:
  the option's P-control, the MPC toward the goal, around an obstacle or as the
  options' safety filter, the MPC alone, a flat policy), as thick as the stage's links;
* the obstacles with a short motion trail, the goal with its success radius,
  the end-effector path so far;
* the running option's waypoint (a cross, dotted from the end effector) and,
  when the MPC acted, its predicted end-effector path over the horizon (dashed);
* a caption: step and time, the layer, the option with its remaining and chosen
  duration, the clearance and the goal distance; the last frame names the outcome.

The 3D stage is seen through a fixed orthographic camera (``azimuth``,
``elevation``) with the floor grid, the workspace box and shadows on the floor
(a sphere's orthographic image is a circle of its own radius, its shadow an
ellipse), drawn back to front. This reads better than PyBullet's TinyRenderer
(whose fixed camera shows the arm small, and which cannot draw the waypoint,
the plan or the caption) and is much faster: measured in CPU time on this
toolkit's machine, a TinyRenderer image costs 29 ms at 320x240 and 72 ms at
480x480, a whole replay frame here 6 ms (2D) and 7 ms (3D) at 480x480. A
400-step episode becomes a 480x480 GIF in 3.0 s (2D) and 3.7 s (3D) of CPU
(10-11 s of wall clock with eight processes on two cores).

Speed comes from two choices: the figure is built once and only the moving
artists are redrawn over a cached background (matplotlib blitting; the
caption, which changes every frame, is drawn by Pillow: as matplotlib text it
took 60% of a frame), and the GIF is written by Pillow with one palette for
the whole episode (taken from a few sample frames) instead of one per frame.
Measured on 400 frames of 480x480: imageio's GIF writer took 8.9 s where this
takes 1.4 s, and matplotlib's FuncAnimation with PillowWriter 14.5 s for the
whole replay. Pixels that did not change since the last frame are written
transparent, which halves the file.

Frames: with ``stride`` s a replay shows the recorded states ``0, s, 2s, ...``
and always the last one (:func:`frame_indices`); stride 1 gives ``T + 1``
frames for a ``T``-step episode, the start and one per step. ``length`` caps
the animation's seconds by raising the stride. At the default 20 frames per
second and stride 1 a replay runs in real time (the control period is 0.05 s).
"""

from __future__ import annotations

import math
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from arl.shared.errors import ToolkitError
from arl.shared.files import atomic_path
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Ellipse, Rectangle
from PIL import Image, ImageDraw

#: arm colour per acting layer (:mod:`arl.shared.control.hybrid` names them); others get FALLBACK_COLORS
LAYER_COLORS = {"option": "#1f77b4", "mpc-goal": "#2ca02c", "mpc-avoid": "#ff7f0e", "mpc-filter": "#e377c2",
                "mpc-configuration": "#d62728",
                "mpc": "#9467bd", "policy": "#17becf", None: "#555555"}
FALLBACK_COLORS = ("#8c564b", "#bcbd22", "#7f7f7f")
FORMATS = ("auto", "gif", "mp4", "none")
#: colours of a GIF's palette, and the index (outside them) that marks a pixel unchanged since the last frame
GIF_COLORS, UNCHANGED = 128, 255
DPI = 100


@dataclass
class ReplayOptions:
    """How a replay is drawn and encoded."""

    fps: int = 20
    """Frames per second; 20 with stride 1 is real time (control period 0.05 s)."""
    size: tuple[int, int] = (480, 480)
    """Width and height of every frame (px); an MP4 pads an odd one by a pixel (H.264 needs even sizes)."""
    stride: int = 1
    """Draw every ``stride``-th recorded state (and always the last)."""
    length: float | None = None
    """Longest animation (s): the stride grows until the frames fit; None shows the whole episode."""
    trail: int = 10
    """Obstacle motion-trail length (control steps)."""
    hold: float = 1.0
    """Extra seconds the last frame stays on screen (a longer last frame in a GIF, repeats in an MP4)."""
    format: str = "auto"
    """``arl evaluate --record``'s animation format: "gif", "mp4", "auto" (MP4 where ffmpeg is on PATH,
    else GIF) or "none" (pictures only). :func:`save_replay` takes the format from the file suffix."""
    azimuth: float = -70.0
    """3D camera: degrees around the vertical, from the +x axis (fixed for the whole replay)."""
    elevation: float = 25.0
    """3D camera: degrees above the floor."""

    def __post_init__(self):
        size = tuple(int(v) for v in (self.size if np.ndim(self.size) else (self.size, self.size)))
        if len(size) != 2 or min(size) < 96 or max(size) > 4096:
            raise ToolkitError(f"replay size must be WIDTH x HEIGHT between 96 and 4096 px, got {self.size}")
        self.size = size
        if self.fps < 1 or self.fps > 100:
            raise ToolkitError(f"replay fps must be 1 to 100, got {self.fps}")
        if self.stride < 1:
            raise ToolkitError(f"replay stride must be >= 1, got {self.stride}")
        if self.length is not None and not (math.isfinite(self.length) and self.length > 0):
            raise ToolkitError(f"replay length must be a finite number > 0 of seconds, got {self.length}")
        if not (math.isfinite(self.hold) and self.hold >= 0) or self.trail < 0:
            raise ToolkitError(f"replay hold and trail must be >= 0, got {self.hold} and {self.trail}")
        if self.format not in FORMATS:
            raise ToolkitError(f"unknown replay format {self.format!r}; known: {', '.join(FORMATS)}")

    def resolved_format(self) -> str:
        """``format`` with "auto" decided: "mp4" where ffmpeg is on PATH, else "gif"."""
        if self.format == "auto":
            return "mp4" if ffmpeg_available() else "gif"
        return self.format


def ffmpeg_available() -> bool:
    return shutil.which("ffmpeg") is not None


def parse_size(text: str) -> tuple[int, int]:
    """``"480x360"`` -> (480, 360); ``"400"`` -> (400, 400)."""
    parts = str(text).lower().replace(",", "x").split("x")
    try:
        values = [int(p) for p in parts]
    except ValueError:
        values = []
    if len(values) == 1:
        values *= 2
    if len(values) != 2:
        raise ToolkitError(f"replay size {text!r} must read WIDTHxHEIGHT (e.g. 480x360) or one number")
    return values[0], values[1]


def frame_indices(n_states: int, options: ReplayOptions | None = None) -> list[int]:
    """The recorded states a replay shows: ``0, s, 2s, ...`` and the last, ``s`` the stride.

    With ``length`` the stride is raised to ``ceil(n_states / (length * fps))`` if that is larger.
    """
    options = options or ReplayOptions()
    stride = options.stride
    if options.length is not None:
        stride = max(stride, math.ceil(n_states / (options.length * options.fps)))
    indices = list(range(0, n_states, stride))
    if indices[-1] != n_states - 1:
        indices.append(n_states - 1)
    return indices


# -- views: 2D is the plane itself, 3D an orthographic camera ---------------------------------
class _PlaneView:
    """The 2D stage seen from above: screen = (x, y); everything at one depth."""

    dim = 2

    def screen(self, points) -> np.ndarray:
        return np.asarray(points, dtype=float)[..., :2]

    def depth(self, points) -> np.ndarray:
        return np.zeros(np.shape(points)[:-1])


class _OrthoView:
    """A fixed orthographic camera: ``azimuth`` about z from +x, ``elevation`` above the floor.

    Screen right ``e_x = (-sin a, cos a, 0)``, screen up ``e_y = (-sin e cos a, -sin e sin a, cos e)``,
    toward the viewer ``e_z = (cos e cos a, cos e sin a, sin e)``; a point ``p`` is drawn at
    ``(p . e_x, p . e_y)`` and nearer the viewer the larger ``p . e_z``.
    """

    dim = 3

    def __init__(self, azimuth: float, elevation: float):
        a, e = np.radians(azimuth), np.radians(elevation)
        self.sin_elevation = float(np.sin(e))
        self.axes = np.array([[-np.sin(a), np.cos(a), 0.0],
                              [-np.sin(e) * np.cos(a), -np.sin(e) * np.sin(a), np.cos(e)]])
        self.toward = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])

    def screen(self, points) -> np.ndarray:
        return np.asarray(points, dtype=float) @ self.axes.T

    def depth(self, points) -> np.ndarray:
        return np.asarray(points, dtype=float) @ self.toward


def _on_floor(points) -> np.ndarray:
    points = np.array(points, dtype=float)
    points[..., 2] = 0.0
    return points


# -- the renderer -------------------------------------------------------------------------------
class ReplayRenderer:
    """Draws frame ``t`` (a recorded state) of one trajectory as an RGB array ``(H, W, 3)``.

    The figure and the static background (workspace, floor, legend, title) are
    built once; :meth:`frame` redraws only the moving artists over it.
    """

    def __init__(self, trajectory: dict[str, Any], options: ReplayOptions | None = None, title: str = ""):
        self.options = options = options or ReplayOptions()
        self.tr = tr = trajectory
        self.links = np.asarray(tr["links"], dtype=float)
        self.dim = self.links.shape[-1]
        self.view = _PlaneView() if self.dim == 2 else _OrthoView(options.azimuth, options.elevation)
        self.ee = np.asarray(tr["ee"], dtype=float)
        self.obstacles = np.asarray(tr["obstacles"], dtype=float).reshape(len(self.links), -1, self.dim)
        self.radii = np.asarray(tr["radii"], dtype=float)
        self.goal = np.asarray(tr["goal"], dtype=float)
        self.n_states = len(self.links)
        self.n_steps = self.n_states - 1
        self.layers = list(tr.get("layer", [None] * self.n_steps))
        self.options_run = list(tr.get("option", [None] * self.n_steps))
        self.waypoints = np.asarray(tr.get("waypoint", np.full((self.n_steps, self.dim), np.nan)),
                                    dtype=float).reshape(-1, self.dim)
        self.remaining = list(tr.get("remaining", [0] * self.n_steps))
        self.durations = list(tr.get("duration", [0] * self.n_steps))
        self.predicted = list(tr.get("predicted", [None] * self.n_steps))
        self.clearance = np.asarray(tr.get("clearance", np.full(self.n_states, np.nan)), dtype=float)
        self.goal_distance = np.asarray(tr.get("goal_distance", np.linalg.norm(self.ee - self.goal, axis=1)),
                                        dtype=float)
        self.collision = np.asarray(tr.get("collision", np.zeros(self.n_states, bool)), dtype=bool)
        self.dt = float(tr.get("dt", 0.05))
        self.outcome = tr.get("outcome")
        self.colors = dict(LAYER_COLORS)
        for layer in dict.fromkeys(self.layers):
            if layer not in self.colors:
                self.colors[layer] = FALLBACK_COLORS[(len(self.colors) - len(LAYER_COLORS)) % len(FALLBACK_COLORS)]
        self._build_figure(title)

    # -- figure and background ------------------------------------------------------------
    def _build_figure(self, title: str) -> None:
        width, height = self.options.size
        self.fig = fig = Figure(figsize=(width / DPI, height / DPI), dpi=DPI)
        self.canvas = FigureCanvasAgg(fig)
        font_px = max(8.0, min(width, height) / 40.0)
        self.fontsize = fs = font_px * 72.0 / DPI
        handles = self._legend_handles()
        columns = min(len(handles), 4) or 1
        rows = -(-len(handles) // columns)
        top_px = 3.3 * font_px + 8  # the title and two caption lines
        bottom_px = rows * 1.45 * font_px + 4 if handles else 0.0  # the legend
        self.ax = ax = fig.add_axes((0.0, bottom_px / height, 1.0, 1.0 - (top_px + bottom_px) / height))
        ax.set_axis_off()
        self._fit_limits(width, height - top_px - bottom_px)
        self._draw_background()
        fig.text(4 / width, 1.0 - (3 + 0.6 * font_px) / height, title, fontsize=fs, va="center", ha="left",
                 weight="bold")
        if handles:
            fig.legend(handles=handles, loc="lower center", ncol=columns, fontsize=fs * 0.8, frameon=False,
                       handlelength=1.6, columnspacing=1.2, borderaxespad=0.2)
        # the caption changes every frame: Pillow draws it onto the image, ~30x faster than matplotlib text
        from matplotlib import font_manager
        from PIL import ImageFont

        self.caption_font = ImageFont.truetype(font_manager.findfont("DejaVu Sans Mono"), round(0.9 * font_px))
        self.caption_at = (4, round(5 + 1.3 * font_px))
        self._make_artists()
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(fig.bbox)

    def _legend_handles(self) -> list:
        """One entry per layer that acted, and the waypoint and MPC plan when they appear."""
        handles = [Line2D([], [], color=self.colors[layer], lw=4, label=layer or "controller")
                   for layer in dict.fromkeys(self.layers)]
        if np.isfinite(self.waypoints).any():
            handles.append(Line2D([], [], color="black", marker="X", ls=":", lw=1, label="waypoint"))
        if any(p is not None for p in self.predicted):
            handles.append(Line2D([], [], color="#444444", ls="--", marker=".", lw=1.2, label="MPC plan"))
        return handles

    def _scene_points(self) -> np.ndarray:
        """Every point a frame may draw, for the fixed limits: arm, obstacles, goal, waypoints, plans
        (in 3D also their shadows on the floor)."""
        parts = [self.links.reshape(-1, self.dim), self.goal[None]]
        if self.radii.size:
            parts.append(self.obstacles.reshape(-1, self.dim))
        parts.append(self.waypoints[np.isfinite(self.waypoints).all(axis=1)])
        parts += [p for p in self.predicted if p is not None]
        points = np.concatenate(parts)
        if self.dim == 3:
            points = np.concatenate([points, _on_floor(points)])
        return points

    def _fit_limits(self, width_px: float, height_px: float) -> None:
        """Fixed limits with equal scale on both screen axes that hold the whole episode."""
        pts = self.view.screen(self._scene_points())
        margin = float(self.radii.max()) if self.radii.size else 0.0
        lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
        span = (hi - lo) * 1.06 + 1e-6
        centre = (lo + hi) / 2.0
        scale = min(width_px / span[0], height_px / span[1])  # px per metre
        half = np.array([width_px, height_px]) / scale / 2.0
        self.ax.set_xlim(centre[0] - half[0], centre[0] + half[0])
        self.ax.set_ylim(centre[1] - half[1], centre[1] + half[1])
        self.px_per_m = scale

    def _points_for(self, metres: float) -> float:
        """Line width (pt) that is ``metres`` wide on screen."""
        return metres * self.px_per_m * 72.0 / DPI

    def _draw_background(self) -> None:
        ax, fs = self.ax, self.fontsize
        low, high = np.asarray(self.tr["low"], dtype=float), np.asarray(self.tr["high"], dtype=float)
        if self.dim == 2:
            ax.add_patch(Rectangle(low, *(high - low), fill=False, ec="#bbbbbb", lw=1))
            for x in np.arange(np.ceil(low[0] / 0.25) * 0.25, high[0] + 1e-9, 0.25):
                ax.plot([x, x], [low[1], high[1]], color="#eeeeee", lw=0.8, zorder=0)
            for y in np.arange(np.ceil(low[1] / 0.25) * 0.25, high[1] + 1e-9, 0.25):
                ax.plot([low[0], high[0]], [y, y], color="#eeeeee", lw=0.8, zorder=0)
        else:
            self._draw_floor(low, high)
        ax.add_patch(Circle(self.view.screen(self.goal), float(self.tr.get("delta_goal", 0.05)),
                            fc="none", ec="#2ca02c", lw=1, ls="--"))
        if self.dim == 3:  # where the goal stands above the floor
            g = np.array([self.goal, _on_floor(self.goal)])
            ax.plot(*self.view.screen(g).T, ":", color="#2ca02c", lw=1)
            ax.plot(*self.view.screen(g[1]), "x", color="#2ca02c", ms=fs * 0.6)

    def _draw_floor(self, low: np.ndarray, high: np.ndarray) -> None:
        ax, view = self.ax, self.view
        step = 0.2
        for x in np.arange(np.ceil(low[0] / step) * step, high[0] + 1e-9, step):
            ax.plot(*view.screen([[x, low[1], 0], [x, high[1], 0]]).T, color="#e4e4e4", lw=0.8)
        for y in np.arange(np.ceil(low[1] / step) * step, high[1] + 1e-9, step):
            ax.plot(*view.screen([[low[0], y, 0], [high[0], y, 0]]).T, color="#e4e4e4", lw=0.8)
        # the workspace box, light: its floor square and its four verticals
        corners = [(low[0], low[1]), (high[0], low[1]), (high[0], high[1]), (low[0], high[1])]
        for (x0, y0), (x1, y1) in zip(corners, corners[1:] + corners[:1]):
            for z in (low[2], high[2]):
                ax.plot(*view.screen([[x0, y0, z], [x1, y1, z]]).T, color="#cccccc", lw=0.7, ls=":")
        for x, y in corners:
            ax.plot(*view.screen([[x, y, low[2]], [x, y, high[2]]]).T, color="#cccccc", lw=0.7, ls=":")
        # an orientation gizmo in the lower left corner: the world axes as this camera sees them
        (x_lo, x_hi), (y_lo, y_hi) = ax.get_xlim(), ax.get_ylim()
        origin = np.array([x_lo + 0.06 * (x_hi - x_lo), y_lo + 0.08 * (y_hi - y_lo)])
        length = 0.07 * min(x_hi - x_lo, y_hi - y_lo)
        for axis, (name, color) in enumerate((("x", "#d62728"), ("y", "#2ca02c"), ("z", "#1f77b4"))):
            tip = origin + length * view.screen(np.eye(3)[axis])
            ax.annotate("", tip, origin, arrowprops=dict(arrowstyle="-|>", color=color, lw=1, shrinkA=0,
                                                         shrinkB=0))
            ax.text(*tip, name, color=color, fontsize=self.fontsize * 0.8, ha="center", va="bottom")
        ax.add_patch(Ellipse(view.screen([0.0, 0.0, 0.0]), 0.3, 0.3 * view.sin_elevation, fc="#aaaaaa",
                             ec="#777777", lw=0.8))  # the base

    # -- moving artists -------------------------------------------------------------------------
    def _make_artists(self) -> None:
        ax, fs = self.ax, self.fontsize
        n_links = self.links.shape[1] - 1
        # 2D links are exactly this thick; in 3D the stage's link_radius bounds the meshes from their
        # centre lines (0.15 m at the base) and would draw a blob: every link is drawn as thick as the hand
        radius = float(self.tr.get("link_radius", 0.02))
        if self.dim == 3:
            radius = float(self.tr.get("ee_radius") or radius)
        self.link_widths = [max(self._points_for(2 * radius), 1.5)] * n_links
        self.arm = [Line2D([], [], lw=w, solid_capstyle="round", animated=True) for w in self.link_widths]
        self.joints = Line2D([], [], ls="", marker="o", ms=max(fs * 0.45, 2.5), mfc="white", mec="#333333",
                             mew=0.8, animated=True)
        n = self.radii.size
        self.spheres = [Circle((0, 0), r, fc="#d62728", ec="#8b0000", lw=0.8, alpha=0.55, animated=True)
                        for r in self.radii]
        self.trails = [Line2D([], [], color="#d62728", lw=1.2, alpha=0.45, animated=True) for _ in range(n)]
        self.ee_path = Line2D([], [], color="#333333", lw=0.8, alpha=0.6, animated=True)
        self.waypoint = Line2D([], [], color="black", marker="X", ms=fs * 0.9, ls="", animated=True)
        self.waypoint_link = Line2D([], [], color="black", lw=0.8, ls=":", animated=True)
        self.plan = Line2D([], [], ls="--", marker=".", ms=fs * 0.35, lw=1.4, animated=True)
        self.goal_marker = Line2D([], [], color="#2ca02c", marker="*", ms=fs * 1.6, mec="#145214", ls="",
                                  animated=True)
        self.shadows: list = []
        self.base = []
        if self.dim == 2:  # the fixed base, drawn over the first link
            self.base = [Line2D([0.0], [0.0], marker="s", ms=fs * 1.3, color="#333333", ls="", animated=True)]
        if self.dim == 3:
            self.arm_shadow = Line2D([], [], color="#000000", alpha=0.12, lw=max(self.link_widths[0] * 0.7, 1.5),
                                     solid_capstyle="round", animated=True)
            self.sphere_shadows = [Ellipse((0, 0), 2 * r, 2 * r * self.view.sin_elevation, fc="#000000",
                                           alpha=0.12, ec="none", animated=True) for r in self.radii]
            self.waypoint_drop = Line2D([], [], color="black", lw=0.6, ls=":", animated=True)
            self.shadows = [self.arm_shadow, *self.sphere_shadows, self.waypoint_drop]
        for artist in [*self.arm, self.joints, *self.trails, self.ee_path, self.waypoint, self.waypoint_link,
                       self.plan, self.goal_marker, *self.shadows, *self.base]:
            ax.add_line(artist) if isinstance(artist, Line2D) else ax.add_patch(artist)
        for artist in [*self.spheres]:
            ax.add_patch(artist)

    def frame(self, t: int) -> np.ndarray:
        """The RGB image ``(H, W, 3)`` of recorded state ``t``."""
        view, T = self.view, self.n_steps
        a = min(t, T - 1)  # the decision taken in state t; the last state repeats the last decision
        layer = self.layers[a] if T > 0 else None
        color = self.colors.get(layer, LAYER_COLORS[None])
        links = self.links[t]
        pts = view.screen(links)
        for k, line in enumerate(self.arm):
            line.set_data(pts[k:k + 2, 0], pts[k:k + 2, 1])
            line.set_color(color)
        self.joints.set_data(pts[:, 0], pts[:, 1])
        for j, (sphere, trail) in enumerate(zip(self.spheres, self.trails)):
            sphere.center = view.screen(self.obstacles[t, j])
            past = view.screen(self.obstacles[max(0, t - self.options.trail):t + 1, j])
            trail.set_data(past[:, 0], past[:, 1])
        path = view.screen(self.ee[:t + 1])
        self.ee_path.set_data(path[:, 0], path[:, 1])
        waypoint = self.waypoints[a] if T > 0 else np.full(self.dim, np.nan)
        has_waypoint = bool(np.isfinite(waypoint).all()) and t < T
        if has_waypoint:
            w = view.screen(waypoint)
            self.waypoint.set_data([w[0]], [w[1]])
            e = view.screen(self.ee[t])
            self.waypoint_link.set_data([e[0], w[0]], [e[1], w[1]])
        else:
            self.waypoint.set_data([], [])
            self.waypoint_link.set_data([], [])
        plan = self.predicted[a] if (T > 0 and t < T) else None
        if plan is not None:
            p = view.screen(plan)
            self.plan.set_data(p[:, 0], p[:, 1])
            self.plan.set_color(color)
        else:
            self.plan.set_data([], [])
        g = view.screen(self.goal)
        self.goal_marker.set_data([g[0]], [g[1]])
        # back to front: floor shadows, then arm links and spheres by depth, then the annotations
        solids = [(float(view.depth(links[k:k + 2]).mean()), line) for k, line in enumerate(self.arm)]
        solids += [(float(view.depth(self.obstacles[t, j])), s) for j, s in enumerate(self.spheres)]
        if self.dim == 3:
            shadow = view.screen(_on_floor(links))
            self.arm_shadow.set_data(shadow[:, 0], shadow[:, 1])
            for j, ellipse in enumerate(self.sphere_shadows):
                ellipse.center = view.screen(_on_floor(self.obstacles[t, j]))
            if has_waypoint:
                self.waypoint_drop.set_data(*view.screen(np.array([waypoint, _on_floor(waypoint)])).T)
            else:
                self.waypoint_drop.set_data([], [])
        solids.sort(key=lambda item: item[0])
        order = [*self.shadows, *self.trails, self.ee_path, *(artist for _, artist in solids), *self.base, self.joints,
                 self.plan, self.goal_marker, self.waypoint_link, self.waypoint]
        self.canvas.restore_region(self.background)
        for artist in order:
            self.fig.draw_artist(artist)
        width, height = self.options.size
        image = Image.fromarray(np.asarray(self.canvas.buffer_rgba())[:height, :width, :3])
        ImageDraw.Draw(image).multiline_text(self.caption_at, self._caption(t, a, layer), fill=(0, 0, 0),
                                             font=self.caption_font, spacing=2)
        return np.asarray(image)

    def _caption(self, t: int, a: int, layer: str | None) -> str:
        """Two lines: where the episode is, and who acted and why."""
        T = self.n_steps
        clearance = self.clearance[t] if t < len(self.clearance) else np.nan
        clear = f"{clearance:.3f} m" if np.isfinite(clearance) else "-"
        line1 = f"step {t:3d}/{T}  {t * self.dt:5.2f} s  clearance {clear}  goal {self.goal_distance[t]:.3f} m"
        line2 = f"layer {layer or '-'}"
        option = self.options_run[a] if T > 0 else None
        if option is not None and t < T:
            line2 += f"  option {option} ({self.remaining[a]}/{self.durations[a]} steps left)"
        if self.collision[t]:
            line2 += "  COLLISION"
        elif t == T and self.outcome:
            line2 += f"  -> {str(self.outcome).upper()}"
        return f"{line1}\n{line2}"

    def close(self) -> None:
        self.fig = None
        self.canvas = None


def render_frames(trajectory: dict[str, Any], options: ReplayOptions | None = None,
                  title: str = "") -> Iterator[np.ndarray]:
    """The replay's frames, one RGB array ``(H, W, 3)`` per :func:`frame_indices` entry."""
    renderer = ReplayRenderer(trajectory, options, title)
    for t in frame_indices(renderer.n_states, renderer.options):
        yield renderer.frame(t)


# -- encoders ------------------------------------------------------------------------------------
def save_replay(trajectory: dict[str, Any], path: str | Path, options: ReplayOptions | None = None,
                title: str = "") -> Path:
    """Write the replay of ``trajectory`` to ``path``: ``.gif`` (Pillow) or ``.mp4`` (ffmpeg); returns it."""
    options = options or ReplayOptions()
    path = Path(path)
    suffix = replay_suffix(path)
    renderer = ReplayRenderer(trajectory, options, title)
    indices = frame_indices(renderer.n_states, options)
    try:
        with atomic_path(path) as tmp:   # written whole under a temporary name, then renamed
            if suffix == ".gif":
                _write_gif(renderer, indices, tmp, options)
            else:
                _write_mp4(renderer, indices, tmp, options)
    finally:
        renderer.close()
    return path


def replay_suffix(path: str | Path) -> str:
    """``".gif"`` or ``".mp4"`` from the file name; a :class:`ToolkitError` for others or MP4 without ffmpeg."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ToolkitError(f"replay file {path} must end in .gif or .mp4")
    if suffix == ".mp4" and not ffmpeg_available():
        raise ToolkitError(f"writing {path} needs ffmpeg on PATH (e.g. apt-get install ffmpeg); or write a .gif")
    return suffix


def _palette_frames(renderer: ReplayRenderer, indices: list[int]) -> list[int]:
    """A few states whose frames hold every colour of the replay: start, end, middle, each layer's first."""
    picks = {indices[0], indices[-1], indices[len(indices) // 2]}
    seen = set()
    for t in indices[:-1]:
        a = min(t, renderer.n_steps - 1)
        layer = renderer.layers[a] if renderer.n_steps else None
        if layer not in seen:
            seen.add(layer)
            picks.add(t)
    return sorted(picks)


def _write_gif(renderer: ReplayRenderer, indices: list[int], path: Path, options: ReplayOptions) -> None:
    # one palette for the episode (quantising each frame alone costs ~5x more and flickers), and every
    # pixel that did not change since the last frame made transparent: long runs of one index, which
    # LZW packs into little, so GIFs come out about half as large
    sample = np.concatenate([renderer.frame(t) for t in _palette_frames(renderer, indices)], axis=0)
    palette = Image.fromarray(sample).quantize(colors=GIF_COLORS, method=Image.Quantize.MEDIANCUT)
    colors = palette.getpalette()[:3 * GIF_COLORS]
    colors += [255] * (768 - len(colors))
    frames, previous = [], None
    for t in indices:
        current = np.asarray(Image.fromarray(renderer.frame(t)).quantize(palette=palette, dither=Image.Dither.NONE))
        shown = current if previous is None else np.where(current == previous, UNCHANGED, current)
        frame = Image.fromarray(shown.astype(np.uint8), "P")
        frame.putpalette(colors)
        frames.append(frame)
        previous = current
    frame_ms = 1000.0 / options.fps
    durations = [frame_ms] * len(frames)
    durations[-1] += 1000.0 * options.hold
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=durations, loop=0,
                   transparency=UNCHANGED, disposal=1, optimize=False)


def _write_mp4(renderer: ReplayRenderer, indices: list[int], path: Path, options: ReplayOptions) -> None:
    width, height = options.size
    command = ["ffmpeg", "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
               "-s", f"{width}x{height}", "-r", str(options.fps), "-i", "-", "-an",
               "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-pix_fmt", "yuv420p",
               "-movflags", "+faststart", str(path)]
    proc = subprocess.Popen(command, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        last = None
        for t in indices:
            last = renderer.frame(t)
            proc.stdin.write(last.tobytes())
        for _ in range(round(options.hold * options.fps)):  # a video has one frame rate: hold by repeating
            proc.stdin.write(last.tobytes())
        proc.stdin.close()
    except BrokenPipeError:
        pass
    error = proc.stderr.read().decode(errors="replace").strip()
    if proc.wait() != 0:
        message = error.splitlines()[-1] if error else f"exit status {proc.returncode}"
        raise ToolkitError(f"ffmpeg could not write {path}: {message}")
