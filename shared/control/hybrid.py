"""The hybrid control layer (paper section III-C) and the MPC-only baseline.

    RL policy:   global planning, picks macro-actions (options) and durations;
    MPC module:  "activated for precise positioning near the goal and for
                 obstacle avoidance, where small corrective motions are required".

The MPC (eq. 7) is the whole-arm joint-space model by default
(``MPCConfig.model = "arm"``, :mod:`arl.shared.control.arm_mpc`): it commands the
joint rates (``env.command_joint_rates``) and keeps every link, not only the
end effector, clear of the obstacles; ``"point"`` is the end-effector point
model of :mod:`arl.shared.control.mpc`, whose links follow damped least squares.

How the MPC sits under the options' low level, ``HybridConfig.mpc_role``:

``"filter"`` (default): the MPC executes every primitive step. It tracks the
option's waypoint (the goal within ``goal_radius`` of it) under its
constraints, so the learned high level chooses where to go and the MPC only
ever moves the arm in ways that keep it clear: a safety filter.

``"switch"``: the paper's switching rule, :func:`select_layer`, with its
thresholds in :class:`HybridConfig`:

==========================================  =============  ===========================
condition (checked in this order)           layer          MPC reference
==========================================  =============  ===========================
goal distance < ``goal_radius``             ``mpc-goal``   the goal
clearance < ``obstacle_distance``           ``mpc-avoid``  the option's waypoint
otherwise                                   ``option``     (the option's own P-control)
==========================================  =============  ===========================

Why "filter" is the default: with "switch" the option's P-control drives the
arm straight at its waypoint until an obstacle is within ``obstacle_distance``
and only then hands the arm to the MPC, often head-on in front of the
obstacle, where the linearised constraints hold it at the margin (a local
minimum); the filter plans around the obstacle from afar. Measured under one
fixed option sequence (Move to Waypoint toward the goal, 5 steps a decision)
on the committed held-out suites, 10 scenes per kind in 2D, 6 in 3D
(``python -m arl.bench.bench_mpc --suites --roles``): 2D blockers 60 %
success with "filter" against 40 % with "switch"; every other kind, and every
kind in 3D, the same success (crossing, three moving, collision course 100 %;
3D walls 83 %; 2D walls 0 % either way); no collision in either role. The
filter costs an MPC solve on every step (about 0.6 ms in 2D, 1.2 ms in 3D).

Move to Configuration (option 2) hands the low level a joint target
(:class:`~arl.shared.control.options.JointTarget`): the arm model then tracks it
in joint space (:meth:`EnvMPC.command_configuration`, layer
``mpc-configuration``), with the same link constraints; the point model
cannot, and its option P-controls the joints.

Hand-back: whenever the MPC acts after a step in which it did not (the option
layer acted, or the episode is new), its plan is re-seeded from the current
state (:meth:`EnvMPC.command`): a cold solver start, the measured joint rates
as the previous input, a point-model plan forgotten. A plan made steps ago --
possibly on the far side of an obstacle -- never seeds the new one.

Under a perturbation (:mod:`arl.shared.world.perturbation`) the env's world
is a sensed view whose obstacle centres and joints are estimates
(:class:`~arl.shared.world.sensing.SensedWorld`); the MPC then plans against
:func:`planning_obstacles`: each obstacle grown by ``UNCERTAINTY_SIGMAS``
standard deviations of how far the sensed arm-obstacle distance may be off.
The simulator itself reports no uncertainty, and its obstacles pass unchanged.

When the QP fails, the arm brakes in joint space and backs its nearest links
away from the obstacles with the joints not held at a limit
(:func:`~arl.shared.control.arm_mpc.braking_joint_rates`);
the event is counted in ``mpc_fallbacks``, which evaluation results report.
"""

from __future__ import annotations

from dataclasses import fields, replace
from typing import Any

import numpy as np
from arl.shared.control.config import (  # noqa: F401  (re-exported)
    ArmMPCConfig,
    HybridConfig,
    MPCConfig,
    PointMPCConfig,
    point_mpc_config,
)
from arl.shared.control.options import JointTarget, proportional_low_level
from arl.shared.world.contract import ObstacleState

OPTION, MPC_GOAL, MPC_AVOID, MPC_FILTER, MPC = "option", "mpc-goal", "mpc-avoid", "mpc-filter", "mpc"
#: the layer of a Move to Configuration step: the arm MPC tracking the option's joint target
MPC_CONFIGURATION = "mpc-configuration"


#: the obstacles the MPC plans against grow by this many standard deviations of the sensed distance's error
#: (2: a one-sided Gaussian error is within it 98 % of the time)
UNCERTAINTY_SIGMAS = 2.0


def planning_obstacles(world, seconds: float = 0.0) -> ObstacleState:
    """The world's obstacles with every radius grown by ``UNCERTAINTY_SIGMAS * sigma_i + a t^2 / 2``.

    ``sigma_i^2 = s_i^2 + (t u_i)^2 + (||J||_F max_j s_q,j)^2`` with ``t = seconds``: ``s_i`` and ``u_i``
    the standard deviations of obstacle ``i``'s sensed centre and velocity (``world.obstacle_position_std``,
    ``obstacle_velocity_std``), so that the growth covers the constant-velocity prediction ``t`` ahead
    (their cross-covariance left out); ``s_q`` the joints' (``joint_position_std``, rad) carried to the
    arm by the Frobenius norm of the end-effector Jacobian, a bound on how far any point of the arm
    moves per radian of joint error. ``a t^2 / 2`` is how far an obstacle accelerating at ``a``
    (``world.obstacle_acceleration``, the acceleration the velocity estimate allows) leaves a straight
    line in ``t``: what a constant-velocity prediction of a turning obstacle misses. A world without
    ``obstacle_position_std`` (the simulator) is exact: its obstacles are returned as they are.
    """
    obstacles = world.obstacles
    position_std = getattr(world, "obstacle_position_std", None)
    if position_std is None or obstacles.count == 0:
        return obstacles
    velocity_std = np.asarray(getattr(world, "obstacle_velocity_std", 0.0), dtype=float)
    joint_std = np.asarray(getattr(world, "joint_position_std", 0.0), dtype=float)
    arm = float(np.linalg.norm(world.ee_jacobian())) * float(np.max(joint_std, initial=0.0))
    sigma = np.sqrt(np.asarray(position_std, dtype=float) ** 2 + (seconds * velocity_std) ** 2 + arm**2)
    drift = 0.5 * float(getattr(world, "obstacle_acceleration", 0.0)) * seconds**2
    return ObstacleState(obstacles.positions, obstacles.velocities,
                         obstacles.radii + UNCERTAINTY_SIGMAS * sigma + drift)


def select_layer(goal_distance: float, clearance: float, config: HybridConfig) -> str:
    """The switching rule of the hybrid controller (section III-C): which layer acts this step."""
    if goal_distance < config.goal_radius:
        return MPC_GOAL
    if clearance < config.obstacle_distance:
        return MPC_AVOID
    return OPTION


def sensed_goal_distance(env) -> float:
    """The goal distance (m) as the controllers sense it: the env's own (the reward's) when the world is
    the simulator, else from the sensed end effector."""
    if env.world is getattr(env, "simulator", env.world):
        return env.goal_distance
    return float(np.linalg.norm(env.world.ee_position - np.asarray(env.goal, dtype=float)))


def _env_key(env) -> tuple:
    world = env.world
    low, high = world.joint_limits if hasattr(world, "joint_limits") else ((), ())
    rates = world.joint_rate_limits if hasattr(world, "joint_rate_limits") else ()
    scenario = env.scenario
    return (env.dim, world.n_joints, tuple(np.asarray(low).tolist()), tuple(np.asarray(high).tolist()),
            tuple(np.asarray(rates).tolist()), tuple(scenario.workspace_low), tuple(scenario.workspace_high),
            env.config.speed_limit, world.control_period)


class EnvMPC:
    """The MPC fitted to an env: its speed limit, control period, joint limits and link geometry.

    ``command(env, reference)`` solves eq. (7) from the env's current state
    and returns the normalised end-effector action of the step; with the arm
    model it has also told the env the joint rates to drive
    (``env.command_joint_rates``). The controller is built once per arm
    (the first solve compiles the problem, tens of ms) and rebuilt only if
    the env's limits change.
    """

    def __init__(self, config: ArmMPCConfig | PointMPCConfig | None = None, use_side_hint: bool = True):
        self.base_config = config if config is not None else ArmMPCConfig()
        self.use_side_hint = use_side_hint
        self.mpc = None
        self.joint_mpc = None
        self._key: tuple | None = None
        self._joint_key: tuple | None = None
        self._last_step: tuple | None = None
        self._last_joint_step: tuple | None = None
        self.last = None
        self._key_at: tuple | None = None
        self._key_value: tuple | None = None
        self.steps = 0
        self.fallbacks = 0
        self.resolves = 0
        self.reseeds = 0
        self.plan_steps = 0
        self.solve_ms: list[float] = []

    @property
    def model(self) -> str:
        return self.base_config.model

    def _cached_env_key(self, env) -> tuple:
        """:func:`_env_key`, computed once per env and episode (it builds tuples of every limit)."""
        here = (id(env), id(env.scenario))
        if self._key_at != here:
            self._key_at, self._key_value = here, _env_key(env)
        return self._key_value

    def _controller_for(self, env):
        key = self._cached_env_key(env)
        if self.mpc is None or key != self._key:
            cfg = replace(self.base_config, speed_limit=env.config.speed_limit, dt=env.world.control_period)
            if cfg.model == "arm":
                from arl.shared.control.arm_mpc import ArmMPC

                world = env.world
                low, high = world.joint_limits
                self.mpc = ArmMPC(cfg, world.n_joints, env.dim, low, high, world.joint_rate_limits,
                                  pairs=min(cfg.link_pairs, _pair_count(world, cfg.max_obstacles, env.dim)))
            else:
                from arl.shared.control.mpc import MPCController

                self.mpc = MPCController(cfg, env.dim, env.scenario.workspace_low, env.scenario.workspace_high)
            self._key = key
            self._last_step = None
        return self.mpc

    def reset(self) -> None:
        """A new episode: fresh solvers, and the next command re-seeds the plan. An episode then runs the same
        whichever episodes this controller ran before."""
        self._last_step = None
        self._last_joint_step = None
        for mpc in (self.mpc, self.joint_mpc):
            if mpc is not None:
                mpc.reset()

    def _joint_controller_for(self, env, rate: float):
        """The arm MPC tracking a joint target (Move to Configuration), built once per arm and rate."""
        key = (self._cached_env_key(env), rate)
        if self.joint_mpc is None or key != self._joint_key:
            from arl.shared.control.arm_mpc import ArmMPC

            world = env.world
            cfg = self._arm_settings(dt=world.control_period, speed_limit=rate, joint_rate_limit=rate)
            low, high = world.joint_limits
            self.joint_mpc = ArmMPC(cfg, world.n_joints, env.dim, low, high, world.joint_rate_limits,
                                    pairs=min(cfg.link_pairs, _pair_count(world, cfg.max_obstacles, env.dim)),
                                    track="joints")
            self._joint_key = key
            self._last_joint_step = None
        return self.joint_mpc

    def _arm_settings(self, **changes) -> ArmMPCConfig:
        """The arm model's settings for joint tracking: the base config's, with ``changes`` (a point-model
        base keeps its shared fields and the arm model's defaults for the rest)."""
        base = self.base_config
        if not isinstance(base, ArmMPCConfig):
            shared = {f.name: getattr(base, f.name) for f in fields(MPCConfig) if f.name != "model"}
            base = ArmMPCConfig(**shared)
        return replace(base, **changes)

    def command_configuration(self, env, target: JointTarget) -> np.ndarray:
        """Eq. (7) tracking a joint target (the arm model with the identity as its map), every link kept clear.

        The reference is at most ``joint_target_step`` rad from the current joints (a carrot): the
        tracking cost of a target radians away would otherwise outweigh the distance constraints'
        exact penalty. Returns the normalised EE action the joint rates imply.
        """
        mpc = self._joint_controller_for(env, float(target.rate))
        world = env.world
        self._last_joint_step = self._reseed_if_reentering(env, mpc, self._last_joint_step)
        q = np.asarray(world.joint_positions, dtype=float)
        error = np.asarray(target.joints, dtype=float) - q
        norm = float(np.linalg.norm(error))
        step = mpc.config.joint_target_step
        reference = q + (error * (step / norm) if norm > step else error)
        obstacles = planning_obstacles(world, _mid_horizon(mpc.config))
        result = mpc.solve(q, q, np.eye(q.shape[0]), reference, obstacles, world.link_distances,
                           clearance=world.clearance(), target=target.joints)
        env.command_joint_rates(result.joint_rates)
        self._count(result)
        return env.action_from_command(world.ee_jacobian() @ result.joint_rates).astype(np.float32)

    def _side_hint(self, env):
        """Point model: pass obstacles on the base's side, where the links lie."""
        return np.asarray(env.stage.base, dtype=float) if self.use_side_hint else None

    def _reseed_if_reentering(self, env, mpc, previous: tuple | None) -> tuple:
        """Re-seed ``mpc``'s plan from the current state unless it also acted at the previous step.

        ``previous`` is that controller's last ``(scenario, step)``; returns this step's, to keep.
        """
        here = (id(env.scenario), env.steps)
        continuing = previous is not None and previous[0] == here[0] and previous[1] == here[1] - 1
        if not continuing:
            if hasattr(mpc, "reseed"):   # the arm model: cold start, the measured joint rates as previous input
                mpc.reseed(env.world.joint_velocities)
            else:
                mpc.reset()
            self.reseeds += 1
        return here

    def command(self, env, reference: np.ndarray) -> np.ndarray:
        """Solve eq. (7) toward ``reference`` from the env's state; returns a normalised action."""
        mpc = self._controller_for(env)
        self._last_step = self._reseed_if_reentering(env, mpc, self._last_step)
        world = env.world
        obstacles = planning_obstacles(world, _mid_horizon(mpc.config))
        if self.model == "arm":
            jacobian = world.ee_jacobian()
            result = mpc.solve(world.joint_positions, world.ee_position, jacobian, reference, obstacles,
                               world.link_distances, clearance=world.clearance(), target=reference)
            env.command_joint_rates(result.joint_rates)
            command = result.ee_velocity
        else:
            # the thickness around the planned point: in 3D the hand's (0.056 m), not the base's (0.15 m),
            # or goals near an obstacle sit inside its inflated constraint and the MPC stops short
            inflate = env.stage.ee_radius if env.stage.ee_radius is not None else env.stage.link_radius
            result = mpc.solve(world.ee_position, world.ee_velocity, reference,
                               (obstacles.positions, obstacles.velocities, obstacles.radii + inflate),
                               side_hint=self._side_hint(env))
            command = result.command
        self._count(result)
        return env.action_from_command(command).astype(np.float32)

    def _count(self, result) -> None:
        self.last = result
        self.steps += 1
        self.fallbacks += int(result.fallback)
        self.resolves += int(getattr(result, "resolved", False))
        if getattr(result, "status", None) == "followed_plan":   # free space, no solve (free_replan_every)
            self.plan_steps += 1
        else:
            self.solve_ms.append(result.solve_ms)

    def reset_diagnostics(self) -> None:
        self.steps, self.fallbacks, self.resolves, self.reseeds, self.solve_ms, self.plan_steps = 0, 0, 0, 0, [], 0

    def diagnostics(self) -> dict[str, Any]:
        """``mpc_steps`` (steps the MPC acted), ``mpc_solve_ms_median``, ``mpc_fallbacks`` so far, with
        ``free_replan_every`` > 1 ``mpc_plan_steps``, the steps that followed a free-space plan unsolved, and
        with ``solver_options["on_infeasible"]`` "clarabel" ``mpc_resolves``, the QPs CLARABEL solved after
        OSQP called them infeasible."""
        out = {"mpc_steps": self.steps,
               "mpc_solve_ms_median": float(np.median(self.solve_ms)) if self.solve_ms else None,
               "mpc_fallbacks": self.fallbacks}
        if getattr(self.base_config, "free_replan_every", 1) > 1:
            out["mpc_plan_steps"] = self.plan_steps
        if self.base_config.solver_options.get("on_infeasible") == "clarabel":
            out["mpc_resolves"] = self.resolves
        return out


def _mid_horizon(config) -> float:
    """Seconds to the middle of the MPC's horizon, where its prediction's uncertainty is taken."""
    return 0.5 * config.horizon * config.dt


def _pair_count(world, max_obstacles: int, dim: int) -> int:
    """How many link x obstacle (and floor) rows the world gives with ``max_obstacles`` obstacles."""
    far = ObstacleState(np.full((max_obstacles, dim), 1.0e3), np.zeros((max_obstacles, dim)),
                        np.full(max_obstacles, 0.05))
    return max(1, world.link_distances(far).count)


class MPCBaselineController:
    """``mpc``: the MPC alone drives the arm to the goal (a baseline the paper does not report)."""

    name = "mpc"

    def __init__(self, dim: int, seed: int = 0, config: ArmMPCConfig | PointMPCConfig | None = None):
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

    Called ``(env, option, waypoint, gain)`` every primitive step; returns
    ``(action, layer)``. With ``mpc_role="filter"`` the MPC acts every step
    (layer ``mpc-filter``, or ``mpc-goal`` near the goal); with ``"switch"``
    :func:`select_layer` picks the option's own P-control or the MPC. Built
    lazily, so it pickles cheaply into vector-env subprocesses.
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
        cfg = self.config
        if isinstance(waypoint, JointTarget):   # Move to Configuration: the MPC in joint space, every link clear
            if self.env_mpc.model == "arm":
                return self.env_mpc.command_configuration(env, waypoint), MPC_CONFIGURATION
            return proportional_low_level(env, option, waypoint, gain), OPTION
        goal_distance = sensed_goal_distance(env)
        if cfg.mpc_role == "switch":
            layer = select_layer(goal_distance, env.world.clearance(), cfg)
        else:
            layer = MPC_GOAL if goal_distance < cfg.goal_radius else MPC_FILTER
        if layer == OPTION:
            return proportional_low_level(env, option, waypoint, gain), layer
        reference = env.goal if layer == MPC_GOAL else np.asarray(waypoint, dtype=float)
        return self.env_mpc.command(env, reference), layer

    def reset_diagnostics(self) -> None:
        if self.env_mpc is not None:
            self.env_mpc.reset_diagnostics()

    def diagnostics(self) -> dict[str, Any]:
        if self.env_mpc is None:
            return {"mpc_steps": 0, "mpc_solve_ms_median": None, "mpc_fallbacks": 0}
        return self.env_mpc.diagnostics()
