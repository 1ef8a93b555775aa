"""The paper's comparison (section VI: Table I, Figs. 5-9) as one resumable experiment: ``arl compare``.

Background
----------
The paper trains PPO, PPO+SMDP and PPO+SMDP+MPC and reports four metrics
(success rate, average reward, episode length, goal distance of unsuccessful
episodes; Table I, Fig. 5) and one learning curve per method (Figs. 6-9).
This module repeats that experiment on a toolkit stage: the three learned
methods get identical budgets, seeds, curriculum and evaluation suite, and the
baselines the paper does not report -- ``mpc`` (the MPC alone), ``greedy``
(straight line, no avoidance) and ``random`` -- are evaluated on the same
seeded suite, so a reader can see whether learning helped at all.

What the pieces are::

    arl.shared.experiments.compare    this file: CompareConfig, what is trained and evaluated (the jobs)
    arl.shared.experiments.scheduler  running the jobs: local process pool or Ray tasks
    arl.shared.experiments.report     interval estimates, verdict, table.md / table.csv
    arl.shared.viz.comparison         comparison.png (Fig. 5) and learning_curves.png (Figs. 6-9)

Outputs of ``run_comparison(config, DIR)``::

    DIR/suite.json                     the evaluation suite actually used
    DIR/runs/<algo>_s<seed>/           one training run each (see arl.shared.runs.training)
    DIR/evals/<algo>_s<seed>.json      that run's evaluation on the suite (cached)
    DIR/baselines/<name>_s<seed>.json  baseline evaluations (cached)
    DIR/results.json                   everything below, per run and aggregated
    DIR/table.md, DIR/table.csv        one row per method: mean [95 % CI], IQM, per scene kind, budget
    DIR/comparison.png                 Fig. 5 style: one bar group per metric, interval error bars
    DIR/learning_curves.png            Figs. 6-9 style: one panel per learned method

The four result files are written together at the end (each to a temporary
name first), so a failed or interrupted sweep leaves the previous set intact
and never a half-written one.

Choices where the paper is silent
---------------------------------
* **Intervals.** Mean and interquartile mean with 95 % stratified bootstrap
  intervals over runs (seeds) and scenarios; see :mod:`arl.shared.experiments.report`.
  A learned method's seed seeds its training; ``random``'s is its controller
  seed; ``mpc`` and ``greedy`` are deterministic, so they are evaluated once
  and their interval is over scenarios only.
* **Seeds.** Five by default (0-4): with three, a stratified bootstrap over
  seeds has only ten distinct resamples of a scenario's runs.
* **Suite.** By default ``default_suite(stage, per_level=10, seed=0)``: ten
  scenarios of every difficulty level, including levels the ``quick`` preset's
  curriculum never reaches, because the paper's claims are about dynamic
  obstacles. ``arl suite --stage 2d -n 10 --seed 0`` writes the same suite.
  ``table.md`` breaks the success rate down per scene kind.
* **Env settings of the evaluation.** The preset's env config (reward weights,
  observation layout, speed) with each scenario's own ``max_steps``, for
  learned agents and baselines alike, so average rewards are comparable.
* **Budget.** Every learner is asked for the same ``total_timesteps``; the
  table shows the steps each run actually trained (its progress.csv) and its
  training wall-clock.
* **Winner.** "Better" only where the intervals of the means separate; the
  verdict says "not distinguishable" otherwise, even when a baseline is involved.

Resuming and scheduling
-----------------------
A run whose checkpoint has reached the budget and whose ``eval.json`` exists
is reused; one with a checkpoint short of it is resumed
(``train(..., resume=True)``); one interrupted before its first checkpoint is
started again. Evaluations are cached with the suite's hash, the env settings
and the checkpoint's step count, so they are redone only when one changes.
A resumed run continues its checkpoint's weights, optimiser and RNG state but
restarts its env episodes there, so it is not bit-identical to an
uninterrupted run: ``table.md`` marks it (``resumed`` in the runs column, and
the step in its Provenance section) and ``results.json`` lists the steps
(``resumed_at``).

This state lives in ``DIR``, so a sweep interrupted on one backend resumes on
either. Jobs are sorted longest first, so the slow PPO+SMDP+MPC runs (its MPC
solves ~3 ms per step) start at once and the short ones fill the gaps.

Results tied to the code that made them
---------------------------------------
Every evaluation records the code fingerprint of the worker that made it,
and every run directory the code of each training segment
(:mod:`arl.shared.runs.provenance`). A finished row made by other code (other
sources, or a run made before fingerprints existed) is never reused
silently: it is trained and evaluated again, or, with ``reuse_stale``
(``arl compare --reuse-stale``), reused and marked ``stale`` in ``table.md``
and ``results.json``.

Adding a baseline row
---------------------
``BASELINES`` lists the rows in table order; a name shows up only when the
controller registry (:mod:`arl.shared.runs.registry`) knows it. The ``planner``
row is there already: registering a controller named ``planner`` (seeded,
``make_controller("planner", dim, seed=...)``) makes it one row per seed.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from arl.shared.config import apply_overrides, config_from_dict, config_to_dict, require
from arl.shared.errors import ToolkitError
from arl.shared.experiments import report
from arl.shared.experiments.scheduler import (
    Job,
    RaySession,
    check_job_settings,
    emit,
    run_jobs,
)
from arl.shared.runs.provenance import (
    code_fingerprint,
    machine_fingerprint,
    read_run_provenance,
    resumed_at,
    same_code,
)

LEARNED = ("ppo", "ppo-smdp", "ppo-smdp-mpc")
#: baseline rows in table order; a row appears when the controller registry has the name
BASELINES = ("planner", "mpc", "greedy", "random")
METHODS = LEARNED + BASELINES
#: evaluated once (same actions every time); the other baselines once per seed, as controller seed
DETERMINISTIC = ("mpc", "greedy")
LABELS = {"ppo": "PPO", "ppo-smdp": "PPO+SMDP", "ppo-smdp-mpc": "PPO+SMDP+MPC", "planner": "planner",
          "mpc": "MPC alone", "greedy": "greedy", "random": "random"}
#: TrainConfig fields a comparison sets itself (per method and seed), so ``--set`` may not
_FIXED_FIELDS = ("algo", "stage", "seed", "env_id")

#: rough cost model for the progress bar and the longest-first schedule (one thread on a 2-core AMD EPYC)
_TRAIN_STEPS_PER_S = {"ppo": 2500.0, "ppo-smdp": 2000.0, "ppo-smdp-mpc": 230.0}
_EVAL_S_PER_EPISODE = {"ppo": 0.01, "ppo-smdp": 0.02, "ppo-smdp-mpc": 0.3, "planner": 0.5, "mpc": 0.15,
                       "greedy": 0.005, "random": 0.01}


def registered_methods() -> tuple[str, ...]:
    """Every row a comparison can have now: the learned methods and the registered baselines."""
    from arl.shared.runs.registry import CONTROLLERS

    return LEARNED + tuple(b for b in BASELINES if b in CONTROLLERS)


@dataclass
class CompareConfig:
    """One comparison: which stage, preset, seeds, suite, rows, and where the jobs run."""

    stage: str = "2d"
    """Stage the agents train and are evaluated on."""
    preset: str = "quick"
    """Training preset of every learned method (arl.shared.runs.config.PRESETS)."""
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    """Training seeds of the learned methods, controller seeds of ``random`` (and ``planner``)."""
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
    methods: tuple[str, ...] = ()
    """Rows to run, in table order; empty: every learned method and every registered baseline."""
    overrides: tuple[str, ...] = ()
    """``KEY=VALUE`` assignments for every learned method's TrainConfig (``arl.shared.config.apply_overrides``)."""
    backend: str = "local"
    """"local" (a process pool on this machine) or "ray" (Ray tasks)."""
    address: str | None = None
    """Ray cluster to join (``HOST:PORT``, ``ray://HOST:PORT`` or ``auto``); None starts a local Ray."""
    workers: int = 2
    """Jobs at once: local processes (1: in this process), or the CPUs of a local Ray instance."""
    bootstrap_reps: int = 10_000
    """Bootstrap replicates of every interval."""
    confidence: float = 0.95
    """Coverage of the intervals."""
    bootstrap_seed: int = 0
    """Seed of the bootstrap (each method's stream is fixed by its name and this seed)."""
    reuse_stale: bool = False
    """Reuse finished rows made by other code (marked ``stale``) instead of running them again."""

    def __post_init__(self):
        self.seeds = tuple(int(s) for s in self.seeds)
        self.methods = tuple(self.methods)
        self.overrides = tuple(self.overrides)
        require(bool(self.seeds), "--seeds", "needs at least one seed")
        require(len(set(self.seeds)) == len(self.seeds), "--seeds",
                f"has duplicates: {' '.join(map(str, self.seeds))}")
        require(self.timesteps is None or self.timesteps >= 1, "--timesteps", f"must be >= 1, got {self.timesteps}")
        check_job_settings(self)
        require(self.per_level >= 1, "--per-level", f"must be >= 1, got {self.per_level}")
        unknown = [m for m in self.methods if m not in METHODS]
        require(not unknown, "--methods", f"has unknown {' '.join(unknown)}; known: {', '.join(METHODS)}")
        require(len(set(self.methods)) == len(self.methods), "--methods", "has duplicates")
        for text in self.overrides:
            key = text.partition("=")[0]
            require(key not in _FIXED_FIELDS, "--set", f"{text!r}: the comparison sets {key} itself "
                    f"({'use --seeds' if key == 'seed' else 'per method'})")

    def rows(self) -> tuple[str, ...]:
        """The methods of this comparison in table order (a planner row only once it is registered)."""
        available = registered_methods()
        if not self.methods:
            return available
        missing = [m for m in self.methods if m not in available]
        if missing:
            raise ToolkitError(f"--methods {' '.join(missing)}: no controller of that name is registered "
                               "(arl.shared.runs.registry.register_controller)")
        return tuple(m for m in METHODS if m in self.methods)


# -- what is compared -----------------------------------------------------------------------
def train_config(config: CompareConfig, algo: str, seed: int):
    """The TrainConfig of one learned method and seed: the preset, the budget, the curriculum, ``--set``."""
    from arl.shared.runs.config import make_preset

    train_cfg = make_preset(config.preset, algo, config.stage, seed=seed, total_timesteps=config.timesteps)
    if not config.curriculum:
        train_cfg = replace(train_cfg, curriculum=replace(train_cfg.curriculum, enabled=False))
    return apply_overrides(train_cfg, list(config.overrides), where="--set")


def evaluation_env_config(config: CompareConfig):
    """The env settings every method is evaluated with: the preset's, each scenario's own max_steps."""
    return replace(train_config(config, "ppo", config.seeds[0]).env, max_steps=None)


def comparison_suite(config: CompareConfig) -> list:
    """The suite every method is evaluated on (``--suite FILE`` or the seeded default suite)."""
    from arl.shared.task.scenario import load_suite_for_stage
    from arl.shared.task.suites import default_suite

    if config.suite_file:
        return load_suite_for_stage(config.suite_file, config.stage)
    return default_suite(config.stage, per_level=config.per_level, seed=config.suite_seed)


def suite_hash(suite: list) -> str:
    text = json.dumps([s.to_dict() for s in suite], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _plain(data: Any) -> Any:
    """``data`` as it reads back from a JSON file (tuples become lists, keys strings)."""
    return json.loads(json.dumps(data))


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


# -- the jobs (run in a worker: a spawned process, this process, or a Ray task) ----------------------
def _check_visible(payload: dict[str, Any]) -> None:
    if not Path(payload["suite_path"]).exists():
        raise ToolkitError(f"{payload['suite_path']} is not visible on worker {os.uname().nodename}: "
                           "--out must be on a file system every Ray node sees")


def _evaluate_into(controller, payload: dict[str, Any], key: str, extra: dict[str, Any]) -> dict[str, Any]:
    from arl.shared.runs.evaluation import evaluate
    from arl.shared.task.env import EnvConfig
    from arl.shared.task.scenario import load_suite

    suite = load_suite(payload["suite_path"])
    n = len(suite)
    t0 = time.perf_counter()
    results = evaluate(controller, suite, config_from_dict(EnvConfig, payload["env"], f"compare job {key}"),
                       payload["stage"], progress=lambda i: emit(key, "eval", i + 1, n))
    record = {"key": key, "suite_sha256": payload["suite_sha256"], "env": payload["env"],
              "eval_time_s": time.perf_counter() - t0, "code": code_fingerprint(),
              "machine": machine_fingerprint(), **extra, **results}
    path = Path(payload["eval_path"])
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=1, default=float) + "\n")
    tmp.replace(path)  # atomic: an interrupted job never leaves a half-written evaluation
    return record


def train_and_evaluate(job: Job) -> str:
    """Job: bring the run to its budget (reuse, resume or start) and evaluate it on the suite."""
    from arl.shared.runs.agents import make_policy_controller
    from arl.shared.runs.checkpoints import read_checkpoint
    from arl.shared.runs.config import TrainConfig
    from arl.shared.runs.training import train

    p = job.payload
    _check_visible(p)
    emit(job.key, "start")
    run = Path(p["run_dir"])
    config = config_from_dict(TrainConfig, p["train_config"], f"compare job {job.key}")
    if p["status"] == "new":
        if run.exists():
            shutil.rmtree(run)  # interrupted before its first checkpoint: nothing to keep
        train(config, run, resume=False, progress=False)
    elif p["status"] == "resume":
        train(config, run, resume=True, progress=False)
    steps = int(read_checkpoint(run)["timesteps"])
    _evaluate_into(make_policy_controller(run, job.method), p, job.key, {"checkpoint_timesteps": steps})
    emit(job.key, "done")
    return job.key


def evaluate_baseline(job: Job) -> str:
    """Job: evaluate one baseline controller on the suite."""
    from arl.shared.runs.registry import make_controller
    from arl.shared.world.stages import get_stage

    _check_visible(job.payload)
    emit(job.key, "start")
    controller = make_controller(job.method, get_stage(job.payload["stage"]).dim, seed=job.seed)
    _evaluate_into(controller, job.payload, job.key, {"controller_seed": job.seed})
    emit(job.key, "done")
    return job.key


# -- planning ---------------------------------------------------------------------------------------
def _run_status(run: Path, train_cfg) -> tuple[str, int]:
    """``("new" | "resume" | "done", checkpoint timesteps)`` of a run directory for this config."""
    from arl.shared.runs.checkpoints import read_checkpoint

    if not (run / "checkpoints" / "latest.pt").exists():
        return "new", 0
    from arl.shared.runs.config import TrainConfig

    saved = _read_json(run / "config.json") or {}
    try:  # through the dataclasses, so that a field added since (at its default) is no difference
        saved = _plain(config_to_dict(config_from_dict(TrainConfig, saved, str(run / "config.json"))))
    except ToolkitError:
        pass  # an unreadable config is compared as written, and differs
    wanted = _plain(config_to_dict(train_cfg))
    saved_total = saved.pop("total_timesteps", None)
    wanted.pop("total_timesteps")
    if json.dumps(saved, sort_keys=True) != json.dumps(wanted, sort_keys=True):
        changed = sorted(k for k in set(saved) | set(wanted) if saved.get(k) != wanted.get(k))
        raise ToolkitError(f"{run} was trained with another config (differs in {', '.join(changed)}); "
                           "use another --out or delete that run")
    if saved_total is not None and saved_total > train_cfg.total_timesteps:
        raise ToolkitError(f"{run} holds a run of {saved_total} steps, more than the {train_cfg.total_timesteps} "
                           f"asked for; pass --timesteps {saved_total} or use another --out")
    steps = int(read_checkpoint(run)["timesteps"])
    evaluated = (run / "eval.json").exists() or train_cfg.eval_episodes == 0  # training's own final evaluation
    if steps >= train_cfg.total_timesteps and evaluated:
        return "done", steps
    return "resume", steps


def _baseline_seeds(config: CompareConfig, name: str) -> tuple[int, ...]:
    return (0,) if name in DETERMINISTIC else config.seeds


def run_made_by_this_code(run: Path, current: dict[str, Any] | None = None) -> bool:
    """True when every training segment of ``run`` ran this code (a run without provenance.json never did)."""
    current = current or code_fingerprint()
    segments = (read_run_provenance(run) or {}).get("segments") or []
    return bool(segments) and all(same_code(s.get("code"), current) for s in segments)


def plan_jobs(config: CompareConfig, out: Path, suite_path: Path, digest: str) -> tuple[list[Job], int]:
    """Every job still to do, longest first; also how many were skipped (finished and cached).

    A finished row made by other code is a job again (its run trained from the
    start), unless ``config.reuse_stale``.
    """
    env = _plain(config_to_dict(evaluation_env_config(config)))
    n_scenarios = len(json.loads(suite_path.read_text()))
    common = {"suite_path": str(suite_path), "suite_sha256": digest, "env": env, "stage": config.stage}
    current = code_fingerprint()
    jobs, skipped = [], 0
    for name in config.rows():
        learned = name in LEARNED
        for seed in (config.seeds if learned else _baseline_seeds(config, name)):
            key = f"{name}_s{seed}"
            eval_path = out / ("evals" if learned else "baselines") / f"{key}.json"
            cached = _read_json(eval_path)
            fresh = cached is not None and cached.get("suite_sha256") == digest and cached.get("env") == env
            same = fresh and same_code(cached.get("code"), current)
            eval_s = n_scenarios * _EVAL_S_PER_EPISODE.get(name, 0.1)
            if not learned:
                if same or (fresh and config.reuse_stale):
                    skipped += 1
                    continue
                jobs.append(Job(key, name, seed, evaluate_baseline, 0.0, eval_s,
                                {**common, "eval_path": str(eval_path)}))
                continue
            run = out / "runs" / key
            train_cfg = train_config(config, name, seed)
            status, steps = _run_status(run, train_cfg)
            if status != "new" and not config.reuse_stale and not run_made_by_this_code(run, current):
                status, steps = "new", 0  # trained (in part) by other code: train it again from the start
            finished = status == "done" and fresh and cached.get("checkpoint_timesteps") == steps
            if finished and (same or config.reuse_stale):
                skipped += 1
                continue
            start = steps if status != "new" else 0
            train_s = max(train_cfg.total_timesteps - start, 0) / _TRAIN_STEPS_PER_S.get(name, 1000.0)
            jobs.append(Job(key, name, seed, train_and_evaluate, train_s, eval_s, {
                **common, "run_dir": str(run), "eval_path": str(eval_path), "status": status,
                "start_steps": start, "total_timesteps": train_cfg.total_timesteps,
                "train_config": _plain(config_to_dict(train_cfg))}))
    jobs.sort(key=lambda j: -j.weight)  # longest first: the slow runs never wait for the quick ones
    return jobs, skipped


# -- aggregation ------------------------------------------------------------------------------------
def _run_budget(run_dir: Path) -> dict[str, Any]:
    """Steps trained (progress.csv's last ``timesteps``) and training wall-clock of one run."""
    from arl.shared.viz.curves import read_progress

    data = read_progress(run_dir)
    return {"steps_trained": int(data["timesteps"][-1]), "train_time_s": report.training_wall_clock(data["time_s"])}


def collect_results(config: CompareConfig, out: Path, digest: str, suite: list) -> dict[str, Any]:
    """Read every cached evaluation and training run into the ``results.json`` structure."""
    methods: dict[str, Any] = {}
    current = code_fingerprint()
    for name in config.rows():
        learned = name in LEARNED
        records, runs = [], []
        for seed in (config.seeds if learned else _baseline_seeds(config, name)):
            key = f"{name}_s{seed}"
            record = _read_json(out / ("evals" if learned else "baselines") / f"{key}.json")
            if record is None or record.get("suite_sha256") != digest:
                raise ToolkitError(f"the evaluation of {key} is missing; run `arl compare` again with the "
                                   f"same --out to finish it")
            records.append(record)
            run: dict[str, Any] = {"seed": seed, "summary": record["summary"], "groups": record["groups"],
                                   "eval_time_s": record.get("eval_time_s"),
                                   **{k: record["summary"].get(k) for k in report.TIMING_KEYS},
                                   "code": record.get("code"), "stale": not same_code(record.get("code"), current)}
            if learned:
                run_dir = out / "runs" / key
                provenance = read_run_provenance(run_dir)
                run.update(run_dir=str(run_dir.relative_to(out)), checkpoint_timesteps=record["checkpoint_timesteps"],
                           **_run_budget(run_dir), trained_by=[s.get("code") for s in (provenance or {}).get("segments", [])],
                           resumed_at=resumed_at(provenance))
                run["stale"] = run["stale"] or not run_made_by_this_code(run_dir, current)
            runs.append(run)
        estimates = report.interval_estimates(records, name, config.bootstrap_reps, config.confidence,
                                              config.bootstrap_seed)
        methods[name] = {"label": LABELS.get(name, name), "kind": "learned" if learned else "baseline",
                         "n": len(runs), "deterministic": name in DETERMINISTIC, "runs": runs,
                         "stale_seeds": [r["seed"] for r in runs if r["stale"]],
                         "resumed_seeds": [r["seed"] for r in runs if r.get("resumed_at")],
                         "estimates": estimates["overall"], "kinds": estimates["kinds"]}
    first = train_config(config, "ppo", config.seeds[0])
    return {
        "stage": config.stage, "preset": config.preset, "seeds": list(config.seeds),
        "total_timesteps": first.total_timesteps,
        "curriculum": list(first.curriculum.levels) if config.curriculum else None,
        "overrides": list(config.overrides),
        "suite": {"source": config.suite_file or f"default_suite({config.stage!r}, per_level={config.per_level}, "
                                                 f"seed={config.suite_seed})",
                  "scenarios": len(suite), "groups": report.group_counts([s.group for s in suite]),
                  "sha256": digest},
        "env": _plain(config_to_dict(evaluation_env_config(config))),
        "bootstrap": {"reps": config.bootstrap_reps, "confidence": config.confidence, "seed": config.bootstrap_seed,
                      "method": "stratified bootstrap over scenarios and runs (runs within each scenario; rliable, task_bootstrap=True), "
                                "percentile interval"},
        "metrics": [{"key": m.key, "label": m.label, "scale": m.scale, "digits": m.digits} for m in report.METRICS],
        "methods": methods,
        "paper_table_1": report.PAPER_TABLE_1,
        "verdict": report.verdict(methods),
        "code": current,
        "machine": machine_fingerprint(),
        "reuse_stale": config.reuse_stale,
    }


def _write_outputs(results: dict[str, Any], out: Path) -> None:
    """results.json, table.md, table.csv and the two figures, each to a temporary name, then all renamed."""
    from arl.shared.viz.comparison import plot_compare_curves, plot_comparison

    staged: list[tuple[Path, Path]] = []

    def stage(name: str) -> Path:
        final = out / name
        tmp = final.with_name(f".{final.stem}.partial{final.suffix}")
        staged.append((tmp, final))
        return tmp

    try:
        stage("results.json").write_text(json.dumps(results, indent=1, default=float) + "\n")
        stage("table.md").write_text(report.format_table_md(results))
        report.write_table_csv(results, stage("table.csv"))
        plot_comparison(results, stage("comparison.png"))
        plot_compare_curves(results, out, stage("learning_curves.png"))
    except BaseException:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
        raise
    for tmp, final in staged:
        tmp.replace(final)


# -- the whole experiment ---------------------------------------------------------------------------
def run_comparison(config: CompareConfig, out_dir: str | Path, progress: bool = True) -> dict[str, Any]:
    """Train, evaluate and tabulate everything into ``out_dir``; returns the results.json content.

    Every check that can fail on bad input (suite, preset, ``--set``, the Ray
    connection) runs before anything is written.
    """
    from arl.shared.task.scenario import save_suite

    t0 = time.perf_counter()
    out = Path(out_dir)
    suite = comparison_suite(config)
    rows = config.rows()
    for algo in (m for m in rows if m in LEARNED):  # an unknown preset, stage or --set key fails here
        train_config(config, algo, config.seeds[0])
    session = RaySession(config.address, config.workers) if config.backend == "ray" else None
    try:
        out.mkdir(parents=True, exist_ok=True)
        digest = suite_hash(suite)
        suite_path = out / "suite.json"
        save_suite(suite, suite_path)
        jobs, skipped = plan_jobs(config, out, suite_path, digest)
        run_jobs(jobs, config.backend, config.workers, session, skipped, progress)
    finally:
        if session is not None:
            session.close()
    results = collect_results(config, out, digest, suite)
    results["backend"] = config.backend
    results["jobs_run"], results["jobs_reused"] = len(jobs), skipped
    results["wall_clock_s"] = time.perf_counter() - t0
    _write_outputs(results, out)
    return results


def config_from_args(args) -> CompareConfig:
    """The CompareConfig of ``arl compare``'s arguments (``--override`` is the old name of ``--set``)."""
    assignments = [*(args.set or ()), *(getattr(args, "override", None) or ())]
    return CompareConfig(stage=args.stage, preset=args.preset, seeds=tuple(args.seeds), timesteps=args.timesteps,
                         suite_file=args.suite, per_level=args.per_level, suite_seed=args.suite_seed,
                         curriculum=not args.no_curriculum, methods=tuple(args.methods or ()),
                         overrides=tuple(assignments), backend=args.backend, address=args.address,
                         workers=args.workers, reuse_stale=bool(getattr(args, "reuse_stale", False)))


def run_compare(args) -> dict[str, Any]:
    """``arl compare``: run the comparison described by the parsed arguments (the CLI prints)."""
    return run_comparison(config_from_args(args), args.out, progress=True)
