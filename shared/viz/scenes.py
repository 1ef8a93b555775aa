"""Pictures of scenes and episode trajectories, with matplotlib (headless); learning curves are in arl.shared.viz.curves."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from arl.shared.viz import save_figure
from arl.shared.world.contract import ObstacleState  # noqa: E402


def _draw_scene(ax, link_points, obstacles: ObstacleState, goal, low, high, alpha=1.0):
    pts = np.asarray(link_points)[:, :2]
    ax.plot(pts[:, 0], pts[:, 1], "-o", color="tab:blue", lw=3, ms=4, alpha=alpha)
    for p, r in zip(obstacles.positions, obstacles.radii):
        ax.add_patch(plt.Circle(p[:2], r, color="tab:red", alpha=0.35 * alpha))
    ax.plot(*np.asarray(goal)[:2], marker="*", color="tab:green", ms=14)
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_aspect("equal")


def render_scene(link_points, obstacles: ObstacleState, goal, low, high, size=(4, 4)) -> np.ndarray:
    """An RGB array (H, W, 3) of the arm, obstacles and goal seen from above."""
    fig, ax = plt.subplots(figsize=size, dpi=64)
    _draw_scene(ax, link_points, obstacles, goal, low, high)
    ax.set_xticks([])
    ax.set_yticks([])
    fig.tight_layout()
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return image


def _plot_path_by_layer(ax, ee: np.ndarray, layers: list, decisions=None) -> None:
    """The end-effector path, each step coloured by the layer that drove it; dots where an option began."""
    from arl.shared.viz.replay import FALLBACK_COLORS, LAYER_COLORS
    from matplotlib.collections import LineCollection

    colors = dict(LAYER_COLORS)
    for layer in dict.fromkeys(layers):
        colors.setdefault(layer, FALLBACK_COLORS[(len(colors) - len(LAYER_COLORS)) % len(FALLBACK_COLORS)])
    segments = np.stack([ee[:-1], ee[1:]], axis=1)
    ax.add_collection(LineCollection(segments, colors=[colors[layer] for layer in layers], linewidths=2))
    for layer in dict.fromkeys(layers):
        ax.plot([], [], color=colors[layer], lw=2, label=f"end effector: {layer or 'controller'}")
    if decisions is not None and np.any(decisions):
        starts = ee[:-1][np.asarray(decisions, dtype=bool)]
        ax.plot(starts[:, 0], starts[:, 1], "o", ms=2, color="black", alpha=0.6, ls="", label="option begins")


def plot_trajectory(trajectory: dict, path: str | Path, title: str = "") -> Path:
    """Arm poses over time, obstacle paths, end-effector path and goal of one recorded episode.

    ``trajectory`` holds ``links`` (T, k, dim), ``ee`` (T, dim), ``obstacles``
    (T, n, dim), ``radii`` (n,), ``goal``, ``low``, ``high`` as recorded by
    :class:`arl.shared.runs.evaluation.TrajectoryRecorder`. 3D episodes are drawn from above (x, y).
    With the recorder's ``layer`` (and ``decision``) the end-effector path is coloured by
    the layer that drove each step, with a dot where each option began.
    """
    links = np.asarray(trajectory["links"])
    ee = np.asarray(trajectory["ee"])
    obst = np.asarray(trajectory["obstacles"])
    radii = np.asarray(trajectory["radii"])
    low, high = trajectory["low"], trajectory["high"]
    fig, ax = plt.subplots(figsize=(5, 5))
    T = len(links)
    for t in np.linspace(0, T - 1, min(T, 8)).astype(int):
        pts = links[t][:, :2]
        ax.plot(pts[:, 0], pts[:, 1], "-o", color="slategray", lw=2, ms=3, alpha=0.15 + 0.85 * t / max(T - 1, 1))
    if obst.size:
        for j in range(obst.shape[1]):
            ax.plot(obst[:, j, 0], obst[:, j, 1], ":", color="tab:red", lw=1)
            ax.add_patch(plt.Circle(obst[0, j, :2], radii[j], color="tab:red", alpha=0.12))
            ax.add_patch(plt.Circle(obst[-1, j, :2], radii[j], color="tab:red", alpha=0.4))
    layers = trajectory.get("layer")
    if layers is not None and len(layers) == len(ee) - 1 and len(layers):
        _plot_path_by_layer(ax, ee[:, :2], list(layers), trajectory.get("decision"))
    else:
        ax.plot(ee[:, 0], ee[:, 1], "-", color="black", lw=1, label="end effector")
    ax.plot(*np.asarray(trajectory["goal"])[:2], marker="*", color="tab:green", ms=15, ls="", label="goal")
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="lower left", fontsize=7)
    return save_figure(fig, path, dpi=110)
