"""The controller interface and the baseline controllers.

A controller drives the env one primitive (control) step at a time::

    controller.reset(env.unwrapped)          # after env.reset(); env gives goal, world, config
    action = controller.act(obs, info)       # normalised EE velocity in [-1, 1]^dim

``decisions`` counts the high-level decisions taken in the current episode
(one per step for flat controllers, one per macro-action for SMDP agents).

Baselines: ``hold`` (zero command: the sanity check of collision detection),
``random`` (uniform actions) and ``greedy`` (straight-line proportional control
toward the goal, no avoidance). Learned agents and the MPC plug in through
:func:`register_controller`.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol

import numpy as np

from shared.errors import ToolkitError
from shared.task.observation import unpack_observation
from shared.world.kinematics import clip_speed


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

    def __init__(self, dim: int, seed: int = 0, gain: float = 4.0):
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
        # cap the norm, not each axis, so the direction is kept
        command = clip_speed(self.gain * (parts["goal"] - parts["ee"]), self.speed_limit)
        return (command / self.speed_limit).astype(np.float32)


_FACTORIES: dict[str, Callable[..., Controller]] = {
    "hold": HoldController,
    "random": RandomController,
    "greedy": GreedyController,
}


def register_controller(name: str, factory: Callable[..., Controller]) -> None:
    """Make ``make_controller(name, dim, **kwargs)`` build ``factory(dim, **kwargs)``."""
    _FACTORIES[name] = factory


def controller_names() -> list[str]:
    return sorted(_FACTORIES)


def make_controller(name: str, dim: int, **kwargs) -> Controller:
    if name not in _FACTORIES:
        raise ToolkitError(f"unknown controller {name!r}; known: {', '.join(controller_names())}")
    return _FACTORIES[name](dim, **kwargs)
