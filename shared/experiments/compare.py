"""The paper's comparison (section VI: Table I, Figs. 5-9) as one resumable job: ``arl compare``.

Background
----------
The paper trains PPO, PPO+SMDP and PPO+SMDP+MPC and reports four metrics
(success rate, average reward, episode length, goal distance of unsuccessful
episodes; Table I, Fig. 5) and one learning curve per method (Figs. 6-9).
This module repeats that experiment on a toolkit stage: the three learned
methods get identical budgets, seeds, curriculum and evaluation suite, and
three baselines the paper does not report -- ``mpc`` (the MPC alone),
``greedy`` (straight line, no avoidance) and ``random`` -- are evaluated on
the same seeded suite, so a reader can see whether learning helped at all.

Outputs of ``run_comparison(config, DIR)``::

    DIR/suite.json                     the evaluation suite actually used
    DIR/runs/<algo>_s<seed>/           one training run each (see shared.runs.training)
    DIR/evals/<algo>_s<seed>.json      that run's evaluation on the suite (cached)
    DIR/baselines/<name>_s<seed>.json  baseline evaluations (cached)
    DIR/results.json                   everything below, per seed and aggregated
    DIR/table.md, DIR/table.csv        one row per method, mean +- std over seeds
    DIR/comparison.png                 Fig. 5 style: one bar group per metric
    DIR/learning_curves.png            Figs. 6-9 style: one panel per learned method

Choices where the paper is silent
---------------------------------
* **Spread.** ``std`` is the sample standard deviation (ddof 1) over seeds. A
  learned method's seed seeds its training; ``random``'s seed is its
  controller seed; ``mpc`` and ``greedy`` are deterministic, so they are
  evaluated once and their std is 0 by construction (the table says so);
  a learned method or ``random`` run with one seed has no std.
* **Suite.** By default ``default_suite(stage, per_level=10, seed=0)``: ten
  scenarios of every difficulty level, including levels the ``quick`` preset's
  curriculum never reaches, because the paper's claims are about dynamic
  obstacles. ``arl suite --stage 2d -n 10 --seed 0`` writes the same suite.
  ``table.md`` breaks the success rate down per level.
* **Env settings of the evaluation.** The preset's env config (reward weights,
  observation layout, speed) with each scenario's own ``max_steps``, for
  learned agents and baselines alike, so average rewards are comparable.
* **Training wall-clock.** The ``time_s`` column of ``progress.csv`` (rollouts,
  updates and training's periodic evaluations), summed over the segments of a
  resumed run; not the final ``eval.json`` evaluation.
* **Winner.** The method with the highest mean success rate; ``table.md``
  says so in words even when it is a baseline.

Resuming and scheduling
-----------------------
A run whose checkpoint has reached the budget and whose ``eval.json`` exists
is reused; one with a checkpoint short of it is resumed
(``train(..., resume=True)``); one interrupted before its first checkpoint is
started again. Evaluations are cached with the suite's hash and the
checkpoint's step count, so they are redone only when either changes. Jobs run
in ``workers`` processes (spawned, one torch thread each), longest first, so
the slow PPO+SMDP+MPC runs (its MPC solves ~3 ms per step) start at once and
the short ones fill the gaps.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import queue as queue_module
import shutil
import time
from concurrent.futures import (
    FIRST_COMPLETED,
    Executor,
    ProcessPoolExecutor,
    ThreadPoolExecutor,
    wait,
)
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from shared.errors import ToolkitError

LEARNED = ("ppo", "ppo-smdp", "ppo-smdp-mpc")
BASELINES = ("mpc", "greedy", "random")
METHODS = LEARNED + BASELINES
DETERMINISTIC = ("mpc", "greedy")
LABELS = {"ppo": "PPO", "ppo-smdp": "PPO+SMDP", "ppo-smdp-mpc": "PPO+SMDP+MPC",
          "mpc": "MPC alone", "greedy": "greedy", "random": "random"}
#: paper Figs. 7-9 draw PPO blue, PPO+SMDP green, PPO+SMDP+MPC red; baselines in quieter colours
COLORS = {"ppo": "tab:blue", "ppo-smdp": "tab:green", "ppo-smdp-mpc": "tab:red",
          "mpc": "tab:purple", "greedy": "tab:gray", "random": "tab:olive"}

#: paper Table I (3D PyBullet KUKA, 10M steps, the paper's reward weights)
PAPER_TABLE_1 = {
    "ppo": {"success_rate": 0.42, "average_reward": 67.2, "episode_length": 312},
    "ppo-smdp": {"success_rate": 0.61, "average_reward": 98.7, "episode_length": 258},
    "ppo-smdp-mpc": {"success_rate": 0.83, "average_reward": 156.3, "episode_length": 213},
}


@dataclass(frozen=True)
class Metric:
    key: str
    """Key in an evaluation summary (or ``train_time_s``)."""
    label: str
    """Column header."""
    scale: float = 1.0
    """Shown value = stored value * scale (fractions as percent)."""
    digits: int = 1
    """Decimals shown."""


METRICS = (
    Metric("success_rate", "success rate (%)", 100.0, 1),
    Metric("average_reward", "average reward", 1.0, 1),
    Metric("episode_length", "episode length (steps)", 1.0, 1),
    Metric("goal_distance_unsuccessful", "goal distance, unsuccessful (m)", 1.0, 3),
    Metric("collision_rate", "collision rate (%)", 100.0, 1),
    Metric("mean_min_clearance", "mean min clearance (m)", 1.0, 3),
    Metric("decisions_per_episode", "decisions / episode", 1.0, 1),
    Metric("train_time_s", "training wall-clock (s)", 1.0, 0),
    Metric("mpc_solve_ms_median", "MPC solve, median (ms)", 1.0, 2),
)

#: rough cost model for the progress bar and the longest-first schedule (2-core machine, one thread)
_TRAIN_STEPS_PER_S = {"ppo": 2500.0, "ppo-smdp": 2000.0, "ppo-smdp-mpc": 230.0}
_EVAL_S_PER_EPISODE = {"ppo": 0.01, "ppo-smdp": 0.02, "ppo-smdp-mpc": 0.3, "mpc": 0.15,
                       "greedy": 0.005, "random": 0.01}


@dataclass
class CompareConfig:
    """One comparison: which stage, preset, seeds, suite and how many worker processes."""

    stage: str = "2d"
    """Stage the agents train and are evaluated on."""
    preset: str = "quick"
    """Training preset of every learned method (shared.runs.training.PRESETS)."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """Training seeds of the learned methods, controller seeds of ``random``."""
    timesteps: int | None = None
    """Override the preset's total_timesteps (the same for every method)."""
    suite_file: str | None = None
    """JSON suite to evaluate on; None draws ``default_suite(stage, per_level, suite_seed)``."""
    per_level: int = 10
    """Scenarios per difficulty level of the default suite."""
    suite_seed: int = 0
    """Seed of the default suite."""
    curriculum: bool = True
    """Train with the preset's curriculum (False: at the preset's difficulty throughout)."""
    workers: int = 2
    """Processes running jobs at once (1: in this process)."""
    train_overrides: dict[str, Any] = field(default_factory=dict)
    """Further TrainConfig fields for every learned method, dotted for nested ones (``ppo.n_epochs``)."""

    def __post_init__(self):
        self.seeds = tuple(int(s) for s in self.seeds)
        if not self.seeds:
            raise ToolkitError("--seeds needs at least one seed")
        if len(set(self.seeds)) != len(self.seeds):
            raise ToolkitError(f"--seeds has duplicates: {' '.join(map(str, self.seeds))}")
        if self.timesteps is not None and self.timesteps < 1:
            raise ToolkitError(f"--timesteps must be >= 1, got {self.timesteps}")
        if self.workers < 1:
            raise ToolkitError(f"--workers must be >= 1, got {self.workers}")
        if self.per_level < 1:
            raise ToolkitError(f"--per-level must be >= 1, got {self.per_level}")


# -- what is compared -----------------------------------------------------------------------
def apply_overrides(train_cfg, overrides: dict[str, Any]):
    """``train_cfg`` with fields replaced: ``{"n_steps": 64, "ppo.n_epochs": 2, "env.max_steps": 100}``."""
    from dataclasses import fields, is_dataclass

    for key, value in overrides.items():
        head, _, sub = key.partition(".")
        known = {f.name for f in fields(train_cfg)}
        if head not in known:
            raise ToolkitError(f"--override {key}: TrainConfig has no field {head!r}; known: {', '.join(sorted(known))}")
        current = getattr(train_cfg, head)
        if not sub:
            train_cfg = replace(train_cfg, **{head: value})
        elif isinstance(current, dict):
            train_cfg = replace(train_cfg, **{head: {**current, sub: value}})
        elif is_dataclass(current) and sub in {f.name for f in fields(current)}:
            train_cfg = replace(train_cfg, **{head: replace(current, **{sub: value})})
        else:
            raise ToolkitError(f"--override {key}: {head} has no field {sub!r}")
    return train_cfg


def parse_override(text: str) -> tuple[str, Any]:
    """``"KEY=VALUE"`` with VALUE read as JSON when it parses (numbers, true/false), else as text."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise ToolkitError(f"--override {text!r}: expected KEY=VALUE, e.g. n_steps=256 or ppo.n_epochs=4")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def train_config(config: CompareConfig, algo: str, seed: int):
    """The TrainConfig of one learned method and seed: the preset, the budget, the curriculum switch."""
    from shared.runs.training import make_preset

    train_cfg = make_preset(config.preset, algo, config.stage, seed=seed, total_timesteps=config.timesteps)
    train_cfg = apply_overrides(train_cfg, config.train_overrides)
    if not config.curriculum:
        train_cfg = replace(train_cfg, curriculum=replace(train_cfg.curriculum, enabled=False))
    return train_cfg


def evaluation_env_config(config: CompareConfig):
    """The env settings every method is evaluated with: the preset's, each scenario's own max_steps."""
    return replace(train_config(config, "ppo", config.seeds[0]).env_config(), max_steps=None)


def comparison_suite(config: CompareConfig) -> list:
    """The suite every method is evaluated on (``--suite FILE`` or the seeded default suite)."""
    from shared.task.scenario import load_suite_for_stage
    from shared.task.suites import default_suite

    if config.suite_file:
        return load_suite_for_stage(config.suite_file, config.stage)
    return default_suite(config.stage, per_level=config.per_level, seed=config.suite_seed)


def suite_hash(suite: list) -> str:
    text = json.dumps([s.to_dict() for s in suite], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _config_key(d: dict[str, Any]) -> str:
    return json.dumps(d, sort_keys=True, default=str)


# -- jobs -------------------------------------------------------------------------------------
@dataclass
class Job:
    """One unit of work for a worker: train-and-evaluate a learned method, or evaluate a baseline."""

    key: str
    """``<method>_s<seed>``: names the run directory and the cached evaluation."""
    method: str
    seed: int
    train_weight: float
    """Estimated seconds of training still to do (0 for baselines and finished runs)."""
    eval_weight: float
    """Estimated seconds of its evaluation on the suite."""
    payload: dict[str, Any]
    """Plain data the worker needs (paths, config dicts)."""

    @property
    def weight(self) -> float:
        return self.train_weight + self.eval_weight


_EVENTS = None  # the worker's queue of progress events (set by _init_worker)


def _init_worker(events) -> None:
    global _EVENTS
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)  # ANCHORS.md: one thread is faster for these small networks
    _EVENTS = events


def _emit(*event) -> None:
    if _EVENTS is not None:
        _EVENTS.put(event)


def _evaluate_into(controller, payload: dict[str, Any], key: str, extra: dict[str, Any]) -> dict[str, Any]:
    from shared.runs.evaluation import evaluate
    from shared.task.env import EnvConfig
    from shared.task.scenario import load_suite

    suite = load_suite(payload["suite_path"])
    n = len(suite)
    results = evaluate(controller, suite, EnvConfig.from_dict(payload["env"]), payload["stage"],
                       progress=lambda i: _emit(key, "eval", i + 1, n))
    record = {"key": key, "suite_sha256": payload["suite_sha256"], "env": payload["env"], **extra, **results}
    path = Path(payload["eval_path"])
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=1, default=float) + "\n")
    tmp.replace(path)
    return record


def _train_and_evaluate(job: Job) -> str:
    """Worker: bring the run to its budget (reuse, resume or start) and evaluate it on the suite."""
    from shared.runs.agents import make_policy_controller
    from shared.runs.training import TrainConfig, read_checkpoint, train

    p = job.payload
    _emit(job.key, "start")
    run = Path(p["run_dir"])
    config = TrainConfig.from_dict(p["train_config"])
    if p["status"] == "new":
        if run.exists():
            shutil.rmtree(run)  # interrupted before its first checkpoint: nothing to keep
        train(config, run, resume=False, progress=False)
    elif p["status"] == "resume":
        train(config, run, resume=True, progress=False)
    if p["evaluate"]:
        steps = int(read_checkpoint(run)["timesteps"])
        _evaluate_into(make_policy_controller(run, job.method), p, job.key, {"checkpoint_timesteps": steps})
    _emit(job.key, "done")
    return job.key


def _evaluate_baseline(job: Job) -> str:
    """Worker: evaluate one baseline controller on the suite."""
    from shared.runs.registry import make_controller
    from shared.world.stages import get_stage

    _emit(job.key, "start")
    controller = make_controller(job.method, get_stage(job.payload["stage"]).dim, seed=job.seed)
    _evaluate_into(controller, job.payload, job.key, {"controller_seed": job.seed})
    _emit(job.key, "done")
    return job.key


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _run_status(run: Path, train_cfg) -> tuple[str, int]:
    """``("new" | "resume" | "done", checkpoint timesteps)`` of a run directory for this config."""
    from shared.runs.training import read_checkpoint

    if not (run / "checkpoints" / "latest.pt").exists():
        return "new", 0
    saved = _read_json(run / "config.json") or {}
    wanted = json.loads(json.dumps(train_cfg.to_dict()))
    saved_total = saved.pop("total_timesteps", None)
    wanted.pop("total_timesteps")
    if _config_key(saved) != _config_key(wanted):
        changed = sorted(k for k in set(saved) | set(wanted) if saved.get(k) != wanted.get(k))
        raise ToolkitError(f"{run} was trained with another config (differs in {', '.join(changed)}); "
                           "use another --out or delete that run")
    if saved_total is not None and saved_total > train_cfg.total_timesteps:
        raise ToolkitError(f"{run} holds a run of {saved_total} steps, more than the {train_cfg.total_timesteps} "
                           f"asked for; pass --timesteps {saved_total} or use another --out")
    steps = int(read_checkpoint(run)["timesteps"])
    if steps >= train_cfg.total_timesteps and (run / "eval.json").exists():
        return "done", steps
    return "resume", steps


def plan_jobs(config: CompareConfig, out: Path, suite_path: Path, digest: str) -> tuple[list[Job], int]:
    """Every job still to do, longest first; also how many were skipped (finished and cached)."""
    env = json.loads(json.dumps(evaluation_env_config(config).to_dict()))  # as it reads back from a file
    n_scenarios = len(json.loads(suite_path.read_text()))
    common = {"suite_path": str(suite_path), "suite_sha256": digest, "env": env, "stage": config.stage}
    jobs, skipped = [], 0
    for algo in LEARNED:
        for seed in config.seeds:
            key = f"{algo}_s{seed}"
            run = out / "runs" / key
            train_cfg = train_config(config, algo, seed)
            status, steps = _run_status(run, train_cfg)
            eval_path = out / "evals" / f"{key}.json"
            cached = _read_json(eval_path)
            fresh = (status == "done" and cached is not None and cached.get("suite_sha256") == digest
                     and cached.get("checkpoint_timesteps") == steps and cached.get("env") == env)
            if fresh:
                skipped += 1
                continue
            left = train_cfg.total_timesteps - (steps if status != "new" else 0)
            train_s = max(left, 0) / _TRAIN_STEPS_PER_S.get(algo, 1000.0)
            jobs.append(Job(key, algo, seed, train_s, n_scenarios * _EVAL_S_PER_EPISODE[algo], {
                **common, "run_dir": str(run), "eval_path": str(eval_path), "status": status,
                "start_steps": steps if status != "new" else 0,
                "train_config": train_cfg.to_dict(), "evaluate": True}))
    for name in BASELINES:
        for seed in (config.seeds if name not in DETERMINISTIC else (0,)):
            key = f"{name}_s{seed}"
            eval_path = out / "baselines" / f"{key}.json"
            cached = _read_json(eval_path)
            if cached is not None and cached.get("suite_sha256") == digest and cached.get("env") == env:
                skipped += 1
                continue
            jobs.append(Job(key, name, seed, 0.0, n_scenarios * _EVAL_S_PER_EPISODE[name],
                            {**common, "eval_path": str(eval_path)}))
    jobs.sort(key=lambda j: -j.weight)  # longest first: the slow runs never wait for the quick ones
    return jobs, skipped


# -- running the jobs ---------------------------------------------------------------------------
def _trained_steps(run_dir: str) -> int:
    """The last ``timesteps`` in a run's progress.csv (0 if none yet)."""
    try:
        with open(Path(run_dir) / "progress.csv", "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 4096))
            last = f.read().decode(errors="ignore").strip().splitlines()[-1]
        return int(float(last.split(",")[0]))
    except (OSError, IndexError, ValueError):
        return 0


class _Progress:
    """One tqdm bar over the whole comparison, weighted by each job's estimated seconds."""

    def __init__(self, jobs: list[Job], skipped: int, enabled: bool):
        self.jobs = {j.key: j for j in jobs}
        self.total = sum(j.weight for j in jobs) or 1.0
        self.state: dict[str, dict[str, Any]] = {}
        self.finished: set[str] = set()
        self.bar = None
        if enabled:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=100.0, desc=f"compare: {len(jobs)} jobs ({skipped} reused)",
                            bar_format="{desc} {percentage:3.0f}%|{bar}| {elapsed}<{remaining} {postfix}",
                            dynamic_ncols=True, mininterval=1.0)

    def event(self, event: tuple) -> None:
        key, kind = event[0], event[1]
        st = self.state.setdefault(key, {"eval": 0.0})
        if kind == "eval":
            st["eval"] = event[2] / event[3]
        elif kind == "done":
            self.finished.add(key)

    def _fraction_done(self, job: Job) -> tuple[float, str]:
        if job.key in self.finished:
            return job.weight, ""
        st = self.state.get(job.key)
        if st is None:
            return 0.0, ""
        done = st["eval"] * job.eval_weight
        if "train_config" in job.payload:
            start = job.payload["start_steps"]
            left = max(job.payload["train_config"]["total_timesteps"] - start, 1)
            train_frac = min(1.0, max(0, _trained_steps(job.payload["run_dir"]) - start) / left)
            if st["eval"] > 0:
                train_frac = 1.0
            done += train_frac * job.train_weight
            what = f"eval {st['eval']:.0%}" if st["eval"] > 0 else f"train {train_frac:.0%}"
        else:
            what = f"eval {st['eval']:.0%}"
        return done, f"{job.key} {what}"

    def refresh(self) -> None:
        if self.bar is None:
            return
        done, running = 0.0, []
        for job in self.jobs.values():
            d, label = self._fraction_done(job)
            done += d
            if label:
                running.append(label)
        self.bar.n = round(100.0 * done / self.total, 1)
        self.bar.set_postfix_str(f"{len(self.finished)}/{len(self.jobs)} done; " + ", ".join(running),
                                 refresh=False)
        self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.refresh()
            self.bar.close()


def _run_jobs(jobs: list[Job], workers: int, progress: _Progress) -> None:
    if not jobs:
        return
    workers = min(workers, len(jobs))
    executor: Executor
    if workers == 1:
        events: Any = queue_module.Queue()
        executor = ThreadPoolExecutor(1, initializer=_init_worker, initargs=(events,))
    else:
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")  # no forked torch/OpenMP state in the children
        events = ctx.Queue()
        os.environ.setdefault("OMP_NUM_THREADS", "1")  # inherited by the spawned workers
        executor = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker, initargs=(events,))
    pending = {executor.submit(_train_and_evaluate if j.method in LEARNED else _evaluate_baseline, j)
               for j in jobs}
    try:
        while pending:
            finished, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            while True:
                try:
                    progress.event(events.get_nowait())
                except queue_module.Empty:
                    break
            for future in finished:
                progress.event((future.result(), "done"))  # re-raises a worker's error here
            progress.refresh()
    except BaseException:
        # stop the other worker too (an interrupted run resumes from its last checkpoint next time)
        processes = list((getattr(executor, "_processes", None) or {}).values())  # before shutdown drops them
        executor.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.terminate()
        raise
    executor.shutdown(wait=True)


# -- aggregation ----------------------------------------------------------------------------------
def training_wall_clock(run_dir: str | Path) -> float | None:
    """Seconds of training from ``progress.csv``'s ``time_s``, summed over a resumed run's segments."""
    from shared.viz.curves import read_progress

    t = read_progress(run_dir)["time_s"]
    t = t[~np.isnan(t)]
    if t.size == 0:
        return None
    restarts = np.flatnonzero(np.diff(t) < 0)  # time_s restarts from 0 when a run is resumed
    return float(t[restarts].sum() + t[-1])


def _mean_std(values: list) -> tuple[float | None, float | None]:
    vals = [float(v) for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    if not vals:
        return None, None
    return float(np.mean(vals)), (float(np.std(vals, ddof=1)) if len(vals) > 1 else None)  # no spread from one


def _aggregate(runs: list[dict[str, Any]], deterministic: bool) -> dict[str, Any]:
    """Mean and std over seeds; a deterministic method's std is 0 by construction, one seed's is None."""
    mean, std = {}, {}
    keys = [m.key for m in METRICS] + ["timesteps"]
    for k in keys:
        mean[k], std[k] = _mean_std([r["summary"].get(k) if k in r["summary"] else r.get(k) for r in runs])
        if deterministic and mean[k] is not None:
            std[k] = 0.0
    groups: dict[str, dict[str, Any]] = {}
    for g in runs[0]["groups"]:
        m, s = _mean_std([r["groups"].get(g, {}).get("success_rate") for r in runs])
        groups[g] = {"success_rate_mean": m, "success_rate_std": 0.0 if deterministic and m is not None else s}
    return {"mean": mean, "std": std, "groups": groups}


def collect_results(config: CompareConfig, out: Path, digest: str, suite: list) -> dict[str, Any]:
    """Read every cached evaluation and training run into the ``results.json`` structure."""
    methods: dict[str, Any] = {}
    for name in METHODS:
        learned = name in LEARNED
        seeds = config.seeds if (learned or name not in DETERMINISTIC) else (0,)
        runs = []
        for seed in seeds:
            key = f"{name}_s{seed}"
            record = _read_json(out / ("evals" if learned else "baselines") / f"{key}.json")
            if record is None or record.get("suite_sha256") != digest:
                raise ToolkitError(f"the evaluation of {key} is missing; run `arl compare` again with the "
                                   f"same --out to finish it")
            run: dict[str, Any] = {"seed": seed, "summary": record["summary"], "groups": record["groups"]}
            if learned:
                run_dir = out / "runs" / key
                run.update(run_dir=str(run_dir.relative_to(out)), timesteps=record["checkpoint_timesteps"],
                           train_time_s=training_wall_clock(run_dir))
                run["summary"] = {**run["summary"], "train_time_s": run["train_time_s"]}
            runs.append(run)
        methods[name] = {"label": LABELS[name], "kind": "learned" if learned else "baseline",
                         "n": len(runs), "deterministic": name in DETERMINISTIC, "runs": runs,
                         **_aggregate(runs, name in DETERMINISTIC)}
    groups = {}
    for s in suite:
        groups[s.group] = groups.get(s.group, 0) + 1
    first = train_config(config, "ppo", config.seeds[0])
    return {
        "stage": config.stage, "preset": config.preset, "seeds": list(config.seeds),
        "total_timesteps": first.total_timesteps,
        "curriculum": list(first.curriculum.levels) if config.curriculum else None,
        "suite": {"source": config.suite_file or f"default_suite({config.stage!r}, per_level={config.per_level}, "
                                                 f"seed={config.suite_seed})",
                  "scenarios": len(suite), "groups": groups, "sha256": digest},
        "env": evaluation_env_config(config).to_dict(),
        "methods": methods,
        "paper_table_1": PAPER_TABLE_1,
        "verdict": verdict(methods),
    }


def verdict(methods: dict[str, Any]) -> dict[str, Any]:
    """Who won on success rate, in numbers and in one honest paragraph."""
    rate = {k: v["mean"]["success_rate"] for k, v in methods.items()}
    spread = {k: v["std"]["success_rate"] or 0.0 for k, v in methods.items()}
    best_value = max(rate.values())
    best = [k for k, v in rate.items() if math.isclose(v, best_value, abs_tol=1e-9)]

    def pct(k):
        return f"{100 * rate[k]:.1f} ± {100 * spread[k]:.1f} %"

    names = ", ".join(LABELS[k] for k in best)
    lines = [f"Best success rate: {names} ({pct(best[0])})."]
    hybrid = "ppo-smdp-mpc"
    if hybrid in rate and hybrid not in best:
        beaten_by = [k for k in METHODS if k in rate and rate[k] > rate[hybrid]]
        kinds = ["baseline" if k in BASELINES else "learned method" for k in beaten_by]
        lines.append(f"The hybrid PPO+SMDP+MPC ({pct(hybrid)}) was beaten on success rate by "
                     + ", ".join(f"{LABELS[k]} ({kind}, {pct(k)})" for k, kind in zip(beaten_by, kinds)) + ".")
        if any(k in BASELINES for k in beaten_by):
            lines.append("So here a baseline that learns nothing beat the paper's full system.")
        within = [k for k in beaten_by if rate[k] - rate[hybrid] <= max(spread[k], spread[hybrid])]
        if within:
            lines.append("The gap to " + ", ".join(LABELS[k] for k in within)
                         + " is within one standard deviation over seeds.")
    elif hybrid in best and len(best) > 1:
        lines.append("The hybrid PPO+SMDP+MPC tied for the best success rate with "
                     + ", ".join(LABELS[k] for k in best if k != hybrid) + ", so no method won outright.")
    elif hybrid in best:
        lines.append("The hybrid PPO+SMDP+MPC won on success rate, as in the paper.")
    ordered = all(k in rate for k in LEARNED) and rate["ppo"] < rate["ppo-smdp"] < rate["ppo-smdp-mpc"]
    lines.append(("The paper's ordering PPO < PPO+SMDP < PPO+SMDP+MPC (Table I) "
                  + ("holds here" if ordered else "does not hold here"))
                 + " (" + ", ".join(f"{LABELS[k]} {100 * rate[k]:.1f} %" for k in LEARNED if k in rate) + ").")
    return {"best_success": best, "paper_order_reproduced": bool(ordered), "text": " ".join(lines)}


# -- writing ----------------------------------------------------------------------------------------
def _cell(mean, std, metric: Metric) -> str:
    if mean is None:
        return "-"
    d = metric.digits
    text = f"{mean * metric.scale:.{d}f}"
    if std is not None:
        text += f" ± {std * metric.scale:.{d}f}"
    return text


def _seeds_cell(m: dict[str, Any]) -> str:
    if m["deterministic"]:
        return "1 (deterministic)"
    if m["kind"] == "baseline":
        return f"{m['n']} (controller seeds)"
    return str(m["n"])


def format_table_md(results: dict[str, Any]) -> str:
    """``table.md``: the comparison table, the paper's Table I beside ours, per-level success, verdict."""
    methods = results["methods"]
    head = ["method", "seeds"] + [m.label for m in METRICS]
    lines = [f"# Comparison on stage {results['stage']} (preset {results['preset']}, "
             f"{results['total_timesteps']:,} training steps per run, seeds {' '.join(map(str, results['seeds']))})",
             "",
             f"Evaluation suite: {results['suite']['source']}, {results['suite']['scenarios']} scenarios "
             f"({', '.join(f'{g} {n}' for g, n in results['suite']['groups'].items())}); curriculum "
             + (f"levels {results['curriculum']}" if results["curriculum"] else "off") + ".",
             "Mean ± sample std over seeds (no ± with a single seed). mpc and greedy are deterministic (one "
             "evaluation, std 0 by construction); random's seeds are its controller seeds.",
             "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in methods.values():
        cells = [m["label"], _seeds_cell(m)] + [_cell(m["mean"].get(x.key), m["std"].get(x.key), x)
                                                for x in METRICS]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "## Verdict", "", results["verdict"]["text"], "",
              "## Paper Table I beside ours", "",
              "The paper's numbers come from the 3D PyBullet KUKA after 10M steps with its own reward weights; "
              "ours from this stage and preset, so only the ordering is comparable (average rewards are on "
              "different scales).", ""]
    table1 = [Metric("success_rate", "Success Rate (%)", 100.0, 1), Metric("average_reward", "Average Reward", 1.0, 1),
              Metric("episode_length", "Episode Length (steps)", 1.0, 1)]
    head = ["metric"] + [f"{LABELS[k]} {who}" for k in LEARNED for who in ("(paper)", "(ours)")]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for metric in table1:
        cells = [metric.label]
        for k in LEARNED:
            paper = PAPER_TABLE_1[k][metric.key] * metric.scale
            cells.append(f"{paper:g}")
            cells.append(_cell(methods[k]["mean"][metric.key], methods[k]["std"][metric.key], metric)
                         if k in methods else "-")
        lines.append("| " + " | ".join(cells) + " |")
    groups = list(results["suite"]["groups"])
    lines += ["", "## Success rate (%) per difficulty level", "",
              "| method | " + " | ".join(groups) + " |", "|" + "---|" * (len(groups) + 1)]
    pct = Metric("success_rate", "", 100.0, 0)
    for m in methods.values():
        cells = [_cell(m["groups"].get(g, {}).get("success_rate_mean"),
                       m["groups"].get(g, {}).get("success_rate_std"), pct) for g in groups]
        lines.append(f"| {m['label']} | " + " | ".join(cells) + " |")
    lines += ["", "Training wall-clock: progress.csv time_s (rollouts, updates, periodic evaluations), one "
              "worker process with one torch thread per run. MPC solve: median per MPC step in the evaluation.", ""]
    return "\n".join(lines)


def write_table_csv(results: dict[str, Any], path: Path) -> Path:
    fields = ["method", "label", "kind", "seeds"] + [f"{m.key}_{s}" for m in METRICS for s in ("mean", "std")]
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for name, m in results["methods"].items():
            row = {"method": name, "label": m["label"], "kind": m["kind"], "seeds": m["n"]}
            for x in METRICS:
                for s in ("mean", "std"):
                    v = m[s].get(x.key)
                    row[f"{x.key}_{s}"] = "" if v is None else f"{v:.6g}"
            writer.writerow(row)
    return path


def plot_comparison(results: dict[str, Any], path: Path) -> Path:
    """Fig. 5 style: one panel per metric, one bar per method, error bars = std over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = results["methods"]
    names = list(methods)
    panels = [m for m in METRICS if m.key != "mpc_solve_ms_median"]
    fig, axes = plt.subplots(2, 4, figsize=(15, 6.5))
    x = np.arange(len(names))
    for ax, metric in zip(axes.flat, panels):
        means = [methods[n]["mean"].get(metric.key) for n in names]
        stds = [methods[n]["std"].get(metric.key) for n in names]
        heights = [0.0 if v is None else v * metric.scale for v in means]
        errs = [0.0 if s is None else s * metric.scale for s in stds]
        bars = ax.bar(x, heights, yerr=errs, capsize=4, color=[COLORS[n] for n in names], alpha=0.85)
        for bar, v in zip(bars, means):
            if v is None:
                ax.annotate("n/a", (bar.get_x() + bar.get_width() / 2, 0), ha="center", va="bottom", fontsize=7)
        if metric.key in ("success_rate", "episode_length"):
            px = [names.index(k) for k in LEARNED if k in names]
            py = [PAPER_TABLE_1[k][metric.key] * metric.scale for k in LEARNED if k in names]
            ax.scatter(px, py, marker="x", color="black", zorder=3, label="paper Table I")
            ax.legend(fontsize=7, loc="best")
        ax.set_xticks(x)
        ax.set_xticklabels([LABELS[n] for n in names], rotation=35, ha="right", fontsize=8)
        ax.set_title(metric.label, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"Methods on stage {results['stage']} ({results['preset']} preset, "
                 f"{len(results['seeds'])} seed(s), {results['suite']['scenarios']} scenarios): mean ± std over seeds",
                 fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_compare_curves(results: dict[str, Any], out: Path, path: Path, smoothing: float = 0.8) -> Path:
    """Figs. 6-9 style: per learned method, each seed's smoothed training return over its raw band.

    Second row: the rolling training success rate with training's periodic
    evaluations as dots. Dotted verticals: curriculum promotions.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.colors as mcolors
    import matplotlib.pyplot as plt

    from shared.viz.curves import draw_level_changes, read_progress, smooth

    learned = [k for k in LEARNED if k in results["methods"]]
    fig, axes = plt.subplots(2, len(learned), figsize=(5 * len(learned), 7), sharex=True, squeeze=False)
    for col, name in enumerate(learned):
        base = np.array(mcolors.to_rgb(COLORS[name]))
        runs = results["methods"][name]["runs"]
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
        axes[0, col].set_title(f"{LABELS[name]}: training return", fontsize=10)
        axes[1, col].set_title(f"{LABELS[name]}: success (line: rolling, dots: validation)", fontsize=10)
        axes[1, col].set_xlabel("timesteps")
        axes[1, col].set_ylim(-0.05, 1.05)
        for row in range(2):
            axes[row, col].grid(alpha=0.3)
        axes[0, col].legend(fontsize=8, loc="best")
    axes[0, 0].set_ylabel("mean return of the last 20 episodes")
    axes[1, 0].set_ylabel("success rate")
    ymin = min(ax.get_ylim()[0] for ax in axes[0])
    ymax = max(ax.get_ylim()[1] for ax in axes[0])
    for ax in axes[0]:
        ax.set_ylim(ymin, ymax)  # one scale, so the panels compare at a glance
    fig.suptitle("Learning curves (smoothed line over the raw band; dotted: curriculum level changes)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# -- the whole job -------------------------------------------------------------------------------------
def run_comparison(config: CompareConfig, out_dir: str | Path, progress: bool = True) -> dict[str, Any]:
    """Train, evaluate and tabulate everything into ``out_dir``; returns the results.json content."""
    from shared.task.scenario import save_suite

    t0 = time.perf_counter()
    out = Path(out_dir)
    suite = comparison_suite(config)
    for algo in LEARNED:  # an unknown preset or stage fails here, before any work starts
        train_config(config, algo, config.seeds[0])
    out.mkdir(parents=True, exist_ok=True)
    digest = suite_hash(suite)
    suite_path = out / "suite.json"
    save_suite(suite, suite_path)
    jobs, skipped = plan_jobs(config, out, suite_path, digest)
    bar = _Progress(jobs, skipped, progress)
    try:
        _run_jobs(jobs, config.workers, bar)
    finally:
        bar.close()
    results = collect_results(config, out, digest, suite)
    results["jobs_run"], results["jobs_reused"] = len(jobs), skipped
    results["wall_clock_s"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(results, indent=1, default=float) + "\n")
    (out / "table.md").write_text(format_table_md(results))
    write_table_csv(results, out / "table.csv")
    plot_comparison(results, out / "comparison.png")
    plot_compare_curves(results, out, out / "learning_curves.png")
    return results


def config_from_args(args) -> CompareConfig:
    """The CompareConfig of ``arl compare``'s arguments."""
    return CompareConfig(stage=args.stage, preset=args.preset, seeds=tuple(args.seeds), timesteps=args.timesteps,
                         suite_file=args.suite, per_level=args.per_level, suite_seed=args.suite_seed,
                         curriculum=not args.no_curriculum, workers=args.workers,
                         train_overrides=dict(parse_override(o) for o in args.override or ()))


def run_compare(args) -> dict[str, Any]:
    """``arl compare``: run the comparison described by the parsed arguments (the CLI prints)."""
    return run_comparison(config_from_args(args), args.out, progress=True)
