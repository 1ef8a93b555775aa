"""Distances between points and the arm's links (straight segments), in any dimension."""

from __future__ import annotations

import numpy as np


def points_to_segments_distance(points: np.ndarray, seg_a: np.ndarray, seg_b: np.ndarray) -> np.ndarray:
    """Distance from each of ``m`` points to each of ``k`` segments ``a_j b_j``: shape ``(m, k)``."""
    ab = seg_b - seg_a                                   # (k, d)
    ap = points[:, None, :] - seg_a[None, :, :]          # (m, k, d)
    denom = np.maximum((ab * ab).sum(-1), 1e-12)
    t = ((ap * ab).sum(-1) / denom).clip(0.0, 1.0)      # (m, k): closest point parameter
    gap = ap - t[..., None] * ab
    return np.sqrt((gap * gap).sum(-1))


def points_to_polyline_distance(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest segment of a polyline ``(k+1, d)``: shape ``(m,)``."""
    return points_to_segments_distance(points, polyline[:-1], polyline[1:]).min(axis=1)
