"""Resolved-rate control shared by both stages.

Both arms are commanded in end-effector velocity; the stage turns a Cartesian
velocity ``v`` into joint rates with damped least squares (Nakamura & Hanafusa
1986; Wampler 1986), which stays bounded near singularities where the plain
pseudo-inverse blows up:

    qdot = J^T (J J^T + lambda^2 I)^-1 v
"""

from __future__ import annotations

import numpy as np


def damped_least_squares(jacobian: np.ndarray, velocity: np.ndarray, damping: float) -> np.ndarray:
    """Joint rates ``J^T (J J^T + damping^2 I)^-1 v`` for a ``(m, n)`` Jacobian and ``(m,)`` velocity."""
    jjt = jacobian @ jacobian.T
    jjt.flat[:: jjt.shape[0] + 1] += damping * damping
    return jacobian.T @ np.linalg.solve(jjt, velocity)


def clip_speed(command: np.ndarray, speed_limit: float) -> np.ndarray:
    """Scale a Cartesian velocity radially so its norm is at most ``speed_limit`` (keeps the direction)."""
    speed = float(np.linalg.norm(command))
    return command * (speed_limit / speed) if speed > speed_limit else command


def scale_to_limits(joint_rates: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Scale all joint rates by one factor so none exceeds its limit (keeps the Cartesian direction)."""
    ratio = np.max(np.abs(joint_rates) / limits)
    return joint_rates / ratio if ratio > 1.0 else joint_rates


#: proportional gain (1/s) of straight-line control: full speed beyond ``speed_limit / gain`` metres
DEFAULT_GAIN = 4.0


def proportional_command(target: np.ndarray, position: np.ndarray, gain: float, speed_limit: float) -> np.ndarray:
    """Straight-line P-control ``v = gain * (target - position)``, its norm capped at ``speed_limit``.

    The one proportional controller of the toolkit: greedy, the options' low
    level and the hybrid's option layer all call it (capping the norm, not each
    axis, keeps the direction).
    """
    return clip_speed(gain * (np.asarray(target, dtype=float) - position), speed_limit)
