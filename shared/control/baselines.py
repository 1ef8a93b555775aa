"""The controller interface and the baseline controllers.

A controller drives the env one primitive (control) step at a time::

    controller.reset(env.unwrapped)          # after env.reset(); env gives goal, world, config
    action = controller.act(obs, info)       # normalised EE velocity in [-1, 1]^dim

``decisions`` counts the high-level decisions taken in the current episode
(one per step for flat controllers, one per macro-action for SMDP agents).

Baselines: ``hold`` (zero command: the sanity check of collision detection),
``random`` (uniform actions) and ``greedy`` (straight-line proportional control
toward the goal, no avoidance). Controllers are built by name through
:mod:`arl.shared.runs.registry`.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from arl.shared.task.observation import unpack_observation
from arl.shared.world.kinematics import DEFAULT_GAIN, proportional_command


class Controller(Protocol):
    name: str
    decisions: int

    def reset(self, env) -> None: ...

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray: ...


class HoldController:
    """Commands zero velocity: the arm stays put (obstacles may still hit it)."""

    name = "hold"

    def __init__(self, dim: int, seed: int = 0):
        self.dim = dim
        self.decisions = 0

    def reset(self, env) -> None:
        self.decisions = 0

    def act(self, obs, info):
        self.decisions += 1
        return np.zeros(self.dim, dtype=np.float32)


class RandomController:
    """Uniform random actions; reseeded from the scenario seed at every reset."""

    name = "random"

    def __init__(self, dim: int, seed: int = 0):
        self.dim = dim
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.decisions = 0

    def reset(self, env) -> None:
        scenario_seed = env.scenario.seed if getattr(env, "scenario", None) else 0
        self.rng = np.random.default_rng([self.seed, scenario_seed])
        self.decisions = 0

    def act(self, obs, info):
        self.decisions += 1
        return self.rng.uniform(-1.0, 1.0, self.dim).astype(np.float32)


class GreedyController:
    """Straight-line proportional control toward the goal, with no obstacle avoidance.

    ``v = gain * (goal - ee)``, capped at the speed limit: full speed far away,
    slowing down inside ``speed_limit / gain`` metres of the goal.
    """

    name = "greedy"

    def __init__(self, dim: int, seed: int = 0, gain: float = DEFAULT_GAIN):
        self.dim = dim
        self.gain = gain
        self.speed_limit = 0.5
        self.decisions = 0

    def reset(self, env) -> None:
        self.speed_limit = env.config.speed_limit
        self.decisions = 0

    def act(self, obs, info):
        self.decisions += 1
        parts = unpack_observation(obs, self.dim)
        command = proportional_command(parts["goal"], parts["ee"], self.gain, self.speed_limit)
        return (command / self.speed_limit).astype(np.float32)
