"""The observation vector: the paper's state (section III-A), in fixed slots.

    S_t = {end-effector position, obstacle positions, goal position, velocity}

Layout for dimension ``d`` (2 or 3), ``K = 3`` obstacle slots:

=========================  ==========  ======================================
slice                      size        meaning
=========================  ==========  ======================================
``ee``                     d           end-effector position (m)
``obstacles``              K * d       obstacle centres (m), zeros if absent
``goal``                   d           goal position (m)
``ee_velocity``            d           end-effector velocity (m/s)
``mask``                   K           1 if the slot holds an obstacle, else 0
=========================  ==========  ======================================

The first ``6 d`` values are the paper's state (12 in 2D, 18 in 3D); the mask
lets the network tell an absent obstacle from one at the origin.

The extended observation (``extended=True``, the env's default) appends what
the paper's state leaves the network to infer, and what a choice among the
macro-actions depends on:

=========================  ==========  ======================================
``goal_rel``               d           goal - end effector (m)
``obstacles_rel``          K * d       obstacle centre - end effector (m)
``obstacle_velocities``    K * d       obstacle velocities (m/s)
``radii``                  K           obstacle radii (m)
``joints_sin``             n           sin of every joint angle (n joints)
``joints_cos``             n           cos of every joint angle
``time_left``              1           fraction of the episode's steps left (1 at reset), or
                                       steps left over ``EnvConfig.time_left_steps``
=========================  ==========  ======================================

Which way round a wall works depends on the arm's configuration, which the
end effector alone does not show (the same point is reached elbow up or elbow
down); sin and cos keep a joint that turns freely continuous. When to give up
on a waypoint depends on the time left: a policy that cannot see it treats a
time-out as part of the state (Pardo et al., "Time Limits in Reinforcement
Learning", ICML 2018).
"""

from __future__ import annotations

import functools

import numpy as np
from arl.shared.task.scenario import MAX_OBSTACLES
from arl.shared.world.contract import ObstacleState

K = MAX_OBSTACLES


def observation_size(dim: int, extended: bool = False, n_joints: int = 0) -> int:
    """Length of the observation of a ``dim``-dimensional arm with ``n_joints`` joints (the module table)."""
    base = 6 * dim + K
    return base + (dim + 2 * K * dim + K + 2 * n_joints + 1 if extended else 0)


def observation_slices(dim: int, extended: bool = False, n_joints: int = 0) -> dict[str, slice]:
    """Name -> slice of each block in the observation vector."""
    return dict(_slices(dim, extended, n_joints))


@functools.lru_cache(maxsize=8)
def _slices(dim: int, extended: bool, n_joints: int = 0) -> dict[str, slice]:
    """:func:`observation_slices`, computed once per layout (controllers unpack every step)."""
    sizes = [("ee", dim), ("obstacles", K * dim), ("goal", dim), ("ee_velocity", dim), ("mask", K)]
    if extended:
        sizes += [("goal_rel", dim), ("obstacles_rel", K * dim), ("obstacle_velocities", K * dim),
                  ("radii", K), ("joints_sin", n_joints), ("joints_cos", n_joints), ("time_left", 1)]
    out, start = {}, 0
    for name, size in sizes:
        out[name] = slice(start, start + size)
        start += size
    return out


def observation_labels(dim: int, extended: bool = False, n_joints: int = 0) -> list[str]:
    """A human-readable label for every index (used by docs, tutorial 01 and the 2D -> 3D promotion)."""
    axes = "xyz"[:dim]
    labels = [f"ee_{a}" for a in axes]
    labels += [f"obstacle{k}_{a}" for k in range(K) for a in axes]
    labels += [f"goal_{a}" for a in axes] + [f"ee_v{a}" for a in axes]
    labels += [f"mask{k}" for k in range(K)]
    if extended:
        labels += [f"goal_rel_{a}" for a in axes]
        labels += [f"obstacle{k}_rel_{a}" for k in range(K) for a in axes]
        labels += [f"obstacle{k}_v{a}" for k in range(K) for a in axes]
        labels += [f"obstacle{k}_radius" for k in range(K)]
        labels += [f"joint{j}_sin" for j in range(n_joints)] + [f"joint{j}_cos" for j in range(n_joints)]
        labels += ["time_left"]
    return labels


def build_observation(ee: np.ndarray, ee_velocity: np.ndarray, goal: np.ndarray,
                      obstacles: ObstacleState, extended: bool = False, joints: np.ndarray | None = None,
                      time_left: float = 1.0) -> np.ndarray:
    """Assemble the float32 observation from world quantities (see the module tables).

    ``joints`` (rad) and ``time_left`` (fraction of the episode's steps left) feed the extended layout.
    Written block by block into one float32 array (zeros where a slot is
    empty): each value is rounded to float32 once, as a float64 concatenation
    cast at the end would, without building the intermediate arrays.
    """
    dim = ee.shape[0]
    n = min(obstacles.count, K)
    n_joints = 0 if joints is None else len(joints)
    out = np.zeros(observation_size(dim, extended, n_joints), dtype=np.float32)
    out[:dim] = ee
    out[4 * dim:5 * dim] = goal
    out[5 * dim:6 * dim] = ee_velocity
    if n:
        positions = obstacles.positions[:n]
        out[dim:dim + n * dim] = positions.ravel()
        out[6 * dim:6 * dim + n] = 1.0
    if extended:
        rel = 6 * dim + K + dim          # start of the obstacles_rel block; velocities and radii follow
        out[rel - dim:rel] = goal - ee
        if n:
            out[rel:rel + n * dim] = (positions - ee).ravel()
            vel = rel + K * dim
            out[vel:vel + n * dim] = obstacles.velocities[:n].ravel()
            radii = vel + K * dim
            out[radii:radii + n] = obstacles.radii[:n]
        start = rel + 2 * K * dim + K     # the joint blocks and the time left close the vector
        if n_joints:
            out[start:start + n_joints] = np.sin(joints)
            out[start + n_joints:start + 2 * n_joints] = np.cos(joints)
        out[-1] = time_left
    return out


def unpack_observation(obs: np.ndarray, dim: int) -> dict[str, np.ndarray]:
    """The inverse of :func:`build_observation` for the paper's blocks (works on batches too)."""
    s = _slices(dim, False)
    obs = np.asarray(obs)
    return {
        "ee": obs[..., s["ee"]],
        "obstacles": obs[..., s["obstacles"]].reshape(*obs.shape[:-1], K, dim),
        "goal": obs[..., s["goal"]],
        "ee_velocity": obs[..., s["ee_velocity"]],
        "mask": obs[..., s["mask"]],
    }
