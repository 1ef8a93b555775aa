"""Forward kinematics and Jacobian of the planar 3-link arm (analytic).

Joint angles are relative: link 1 is measured from the +x axis, link i from
link i-1, counter-clockwise positive. With cumulative angles
``phi_i = q_1 + ... + q_i`` the joint points are

    p_0 = 0,   p_i = p_{i-1} + L_i (cos phi_i, sin phi_i)

and the end effector is ``p_3``.

The arm's constants live here, once: the world (:mod:`arl.stage1_2d.world`), the
stage spec (:data:`arl.stage1_2d.STAGE`, through which the scenario generator and
the controllers see them) all read them.
"""

from __future__ import annotations

import math

import numpy as np

#: link lengths (m), base to tip
LINK_LENGTHS = (0.5, 0.4, 0.3)
#: half-thickness (m) of every link: each is a segment of this radius (a rounded bar)
LINK_RADIUS = 0.02
#: limit (rad) of joints 2 and 3, both ways; joint 1 turns freely
JOINT_LIMIT = 2.8
#: joint position limits (rad)
JOINT_LOW = (-float("inf"), -JOINT_LIMIT, -JOINT_LIMIT)
JOINT_HIGH = (float("inf"), JOINT_LIMIT, JOINT_LIMIT)
#: joint-rate limit (rad/s) of every joint
MAX_JOINT_RATE = 4.0
#: default start pose (rad) when a scenario gives none
HOME = (0.3, 1.0, 0.8)
#: default workspace box (m), centred on the base: the obstacles reflect off its walls
WORKSPACE_LOW = (-1.3, -1.3)
WORKSPACE_HIGH = (1.3, 1.3)


def link_points(q: np.ndarray, lengths=LINK_LENGTHS) -> np.ndarray:
    """Base, elbow, wrist and end-effector positions, shape ``(4, 2)``."""
    phi = np.cumsum(q)
    steps = np.asarray(lengths)[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    return np.vstack([np.zeros(2), np.cumsum(steps, axis=0)])


def forward_kinematics(q: np.ndarray, lengths=LINK_LENGTHS) -> np.ndarray:
    """End-effector position (m), shape ``(2,)``."""
    return link_points(q, lengths)[-1]


def jacobian(q: np.ndarray, lengths=LINK_LENGTHS) -> np.ndarray:
    """The 2x3 Jacobian d p_ee / d q: column j sums the links from joint j outward."""
    return np.array(jacobian_rows(float(q[0]), float(q[1]), float(q[2]), lengths))


def jacobian_rows(q1: float, q2: float, q3: float,
                  lengths=LINK_LENGTHS) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """:func:`jacobian` as two rows of plain floats (x and y), for the per-step inverse of the world."""
    # d p_ee / d q_j = sum_{i >= j} L_i (-sin phi_i, cos phi_i); scalar math: this runs every step
    l1, l2, l3 = lengths
    p1 = q1
    p2 = p1 + q2
    p3 = p2 + q3
    x3, y3 = l3 * math.cos(p3), l3 * math.sin(p3)
    x2, y2 = x3 + l2 * math.cos(p2), y3 + l2 * math.sin(p2)
    x1, y1 = x2 + l1 * math.cos(p1), y2 + l1 * math.sin(p1)
    return (-y1, -y2, -y3), (x1, x2, x3)
