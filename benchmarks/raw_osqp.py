"""The point-model MPC QP written directly for the ``osqp`` API: the floor ``bench_mpc`` measures against.

The same QP as :class:`~arl.shared.control.mpc.MPCController` builds through
CVXPY, assembled by hand with ``scipy.sparse`` and set up once; every re-solve
updates q, l, u and the obstacle-normal entries of A in place. Its time is
what OSQP itself costs, without the modelling layer.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp
from arl.shared.control.config import osqp_settings
from arl.shared.control.mpc import (
    PointMPCConfig,
    braking_command,
    clip_speed,
    linearised_obstacle_halfspaces,
    point_model,
    predict_obstacles,
    riccati_terminal_weight,
    speed_polytope,
)


class RawOSQPReference:
    """The MPC QP of shared/mpc.py written directly for the osqp API (benchmark reference).

    Decision vector z = [x_0..x_H (n each), a_0..a_{H-1} (dim each), w (H*m)],
    w the penalty-weighted obstacle slack (sigma = w / slack_penalty), as in
    MPCController. OSQP minimises 1/2 z^T P z + q^T z s.t. l <= A z <= u; the
    factor 2 of each squared term goes into P. Per step only q (reference,
    previous input), l/u (initial state, obstacle right-hand sides) and the
    obstacle-normal entries of A change; the solver is set up once.
    """

    def __init__(self, config: PointMPCConfig, dim: int, workspace_low, workspace_high):
        self.config = cfg = config
        self.dim = dim
        h, m = cfg.horizon, cfg.max_obstacles
        self.double = cfg.point_dynamics == "double_integrator"
        ad, bd = point_model(cfg.point_dynamics, dim, cfg.dt)
        n = ad.shape[0]
        q_lqr = np.zeros((n, n))
        q_lqr[:dim, :dim] = cfg.q_track * np.eye(dim)
        terminal = cfg.terminal_scale * riccati_terminal_weight(
            ad, bd, q_lqr, cfg.r_effort * np.eye(dim)
        )
        self.n, self.h, self.m = n, h, m
        nx, nu, nw = (h + 1) * n, h * dim, h * m
        self.ix, self.iu, self.iw = 0, nx, nx + nu
        nz = nx + nu + nw

        # Cost (eq. 7). Tracking on p_0..p_{H-1}, Riccati weight on x_H.
        is_position = np.r_[np.ones(dim), np.zeros(n - dim)]  # position entries of a state
        track = np.r_[np.full(h, 2.0 * cfg.q_track), 0.0]
        p_state = sp.kron(sp.diags(track), sp.diags(is_position))
        p_state = p_state + sp.block_diag([sp.csc_matrix((h * n, h * n)), 2.0 * terminal])
        # Smoothness ||D a - [a_prev, 0, ...]||^2 with D the first-difference matrix.
        diff = sp.eye(h) - sp.eye(h, k=-1)
        p_input = 2.0 * cfg.r_effort * sp.eye(nu)
        p_input = p_input + 2.0 * cfg.r_smooth * sp.kron(diff.T @ diff, sp.eye(dim))
        self.P = sp.block_diag([p_state, p_input, sp.csc_matrix((nw, nw))], format="csc")
        self.terminal = terminal
        self.q = np.zeros(nz)
        self.q[self.iw:] = 1.0

        rows, lows, highs = [], [], []

        def add(low, high, x=None, u=None, w=None):
            """Append a block row of A: blocks under the x, u, w columns, zeros elsewhere."""
            blocks = [b for b in (x, u, w) if b is not None]
            count = blocks[0].shape[0]
            zero = sp.csc_matrix
            rows.append(sp.hstack([
                x if x is not None else zero((count, nx)),
                u if u is not None else zero((count, nu)),
                w if w is not None else zero((count, nw)),
            ], format="csc"))
            lows.append(np.broadcast_to(low, count).astype(float))
            highs.append(np.broadcast_to(high, count).astype(float))

        def later_states(block):
            """block applied to x_1..x_H (never to the fixed x_0)."""
            return sp.kron(sp.eye(h, h + 1, k=1), block)

        # Initial state (l = u = x0, set per step) and dynamics x_{k+1} = Ad x_k + Bd a_k.
        add(0.0, 0.0, x=sp.eye(n, nx))
        add(0.0, 0.0, x=later_states(sp.eye(n)) - sp.kron(sp.eye(h, h + 1), ad),
            u=-sp.kron(sp.eye(h), bd))
        # Speed polytope on v_1..v_H (double integrator) or a_0..a_{H-1} (single).
        speed_rows = speed_polytope(dim, cfg.speed_constraint)
        limit = cfg.speed_limit
        if self.double:
            pick_v = np.hstack([np.zeros((dim, dim)), np.eye(dim)])
            add(-limit, limit, x=later_states(sp.csc_matrix(speed_rows @ pick_v)))
        else:
            add(-limit, limit, u=sp.kron(sp.eye(h), speed_rows))
        # Acceleration limits (single integrator: change of the velocity input).
        self.row_accel = sum(r.shape[0] for r in rows)
        if self.double:
            add(-cfg.accel_limit, cfg.accel_limit, u=sp.eye(nu))
        else:
            dv = cfg.accel_limit * cfg.dt
            add(-dv, dv, u=sp.kron(diff, sp.eye(dim)))
        # Workspace box on p_1..p_H.
        pick_p = sp.csc_matrix(np.diag(is_position)[:dim])
        if workspace_low is not None:
            add(np.tile(workspace_low, h), np.tile(workspace_high, h), x=later_states(pick_p))
        # Obstacles: n_jk . p_k + w_jk / penalty >= b_jk in row (k, j). The normals start
        # at 1 so the sparsity pattern holds every entry that will ever be written.
        self.row_obstacles = sum(r.shape[0] for r in rows)
        normal_pattern = sp.csc_matrix(np.ones((m, 1)) @ is_position[None])
        add(-np.inf, np.inf, x=later_states(normal_pattern),
            w=sp.eye(nw) / cfg.slack_penalty)
        add(0.0, np.inf, w=sp.eye(nw))

        self.A = sp.vstack(rows, format="csc")
        self.A.sort_indices()
        self.l, self.u = np.concatenate(lows), np.concatenate(highs)
        # Positions in A.data of the normal entries, ordered (k, j, axis).
        self.normal_index = np.empty((h, m, dim), dtype=np.int64)
        for k in range(h):
            for j in range(m):
                row = self.row_obstacles + k * m + j
                for axis in range(dim):
                    col = self.ix + (k + 1) * n + axis
                    start, stop = self.A.indptr[col], self.A.indptr[col + 1]
                    hit = np.flatnonzero(self.A.indices[start:stop] == row)
                    self.normal_index[k, j, axis] = start + hit[0]
        self.normal_index_flat = self.normal_index.reshape(-1).astype(np.int32)

        self.solver = osqp.OSQP()
        self.solver.setup(
            _csc32(sp.triu(self.P, format="csc")), self.q, _csc32(self.A), self.l, self.u,
            verbose=False, **osqp_settings(cfg.solver_options),
        )
        self.plan = None
        self.applied_input = np.zeros(dim)
        self.fallbacks = 0

    def solve(self, position, velocity, reference, obstacles):
        """MPCController.solve for array obstacles; returns (command, predicted, ok)."""
        cfg, dim, h, m, n = self.config, self.dim, self.h, self.m, self.n
        centres, obstacle_velocities, radii = obstacles
        x0 = np.concatenate([position, velocity]) if self.double else position
        state_ref = np.zeros(n)
        state_ref[:dim] = reference

        q = self.q.copy()
        track = -2.0 * cfg.q_track * reference
        for k in range(h):
            q[self.ix + k * n: self.ix + k * n + dim] = track
        q[self.ix + h * n: self.ix + (h + 1) * n] = -2.0 * self.terminal @ state_ref
        q[self.iu: self.iu + dim] += -2.0 * cfg.r_smooth * self.applied_input

        lower, upper = self.l.copy(), self.u.copy()
        lower[:n] = upper[:n] = x0
        if not self.double:
            dv = cfg.accel_limit * cfg.dt
            lower[self.row_accel: self.row_accel + dim] = self.applied_input - dv
            upper[self.row_accel: self.row_accel + dim] = self.applied_input + dv
        normals = np.zeros((h, m, dim))
        rhs = np.full((h, m), -1.0)
        k_obs = len(radii)
        plan = (np.repeat(position[None], h, axis=0) if self.plan is None
                else np.vstack([self.plan[2:], self.plan[-1:]]))
        predicted = predict_obstacles(centres, obstacle_velocities, h, cfg.dt)
        normals[:, :k_obs], rhs[:, :k_obs] = linearised_obstacle_halfspaces(
            plan, position, predicted, radii, cfg.obstacle_margin, reference
        )
        lower[self.row_obstacles: self.row_obstacles + h * m] = rhs.reshape(-1)

        self.solver.update(
            q=q, l=lower, u=upper, Ax=normals.reshape(-1), Ax_idx=self.normal_index_flat
        )
        result = self.solver.solve(raise_error=False)
        if result.info.status != "solved":
            self.fallbacks += 1
            self.plan = None
            command = braking_command(velocity, cfg)
            return command, np.repeat(position[None], h + 1, axis=0), False
        z = result.x
        states = z[: (h + 1) * n].reshape(h + 1, n)
        inputs = z[self.iu: self.iu + h * dim].reshape(h, dim)
        self.applied_input = inputs[0].copy()
        self.plan = states[:, :dim].copy()
        first_velocity = states[1, dim:] if self.double else inputs[0]
        return clip_speed(first_velocity.copy(), cfg.speed_limit), self.plan.copy(), True


def _csc32(matrix):
    """CSC with int32 indices, which is what osqp's OSQPInt expects."""
    matrix = sp.csc_matrix(matrix)
    return sp.csc_matrix(
        (matrix.data, matrix.indices.astype(np.int32), matrix.indptr.astype(np.int32)),
        shape=matrix.shape,
    )
