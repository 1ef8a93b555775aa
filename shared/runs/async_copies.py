"""Env copies in subprocesses that each run their own stream of decisions: both cores, no lockstep.

``TrainConfig.vector = "async"``. A vector env steps its copies in lockstep:
every copy waits at each decision for the slowest. For the SMDP agents that
wait is most of the time, since one copy's macro-action may last 3 primitive
steps and the other's 200 (measured with gymnasium's ``AsyncVectorEnv``: 2
subprocess copies trained the hybrid at 0.91x (2D) and 1.05x (3D) of one
in-process loop). Here each copy lives in its own process (:class:`CopyWorkers`)
and is sent its next decision as soon as it has finished the last one; the
policy stays in the training process and acts on one observation at a time.

Each copy fills its own column of the rollout buffer (``n_steps`` decisions,
or fewer when its step budget runs out), so the buffer, the advantages and the
update are the serial loop's. What differs from ``"serial"``, and why the
same seed gives the same numbers on every run all the same:

==========================================  ==========================================================
serial (in-process, lockstep)               async (a process per copy, a stream of decisions each)
==========================================  ==========================================================
one sampling stream for all copies          one per copy and update, seeded by (seed, update, copy)
observation normaliser updated every step   frozen during a rollout, updated after it, row by row
reward scaler and time-limit bootstraps     the same, applied after the rollout, row by row
  applied as each row is collected
curriculum level changes at the next reset  at the first reset after the rollout it was earned in
==========================================  ==========================================================

Arrival order depends on timing; nothing that reaches the numbers does: each
copy's actions depend only on its own stream and the frozen normaliser, and
everything shared (normaliser, reward scaler, episode counters, curriculum) is
updated after the rollout in a fixed order (row, then copy). So async and
serial runs of one seed differ, and each is reproducible (``tests/test_vector_env.py``).
"""

from __future__ import annotations

import multiprocessing as mp
import traceback
from multiprocessing.connection import wait
from typing import Any

import numpy as np
import torch

from shared.errors import ToolkitError


def _worker(conn, factory) -> None:
    """One env copy: reset, step (with same-step autoreset), set_difficulty, diagnostics, close."""
    env = None
    try:
        env = factory()
        while True:
            command, payload = conn.recv()
            if command == "step":
                action, cap = payload
                if cap is not None:
                    env.duration_cap = int(cap)
                obs, reward, term, trunc, info = env.step(action)
                final = None
                if term or trunc:
                    final = (obs, info)
                    obs, _ = env.reset()
                conn.send(("ok", (obs, float(reward), bool(term), bool(trunc), info, final)))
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
    """``n`` env copies, one subprocess each, stepped one at a time: ``send(i, action)``, then ``receive()``."""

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
        self._index = {id(pipe): i for i, pipe in enumerate(self.pipes)}

    def _reply(self, i: int):
        try:
            status, payload = self.pipes[i].recv()
        except EOFError:
            raise ToolkitError(f"env copy {i} (a subprocess) died; run with --vector serial to see why") from None
        if status == "error":
            raise RuntimeError(f"env copy {i} failed:\n{payload}")
        return payload

    def call_all(self, command: str, payloads: list) -> list:
        for pipe, payload in zip(self.pipes, payloads):
            pipe.send((command, payload))
        return [self._reply(i) for i in range(self.num_envs)]

    def reset(self, seed: int) -> np.ndarray:
        return np.stack(self.call_all("reset", [seed + i for i in range(self.num_envs)]))

    def set_difficulty(self, level: int) -> None:
        self.call_all("set_difficulty", [level] * self.num_envs)

    def fallbacks(self) -> int | None:
        counts = [c for c in self.call_all("fallbacks", [None] * self.num_envs) if c is not None]
        return int(sum(counts)) if counts else None

    def send(self, i: int, action: np.ndarray, cap: int | None) -> None:
        self.pipes[i].send(("step", (action, cap)))

    def receive(self, waiting: list[int]) -> list[tuple[int, Any]]:
        """The replies of the copies in ``waiting`` that are ready (at least one), in copy order."""
        ready = wait([self.pipes[i] for i in waiting])
        return [(i, self._reply(i)) for i in sorted(self._index[id(pipe)] for pipe in ready)]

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


def copy_streams(seed: int, update: int, n: int) -> list[tuple[np.random.Generator, torch.Generator]]:
    """Each copy's sampling streams for one rollout (numpy and torch), from (seed, update, copy)."""
    streams = []
    for i in range(n):
        sequence = np.random.SeedSequence([seed, update, i])
        torch_seed = int(sequence.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))
        streams.append((np.random.default_rng(sequence), torch.Generator().manual_seed(torch_seed)))
    return streams
