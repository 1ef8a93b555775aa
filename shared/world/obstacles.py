"""Obstacle motion model, shared by both stages (n-dimensional).

The paper's obstacles are "dynamic obstacles with customizable positions and
sizes" (section III-A). Here each obstacle is a disc (2D) or sphere (3D) moving
at constant velocity and reflecting elastically off the workspace box, so that
its surface never leaves the box. Contact with the arm does not push it: the
obstacles are kinematic.
"""

from __future__ import annotations

import numpy as np

from shared.world.contract import ObstacleState


def reflect_in_box(
    positions: np.ndarray, velocities: np.ndarray, radii: np.ndarray,
    low: np.ndarray, high: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Fold centres back into ``[low + r, high - r]`` and flip the velocity of each axis that bounced."""
    lo = low[None, :] + radii[:, None]
    hi = high[None, :] - radii[:, None]
    if ((positions >= lo) & (positions <= hi)).all():  # the common case: no wall reached
        return positions, velocities
    p = positions.copy()
    v = velocities.copy()
    for _ in range(4):  # one fold per wall is enough for any step shorter than the box
        above = p > hi
        below = p < lo
        if not (above.any() or below.any()):
            break
        p = np.where(above, 2.0 * hi - p, p)
        p = np.where(below, 2.0 * lo - p, p)
        v = np.where(above | below, -v, v)
    # An obstacle wider than the box (or an odd start) is pinned at the centre line.
    p = np.clip(p, np.minimum(lo, hi), np.maximum(lo, hi))
    return p, v


class ObstacleField:
    """Positions, velocities and radii of up to a few obstacles, advanced in time."""

    def __init__(self, dim: int, low: np.ndarray, high: np.ndarray):
        self.dim = dim
        self.low = np.asarray(low, dtype=float)
        self.high = np.asarray(high, dtype=float)
        self.positions = np.zeros((0, dim))
        self.velocities = np.zeros((0, dim))
        self.radii = np.zeros(0)

    def reset(self, positions, velocities, radii, low=None, high=None) -> None:
        if low is not None:
            self.low = np.asarray(low, dtype=float)
            self.high = np.asarray(high, dtype=float)
        self.positions = np.array(positions, dtype=float).reshape(-1, self.dim)
        self.velocities = np.array(velocities, dtype=float).reshape(-1, self.dim)
        self.radii = np.array(radii, dtype=float).reshape(-1)

    def peek(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities ``dt`` seconds ahead, without moving."""
        return reflect_in_box(self.positions + dt * self.velocities, self.velocities,
                              self.radii, self.low, self.high)

    def advance(self, dt: float) -> None:
        self.positions, self.velocities = self.peek(dt)

    def state(self) -> ObstacleState:
        return ObstacleState(self.positions.copy(), self.velocities.copy(), self.radii.copy())
