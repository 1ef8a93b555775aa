"""Inspecting the options agent: what it chooses, for how long, and how often the MPC drives.

``arl plot RUN --options --out FILE.png`` draws one figure with four panels:

1. the share of decisions per option over training (progress.csv's
   ``option_share_*`` columns, one row per update);
2. the mean chosen duration ``d`` and the mean duration actually run ``tau``
   (an option ends early at its waypoint, on success or collision, or when an
   obstacle enters the safety radius, so ``tau <= d``), and the share of
   primitive steps the MPC drove;
3. where in the workspace each option was chosen: the end-effector position at
   every decision of the final policy's evaluation episodes, coloured by option;
4. the histogram of chosen durations in those episodes.

Panels 3-4 come from trajectories recorded by :func:`arl.shared.runs.evaluation.run_episode`
(``record=True``); the caller runs the episodes, this module only draws.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from arl.shared.errors import ToolkitError
from arl.shared.viz import save_figure

#: one colour per option index, shared with the replays' waypoint markers
OPTION_COLOURS = ("tab:blue", "tab:purple")


def plot_options(progress: dict[str, np.ndarray], trajectories: list[dict], out_png: str | Path,
                 option_names: tuple[str, ...], title: str = "") -> Path:
    """Draw the four panels described in the module docstring into ``out_png``; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    share_columns = [f"option_share_{name}" for name in option_names]
    if not all(c in progress for c in share_columns) or np.all(np.isnan(progress[share_columns[0]])):
        raise ToolkitError("this run has no option columns in progress.csv (flat PPO has no options; "
                           "train ppo-smdp or ppo-smdp-mpc)")
    x = progress["timesteps"]
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5))
    ax = axes[0, 0]
    for k, column in enumerate(share_columns):
        ax.plot(x, progress[column], color=OPTION_COLOURS[k % len(OPTION_COLOURS)], label=option_names[k], marker=".")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("timesteps")
    ax.set_ylabel("share of decisions")
    ax.set_title("which option the agent picks")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)

    ax = axes[0, 1]
    ax.plot(x, progress["duration_chosen_mean"], color="tab:green", label="chosen d (mean)", marker=".")
    ax.plot(x, progress["duration_run_mean"], color="tab:olive", linestyle="--", label="run tau (mean)", marker=".")
    ax.set_xlabel("timesteps")
    ax.set_ylabel("primitive steps")
    ax.set_title("how long a macro-action lasts")
    ax.grid(alpha=0.3)
    twin = ax.twinx()
    twin.plot(x, progress["mpc_step_share"], color="tab:orange", alpha=0.8, label="MPC share of steps", marker=".")
    twin.set_ylim(-0.02, 1.02)
    twin.set_ylabel("MPC share of primitive steps")
    lines = ax.get_lines() + twin.get_lines()
    ax.legend(lines, [line.get_label() for line in lines], fontsize=8, loc="best")

    ax = axes[1, 0]
    durations: list[int] = []
    for traj in trajectories:
        decided = np.flatnonzero(traj["decision"])
        ee = np.asarray(traj["ee"])
        for t in decided:
            name = traj["option"][t]
            k = option_names.index(name) if name in option_names else 0
            ax.scatter(ee[t, 0], ee[t, 1], s=14, color=OPTION_COLOURS[k % len(OPTION_COLOURS)], alpha=0.7)
            durations.append(int(traj["duration"][t]))
        ax.plot(ee[:, 0], ee[:, 1], color="0.75", linewidth=0.6, zorder=0)
        ax.scatter(*np.asarray(traj["goal"])[:2], marker="*", color="tab:green", s=40, zorder=3)
    for k, name in enumerate(option_names):
        ax.scatter([], [], color=OPTION_COLOURS[k % len(OPTION_COLOURS)], label=name)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"where each option is chosen ({len(trajectories)} evaluation episodes"
                 + (", x-y projection)" if trajectories and trajectories[0]["dim"] == 3 else ")"))
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)

    ax = axes[1, 1]
    if durations:
        top = max(durations)
        ax.hist(durations, bins=np.arange(0.5, top + 1.5), color="tab:green", rwidth=0.85)
    ax.set_xlabel("chosen duration d (primitive steps)")
    ax.set_ylabel("decisions")
    ax.set_title(f"chosen durations ({len(durations)} decisions)")
    ax.grid(alpha=0.3)

    fig.suptitle(title)
    return save_figure(fig, out_png, dpi=110)
