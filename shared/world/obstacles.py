"""Obstacle motion model, shared by both stages (n-dimensional).

The paper's obstacles are "dynamic obstacles with customizable positions and
sizes" (section III-A). Here each obstacle is a disc (2D) or sphere (3D) moving
at constant velocity and reflecting elastically off the workspace box, so that
its surface never leaves the box. Contact with the arm does not push it: the
obstacles are kinematic.
"""

from __future__ import annotations

import numpy as np
from arl.shared.world.contract import ObstacleState


def reflect_in_box(
    positions: np.ndarray, velocities: np.ndarray, radii: np.ndarray,
    low: np.ndarray, high: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Fold centres back into ``[low + r, high - r]`` and flip the velocity of each axis that bounced."""
    lo = low[None, :] + radii[:, None]
    hi = high[None, :] - radii[:, None]
    return _fold(positions, velocities, lo, hi)


def _fold(positions: np.ndarray, velocities: np.ndarray, lo: np.ndarray,
          hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`reflect_in_box` for the per-obstacle bounds ``lo``, ``hi`` ``(n, dim)`` of the centres."""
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
    """Positions, velocities and radii of up to a few obstacles, advanced in time.

    All obstacles move in one array operation per step; the centre bounds of
    :func:`reflect_in_box` (which depend only on the radii and the box) are
    computed once per radii and box. The field never changes its arrays in
    place, it replaces them, so :meth:`state` hands out the arrays themselves,
    read-only, instead of copies (once per state, however often it is asked for).
    """

    def __init__(self, dim: int, low: np.ndarray, high: np.ndarray):
        self.dim = dim
        self.low = np.asarray(low, dtype=float)
        self.high = np.asarray(high, dtype=float)
        self.positions = np.zeros((0, dim))
        self.velocities = np.zeros((0, dim))
        self.radii = np.zeros(0)
        self._bounds_of: tuple | None = None  # (radii, low, high) the centre bounds were computed for
        self._state_of: tuple | None = None   # (positions, velocities, radii) the cached state copies
        self._state: ObstacleState | None = None

    def reset(self, positions, velocities, radii, low=None, high=None) -> None:
        if low is not None:
            self.low = np.asarray(low, dtype=float)
            self.high = np.asarray(high, dtype=float)
        self.positions = np.array(positions, dtype=float).reshape(-1, self.dim)
        self.velocities = np.array(velocities, dtype=float).reshape(-1, self.dim)
        self.radii = np.array(radii, dtype=float).reshape(-1)

    def _bounds(self) -> tuple:
        """The centre bounds ``lo``, ``hi`` ``(n, dim)`` and, for the per-step check, as zipped floats."""
        key = self._bounds_of
        if key is None or key[0] is not self.radii or key[1] is not self.low or key[2] is not self.high:
            lo = self.low[None, :] + self.radii[:, None]
            hi = self.high[None, :] - self.radii[:, None]
            pairs = tuple(zip(lo.ravel().tolist(), hi.ravel().tolist()))
            self._bounds_of = key = (self.radii, self.low, self.high, lo, hi, pairs)
        return key[3:]

    def peek(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities ``dt`` seconds ahead, without moving."""
        lo, hi, pairs = self._bounds()
        p = self.positions + dt * self.velocities
        # the common case, no wall reached, checked on floats (a handful of numbers: numpy's
        # per-call cost would be most of the step's obstacle bookkeeping)
        for x, (low, high) in zip(p.ravel().tolist(), pairs):
            if not low <= x <= high:
                return _fold(p, self.velocities, lo, hi)
        return p, self.velocities

    def advance(self, dt: float) -> None:
        self.positions, self.velocities = self.peek(dt)

    def state(self) -> ObstacleState:
        """The current obstacles, read-only (the same object until the field moves)."""
        key = self._state_of
        if key is None or key[0] is not self.positions or key[1] is not self.velocities or key[2] is not self.radii:
            for a in (self.positions, self.velocities, self.radii):
                a.flags.writeable = False
            self._state = ObstacleState(self.positions, self.velocities, self.radii)
            self._state_of = (self.positions, self.velocities, self.radii)
        return self._state
