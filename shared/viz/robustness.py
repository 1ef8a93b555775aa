"""The picture of ``arl robustness``: success and collision rate against perturbation level.

Reads the ``results.json`` structure of :mod:`arl.shared.experiments.robustness`
(controllers, each with one interval estimate per level)::

    plot_robustness(results, "robustness.png")   # one curve per controller, 95 % intervals shaded
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from arl.shared.viz import save_figure
from arl.shared.viz.comparison import COLORS

PANELS = (("success_rate", "success rate (%)"), ("collision_rate", "collision rate (%)"))


def plot_robustness(results: dict[str, Any], path: str | Path) -> Path:
    """Two panels (success, collision) of the rate (%) against level, one line per controller, its
    interval shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = results["levels"]
    x = np.arange(len(levels))
    fig, axes = plt.subplots(1, len(PANELS), figsize=(5.2 * len(PANELS), 3.8), squeeze=False)
    for ax, (key, label) in zip(axes.flat, PANELS):
        for i, (name, entry) in enumerate(results["controllers"].items()):
            color = COLORS.get(name, f"C{i % 10}")
            cells = [entry["levels"][level][key] for level in levels]
            mean = np.array([100.0 * c["mean"] for c in cells])
            ci = np.array([[100.0 * v for v in (c["mean_ci"] or (c["mean"], c["mean"]))] for c in cells])
            ax.plot(x, mean, marker="o", color=color, label=entry["label"])
            ax.fill_between(x, ci[:, 0], ci[:, 1], color=color, alpha=0.18, linewidth=0)
        ax.set_xticks(x, levels)
        ax.set_xlabel("perturbation level")
        ax.set_ylabel(label)
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=8, loc="best")
    suite = results["suite"]
    fig.suptitle(f"stage {results['stage']}: {suite['scenarios']} scenarios of {suite['source']}, "
                 f"mean and {100 * results['bootstrap']['confidence']:.0f} % bootstrap interval", fontsize=9)
    return save_figure(fig, path)
