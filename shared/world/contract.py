"""The world contract: what a simulator stage must supply to the shared core.

The paper validates its system on a 2D arm first and then moves it to a 3D
KUKA arm in PyBullet (section I). To make that move without touching the env,
reward, options, MPC or agents, every stage implements one small protocol,
:class:`World`, in the spirit of panda-gym's robot/task split: the world owns
physics; everything else in ``shared/`` only sees end-effector positions,
obstacle states and distances.

A world is driven by end-effector velocity commands (m/s), one control period
per :meth:`World.step`; the stage turns them into joint motion (damped least
squares, :func:`shared.world.kinematics.damped_least_squares`) and runs its physics
substeps inside.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from shared.task.scenario import Scenario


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


@runtime_checkable
class World(Protocol):
    """A simulated arm among moving obstacles, commanded in end-effector velocity."""

    #: workspace dimension, 2 or 3
    dim: int
    #: number of arm joints
    n_joints: int
    #: seconds simulated by one :meth:`step`
    control_period: float

    def reset(self, scenario: Scenario) -> None:
        """Place the arm at ``scenario.start_joints`` and the obstacles at their start."""

    def step(self, ee_velocity_command: np.ndarray) -> None:
        """Track the command (m/s, shape ``(dim,)``) for one control period."""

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
    def obstacles(self) -> ObstacleState:
        """Current obstacle positions, velocities and radii."""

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
