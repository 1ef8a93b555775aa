"""The world contract: what a simulator stage must supply to the shared core.

The paper validates its system on a 2D arm first and then moves it to a 3D
KUKA arm in PyBullet (section I). To make that move without touching the env,
reward, options, MPC or agents, every stage implements one small protocol,
:class:`World`, in the spirit of panda-gym's robot/task split: the world owns
physics; everything else in ``shared/`` only sees end-effector positions,
obstacle states and distances.

A world is driven by end-effector velocity commands (m/s), one control period
per :meth:`World.step`; the stage turns them into joint motion (damped least
squares, :func:`arl.shared.world.kinematics.damped_least_squares`) and runs its physics
substeps inside. A whole-arm controller can instead command the joint rates
themselves (``step(..., joint_rates=qdot)``), and reads what it needs for that
from the world: joint positions, rates and their limits, the end-effector
Jacobian, and :class:`LinkDistances`, one row per link x obstacle pair with the
signed distance ``d``, the unit normal ``n`` and the Jacobian ``J`` of the
link's closest point (the three things NEO, Haviland & Corke 2021, builds its
whole-arm constraint from), so that a linearised avoidance constraint reads
like its formula, the first-order Taylor expansion of ``d`` in ``q``:

    d + n^T J qdot dt >= margin
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class ObstacleState:
    """Obstacles at one instant; row ``i`` describes obstacle ``i``.

    ``positions`` and ``velocities`` have shape ``(n, dim)`` in m and m/s,
    ``radii`` has shape ``(n,)`` in m. ``n`` may be 0.
    """

    positions: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray

    @property
    def count(self) -> int:
        return int(self.radii.shape[0])


@dataclass(frozen=True)
class LinkDistances:
    """Closest points between every arm link and every obstacle (and the floor in 3D), NEO-style:
    one row per link x obstacle pair: distance, normal, the point's Jacobian.

    Row ``r`` pairs link ``link[r]`` with obstacle ``obstacle[r]``; the rows come
    obstacle by obstacle (all links against obstacle 0, then obstacle 1, ...),
    floor rows last, but a caller should read ``link`` and ``obstacle`` rather
    than rely on the order. ``m`` may be 0. To first order,
    ``d(q + dq) = distance + normal^T jacobian dq`` per row (the closest point
    slides along its link, which does not change the distance to first order).
    """

    distance: np.ndarray  # (m,) signed distance (m) between the link's surface and the obstacle's surface; < 0 penetration
    normal: np.ndarray    # (m, dim) unit vector pointing from the obstacle toward the link's closest point (moving the point along it increases distance)
    point: np.ndarray     # (m, dim) the closest point on the link (on its axis/segment)
    jacobian: np.ndarray  # (m, dim, n_joints) Jacobian d point / d q of that point, at the current joints
    link: np.ndarray      # (m,) int, link index
    obstacle: np.ndarray  # (m,) int, obstacle index, -1 for the floor (3D)

    @property
    def count(self) -> int:
        return int(self.distance.shape[0])

    def distance_jacobian(self) -> np.ndarray:
        """``d distance / d q = normal^T jacobian`` per row, shape ``(m, n_joints)``."""
        return np.einsum("md,mdn->mn", self.normal, self.jacobian)


def limit_joint_rates(joint_rates: np.ndarray, q: np.ndarray, low: np.ndarray, high: np.ndarray,
                      rate_limits: np.ndarray, period: float) -> np.ndarray:
    """What a world does with a joint-rate command (rad/s) for one control ``period`` (s).

    Each rate is clipped to ``[-rate_limits, rate_limits]`` and, so that no
    joint passes its position limits within the period, to
    ``[(low - q) / period, (high - q) / period]`` (the rate that lands exactly
    on the limit, zero once it is there); both ends are clipped to the rate
    limits, so a joint already outside moves back at most that fast. Clipping
    per joint (not scaling all rates by one factor, as the end-effector path
    does) is what a joint-space controller expects: its plan already respects
    the limits, and the clip only guards them. A command of another shape than
    ``q`` is a ValueError that says so.
    """
    rates = np.asarray(joint_rates, dtype=float)
    if rates.shape != q.shape:
        raise ValueError(f"joint_rates must have shape {q.shape} (rad/s, one per joint), got {rates.shape}")
    return np.clip(rates, *joint_rate_room(q, low, high, rate_limits, period))


def joint_rate_room(q: np.ndarray, low: np.ndarray, high: np.ndarray, rate_limits: np.ndarray,
                    period: float) -> tuple[np.ndarray, np.ndarray]:
    """The joint rates (rad/s) that keep every joint within ``[low, high]`` over one control ``period``,
    within the rate limits: ``(lowest, highest)`` per joint, what :func:`limit_joint_rates` lets through."""
    return (np.clip((low - q) / period, -rate_limits, rate_limits),
            np.clip((high - q) / period, -rate_limits, rate_limits))


class ObstacleStart(Protocol):
    """One obstacle as a world is handed it at reset: centre (m), radius (m), velocity (m/s)."""

    position: Sequence[float]
    radius: float
    velocity: Sequence[float]


class Scene(Protocol):
    """What a world needs to set itself up: the start pose, the goal, the box and the obstacles.

    The task's scenarios (:class:`arl.shared.task.scenario.Scenario`, with every default resolved)
    are such scenes; the world knows nothing else about the task.
    """

    start_joints: Sequence[float]
    goal: Sequence[float]
    workspace_low: Sequence[float]
    workspace_high: Sequence[float]
    obstacles: Sequence[ObstacleStart]


@runtime_checkable
class World(Protocol):
    """A simulated arm among moving obstacles, commanded in end-effector velocity or in joint rates."""

    #: workspace dimension, 2 or 3
    dim: int
    #: number of arm joints
    n_joints: int
    #: seconds simulated by one :meth:`step`
    control_period: float

    def reset(self, scenario: Scene) -> None:
        """Place the arm at ``scenario.start_joints`` and the obstacles at their start."""

    def step(self, ee_velocity_command: np.ndarray, joint_rates: np.ndarray | None = None) -> None:
        """Track the command (m/s, shape ``(dim,)``) for one control period.

        With ``joint_rates`` (rad/s, shape ``(n_joints,)``) the world tracks
        those joint rates instead, limited by :func:`limit_joint_rates`, and
        ignores ``ee_velocity_command``.
        """

    @property
    def ee_position(self) -> np.ndarray:
        """End-effector position (m), shape ``(dim,)``."""

    @property
    def ee_velocity(self) -> np.ndarray:
        """End-effector velocity (m/s), shape ``(dim,)``."""

    @property
    def joint_positions(self) -> np.ndarray:
        """Joint angles (rad), shape ``(n_joints,)``."""

    @property
    def joint_velocities(self) -> np.ndarray:
        """Joint rates (rad/s), shape ``(n_joints,)``."""

    @property
    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper joint positions (rad) that commanded motion keeps within, each ``(n_joints,)``;
        ``-inf`` / ``inf`` where a joint is unlimited."""

    @property
    def joint_rate_limits(self) -> np.ndarray:
        """Largest commanded joint rate (rad/s) per joint, shape ``(n_joints,)``."""

    def ee_jacobian(self) -> np.ndarray:
        """Linear Jacobian ``d ee_position / d q`` at the current joints, shape ``(dim, n_joints)``."""

    def link_distances(self, obstacles: ObstacleState | None = None) -> LinkDistances:
        """Closest points of every link to every obstacle (and to the floor in 3D), at the current joints.

        ``obstacles`` None: the current obstacles. Given: the same arm
        configuration against those positions and radii (e.g. obstacles
        predicted ahead), without touching the simulator's state.
        """

    @property
    def obstacles(self) -> ObstacleState:
        """Current obstacle positions, velocities and radii."""

    def steer_obstacles(self, velocities: np.ndarray) -> None:
        """Move the obstacles at ``velocities`` (m/s, shape ``(n, dim)``) from the next step on.

        Positions and radii stay; the box still reflects them. How obstacle motion beyond constant
        velocity (:class:`arl.shared.world.obstacles.ObstacleMotion`) reaches the simulator.
        """

    def in_collision(self) -> bool:
        """True if any arm link touched any obstacle during the last step (or now)."""

    def clearance(self) -> float:
        """Minimum distance (m) between any arm link and any obstacle surface.

        ``inf`` without obstacles; ``<= 0`` means contact or penetration.
        """

    def link_points(self) -> np.ndarray:
        """Joint and end-effector positions along the arm, shape ``(k, dim)``, for drawing."""

    def render(self) -> np.ndarray:
        """An RGB image (H, W, 3) of the current state."""

    def close(self) -> None:
        """Release simulator resources."""
