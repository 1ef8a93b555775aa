"""Settings of the control layer: the MPC (eq. 7) and the hybrid switching rule (section III-C).

Kept apart from :mod:`shared.control.mpc` so that a training config can hold
them without importing cvxpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

MODELS = ("double_integrator", "single_integrator")
SOLVERS = ("OSQP", "CLARABEL")


@dataclass
class MPCConfig:
    """Receding-horizon MPC settings (eq. 7). The paper gives no values; these are ours."""

    horizon: int = 10
    """prediction horizon H in control steps"""
    dt: float = 0.05
    """control period in seconds, also the sampling time of the point model"""
    model: str = "double_integrator"
    """"double_integrator" (state [p, v], input accel.) or "single_integrator" (state p, input v)"""
    speed_limit: float = 0.5
    """largest EE speed in m/s; the returned command never exceeds it"""
    speed_constraint: str = "polytope"
    """"polytope": ||v||_2 <= limit via an inscribed polytope (stays a QP); "box": per axis"""
    accel_limit: float = 2.0
    """largest EE acceleration per axis in m/s^2 (single integrator: input change / dt)"""
    q_track: float = 10.0
    """weight on squared distance from the reference, per m^2"""
    r_effort: float = 0.01
    """weight on the squared input (acceleration or velocity)"""
    r_smooth: float = 0.01
    """weight on the squared input change between steps, the last applied input included"""
    terminal_scale: float = 1.0
    """multiplier on the Riccati terminal weight P (1.0 = LQR cost-to-go)"""
    obstacle_margin: float = 0.03
    """clearance in m added to each obstacle radius"""
    slack_penalty: float = 1.0e3
    """L1 penalty per metre of obstacle-constraint violation (large = nearly hard)"""
    max_obstacles: int = 3
    """obstacle slots in the QP; unused ones are switched off, beyond it the nearest are kept"""
    solver: str = "OSQP"
    """QP solver behind cvxpy: "OSQP" (warm-started) or "CLARABEL" (interior point)"""
    warm_start: bool = True
    """reuse the previous OSQP solver and solution (cvxpy solver cache)"""
    polishing: bool = True
    """OSQP solution polishing (osqp >= 1.0 name of `polish`) for accurate active sets"""
    eps_abs: float = 1.0e-3
    """OSQP absolute tolerance (polishing then refines the active set)"""
    eps_rel: float = 1.0e-3
    """OSQP relative tolerance"""
    check_dualgap: bool = False
    """OSQP >= 1.0 also waits for a small duality gap; off (0.6 rule) needs far fewer iterations"""
    adaptive_rho_interval: int = 25
    """OSQP iterations between rho updates; fixed (not timing-based) so runs are reproducible"""
    max_iter: int = 4000
    """OSQP iteration limit; hitting it counts as a failed solve"""
    active_tol: float = 1.0e-3
    """an obstacle half-space counts as active when within this many metres of tight"""


def arm_mpc_config() -> MPCConfig:
    """MPC settings for steering an arm's end effector: a wider obstacle margin (0.08 m).

    The MPC plans for the end-effector point only; the links trailing behind it
    cut corners around an obstacle. Measured on the default 2D suite and on an
    obstacle placed on the straight line to the goal, 0.03 m let the wrist link
    clip the obstacle and 0.08 m did not.
    """
    return MPCConfig(obstacle_margin=0.08)


@dataclass
class HybridConfig:
    """When the MPC takes over from the option's low level."""

    goal_radius: float = 0.15
    """Goal distance (m) below which the MPC tracks the goal."""
    obstacle_distance: float = 0.20
    """Arm clearance (m) below which the MPC tracks the option's waypoint under obstacle constraints."""
    mpc: MPCConfig = field(default_factory=arm_mpc_config)
    """The MPC's own settings (horizon, weights, solver)."""


