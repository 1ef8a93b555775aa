"""The env copies a rollout is collected from: all in this process, or one process each.

Every copy collects its own part of the rollout (:func:`collect`): up to
``n_steps`` decisions, or its remaining step budget, with the policy's numpy
sampler and the observation normaliser both frozen for the rollout, drawing
from its own random stream seeded by ``(seed, update, copy)``. So a copy's
decisions depend only on that stream and the frozen policy, never on the
other copies or on timing, and both kinds of copies give the same records:

* :class:`InProcessCopies` (``TrainConfig.vector = "serial"``): the copies
  one after another in the training process;
* :class:`ProcessCopies` (``"async"``): each copy in its own subprocess, all
  collecting at once, while the training process waits. No copy waits for
  another's macro-action to end, which a lockstep vector env would make it
  do (``arl bench cores`` measures both).

Both have the small interface the training loop uses (``reset``, ``rollouts``,
``set_difficulty``, ``fallbacks``, ``close``) and the spaces the agent is built
from. What happens to the records afterwards -- reward scaling, time-limit
bootstraps, normaliser updates, episode counters and the curriculum -- is the
same code for both (:mod:`arl.shared.runs.rollout`).
"""

from __future__ import annotations

import multiprocessing as mp
import traceback
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from arl.shared.errors import ToolkitError
from arl.shared.runs.config import TrainConfig
from arl.shared.runs.processes import die_with_parent
from arl.shared.runs.vector_env import EnvFactory, make_env


@dataclass
class RolloutRequest:
    """What a copy needs to collect its rollout on its own: the frozen policy and normaliser, its stream."""

    sampler: Any
    """the policy's numpy sampler (``PPOAgent.rollout_sampler``): ``act(obs_norm, deterministic, rng)``"""
    normaliser: Any
    """the observation normaliser, frozen for the rollout"""
    entropy: tuple[int, ...]
    """the sampling stream's seed, (seed, update, copy)"""
    n_steps: int
    """decisions to collect at most"""
    budget: int
    """primitive steps this copy may still train"""
    low: np.ndarray
    high: np.ndarray
    """the action box the sampled actions are clipped to"""


class Decision(NamedTuple):
    """One decision of one copy, as the env returned it (``final``: the ended episode's last obs and info)."""

    obs_norm: np.ndarray
    action: np.ndarray
    logp: float
    value: float
    next_obs: np.ndarray
    reward: float
    terminated: bool
    truncated: bool
    info: dict
    final: tuple[np.ndarray, dict] | None


def collect(env, obs: np.ndarray, request: RolloutRequest) -> tuple[list[Decision], np.ndarray]:
    """One copy's rollout: up to ``n_steps`` decisions or its remaining step budget, same-step autoreset.

    A macro-action is capped at the steps left in the budget (``OptionsWrapper.duration_cap``), so the
    copy stops at exactly its budget. Returns the decisions and the observation to continue from.
    """
    rng = np.random.default_rng(np.random.SeedSequence(request.entropy))
    options = hasattr(env, "duration_cap")
    records, used = [], 0
    while len(records) < request.n_steps and used < request.budget:
        obs_n = request.normaliser.normalize(obs[None])
        action, logp, value = request.sampler.act(obs_n, False, rng)
        if options:
            env.duration_cap = int(max(request.budget - used, 1))
        next_obs, reward, term, trunc, info = env.step(np.clip(action[0], request.low, request.high))
        final = None
        if term or trunc:
            final = (next_obs, info)
            next_obs, _ = env.reset()
        used += int(info.get("duration", 1))
        records.append(Decision(obs_n[0], action[0], float(logp[0]), float(value[0]), next_obs, float(reward),
                                bool(term), bool(trunc), info, final))
        obs = next_obs
    return records, obs


def low_level_fallbacks(env) -> int | None:
    """The MPC layer's fallback count of one env copy so far (None when it has no MPC)."""
    low = getattr(getattr(env, "config", None), "low_level", None)
    if low is None or not hasattr(low, "diagnostics"):
        return None
    return int(low.diagnostics().get("mpc_fallbacks") or 0)


class _Spaces:
    """The spaces of one copy, what the agent is built from."""

    def _probe(self, config: TrainConfig) -> None:
        probe = make_env(config)
        self.single_observation_space, self.single_action_space = probe.observation_space, probe.action_space
        probe.close()
        self.num_envs = config.num_envs


class InProcessCopies(_Spaces):
    """``vector = "serial"``: the copies in this process, each collecting its rollout in turn."""

    def __init__(self, config: TrainConfig):
        self.envs = [EnvFactory(config.to_dict())() for _ in range(config.num_envs)]
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.num_envs = len(self.envs)
        self._obs: list[np.ndarray] = []

    def reset(self, seed: int) -> np.ndarray:
        self._obs = [env.reset(seed=seed + i)[0] for i, env in enumerate(self.envs)]
        return np.stack(self._obs).astype(np.float32)

    def rollouts(self, requests: list[RolloutRequest]) -> list[list[Decision]]:
        out = []
        for i, (env, request) in enumerate(zip(self.envs, requests)):
            records, self._obs[i] = collect(env, self._obs[i], request)
            out.append(records)
        return out

    def set_difficulty(self, level: int) -> None:
        for env in self.envs:
            env.unwrapped.set_difficulty(level)

    def fallbacks(self) -> int | None:
        counts = [c for c in map(low_level_fallbacks, self.envs) if c is not None]
        return sum(counts) if counts else None

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _worker(conn, factory) -> None:
    """One env copy in its own process: reset, rollout, set_difficulty, fallbacks, close."""
    die_with_parent()   # a killed `arl train` leaves no copy behind, blocked on its pipe
    env = None
    obs = None
    try:
        env = factory()
        while True:
            command, payload = conn.recv()
            if command == "rollout":
                records, obs = collect(env, obs, payload)
                conn.send(("ok", records))
            elif command == "reset":
                obs, _ = env.reset(seed=payload)
                conn.send(("ok", obs))
            elif command == "set_difficulty":
                env.unwrapped.set_difficulty(payload)
                conn.send(("ok", None))
            elif command == "fallbacks":
                conn.send(("ok", low_level_fallbacks(env)))
            elif command == "close":
                conn.send(("ok", None))
                break
    except (KeyboardInterrupt, EOFError):
        pass
    except Exception:  # noqa: BLE001 - reported to the training process, which raises it
        try:
            conn.send(("error", traceback.format_exc()))
        except (BrokenPipeError, OSError):
            pass
    finally:
        if env is not None:
            env.close()
        conn.close()


class ProcessCopies(_Spaces):
    """``vector = "async"``: every copy in its own subprocess, all collecting their rollouts at once."""

    def __init__(self, config: TrainConfig):
        self._probe(config)
        context = mp.get_context("fork")
        self.pipes, self.processes = [], []
        for _ in range(config.num_envs):
            parent, child = context.Pipe()
            process = context.Process(target=_worker, args=(child, EnvFactory(config.to_dict())), daemon=True)
            process.start()
            child.close()
            self.pipes.append(parent)
            self.processes.append(process)

    def _died(self, i: int) -> ToolkitError:
        """The one line that says copy ``i``'s process is gone (killed, or crashed in native code)."""
        process = self.processes[i]
        process.join(timeout=1.0)
        code = process.exitcode
        how = ("is still running but closed its pipe" if code is None
               else f"was killed by signal {-code}" if code < 0 else f"exited with status {code}")
        return ToolkitError(f"env copy {i} (process {process.pid}) {how}; the run stopped. Resume it with "
                            "--resume, or run with --vector serial to see why")

    def _call_all(self, command: str, payloads: list) -> list:
        for i, (pipe, payload) in enumerate(zip(self.pipes, payloads)):
            try:
                pipe.send((command, payload))
            except OSError:   # BrokenPipeError, ConnectionResetError: the copy is gone
                raise self._died(i) from None
        return [self._reply(i) for i in range(self.num_envs)]

    def _reply(self, i: int):
        try:
            status, payload = self.pipes[i].recv()
        except (EOFError, OSError):   # BrokenPipeError, ConnectionResetError: the copy is gone
            raise self._died(i) from None
        if status == "error":
            raise RuntimeError(f"env copy {i} failed:\n{payload}")
        return payload

    def reset(self, seed: int) -> np.ndarray:
        return np.stack(self._call_all("reset", [seed + i for i in range(self.num_envs)])).astype(np.float32)

    def rollouts(self, requests: list[RolloutRequest]) -> list[list[Decision]]:
        return self._call_all("rollout", requests)

    def set_difficulty(self, level: int) -> None:
        self._call_all("set_difficulty", [level] * self.num_envs)

    def fallbacks(self) -> int | None:
        counts = [c for c in self._call_all("fallbacks", [None] * self.num_envs) if c is not None]
        return int(sum(counts)) if counts else None

    def close(self) -> None:
        for pipe in self.pipes:
            try:
                pipe.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for process in self.processes:
            process.join(timeout=5)
            if process.is_alive():
                process.terminate()
        for pipe in self.pipes:
            pipe.close()


def make_copies(config: TrainConfig) -> InProcessCopies | ProcessCopies:
    """The training copies of ``config``: in this process (``vector = "serial"``) or one process each."""
    if config.vector == "serial":
        return InProcessCopies(config)
    if config.vector == "async":
        return ProcessCopies(config)
    raise ToolkitError(f"unknown vector mode {config.vector!r}; use 'serial' or 'async'")
