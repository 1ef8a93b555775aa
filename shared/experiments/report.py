"""What a comparison's numbers say: interval estimates, the verdict, and the tables (``arl compare``).

Background
----------
A comparison evaluates every method on the same seeded suite: a learned
method once per training seed, ``random`` (and any seeded baseline) once per
controller seed, ``mpc`` and ``greedy`` once (they are deterministic). For one
method and one metric this gives a score matrix ``X[r, s]``: run ``r`` (a seed)
on scenario ``s``, one episode per cell.

Key equations
-------------
* Point estimates: the mean over all cells, and the interquartile mean
  ``IQM = mean of the middle 50 % of the sorted cells`` (``scipy.stats.trim_mean(x, 0.25)``;
  Agarwal et al., "Deep RL at the Edge of the Statistical Precipice", 2021).
* Stratified bootstrap (:func:`stratified_bootstrap`), rliable's
  ``StratifiedBootstrap(task_bootstrap=True)`` with scenarios as its tasks:
  one replicate draws ``S`` scenarios from the suite with replacement and
  then, for every drawn scenario separately (the stratum), ``R`` runs with
  replacement, and computes the statistic on the ``R x S`` drawn cells. Runs
  are resampled within a scenario, never across scenarios (the stratification);
  resampling the scenarios too makes the interval cover "another suite drawn
  the same way", not only "other seeds". With one run (a deterministic
  baseline) only the scenarios are resampled, so its interval is still over
  scenarios. The per-scene-kind table resamples within that kind's scenarios.
* 95 % percentile interval: the 2.5th and 97.5th percentiles of the
  replicates (numpy's linear interpolation, as ``arch``'s ``conf_int(method=
  "percentile")`` that rliable calls).

rliable itself installs on Python 3.11 beside our torch, but brings arch,
statsmodels, pandas and seaborn for these twenty lines, so the resampling is
written here in numpy and checked against a hand computation
(``tests/test_report.py``).

Verdict: method A is **better** than B on a metric only when A's interval lies
entirely above B's; overlapping intervals are **not distinguishable**.
"""

from __future__ import annotations

import csv
import math
import zlib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
from arl.shared.runs.provenance import describe_code, describe_machine

#: paper Table I (3D PyBullet KUKA, 10M steps, the paper's reward weights)
PAPER_TABLE_1 = {
    "ppo": {"success_rate": 0.42, "average_reward": 67.2, "episode_length": 312},
    "ppo-smdp": {"success_rate": 0.61, "average_reward": 98.7, "episode_length": 258},
    "ppo-smdp-mpc": {"success_rate": 0.83, "average_reward": 156.3, "episode_length": 213},
}
HYBRID = "ppo-smdp-mpc"
PAPER_ORDER = ("ppo", "ppo-smdp", "ppo-smdp-mpc")
PAPER_LABELS = {"ppo": "PPO", "ppo-smdp": "PPO+SMDP", "ppo-smdp-mpc": "PPO+SMDP+MPC"}


@dataclass(frozen=True)
class Metric:
    key: str
    """Key in an evaluation summary (``arl.shared.runs.evaluation.summarize``)."""
    label: str
    """Column header."""
    episode: Callable[[dict[str, Any]], float]
    """The metric's value on one episode record (NaN where it does not apply)."""
    scale: float = 1.0
    """Shown value = stored value * scale (fractions as percent)."""
    digits: int = 1
    """Decimals shown."""
    binary: bool = False
    """0/1 per episode (success, collision): its IQM is a robustness check, not a rate."""


def _nan_if_none(value) -> float:
    return float("nan") if value is None else float(value)


#: the per-episode metrics, each with a mean and an IQM interval (paper's four first)
METRICS = (
    Metric("success_rate", "success rate (%)", lambda e: float(e["success"]), 100.0, 1, True),
    Metric("average_reward", "average reward", lambda e: float(e["return"]), 1.0, 1),
    Metric("episode_length", "episode length (steps)", lambda e: float(e["steps"]), 1.0, 1),
    Metric("goal_distance_unsuccessful", "goal distance, unsuccessful (m)",
           lambda e: float("nan") if e["success"] else float(e["final_goal_distance"]), 1.0, 3),
    Metric("collision_rate", "collision rate (%)", lambda e: float(e["collided"]), 100.0, 1, True),
    Metric("mean_min_clearance", "mean min clearance (m)", lambda e: _nan_if_none(e["min_clearance"]), 1.0, 3),
    Metric("decisions_per_episode", "decisions / episode", lambda e: float(e["decisions"]), 1.0, 1),
)
METRIC_BY_KEY = {m.key: m for m in METRICS}


# -- the estimates -----------------------------------------------------------------------------
def interquartile_mean(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """Mean of the middle 50 % along ``axis``, NaNs left out (``scipy.stats.trim_mean(x, 0.25)`` on the rest).

    Of ``n`` valid values the ``floor(n / 4)`` smallest and largest are cut,
    exactly as ``trim_mean`` does; all-NaN slices give NaN.
    """
    x = np.moveaxis(np.asarray(values, dtype=float), axis, -1)
    x = np.sort(x, axis=-1)  # NaNs sort to the end
    n = np.sum(~np.isnan(x), axis=-1)
    cut = n // 4
    filled = np.nan_to_num(x, nan=0.0)
    cs = np.concatenate([np.zeros(x.shape[:-1] + (1,)), np.cumsum(filled, axis=-1)], axis=-1)
    hi = np.take_along_axis(cs, (n - cut)[..., None], axis=-1)[..., 0]
    lo = np.take_along_axis(cs, cut[..., None], axis=-1)[..., 0]
    kept = n - 2 * cut
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(kept > 0, (hi - lo) / np.maximum(kept, 1), np.nan)


def _nanmean_cells(values: np.ndarray) -> np.ndarray:
    """Mean over the last two axes (runs, scenarios), NaNs left out; all-NaN gives NaN."""
    flat = values.reshape(values.shape[:-2] + (-1,))
    valid = ~np.isnan(flat)
    count = valid.sum(axis=-1)
    total = np.where(valid, flat, 0.0).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _iqm_cells(values: np.ndarray) -> np.ndarray:
    return interquartile_mean(values.reshape(values.shape[:-2] + (-1,)), axis=-1)


STATISTICS: dict[str, Callable[[np.ndarray], np.ndarray]] = {"mean": _nanmean_cells, "iqm": _iqm_cells}
"""Statistic name -> function of a ``(..., runs, scenarios)`` array reducing the last two axes."""


def resample_indices(n_runs: int, n_scenarios: int, reps: int,
                     rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays of ``reps`` stratified bootstrap replicates (see the module docstring).

    Returns ``(rows, cols)`` of shapes ``(reps, n_runs, n_scenarios)`` and
    ``(reps, 1, n_scenarios)``: replicate ``b`` is ``X[rows[b], cols[b]]``,
    column ``j`` holding scenario ``cols[b, 0, j]`` with its own draw of runs.
    """
    cols = rng.integers(0, n_scenarios, size=(reps, 1, n_scenarios))
    rows = rng.integers(0, n_runs, size=(reps, n_runs, n_scenarios))
    return rows, cols


def percentile_interval(replicates: np.ndarray, confidence: float = 0.95) -> tuple[float, float]:
    """The percentile bootstrap interval: the (1 - c)/2 and (1 + c)/2 quantiles, NaN replicates left out."""
    tail = 100.0 * (1.0 - confidence) / 2.0
    finite = replicates[~np.isnan(replicates)]
    if finite.size == 0:
        return float("nan"), float("nan")
    lo, hi = np.percentile(finite, [tail, 100.0 - tail])
    return float(lo), float(hi)


def stratified_bootstrap(matrices: dict[str, np.ndarray], reps: int = 10_000,
                         confidence: float = 0.95, seed: int = 0, chunk: int = 2_000,
                         statistics: Sequence[str] = ("mean", "iqm")) -> dict[str, dict[str, Any]]:
    """Point estimates and percentile intervals of every statistic for every metric of one method.

    ``matrices`` maps a metric key to its ``(runs, scenarios)`` score matrix
    (all of one method, same shape); the same resampled cells are used for
    every metric, so the metrics of one replicate describe one resampled
    experiment. Returns ``{metric: {"mean": x, "mean_ci": [lo, hi], "iqm": y,
    "iqm_ci": [lo, hi]}}`` (None where a metric has no valid cell).
    """
    shapes = {m.shape for m in matrices.values()}
    if len(shapes) != 1:
        raise ValueError(f"score matrices of one method must share a shape, got {sorted(shapes)}")
    n_runs, n_scen = shapes.pop()
    rng = np.random.default_rng(seed)
    draws: dict[str, dict[str, list[np.ndarray]]] = {k: {s: [] for s in statistics} for k in matrices}
    done = 0
    while done < reps:
        n = min(chunk, reps - done)
        rows, cols = resample_indices(n_runs, n_scen, n, rng)
        for key, matrix in matrices.items():
            cells = matrix[rows, cols]
            for stat in statistics:
                draws[key][stat].append(STATISTICS[stat](cells))
        done += n
    out: dict[str, dict[str, Any]] = {}
    for key, matrix in matrices.items():
        out[key] = {}
        for stat in statistics:
            point = float(STATISTICS[stat](matrix[None])[0])
            lo, hi = percentile_interval(np.concatenate(draws[key][stat]), confidence)
            finite = not math.isnan(point)
            out[key][stat] = point if finite else None
            out[key][f"{stat}_ci"] = [lo, hi] if finite and not math.isnan(lo) else None
    return out


def score_matrices(records: list[dict[str, Any]]) -> tuple[dict[str, np.ndarray], list[str], list[str]]:
    """Score matrices ``(runs, scenarios)`` of every metric from one method's evaluation records.

    Every record is one run's ``evaluate()`` result on the same suite (its
    ``episodes`` in suite order). Returns the matrices, the scenario names and
    their scene kinds (groups).
    """
    names = [e["scenario"] for e in records[0]["episodes"]]
    kinds = [e["group"] for e in records[0]["episodes"]]
    for r in records[1:]:
        if [e["scenario"] for e in r["episodes"]] != names:
            raise ValueError("evaluation records of one method cover different scenarios")
    matrices = {m.key: np.array([[m.episode(e) for e in r["episodes"]] for r in records], dtype=float)
                for m in METRICS}
    return matrices, names, kinds


def method_seed(name: str, base: int = 0) -> int:
    """The bootstrap seed of one method: fixed by its name, so a row never depends on which rows ran."""
    return (zlib.crc32(name.encode()) + 1_000_003 * base) % 2**32


def interval_estimates(records: list[dict[str, Any]], name: str, reps: int = 10_000, confidence: float = 0.95,
                       seed: int = 0) -> dict[str, Any]:
    """Overall and per-kind interval estimates of one method (``{"overall": ..., "kinds": ...}``)."""
    matrices, _, kinds = score_matrices(records)
    overall = stratified_bootstrap(matrices, reps, confidence, method_seed(name, seed))
    per_kind = {}
    for kind in dict.fromkeys(kinds):
        cols = np.flatnonzero(np.array([k == kind for k in kinds]))
        sub = {"success_rate": matrices["success_rate"][:, cols]}
        per_kind[kind] = stratified_bootstrap(sub, reps, confidence,
                                              method_seed(f"{name}/{kind}", seed), statistics=("mean",)
                                              )["success_rate"]
    return {"overall": overall, "kinds": per_kind}


# -- the verdict ---------------------------------------------------------------------------------
BETTER, WORSE, TIED = "better", "worse", "not distinguishable"


def compare_intervals(a: Sequence[float] | None, b: Sequence[float] | None) -> str:
    """``"better"`` if interval ``a`` lies entirely above ``b``, ``"worse"`` if below, else ``"not distinguishable"``."""
    if a is None or b is None:
        return TIED
    if a[0] > b[1]:
        return BETTER
    if a[1] < b[0]:
        return WORSE
    return TIED


def verdict(methods: dict[str, dict[str, Any]], metric: str = "success_rate") -> dict[str, Any]:
    """Who is better than whom on ``metric`` by the means' 95 % intervals, in numbers and one paragraph.

    ``methods`` maps a name to ``{"label", "kind", "estimates": {metric: {"mean", "mean_ci"}}}``.
    """
    est = {k: v["estimates"][metric] for k, v in methods.items()}
    label = {k: v["label"] for k, v in methods.items()}
    mean = {k: e["mean"] if e["mean"] is not None else -math.inf for k, e in est.items()}
    ci = {k: e["mean_ci"] for k, e in est.items()}
    m = METRIC_BY_KEY[metric]

    def show(k):
        if est[k]["mean"] is None:
            return f"{label[k]} n/a"
        lo, hi = ci[k] or (math.nan, math.nan)
        return f"{label[k]} {m.scale * mean[k]:.{m.digits}f} [{m.scale * lo:.{m.digits}f}, {m.scale * hi:.{m.digits}f}]"

    names = list(methods)
    pairs = {a: {b: compare_intervals(ci[a], ci[b]) for b in names if b != a} for a in names}
    ranked = sorted(names, key=lambda k: -mean[k])
    top = ranked[0]
    best = [k for k in ranked if k == top or pairs[k][top] == TIED]
    unit = " %" if m.scale == 100.0 else ""
    lines = [f"{m.label.split(' (')[0].capitalize()}, mean [95 % CI]{unit}: " + "; ".join(show(k) for k in ranked) + "."]
    if len(best) == 1:
        lines.append(f"{label[top]} is better than every other method (its interval lies above all others).")
    else:
        lines.append(f"Highest mean: {label[top]}; not distinguishable from it: "
                     + ", ".join(label[k] for k in best if k != top) + ", so no method won outright.")
    if HYBRID in methods:
        groups = {BETTER: [], TIED: [], WORSE: []}
        for b in names:
            if b != HYBRID:
                groups[pairs[HYBRID][b]].append(label[b])
        parts = [f"{rel} {', '.join(who)}" for rel, who in
                 (("better than", groups[BETTER]), ("not distinguishable from", groups[TIED]),
                  ("worse than", groups[WORSE])) if who]
        lines.append(f"The hybrid {label[HYBRID]} is " + "; ".join(parts) + ".")
        beaten = [b for b in names if b != HYBRID and pairs[b][HYBRID] == BETTER and methods[b]["kind"] == "baseline"]
        if beaten:
            lines.append("So here a baseline that learns nothing (" + ", ".join(label[b] for b in beaten)
                         + ") beat the paper's full system.")
    order = None
    if all(k in methods for k in PAPER_ORDER):
        steps = [pairs[b][a] for a, b in zip(PAPER_ORDER, PAPER_ORDER[1:])]  # is each next one better?
        in_means = all(mean[a] < mean[b] for a, b in zip(PAPER_ORDER, PAPER_ORDER[1:]))
        order = "holds" if all(s == BETTER for s in steps) else (
            "holds in the means only" if in_means and WORSE not in steps else "does not hold")
        detail = ", ".join(f"{label[b]} vs {label[a]}: {s}" for a, b, s in
                           zip(PAPER_ORDER, PAPER_ORDER[1:], steps))
        lines.append(f"The paper's ordering PPO < PPO+SMDP < PPO+SMDP+MPC (Table I) {order} here ({detail}).")
    return {"metric": metric, "best": best, "pairs": pairs, "paper_order": order,
            "paper_order_reproduced": order == "holds", "text": " ".join(lines)}


# -- budgets ---------------------------------------------------------------------------------------
#: per-run timings an evaluation summary may carry (the MPC's solves, the planner's calls)
TIMING_KEYS = ("mpc_solve_ms_median", "planning_ms_median", "planning_calls", "planning_failures")


def training_wall_clock(time_s: np.ndarray) -> float | None:
    """Seconds of training from ``progress.csv``'s ``time_s``, summed over a resumed run's segments."""
    t = np.asarray(time_s, dtype=float)
    t = t[~np.isnan(t)]
    if t.size == 0:
        return None
    restarts = np.flatnonzero(np.diff(t) < 0)  # time_s restarts from 0 when a run is resumed
    return float(t[restarts].sum() + t[-1])


# -- writing ---------------------------------------------------------------------------------------
def _num(value, scale: float, digits: int) -> str:
    return f"{value * scale:.{digits}f}"


def interval_cell(est: dict[str, Any] | None, stat: str, scale: float, digits: int) -> str:
    """``"12.5 [8.0, 17.0]"`` of one estimate; ``"-"`` when there is none."""
    if not est or est.get(stat) is None:
        return "-"
    text = _num(est[stat], scale, digits)
    if est.get(f"{stat}_ci") is not None:
        lo, hi = est[f"{stat}_ci"]
        text += f" [{_num(lo, scale, digits)}, {_num(hi, scale, digits)}]"
    return text


def _runs_cell(m: dict[str, Any]) -> str:
    """How many runs, and of them how many are stale (made by other code) or resumed from a checkpoint."""
    if m["deterministic"]:
        text = "1 (deterministic)"
    elif m["kind"] == "baseline":
        text = f"{m['n']} (controller seeds)"
    else:
        text = str(m["n"])
    marks = [f"{len(m[key])} {word}" for key, word in (("stale_seeds", "stale"), ("resumed_seeds", "resumed"))
             if m.get(key)]
    return text + (f"; {', '.join(marks)}" if marks else "")


def _steps_cell(steps: list[int | None]) -> str:
    known = [s for s in steps if s is not None]
    if not known:
        return "-"
    if min(known) == max(known):
        return f"{known[0]:,}" + (" each" if len(known) > 1 else "")
    return " / ".join(f"{s:,}" for s in known)


def _seconds_cell(values: list[float | None]) -> str:
    """One run's seconds, or the mean over runs with their range."""
    known = [v for v in values if v is not None]
    if not known:
        return "-"
    d = 1 if max(known) < 10 else 0
    if len(known) == 1:
        return f"{known[0]:.{d}f}"
    return f"{np.mean(known):.{d}f} ({min(known):.{d}f}-{max(known):.{d}f})"


def format_results_section(results: dict[str, Any]) -> str:
    """The part of ``table.md`` that depends only on the evaluations (identical on every backend)."""
    methods = results["methods"]
    reps, conf = results["bootstrap"]["reps"], results["bootstrap"]["confidence"]
    suite = results["suite"]
    lines = [f"# Comparison on stage {results['stage']} (preset {results['preset']}, "
             f"{results['total_timesteps']:,} training steps per run, seeds {' '.join(map(str, results['seeds']))})",
             "",
             f"Evaluation suite: {suite['source']}, {suite['scenarios']} scenarios "
             f"({', '.join(f'{g} {n}' for g, n in suite['groups'].items())}); curriculum "
             + (f"levels {results['curriculum']}" if results["curriculum"] else "off") + ".",
             f"Each cell: mean [{100 * conf:.0f} % CI], a stratified bootstrap ({reps:,} replicates) over scenarios "
             "and runs (runs resampled within each scenario, as rliable does; see arl.shared.experiments.report). "
             "mpc and greedy are deterministic: one run, so their interval is over scenarios only; "
             "random's runs are its controller seeds.",
             ""]
    head = ["method", "runs"] + [m.label for m in METRICS]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in methods.values():
        cells = [m["label"], _runs_cell(m)] + [interval_cell(m["estimates"].get(x.key), "mean", x.scale, x.digits)
                                               for x in METRICS]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "## Verdict", "", results["verdict"]["text"], "",
              "Better means the intervals of the means do not overlap; overlapping intervals are reported as "
              "not distinguishable.", "",
              f"## Success rate (%) per scene kind, mean [{100 * conf:.0f} % CI]", ""]
    kinds = list(suite["groups"])
    lines += ["| method | " + " | ".join(f"{k} ({suite['groups'][k]})" for k in kinds) + " |",
              "|" + "---|" * (len(kinds) + 1)]
    for m in methods.values():
        lines.append(f"| {m['label']} | "
                     + " | ".join(interval_cell(m["kinds"].get(k), "mean", 100.0, 0) for k in kinds) + " |")
    lines += ["", f"## Interquartile mean (IQM) [{100 * conf:.0f} % CI]", "",
              "The mean of the middle 50 % of all run x scenario cells (rliable's habit). For the 0/1 "
              "metrics (success, collision) the IQM of p = rate is clip(2p - 0.5, 0, 1): a robustness check, "
              "not a rate.", ""]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in methods.values():
        cells = [m["label"], _runs_cell(m)] + [interval_cell(m["estimates"].get(x.key), "iqm", x.scale, x.digits)
                                               for x in METRICS]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "## Paper Table I beside ours", "",
              "The paper's numbers come from the 3D PyBullet KUKA after 10M steps with its own reward weights; "
              "ours from this stage and preset, so only the ordering is comparable (average rewards are on "
              "different scales).", ""]
    shown = PAPER_ORDER
    head = ["metric"] + [f"{PAPER_LABELS[k]} {who}" for k in shown for who in ("(paper)", "(ours)")]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, title in (("success_rate", "Success Rate (%)"), ("average_reward", "Average Reward"),
                       ("episode_length", "Episode Length (steps)")):
        x = METRIC_BY_KEY[key]
        cells = [title]
        for k in shown:
            cells.append(f"{PAPER_TABLE_1[k][key] * x.scale:g}")
            cells.append(interval_cell(methods[k]["estimates"].get(key), "mean", x.scale, x.digits)
                         if k in methods else "-")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def format_budget_section(results: dict[str, Any]) -> str:
    """The part of ``table.md`` that is measured, not computed: steps trained, wall-clock, MPC solve time."""
    lines = ["## Budget: steps trained and wall-clock", "",
             "Steps trained: the last `timesteps` row of each run's progress.csv (every learner is asked for "
             f"{results['total_timesteps']:,}). Wall-clock: progress.csv `time_s` (rollouts, updates, "
             "periodic evaluations), summed over the segments of a resumed run; one process with one torch "
             "thread per run. MPC solve: median per MPC step during the evaluation; planning: per call "
             "of the planner (a failed call is a counted failure of that step, not of the episode).", ""]
    planner = any(r.get("planning_ms_median") is not None for m in results["methods"].values() for r in m["runs"])
    head = ["method", "runs", "steps trained", "training wall-clock (s)", "evaluation wall-clock (s)",
            "MPC solve, median (ms)"] + (["planning per call, median (ms)", "planning calls failed"] if planner else [])
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def median(runs, key, fmt):
        known = [r[key] for r in runs if r.get(key) is not None]
        return format(float(np.median(known)), fmt) if known else "-"

    for m in results["methods"].values():
        runs = m["runs"]
        learned = m["kind"] == "learned"
        cells = [m["label"], _runs_cell(m),
                 _steps_cell([r.get("steps_trained") for r in runs]) if learned else "-",
                 _seconds_cell([r.get("train_time_s") for r in runs]) if learned else "-",
                 _seconds_cell([r.get("eval_time_s") for r in runs]), median(runs, "mpc_solve_ms_median", ".2f")]
        if planner:
            calls = sum(r.get("planning_calls") or 0 for r in runs)
            failed = sum(r.get("planning_failures") or 0 for r in runs)
            cells += [median(runs, "planning_ms_median", ".0f"), f"{failed} of {calls}" if calls else "-"]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


def format_provenance_section(results: dict[str, Any]) -> str:
    """Which code and machine made the table, and which rows are stale (other code) or resumed."""
    lines = ["## Provenance", "",
             f"Tabulated by {describe_code(results.get('code'))} on {describe_machine(results.get('machine'))}.", ""]
    stale = [(m, r) for m in results["methods"].values() for r in m["runs"] if r.get("stale")]
    if stale:
        lines += ["Stale (made by other code and reused with `--reuse-stale`; run `arl compare` without it to "
                  "redo them):", ""]
        for m, r in stale:
            codes = [r.get("code"), *(r.get("trained_by") or [])]
            made = "; ".join(dict.fromkeys(describe_code(c) for c in codes if c is not None)) or describe_code(None)
            lines.append(f"* {m['label']} seed {r['seed']}: {made}")
        lines.append("")
    else:
        lines += ["Every row was made by this code.", ""]
    resumed = [(m, r) for m in results["methods"].values() for r in m["runs"] if r.get("resumed_at")]
    if resumed:
        lines += ["Resumed from a checkpoint (a resumed run continues its checkpoint's weights, optimiser and "
                  "random state, but its env episodes restart there, so it is not bit-identical to an "
                  "uninterrupted run):", ""]
        lines += [f"* {m['label']} seed {r['seed']}: at step{'s' if len(r['resumed_at']) > 1 else ''} "
                  + ", ".join(f"{s:,}" for s in r["resumed_at"]) for m, r in resumed]
        lines.append("")
    return "\n".join(lines)


def format_table_md(results: dict[str, Any]) -> str:
    """``table.md``: intervals, verdict, per-kind success, IQM, the paper's Table I, the budget, the provenance."""
    return (format_results_section(results) + "\n" + format_budget_section(results) + "\n"
            + format_provenance_section(results))


def write_table_csv(results: dict[str, Any], path: Path) -> Path:
    """``table.csv``: one row per method; every metric's mean, its interval, IQM and interval; the budget."""
    fields = ["method", "label", "kind", "runs"]
    for m in METRICS:
        fields += [f"{m.key}_{s}" for s in ("mean", "mean_lo", "mean_hi", "iqm", "iqm_lo", "iqm_hi")]
    fields += ["steps_trained_min", "steps_trained_max", "train_time_s_mean"]

    def fmt(v):
        return "" if v is None else f"{v:.6g}"

    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for name, m in results["methods"].items():
            row = {"method": name, "label": m["label"], "kind": m["kind"], "runs": m["n"]}
            for x in METRICS:
                e = m["estimates"].get(x.key) or {}
                for s in ("mean", "iqm"):
                    ci = e.get(f"{s}_ci") or (None, None)
                    row[f"{x.key}_{s}"], row[f"{x.key}_{s}_lo"], row[f"{x.key}_{s}_hi"] = (
                        fmt(e.get(s)), fmt(ci[0]), fmt(ci[1]))
            steps = [r["steps_trained"] for r in m["runs"] if r.get("steps_trained") is not None]
            times = [r["train_time_s"] for r in m["runs"] if r.get("train_time_s") is not None]
            row["steps_trained_min"] = min(steps) if steps else ""
            row["steps_trained_max"] = max(steps) if steps else ""
            row["train_time_s_mean"] = fmt(float(np.mean(times))) if times else ""
            writer.writerow(row)
    return path


def group_counts(kinds: Sequence[str]) -> dict[str, int]:
    """Scenarios per scene kind, in first-seen order."""
    return dict(Counter(kinds))
