"""The model and the constraint pieces both MPCs build eq. (7) from: the point model, the Riccati
terminal weight and the speed polytope.

The point model (:mod:`arl.shared.control.mpc`) uses all three; the whole-arm
model (:mod:`arl.shared.control.arm_mpc`) uses the single integrator's Riccati
weight for its terminal cost and the polytope for the end effector's speed.
"""

from __future__ import annotations

import functools
import itertools

import control
import numpy as np
from arl.shared.control.config import POINT_DYNAMICS


def point_model(model: str, dim: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete point model s_{t+1} = Ad s_t + Bd a_t of the EE (f in eq. 7).

    Double integrator per axis: d/dt [p, v] = [v, a]; single integrator:
    d/dt p = u. Built as a continuous ``control.ss`` and sampled with a
    zero-order hold, so Ad, Bd are exact for inputs held over one period.
    Returns Ad (n, n) and Bd (n, dim) with n = 2*dim or dim.
    """
    eye, zero = np.eye(dim), np.zeros((dim, dim))
    if model == "double_integrator":
        a = np.block([[zero, eye], [zero, zero]])
        b = np.vstack([zero, eye])
    elif model == "single_integrator":
        a, b = zero, eye
    else:
        raise ValueError(f"unknown point dynamics {model!r}; use one of {POINT_DYNAMICS}")
    n = a.shape[0]
    continuous = control.ss(a, b, np.eye(n), np.zeros((n, dim)))
    discrete = control.sample_system(continuous, dt, method="zoh")
    return np.asarray(discrete.A), np.asarray(discrete.B)


def riccati_terminal_weight(
    ad: np.ndarray, bd: np.ndarray, q: np.ndarray, r: np.ndarray
) -> np.ndarray:
    """Terminal weight P of c_f(s_H) = (s_H - s_ref)^T P (s_H - s_ref) in eq. (7).

    P solves the discrete algebraic Riccati equation
    P = Ad^T P Ad - Ad^T P Bd (R + Bd^T P Bd)^-1 Bd^T P Ad + Q,
    so c_f is the infinite-horizon LQR cost-to-go of the same model.
    """
    p, _, _ = control.dare(ad, bd, q, r)
    p = np.asarray(p)
    return 0.5 * (p + p.T)  # symmetrise away round-off so cvxpy accepts it as PSD


def speed_polytope(dim: int, kind: str = "polytope") -> np.ndarray:
    """:func:`_speed_polytope` (a vertex enumeration, 30 ms in 3D), computed once per shape and copied."""
    return _speed_polytope(dim, kind).copy()


@functools.lru_cache(maxsize=8)
def _speed_polytope(dim: int, kind: str) -> np.ndarray:
    """Rows D with |D v|_inf <= L implying ||v||_2 <= L ("polytope"), or D = I ("box").

    Facet directions: 8 in 2D (a 16-gon), 13 in 3D (axes, face and body
    diagonals). They are scaled by the polytope's circumradius, found by
    enumerating its vertices, so the polytope is inscribed in the ball of
    radius L: the norm limit holds exactly while the QP stays a QP. The price
    is speed in the worst direction: at most 2% (2D) or 11% (3D) below L.
    """
    if kind == "box":
        return np.eye(dim)
    if kind != "polytope":
        raise ValueError(f"unknown speed_constraint {kind!r}; use 'polytope' or 'box'")
    if dim == 2:
        angles = np.arange(8) * np.pi / 8
        directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    elif dim == 3:
        directions = np.array(
            [d for d in itertools.product((-1, 0, 1), repeat=3) if d > (0, 0, 0)],
            dtype=float,
        )
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    else:
        raise ValueError(f"dim must be 2 or 3, got {dim}")
    facets = np.vstack([directions, -directions])
    radius = 0.0
    for rows in itertools.combinations(range(len(facets)), dim):
        sub = facets[list(rows)]
        if abs(np.linalg.det(sub)) < 1e-9:
            continue
        vertex = np.linalg.solve(sub, np.ones(dim))
        if np.all(facets @ vertex <= 1.0 + 1e-9):
            radius = max(radius, float(np.linalg.norm(vertex)))
    return directions * radius
