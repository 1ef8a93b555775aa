"""One rollout into the buffer: the copies' decisions, then what each decision's reward needs.

:func:`collect_rollout` asks every env copy for its part of the rollout
(:mod:`arl.shared.runs.copies`; copy ``i`` fills column ``i`` of the buffer
from row 0) and then walks the rows in order, copy by copy within a row:

1. the reward is scaled (``ppo.normalize_reward``, SB3's VecNormalize rule, by
   ``gamma^tau`` for a decision of ``tau`` steps);
2. a decision cut by a time limit, or by the end of its copy's step budget,
   gets ``gamma^tau V(s_last)`` added to its reward, eq. (4)'s bootstrap, so
   GAE can treat every episode end as terminal; a true termination does not;
3. the episode counters, the macro-action statistics and the curriculum
   (a promotion takes effect at each copy's next reset);
4. the observation normaliser takes the row's next observations.

Everything shared is updated here, after the copies collected, in a fixed
order: so the same seed gives the same numbers whichever kind of copies ran.

Exact budgets: each copy trains exactly its share of ``total_timesteps``
(:func:`copy_budgets`); a macro-action is capped at what its copy has left,
and a copy that has used its share stops collecting (its last decision
bootstraps like a time limit). So every learner of a comparison trains on the
same number of env steps.
"""

from __future__ import annotations

from collections import Counter, deque
from typing import TYPE_CHECKING, Any

import numpy as np

from arl.shared.control.options import OPTION_NAMES
from arl.shared.errors import ToolkitError
from arl.shared.runs.copies import Decision, RolloutRequest

if TYPE_CHECKING:
    from arl.shared.runs.training import RunState


def copy_budgets(total: int, n_env: int) -> np.ndarray:
    """Primitive steps each env copy trains: ``total // n`` each, the first ``total % n`` one more."""
    return np.array([total // n_env + (1 if i < total % n_env else 0) for i in range(n_env)], dtype=np.int64)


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

    def record_decision(self, info: dict, duration: int) -> None:
        """Which option ran, for how long, and which layer drove each primitive step (SMDP infos)."""
        if "option" not in info:
            return
        self.options[int(info["option"])] += 1
        self.chosen.append(int(info.get("chosen_duration", duration)))
        self.run.append(int(duration))
        layers = info.get("layers") or []
        self.primitive += len(layers)
        self.mpc_steps += sum(1 for layer in layers if str(layer).startswith("mpc"))

    def end_episode(self, i: int, info: dict) -> None:
        self.recent_ret.append(self.ret[i])
        self.recent_len.append(self.length[i])
        self.recent_succ.append(float(info.get("is_success", np.nan)))
        self.ret[i], self.length[i] = 0.0, 0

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


def collect_rollout(run: RunState) -> None:
    """Fill ``run.buffer`` with one rollout of every copy (module docstring); advances ``run``'s counters."""
    config, agent, buf = run.config, run.agent, run.buffer
    sampler = agent.rollout_sampler()
    if sampler is None:
        raise ToolkitError(f"{type(agent.policy).__name__} has no numpy sampler to collect rollouts with")
    box = run.copies.single_action_space
    requests = [RolloutRequest(sampler, agent.obs_rms, (config.seed, run.updates, i), config.n_steps,
                               int(max(run.budgets[i] - run.used[i], 0)), box.low, box.high)
                for i in range(config.num_envs)]
    collected = run.copies.rollouts(requests)
    run.stats.reset_update()
    buf.valid[:] = False
    spent = run.used.copy()   # steps each copy had trained when row t began
    for i, decisions in enumerate(collected):
        for t, d in enumerate(decisions):
            buf.obs[t, i], buf.actions[t, i], buf.logprobs[t, i], buf.values[t, i] = d.obs_norm, d.action, d.logp, d.value
            run.used[i] += int(d.info.get("duration", 1))
            run.obs[i] = d.next_obs
    rows = [len(decisions) for decisions in collected]
    for t in range(max(rows, default=0)):
        _finish_row(run, t, [decisions[t] if t < len(decisions) else None for decisions in collected], spent)


def _finish_row(run: RunState, t: int, row: list[Decision | None], spent: np.ndarray) -> None:
    """Row ``t`` of the buffer: rewards, bootstraps, ends and counters (steps 1-4 of the module docstring)."""
    agent, buf, gamma, n_env = run.agent, run.buffer, run.config.ppo.gamma, len(row)
    here = np.array([d is not None for d in row])
    reward, raw, dur = np.zeros(n_env), np.zeros(n_env), np.zeros(n_env)   # dur 0: no decision in this row
    term, trunc = np.zeros(n_env, dtype=bool), np.zeros(n_env, dtype=bool)
    for i in np.flatnonzero(here):
        d = row[i]
        reward[i], term[i], trunc[i] = d.reward, d.terminated, d.truncated
        dur[i] = d.info.get("duration", 1)
        raw[i] = d.info.get("undiscounted_reward", d.reward)
    done = term | trunc
    spent += dur.astype(np.int64)
    out_of_budget = here & (spent >= run.budgets)
    if run.scaler is not None:
        reward = run.scaler(reward, done, np.maximum(dur, 1), mask=here)
    for i in np.flatnonzero(here & ((trunc & ~term) | (out_of_budget & ~done))):   # eq. (4)'s bootstrap
        last = row[i].final[0] if done[i] else row[i].next_obs
        reward[i] += float(gamma ** dur[i]) * agent.value(agent.obs_rms.normalize(np.asarray(last)[None]))[0]
    buf.rewards[t, here], buf.dones[t, here] = reward[here], (done | out_of_budget)[here]
    buf.durations[t, here], buf.valid[t] = np.maximum(dur, 1)[here], here
    _count(run, row, here, dur, raw, done)
    agent.obs_rms.update(np.stack([row[i].next_obs for i in np.flatnonzero(here)]))


def _count(run: RunState, row: list[Decision | None], here: np.ndarray, dur: np.ndarray, raw: np.ndarray,
           done: np.ndarray) -> None:
    """Macro-action statistics, returns, finished episodes and the curriculum of one row."""
    stats = run.stats
    if run.config.smdp:
        for i in np.flatnonzero(here):
            stats.record_decision(row[i].info, int(dur[i]))
    stats.ret += np.where(here, raw, 0.0)
    stats.length += dur.astype(int)
    run.timesteps += int(dur.sum())
    for i in np.flatnonzero(done & here):
        info = row[i].final[1] if row[i].final is not None else row[i].info
        stats.end_episode(i, info)
        run.episodes += 1
        if run.curriculum is not None and run.curriculum.record(bool(info.get("is_success"))):
            run.copies.set_difficulty(run.curriculum.difficulty)   # takes effect at each copy's next reset
