"""Env copies in subprocesses that each collect their own rollout: both cores, no lockstep.

``TrainConfig.vector = "async"``. A vector env steps its copies in lockstep:
every copy waits at each decision for the slowest. For the SMDP agents that
wait is most of the time, since one copy's macro-action may last 3 primitive
steps and the other's 200 (measured with gymnasium's ``AsyncVectorEnv``: 2
subprocess copies trained the hybrid at 0.91x (2D) and 1.05x (3D) of one
in-process loop). Here each copy lives in its own process (:class:`CopyWorkers`)
and collects its whole rollout there (:func:`collect`): it is sent the policy's
numpy sampler and the observation normaliser, both frozen for the rollout, and
samples its own decisions. A first version kept the policy in the training
process and sent each decision down a pipe; three processes on two cores then
waited on each other's scheduling (the copies idled 20 % of the time), and the
2D hybrid trained only 1.43x faster than one process. Now the training process
sleeps while the copies collect: 2.0-2.6x for the options agents, 1.1-1.4x for
flat PPO (``arl bench cores``).

Each copy fills its own column of the rollout buffer (``n_steps`` decisions,
or fewer when its step budget runs out), so the buffer, the advantages and the
update are the serial loop's. What differs from ``"serial"``, and why the
same seed gives the same numbers on every run all the same:

==========================================  ==========================================================
serial (in-process, lockstep)               async (a process per copy, its own rollout)
==========================================  ==========================================================
one sampling stream for all copies          one per copy and update, seeded by (seed, update, copy)
the options agent samples in torch          in numpy (the same distribution, log-probs and values)
observation normaliser updated every step   frozen during a rollout, updated after it, row by row
reward scaler and time-limit bootstraps     the same, applied after the rollout, row by row
  applied as each row is collected
curriculum level changes at the next reset  at the first reset after the rollout it was earned in
==========================================  ==========================================================

Each copy's decisions depend only on its own stream and the frozen policy and
normaliser, and everything shared (normaliser, reward scaler, episode counters,
curriculum) is updated after the rollout in a fixed order (row, then copy). So
async and serial runs of one seed differ, and each is reproducible
(``tests/test_vector_env.py``).
"""

from __future__ import annotations

import multiprocessing as mp
import traceback
from dataclasses import dataclass
from typing import Any

import numpy as np

from arl.shared.errors import ToolkitError
from arl.shared.runs.processes import die_with_parent


def collect(env, obs: np.ndarray, request: RolloutRequest) -> tuple[list[tuple], np.ndarray]:
    """One copy's rollout: up to ``n_steps`` decisions or its remaining step budget, same-step autoreset.

    Returns one record per decision, ``(obs_n, action, logp, value, next_obs, reward,
    terminated, truncated, info, final)`` with ``final = (obs, info)`` of an episode that
    ended there, and the observation to continue from.
    """
    rng = np.random.default_rng(np.random.SeedSequence(request.entropy))
    records, used = [], 0
    while len(records) < request.n_steps and used < request.budget:
        obs_n = request.normaliser.normalize(obs[None])
        action, logp, value = request.sampler.act(obs_n, False, rng)
        if request.smdp:   # the last macro-action stops at the budget
            env.duration_cap = int(max(request.budget - used, 1))
        next_obs, reward, term, trunc, info = env.step(np.clip(action[0], request.low, request.high))
        final = None
        if term or trunc:
            final = (next_obs, info)
            next_obs, _ = env.reset()
        used += int(info.get("duration", 1))
        records.append((obs_n[0], action[0], float(logp[0]), float(value[0]), next_obs, float(reward), bool(term),
                        bool(trunc), info, final))
        obs = next_obs
    return records, obs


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
    budget: int
    """primitive steps this copy may still train"""
    smdp: bool
    low: np.ndarray
    high: np.ndarray


def _worker(conn, factory) -> None:
    """One env copy: reset, rollout, set_difficulty, fallbacks, close."""
    env = None
    obs = None
    die_with_parent()   # a killed `arl train` leaves no copy behind, blocked on its pipe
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
                low = getattr(getattr(env, "config", None), "low_level", None)
                count = low.diagnostics().get("mpc_fallbacks") if low is not None and hasattr(low, "diagnostics") else None
                conn.send(("ok", count))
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


class CopyWorkers:
    """``n`` env copies, one subprocess each: ``reset``, then ``rollouts`` (every copy collects its own at once)."""

    def __init__(self, factories: list):
        context = mp.get_context("fork")
        self.pipes, self.processes = [], []
        for factory in factories:
            parent, child = context.Pipe()
            process = context.Process(target=_worker, args=(child, factory), daemon=True)
            process.start()
            child.close()
            self.pipes.append(parent)
            self.processes.append(process)
        self.num_envs = len(factories)

    def _died(self, i: int) -> ToolkitError:
        """The one line that says copy ``i``'s process is gone (killed, or crashed in native code)."""
        process = self.processes[i]
        process.join(timeout=1.0)
        code = process.exitcode
        how = ("is still running but closed its pipe" if code is None
               else f"was killed by signal {-code}" if code < 0 else f"exited with status {code}")
        return ToolkitError(f"env copy {i} (process {process.pid}) {how}; the run stopped. Resume it with "
                            "--resume, or run with --vector serial to see why")

    def _reply(self, i: int):
        try:
            status, payload = self.pipes[i].recv()
        except (EOFError, OSError):   # BrokenPipeError, ConnectionResetError: the copy is gone
            raise self._died(i) from None
        if status == "error":
            raise RuntimeError(f"env copy {i} failed:\n{payload}")
        return payload

    def call_all(self, command: str, payloads: list) -> list:
        for i, (pipe, payload) in enumerate(zip(self.pipes, payloads)):
            try:
                pipe.send((command, payload))
            except OSError:   # BrokenPipeError, ConnectionResetError
                raise self._died(i) from None
        return [self._reply(i) for i in range(self.num_envs)]

    def reset(self, seed: int) -> np.ndarray:
        return np.stack(self.call_all("reset", [seed + i for i in range(self.num_envs)]))

    def set_difficulty(self, level: int) -> None:
        self.call_all("set_difficulty", [level] * self.num_envs)

    def fallbacks(self) -> int | None:
        counts = [c for c in self.call_all("fallbacks", [None] * self.num_envs) if c is not None]
        return int(sum(counts)) if counts else None

    def rollouts(self, requests: list[RolloutRequest]) -> list[list[tuple]]:
        """Every copy collects its rollout at once, each in its own process (:func:`collect`)."""
        return self.call_all("rollout", requests)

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

