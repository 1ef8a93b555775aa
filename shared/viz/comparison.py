"""The pictures of ``arl compare``: Fig. 5 (metrics per method) and Figs. 6-9 (learning curves).

Both read the ``results.json`` structure of :mod:`arl.shared.experiments.compare`
(methods with labels, interval estimates and run directories), so they know
nothing of how the comparison ran::

    plot_comparison(results, "comparison.png")             # bars: means, error bars: 95 % intervals
    plot_compare_curves(results, out_dir, "curves.png")    # one column per learned method
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from arl.shared.viz import save_figure

#: paper Figs. 7-9 draw PPO blue, PPO+SMDP green, PPO+SMDP+MPC red; baselines in quieter colours
COLORS = {"ppo": "tab:blue", "ppo-smdp": "tab:green", "ppo-smdp-mpc": "tab:red", "planner": "tab:brown",
          "mpc": "tab:purple", "greedy": "tab:gray", "random": "tab:olive"}


def _color(name: str, i: int) -> str:
    return COLORS.get(name, f"C{i % 10}")


def plot_comparison(results: dict[str, Any], path: str | Path) -> Path:
    """Fig. 5 style: one panel per metric, one bar per method (mean), error bars = its 95 % interval.

    The paper's Table I values are drawn as crosses where it reports the metric.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = results["methods"]
    names = list(methods)
    paper = results.get("paper_table_1", {})
    metrics = results["metrics"]
    cols = 4
    rows = -(-len(metrics) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(15, 3.3 * rows), squeeze=False)
    x = np.arange(len(names))
    for ax, metric in zip(axes.flat, metrics):
        key, scale = metric["key"], metric["scale"]
        est = [methods[n]["estimates"].get(key) or {} for n in names]
        heights = [0.0 if e.get("mean") is None else e["mean"] * scale for e in est]
        err = np.zeros((2, len(names)))
        for i, e in enumerate(est):
            if e.get("mean_ci") is not None:
                err[0, i] = max(0.0, heights[i] - e["mean_ci"][0] * scale)
                err[1, i] = max(0.0, e["mean_ci"][1] * scale - heights[i])
        bars = ax.bar(x, heights, yerr=err, capsize=4, color=[_color(n, i) for i, n in enumerate(names)], alpha=0.85)
        for bar, e in zip(bars, est):
            if e.get("mean") is None:
                ax.annotate("n/a", (bar.get_x() + bar.get_width() / 2, 0), ha="center", va="bottom", fontsize=7)
        marks = [(names.index(k), v[key] * scale) for k, v in paper.items() if k in names and key in v]
        if marks and key in ("success_rate", "episode_length"):  # average rewards are on another scale
            ax.scatter(*zip(*marks), marker="x", color="black", zorder=3, label="paper Table I")
            ax.legend(fontsize=7, loc="best")
        ax.set_xticks(x)
        ax.set_xticklabels([methods[n]["label"] for n in names], rotation=35, ha="right", fontsize=8)
        ax.set_title(metric["label"], fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    spare = list(axes.flat)[len(metrics):]
    if spare:  # the budget: training wall-clock per learned method, bar = mean, whiskers = fastest/slowest run
        ax = spare.pop(0)
        learned = [n for n in names if methods[n]["kind"] == "learned"]
        times = [[r["train_time_s"] for r in methods[n]["runs"] if r.get("train_time_s") is not None]
                 for n in learned]
        means = [float(np.mean(t)) if t else 0.0 for t in times]
        spread = np.array([[m - min(t, default=m), max(t, default=m) - m] for m, t in zip(means, times)]).T
        ax.bar(np.arange(len(learned)), means, yerr=spread if learned else None, capsize=4,
               color=[_color(n, names.index(n)) for n in learned], alpha=0.85)
        ax.set_xticks(np.arange(len(learned)))
        ax.set_xticklabels([methods[n]["label"] for n in learned], rotation=35, ha="right", fontsize=8)
        ax.set_title("training wall-clock (s), range over runs", fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    for ax in spare:
        ax.axis("off")
    fig.suptitle(f"Methods on stage {results['stage']} ({results['preset']} preset, {len(results['seeds'])} seed(s), "
                 f"{results['suite']['scenarios']} scenarios): mean, 95 % stratified bootstrap interval", fontsize=11)
    return save_figure(fig, path, dpi=110, format="png")


def plot_compare_curves(results: dict[str, Any], out: str | Path, path: str | Path, smoothing: float = 0.8) -> Path:
    """Figs. 6-9 style: per learned method, each seed's smoothed training return over its raw band.

    Second row: the rolling training success rate with training's periodic
    evaluations as dots. Dotted verticals: curriculum promotions. Run
    directories are read relative to ``out``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.colors as mcolors
    import matplotlib.pyplot as plt
    from arl.shared.viz.curves import draw_level_changes, read_progress, smooth

    out = Path(out)
    learned = [k for k, m in results["methods"].items() if m["kind"] == "learned"]
    fig, axes = plt.subplots(2, max(len(learned), 1), figsize=(5 * max(len(learned), 1), 7), sharex=True,
                             squeeze=False)
    for col, name in enumerate(learned):
        method = results["methods"][name]
        base = np.array(mcolors.to_rgb(_color(name, col)))
        runs = method["runs"]
        for i, run in enumerate(runs):
            data = read_progress(out / run["run_dir"])
            curriculum = json.loads((out / run["run_dir"] / "config.json").read_text()).get("curriculum", {})
            first_level = curriculum["levels"][0] if curriculum.get("enabled") and curriculum.get("levels") else None
            shade = base * (1 - 0.45 * i / max(len(runs) - 1, 1)) if len(runs) > 1 else base
            x = data["timesteps"]
            for row, column in enumerate(("return_mean", "success_rate")):
                ax = axes[row, col]
                y = data[column]
                keep = ~np.isnan(y)
                if not keep.any():
                    continue
                s = smooth(y[keep], smoothing)
                ax.plot(x[keep], y[keep], color=shade, alpha=0.25, linewidth=0.8)
                ax.fill_between(x[keep], y[keep], s, color=shade, alpha=0.12, linewidth=0)
                ax.plot(x[keep], s, color=shade, linewidth=2.0, label=f"seed {run['seed']}",
                        marker="o" if keep.sum() < 3 else None)  # a one-update run is a point
                if "level" in data and first_level is not None:
                    # start from the curriculum's first level, so a promotion inside the first update shows
                    draw_level_changes(ax, np.r_[0.0, x], np.r_[first_level, data["level"]], shade)
                if column == "success_rate" and "eval_success_rate" in data:
                    e = data["eval_success_rate"]
                    ok = ~np.isnan(e)
                    ax.plot(x[ok], e[ok], "o", color=shade, markersize=4, alpha=0.8)
        axes[0, col].set_title(f"{method['label']}: training return", fontsize=10)
        axes[1, col].set_title(f"{method['label']}: success (line: rolling, dots: validation)", fontsize=10)
        axes[1, col].set_xlabel("timesteps")
        axes[1, col].set_ylim(-0.05, 1.05)
        for row in range(2):
            axes[row, col].grid(alpha=0.3)
        if axes[0, col].get_legend_handles_labels()[0]:
            axes[0, col].legend(fontsize=8, loc="best")
    if not learned:
        for ax in axes.flat:
            ax.axis("off")
        axes[0, 0].set_title("no learned method in this comparison", fontsize=10)
    else:
        axes[0, 0].set_ylabel("mean return of the last 20 episodes")
        axes[1, 0].set_ylabel("success rate")
        ymin = min(ax.get_ylim()[0] for ax in axes[0])
        ymax = max(ax.get_ylim()[1] for ax in axes[0])
        for ax in axes[0]:
            ax.set_ylim(ymin, ymax)  # one scale, so the panels compare at a glance
    fig.suptitle("Learning curves (smoothed line over the raw band; dotted: curriculum level changes)", fontsize=11)
    return save_figure(fig, path, dpi=110, format="png")
