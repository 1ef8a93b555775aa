"""The link-obstacle pairs of the whole-arm MPC: their constraint rows along the horizon, and the fallback
that backs them away.

Eq. (7)'s distance constraint (:mod:`arl.shared.control.arm_mpc`), one line
per link x obstacle pair s and horizon step k, in the three things the world
contract names (:class:`~arl.shared.world.contract.LinkDistances`):

    d_ks + n_ks^T J_ks dq_k + sigma_s >= margin

:class:`DistanceRows` writes its rows: the world measures the links against
the obstacles predicted at constant velocity once per block of
``relinearise_every`` steps (at the block's middle step), the distance follows
the predicted motion to first order within a block, and the ``pairs`` pairs
nearest somewhere along the horizon hold the constraint slots, keeping them
from step to step. :func:`braking_joint_rates` is what the arm does when the
QP fails: stop, and back the near pairs away along their normals with the
joints that are not against a limit.

References: Haviland & Corke, "NEO" (2021); Faverjon & Tournassoud (1987).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from arl.shared.control.config import ArmMPCConfig
from arl.shared.world.contract import LinkDistances, ObstacleState

#: an unused constraint row reads sigma >= -1: met with zero slack
_INACTIVE_RHS = -1.0
#: the fallback backs away every pair nearer than margin + this (m)
_ESCAPE_BAND = 0.05
#: ... at up to this speed (m/s) along the pair's normal
_ESCAPE_SPEED = 0.3


def predicted_obstacles(obstacles: ObstacleState, seconds: float) -> ObstacleState:
    """The obstacles ``seconds`` ahead at constant velocity (o + t v)."""
    return ObstacleState(obstacles.positions + seconds * obstacles.velocities, obstacles.velocities,
                         obstacles.radii)


def braking_joint_rates(distances: LinkDistances | None, obstacles: ObstacleState | None, margin: float,
                        rate_limits: np.ndarray, room: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """The safe fallback in joint space: stop, and back the links nearer than ``margin + 5 cm`` away.

    Each near pair asks for a speed along its normal n (away from the obstacle)
    of what closes the gap to ``margin + 5 cm`` in 0.2 s plus the obstacle's
    approach speed, at most 0.3 m/s; the joint rates are the damped least-squares
    solution of those rows ``n^T J_c qdot = v`` (zero without near pairs), scaled
    into the rate limits. Never raises: non-finite data gives zero rates.

    ``room = (low, high)`` bounds the rate each joint can take this step (rad/s:
    what is left to its position limits over one period, within the rate limits).
    A joint the solution would drive past its room is held at the bound and the
    other joints solve for the rest (saturation in the null space, Flacco et al.
    2012): an elbow folded against its limit cannot back a link away, and the rate
    it was asked for would be clipped to nothing by the world.
    """
    n = len(rate_limits)
    if distances is None or distances.count == 0:
        return np.zeros(n)
    d = distances.distance
    near = np.isfinite(d) & (d < margin + _ESCAPE_BAND)
    if not near.any():
        return np.zeros(n)
    rows = distances.distance_jacobian()[near]
    speed = (margin + _ESCAPE_BAND - d[near]) / 0.2
    if obstacles is not None and obstacles.count:
        index = distances.obstacle[near]
        moving = index >= 0
        approach = np.zeros(len(index))
        velocities = obstacles.velocities[np.clip(index, 0, None)]
        approach[moving] = np.maximum(np.einsum("md,md->m", velocities, distances.normal[near])[moving], 0.0)
        speed = speed + approach
    speed = np.minimum(speed, _ESCAPE_SPEED)
    if not (np.all(np.isfinite(rows)) and np.all(np.isfinite(speed))):
        return np.zeros(n)
    low, high = (np.full(n, -np.inf), np.full(n, np.inf)) if room is None else room
    rates, held = np.zeros(n), np.zeros(n, dtype=bool)
    for _ in range(n):
        free = ~held
        cols = rows[:, free]
        gram = cols @ cols.T + 0.05**2 * np.eye(len(rows))
        rates[free] = cols.T @ np.linalg.solve(gram, speed - rows[:, held] @ rates[held])
        ratio = float(np.max(np.abs(rates) / rate_limits))
        if ratio > 1.0:
            rates[free] /= ratio
        beyond = free & ((rates < low - 1e-9) | (rates > high + 1e-9))
        if not beyond.any():
            break
        rates[beyond] = np.clip(rates[beyond], low[beyond], high[beyond])
        held |= beyond
    return rates


def _drop_shared_points(candidates: np.ndarray, distances: LinkDistances, closest: np.ndarray,
                        tolerance: float = 1e-3) -> np.ndarray:
    """Candidates without the duplicates: two links whose closest points to one obstacle coincide.

    Near a joint, both links meeting there have their closest point at the
    joint itself: the same distance, normal and Jacobian, so the same
    constraint twice. Identical active constraints have no unique
    multipliers, which slows OSQP down badly; the nearer pair of each such
    group is kept.
    """
    if len(candidates) < 2:
        return candidates
    order = candidates[np.argsort(closest[candidates], kind="stable")]
    points, obstacle = distances.point[order], distances.obstacle[order]
    same = (obstacle[:, None] == obstacle[None, :]) & (
        np.abs(points[:, None, :] - points[None, :, :]).max(axis=-1) < tolerance)
    duplicate = np.triu(same, k=1).any(axis=0)  # a nearer pair (earlier in order) has the same point
    return np.sort(order[~duplicate])


class DistanceRows:
    """The distance constraint rows of every horizon step, in ``pairs`` slots kept from step to step.

    Built once per controller: the query schedule (one world query per block
    of ``relinearise_every`` steps, at its middle step) and the row buffers,
    which each call fills again. ``obstacle_near`` says whether the last call
    found an obstacle (the floor aside) within ``influence_distance``.
    """

    def __init__(self, config: ArmMPCConfig, horizon: int, pairs: int, n_joints: int, dim: int):
        self.config, self.pairs, self.dim = config, pairs, dim
        steps = np.arange(1, horizon + 1)
        self.block_of_step = (steps - 1) // config.relinearise_every
        blocks = [steps[self.block_of_step == b] for b in range(self.block_of_step[-1] + 1)]
        anchors = np.array([block[(len(block) - 1) // 2] for block in blocks])
        self.query_times = (anchors * config.dt).tolist()
        self.steps_from_query = (steps - anchors[self.block_of_step]).astype(float)
        self.gradients = np.zeros((horizon, pairs, n_joints))
        self.rhs = np.zeros((horizon, pairs))
        self.owner = np.zeros(pairs, dtype=int)
        self.slots: dict[int, int] = {}
        self.obstacle_near = False

    def forget_slots(self) -> None:
        """A fresh start: no pair holds a slot (the warm start they belonged to is gone)."""
        self.slots = {}

    def __call__(self, obstacles: ObstacleState, link_distances: Callable[..., LinkDistances]):
        """Rows for every horizon step: gradients (H, m, n), rhs (H, m), obstacle ids (m,).

        The same ``pairs`` pairs hold the slots at every step (those nearest
        somewhere along the horizon, in the world's row order), so that a
        slot's slack covers one pair. Unused slots: zero gradient, right-hand
        side -1, obstacle id -2.
        """
        found = [link_distances(predicted_obstacles(obstacles, seconds)) for seconds in self.query_times]
        gradients, rhs, owner = self.gradients, self.rhs, self.owner
        gradients.fill(0.0)
        rhs.fill(_INACTIVE_RHS)
        owner.fill(-2)
        self.obstacle_near = False
        if found[0].count == 0:
            return gradients, rhs, owner
        pair_obstacle = found[0].obstacle
        distance = self._distance_along_horizon(found, obstacles)
        closest = distance.min(axis=0)
        candidates = np.flatnonzero(closest <= self.config.influence_distance)
        self.obstacle_near = bool((pair_obstacle[candidates] >= 0).any())
        candidates = _drop_shared_points(candidates, found[0], closest)
        slots = self._assign_slots(candidates, closest)
        if len(slots):
            pairs, where = np.array(list(slots)), np.array(list(slots.values()))
            if len(found) == 1:
                gradients[:, where] = np.einsum("pd,pdn->pn", found[0].normal[pairs], found[0].jacobian[pairs])
            else:
                per_block = np.stack([np.einsum("pd,pdn->pn", f.normal[pairs], f.jacobian[pairs]) for f in found])
                gradients[:, where] = per_block[self.block_of_step]
            rhs[:, where] = self.config.obstacle_margin - distance[:, pairs]
            owner[where] = pair_obstacle[pairs]
        return gradients, rhs, owner

    def _distance_along_horizon(self, found: list[LinkDistances], obstacles: ObstacleState) -> np.ndarray:
        """d_k of every pair at every step (H, P): within a block d_k = d_a - n^T (o_k - o_a).

        The floor (velocity 0) does not move.
        """
        pair_obstacle = found[0].obstacle
        velocity = np.zeros((found[0].count, self.dim))
        moving = pair_obstacle >= 0
        if obstacles.count:
            velocity[moving] = obstacles.velocities[pair_obstacle[moving]]
        if len(found) == 1:
            along = (found[0].normal * velocity).sum(axis=1) * self.config.dt
            return found[0].distance[None] - self.steps_from_query[:, None] * along[None]
        along = np.einsum("bpd,pd->bp", np.stack([f.normal for f in found]), velocity) * self.config.dt
        return (np.stack([f.distance for f in found])[self.block_of_step]
                - self.steps_from_query[:, None] * along[self.block_of_step])

    def _assign_slots(self, candidates: np.ndarray, closest: np.ndarray) -> dict[int, int]:
        """Pair (world row) -> constraint slot, for the nearest ``pairs`` candidates.

        A pair keeps its slot from one control step to the next while it stays
        selected, so OSQP's warm start (the previous multipliers) belongs to
        the same pair; new pairs take the free slots.
        """
        m = self.pairs
        chosen = candidates[np.argsort(closest[candidates], kind="stable")[:m]].tolist()
        kept = {pair: slot for pair, slot in self.slots.items() if pair in chosen}
        free = sorted(set(range(m)) - set(kept.values()))
        for pair in chosen:
            if pair not in kept:
                kept[pair] = free.pop(0)
        self.slots = kept
        return kept
