"""The training loop: collect a rollout, update, then the hooks log, evaluate and checkpoint.

One loop trains every agent (Spinning-Up / SB3 shape). Flat PPO is the SMDP
path with duration 1: every decision has a duration ``tau`` (1 for a flat
step, the steps a macro-action ran for the options agent), GAE discounts by
``gamma^tau`` (:func:`arl.shared.rl.smdp.smdp_gae` equals :func:`arl.shared.rl.ppo.gae`
when all ``tau`` are 1), and timesteps count primitive steps.

Pseudocode of :func:`train`::

    for each update:
        collect n_steps decisions x num_envs into the buffer     (collect_rollout)
        advantages (GAE / SMDP GAE), PPO update                   (agent.update)
        hooks: progress.csv row, evaluation, checkpoint, bar      (after_update)

Exact budgets: each env copy trains exactly its share of ``total_timesteps``
(``total // num_envs``, the first ``total % num_envs`` copies one more). Near
the end a macro-action is capped at what its copy has left, and a copy that
has used its share stops collecting (its last transition bootstraps like a
time limit); the last update uses what was collected. So every learner of a
comparison trains on the same number of env steps.

A run directory holds::

    config.json                  the resolved TrainConfig actually used (reloads to the same run)
    provenance.json              per training segment: code and machine fingerprints, start step
    progress.csv                 one row per update (columns: PROGRESS_COLUMNS)
    checkpoints/step_XXXXXXXX.pt checkpoints (weights and plain data: config, counters, RNG, normaliser)
    checkpoints/latest.pt        the newest checkpoint (what --resume and `arl evaluate` load)
    eval.json                    final evaluation summary
"""

from __future__ import annotations

import csv
import json
import math
import random
import time
from collections import Counter, deque
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np
import torch

from arl.shared.control.options import OPTION_NAMES
from arl.shared.errors import ToolkitError
from arl.shared.rl.networks import IdentityNormalizer
from arl.shared.rl.ppo import PPOAgent, RewardScaler, RolloutBuffer
from arl.shared.runs.agents import build_agent, controller_for_agent
from arl.shared.runs.checkpoints import read_checkpoint, restore_rng, save_checkpoint
from arl.shared.runs.config import TrainConfig, training_levels
from arl.shared.runs.provenance import record_run_segment
from arl.shared.runs.vector_env import (
    AsyncCopies,
    make_vector_env,
    set_difficulty,
    set_duration_caps,
    step_durations,
    unbatch_final,
)
from arl.shared.task.curriculum import Curriculum
from arl.shared.world.stages import get_stage

OPTION_COLUMNS = [f"option_share_{name}" for name in OPTION_NAMES] + [
    "duration_chosen_mean", "duration_run_mean", "mpc_step_share", "mpc_fallbacks"]
PROGRESS_COLUMNS = ["timesteps", "episodes", "updates", "level", "return_mean", "success_rate", "episode_length",
                    "eval_return_mean", "eval_success_rate", "eval_episode_length", "policy_loss",
                    "value_loss", "entropy", "approx_kl", "clip_fraction", "explained_variance",
                    *OPTION_COLUMNS, "steps_per_s", "time_s"]


# -- evaluation during training -----------------------------------------------------------
def validation_suite(config: TrainConfig):
    """The run's fixed, seeded validation scenarios (stage envs): equal shares of every level trained on.

    Seeded by ``eval_seed`` (10,000 by default), apart from the suites comparisons report on.
    """
    from arl.shared.task.suites import default_suite

    levels = training_levels(config)
    per_level = -(-config.eval_episodes // len(levels))
    suite = default_suite(config.stage, per_level, config.eval_seed, levels,
                          max_steps=config.env.max_steps or 400)
    return suite[:config.eval_episodes] if len(levels) == 1 else suite


def evaluate_agent(agent: PPOAgent, config: TrainConfig, scenarios=None) -> dict[str, Any]:
    """Deterministic-policy evaluation: mean return, success rate and episode length (primitive steps).

    Stage envs run the validation suite through the same controllers as ``arl
    evaluate`` (:mod:`arl.shared.runs.agents`); generic envs run ``eval_episodes`` seeded episodes.
    """
    returns, successes, lengths = [], [], []
    if config.env_id is not None:
        env = gym.make(config.env_id)
        for k in range(config.eval_episodes):
            obs, _ = env.reset(seed=config.eval_seed + k)
            done, ret, n = False, 0.0, 0
            while not done:
                action, _, _ = agent.act(agent.obs_rms.normalize(obs[None]), deterministic=True)
                action = np.clip(action[0], env.action_space.low, env.action_space.high)
                obs, r, term, trunc, info = env.step(action)
                ret, n, done = ret + float(r), n + 1, term or trunc
            returns.append(ret)
            lengths.append(n)
            successes.append(float(info.get("is_success", np.nan)))
        env.close()
    else:
        from arl.shared.runs.evaluation import evaluate

        results = evaluate(controller_for_agent(agent, config),
                           scenarios if scenarios is not None else validation_suite(config),
                           config.env, config.stage)
        returns = [e["return"] for e in results["episodes"]]
        successes = [float(e["success"]) for e in results["episodes"]]
        lengths = [e["steps"] for e in results["episodes"]]
    return {"return_mean": float(np.mean(returns)), "return_std": float(np.std(returns)),
            "success_rate": float(np.mean(successes)), "episode_length": float(np.mean(lengths)),
            "episodes": len(returns)}


def write_eval_summary(out: Path, agent: PPOAgent, config: TrainConfig) -> dict[str, Any]:
    """Evaluate the final policy on the validation suite (the metrics of ``arl evaluate``); write ``eval.json``."""
    if config.env_id is None:
        from arl.shared.runs.evaluation import evaluate

        summary = evaluate(controller_for_agent(agent, config), validation_suite(config), config.env, config.stage)
    else:
        summary = {"summary": evaluate_agent(agent, config)}
    summary = {"algo": config.algo, "env": config.env_id or config.stage, "suite_seed": config.eval_seed,
               **summary}
    (out / "eval.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    return summary


# -- what the hooks see -------------------------------------------------------------------
@dataclass
class RunState:
    """Counters and the latest update's numbers; what every hook reads after an update."""

    config: TrainConfig
    out: Path
    agent: PPOAgent
    timesteps: int = 0
    episodes: int = 0
    updates: int = 0
    steps_before: int = 0
    final: bool = False
    row: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    """Plain data saved in checkpoints beside the agent (reward scaler, curriculum)."""


Hook = Callable[[RunState], None]


def _fmt(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def _crossed(before: int, after: int, every: int) -> bool:
    return every > 0 and after // every > before // every


class EvaluationHook:
    """Evaluates the deterministic policy every ``eval_every`` steps and at the end (into the row)."""

    def __call__(self, run: RunState) -> None:
        cfg = run.config
        if cfg.eval_episodes <= 0 or not (run.final or _crossed(run.steps_before, run.timesteps, cfg.eval_every)):
            return
        if run.final:  # the final evaluation is eval.json's: run it once, log it here too
            summary = write_eval_summary(run.out, run.agent, cfg)["summary"]
            ev = {"return_mean": summary.get("average_reward", summary.get("return_mean")),
                  "success_rate": summary.get("success_rate"), "episode_length": summary.get("episode_length")}
        else:
            ev = evaluate_agent(run.agent, cfg)
        run.row.update(eval_return_mean=ev["return_mean"], eval_success_rate=ev["success_rate"],
                       eval_episode_length=ev["episode_length"])


class ProgressCsvHook:
    """Appends the update's row to ``progress.csv`` (on resume, rows after the checkpoint are dropped)."""

    def __init__(self, out: Path, resumed_at: int | None):
        path = out / "progress.csv"
        rows = read_progress_rows(path, resumed_at) if resumed_at is not None else []
        self.file = path.open("w", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=PROGRESS_COLUMNS, extrasaction="ignore")
        self.writer.writeheader()
        self.writer.writerows(rows)
        self.file.flush()

    def __call__(self, run: RunState) -> None:
        self.writer.writerow({k: _fmt(run.row.get(k)) for k in PROGRESS_COLUMNS})
        self.file.flush()

    def close(self) -> None:
        self.file.close()


class CheckpointHook:
    """Writes ``checkpoints/step_*.pt`` and ``latest.pt`` every ``checkpoint_every`` steps and at the end."""

    def __call__(self, run: RunState) -> None:
        if run.final or _crossed(run.steps_before, run.timesteps, run.config.checkpoint_every):
            counters = {"timesteps": run.timesteps, "episodes": run.episodes, "updates": run.updates}
            extra = {k: v.state_dict() for k, v in run.extra.items()}
            ckpt_dir = run.out / "checkpoints"
            save_checkpoint(ckpt_dir / f"step_{run.timesteps:08d}.pt", run.agent, run.config, counters, extra)
            save_checkpoint(ckpt_dir / "latest.pt", run.agent, run.config, counters, extra)


class ProgressBarHook:
    """A tqdm bar with steps/s, return and success."""

    def __init__(self, config: TrainConfig, initial: int):
        from tqdm.auto import tqdm

        self.bar = tqdm(total=config.total_timesteps, initial=min(initial, config.total_timesteps), unit="step",
                        desc=f"{config.algo} {config.env_id or config.stage}", dynamic_ncols=True)

    def __call__(self, run: RunState) -> None:
        self.bar.update(min(run.timesteps, run.config.total_timesteps) - self.bar.n)
        self.bar.set_postfix_str(f"{run.row['steps_per_s']:.0f} sps  return {_fmt(run.row['return_mean'])}  "
                                 f"success {_fmt(run.row['success_rate'])}")

    def close(self) -> None:
        self.bar.close()


class TensorBoardHook:
    """Logs the progress.csv scalars to TensorBoard under SB3-like names (``rollout/ep_rew_mean``, ...)."""

    NAMES = {"return_mean": "rollout/ep_rew_mean", "episode_length": "rollout/ep_len_mean",
             "success_rate": "rollout/success_rate", "eval_return_mean": "eval/mean_reward",
             "eval_success_rate": "eval/success_rate", "eval_episode_length": "eval/mean_ep_length",
             "policy_loss": "train/policy_gradient_loss", "value_loss": "train/value_loss",
             "entropy": "train/entropy_loss", "approx_kl": "train/approx_kl", "clip_fraction": "train/clip_fraction",
             "explained_variance": "train/explained_variance", "steps_per_s": "time/fps", "level": "train/level",
             **{c: f"options/{c}" for c in OPTION_COLUMNS}}

    def __init__(self, log_dir: Path):
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise ToolkitError("--tensorboard needs the tensorboard package: pip install tensorboard "
                               "(or pip install -e '.[tensorboard]')") from None
        self.writer = SummaryWriter(str(log_dir))

    def __call__(self, run: RunState) -> None:
        for column, tag in self.NAMES.items():
            value = run.row.get(column)
            if isinstance(value, (int, float)) and not (isinstance(value, float) and math.isnan(value)):
                self.writer.add_scalar(tag, value, run.timesteps)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


def read_progress_rows(path: Path, up_to: int) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open() as f:
        return [row for row in csv.DictReader(f) if int(float(row["timesteps"])) <= up_to]


# -- the rollout ---------------------------------------------------------------------------
class EpisodeStats:
    """Rolling means of the last finished episodes and the macro-action counters of the current update."""

    def __init__(self, n_env: int, window: int):
        self.ret, self.length = np.zeros(n_env), np.zeros(n_env, dtype=int)
        self.recent_ret: deque = deque(maxlen=window)
        self.recent_len: deque = deque(maxlen=window)
        self.recent_succ: deque = deque(maxlen=window)
        self.reset_update()

    def reset_update(self) -> None:
        self.options: Counter = Counter()
        self.chosen: list[int] = []
        self.run: list[int] = []
        self.primitive = 0
        self.mpc_steps = 0

    def record_decisions(self, infos: dict, dur: np.ndarray, active: np.ndarray) -> None:
        """Which option ran, for how long, and which layer drove each primitive step (SMDP infos)."""
        for i in np.flatnonzero(active):
            info = _copy_info(infos, i)
            if not info or "option" not in info:
                continue
            self.options[int(info["option"])] += 1
            self.chosen.append(int(info.get("chosen_duration", dur[i])))
            self.run.append(int(dur[i]))
            layers = info.get("layers") or []
            self.primitive += len(layers)
            self.mpc_steps += sum(1 for layer in layers if str(layer).startswith("mpc"))

    def option_columns(self, fallbacks: int | None) -> dict[str, Any]:
        total = sum(self.options.values())
        if total == 0:
            return {}
        row: dict[str, Any] = {f"option_share_{name}": self.options[k] / total for k, name in enumerate(OPTION_NAMES)}
        row.update(duration_chosen_mean=float(np.mean(self.chosen)), duration_run_mean=float(np.mean(self.run)),
                   mpc_step_share=self.mpc_steps / max(1, self.primitive), mpc_fallbacks=fallbacks)
        return row

    def row(self) -> dict[str, Any]:
        succ = [s for s in self.recent_succ if not np.isnan(s)]
        return {"return_mean": float(np.mean(self.recent_ret)) if self.recent_ret else None,
                "success_rate": float(np.mean(succ)) if succ else None,
                "episode_length": float(np.mean(self.recent_len)) if self.recent_len else None}


def _copy_info(infos: dict, i: int) -> dict | None:
    """Copy ``i``'s step info (its final info when the episode ended there)."""
    _, final = unbatch_final(infos, i)
    return final if final is not None else infos["step_info"][i]


def _record_row(envs, stats: EpisodeStats, run: RunState, curriculum, config: TrainConfig, infos: dict,
                dur: np.ndarray, raw: np.ndarray, done: np.ndarray, mask: np.ndarray) -> None:
    """One row of decisions into the counters: macro-action statistics, returns, finished episodes, curriculum.

    ``dur`` is 0 for copies outside ``mask`` (past their budget, or without a decision in this row).
    """
    if config.smdp:
        stats.record_decisions(infos, dur, mask)
    stats.ret += np.where(mask, raw, 0.0)
    stats.length += dur.astype(int)
    run.timesteps += int(dur.sum())
    finished = done & mask
    for i in (np.flatnonzero(finished) if finished.any() else ()):
        final_info = unbatch_final(infos, i)[1] or {}
        stats.recent_ret.append(stats.ret[i])
        stats.recent_len.append(stats.length[i])
        stats.recent_succ.append(float(final_info.get("is_success", np.nan)))
        stats.ret[i], stats.length[i] = 0.0, 0
        run.episodes += 1
        if curriculum is not None and curriculum.record(bool(final_info.get("is_success"))):
            set_difficulty(envs, curriculum.difficulty)  # takes effect at each copy's next reset


def copy_budgets(total: int, n_env: int) -> np.ndarray:
    """Primitive steps each env copy trains: ``total // n`` each, the first ``total % n`` one more."""
    return np.array([total // n_env + (1 if i < total % n_env else 0) for i in range(n_env)], dtype=np.int64)


def _low_level_fallbacks(envs) -> int | None:
    """The MPC layer's fallback count so far (None when there is no MPC)."""
    if isinstance(envs, AsyncCopies):
        return envs.workers.fallbacks()
    counts = []
    for env in getattr(envs, "envs", []):
        low = getattr(getattr(env, "config", None), "low_level", None)
        if low is not None and hasattr(low, "diagnostics"):
            counts.append(int(low.diagnostics().get("mpc_fallbacks") or 0))
    return sum(counts) if counts else None


def _collect_serial(envs, agent, buf: RolloutBuffer, config: TrainConfig, scaler, stats: EpisodeStats, curriculum,
                    run: RunState, used: np.ndarray, budgets: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """One rollout of the in-process copies in lockstep (``vector = "serial"``); returns the next observations."""
    cfg, box = config.ppo, envs.single_action_space
    active = used < budgets
    normalising = not isinstance(agent.obs_rms, IdentityNormalizer)
    for t in range(config.n_steps):
        if not active.any():
            break
        if config.smdp:
            set_duration_caps(envs, np.maximum(budgets - used, 1).tolist())
        obs_n = agent.obs_rms.normalize(obs)
        action, logp, value = agent.act(obs_n)
        next_obs, reward, term, trunc, infos = envs.step(np.minimum(np.maximum(action, box.low), box.high))  # np.clip, cheaper
        dur, raw = step_durations(infos, reward)
        dur = np.where(active, dur, 0)  # a copy past its budget steps in lockstep but trains nothing
        used += dur.astype(np.int64)
        out_of_budget = active & (used >= budgets)
        done = term | trunc
        if scaler is not None:
            reward = scaler(reward, done, np.maximum(dur, 1))
        # time limit or end of budget: bootstrap with V(last state), eq. (4); a true termination does not
        bootstrap = active & ((trunc & ~term) | (out_of_budget & ~done))
        for i in (np.flatnonzero(bootstrap) if bootstrap.any() else ()):
            last = unbatch_final(infos, i)[0] if done[i] else next_obs[i]
            v_last = agent.value(agent.obs_rms.normalize(last[None]))[0]
            reward[i] += float(cfg.gamma ** dur[i]) * v_last
        buf.obs[t], buf.actions[t], buf.logprobs[t], buf.values[t] = obs_n, action, logp, value
        buf.rewards[t], buf.dones[t], buf.durations[t] = reward, done | out_of_budget, np.maximum(dur, 1)
        buf.valid[t] = active
        _record_row(envs, stats, run, curriculum, config, infos, dur, raw, done, active)
        if normalising:
            agent.obs_rms.update(next_obs[active])
        obs = next_obs
        active = active & ~out_of_budget
    return obs


def _collect_async(envs: AsyncCopies, agent, buf: RolloutBuffer, config: TrainConfig, scaler, stats: EpisodeStats,
                   curriculum, run: RunState, used: np.ndarray, budgets: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """One rollout with every copy collecting its own decisions; returns each copy's next observation.

    The same transitions as the serial loop's, in the same buffer layout (copy i's
    decisions fill column i from row 0), but each copy samples its decisions in its
    own process from the frozen policy and normaliser, with no round trip per
    decision. Reward scaling, time-limit bootstraps, normaliser updates, episode
    statistics and the curriculum run afterwards, row by row, so timing never
    reaches the numbers (module docstring of :mod:`arl.shared.runs.async_copies`).
    """
    from arl.shared.runs.async_copies import RolloutRequest

    cfg, n_env, n_steps, box = config.ppo, config.num_envs, config.n_steps, envs.single_action_space
    sampler = agent.rollout_sampler()
    if sampler is None:
        raise ToolkitError(f"--vector async needs a policy with a numpy sampler; {type(agent.policy).__name__} "
                           "has none (use --vector serial)")
    requests = [RolloutRequest(sampler, agent.obs_rms, (config.seed, run.updates, i), n_steps,
                               int(max(budgets[i] - used[i], 0)), config.smdp, box.low, box.high)
                for i in range(n_env)]
    collected = envs.workers.rollouts(requests)
    used_before = used.copy()
    rows = np.array([len(c) for c in collected], dtype=int)
    records: list[list] = []   # per copy: (next_obs, reward, term, trunc, info, final), as the serial loop sees them
    obs = obs.copy()
    for i, copy_records in enumerate(collected):
        for t, (obs_n, action, logp, value, next_obs, *_, info, _final) in enumerate(copy_records):
            buf.obs[t, i], buf.actions[t, i], buf.logprobs[t, i], buf.values[t, i] = obs_n, action, logp, value
            used[i] += int(info.get("duration", 1))
            obs[i] = next_obs
        records.append([r[4:] for r in copy_records])

    # ---- afterwards, row by row in copy order: what the serial loop does as it goes ----
    spent = used_before.copy()   # steps each copy had trained when row t began
    for t in range(int(rows.max(initial=0))):
        here = rows > t
        reward, raw, dur = np.zeros(n_env), np.zeros(n_env), np.zeros(n_env)   # dur 0: no decision in this row
        done, term_t, trunc_t = np.zeros(n_env, dtype=bool), np.zeros(n_env, dtype=bool), np.zeros(n_env, dtype=bool)
        infos: dict[str, Any] = {"final_obs": [None] * n_env, "final_info": [None] * n_env,
                                 "step_info": [None] * n_env}
        for i in np.flatnonzero(here):
            _, r, term, trunc, info, final = records[i][t]
            reward[i], term_t[i], trunc_t[i], done[i] = r, term, trunc, term or trunc
            dur[i] = info.get("duration", 1)
            raw[i] = info.get("undiscounted_reward", r)
            infos["step_info"][i] = info
            if final is not None:
                infos["final_obs"][i], infos["final_info"][i] = final
        spent += dur.astype(np.int64)
        out_of_budget = here & (spent >= budgets)
        if scaler is not None:
            reward = scaler(reward, done, np.maximum(dur, 1), mask=here)
        for i in np.flatnonzero(here & ((trunc_t & ~term_t) | (out_of_budget & ~done))):
            last = infos["final_obs"][i] if done[i] else records[i][t][0]
            v_last = agent.value(agent.obs_rms.normalize(np.asarray(last)[None]))[0]
            reward[i] += float(cfg.gamma ** dur[i]) * v_last
        buf.rewards[t, here], buf.dones[t, here] = reward[here], (done | out_of_budget)[here]
        buf.durations[t, here], buf.valid[t] = np.maximum(dur, 1)[here], here
        _record_row(envs, stats, run, curriculum, config, infos, dur, raw, done, here)
        agent.obs_rms.update(np.stack([records[i][t][0] for i in np.flatnonzero(here)]))
    return obs


# -- the training loop -------------------------------------------------------------------
def train(config: TrainConfig | None, out_dir: str | Path, resume: bool = False, progress: bool = True,
          tensorboard: str | Path | None = None, stage: str | None = None) -> Path:
    """Train ``config`` into run directory ``out_dir`` (or continue it with ``resume``); returns the dir.

    With ``resume`` the run's ``checkpoints/latest.pt`` supplies weights,
    optimizer, normaliser, RNG states and counters; ``config`` may be None (the
    saved config is used) or give a larger ``total_timesteps`` to extend the run;
    ``stage``, when given, must match the run's. Rows of ``progress.csv``
    written after that checkpoint are dropped, so the curve has no duplicated
    rows. Env episodes restart at the resume point, so a resumed run is a
    faithful continuation but not bit-identical to an uninterrupted one.
    """
    torch.set_num_threads(1)
    out = Path(out_dir)
    state = None
    if resume:
        config, state = _resume(out, config, stage)
    else:
        if config is None:
            raise ToolkitError("train() needs a TrainConfig unless resume=True")
        if (out / "progress.csv").exists():
            raise ToolkitError(f"{out} already holds a run; pass --resume to continue it or choose another --out")
    if config.env_id is None:
        get_stage(config.stage)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(config.to_dict(), indent=2) + "\n")
    record_run_segment(out, state["timesteps"] if state is not None else 0)  # provenance.json: code, machine

    random.seed(config.seed)
    np.random.seed(config.seed)
    torch.manual_seed(config.seed)
    envs = make_vector_env(config)
    agent = build_agent(config, envs.single_observation_space, envs.single_action_space)
    run = RunState(config, out, agent)
    cfg, n_env, n_steps = config.ppo, config.num_envs, config.n_steps
    scaler = RewardScaler(n_env, cfg.gamma) if cfg.normalize_reward else None
    curriculum = Curriculum(config.curriculum) if config.env_id is None and config.curriculum.enabled else None
    if scaler is not None:
        run.extra["reward_scaler"] = scaler.rms
    if curriculum is not None:
        run.extra["curriculum"] = curriculum
    if state is not None:
        agent.load_state_dict(state["agent"])
        run.timesteps, run.episodes, run.updates = state["timesteps"], state["episodes"], state["updates"]
        restore_rng(state["rng"])
        for key, obj in run.extra.items():
            if key in state:
                obj.load_state_dict(state[key])
    if curriculum is not None:
        set_difficulty(envs, curriculum.difficulty)

    box = envs.single_action_space
    buf = RolloutBuffer(n_steps, n_env, int(np.prod(envs.single_observation_space.shape)), int(np.prod(box.shape)))
    budgets = copy_budgets(config.total_timesteps, n_env)
    # steps each copy has trained so far; on resume the counters are split the same way
    used = copy_budgets(min(run.timesteps, config.total_timesteps), n_env)
    stats = EpisodeStats(n_env, config.stats_window)
    csv_hook = ProgressCsvHook(out, run.timesteps if state is not None else None)
    hooks: list[Hook] = [EvaluationHook(), csv_hook, CheckpointHook()]
    closers = [csv_hook]
    if tensorboard is not None:
        tb = TensorBoardHook(Path(tensorboard))
        hooks.append(tb)
        closers.append(tb)
    if progress:
        bar = ProgressBarHook(config, run.timesteps)
        hooks.append(bar)
        closers.append(bar)

    # the env stream restarts from a seed that depends on where the run is (fresh: config.seed)
    obs, _ = envs.reset(seed=config.seed + 7919 * run.updates)
    agent.obs_rms.update(obs)
    t_start = time.perf_counter()
    try:
        while run.timesteps < config.total_timesteps:
            t0 = time.perf_counter()
            run.steps_before = run.timesteps
            stats.reset_update()
            # ---- collect a rollout (the buffer); stop early only when every copy used its budget ----
            buf.valid[:] = False
            collect = _collect_async if isinstance(envs, AsyncCopies) else _collect_serial
            obs = collect(envs, agent, buf, config, scaler, stats, curriculum, run, used, budgets, obs)
            # ---- advantages and update ----
            agent.advantages(buf, agent.value(agent.obs_rms.normalize(obs)))
            update_stats = agent.update(buf, max(0.0, 1.0 - run.timesteps / config.total_timesteps))
            run.updates += 1
            run.final = run.timesteps >= config.total_timesteps
            elapsed = time.perf_counter() - t0
            run.row = {"timesteps": run.timesteps, "episodes": run.episodes, "updates": run.updates,
                       "level": curriculum.difficulty if curriculum is not None else None, **stats.row(),
                       **stats.option_columns(_low_level_fallbacks(envs)),
                       "steps_per_s": (run.timesteps - run.steps_before) / elapsed,
                       "time_s": time.perf_counter() - t_start, **update_stats}
            for hook in hooks:
                hook(run)
    finally:
        for closer in closers:
            closer.close()
        envs.close()
    if config.eval_episodes > 0 and not (out / "eval.json").exists():
        write_eval_summary(out, agent, config)
    return out


def _resume(out: Path, config: TrainConfig | None, stage: str | None) -> tuple[TrainConfig, dict[str, Any]]:
    """The saved config (with a larger ``total_timesteps`` if asked) and the latest checkpoint of run ``out``."""
    latest = out / "checkpoints" / "latest.pt"
    if not (out / "config.json").exists() or not latest.exists():
        raise ToolkitError(f"cannot resume: {out} is not a training run with checkpoints "
                           "(config.json and checkpoints/latest.pt); drop --resume to start a new run")
    state = read_checkpoint(latest)
    saved = TrainConfig.from_dict(state["config"], f"{latest} (config)")
    if stage is not None and saved.env_id is None and stage != saved.stage:
        raise ToolkitError(f"cannot resume {out} with --stage {stage}: it is a stage-{saved.stage} run "
                           f"(use --stage {saved.stage}, or `arl promote` to move a 2D run to 3D)")
    if config is not None and config.total_timesteps > saved.total_timesteps:
        saved = replace(saved, total_timesteps=config.total_timesteps)
    return saved, state
