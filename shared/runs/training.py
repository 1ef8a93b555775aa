"""The training loop: collect a rollout, compute advantages, update, then the hooks.

One loop trains every agent (the shape of SB3's ``learn()`` and CleanRL's
``ppo_continuous_action.py``). Flat PPO is the SMDP path with duration 1:
every decision has a duration ``tau`` (1 for a flat step, the steps a
macro-action ran for the options agent), GAE discounts by ``gamma^tau``
(:func:`arl.shared.rl.smdp.smdp_gae` equals :func:`arl.shared.rl.ppo.gae` when all
``tau`` are 1), and timesteps count primitive steps. Eq. (1), the objective
``J(theta) = E[sum_t gamma^t r_t]``, is what the loop climbs: the rollout
estimates it, the advantages say which decisions beat the estimate, the PPO
update moves the policy toward them.

Pseudocode of :func:`train`::

    for each update:
        collect n_steps decisions x num_envs into the buffer      (rollout.collect_rollout)
        advantages (GAE / SMDP GAE, eqs. 3-4)                      (agent.advantages)
        PPO update (eq. 2)                                         (agent.update)
        hooks: progress.csv row, evaluation, checkpoint, bar      (hooks)

A run directory holds::

    config.json                  the resolved TrainConfig actually used (reloads to the same run)
    provenance.json              per training segment: code and machine fingerprints, start step
    progress.csv                 one row per update (columns: hooks.PROGRESS_COLUMNS)
    checkpoints/step_XXXXXXXX.pt checkpoints (weights and plain data: config, counters, RNG, normaliser)
    checkpoints/latest.pt        the newest checkpoint (what --resume and `arl evaluate` load)
    eval.json                    final evaluation summary
    train.lock                   held while a process trains into the folder (one writer at a time)

A run killed before its first checkpoint starts again from step 0 with
``--resume``; a resumed run keeps the progress rows up to its checkpoint (a
partial or out-of-order tail is cut, and said); it may run longer, nothing
else may change (the differing fields are named).
"""

from __future__ import annotations

import fcntl
import os
import random
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from arl.shared.config import config_to_dict
from arl.shared.errors import ToolkitError
from arl.shared.files import write_json
from arl.shared.rl.ppo import PPOAgent, RewardScaler, RolloutBuffer
from arl.shared.runs.agents import build_agent, check_agent_state
from arl.shared.runs.checkpoints import read_checkpoint, restore_rng
from arl.shared.runs.config import TrainConfig
from arl.shared.runs.copies import make_copies
from arl.shared.runs.provenance import record_run_segment
from arl.shared.runs.hooks import (
    CheckpointHook,
    EvaluationHook,
    ProgressBarHook,
    ProgressCsvHook,
    TensorBoardHook,
    write_checkpoint,
    write_eval_summary,
)
from arl.shared.runs.rollout import EpisodeStats, collect_rollout, copy_budgets
from arl.shared.task.curriculum import Curriculum
from arl.shared.world.stages import get_stage


@dataclass
class RunState:
    """A run in progress: the agent, its env copies and buffer, the counters, and the latest update's row."""

    config: TrainConfig
    out: Path
    agent: PPOAgent
    copies: Any
    buffer: RolloutBuffer
    obs: np.ndarray
    """every copy's current observation"""
    budgets: np.ndarray
    """primitive steps each copy trains in all (``rollout.copy_budgets``)"""
    used: np.ndarray
    """primitive steps each copy has trained so far"""
    stats: EpisodeStats
    scaler: RewardScaler | None = None
    curriculum: Curriculum | None = None
    timesteps: int = 0
    episodes: int = 0
    updates: int = 0
    steps_before: int = 0
    final: bool = False
    row: dict[str, Any] = field(default_factory=dict)
    hooks: list[Callable[[RunState], None]] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)
    """Plain data saved in checkpoints beside the agent (reward scaler, curriculum)."""
    started: float = field(default_factory=time.perf_counter)
    lock: Any = None
    """the open ``train.lock`` this process holds while it trains into ``out``"""

    def last_values(self) -> np.ndarray:
        """V(s_T) of every copy's next observation, what GAE bootstraps the rollout's end with."""
        return self.agent.value(self.agent.obs_rms.normalize(self.obs))

    def progress_remaining(self) -> float:
        return max(0.0, 1.0 - self.timesteps / self.config.total_timesteps)

    def close(self) -> None:
        for hook in self.hooks:
            if hasattr(hook, "close"):
                hook.close()
        self.copies.close()
        if self.lock is not None:
            _unlock(self.lock, self.out)


def train(config: TrainConfig | None, out_dir: str | Path, resume: bool = False, progress: bool = True,
          tensorboard: str | Path | None = None, stage: str | None = None,
          notify: Callable[[str], None] | None = None) -> Path:
    """Train ``config`` into run directory ``out_dir`` (or continue it with ``resume``); returns the dir.

    With ``resume`` the run's ``checkpoints/latest.pt`` supplies weights,
    optimizer, normaliser, RNG states and counters; ``config`` may be None (the
    saved config is used) or give a larger ``total_timesteps`` to extend the run;
    ``stage``, when given, must match the run's. Env episodes restart at the
    resume point, so a resumed run is a faithful continuation but not
    bit-identical to an uninterrupted one. ``notify(message)`` hears what the
    loop decided on the way (a restart from step 0, rows cut on resume).
    """
    run = start_run(config, Path(out_dir), resume, stage, progress, tensorboard, notify or (lambda message: None))
    try:
        while run.timesteps < run.config.total_timesteps:
            t0, run.steps_before = time.perf_counter(), run.timesteps
            try:
                collect_rollout(run)                                        # the copies' decisions -> buffer
            except ToolkitError:   # an env copy died: keep what the last update made, then say why
                write_checkpoint(run)
                raise
            run.agent.advantages(run.buffer, run.last_values())             # GAE / SMDP GAE, eqs. (3)-(4)
            losses = run.agent.update(run.buffer, run.progress_remaining())  # PPO, eq. (2)
            run.updates += 1
            run.final = run.timesteps >= run.config.total_timesteps
            run.row = _progress_row(run, losses, time.perf_counter() - t0)
            for hook in run.hooks:                                           # csv, evaluation, checkpoint, bar
                hook(run)
    finally:
        run.close()
    if run.config.eval_episodes > 0 and not (run.out / "eval.json").exists():
        write_eval_summary(run.out, run.agent, run.config)
    return run.out


def _progress_row(run: RunState, losses: dict[str, float], elapsed: float) -> dict[str, Any]:
    """The update's row of ``progress.csv`` (``hooks.PROGRESS_COLUMNS``), before evaluation adds to it."""
    return {"timesteps": run.timesteps, "episodes": run.episodes, "updates": run.updates,
            "level": run.curriculum.difficulty if run.curriculum is not None else None, **run.stats.row(),
            **run.stats.option_columns(run.copies.fallbacks() if run.config.smdp else None),
            "steps_per_s": (run.timesteps - run.steps_before) / elapsed,
            "time_s": time.perf_counter() - run.started, **losses}


# -- setting a run up ------------------------------------------------------------------------
def start_run(config: TrainConfig | None, out: Path, resume: bool, stage: str | None, progress: bool,
              tensorboard: str | Path | None, notify: Callable[[str], None]) -> RunState:
    """A fresh run of ``config`` in ``out``, or the run there continued from its latest checkpoint."""
    torch.set_num_threads(1)
    out.mkdir(parents=True, exist_ok=True)
    lock = _lock(out)
    try:
        return _start_locked(config, out, resume, stage, progress, tensorboard, notify, lock)
    except BaseException:
        _unlock(lock, out)   # a refused start leaves the folder as it found it
        raise


def _start_locked(config, out, resume, stage, progress, tensorboard, notify, lock) -> RunState:
    state = None
    if resume:
        config, state = _resume(out, config, stage, notify)
    elif config is None:
        raise ToolkitError("train() needs a TrainConfig unless resume=True")
    elif (out / "progress.csv").exists() or (out / "config.json").exists():
        again = "" if (out / "checkpoints" / "latest.pt").exists() else " (from step 0: it has no checkpoint yet)"
        raise ToolkitError(f"{out} already holds a run; pass --resume to continue it{again} or choose another --out")
    if config.env_id is None:
        get_stage(config.stage)
    write_json(out / "config.json", config.to_dict(), indent=2)
    record_run_segment(out, state["timesteps"] if state is not None else 0)  # provenance.json: code, machine

    random.seed(config.seed)
    np.random.seed(config.seed)
    torch.manual_seed(config.seed)
    copies = make_copies(config)
    agent = build_agent(config, copies.single_observation_space, copies.single_action_space)
    box = copies.single_action_space
    run = RunState(config, out, agent, copies,
                   RolloutBuffer(config.n_steps, config.num_envs, int(np.prod(copies.single_observation_space.shape)),
                                 int(np.prod(box.shape))),
                   obs=np.zeros((config.num_envs, *copies.single_observation_space.shape), dtype=np.float32),
                   budgets=copy_budgets(config.total_timesteps, config.num_envs),
                   used=np.zeros(config.num_envs, dtype=np.int64), stats=EpisodeStats(config.num_envs, config.stats_window),
                   lock=lock)
    if config.ppo.normalize_reward:
        run.scaler = RewardScaler(config.num_envs, config.ppo.gamma)
        run.extra["reward_scaler"] = run.scaler.rms
    if config.env_id is None and config.curriculum.enabled:
        run.curriculum = run.extra["curriculum"] = Curriculum(config.curriculum)
    if state is not None:
        _restore(run, state)
    elif config.smdp and config.ppo.imitation.scenes:   # demonstrations cloned into the untrained policy before PPO starts
        from arl.shared.runs.demonstrations import warm_start

        warm_start(agent, config, out, notify if progress else (lambda message: None), progress)
        write_checkpoint(run)   # step 0: the cloned policy, before PPO (and what a restart resumes from)
    if run.curriculum is not None:
        copies.set_difficulty(run.curriculum.difficulty)
    # steps each copy has trained so far; on resume the counters are split the same way
    run.used = copy_budgets(min(run.timesteps, config.total_timesteps), config.num_envs)
    csv_hook = ProgressCsvHook(out, run.timesteps if state is not None else None)
    if csv_hook.cut:
        notify(f"note: {out}/progress.csv: cut {csv_hook.cut} row(s) after the checkpoint at step "
               f"{run.timesteps:,} (partial, out of order or later than it)")
    run.hooks = [EvaluationHook(), csv_hook, CheckpointHook()]
    if tensorboard is not None:
        run.hooks.append(TensorBoardHook(Path(tensorboard)))
    if progress:
        run.hooks.append(ProgressBarHook(config, run.timesteps))
    # the env stream restarts from a seed that depends on where the run is (fresh: config.seed)
    run.obs = copies.reset(seed=config.seed + 7919 * run.updates)
    agent.obs_rms.update(run.obs)
    return run


def _lock(out: Path):
    """Hold ``out/train.lock`` for this process (one writer per run folder); refuse if another holds it.

    The holder removes the file when it ends, so a lock taken on a file that was removed meanwhile
    is taken again on the new one."""
    path = out / "train.lock"
    while True:
        handle = path.open("a+")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.seek(0)
            holder = handle.read().strip() or "unknown"
            handle.close()
            raise ToolkitError(f"{out} is being trained into by another process (pid {holder}); wait for it to "
                               "end or choose another --out") from None
        if path.exists() and os.fstat(handle.fileno()).st_ino == os.stat(path).st_ino:
            break
        handle.close()
    handle.seek(0)
    handle.truncate()
    handle.write(f"{os.getpid()}\n")
    handle.flush()
    return handle


def _unlock(handle, out: Path) -> None:
    """Remove ``out/train.lock`` while still holding it, then release it."""
    (out / "train.lock").unlink(missing_ok=True)
    handle.close()


def _restore(run: RunState, state: dict[str, Any]) -> None:
    """Weights, optimizer, normaliser, counters, RNG states and the extras from a checkpoint."""
    check_agent_state(run.agent, state["agent"], state["path"])
    run.agent.load_state_dict(state["agent"])
    run.timesteps, run.episodes, run.updates = state["timesteps"], state["episodes"], state["updates"]
    restore_rng(state["rng"])
    for key, obj in run.extra.items():
        if key in state:
            obj.load_state_dict(state[key])


#: what a resumed run may change: its length (longer only) and how its copies run (the same numbers)
RESUMABLE_CHANGES = ("total_timesteps", "vector")


def _resume(out: Path, config: TrainConfig | None, stage: str | None,
            notify: Callable[[str], None]) -> tuple[TrainConfig, dict[str, Any] | None]:
    """The run's config (``config`` where it may differ) and its latest checkpoint, or None to start again."""
    latest = out / "checkpoints" / "latest.pt"
    if not (out / "config.json").exists():
        raise ToolkitError(f"cannot resume: {out} is not a training run (no config.json); drop --resume to start "
                           "a new run")
    if not latest.exists():   # killed before its first checkpoint: nothing to lose, start it again
        from arl.shared.config import load_config_file

        saved = load_config_file(TrainConfig, out / "config.json")
        notify(f"note: {out} has no checkpoint yet; starting it again from step 0")
        for stale in ("progress.csv", "eval.json"):
            (out / stale).unlink(missing_ok=True)
        return _allowed(saved, config, out, 0), None
    state = read_checkpoint(latest)
    saved = TrainConfig.from_dict(state["config"], f"{latest} (config)")
    if stage is not None and saved.env_id is None and stage != saved.stage:
        raise ToolkitError(f"cannot resume {out} with --stage {stage}: it is a stage-{saved.stage} run "
                           f"(use --stage {saved.stage}, or `arl promote` to move a 2D run to 3D)")
    return _allowed(saved, config, out, int(state["timesteps"])), state


def _allowed(saved: TrainConfig, asked: TrainConfig | None, out: Path, done: int) -> TrainConfig:
    """``saved`` with the changes a resume may make; any other difference is refused, naming the fields."""
    if asked is None:
        return saved
    before, after = _flat(config_to_dict(saved)), _flat(config_to_dict(asked))
    changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k)
                     and k not in RESUMABLE_CHANGES)
    if changed:
        shown = ", ".join(f"{k} ({before.get(k)!r} -> {after.get(k)!r})" for k in changed[:4])
        raise ToolkitError(f"cannot resume {out} with other settings: {shown}"
                           f"{' and more' if len(changed) > 4 else ''}; only a longer --timesteps may change "
                           "(start a new run with --out for the rest)")
    if asked.total_timesteps < done:
        raise ToolkitError(f"cannot resume {out} with --timesteps {asked.total_timesteps:,}: it has trained "
                           f"{done:,} steps already")
    return replace(saved, total_timesteps=max(saved.total_timesteps, asked.total_timesteps), vector=asked.vector)


def _flat(data: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out
