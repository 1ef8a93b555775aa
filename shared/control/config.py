"""Settings of the control layer: the MPC (eq. 7) and the hybrid switching rule (section III-C).

Kept apart from :mod:`arl.shared.control.mpc` and :mod:`arl.shared.control.arm_mpc` so
that a training config can hold them without importing cvxpy. Both dataclasses
check themselves on construction: a setting that cannot work (a horizon of 0,
a negative weight, a speed limit of 0) is refused with a one-line
:class:`~arl.shared.errors.ToolkitError` naming the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from arl.shared.config import require

#: MPC models: "arm" plans the joint rates of the whole arm, "point" the end-effector point alone
MODELS = ("arm", "point")
#: integrators of the point model (``MPCConfig.point_dynamics``)
POINT_DYNAMICS = ("double_integrator", "single_integrator")
SOLVERS = ("OSQP", "CLARABEL")
SPEED_CONSTRAINTS = ("polytope", "box")
#: how the hybrid uses its MPC (``HybridConfig.mpc_role``)
MPC_ROLES = ("filter", "switch")
#: what executes the options while a ppo-smdp-mpc high level trains (``HybridConfig.train_low_level``)
TRAIN_LOW_LEVELS = ("mpc", "option")
#: what the arm MPC does when OSQP calls its QP primal infeasible (``solver_options["on_infeasible"]``)
ON_INFEASIBLE = ("brake", "clarabel")


#: OSQP's settings, one dict as do-mpc passes its solver's (``nlpsol_opts``); osqp >= 1.0 names
OSQP_OPTIONS = {
    "eps_abs": 1.0e-3,          # absolute tolerance (polishing then refines the active set)
    "eps_rel": 1.0e-3,          # relative tolerance
    "max_iter": 4000,           # hitting it counts as a failed solve
    "polishing": True,          # accurate active sets
    "warm_starting": True,      # reuse the previous solution
    "check_dualgap": False,     # also waiting for a small duality gap needs far more iterations
    "adaptive_rho_interval": 25,  # fixed, not timing-based, so runs are reproducible
}
#: the toolkit's own entries of ``solver_options``, beside OSQP's (never passed to OSQP: :func:`osqp_settings`).
#: ``on_infeasible``: what the arm MPC does where OSQP calls its QP primal infeasible. "brake": the braking
#: fallback; "clarabel": hand the same data to CLARABEL (interior point) and follow its plan if it solves.
#: The QP is always feasible (the slack takes any violation), so the verdict is OSQP's: with a large
#: ``slack_penalty`` it comes where the plan would need slack (``arl bench slack --on-infeasible brake
#: clarabel``, checkpoints/README.md). The point model ignores it.
SOLVER_EXTRAS = {"on_infeasible": "brake"}


def osqp_settings(solver_options: dict) -> dict:
    """``solver_options`` without the toolkit's own entries (:data:`SOLVER_EXTRAS`): what OSQP is given."""
    return {k: v for k, v in solver_options.items() if k not in SOLVER_EXTRAS}


@dataclass
class MPCConfig:
    """What both MPC models share (eq. 7). The paper gives no values; these are ours.

    A model's own settings are in :class:`ArmMPCConfig` (the default) and :class:`PointMPCConfig`.
    """

    model: str = "arm"
    """"arm": joint rates of the whole arm with every link's distance constraints (shared/control/arm_mpc.py);
    "point": the end-effector point alone, the links left to damped least squares (shared/control/mpc.py)"""
    horizon: int = 10
    """prediction horizon H in control steps"""
    dt: float = 0.05
    """control period in seconds, the sampling time of the model (the env sets its own)"""
    speed_limit: float = 0.5
    """largest EE speed in m/s; the returned command never exceeds it (the env sets its own)"""
    speed_constraint: str = "polytope"
    """"polytope": ||v||_2 <= limit via an inscribed polytope (stays a QP); "box": per axis"""
    q_track: float = 10.0
    """weight on squared distance of the EE from the reference, per m^2"""
    terminal_scale: float = 1.0
    """multiplier on the Riccati terminal weight P (1.0 = LQR cost-to-go)"""
    obstacle_margin: float = 0.03
    """clearance in m kept from each obstacle (arm: link surface to obstacle surface; point: added to the
    radius and the EE's thickness)"""
    slack_penalty: float = 1.0e3
    """L1 penalty per metre of obstacle-constraint violation (large = nearly hard, an exact penalty)"""
    max_obstacles: int = 3
    """obstacles the MPC considers; beyond it the nearest are kept"""
    solver_options: dict = field(default_factory=lambda: {**OSQP_OPTIONS, **SOLVER_EXTRAS})
    """OSQP's settings (``OSQP_OPTIONS``, osqp's own names) and what the arm MPC does with OSQP's "primal
    infeasible" (``on_infeasible``, :data:`SOLVER_EXTRAS`); keys given replace the defaults"""

    def __post_init__(self):
        require(self.model in MODELS, "model", f"must be one of {', '.join(MODELS)}, got {self.model!r}")
        require(self.horizon >= 1, "horizon", f"must be at least 1 control step, got {self.horizon}")
        require(self.speed_constraint in SPEED_CONSTRAINTS, "speed_constraint",
                f"must be one of {', '.join(SPEED_CONSTRAINTS)}, got {self.speed_constraint!r}")
        require(self.max_obstacles >= 1, "max_obstacles", f"must be at least 1, got {self.max_obstacles}")
        for name in ("dt", "speed_limit", "slack_penalty"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0, name, f"must be a number > 0, got {value}")
        for name in ("q_track", "terminal_scale", "obstacle_margin"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0, name, f"must be a number >= 0, got {value}")
        unknown = sorted(set(self.solver_options) - set(OSQP_OPTIONS) - set(SOLVER_EXTRAS))
        require(not unknown, "solver_options", f"has unknown settings {unknown}; known: "
                f"{', '.join([*OSQP_OPTIONS, *SOLVER_EXTRAS])}")
        self.solver_options = {**OSQP_OPTIONS, **SOLVER_EXTRAS, **self.solver_options}
        require(self.solver_options["on_infeasible"] in ON_INFEASIBLE, "solver_options.on_infeasible",
                f"must be one of {', '.join(ON_INFEASIBLE)}, got {self.solver_options['on_infeasible']!r}")
        for name in ("eps_abs", "eps_rel"):
            value = self.solver_options[name]
            require(isinstance(value, (int, float)) and math.isfinite(value) and value > 0, f"solver_options.{name}",
                    f"must be a number > 0, got {value}")
        for name in ("max_iter", "adaptive_rho_interval"):
            value = self.solver_options[name]
            require(isinstance(value, int) and value >= 1, f"solver_options.{name}", f"must be at least 1, got {value}")


@dataclass
class ArmMPCConfig(MPCConfig):
    """The whole-arm MPC in joint space (:mod:`arl.shared.control.arm_mpc`), the default model."""

    joint_rate_limit: float | None = None
    """cap (rad/s) on every joint rate, below the world's own limits; None: the world's"""
    joint_effort: float = 0.1
    """weight on the squared joint rates, per (rad/s)^2; it also keeps the arm's redundant (null-space)
    motion well conditioned, which OSQP needs (0.01 took it 5x the iterations)"""
    joint_smooth: float = 0.01
    """weight on the squared joint-rate change between steps, the last applied rates included"""
    link_pairs: int = 12
    """distance constraints per horizon step, the nearest link x obstacle (and floor) pairs; a stage with
    fewer pairs uses all of them"""
    relinearise_every: int = 10
    """horizon steps between the world's distance queries against the predicted obstacles (1: every step);
    in between d is moved by the obstacle's predicted motion along n"""
    joint_target_step: float = 0.4
    """joint tracking (Move to Configuration) only: the reference is at most this far (rad, L2) from the
    current joints, so the tracking cost of a far target never outweighs the exact penalty of the distance
    constraints (with the whole target as reference the links cut into a wall)"""
    influence_distance: float = 0.3
    """pairs farther apart than this (m) at the query get no constraint"""
    free_replan_every: int = 1
    """in free space -- no obstacle within ``influence_distance`` of any link along the plan, nor at the
    current step -- solve only every this many control steps and execute the plan's next joint rates in
    between (an event-triggered MPC: same target, the arm on its planned joints within
    ``arm_mpc.FREE_PLAN_TOLERANCE``); near an obstacle, or as soon as any condition fails, it solves every step.
    1 (default) solves every step everywhere."""
    follow_clearance: float | None = None
    """``free_replan_every`` > 1 only: a plan is followed without solving only while the measured
    arm-obstacle clearance exceeds this (m), the obstacles keep the velocities the plan predicted them
    with and the plan needed no slack; None: ``influence_distance``, and no obstacle within it anywhere
    along the plan (free space only)"""

    def __post_init__(self):
        super().__post_init__()
        require(self.model == "arm", "model", f"of the arm MPC's settings must be 'arm', got {self.model!r}")
        for name in ("link_pairs", "relinearise_every", "free_replan_every"):
            value = getattr(self, name)
            require(value >= 1, name, f"must be at least 1, got {value}")
        require(math.isfinite(self.joint_target_step) and self.joint_target_step > 0, "joint_target_step",
                f"must be a number > 0, got {self.joint_target_step}")
        for name in ("joint_effort", "joint_smooth", "influence_distance"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0, name, f"must be a number >= 0, got {value}")
        if self.follow_clearance is not None:
            require(math.isfinite(self.follow_clearance) and self.follow_clearance >= self.obstacle_margin,
                    "follow_clearance", f"must be >= obstacle_margin ({self.obstacle_margin} m) or null, "
                    f"got {self.follow_clearance}")
        if self.joint_rate_limit is not None:
            require(math.isfinite(self.joint_rate_limit) and self.joint_rate_limit > 0, "joint_rate_limit",
                    f"must be > 0 rad/s (or null for the world's limits), got {self.joint_rate_limit}")


@dataclass
class PointMPCConfig(MPCConfig):
    """The end-effector point model (:mod:`arl.shared.control.mpc`), kept to show why the links need the arm model."""

    model: str = "point"
    point_dynamics: str = "double_integrator"
    """"double_integrator" (state [p, v], input acceleration) or "single_integrator" (state p, input v)"""
    accel_limit: float = 2.0
    """largest EE acceleration per axis in m/s^2 (single integrator: input change / dt)"""
    r_effort: float = 0.01
    """weight on the squared input (acceleration or velocity)"""
    r_smooth: float = 0.01
    """weight on the squared input change between steps, the last applied input included"""
    solver: str = "OSQP"
    """the QP solver behind cvxpy, "OSQP" (warm-started) or "CLARABEL" (the arm model always uses OSQP
    through its in-place update)"""

    def __post_init__(self):
        super().__post_init__()
        require(self.model == "point", "model", f"of the point MPC's settings must be 'point', got {self.model!r}")
        require(self.point_dynamics in POINT_DYNAMICS, "point_dynamics",
                f"must be one of {', '.join(POINT_DYNAMICS)}, got {self.point_dynamics!r}")
        require(str(self.solver).upper() in SOLVERS, "solver",
                f"must be one of {', '.join(SOLVERS)}, got {self.solver!r}")
        require(math.isfinite(self.accel_limit) and self.accel_limit > 0, "accel_limit",
                f"must be a number > 0, got {self.accel_limit}")
        for name in ("r_effort", "r_smooth"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0, name, f"must be a number >= 0, got {value}")


def point_mpc_config() -> PointMPCConfig:
    """The point model set up for steering an arm's end effector: a wider obstacle margin (0.08 m).

    The point model plans for the end-effector point only; the links trailing behind it cut corners
    around an obstacle: 0.03 m let the 2D wrist link clip an obstacle on the straight line to the goal,
    0.08 m did not (the arm model needs no such allowance: it constrains every link).
    """
    return PointMPCConfig(obstacle_margin=0.08)


@dataclass
class HybridConfig:
    """How the hybrid uses the MPC under the options' low level (section III-C)."""

    mpc_role: str = "filter"
    """"filter": the MPC executes every option step, tracking the option's waypoint (the goal near it) under
    its constraints, a safety filter under the learned high level; "switch": the paper's switching rule,
    the option's P-control acts until the goal or an obstacle is near (``select_layer``)"""
    goal_radius: float = 0.15
    """Goal distance (m) below which the MPC tracks the goal."""
    obstacle_distance: float = 0.20
    """"switch" only: arm clearance (m) below which the MPC takes over, tracking the option's waypoint."""
    mpc: ArmMPCConfig | PointMPCConfig = field(default_factory=ArmMPCConfig)
    """The MPC's own settings (model, horizon, weights, solver); ``{"model": "point"}`` for the point model."""
    train_low_level: str = "mpc"
    """What executes the options while the high level *trains*: "mpc", the hybrid itself (the MPC in the
    training loop); "option", the options' own P-control (the PPO+SMDP agent's low level), the MPC
    executing the learned decisions only in evaluation and use. The paper does not say which. With the
    MPC in the loop nothing ever collides, so a waypoint pushed against a wall costs only time and PPO
    settles for waypoints; trained with P-control, a wrong waypoint crashes, and the policy learns to
    change configuration (measured in ``checkpoints/README.md``)."""

    train_free_replan_every: int = 1
    """``ArmMPCConfig.free_replan_every`` of the MPC while the high level trains with it in the loop
    (``train_low_level = "mpc"``): a free-space plan is followed this many steps before the next solve;
    evaluation and use solve every step as ``mpc`` says. 1 solves every step in training too."""

    def __post_init__(self):
        require(self.train_free_replan_every >= 1, "train_free_replan_every",
                f"must be at least 1 control step, got {self.train_free_replan_every}")
        require(self.mpc_role in MPC_ROLES, "mpc_role",
                f"must be one of {', '.join(MPC_ROLES)}, got {self.mpc_role!r}")
        require(self.train_low_level in TRAIN_LOW_LEVELS, "train_low_level",
                f"must be one of {', '.join(TRAIN_LOW_LEVELS)}, got {self.train_low_level!r}")
        for name in ("goal_radius", "obstacle_distance"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0, name, f"must be a number >= 0, got {value}")
        if isinstance(self.mpc, dict):
            self.mpc = (PointMPCConfig if self.mpc.get("model") == "point" else ArmMPCConfig)(**self.mpc)
