"""Closest points between obstacles (discs, spheres) and the arm's links (segments, capsules), in any
dimension, and the Jacobians of points on a revolute chain.

A link is a segment ``a b`` thickened by a radius ``rho`` (a capsule; in 2D a
rounded bar), an obstacle a ball of centre ``c`` and radius ``r``. The point of
the link's axis closest to ``c`` is

    p = a + t (b - a),   t = clip(((c - a) . (b - a)) / |b - a|^2, 0, 1)

and the signed distance between the two surfaces is ``|c - p| - r - rho``
(negative: penetration), with the unit normal ``n = (p - c) / |p - c|`` pointing
from the obstacle toward the link. These are what a whole-arm avoidance
constraint needs (:class:`arl.shared.world.contract.LinkDistances`).
"""

from __future__ import annotations

import numpy as np


def closest_points_on_segments(centres: np.ndarray, seg_a: np.ndarray,
                               seg_b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest point ``p = a + t (b - a)`` of each of ``k`` segments to each of ``n`` points ``c``.

    Returns ``(p, c - p, |c - p|)`` of shapes ``(n, k, d)``, ``(n, k, d)``, ``(n, k)``.
    """
    ab = seg_b - seg_a                                   # (k, d)
    t, gap, dist = _closest(centres, seg_a, ab, _segment_denominator(ab))
    return seg_a[None, :, :] + t[..., None] * ab, gap, dist


def _segment_denominator(ab: np.ndarray) -> np.ndarray:
    return np.maximum((ab * ab).sum(-1), 1e-12)          # a zero-length segment is its point a


def _closest(centres, seg_a, ab, denom):
    """``t`` ``(n, k)``, ``c - p`` ``(n, k, d)`` and ``|c - p|`` ``(n, k)``: the one formula every caller uses."""
    ap = centres[:, None, :] - seg_a[None, :, :]         # (n, k, d)
    t = ((ap * ab).sum(-1) / denom).clip(0.0, 1.0)       # (n, k): closest point parameter
    gap = ap - t[..., None] * ab
    return t, gap, np.sqrt((gap * gap).sum(-1))


def _unit_normals(gap: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """``-gap / |gap|``; where the ball's centre is on the axis itself (no direction), the last axis."""
    if dist.size and dist.min() > 1e-12:  # the common case, one comparison
        return -gap / dist[..., None]
    safe = dist > 1e-12
    normal = -gap / np.where(safe, dist, 1.0)[..., None]
    normal[~safe] = np.eye(gap.shape[-1])[-1]
    return normal


def points_to_segments_distance(points: np.ndarray, seg_a: np.ndarray, seg_b: np.ndarray) -> np.ndarray:
    """Distance from each of ``m`` points to each of ``k`` segments ``a_j b_j``: shape ``(m, k)``."""
    return closest_points_on_segments(points, seg_a, seg_b)[2]


def points_to_polyline_distance(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest segment of a polyline ``(k+1, d)``: shape ``(m,)``."""
    return points_to_segments_distance(points, polyline[:-1], polyline[1:]).min(axis=1)


def spheres_to_capsules(centres: np.ndarray, radii: np.ndarray, seg_a: np.ndarray, seg_b: np.ndarray,
                        link_radii: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed surface distance, normal and closest axis point between ``n`` balls and ``k`` capsules.

    ``distance[i, j] = |c_i - p_ij| - r_i - rho_j`` (m), shape ``(n, k)``;
    ``normal[i, j] = (p_ij - c_i) / |p_ij - c_i|``, shape ``(n, k, d)`` (a ball
    centred on the axis itself has no direction: there it is the last axis,
    ``+y`` in 2D, ``+z`` in 3D); ``point[i, j] = p_ij`` on capsule ``j``'s axis,
    shape ``(n, k, d)``.
    """
    ab = seg_b - seg_a
    t, gap, dist = _closest(centres, seg_a, ab, _segment_denominator(ab))
    # this subtraction order is the one PosedCapsules uses: the worlds' clearance and the minimum
    # of their link distances agree to the bit
    distance = (dist - radii[:, None]) - link_radii[None, :]
    return distance, _unit_normals(gap, dist), seg_a[None, :, :] + t[..., None] * ab


class PosedCapsules:
    """The arm's links at one configuration, as capsules that know how their axis points move.

    Capsule ``k`` is the segment ``a_k b_k`` thickened by ``rho_k``; ``J_a`` and
    ``J_b`` ``(k, d, n_joints)`` are the Jacobians of its end points as points
    fixed on link ``k``. The Jacobian of a point fixed on a link is affine in
    the point (:func:`revolute_point_jacobians`), so the axis point
    ``p = a + t (b - a)`` has

        J(p) = J_a + t (J_b - J_a)

    and :meth:`to_spheres` needs no kinematics at all: everything that depends
    on the joints is computed once, here, and any number of obstacle sets
    (the current ones, the ones predicted over a horizon) are measured against it.
    """

    def __init__(self, seg_a: np.ndarray, seg_b: np.ndarray, radii: np.ndarray,
                 jac_a: np.ndarray, jac_b: np.ndarray):
        self.seg_a = seg_a
        self.seg_b = seg_b
        self.radii = radii
        self.jac_a = jac_a
        self.ab = seg_b - seg_a
        self._denom = _segment_denominator(self.ab)
        self._jac_ab = jac_b - jac_a

    def to_spheres(self, centres: np.ndarray,
                   radii: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Distance ``(n, k)``, normal ``(n, k, d)``, closest axis point ``(n, k, d)`` and its Jacobian
        ``(n, k, d, n_joints)`` for ``n`` balls (as :func:`spheres_to_capsules`)."""
        t, gap, dist = _closest(centres, self.seg_a, self.ab, self._denom)
        distance = (dist - radii[:, None]) - self.radii[None, :]
        point = self.seg_a[None, :, :] + t[..., None] * self.ab
        jacobian = self.jac_a[None] + t[..., None, None] * self._jac_ab[None]
        return distance, _unit_normals(gap, dist), point, jacobian


def revolute_point_jacobians(points: np.ndarray, n_moving: np.ndarray, origins: np.ndarray,
                             axes: np.ndarray | None = None) -> np.ndarray:
    """Linear Jacobians ``d p / d q`` of points fixed on the links of a serial chain of revolute joints.

    Joint ``j`` turns about the unit axis ``a_j`` through ``o_j`` and moves
    every link after it, so for a point ``p`` on a link moved by the first
    ``n_moving`` joints, column ``j`` is

        J_j = a_j x (p - o_j)   for j < n_moving,   0 otherwise

    ``points`` ``(m, d)``, ``n_moving`` ``(m,)`` int, ``origins`` ``(n, d)``,
    ``axes`` ``(n, 3)``; ``axes=None`` is the planar arm (every axis ``+z``, so
    ``J_j = (-(p - o_j)_y, (p - o_j)_x)``). Returns ``(m, d, n)``.
    """
    rel = points[:, None, :] - origins[None, :, :]       # (m, n, d)
    if axes is None:
        jac = np.stack([-rel[..., 1], rel[..., 0]], axis=1)
    else:
        ax, ay, az = axes[:, 0], axes[:, 1], axes[:, 2]
        rx, ry, rz = rel[..., 0], rel[..., 1], rel[..., 2]
        jac = np.stack([ay * rz - az * ry, az * rx - ax * rz, ax * ry - ay * rx], axis=1)
    moved = np.arange(origins.shape[0])[None, :] < n_moving[:, None]   # (m, n)
    return jac * moved[:, None, :]
