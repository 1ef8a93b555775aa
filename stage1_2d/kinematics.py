"""Forward kinematics and Jacobian of the planar 3-link arm (analytic).

Joint angles are relative: link 1 is measured from the +x axis, link i from
link i-1, counter-clockwise positive. With cumulative angles
``phi_i = q_1 + ... + q_i`` the joint points are

    p_0 = 0,   p_i = p_{i-1} + L_i (cos phi_i, sin phi_i)

and the end effector is ``p_3``.
"""

from __future__ import annotations

import numpy as np

LINK_LENGTHS = (0.5, 0.4, 0.3)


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
    phi = np.cumsum(q)
    lx = -np.asarray(lengths) * np.sin(phi)
    ly = np.asarray(lengths) * np.cos(phi)
    # d p_ee / d q_j = sum_{i >= j} L_i (-sin phi_i, cos phi_i)
    return np.vstack([np.cumsum(lx[::-1])[::-1], np.cumsum(ly[::-1])[::-1]])
