"""A robustness sweep: every controller across perturbation levels on one suite (``arl robustness``).

Background
----------
The paper names the gap between simulation and reality as its first
limitation. This experiment asks how each method fares as the simulator gets
less perfect: every controller is evaluated on the same suite at every level
of :data:`arl.shared.world.perturbation.PERTURBATION_LEVELS`, each episode
reset with its scenario's seed, so a level perturbs an episode the same way
for every controller (the same noise draws, the same obstacle paths but for
pursuers, which follow the arm).

What the pieces are::

    arl.shared.experiments.robustness   this file: the jobs (one per controller and level), the table
    arl.shared.experiments.scheduler    running them: a local process pool or Ray tasks, as arl compare
    arl.shared.experiments.report       the stratified bootstrap behind every interval
    arl.shared.viz.robustness           robustness.png: rate against level, one curve per controller

Outputs of ``run_robustness(config, DIR)``::

    DIR/suite.json                       the suite evaluated
    DIR/evals/<controller>_<level>.json  one evaluation each (``arl.shared.runs.evaluation.evaluate``), cached;
                                         ``<controller>_<level>_d<k>.json`` the further draws (``--draws``)
    DIR/results.json                     everything below, with the level table and the machine
    DIR/table.md, DIR/table.csv          success and collision rate per controller and level, 95 % intervals
    DIR/robustness.png                   the two rates against level, intervals shaded

Choices
-------
* **Env settings.** The default ``EnvConfig``, or with ``--checkpoint`` the
  env its agent trained in (observation layout, reward weights), each
  scenario's own ``max_steps``, for every controller alike; the level replaces
  the perturbation (a randomised training's ``randomize`` does not apply), and
  ``--set`` assignments (``perturb.obstacle_noise=0.02``) apply at every level.
* **Intervals.** One run per (controller, level) and draw: the interval is
  over scenarios and, with ``--draws N``, the N draws of each scenario's
  perturbation resampled within it, as ``arl compare`` resamples seeds
  (:func:`arl.shared.experiments.report.stratified_bootstrap`). One draw of a
  60-scene suite moves a rate by whole scenes: a scene the controller solves
  only now and then counts as 0 or 1 by the luck of its one draw, so the gap
  between two levels carries that luck twice. More draws average it out
  (``PerturbConfig.draw``: the same scene seen through independent noise and
  obstacle motion); an unperturbed level is one draw, as it is the same every time.
* **Caching.** An evaluation is reused only when its inputs are the same: the
  suite's hash, the env settings, the controller and its seed, the
  checkpoint file's hash, and the code (a hash of every source file of
  ``arl.shared`` and of the stage's package). Anything else re-runs it.
* **Seeds.** ``random`` and ``planner`` take the controller seed ``--seed``;
  ``mpc`` and ``greedy`` are deterministic given the scenario.
"""

from __future__ import annotations

import csv
import hashlib
import importlib
import json
import os
import platform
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
from arl.shared.world.perturbation import LEVEL_NAMES, PERTURBATION_LEVELS

#: the controllers that need ``--checkpoint``
LEARNED = ("ppo", "ppo-smdp", "ppo-smdp-mpc")
LABELS = {"ppo": "PPO", "ppo-smdp": "PPO+SMDP", "ppo-smdp-mpc": "PPO+SMDP+MPC", "planner": "planner",
          "mpc": "MPC alone", "greedy": "greedy", "random": "random", "hold": "hold"}
#: rough seconds per episode, for the longest-first schedule and the progress bar
_EVAL_S_PER_EPISODE = {"ppo-smdp-mpc": 0.4, "planner": 0.6, "mpc": 0.3, "greedy": 0.01, "random": 0.02}
#: the interval estimates the table reports
RATES = ("success_rate", "collision_rate")


@dataclass
class RobustnessConfig:
    """One sweep: which stage, controllers, levels and suite, and where the jobs run."""

    stage: str = "2d"
    """Stage the controllers run on."""
    controllers: tuple[str, ...] = ("mpc", "greedy", "planner", "random")
    """Controllers, in table order (registry names; a learned one needs ``checkpoint``)."""
    checkpoint: str | None = None
    """Checkpoint (file or run directory) of the learned controller(s) named."""
    levels: tuple[str, ...] = LEVEL_NAMES
    """Perturbation levels, in plot order."""
    suite_file: str | None = None
    """JSON suite to evaluate on; None: the stage's held-out suite."""
    seed: int = 0
    """Controller seed of the seeded controllers (random, planner)."""
    draws: int = 1
    """Draws of every perturbed level's random streams (``PerturbConfig.draw`` 0..draws-1), each one
    evaluation of the whole suite; an unperturbed level is evaluated once."""
    overrides: tuple[str, ...] = ()
    """``KEY=VALUE`` assignments to the EnvConfig of every level (e.g. ``perturb.filter_accel=1.0``)."""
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
    """Seed of the bootstrap (each controller and level's stream is fixed by their names and this seed)."""

    def __post_init__(self):
        from arl.shared.runs.registry import controller_names

        self.controllers, self.levels, self.overrides = tuple(self.controllers), tuple(self.levels), tuple(self.overrides)
        require(bool(self.controllers), "--controllers", "needs at least one controller")
        unknown = [c for c in self.controllers if c not in controller_names()]
        require(not unknown, "--controllers", f"has unknown {' '.join(unknown)}; known: {', '.join(controller_names())}")
        require(len(set(self.controllers)) == len(self.controllers), "--controllers", "has duplicates")
        learned = [c for c in self.controllers if c in LEARNED]
        require(not learned or self.checkpoint is not None, "--controllers",
                f"{' '.join(learned)} needs --checkpoint PATH (a run directory or .pt file)")
        require(bool(self.levels), "--levels", "needs at least one level")
        bad = [level for level in self.levels if level not in PERTURBATION_LEVELS]
        require(not bad, "--levels", f"has unknown level(s) {' '.join(bad)}; known: {' '.join(LEVEL_NAMES)}")
        require(len(set(self.levels)) == len(self.levels), "--levels", "has duplicates")
        require(isinstance(self.draws, int) and 1 <= self.draws <= 100, "--draws",
                f"must be a whole number from 1 to 100, got {self.draws!r}")
        check_job_settings(self)


# -- what is evaluated ---------------------------------------------------------------------------
def code_fingerprint(stage: str) -> str:
    """A hash of every Python source file of ``arl.shared`` and of ``stage``'s package (paths and bytes)."""
    from arl.shared.world.stages import get_stage

    roots = [Path(importlib.import_module("arl.shared").__file__).parent]
    stage_module = importlib.import_module(get_stage(stage).make_world.__module__)
    roots.append(Path(stage_module.__file__).parent)
    digest = hashlib.sha256()
    for root in roots:
        for path in sorted(root.rglob("*.py")):
            digest.update(f"{root.name}/{path.relative_to(root).as_posix()}\n".encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _file_hash(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def base_env_config(config: RobustnessConfig):
    """The EnvConfig every level starts from, and the checkpoint file behind it (or None)."""
    from arl.shared.task.env import EnvConfig

    if config.checkpoint is None:
        return EnvConfig(), None
    from arl.shared.runs.checkpoints import read_checkpoint
    from arl.shared.runs.config import TrainConfig

    state = read_checkpoint(config.checkpoint)
    train = TrainConfig.from_dict(state["config"], f"{state['path']} (config)")
    if train.stage != config.stage:
        raise ToolkitError(f"{config.checkpoint} was trained on stage {train.stage}; use --stage {train.stage}")
    return replace(train.env, max_steps=None), state["path"]


def level_env_config(config: RobustnessConfig, level: str, base=None, draw: int = 0):
    """The EnvConfig of one level and draw: the base, the ``--set`` assignments, then the level (no
    randomisation) and the draw."""
    base = base if base is not None else base_env_config(config)[0]
    env = apply_overrides(base, list(config.overrides), where="--set")
    perturb = replace(env.perturb, level=level, randomize=(), draw=draw)
    return replace(env, perturb=perturb)


def level_draws(config: RobustnessConfig, level: str, base=None) -> range:
    """The draws evaluated at ``level``: ``config.draws`` of a perturbed level, one of an unperturbed one."""
    perturbed = level_env_config(config, level, base).perturb.enabled
    return range(config.draws if perturbed else 1)


def eval_key(controller: str, level: str, draw: int) -> str:
    """An evaluation's file name (without .json): draw 0 is ``<controller>_<level>``."""
    return f"{controller}_{level}" + (f"_d{draw}" if draw else "")


def sweep_suite(config: RobustnessConfig) -> list:
    from arl.shared.resources import suites_dir
    from arl.shared.task.scenario import load_suite_for_stage

    path = config.suite_file or suites_dir() / f"heldout_{config.stage}.json"
    return load_suite_for_stage(path, config.stage)


def _plain(data: Any) -> Any:
    return json.loads(json.dumps(data))


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


# -- the job (a spawned process, this process, or a Ray task) --------------------------------------
def evaluate_at_level(job: Job) -> str:
    """Job: evaluate one controller at one level on the suite; writes its record atomically."""
    from arl.shared.runs.evaluation import evaluate
    from arl.shared.runs.registry import make_controller
    from arl.shared.task.env import EnvConfig
    from arl.shared.task.scenario import load_suite
    from arl.shared.world.stages import get_stage

    p = job.payload
    if not Path(p["suite_path"]).exists():
        raise ToolkitError(f"{p['suite_path']} is not visible on worker {os.uname().nodename}: "
                           "--out must be on a file system every Ray node sees")
    emit(job.key, "start")
    inputs = p["inputs"]
    if job.method in LEARNED:
        from arl.shared.runs.agents import make_policy_controller

        controller = make_policy_controller(p["checkpoint"], algo=job.method)
    else:
        controller = make_controller(job.method, get_stage(inputs["stage"]).dim, seed=inputs["seed"])
    suite = load_suite(p["suite_path"])
    t0 = time.perf_counter()
    results = evaluate(controller, suite, config_from_dict(EnvConfig, inputs["env"], f"robustness job {job.key}"),
                       inputs["stage"], progress=lambda i: emit(job.key, "eval", i + 1, len(suite)))
    record = {"key": job.key, "controller": job.method, "level": p["level"], "inputs": inputs,
              "eval_time_s": time.perf_counter() - t0, **results}
    path = Path(p["eval_path"])
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=1, default=float) + "\n")
    tmp.replace(path)
    emit(job.key, "done")
    return job.key


def job_inputs(config: RobustnessConfig, controller: str, level: str, digest: str, code: str,
               base, checkpoint_hash: str | None, draw: int = 0) -> dict[str, Any]:
    """Everything an evaluation's numbers depend on: what a cached one must match to be reused."""
    return _plain({"stage": config.stage, "controller": controller, "level": level,
                   "seed": config.seed if controller not in LEARNED else None,
                   "checkpoint_sha256": checkpoint_hash if controller in LEARNED else None,
                   "suite_sha256": digest, "env": config_to_dict(level_env_config(config, level, base, draw)),
                   "code": code})


def plan_jobs(config: RobustnessConfig, out: Path, suite_path: Path, digest: str) -> tuple[list[Job], int]:
    """The evaluations still to do (longest first), and how many cached ones are reused."""
    base, checkpoint = base_env_config(config)
    checkpoint_hash = _file_hash(checkpoint) if checkpoint else None
    code = code_fingerprint(config.stage)
    n = len(json.loads(suite_path.read_text()))
    jobs, reused = [], 0
    for controller in config.controllers:
        for level in config.levels:
            for draw in level_draws(config, level, base):
                key = eval_key(controller, level, draw)
                eval_path = out / "evals" / f"{key}.json"
                inputs = job_inputs(config, controller, level, digest, code, base, checkpoint_hash, draw)
                cached = _read_json(eval_path)
                if cached is not None and cached.get("inputs") == inputs:
                    reused += 1
                    continue
                weight = n * _EVAL_S_PER_EPISODE.get(controller, 0.1) * (1.0 + LEVEL_NAMES.index(level) * 0.2)
                jobs.append(Job(key, controller, config.seed, evaluate_at_level, 0.0, weight,
                                {"suite_path": str(suite_path), "eval_path": str(eval_path), "level": level,
                                 "checkpoint": checkpoint, "inputs": inputs}))
    jobs.sort(key=lambda j: -j.weight)
    return jobs, reused


# -- the table ---------------------------------------------------------------------------------------
def level_estimates(records: list[dict[str, Any]], name: str, config: RobustnessConfig) -> dict[str, Any]:
    """Success and collision rate of one level's evaluations (its draws): mean and bootstrap interval
    over the scenarios, the draws resampled within each."""
    matrices, _, _ = report.score_matrices(records)
    seed = report.method_seed(f"{name}@{records[0]['level']}", config.bootstrap_seed)
    return report.stratified_bootstrap({k: matrices[k] for k in RATES}, config.bootstrap_reps, config.confidence,
                                       seed, statistics=("mean",))


def machine() -> dict[str, Any]:
    """The CPU model and core count, which the wall-clock figures depend on."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": model, "cores": os.cpu_count()}


def collect_results(config: RobustnessConfig, out: Path, digest: str, suite: list) -> dict[str, Any]:
    from arl.shared.runs.evaluation import summarize

    controllers: dict[str, Any] = {}
    base = base_env_config(config)[0]
    for name in config.controllers:
        levels = {}
        for level in config.levels:
            records = []
            for draw in level_draws(config, level, base):
                record = _read_json(out / "evals" / f"{eval_key(name, level, draw)}.json")
                if record is None or record["inputs"]["suite_sha256"] != digest:
                    raise ToolkitError(f"the evaluation of {name} at {level} (draw {draw}) is missing; run "
                                       "`arl robustness` again with the same --out to finish it")
                records.append(record)
            episodes = [e for r in records for e in r["episodes"]]
            levels[level] = {**level_estimates(records, name, config), "summary": summarize(episodes),
                             "draws": len(records), "eval_time_s": sum(r["eval_time_s"] for r in records),
                             "episodes": len(episodes)}
        controllers[name] = {"label": LABELS.get(name, name), "levels": levels}
    return {
        "stage": config.stage, "levels": list(config.levels),
        "level_table": {level: PERTURBATION_LEVELS[level] for level in config.levels},
        "filter_accel": level_env_config(config, config.levels[0]).perturb.filter_accel,
        "controllers": controllers, "checkpoint": config.checkpoint, "seed": config.seed, "draws": config.draws,
        "overrides": list(config.overrides),
        "suite": {"source": config.suite_file or f"heldout_{config.stage}.json", "scenarios": len(suite),
                  "groups": report.group_counts([s.group for s in suite]), "sha256": digest},
        "bootstrap": {"reps": config.bootstrap_reps, "confidence": config.confidence, "seed": config.bootstrap_seed,
                      "method": "bootstrap over scenarios (the draws of each resampled within it; one run per "
                                "controller, level and draw), percentile interval"},
        "machine": machine(),
    }


def format_table_md(results: dict[str, Any]) -> str:
    levels = results["levels"]
    suite = results["suite"]
    draws = results.get("draws", 1)
    over = "the scenarios" if draws == 1 else (f"the scenarios and {draws} draws of each perturbed level's noise "
                                               "and obstacle motion (an unperturbed level: one)")
    lines = [f"# Robustness on stage {results['stage']}: {suite['scenarios']} scenarios of {suite['source']}", "",
             f"Each cell: mean [{100 * results['bootstrap']['confidence']:.0f} % CI] over {over} "
             f"({results['bootstrap']['reps']:,} bootstrap replicates); levels as in the README's perturbation table"
             + (f", with {' '.join(results['overrides'])}" if results["overrides"] else "") + ".", ""]
    for key, title in (("success_rate", "Success rate (%)"), ("collision_rate", "Collision rate (%)")):
        lines += [f"## {title}", "", "| controller | " + " | ".join(levels) + " |",
                  "|---|" + "---|" * len(levels)]
        for entry in results["controllers"].values():
            cells = [report.interval_cell(entry["levels"][level][key], "mean", 100.0, 1) for level in levels]
            lines.append(f"| {entry['label']} | " + " | ".join(cells) + " |")
        lines.append("")
    m = results["machine"]
    if "wall_clock_s" in results:
        lines.append(f"Jobs run {results['jobs_run']}, reused {results['jobs_reused']} on the {results['backend']} "
                     f"backend ({results['workers']} workers); wall clock {results['wall_clock_s']:.0f} s on "
                     f"{m['cores']} cores of {m['cpu']}.")
    return "\n".join(lines) + "\n"


def write_table_csv(results: dict[str, Any], path: Path) -> Path:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["controller", "level", "episodes", "success_rate", "success_lo", "success_hi",
                         "collision_rate", "collision_lo", "collision_hi", "average_reward", "eval_time_s"])
        for name, entry in results["controllers"].items():
            for level in results["levels"]:
                cell = entry["levels"][level]
                row = [name, level, cell["episodes"]]
                for key in RATES:
                    est = cell[key]
                    row += [est["mean"], *(est["mean_ci"] or (None, None))]
                row += [cell["summary"]["average_reward"], round(cell["eval_time_s"], 2)]
                writer.writerow(row)
    return path


def _write_outputs(results: dict[str, Any], out: Path) -> None:
    """results.json, table.md, table.csv and robustness.png, each to a temporary name, then all renamed."""
    from arl.shared.viz.robustness import plot_robustness

    staged: list[tuple[Path, Path]] = []

    def stage(name: str) -> Path:
        final = out / name
        staged.append((final.with_name(f".{final.stem}.partial{final.suffix}"), final))
        return staged[-1][0]

    try:
        stage("results.json").write_text(json.dumps(results, indent=1, default=float) + "\n")
        stage("table.md").write_text(format_table_md(results))
        write_table_csv(results, stage("table.csv"))
        plot_robustness(results, stage("robustness.png"))
    except BaseException:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
        raise
    for tmp, final in staged:
        tmp.replace(final)


# -- the whole sweep ---------------------------------------------------------------------------------
def run_robustness(config: RobustnessConfig, out_dir: str | Path, progress: bool = True) -> dict[str, Any]:
    """Evaluate every controller at every level into ``out_dir`` and tabulate; returns results.json's content.

    Every check that can fail on bad input (suite, checkpoint, ``--set``, the Ray connection) runs
    before anything is written.
    """
    from arl.shared.experiments.compare import suite_hash
    from arl.shared.task.scenario import save_suite

    t0 = time.perf_counter()
    out = Path(out_dir)
    suite = sweep_suite(config)
    level_env_config(config, config.levels[0])  # a bad checkpoint or --set fails here
    session = RaySession(config.address, config.workers) if config.backend == "ray" else None
    try:
        out.mkdir(parents=True, exist_ok=True)
        digest = suite_hash(suite)
        suite_path = out / "suite.json"
        save_suite(suite, suite_path)
        jobs, reused = plan_jobs(config, out, suite_path, digest)
        run_jobs(jobs, config.backend, config.workers, session, reused, progress)
    finally:
        if session is not None:
            session.close()
    results = collect_results(config, out, digest, suite)
    results.update(backend=config.backend, workers=config.workers, jobs_run=len(jobs), jobs_reused=reused,
                   wall_clock_s=time.perf_counter() - t0)
    _write_outputs(results, out)
    return results


def config_from_args(args) -> RobustnessConfig:
    return RobustnessConfig(stage=args.stage, controllers=tuple(args.controllers), checkpoint=args.checkpoint,
                            levels=tuple(args.levels), suite_file=args.suite, seed=args.seed,
                            overrides=tuple(args.set or ()), backend=args.backend, address=args.address,
                            workers=args.workers, draws=getattr(args, "draws", 1))


def run_robustness_from_args(args) -> dict[str, Any]:
    """``arl robustness``: the sweep the parsed arguments describe (the CLI prints)."""
    return run_robustness(config_from_args(args), args.out, progress=True)


__all__ = ["RobustnessConfig", "code_fingerprint", "level_env_config", "run_robustness"]
