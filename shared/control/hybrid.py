"""The hybrid control layer (paper section III-C) and the MPC-only baseline.

    RL policy:   global planning, picks macro-actions (options) and durations;
    MPC module:  "activated for precise positioning near the goal and for
                 obstacle avoidance, where small corrective motions are required".

The paper does not say when exactly the MPC takes over. This toolkit's rule is
one function, :func:`select_layer`, with its thresholds in
:class:`HybridConfig`:

==========================================  =============  ===========================
condition (checked in this order)           layer          MPC reference
==========================================  =============  ===========================
goal distance < ``goal_radius``             ``mpc-goal``   the goal
clearance < ``obstacle_distance``           ``mpc-avoid``  the option's waypoint
otherwise                                   ``option``     (the option's own P-control)
==========================================  =============  ===========================

In both MPC layers the obstacles enter the QP as constraints (eq. 7), inflated
by the arm's half-thickness at the end effector (``StageSpec.ee_radius``), so
the MPC keeps the end effector -- not the whole arm -- clear; the arm's other
links are the RL policy's job.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numpy as np

from shared.control.config import HybridConfig, MPCConfig, arm_mpc_config  # noqa: F401
from shared.control.mpc import MPCController, MPCResult
from shared.control.options import proportional_low_level

OPTION, MPC_GOAL, MPC_AVOID, MPC = "option", "mpc-goal", "mpc-avoid", "mpc"


def select_layer(goal_distance: float, clearance: float, config: HybridConfig) -> str:
    """The switching rule of the hybrid controller (section III-C): which layer acts this step."""
    if goal_distance < config.goal_radius:
        return MPC_GOAL
    if clearance < config.obstacle_distance:
        return MPC_AVOID
    return OPTION


class EnvMPC:
    """An :class:`~shared.control.mpc.MPCController` fitted to an env: speed, period, workspace, link radius."""

    def __init__(self, config: MPCConfig | None = None, use_side_hint: bool = True):
        self.base_config = config or arm_mpc_config()
        self.use_side_hint = use_side_hint
        self.mpc: MPCController | None = None
        self._key: tuple | None = None
        self.last: MPCResult | None = None
        self.steps = 0
        self.fallbacks = 0
        self.solve_ms: list[float] = []

    def _controller_for(self, env) -> MPCController:
        scenario = env.scenario
        key = (env.dim, scenario.workspace_low, scenario.workspace_high, env.config.speed_limit,
               env.world.control_period)
        if self.mpc is None or key != self._key:  # built once per workspace: DPP compile is ~50 ms
            cfg = MPCConfig(**{**asdict(self.base_config), "speed_limit": env.config.speed_limit,
                               "dt": env.world.control_period})
            self.mpc = MPCController(cfg, env.dim, scenario.workspace_low, scenario.workspace_high)
            self._key = key
        return self.mpc

    def reset(self) -> None:
        if self.mpc is not None:
            self.mpc.reset()

    def _side_hint(self, env):
        """Pass obstacles on the base's side: the links lie between base and end effector."""
        return np.asarray(env.stage.base, dtype=float) if self.use_side_hint else None

    def command(self, env, reference: np.ndarray) -> np.ndarray:
        """Solve eq. (7) toward ``reference`` from the env's state; returns a normalised action."""
        mpc = self._controller_for(env)
        world = env.world
        obstacles = world.obstacles
        # the thickness around the planned point: in 3D the hand's (0.056 m), not the base's (0.15 m),
        # or goals near an obstacle sit inside its inflated constraint and the MPC stops short
        inflate = env.stage.ee_radius if env.stage.ee_radius is not None else env.stage.link_radius
        result = mpc.solve(world.ee_position, world.ee_velocity, reference,
                           (obstacles.positions, obstacles.velocities, obstacles.radii + inflate),
                           side_hint=self._side_hint(env))
        self.last = result
        self.steps += 1
        self.fallbacks += int(result.fallback)
        self.solve_ms.append(result.solve_ms)
        return env.action_from_command(result.command).astype(np.float32)

    def reset_diagnostics(self) -> None:
        self.steps, self.fallbacks, self.solve_ms = 0, 0, []

    def diagnostics(self) -> dict[str, Any]:
        """``mpc_steps``, ``mpc_solve_ms_median`` and ``mpc_fallbacks`` so far."""
        return {"mpc_steps": self.steps,
                "mpc_solve_ms_median": float(np.median(self.solve_ms)) if self.solve_ms else None,
                "mpc_fallbacks": self.fallbacks}


class MPCBaselineController:
    """``mpc``: the MPC alone drives the end effector to the goal (a baseline the paper does not report)."""

    name = "mpc"

    def __init__(self, dim: int, seed: int = 0, config: MPCConfig | None = None):
        self.dim = dim
        self.layer = MPC
        self.env_mpc = EnvMPC(config)
        self.decisions = 0

    def reset(self, env) -> None:
        self.env = env
        self.env_mpc.reset()
        self.decisions = 0

    def act(self, obs, info):
        self.decisions += 1
        return self.env_mpc.command(self.env, self.env.goal)

    def reset_diagnostics(self) -> None:
        self.env_mpc.reset_diagnostics()

    def diagnostics(self) -> dict[str, Any]:
        return self.env_mpc.diagnostics()


class HybridLowLevel:
    """The low level of ``ppo-smdp-mpc``: plugs into ``OptionsConfig.low_level``.

    Each primitive step :func:`select_layer` picks the option's own controller
    or the MPC (toward the goal or the option's waypoint). Built lazily, so it
    pickles cheaply into vector-env subprocesses.
    """

    def __init__(self, config: HybridConfig | None = None):
        self.config = config or HybridConfig()
        self.env_mpc: EnvMPC | None = None
        self._episode = None

    def __call__(self, env, option: int, waypoint: np.ndarray, gain: float):
        if self.env_mpc is None:
            self.env_mpc = EnvMPC(self.config.mpc)
        if env.steps == 0 and env.scenario is not self._episode:
            self.env_mpc.reset()  # a new episode (reset makes a new scenario object): forget the old plan
            self._episode = env.scenario
        layer = select_layer(env.goal_distance, env.world.clearance(), self.config)
        if layer == MPC_GOAL:
            return self.env_mpc.command(env, env.goal), layer
        if layer == MPC_AVOID:
            return self.env_mpc.command(env, np.asarray(waypoint, dtype=float)), layer
        return proportional_low_level(env, option, waypoint, gain), layer

    def reset_diagnostics(self) -> None:
        if self.env_mpc is not None:
            self.env_mpc.reset_diagnostics()

    def diagnostics(self) -> dict[str, Any]:
        if self.env_mpc is None:
            return {"mpc_steps": 0, "mpc_solve_ms_median": None, "mpc_fallbacks": 0}
        return self.env_mpc.diagnostics()

