"""Receding-horizon MPC of the end effector (paper Sec. IV-D, eq. 7).

Background
----------
Near the goal and near obstacles the hybrid controller hands the end effector
(EE) to a model predictive controller. At every control step it plans inputs
over a short horizon H, applies only the first one, and re-plans at the next
step from the measured state ("receding horizon"). The module knows nothing
about the arm or the simulator: it controls a point in 2D or 3D, so both
stages use the same code. The arm turns the returned EE velocity command into
joint velocities itself.

Key equation (eq. 7)
--------------------
    min_{a_0..a_{H-1}}  sum_{t=0}^{H-1} c(s_t, a_t) + c_f(s_H)
    s.t.                s_{t+1} = f(s_t, a_t)

Point model f (built with python-control, see ``point_model``):
    "double_integrator"  s = [p, v] (2*dim), a = acceleration (dim)
    "single_integrator"  s = p (dim),        a = velocity (dim)
continuous-time ``control.ss`` sampled with a zero-order hold at ``dt``.

Stage cost c (``mpc_objective``):
    q_track ||p_t - p_ref||^2 + r_effort ||a_t||^2 + r_smooth ||a_t - a_{t-1}||^2
where p_ref is the goal or an option's waypoint and a_{-1} is the input applied
at the previous control step (so consecutive commands are smooth too).
Terminal cost c_f(s_H) = (s_H - s_ref)^T P (s_H - s_ref), with P the solution of
the discrete algebraic Riccati equation of the same model
(``riccati_terminal_weight``): the cost-to-go of the unconstrained LQR, which
stands in for the part of the trajectory beyond the horizon.

Constraints, all linear so the problem stays a QP that OSQP can solve:
    * dynamics and the measured initial state,
    * speed: |d_i^T v| <= speed_limit for the facets d_i of a polytope inscribed
      in the Euclidean ball (``speed_polytope``), so ||v||_2 <= speed_limit
      without a second-order cone; "box" uses the per-axis limit instead,
    * acceleration: per axis, |a|_inf <= accel_limit,
    * workspace: workspace_low <= p_t <= workspace_high (hard),
    * obstacles (at most ``max_obstacles``): each is predicted at constant
      velocity, o_k = o + k dt v_o, and the keep-out ball is linearised around the
      previous plan shifted by one step, pbar_k:
          n_k^T p_k + sigma_k >= n_k^T o_k + radius + margin,   sigma_k >= 0,
          n_k = (pbar_k - o_k) / ||pbar_k - o_k||,
      a half-space tangent to the inflated ball. The slack sigma carries an L1
      penalty, so the QP is never infeasible because of an obstacle; being an
      exact penalty, sigma stays zero whenever the hard half-spaces can be met
      (given a penalty above their multipliers, hence the large default).

Pseudocode of one control step (``MPCController.solve``)
--------------------------------------------------------
    1. predict each obstacle over the horizon; linearise it around the shifted
       previous plan -> normals n and right-hand sides b (unused slots: n = 0)
    2. write x0, p_ref, a_{-1}, n, b into cvxpy Parameters
    3. re-solve the QP built once at construction (DPP, OSQP warm-started)
    4. command = first planned velocity; on any failure brake instead

You should know
---------------
* The problem is built once with ``cp.Parameter`` and is DPP, so a re-solve
  only maps parameters to solver data; nothing is re-canonicalised. The first
  ``solve`` still compiles the problem (``arl bench mpc`` times the rest).
* The obstacle normals sit inside the constraint matrix, so OSQP refactorises
  its KKT system every step; warm starting still saves iterations.
* OSQP settings matter here: tolerance 1e-3 with polishing, no duality-gap
  test (new in osqp 1.0, it multiplied the iterations), and the slack scaled so
  its cost coefficient is 1 (a 1e3 entry in the linear cost makes OSQP's
  relative tolerance, which scales with it, accept poor solutions).
* Anything that fails (solver error, status other than "optimal", non-finite
  input) returns a braking command with ``fallback=True``; nothing raises
  except wrong shapes. The workspace box is hard: an EE already outside it
  makes the QP infeasible, and the controller brakes.
* A linearised half-space is only a local, convex inner approximation of the
  free space: with the obstacle dead ahead the plan can stop in front of it.
  ``tilt_head_on_normals`` tilts such normals sideways to break the symmetry.
* The paper gives no MPC numbers; the defaults below are ours.

References: paper Sec. IV-D; Rawlings, Mayne & Diehl, "Model Predictive
Control: Theory, Computation, and Design" (terminal cost, exact penalties);
Stellato et al., "OSQP: an operator splitting solver for quadratic programs".
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from arl.shared.control.config import SOLVERS, PointMPCConfig, osqp_settings
from arl.shared.control.mpc_model import point_model, riccati_terminal_weight, speed_polytope
from arl.shared.world.kinematics import clip_speed

# With a zero normal an unused obstacle row reads sigma >= rhs; any rhs <= 0
# satisfies it with sigma = 0, and a moderate value keeps the QP data well scaled.
_INACTIVE_RHS = -1.0
#: an obstacle constraint counts as active when within this many metres of tight
ACTIVE_TOLERANCE = 1.0e-3


@dataclass
class MPCResult:
    """Outcome of one MPC control step."""

    command: np.ndarray
    """EE velocity command (dim,) in m/s, norm <= speed_limit"""
    status: str
    """cvxpy status ("optimal", ...), "solver_error" or "invalid_input\""""
    solve_ms: float
    """wall time of the whole step (parameter update, solve, unpacking) in ms"""
    fallback: bool
    """True when the solve failed and ``command`` is the braking fallback"""
    active_obstacles: int
    """number of obstacles whose half-space is tight somewhere along the horizon"""
    slack: float
    """total obstacle slack in m (0 = all half-spaces met exactly)"""
    predicted: np.ndarray
    """planned EE positions (H+1, dim), row 0 the current position"""


def mpc_step_diagnostics(result: MPCResult) -> dict:
    """Flat per-step diagnostics for the logger (``info`` dict of the env step)."""
    return {
        "mpc_solve_ms": float(result.solve_ms),
        "mpc_status": result.status,
        "mpc_active_obstacles": int(result.active_obstacles),
        "mpc_slack": float(result.slack),
        "mpc_fallback": bool(result.fallback),
    }


def predict_obstacles(
    centres: np.ndarray, velocities: np.ndarray, horizon: int, dt: float
) -> np.ndarray:
    """Constant-velocity prediction o_k = o + k dt v_o for k = 1..H, shape (H, n, dim)."""
    steps = dt * np.arange(1, horizon + 1)[:, None, None]
    return centres[None] + steps * velocities[None]


def tilt_head_on_normals(
    normals: np.ndarray, centres: np.ndarray, reference: np.ndarray, min_sine: float = 0.2,
    side_hint: np.ndarray | None = None,
) -> np.ndarray:
    """Tilt half-space normals that face the reference head-on, to avoid a deadlock.

    When an obstacle sits on the line to the reference, n_k points straight
    back at the EE and the best plan stops in front of the half-space. If a
    normal's component orthogonal to u = unit(reference - o_k) has a sine below
    ``min_sine`` (and n_k points away from the reference), it is rotated to
    that sine on the side it already leans to (a fixed side if none), so the
    plan slides around the obstacle. normals and centres are (H, n, dim).

    ``side_hint`` (a point, e.g. the arm's base) picks the side instead: the
    plan passes the obstacle on the side facing that point. For an arm this
    keeps its links, which lie between base and end effector, off the obstacle.
    """
    to_ref = reference[None, None] - centres
    u = to_ref / np.maximum(np.linalg.norm(to_ref, axis=-1, keepdims=True), 1e-9)
    along = np.sum(normals * u, axis=-1, keepdims=True)
    lateral = normals - along * u
    sine = np.linalg.norm(lateral, axis=-1, keepdims=True)
    head_on = (sine < min_sine) & (along < 0.0)
    if not np.any(head_on):
        return normals
    # A fixed side for the exactly symmetric case: the axis least aligned with u.
    axis = np.eye(u.shape[-1])[np.argmin(np.abs(u), axis=-1)]
    fixed_side = axis - np.sum(axis * u, axis=-1, keepdims=True) * u
    side = np.where(sine > 1e-6, lateral, fixed_side)
    if side_hint is not None:
        to_hint = np.asarray(side_hint, dtype=float)[None, None] - centres
        hint_lateral = to_hint - np.sum(to_hint * u, axis=-1, keepdims=True) * u
        usable = np.linalg.norm(hint_lateral, axis=-1, keepdims=True) > 1e-6
        side = np.where(usable, hint_lateral, side)
    side /= np.maximum(np.linalg.norm(side, axis=-1, keepdims=True), 1e-12)
    cosine = np.sqrt(1.0 - min_sine**2)
    tilted = -cosine * u + min_sine * side
    return np.where(head_on, tilted, normals)


def linearised_obstacle_halfspaces(
    plan: np.ndarray,
    position: np.ndarray,
    predicted_centres: np.ndarray,
    radii: np.ndarray,
    margin: float,
    reference: np.ndarray | None = None,
    side_hint: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Half-spaces n_k^T p_k >= n_k^T o_k + radius + margin tangent to each inflated obstacle.

    plan (H, dim) is the linearisation point pbar_k (previous plan shifted by
    one step); predicted_centres (H, n, dim) from ``predict_obstacles``;
    radii (n,). n_k = unit(pbar_k - o_k); where pbar_k sits on the centre the
    direction from o_k to the current position is used instead. With a
    reference, head-on normals are tilted (``tilt_head_on_normals``).
    Returns normals (H, n, dim) and right-hand sides (H, n).
    """
    offset = plan[:, None, :] - predicted_centres
    distance = np.linalg.norm(offset, axis=-1, keepdims=True)
    backup = position[None, None, :] - predicted_centres
    offset = np.where(distance > 1e-9, offset, backup)
    distance = np.linalg.norm(offset, axis=-1, keepdims=True)
    first_axis = np.zeros_like(offset)
    first_axis[..., 0] = 1.0
    normals = np.where(distance > 1e-9, offset / np.maximum(distance, 1e-12), first_axis)
    if reference is not None:
        normals = tilt_head_on_normals(normals, predicted_centres, reference, side_hint=side_hint)
    rhs = np.sum(normals * predicted_centres, axis=-1) + radii[None, :] + margin
    return normals, rhs


def braking_command(velocity: np.ndarray, config: PointMPCConfig) -> np.ndarray:
    """Safe fallback: slow the velocity by at most accel_limit * dt, capped at the speed limit."""
    if not np.all(np.isfinite(velocity)):
        return np.zeros_like(velocity, dtype=float)
    speed = float(np.linalg.norm(velocity))
    if speed < 1e-12:
        return np.zeros_like(velocity, dtype=float)
    new_speed = min(max(speed - config.accel_limit * config.dt, 0.0), config.speed_limit)
    return velocity * (new_speed / speed)


def mpc_objective(
    states: cp.Expression,
    inputs: cp.Expression,
    slack: cp.Expression,
    state_ref: cp.Expression,
    previous_input: cp.Expression,
    terminal_weight: np.ndarray,
    dim: int,
    config: PointMPCConfig,
) -> cp.Expression:
    """Finite-horizon cost of eq. (7): sum_{t=0}^{H-1} c(s_t, a_t) + c_f(s_H).

    c(s_t, a_t) = q_track ||p_t - p_ref||^2 + r_effort ||a_t||^2
                  + r_smooth ||a_t - a_{t-1}||^2,  a_{-1} = previously applied input
    c_f(s_H)    = (s_H - s_ref)^T P (s_H - s_ref),  P = terminal_weight
    plus slack_penalty * sum(slack), the L1 (exact) penalty of the softened
    obstacle half-spaces.

    Shapes: states (H+1, n) with positions in the first dim columns,
    inputs (H, dim), slack (H, max_obstacles), state_ref (n,) = [p_ref, 0],
    previous_input (dim,), terminal_weight (n, n).
    """
    tracking = cp.sum_squares(states[:-1, :dim] - state_ref[:dim])
    effort = cp.sum_squares(inputs)
    smoothness = cp.sum_squares(inputs[1:] - inputs[:-1]) + cp.sum_squares(
        inputs[0] - previous_input
    )
    # (s-r)^T P (s-r) = ||F (s-r)||^2 with P = F^T F: cvxpy 1.9 rejects
    # quad_form(x - parameter, P) as non-DPP on its QP path, sum_squares is fine.
    eigenvalues, eigenvectors = np.linalg.eigh(terminal_weight)
    terminal_factor = (eigenvectors * np.sqrt(np.maximum(eigenvalues, 0.0))).T
    terminal = cp.sum_squares(terminal_factor @ (states[-1] - state_ref))
    return (
        config.q_track * tracking
        + config.r_effort * effort
        + config.r_smooth * smoothness
        + terminal
        + config.slack_penalty * cp.sum(slack)
    )


def _obstacle_arrays(obstacles, dim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Accept (positions (n, dim), velocities (n, dim), radii (n,)) or a sequence of (p, v, r)."""
    if obstacles is None or len(obstacles) == 0:
        empty = np.zeros((0, dim))
        return empty, empty.copy(), np.zeros(0)
    first = obstacles[0]
    if len(obstacles) == 3 and isinstance(first, np.ndarray) and first.ndim == 2:
        centres, velocities, radii = (np.asarray(a, dtype=float) for a in obstacles)
    else:
        centres = np.array([np.asarray(o[0], dtype=float) for o in obstacles])
        velocities = np.array([np.asarray(o[1], dtype=float) for o in obstacles])
        radii = np.array([float(np.asarray(o[2]).reshape(-1)[0]) for o in obstacles])
    radii = radii.reshape(-1)
    n = len(radii)
    if centres.shape != (n, dim) or velocities.shape != (n, dim):
        raise ValueError(
            f"obstacles need positions and velocities of shape (n, {dim}) and radii (n,); "
            f"got {centres.shape}, {velocities.shape}, {radii.shape}"
        )
    return centres, velocities, radii


class MPCController:
    """Receding-horizon MPC of the EE point (eq. 7), built once, re-solved every step.

    Usage::

        mpc = MPCController(PointMPCConfig(), dim=2, workspace_low=lo, workspace_high=hi)
        result = mpc.solve(ee_pos, ee_vel, goal, [(obs_pos, obs_vel, obs_radius), ...])
        ee_velocity_command = result.command

    Counters kept across ``reset``: ``steps``, ``fallbacks``, ``solve_times_ms``.
    """

    def __init__(
        self,
        config: PointMPCConfig | None = None,
        dim: int = 2,
        workspace_low: Sequence[float] | np.ndarray | None = None,
        workspace_high: Sequence[float] | np.ndarray | None = None,
    ):
        self.config = cfg = config if config is not None else PointMPCConfig()
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim}")
        if cfg.solver.upper() not in SOLVERS:
            raise ValueError(f"unknown solver {cfg.solver!r}; use one of {SOLVERS}")
        self.dim = dim
        if (workspace_low is None) != (workspace_high is None):
            raise ValueError("give both workspace_low and workspace_high, or neither")
        if workspace_low is not None:
            workspace_low = np.asarray(workspace_low, dtype=float)
            workspace_high = np.asarray(workspace_high, dtype=float)
            valid = workspace_low.shape == workspace_high.shape == (dim,)
            finite = np.all(np.isfinite(workspace_low)) and np.all(np.isfinite(workspace_high))
            if not (valid and finite and np.all(workspace_low < workspace_high)):
                raise ValueError(
                    f"workspace_low/high must be finite ({dim},) arrays with low < high; "
                    "pass None for no workspace box"
                )
        self.workspace_low, self.workspace_high = workspace_low, workspace_high

        self.ad, self.bd = point_model(cfg.point_dynamics, dim, cfg.dt)
        n = self.ad.shape[0]
        self._double = cfg.point_dynamics == "double_integrator"
        # LQR weights of the same stage cost: position tracking only, input effort.
        q = np.zeros((n, n))
        q[:dim, :dim] = cfg.q_track * np.eye(dim)
        r = cfg.r_effort * np.eye(dim)
        self.terminal_weight = cfg.terminal_scale * riccati_terminal_weight(self.ad, self.bd, q, r)
        self.speed_rows = speed_polytope(dim, cfg.speed_constraint)

        self.problem = self._build_problem(n)
        # QP solvers check DPP with quad_form_dpp="qp" (stricter on quad_form), so assert both.
        if not (self.problem.is_dpp() and self.problem.is_dpp("dcp", quad_form_dpp="qp")):
            raise RuntimeError("MPC problem is not DPP; every solve would re-canonicalise it")
        self._solver = cp.OSQP if cfg.solver.upper() == "OSQP" else cp.CLARABEL
        if self._solver == cp.OSQP:
            self._solver_opts = osqp_settings(cfg.solver_options)
        else:
            self._solver_opts = {}

        self.steps = 0
        self.fallbacks = 0
        self.solve_times_ms: list[float] = []
        self.last_error: str | None = None
        self.reset()

    def _build_problem(self, n: int) -> cp.Problem:
        cfg, dim, h, m = self.config, self.dim, self.config.horizon, self.config.max_obstacles
        self.x = cp.Variable((h + 1, n), name="state")
        self.u = cp.Variable((h, dim), name="input")
        # The slack is stored pre-multiplied by its penalty, so its cost coefficient is 1
        # like the other terms: with 1e3 in the linear cost, OSQP's relative tolerance
        # (which scales with ||q||) would accept poor solutions and polishing would fail.
        self.weighted_slack = cp.Variable((h, m), nonneg=True, name="weighted_obstacle_slack")
        self.sigma = self.weighted_slack / cfg.slack_penalty
        self.x0 = cp.Parameter(n, name="initial_state")
        self.state_ref = cp.Parameter(n, name="state_reference")
        self.u_prev = cp.Parameter(dim, name="previous_input")
        self.normals = cp.Parameter((h, m * dim), name="obstacle_normals")
        self.rhs = cp.Parameter((h, m), name="obstacle_rhs")

        positions = self.x[1:, :dim]
        velocities = self.x[1:, dim:] if self._double else self.u
        constraints = [
            self.x[0] == self.x0,
            self.x[1:] == self.x[:-1] @ self.ad.T + self.u @ self.bd.T,
            # Two one-sided rows instead of cp.abs: abs would add auxiliary variables.
            velocities @ self.speed_rows.T <= cfg.speed_limit,
            velocities @ self.speed_rows.T >= -cfg.speed_limit,
        ]
        if self.workspace_low is not None:  # hard: starting outside it is infeasible -> brake
            constraints += [positions >= self.workspace_low, positions <= self.workspace_high]
        if self._double:
            constraints += [self.u <= cfg.accel_limit, self.u >= -cfg.accel_limit]
        else:
            dv = cfg.accel_limit * cfg.dt
            first_change = cp.reshape(self.u[0] - self.u_prev, (1, dim), order="C")
            change = cp.vstack([first_change, self.u[1:] - self.u[:-1]])
            constraints += [change <= dv, change >= -dv]
        # n_jk^T p_k for all obstacles j at once: elementwise normal * position
        # (parameter times variable keeps DPP), then sum each obstacle's dim columns.
        group_sum = np.kron(np.eye(m), np.ones((dim, 1)))
        reach = cp.multiply(self.normals, cp.hstack([positions] * m)) @ group_sum
        constraints.append(reach + self.sigma >= self.rhs)

        objective = mpc_objective(
            self.x, self.u, self.sigma, self.state_ref, self.u_prev, self.terminal_weight, dim, cfg
        )
        return cp.Problem(cp.Minimize(objective), constraints)

    def reset(self) -> None:
        """Forget the previous plan, input and solver state (start of an episode); counters are kept."""
        self._plan: np.ndarray | None = None
        self._applied_input = np.zeros(self.dim)
        if hasattr(self, "problem"):
            self.problem._solver_cache = {}   # cvxpy's warm-started OSQP: the next solve starts anew

    @property
    def median_solve_ms(self) -> float:
        """Median wall time of all steps so far (nan before the first)."""
        return float(np.median(self.solve_times_ms)) if self.solve_times_ms else float("nan")

    def _linearisation_plan(self, position: np.ndarray) -> np.ndarray:
        """pbar_1..pbar_H: the previous plan shifted by one step (last point repeated)."""
        if self._plan is None:
            return np.repeat(position[None], self.config.horizon, axis=0)
        return np.vstack([self._plan[2:], self._plan[-1:]])

    def _set_obstacles(self, position, reference, centres, velocities, radii, side_hint=None) -> int:
        """Write the linearised obstacle half-spaces into the parameters; returns slots used."""
        cfg, dim, h, m = self.config, self.dim, self.config.horizon, self.config.max_obstacles
        if len(radii) > m:  # keep the nearest surfaces; farther ones matter less within H
            gap = np.linalg.norm(centres - position, axis=1) - radii
            keep = np.argsort(gap)[:m]
            centres, velocities, radii = centres[keep], velocities[keep], radii[keep]
        k = len(radii)
        normals = np.zeros((h, m, dim))
        rhs = np.full((h, m), _INACTIVE_RHS)
        if k:
            predicted = predict_obstacles(centres, velocities, h, cfg.dt)
            normals[:, :k], rhs[:, :k] = linearised_obstacle_halfspaces(
                self._linearisation_plan(position), position, predicted, radii,
                cfg.obstacle_margin, reference, side_hint,
            )
        self.normals.value = normals.reshape(h, m * dim)
        self.rhs.value = rhs
        self._normals_np, self._rhs_np = normals, rhs
        return k

    def _fallback(self, position, velocity, status, start) -> MPCResult:
        """Brake within the acceleration limit; the next solve starts from a fresh plan."""
        cfg = self.config
        command = braking_command(velocity, cfg)
        if not self._double:
            self._applied_input = command.copy()
        elif np.all(np.isfinite(velocity)):
            accel = (command - velocity) / cfg.dt
            self._applied_input = np.clip(accel, -cfg.accel_limit, cfg.accel_limit)
        else:
            self._applied_input = np.zeros(self.dim)
        self._plan = None
        self.fallbacks += 1
        ahead = cfg.dt * np.arange(cfg.horizon + 1)[:, None]
        predicted = position[None] + ahead * command[None]
        return self._finish(MPCResult(command, status, 0.0, True, 0, 0.0, predicted), start)

    def _finish(self, result: MPCResult, start: float) -> MPCResult:
        result.solve_ms = 1e3 * (time.perf_counter() - start)
        self.steps += 1
        self.solve_times_ms.append(result.solve_ms)
        return result

    def solve(self, position, velocity, reference, obstacles=(), side_hint=None) -> MPCResult:
        """Plan over the horizon from the measured EE state and return the first command.

        position, velocity, reference: (dim,) arrays in m and m/s.
        obstacles: sequence of (position (dim,), velocity (dim,), radius) triples, or a
        tuple of arrays (positions (n, dim), velocities (n, dim), radii (n,)); at most
        ``max_obstacles`` (the nearest) are used.
        side_hint: optional point (dim,); obstacles met head-on are passed on its side.
        Shape errors raise ValueError. A failed solve or non-finite input never
        raises: the result carries a braking command and fallback=True.
        """
        start = time.perf_counter()
        cfg, dim = self.config, self.dim
        position = np.asarray(position, dtype=float).reshape(-1)
        velocity = np.asarray(velocity, dtype=float).reshape(-1)
        reference = np.asarray(reference, dtype=float).reshape(-1)
        if not (position.shape == velocity.shape == reference.shape == (dim,)):
            raise ValueError(
                f"position, velocity and reference must have shape ({dim},); got "
                f"{position.shape}, {velocity.shape}, {reference.shape}"
            )
        centres, obstacle_velocities, radii = _obstacle_arrays(obstacles, dim)
        inputs_finite = all(
            np.all(np.isfinite(a))
            for a in (position, velocity, reference, centres, obstacle_velocities, radii)
        )
        if not inputs_finite:
            return self._fallback(position, velocity, "invalid_input", start)

        slots = self._set_obstacles(position, reference, centres, obstacle_velocities, radii, side_hint)
        x0 = np.concatenate([position, velocity]) if self._double else position
        state_ref = np.zeros_like(x0)
        state_ref[:dim] = reference
        self.x0.value = x0
        self.state_ref.value = state_ref
        self.u_prev.value = self._applied_input
        try:
            # The result reports the status; cvxpy's "may be inaccurate" warning would
            # repeat it on every failed step of a long rollout.
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                self.problem.solve(
                    solver=self._solver, warm_start=cfg.solver_options["warm_starting"], enforce_dpp=True,
                    canon_backend=cp.SCIPY_CANON_BACKEND,  # used once, by the compiling solve
                    **self._solver_opts,
                )
        except Exception as error:  # noqa: BLE001 - a safety layer: any solver failure -> brake
            self.last_error = f"{type(error).__name__}: {error}"
            return self._fallback(position, velocity, "solver_error", start)
        status = str(self.problem.status)
        if status != cp.OPTIMAL or self.x.value is None or self.u.value is None:
            self.last_error = f"solver status {status}"
            return self._fallback(position, velocity, status, start)

        states, inputs = self.x.value, self.u.value
        first_velocity = states[1, dim:] if self._double else inputs[0]
        command = clip_speed(np.array(first_velocity, dtype=float), cfg.speed_limit)
        if not np.all(np.isfinite(command)):
            self.last_error = "non-finite solution"
            return self._fallback(position, velocity, "invalid_solution", start)
        self._applied_input = inputs[0].copy()
        self._plan = states[:, :dim].copy()

        # Tight half-spaces: n_k^T p_k + sigma_k - b_k within active_tol of zero.
        sigma = np.maximum(self.weighted_slack.value[:, :slots], 0.0) / cfg.slack_penalty
        reach = np.einsum("kjd,kd->kj", self._normals_np[:, :slots], self._plan[1:])
        gap = reach + sigma - self._rhs_np[:, :slots]
        result = MPCResult(
            command=command,
            status=status,
            solve_ms=0.0,
            fallback=False,
            active_obstacles=int((gap <= ACTIVE_TOLERANCE).any(axis=0).sum()),
            slack=float(sigma.sum()),
            predicted=self._plan.copy(),
        )
        return self._finish(result, start)
