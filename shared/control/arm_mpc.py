"""Whole-arm MPC in joint space (paper eq. 7, section III-C): every link kept clear, near solver speed.

Background
----------
The point model (:mod:`arl.shared.control.mpc`) plans for the end-effector point
and lets damped least squares move the links, which then cut corners around
obstacles. Eq. (7) is stated for the arm's state, s_{t+1} = f(s_t, a_t); here
the state is the joint vector q and the input the joint rates qdot, so the
plan moves the whole arm and uses its redundancy (the iiwa has four joints more
than a 3D position needs). Every link x obstacle pair (and link x floor in 3D)
becomes one linear constraint, written with the three things the world
contract names (:class:`~arl.shared.world.contract.LinkDistances`): the signed
distance d, the unit normal n and the Jacobian J_c of the link's closest point
(as in NEO, Haviland & Corke 2021).

Key equations
-------------
Model (per joint a single integrator; both stages' motors track a commanded
rate within a control period, so a second-order model would add states and
nothing to predict):

    q_{k+1} = q_k + dt qdot_k,        dq_k = q_k - q_0

End-effector map linearised at the current joints, re-linearised every control
step: p_k ~ p_0 + J (q_k - q_0), J = d p_ee / d q at q_0.

Eq. (7), ``arm_mpc_objective``:

    min   sum_{k=1}^{H-1} q_track ||J dq_k - (p_ref - p_0)||^2          tracking
        + P_H ||J dq_H - (p_ref - p_0)||^2                              terminal
        + joint_effort sum_k ||qdot_k||^2                                effort
        + joint_smooth (||qdot_0 - qdot_prev||^2 + sum_k ||qdot_k - qdot_{k-1}||^2)
        + slack_penalty sum_s sigma_s                                    exact L1 penalty
    s.t.  dq_1 = dt qdot_0,  dq_{k+1} = dq_k + dt qdot_k                 model
          q_low - q_0 <= dq_k <= q_high - q_0                            joint limits
          |qdot_k| <= rate limits                                        joint-rate limits
          |D J qdot_0| <= speed_limit                                    EE speed (polytope D)
          d_ks + n_ks^T J_ks dq_k + sigma_s >= margin,  sigma_s >= 0     every pair s, step k

The EE speed limit holds on the executed step; later steps are bounded by the
joint rates only (saturated speed rows on every step cost OSQP many times the
iterations). One slack per pair covers the whole horizon, so its penalty prices
the pair's largest violation.

P_H is the Riccati cost-to-go of the end effector moving as a single
integrator with the same weights (``riccati_terminal_weight`` of the point
model): what the arm is to first order where J has full row rank.

Each obstacle is predicted at constant velocity, o_k = o + k dt v_o, and the
world measures the links against the predicted positions
(``world.link_distances(predicted)``, same joints q_0). That query runs once
every ``relinearise_every`` horizon steps, at the middle step of each block;
within a block the distance follows the obstacle's predicted motion to first
order, d_k = d_a - n^T (o_k - o_a). Only the ``link_pairs`` pairs nearest
somewhere along the horizon, within ``influence_distance``, hold a constraint
slot (keeping it from step to step, so OSQP's warm start belongs to the same
pair); two links whose closest points to one obstacle coincide (at the joint
they share) count once, since a constraint given twice has no unique
multipliers and slows OSQP down. Unused slots are switched off (zero gradient,
right-hand side -1). An arm that starts inside an obstacle still gets a
feasible QP: the slack takes the violation.

Pseudocode of one control step (``ArmMPC.solve``)
------------------------------------------------
    1. p_ref - p_0, J, joint room q_low - q_0 and q_high - q_0, D J -> parameters
    2. for each block of horizon steps: link_distances(obstacles predicted at
       its middle step) -> the nearest pairs -> rows (n^T J_c, margin - d)
    3. parameters -> OSQP data by fixed sparse maps; update in place; solve
    4. command = qdot_0 (clipped to the rate limits); on any failure the arm
       brakes and backs its nearest links away with the joints that are not at a
       limit (``braking_joint_rates``)

With ``free_replan_every`` = k > 1 (an event-triggered MPC, used while a
hybrid's high level trains: ``HybridConfig.train_free_replan_every``), a
solve in free space -- no obstacle within ``influence_distance`` of any link
anywhere along the horizon, nor at the measured clearance -- leaves its plan
to be followed: the next k - 1 steps (at most H - 1) execute qdot_1, qdot_2,
... without solving, each scaled into the EE speed limit at the current J (the
QP bounds it on the executed step only), for as long as the target is the
same, the measured clearance stays beyond ``influence_distance`` and every
joint is within ``FREE_PLAN_TOLERANCE`` of where the plan put it; any
failure, a reseed or a fallback solves again. Near an obstacle it solves every
step.

Building a controller canonicalises its problem (0.2-0.3 s); a controller
built with the same config, sizes and limits as one before shares that work
(``_PROBLEMS``, :meth:`ParametricOSQP.clone`) and gets its own OSQP workspace,
so it solves exactly as a newly built one would (tested).

The in-place OSQP layer under it (one canonicalisation, every re-solve an update of OSQP's
data) is :mod:`arl.shared.control.osqp_layer`; the distance rows and the braking fallback are
:mod:`arl.shared.control.link_constraints`.

You should know
---------------
* The constraints are linearised at q_0: a link that swings far within the
  horizon is only approximately kept out. Re-solving every step (receding
  horizon) corrects it; the margin covers the rest.
* The obstacle normals sit in the constraint matrix, so OSQP refactorises its
  KKT system every step; warm starting still saves iterations.
* Anything that fails (non-finite input, an OSQP status other than
  "solved", an exception) returns ``braking_joint_rates`` with
  ``fallback=True``; nothing raises except wrong shapes. The next solve starts
  cold (no stale warm start).
* The QP is never truly infeasible (the slack takes any violation), yet with a
  large ``slack_penalty`` (the 2D hybrid's 1e5; never at the default 1e3 on the
  tuning suites) OSQP calls it "primal infeasible" where the plan would need
  slack, from a new workspace too (osqp/osqp#346 and #485 describe such false
  verdicts). Each such step brakes. ``solver_options["on_infeasible"] =
  "clarabel"`` hands the same data to CLARABEL instead and follows its slack
  plan (``arl bench slack --on-infeasible brake clarabel``, checkpoints/README.md).
* ``reseed`` forgets the warm start and takes the measured joint rates as
  the previous input: the hybrid calls it whenever the MPC re-enters after
  other layers acted, so a plan made steps ago (perhaps on the far side of an
  obstacle) never seeds the new one.

References: paper section III-C and eq. (7); Haviland & Corke, "NEO: A Novel
Expeditious Optimisation Algorithm for Reactive Motion Control of
Manipulators" (2021); Faverjon & Tournassoud (1987) for distance constraints
of links; Stellato et al., "OSQP" (2020); Schaller et al., "Embedded code
generation with CVXPY" (CVXPYgen, 2022).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, fields

import cvxpy as cp
import numpy as np
from arl.shared.control.config import ArmMPCConfig, osqp_settings
from arl.shared.control.link_constraints import DistanceRows, braking_joint_rates
from arl.shared.control.mpc_model import point_model, riccati_terminal_weight, speed_polytope
from arl.shared.control.osqp_layer import ParametricOSQP
from arl.shared.world.contract import LinkDistances, ObstacleState, joint_rate_room

#: an obstacle constraint counts as active when within this many metres of tight
ACTIVE_TOLERANCE = 1.0e-3
#: a free-space plan is followed unsolved only while every joint is within this many radians of where the
#: plan put it (``ArmMPCConfig.free_replan_every`` > 1)
FREE_PLAN_TOLERANCE = 0.02
#: a joint without a limit gets this much room (rad): finite, so OSQP's data stays finite
_UNLIMITED = 1.0e3
#: a small quadratic on the weighted slack beside its L1 penalty: the penalty stays exact (the
#: quadratic has no slope at zero), and OSQP, slow on variables with a purely linear cost, converges
_SLACK_CURVATURE = 1e-2


#: controllers built so far, by :meth:`ArmMPC._problem_key`: (problem, its variables and parameters, fast path)
_PROBLEMS: dict[tuple, tuple] = {}
_PROBLEM_CACHE_SIZE = 16
#: the CVXPY objects of the problem an ArmMPC keeps as attributes
_PROBLEM_HANDLES = ("rate_variable", "rates", "offsets", "weighted_slack", "jacobian", "reference_offset",
                    "previous_rates", "room_low", "room_high", "speed_map", "gradients", "rhs")


@dataclass
class ArmMPCResult:
    """Outcome of one whole-arm MPC control step."""

    joint_rates: np.ndarray
    """joint-rate command (n_joints,) in rad/s, within the rate limits"""
    ee_velocity: np.ndarray
    """the end-effector velocity it implies to first order, J qdot (dim,) in m/s"""
    status: str
    """OSQP's status ("solved", ...), "invalid_input" or "solver_error\""""
    solve_ms: float
    """wall time of the whole step (distance queries, data update, solve, unpacking) in ms"""
    fallback: bool
    """True when the solve failed and ``joint_rates`` is the braking fallback"""
    active_obstacles: int
    """obstacles (the floor counts as one) with a constraint tight somewhere along the horizon"""
    slack: float
    """total constraint slack in m (0 = every link kept its margin in the plan)"""
    predicted: np.ndarray
    """planned end-effector positions p_0 + J dq_k, (H+1, dim), row 0 the current position"""
    predicted_joints: np.ndarray
    """planned joints q_0 + dq_k, (H+1, n_joints)"""
    qp_ms: float = 0.0
    """of ``solve_ms``: OSQP's update and solve alone"""
    resolved: bool = False
    """True when OSQP called the QP infeasible and CLARABEL solved it (``on_infeasible`` "clarabel")"""


def arm_mpc_objective(rates, offsets, slack, jacobian, reference_offset, previous_rates,
                      terminal_weight: float, config: ArmMPCConfig) -> cp.Expression:
    """Eq. (7) in joint space: tracking through the linearised EE map, effort, smoothness, terminal, L1 slack.

    rates (H n,) = qdot_0..qdot_{H-1} stacked step by step; offsets (H, n) = dq_1..dq_H = q_k - q_0;
    slack (m,) the penalty-weighted slack, one per pair (its sum is the L1 penalty);
    jacobian (dim, n) = J at q_0; reference_offset (dim,) = p_ref - p_0;
    previous_rates (n,) the last applied rates; terminal_weight the scalar P_H.
    """
    h, n = offsets.shape
    error = offsets @ jacobian.T - cp.reshape(reference_offset, (1, reference_offset.shape[0]), order="C")
    tracking = cp.sum_squares(error[:-1]) if offsets.shape[0] > 1 else 0.0
    # effort and smoothness are one constant quadratic form in the rates (no auxiliary variables for
    # CVXPY to add): ||qdot_0 - qdot_prev||^2 + sum_k ||qdot_k - qdot_{k-1}||^2 = v^T (D^T D x I) v
    # - 2 qdot_prev^T qdot_0 + const, with v the rates stacked step by step and D the first difference
    difference = np.eye(h) - np.eye(h, k=-1)
    weight = config.joint_effort * np.eye(h * n) + config.joint_smooth * np.kron(difference.T @ difference, np.eye(n))
    return (config.q_track * tracking
            + config.terminal_scale * terminal_weight * cp.sum_squares(error[-1])
            + cp.quad_form(rates, weight)
            - 2.0 * config.joint_smooth * (previous_rates @ rates[:n])
            + cp.sum(slack) + _SLACK_CURVATURE * cp.sum_squares(slack))


def arm_terminal_weight(config: ArmMPCConfig, dim: int) -> float:
    """P_H: the LQR cost-to-go of the EE as a single integrator, weights q_track and joint_effort (scalar)."""
    ad, bd = point_model("single_integrator", dim, config.dt)
    weight = riccati_terminal_weight(ad, bd, config.q_track * np.eye(dim),
                                     max(config.joint_effort, 1e-9) * np.eye(dim))
    return float(weight[0, 0])


class ArmMPC:
    """Receding-horizon MPC of the whole arm in joint space (eq. 7), built once per arm.

    Usage::

        mpc = ArmMPC(ArmMPCConfig(), n_joints=3, dim=2, joint_low=lo, joint_high=hi, rate_limits=rl, pairs=9)
        result = mpc.solve(q, ee, J, goal, world.obstacles, world.link_distances)
        world.step(None, joint_rates=result.joint_rates)

    ``link_distances(obstacles)`` is the world's query: the current joints
    against the given (predicted) obstacles. Counters kept across ``reset``:
    ``steps``, ``fallbacks``, ``resolves`` (QPs CLARABEL solved after OSQP called them infeasible, with
    ``solver_options["on_infeasible"] = "clarabel"``), ``solve_times_ms``, ``iteration_log`` (OSQP iterations per solve).
    """

    def __init__(self, config: ArmMPCConfig | None, n_joints: int, dim: int, joint_low, joint_high, rate_limits,
                 pairs: int | None = None, track: str = "ee"):
        self.config = cfg = config if config is not None else ArmMPCConfig()
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim}")
        if track not in ("ee", "joints"):
            raise ValueError(f"track must be 'ee' or 'joints', got {track!r}")
        self.n, self.dim, self.horizon = n_joints, dim, cfg.horizon
        #: what the tracking cost follows: the end effector (map J, size dim) or the joints themselves
        #: (map I, size n_joints: a configuration target, e.g. the other elbow side or the other way round)
        self.track = track
        self.track_dim = dim if track == "ee" else n_joints
        self.pairs = int(pairs if pairs is not None else cfg.link_pairs)
        self.joint_low = np.nan_to_num(np.asarray(joint_low, dtype=float), neginf=-_UNLIMITED, posinf=_UNLIMITED)
        self.joint_high = np.nan_to_num(np.asarray(joint_high, dtype=float), neginf=-_UNLIMITED, posinf=_UNLIMITED)
        rate_limits = np.asarray(rate_limits, dtype=float).reshape(-1)
        if cfg.joint_rate_limit is not None:
            rate_limits = np.minimum(rate_limits, cfg.joint_rate_limit)
        if not (self.joint_low.shape == self.joint_high.shape == rate_limits.shape == (n_joints,)):
            raise ValueError(f"joint limits and rate limits must have shape ({n_joints},)")
        if not np.all(rate_limits > 0):
            raise ValueError(f"every joint-rate limit must be > 0, got {rate_limits}")
        self.rate_limits = rate_limits
        # the speed limit binds the tracked point's velocity: the EE's (m/s), or each joint's (rad/s) in
        # joint tracking, where the rate limits already bound the norm and a box is all that is needed
        self.speed_rows = (speed_polytope(dim, cfg.speed_constraint) if track == "ee"
                           else speed_polytope(n_joints, "box"))
        self.terminal_weight = arm_terminal_weight(cfg, self.track_dim)
        self._rows = DistanceRows(cfg, self.horizon, self.pairs, n_joints, dim)
        self._adopt_problem()
        self.steps = 0
        self.fallbacks = 0
        self.resolves = 0
        self.solve_times_ms: list[float] = []
        self.iteration_log: list[int] = []
        self.last_error: str | None = None
        self.last_rows: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        #: control steps that followed a free-space plan without solving (``free_replan_every``)
        self.plan_steps = 0
        #: whether the last distance query found an obstacle (the floor aside) within influence distance
        self.obstacle_near = False
        self.reset()

    # -- construction ------------------------------------------------------------------------
    def _problem_key(self) -> tuple:
        """Everything the problem and its OSQP settings are built from (the config, sizes, rate limits)."""
        settings = tuple((f.name, getattr(self.config, f.name)) for f in fields(self.config) if f.name != "solver_options")
        return (settings, tuple(sorted(self.config.solver_options.items())), self.n, self.dim, self.track, self.pairs,
                self.rate_limits.tobytes(), self.speed_rows.tobytes(), self.terminal_weight)

    def _adopt_problem(self) -> None:
        """Build the DPP problem and its fast path, or share those of an identical controller built before.

        Canonicalising for OSQP costs 0.2-0.3 s per controller; a training run
        builds one per env copy and option kind, an evaluation one per episode
        batch, all alike. The cache holds the CVXPY problem (its variables and
        parameters are only keys into theta) and the canonical maps; every
        controller gets its own OSQP workspace (:meth:`ParametricOSQP.clone`),
        so it solves exactly as a newly built one would.
        """
        key = self._problem_key()
        shared = _PROBLEMS.get(key)
        if shared is None:
            cfg = self.config
            problem = self._build_problem()
            if not (problem.is_dpp() and problem.is_dpp("dcp", quad_form_dpp="qp")):
                raise RuntimeError("the arm MPC problem is not DPP; every solve would re-canonicalise it")
            fast = ParametricOSQP(problem, **osqp_settings(cfg.solver_options))
            handles = {name: getattr(self, name) for name in _PROBLEM_HANDLES}
            if len(_PROBLEMS) >= _PROBLEM_CACHE_SIZE:
                _PROBLEMS.pop(next(iter(_PROBLEMS)))
            _PROBLEMS[key] = shared = (problem, handles, fast)
            self.problem, self.fast = problem, fast.clone()
        else:
            problem, handles, fast = shared
            for name, value in handles.items():
                setattr(self, name, value)
            self.problem, self.fast = problem, fast.clone()

    def _build_problem(self) -> cp.Problem:
        cfg, n, dim, h, m = self.config, self.n, self.track_dim, self.horizon, self.pairs
        # the rates are one flat variable, step by step, so that the effort and smoothness form
        # applies to it directly (a quad_form of an expression costs CVXPY an auxiliary copy)
        self.rate_variable = cp.Variable(h * n, name="joint_rates")
        self.rates = cp.reshape(self.rate_variable, (h, n), order="C")
        self.offsets = cp.Variable((h, n), name="joint_offsets")
        # stored pre-multiplied by its penalty so that its cost coefficient is 1 like the rest's
        # (a 1e3 entry in q would loosen OSQP's relative tolerance, which scales with ||q||)
        self.weighted_slack = cp.Variable(m, name="weighted_slack")
        self.jacobian = cp.Parameter((dim, n), name="ee_jacobian")
        self.reference_offset = cp.Parameter(dim, name="reference_offset")
        self.previous_rates = cp.Parameter(n, name="previous_rates")
        self.room_low = cp.Parameter(n, name="joint_room_low")
        self.room_high = cp.Parameter(n, name="joint_room_high")
        self.speed_map = cp.Parameter((len(self.speed_rows), n), name="speed_rows_times_jacobian")
        self.gradients = cp.Parameter((h, m * n), name="distance_gradients")
        self.rhs = cp.Parameter((h, m), name="distance_rhs")

        dt = cfg.dt
        limit = np.tile(self.rate_limits, (h, 1))
        group_sum = np.kron(np.eye(m), np.ones((n, 1)))
        # n^T J_c dq_k for all pairs at once: parameter * variable elementwise keeps DPP
        distance_change = cp.multiply(self.gradients, cp.hstack([self.offsets] * m)) @ group_sum
        # Every row is written in metres (or radians) of motion within one step: OSQP's relative
        # tolerance scales with the largest row value, so a row in rad/s (up to 4) or a slack
        # weighted by its penalty (up to 1e3 x metres) would loosen the distance rows' accuracy.
        step_rates = dt * self.rates
        # the EE speed limit on the step that is executed (the plan beyond it is bounded by the joint
        # rates): on every step the saturated speed rows made OSQP take 5-10x the iterations
        step_speed = step_rates[0] @ self.speed_map.T
        constraints = [
            self.offsets[0] == step_rates[0],
            step_rates <= dt * limit,
            step_rates >= -dt * limit,
            self.offsets >= cp.vstack([cp.reshape(self.room_low, (1, n), order="C")] * h),
            self.offsets <= cp.vstack([cp.reshape(self.room_high, (1, n), order="C")] * h),
            step_speed <= dt * cfg.speed_limit,
            step_speed >= -dt * cfg.speed_limit,
            # one slack per pair for the whole horizon: its largest violation is what the L1 penalty prices
            distance_change + np.ones((h, 1)) @ cp.reshape(self.weighted_slack, (1, m), order="C")
            / cfg.slack_penalty >= self.rhs,
            self.weighted_slack / cfg.slack_penalty >= 0,
        ]
        if h > 1:
            constraints.append(self.offsets[1:] == self.offsets[:-1] + step_rates[1:])
        objective = arm_mpc_objective(self.rate_variable, self.offsets, self.weighted_slack, self.jacobian,
                                      self.reference_offset, self.previous_rates, self.terminal_weight, cfg)
        return cp.Problem(cp.Minimize(objective), constraints)

    def planned_rates(self) -> np.ndarray:
        """qdot_0..qdot_{H-1} of the last fast-path solution, (H, n_joints)."""
        return self.fast.value(self.rate_variable).reshape(self.horizon, self.n)

    def reset(self) -> None:
        """Start of an episode: a fresh OSQP workspace, no previous input; counters are kept. So an episode
        runs the same whichever episodes came before it (OSQP adapts its step size as it solves)."""
        self.fast.fresh()
        self.reseed(np.zeros(self.n))

    def reseed(self, joint_velocities) -> None:
        """(Re-)enter from the current state: cold start, the measured joint rates as the previous input."""
        rates = np.asarray(joint_velocities, dtype=float).reshape(-1)
        self._applied = np.where(np.isfinite(rates), np.clip(rates, -self.rate_limits, self.rate_limits), 0.0)
        self._rows.forget_slots()
        self._free_plan = None
        self.fast.reset_warm_start()

    @property
    def median_solve_ms(self) -> float:
        return float(np.median(self.solve_times_ms)) if self.solve_times_ms else float("nan")

    # -- one control step --------------------------------------------------------------------
    def distance_rows(self, obstacles: ObstacleState, link_distances: Callable[..., LinkDistances]):
        """Constraint rows for every horizon step: gradients (H, m, n), rhs (H, m), obstacle ids (m,).

        The same ``pairs`` pairs hold the slots at every step (those nearest
        somewhere along the horizon, in the world's row order), so that a
        slot's slack covers one pair (:class:`~arl.shared.control.link_constraints.DistanceRows`).
        """
        rows = self._rows(obstacles, link_distances)
        self.obstacle_near = self._rows.obstacle_near
        return rows

    def rate_room(self, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The joint rates (rad/s) that keep every joint within its limits over one step, within the rate
        limits: ``(low, high)``, what :func:`~arl.shared.world.contract.limit_joint_rates` lets through."""
        return joint_rate_room(joints, self.joint_low, self.joint_high, self.rate_limits, self.config.dt)

    def _known_joints(self, joints) -> bool:
        joints = np.asarray(joints, dtype=float)
        return joints.shape == (self.n,) and bool(np.all(np.isfinite(joints)))

    def _fallback(self, status: str, start: float, joints, ee, jacobian, obstacles, link_distances) -> ArmMPCResult:
        distances = None
        if obstacles is not None:
            try:
                distances = link_distances(obstacles)
            except Exception:  # noqa: BLE001 - the fallback must not fail: without distances it only stops
                distances = None
        rates = braking_joint_rates(distances, obstacles, self.config.obstacle_margin, self.rate_limits,
                                    room=self.rate_room(joints) if self._known_joints(joints) else None)
        self._applied = rates.copy()
        self._free_plan = None
        self.fast.reset_warm_start()
        self.fallbacks += 1
        ee_velocity = jacobian @ rates if np.all(np.isfinite(jacobian)) else np.zeros(self.track_dim)
        if not np.all(np.isfinite(ee_velocity)):
            ee_velocity = np.zeros(self.track_dim)
        steps = self.config.dt * np.arange(self.horizon + 1)[:, None]
        predicted_joints = joints[None] + steps * rates[None]
        predicted = ee[None] + steps * ee_velocity[None]
        return self._finish(ArmMPCResult(rates, ee_velocity, status, 0.0, True, 0, 0.0, predicted,
                                         predicted_joints), start)

    def _finish(self, result: ArmMPCResult, start: float) -> ArmMPCResult:
        result.solve_ms = 1e3 * (time.perf_counter() - start)
        self.steps += 1
        self.solve_times_ms.append(result.solve_ms)
        return result

    def _speed_scale(self, rates: np.ndarray, jacobian: np.ndarray) -> np.ndarray:
        """Per row of ``rates`` (k, n): the factor <= 1 that keeps the tracked point within the speed limit."""
        speed = np.abs(rates @ (self.speed_rows @ jacobian).T).max(axis=1) / self.config.speed_limit
        return 1.0 / np.maximum(speed, 1.0)

    def _free_space_plan(self, rates_plan, joints, jacobian, target, obstacles: ObstacleState) -> dict:
        """The plan the next free steps may follow: its rates within the rate limits and, on every step (the
        QP bounds the EE speed on the executed step only), within the speed limit at J; its joints."""
        rates = np.clip(rates_plan, -self.rate_limits, self.rate_limits)
        rates = rates * self._speed_scale(rates, jacobian)[:, None]
        planned = joints[None] + self.config.dt * np.vstack([np.zeros((1, self.n)), np.cumsum(rates, axis=0)])
        return {"age": 0, "target": np.array(target, dtype=float, copy=True), "rates": rates, "joints": planned,
                "velocities": obstacles.velocities.copy()}

    @property
    def _follow_clearance(self) -> float:
        cfg = self.config
        return cfg.influence_distance if cfg.follow_clearance is None else cfg.follow_clearance

    def _follow_free_plan(self, joints, ee, jacobian, target, clearance, obstacles) -> ArmMPCResult | None:
        """The next joint rates of the last plan left to follow, or None if this step must be solved.

        Followed while every condition of ``free_replan_every`` holds: fewer steps
        since the solve than ``free_replan_every`` (and the horizon), the same
        target, the measured clearance beyond ``follow_clearance``, the obstacles
        moving as predicted (the velocities the plan assumed) and every joint
        within ``FREE_PLAN_TOLERANCE`` of where the plan put it.
        """
        plan = self._free_plan
        if plan is None:
            return None
        cfg = self.config
        age = plan["age"] + 1
        if (age >= min(cfg.free_replan_every, self.horizon) or clearance is None
                or not clearance > self._follow_clearance or target is None
                or not np.array_equal(target, plan["target"])
                or obstacles is None or not np.array_equal(obstacles.velocities, plan["velocities"])
                or not np.all(np.abs(joints - plan["joints"][age]) <= FREE_PLAN_TOLERANCE)):
            self._free_plan = None
            return None
        plan["age"] = age
        rates = plan["rates"][age] * self._speed_scale(plan["rates"][age][None], jacobian)[0]
        self._applied = rates.copy()
        self.plan_steps += 1
        ahead = np.zeros((self.horizon + 1, self.n))
        ahead[1:self.horizon + 1 - age] = self.config.dt * np.cumsum(plan["rates"][age:], axis=0)
        ahead[self.horizon + 1 - age:] = ahead[self.horizon - age]
        return ArmMPCResult(rates, jacobian @ rates, "followed_plan", 0.0, False, 0, 0.0,
                            ee[None] + ahead @ jacobian.T, joints[None] + ahead)

    def solve(self, joints, ee_position, ee_jacobian, reference, obstacles: ObstacleState | None,
              link_distances: Callable[..., LinkDistances], clearance: float | None = None,
              target=None) -> ArmMPCResult:
        """Plan the joint rates over the horizon from the measured joints and return the first.

        joints (n,) rad; ee_position, reference (dim,) m; ee_jacobian (dim, n);
        obstacles: the current obstacle state (positions, velocities, radii), or None;
        link_distances(obstacles) -> LinkDistances at the current joints.
        With ``free_replan_every`` > 1, ``clearance`` (the world's measured arm-obstacle
        distance now) and ``target`` (what the reference is heading for: the reference
        itself, or a joint target the reference is a carrot toward) let a free-space
        plan be followed without solving (status "followed_plan", ``plan_steps``);
        without them every call solves.
        Shape errors raise ValueError; a failed solve or non-finite input never
        raises: the result carries the braking fallback and fallback=True.
        """
        start = time.perf_counter()
        fast = self.fast
        joints, ee, reference, jacobian = self._checked_inputs(joints, ee_position, reference, ee_jacobian)
        if self._free_plan is not None:
            followed = self._follow_free_plan(joints, ee, jacobian, target, clearance, obstacles)
            if followed is not None:
                return followed
        if obstacles is None:
            obstacles = ObstacleState(np.zeros((0, self.dim)), np.zeros((0, self.dim)), np.zeros(0))
        # one sum per array: NaN or inf anywhere makes it non-finite
        obstacles_finite = bool(np.isfinite(obstacles.positions.sum() + obstacles.velocities.sum()
                                            + obstacles.radii.sum()))
        known = obstacles if obstacles_finite else None
        try:
            if not (obstacles_finite and np.isfinite(joints.sum() + ee.sum() + reference.sum() + jacobian.sum())):
                return self._fallback("invalid_input", start, joints, ee, jacobian, known, link_distances)
            gradients, rhs, owner = self.distance_rows(obstacles, link_distances)
            if not np.isfinite(gradients.sum() + rhs.sum()):
                return self._fallback("invalid_input", start, joints, ee, jacobian, obstacles, link_distances)
            self._put_parameters(joints, ee, reference, jacobian, gradients, rhs)
            self.last_rows = (gradients, rhs, owner)  # this step's rows (buffers reused by the next)
            status = fast.solve()
            self.iteration_log.append(fast.iterations)
        except Exception as error:  # noqa: BLE001 - a safety layer: any failure -> brake
            self.last_error = f"{type(error).__name__}: {error}"
            return self._fallback("solver_error", start, joints, ee, jacobian, known, link_distances)
        handed = status == "primal infeasible" and self.config.solver_options["on_infeasible"] == "clarabel"
        if handed:   # the same data to an interior-point solver, which has no such false verdicts
            status = fast.solve_with("CLARABEL")
            fast.reset_warm_start()
        resolved = handed and status == "solved"
        self.resolves += resolved
        if status != "solved":
            self.last_error = f"OSQP status {status}"
            return self._fallback(status, start, joints, ee, jacobian, obstacles, link_distances)

        rates_plan = self.planned_rates()
        offsets = fast.value(self.offsets)
        rates = np.clip(rates_plan[0], -self.rate_limits, self.rate_limits)
        if not np.all(np.isfinite(rates)):
            self.last_error = "non-finite solution"
            return self._fallback("invalid_solution", start, joints, ee, jacobian, obstacles, link_distances)
        self._applied = rates.copy()
        sigma = np.maximum(fast.value(self.weighted_slack), 0.0) / self.config.slack_penalty
        if self._plan_may_be_followed(target, clearance, sigma):
            # the next steps may follow this plan (rates clipped as the first one is)
            self._free_plan = self._free_space_plan(rates_plan, joints, jacobian, target, obstacles)
        plan = np.zeros((self.horizon + 1, self.n))
        plan[1:] = offsets
        result = ArmMPCResult(
            joint_rates=rates, ee_velocity=jacobian @ rates, status=status, solve_ms=0.0, fallback=False,
            active_obstacles=_active_obstacles(gradients, rhs, owner, offsets, sigma), slack=float(sigma.sum()),
            predicted=ee[None] + plan @ jacobian.T, predicted_joints=joints[None] + plan,
            qp_ms=fast.update_ms + fast.solve_ms, resolved=resolved,
        )
        return self._finish(result, start)

    def _checked_inputs(self, joints, ee_position, reference, ee_jacobian):
        """The measurements as float arrays of the shapes the problem was built for (ValueError if not)."""
        n, dim = self.n, self.track_dim
        joints = np.asarray(joints, dtype=float).reshape(-1)
        ee = np.asarray(ee_position, dtype=float).reshape(-1)
        reference = np.asarray(reference, dtype=float).reshape(-1)
        jacobian = np.asarray(ee_jacobian, dtype=float)
        if joints.shape != (n,) or ee.shape != (dim,) or reference.shape != (dim,) or jacobian.shape != (dim, n):
            raise ValueError(f"joints must have shape ({n},), ee_position and reference ({dim},), ee_jacobian "
                             f"({dim}, {n}); got {joints.shape}, {ee.shape}, {reference.shape}, {jacobian.shape}")
        return joints, ee, reference, jacobian

    def _put_parameters(self, joints, ee, reference, jacobian, gradients, rhs) -> None:
        """Step 1 and 3 of the pseudocode: this step's parameters into OSQP's data, in place."""
        put = self.fast.put
        put(self.jacobian, jacobian)
        put(self.reference_offset, reference - ee)
        put(self.previous_rates, self._applied)
        put(self.room_low, np.minimum(self.joint_low - joints, 0.0))
        put(self.room_high, np.maximum(self.joint_high - joints, 0.0))
        put(self.speed_map, self.speed_rows @ jacobian)
        put(self.gradients, gradients.reshape(self.horizon, -1))
        put(self.rhs, rhs)

    def _plan_may_be_followed(self, target, clearance: float | None, sigma: np.ndarray) -> bool:
        """Whether the next ``free_replan_every - 1`` steps may follow this solve's plan: free space, no slack."""
        cfg = self.config
        return (cfg.free_replan_every > 1 and target is not None and clearance is not None
                and clearance > self._follow_clearance and float(sigma.sum()) <= 1e-9
                and (cfg.follow_clearance is not None or not self.obstacle_near))


def _active_obstacles(gradients, rhs, owner, offsets, sigma) -> int:
    """Obstacles (the floor counts as one) with a constraint tight somewhere along the planned horizon."""
    gap = (gradients * offsets[:, None, :]).sum(axis=2) + sigma[None] - rhs
    tight = ((gap <= ACTIVE_TOLERANCE).any(axis=0)) & (owner > -2)
    return len(set(owner[tight].tolist()))
