"""Learning curves of training runs (``arl plot RUN [RUN ...] --out FILE.png``).

Paper style: for each run a smoothed line (exponential moving average) over a
light band of the raw per-update values, x = timesteps, one legend entry per run.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
from arl.shared.errors import ToolkitError
from arl.shared.files import read_text
from arl.shared.viz import save_figure


def read_progress(run_dir: str | Path) -> dict[str, np.ndarray]:
    """The columns of a run's ``progress.csv`` as float arrays (blank cells become NaN)."""
    run = Path(run_dir)
    if not run.is_dir() or not (run / "progress.csv").exists() or not (run / "config.json").exists():
        raise ToolkitError(f"{run} is not a training run (it needs progress.csv and config.json, "
                           "as written by `arl train --out DIR`)")
    path = run / "progress.csv"
    try:
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise ToolkitError(f"{path}: cannot read it as CSV ({err})") from None
    if not rows:
        raise ToolkitError(f"{path} has no rows yet; let the run finish at least one update")
    if "timesteps" not in rows[0]:
        raise ToolkitError(f"{path}: no 'timesteps' column; header is {', '.join(k or '?' for k in rows[0])}")
    columns: dict[str, np.ndarray] = {}
    for key in rows[0]:
        values = []
        for line, row in enumerate(rows, start=2):
            cell = row.get(key)
            try:
                values.append(float(cell) if cell not in ("", None) else np.nan)
            except (TypeError, ValueError):
                raise ToolkitError(f"{path}: line {line}, column {key!r}: {cell!r} is not a number") from None
        columns[key] = np.array(values)
    return columns


def read_run_config(run_dir: str | Path) -> dict:
    """A run's ``config.json`` as a dict; a one-line error names the file when it is not valid JSON."""
    path = Path(run_dir) / "config.json"
    try:
        data = json.loads(read_text(path))
    except OSError as err:
        raise ToolkitError(f"{path}: cannot read it ({err})") from None
    except json.JSONDecodeError as err:
        raise ToolkitError(f"{path}: not valid JSON (line {err.lineno}: {err.msg})") from None
    except (ValueError, RecursionError) as err:   # an integer of more than 4,300 digits, deep nesting
        raise ToolkitError(f"{path}: not usable JSON ({type(err).__name__})") from None
    if not isinstance(data, dict):
        raise ToolkitError(f"{path}: expected a JSON object (a TrainConfig), got {type(data).__name__}")
    return data


def smooth(values: np.ndarray, weight: float = 0.8) -> np.ndarray:
    """Exponential moving average that skips NaNs (TensorBoard's smoothing, debiased)."""
    out = np.full_like(values, np.nan, dtype=float)
    avg, norm = 0.0, 0.0
    for i, v in enumerate(values):
        if np.isnan(v):
            continue
        avg = weight * avg + (1 - weight) * v
        norm = weight * norm + (1 - weight)
        out[i] = avg / norm
    return out


def draw_level_changes(ax, timesteps: np.ndarray, levels: np.ndarray | None, color: str) -> None:
    """Dotted vertical lines where the curriculum moved up a level, labelled with the new level."""
    if levels is None or np.all(np.isnan(levels)):
        return
    for i in np.flatnonzero(np.diff(levels) > 0) + 1:
        ax.axvline(timesteps[i], color=color, linestyle=":", linewidth=1.0, alpha=0.7)
        ax.annotate(f"level {int(levels[i])}", (timesteps[i], 0.0), xycoords=("data", "axes fraction"),
                    xytext=(2, 4), textcoords="offset points", fontsize=7, color=color)


def plot_learning_curves(run_dirs, out_png: str | Path, labels=None, column: str = "return_mean",
                         smoothing: float = 0.8, title: str | None = None) -> Path:
    """Plot ``column`` against timesteps for every run into ``out_png``; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dirs = [Path(r) for r in run_dirs]
    if not run_dirs:
        raise ToolkitError("no run directories given; pass at least one RUN")
    if labels is not None and len(labels) != len(run_dirs):
        raise ToolkitError(f"{len(labels)} labels for {len(run_dirs)} runs; give one label per run")
    data = [read_progress(r) for r in run_dirs]
    configs = [read_run_config(r) for r in run_dirs]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for k, (run, cols) in enumerate(zip(run_dirs, data)):
        if column not in cols:
            raise ToolkitError(f"{run}/progress.csv has no column {column!r}; known: {', '.join(cols)}")
        x, y = cols["timesteps"], cols[column]
        keep = ~np.isnan(y)
        if not keep.any():
            continue
        if labels is not None:
            label = labels[k]
        else:
            label = f"{run.name} ({configs[k].get('algo', '?')})"
        color = f"C{k % 10}"
        ax.plot(x[keep], y[keep], color=color, alpha=0.25, linewidth=1.0)
        ax.fill_between(x[keep], y[keep], smooth(y[keep], smoothing), color=color, alpha=0.12, linewidth=0)
        ax.plot(x[keep], smooth(y[keep], smoothing), color=color, linewidth=2.0, label=label)
        cur = configs[k].get("curriculum") or {}
        lx, lv = x, cols.get("level")
        if lv is not None and cur.get("enabled") and cur.get("levels"):
            lx, lv = np.r_[0.0, x], np.r_[cur["levels"][0], lv]  # so a promotion in update 1 shows
        draw_level_changes(ax, lx, lv, color)
    ax.set_xlabel("timesteps")
    ax.set_ylabel(column.replace("_", " "))
    ax.set_title(title or f"{column.replace('_', ' ')} during training")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:   # a run with no finite values yet draws no line to label
        ax.legend(loc="best", fontsize=9)
    return save_figure(fig, out_png, dpi=120)
