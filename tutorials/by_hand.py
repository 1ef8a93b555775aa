"""The paper's equations worked by hand, beside the toolkit's functions that compute them.

Tutorials 04 (eq. 7) and 06 (eq. 1) print these numbers; ``tests/test_tutorial_equations.py``
checks each against the toolkit, so the hand versions cannot drift from the code.

* :func:`riccati_scalar` -- the discrete algebraic Riccati equation of a single integrator, solved
  with the quadratic formula: the terminal weight P_H of eq. (7);
* :func:`one_link_mpc_by_hand` / :func:`one_link_mpc_toolkit` -- eq. (7) for one joint over a
  horizon of one step, in closed form and by :class:`~arl.shared.control.arm_mpc.ArmMPC`;
* :func:`discounted_return` -- the sum inside eq. (1) for one episode's rewards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np


def riccati_scalar(q: float, r: float, dt: float) -> float:
    """P of the DARE for x_{k+1} = x_k + dt u_k with stage cost q x^2 + r u^2 (one axis).

    The DARE ``P = P - P^2 dt^2 / (r + dt^2 P) + q`` reduces to
    ``dt^2 P^2 - q dt^2 P - q r = 0``, whose positive root is
    ``P = (q dt^2 + sqrt(q^2 dt^4 + 4 dt^2 q r)) / (2 dt^2)``.
    """
    a, b, c = dt * dt, -q * dt * dt, -q * r
    return (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)


@dataclass(frozen=True)
class OneLinkProblem:
    """One revolute joint of a planar arm, its end effector at ``length`` along the link: eq. (7) with H = 1."""

    angle: float = 0.3
    """joint angle q_0 (rad)"""
    length: float = 0.5
    """link length (m): p_ee = length (cos q, sin q)"""
    reference: tuple[float, float] = (0.46, 0.20)
    """the end-effector reference p_ref (m); near p_0, so that no bound is active"""
    previous_rate: float = 0.0
    """qdot_prev, the rate applied at the step before (rad/s)"""
    rate_limit: float = 1.0
    """|qdot| <= rate_limit (rad/s)"""

    def ee(self) -> np.ndarray:
        return self.length * np.array([math.cos(self.angle), math.sin(self.angle)])

    def jacobian(self) -> np.ndarray:
        """d p_ee / d q, shape (2, 1)."""
        return self.length * np.array([[-math.sin(self.angle)], [math.cos(self.angle)]])


def one_link_mpc_by_hand(problem: OneLinkProblem, config) -> dict:
    """Eq. (7) for one joint and H = 1, no obstacle, minimised in closed form.

    With u = qdot_0, j = J (2-vector), e = p_ref - p_0 and dq_1 = dt u the objective is

        f(u) = P_H ||dt j u - e||^2 + w_e u^2 + w_s (u - qdot_prev)^2

    (terminal cost, effort, smoothness; the tracking sum over k = 1..H-1 is empty for H = 1,
    and no obstacle means no slack). f is a parabola in u, so

        u* = (P_H dt j.e + w_s qdot_prev) / (P_H dt^2 |j|^2 + w_e + w_s),

    and the constraints are bounds on u: the rate limit, and the end-effector speed polytope
    |D j u| <= v_max row by row; the minimum of a parabola over an interval is u* clipped to it.
    Returns every intermediate number.
    """
    from arl.shared.control.mpc_model import speed_polytope

    dt = config.dt
    p_h = config.terminal_scale * riccati_scalar(config.q_track, max(config.joint_effort, 1e-9), dt)
    j = problem.jacobian()[:, 0]
    e = np.asarray(problem.reference, dtype=float) - problem.ee()
    w_e, w_s = config.joint_effort, config.joint_smooth
    numerator = p_h * dt * float(j @ e) + w_s * problem.previous_rate
    denominator = p_h * dt * dt * float(j @ j) + w_e + w_s
    unconstrained = numerator / denominator
    rows = speed_polytope(2, config.speed_constraint) @ j
    speed_bound = config.speed_limit / float(np.max(np.abs(rows)))
    bound = min(problem.rate_limit, speed_bound)
    if config.joint_rate_limit is not None:
        bound = min(bound, config.joint_rate_limit)
    rate = float(np.clip(unconstrained, -bound, bound))

    def objective(u: float) -> float:
        return p_h * float(np.sum((dt * j * u - e) ** 2)) + w_e * u * u + w_s * (u - problem.previous_rate) ** 2

    return {"P_H": p_h, "j": j, "e": e, "numerator": numerator, "denominator": denominator,
            "unconstrained": unconstrained, "speed_bound": speed_bound, "bound": bound, "rate": rate,
            "objective": objective}


def one_link_mpc_toolkit(problem: OneLinkProblem, config) -> float:
    """The same problem solved by the toolkit's :class:`ArmMPC` (CVXPY canonicalised once, OSQP): qdot_0."""
    from arl.shared.control.arm_mpc import ArmMPC
    from arl.shared.world.contract import LinkDistances

    cfg = replace(config, horizon=1)
    mpc = ArmMPC(cfg, n_joints=1, dim=2, joint_low=[-np.inf], joint_high=[np.inf],
                 rate_limits=[problem.rate_limit], pairs=1)
    mpc.reseed([problem.previous_rate])

    def no_obstacles(_obstacles):
        return LinkDistances(distance=np.zeros(0), normal=np.zeros((0, 2)), point=np.zeros((0, 2)),
                             jacobian=np.zeros((0, 2, 1)), link=np.zeros(0, dtype=int),
                             obstacle=np.zeros(0, dtype=int))

    result = mpc.solve([problem.angle], problem.ee(), problem.jacobian(), np.asarray(problem.reference),
                       None, no_obstacles)
    if result.fallback:
        raise RuntimeError(f"the one-link MPC fell back: {result.status}")
    return float(result.joint_rates[0])


def discounted_return(rewards, gamma: float) -> float:
    """sum_t gamma^t r_t of one episode: the quantity whose expectation eq. (1) maximises."""
    return float(sum(gamma ** t * r for t, r in enumerate(rewards)))
