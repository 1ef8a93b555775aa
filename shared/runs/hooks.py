"""What runs after every update: the progress.csv row, evaluation, checkpoints, the bar, TensorBoard.

Each hook is a callable ``hook(run)`` reading :class:`arl.shared.runs.training.RunState`
(its counters and ``run.row``, the update's numbers); SB3 hangs the same things
on its callbacks. Evaluation during training runs the deterministic policy on
the run's fixed validation suite through the same controllers as ``arl evaluate``.
"""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from arl.shared.control.options import OPTION_NAMES
from arl.shared.errors import ToolkitError
from arl.shared.files import write_json
from arl.shared.rl.ppo import PPOAgent
from arl.shared.runs.agents import controller_for_agent
from arl.shared.runs.checkpoints import save_checkpoint
from arl.shared.runs.config import TrainConfig, training_levels
from arl.shared.runs.vector_env import make_env

if TYPE_CHECKING:
    from arl.shared.runs.training import RunState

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
    if config.env_id is not None:
        returns, successes, lengths = _gym_episodes(agent, config)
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


def _gym_episodes(agent: PPOAgent, config: TrainConfig) -> tuple[list, list, list]:
    """``eval_episodes`` seeded deterministic episodes of a generic gymnasium env."""
    returns, successes, lengths = [], [], []
    env = make_env(config)
    for k in range(config.eval_episodes):
        obs, _ = env.reset(seed=config.eval_seed + k)
        done, ret, n, info = False, 0.0, 0, {}
        while not done:
            action, _, _ = agent.act(agent.obs_rms.normalize(obs[None]), deterministic=True)
            action = np.clip(action[0], env.action_space.low, env.action_space.high)
            obs, r, term, trunc, info = env.step(action)
            ret, n, done = ret + float(r), n + 1, term or trunc
        returns.append(ret)
        lengths.append(n)
        successes.append(float(info.get("is_success", np.nan)))
    env.close()
    return returns, successes, lengths


def write_eval_summary(out: Path, agent: PPOAgent, config: TrainConfig) -> dict[str, Any]:
    """Evaluate the final policy on the validation suite (the metrics of ``arl evaluate``); write ``eval.json``."""
    if config.env_id is None:
        from arl.shared.runs.evaluation import evaluate

        summary = evaluate(controller_for_agent(agent, config), validation_suite(config), config.env, config.stage)
    else:
        summary = {"summary": evaluate_agent(agent, config)}
    summary = {"algo": config.algo, "env": config.env_id or config.stage, "suite_seed": config.eval_seed,
               **summary}
    write_json(out / "eval.json", summary, indent=2)
    return summary


# -- the hooks ------------------------------------------------------------------------------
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


def read_progress_rows(path: Path, up_to: int) -> tuple[list[dict[str, str]], int]:
    """The rows of ``progress.csv`` a resume at step ``up_to`` keeps, and how many it cuts.

    Kept: whole rows (every column, the counters numbers) in increasing steps up to ``up_to``; the first
    row that is not is where the file is cut (a partial last row, rows after the checkpoint).
    """
    if not path.exists():
        return [], 0
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    kept: list[dict[str, str]] = []
    for row in rows:
        try:
            step = int(float(row["timesteps"]))
            whole = None not in row and all(row.get(c) is not None for c in PROGRESS_COLUMNS)
        except (KeyError, TypeError, ValueError):
            break
        if not whole or step > up_to or (kept and step <= int(float(kept[-1]["timesteps"]))):
            break
        kept.append(row)
    return kept, len(rows) - len(kept)


class ProgressCsvHook:
    """Appends the update's row to ``progress.csv`` (on resume, the rows after the checkpoint are cut)."""

    def __init__(self, out: Path, resumed_at: int | None):
        path = out / "progress.csv"
        rows, self.cut = read_progress_rows(path, resumed_at) if resumed_at is not None else ([], 0)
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


def write_checkpoint(run: RunState) -> None:
    """``checkpoints/step_*.pt`` and ``latest.pt`` of the run as it stands."""
    counters = {"timesteps": run.timesteps, "episodes": run.episodes, "updates": run.updates}
    extra = {k: v.state_dict() for k, v in run.extra.items()}
    ckpt_dir = run.out / "checkpoints"
    save_checkpoint(ckpt_dir / f"step_{run.timesteps:08d}.pt", run.agent, run.config, counters, extra)
    save_checkpoint(ckpt_dir / "latest.pt", run.agent, run.config, counters, extra)


class CheckpointHook:
    """Writes a checkpoint every ``checkpoint_every`` steps, every ``checkpoint_minutes`` of wall-clock, and at the end."""

    def __init__(self) -> None:
        self.last = time.monotonic()

    def __call__(self, run: RunState) -> None:
        cfg = run.config
        due = _crossed(run.steps_before, run.timesteps, cfg.checkpoint_every)
        late = cfg.checkpoint_minutes > 0 and time.monotonic() - self.last >= 60.0 * cfg.checkpoint_minutes
        if run.final or due or late:
            write_checkpoint(run)
            self.last = time.monotonic()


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
