"""Resolved-rate control shared by both stages.

Both arms are commanded in end-effector velocity; the stage turns a Cartesian
velocity ``v`` into joint rates with damped least squares (Nakamura & Hanafusa
1986; Wampler 1986), which stays bounded near singularities where the plain
pseudo-inverse blows up:

    qdot = J^T (J J^T + lambda^2 I)^-1 v
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np


def damped_least_squares(jacobian: np.ndarray, velocity: np.ndarray, damping: float) -> np.ndarray:
    """Joint rates ``J^T (J J^T + damping^2 I)^-1 v`` for a ``(m, n)`` Jacobian and ``(m,)`` velocity.

    For the 3 x n Jacobian of the 3D arm the 3x3 system is solved by its
    adjugate (:func:`_solve_3x3`), which costs a fraction of LAPACK's call
    overhead; other sizes go to ``np.linalg.solve``. Both agree to rounding.
    """
    jjt = jacobian @ jacobian.T
    if jjt.shape[0] == 3:
        a = jjt.tolist()
        for i in range(3):
            a[i][i] += damping * damping
        return jacobian.T @ np.array(_solve_3x3(a, np.ravel(velocity).tolist()))
    jjt.flat[:: jjt.shape[0] + 1] += damping * damping
    return jacobian.T @ np.linalg.solve(jjt, velocity)


def _solve_3x3(a, v) -> list[float]:
    """``A^-1 v = adj(A) v / det A`` for a symmetric positive definite 3x3 ``A`` (nested lists of floats)."""
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = a
    c00 = a11 * a22 - a12 * a12   # cofactors; A is symmetric, so adj(A) is too
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    det = a00 * c00 + a01 * c01 + a02 * c02
    v0, v1, v2 = v
    return [(c00 * v0 + c01 * v1 + c02 * v2) / det,
            (c01 * v0 + c11 * v1 + c12 * v2) / det,
            (c02 * v0 + c12 * v1 + c22 * v2) / det]


def damped_least_squares_2xn(jx, jy, vx: float, vy: float, damping: float) -> list[float]:
    """:func:`damped_least_squares` in closed form for a 2 x n Jacobian (the planar arm), on plain floats.

    ``jx`` and ``jy`` are the Jacobian's rows (sequences of n floats), ``(vx, vy)``
    the velocity. With ``A = J J^T + lambda^2 I = [[a, b], [b, d]]`` the 2x2
    inverse is explicit, ``A^-1 = [[d, -b], [-b, a]] / det A``, so

        y = A^-1 v,   qdot_j = jx_j y_0 + jy_j y_1

    and ``det A = a d - b^2`` is summed from positive terms only (Lagrange's
    identity ``|jx|^2 |jy|^2 - (jx . jy)^2 = sum_{i<k} (jx_i jy_k - jx_k jy_i)^2``),
    ``lambda^2 (lambda^2 + |jx|^2 + |jy|^2) + sum_{i<k} (...)^2``, which keeps
    it accurate near a singular pose where ``a d`` and ``b^2`` nearly cancel.
    Same rates as the LAPACK solve up to rounding (~1e-15 relative), ~20x
    faster for the 2x3 Jacobian of every 2D control step.
    """
    lam2 = damping * damping
    sx = sy = b = cross = 0.0
    for i, (x, y) in enumerate(zip(jx, jy)):
        sx += x * x
        sy += y * y
        b += x * y
        for k in range(i):
            c = jx[k] * y - x * jy[k]
            cross += c * c
    det = lam2 * (lam2 + sx + sy) + cross
    y0 = ((sy + lam2) * vx - b * vy) / det
    y1 = ((sx + lam2) * vy - b * vx) / det
    return [x * y0 + y * y1 for x, y in zip(jx, jy)]


def clip_speed(command: np.ndarray, speed_limit: float) -> np.ndarray:
    """Scale a Cartesian velocity radially so its norm is at most ``speed_limit`` (keeps the direction)."""
    speed = math.hypot(*np.ravel(command).tolist())  # np.linalg.norm, without its per-call cost
    return command * (speed_limit / speed) if speed > speed_limit else command


def scale_to_limits(joint_rates: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Scale all joint rates by one factor so none exceeds its limit (one per joint; keeps the Cartesian direction)."""
    # max |rate| / limit on floats: a handful of joints, where numpy's per-call cost is most of the work
    ratio = max(abs(r) / lim for r, lim in zip(np.ravel(joint_rates).tolist(), np.ravel(limits).tolist()))
    return joint_rates / ratio if ratio > 1.0 else joint_rates


def rates_within_limits(jacobian: np.ndarray, velocity: np.ndarray, q: np.ndarray,
                        low: np.ndarray, high: np.ndarray, rate_limits: np.ndarray,
                        damping: float, period: float) -> np.ndarray:
    """Joint rates that track ``velocity`` by damped least squares without leaving the joint limits.

    1. ``qdot = J^T (J J^T + lambda^2 I)^-1 v``, scaled by one factor so every
       ``|qdot_j| <= rate_limits_j`` (the Cartesian direction is kept).
    2. A joint whose rate would carry it past ``[low, high]`` within one control
       ``period`` is clamped to the rate that lands exactly on the limit (zero
       once it is there), and the other joints solve again for what it no longer
       delivers: ``v - J_clamped qdot_clamped``. Repeat until no joint is pushed
       out (joint clamping in the spirit of Flacco, De Luca & Khatib 2012, SNS).

    The arm then never presses against the URDF limits (which PyBullet would
    otherwise enforce, slowly), and near a limit it keeps moving with the
    joints that are still free.
    """
    rates = scale_to_limits(damped_least_squares(jacobian, velocity, damping), rate_limits)
    # the common case, no limit within reach, checked on floats (seven numbers; numpy's per-call cost
    # would be most of it)
    for qj, rj, lo_j, hi_j in zip(q.tolist(), rates.tolist(), low.tolist(), high.tolist()):
        after = qj + period * rj
        if after < lo_j or after > hi_j:
            break
    else:
        return rates
    # allowed rates this period; clipping both ends keeps lo <= hi even for a joint already outside
    lo = np.clip((low - q) / period, -rate_limits, rate_limits)
    hi = np.clip((high - q) / period, -rate_limits, rate_limits)
    outside = (rates < lo) | (rates > hi)
    clamped = np.zeros(q.shape[0], dtype=bool)
    for _ in range(q.shape[0]):
        clamped |= outside
        rates = np.where(clamped, np.clip(rates, lo, hi), rates)
        free = ~clamped
        if not free.any():
            break
        residual = velocity - jacobian[:, clamped] @ rates[clamped]
        rates[free] = scale_to_limits(damped_least_squares(jacobian[:, free], residual, damping),
                                      rate_limits[free])
        outside = free & ((rates < lo) | (rates > hi))
        if not outside.any():
            break
    return np.clip(rates, lo, hi)


#: proportional gain (1/s) of straight-line control: full speed beyond ``speed_limit / gain`` metres
DEFAULT_GAIN = 4.0


def proportional_command(target: np.ndarray, position: np.ndarray, gain: float, speed_limit: float) -> np.ndarray:
    """Straight-line P-control ``v = gain * (target - position)``, its norm capped at ``speed_limit``.

    The one proportional controller of the toolkit: greedy, the options' low
    level and the hybrid's option layer all call it (capping the norm, not each
    axis, keeps the direction).
    """
    return clip_speed(gain * (np.asarray(target, dtype=float) - position), speed_limit)


# -- numerical kinematics of any stage (its forward kinematics ``link_points`` is all it needs) --------
def ee_jacobian(link_points: Callable[[np.ndarray], np.ndarray], q: np.ndarray,
                eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """End-effector position and its Jacobian ``(dim, n)`` by forward differences of the forward kinematics."""
    ee = link_points(q)[-1]
    columns = []
    for j in range(q.shape[0]):
        dq = q.copy()
        dq[j] += eps
        columns.append((link_points(dq)[-1] - ee) / eps)
    return ee, np.stack(columns, axis=1)


def ik_starts(current: np.ndarray, home: np.ndarray, low: np.ndarray, high: np.ndarray, count: int,
              rng: np.random.Generator) -> list[np.ndarray]:
    """``count`` starts for :func:`inverse_kinematics`: the current joints, the home pose, the rest uniform
    within ``[low, high]`` (a joint without limits within half a turn of where it is), drawn from ``rng``."""
    current = np.asarray(current, dtype=float)
    draw_low = np.where(np.isfinite(low), low, current - math.pi)
    draw_high = np.where(np.isfinite(high), high, current + math.pi)
    starts = [current, np.asarray(home, dtype=float)]
    starts += [rng.uniform(draw_low, draw_high) for _ in range(max(count - 2, 0))]
    return starts[:count]


def inverse_kinematics(link_points: Callable[[np.ndarray], np.ndarray], goal: np.ndarray, seed: np.ndarray,
                       low: np.ndarray, high: np.ndarray, iterations: int = 60, damping: float = 0.05,
                       tolerance: float = 0.005, max_step: float = 0.5) -> np.ndarray | None:
    """A configuration within ``[low, high]`` whose end effector is within ``tolerance`` of ``goal``, or None.

    Damped least squares, ``q <- clip(q + J^T (J J^T + lambda^2 I)^-1 e, low, high)``
    with ``e = goal - p_ee(q)``, each step at most ``max_step`` rad (L2), from ``seed``.
    """
    q = np.clip(np.asarray(seed, dtype=float), low, high)
    for _ in range(iterations):
        ee, jac = ee_jacobian(link_points, q)
        error = goal - ee
        if np.linalg.norm(error) < tolerance:
            return q
        step = damped_least_squares(jac, error, damping)
        norm = np.linalg.norm(step)
        if norm > max_step:
            step *= max_step / norm
        q = np.clip(q + step, low, high)
    return q if np.linalg.norm(goal - link_points(q)[-1]) < tolerance else None
