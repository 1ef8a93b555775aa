"""Distances between points and the arm's links (straight segments), in any dimension."""

from __future__ import annotations

import numpy as np


def points_to_segments_distance(points: np.ndarray, seg_a: np.ndarray, seg_b: np.ndarray) -> np.ndarray:
    """Distance from each of ``m`` points to each of ``k`` segments ``a_j b_j``: shape ``(m, k)``."""
    ab = seg_b - seg_a                                   # (k, d)
    ap = points[:, None, :] - seg_a[None, :, :]          # (m, k, d)
    denom = np.maximum(np.einsum("kd,kd->k", ab, ab), 1e-12)
    t = np.clip(np.einsum("mkd,kd->mk", ap, ab) / denom, 0.0, 1.0)
    closest = seg_a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=-1)


def points_to_polyline_distance(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest segment of a polyline ``(k+1, d)``: shape ``(m,)``."""
    return points_to_segments_distance(points, polyline[:-1], polyline[1:]).min(axis=1)
