"""Benchmark of the MPC re-solve (shared/mpc.py): CVXPY+OSQP vs CVXPY+Clarabel vs raw OSQP.

What is timed
-------------
A closed loop of ``--steps`` control steps (default 200) in which the EE point
chases a sequence of random goals while 3 obstacles move at constant velocity
and bounce off the workspace walls. Three controllers solve the same
situations:

* ``cvxpy_osqp``     MPCController, DPP problem built once, OSQP warm-started;
                     it drives the loop, and every situation it saw is recorded
* ``cvxpy_clarabel`` MPCController with solver="CLARABEL", replayed on the record
* ``raw_osqp``       RawOSQPReference, replayed: the same QP written by hand with
                     scipy.sparse and the ``osqp`` API, set up once and updated
                     in place (q, l, u and the obstacle-normal entries of A)

Each controller keeps its own warm start and linearisation plan; replaying
(instead of interleaving the three in one loop) keeps their caches and garbage
from disturbing each other's timings. Times are wall-clock
``time.perf_counter`` around the whole ``solve`` call (linearisation +
parameter update + solve + unpacking), so the CVXPY/raw ratio is the price of
the modelling layer. The first solve (cvxpy compile, OSQP setup) is left out.
The command differences against ``cvxpy_osqp`` check that it is the same QP.

Bar: CVXPY+OSQP median <= 3 ms at H = 10 with 3 obstacles, dim 2 and 3, one core.

Usage: ``python -m benchmarks.bench_mpc --steps 200 --repeats 1 --json out.json``
(the CLI runs it as ``arl bench mpc``).
"""

from __future__ import annotations

import os

# One thread for any BLAS/OpenMP pool (only effective if numpy is not imported yet);
# main() also pins the process to one core.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse
import gc
import json
import platform
import time
from dataclasses import asdict, replace

import numpy as np
import osqp
import scipy.sparse as sp

from shared.control.mpc import (
    MPCConfig,
    MPCController,
    braking_command,
    clip_speed,
    linearised_obstacle_halfspaces,
    point_model,
    predict_obstacles,
    riccati_terminal_weight,
    speed_polytope,
)

BAR_MS = 3.0
CONTROLLERS = ("cvxpy_osqp", "cvxpy_clarabel", "raw_osqp")


class RawOSQPReference:
    """The MPC QP of shared/mpc.py written directly for the osqp API (benchmark reference).

    Decision vector z = [x_0..x_H (n each), a_0..a_{H-1} (dim each), w (H*m)],
    w the penalty-weighted obstacle slack (sigma = w / slack_penalty), as in
    MPCController. OSQP minimises 1/2 z^T P z + q^T z s.t. l <= A z <= u; the
    factor 2 of each squared term goes into P. Per step only q (reference,
    previous input), l/u (initial state, obstacle right-hand sides) and the
    obstacle-normal entries of A change; the solver is set up once.
    """

    def __init__(self, config: MPCConfig, dim: int, workspace_low, workspace_high):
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
            verbose=False, eps_abs=cfg.eps_abs, eps_rel=cfg.eps_rel, max_iter=cfg.max_iter,
            polishing=cfg.polishing, warm_starting=cfg.warm_start,
            check_dualgap=cfg.check_dualgap, adaptive_rho_interval=cfg.adaptive_rho_interval,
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


def _scenario(dim: int, rng: np.random.Generator):
    """Start, first goal and 3 obstacles (centres, velocities, radii) in the [-0.8, 0.8] box."""
    start = rng.uniform(-0.5, 0.5, dim)
    goal = rng.uniform(-0.6, 0.6, dim)
    centres = rng.uniform(-0.6, 0.6, (3, dim))
    # Keep the start clear of the obstacles so the loop begins feasible.
    while np.min(np.linalg.norm(centres - start, axis=1)) < 0.25:
        centres = rng.uniform(-0.6, 0.6, (3, dim))
    directions = rng.normal(size=(3, dim))
    velocities = 0.15 * directions / np.linalg.norm(directions, axis=1, keepdims=True)
    radii = rng.uniform(0.06, 0.1, 3)
    return start, goal, centres, velocities, radii


def _drive(controller, dim: int, steps: int, rng: np.random.Generator, dt: float):
    """Closed loop driven by ``controller``; returns the inputs it saw, its commands and times."""
    p, goal, centres, obstacle_velocities, radii = _scenario(dim, rng)
    v = np.zeros(dim)
    inputs, commands, times, fallbacks, clearance = [], [], [], 0, np.inf
    for step in range(steps + 1):  # step 0 compiles the problem and is not timed
        obstacles = (centres, obstacle_velocities, radii)
        start = time.perf_counter()
        result = controller.solve(p, v, goal, obstacles)
        elapsed = 1e3 * (time.perf_counter() - start)
        inputs.append((p, v, goal, obstacles))
        commands.append(result.command)
        if step > 0:
            times.append(elapsed)
            fallbacks += result.fallback
        v = result.command
        p = p + v * dt
        centres = centres + obstacle_velocities * dt
        bounce = (np.abs(centres) > 0.8) & (centres * obstacle_velocities > 0)
        obstacle_velocities = np.where(bounce, -obstacle_velocities, obstacle_velocities)
        clearance = min(clearance, float(np.min(np.linalg.norm(centres - p, axis=1) - radii)))
        if np.linalg.norm(p - goal) < 0.02:  # a new goal keeps the loop busy
            goal = rng.uniform(-0.6, 0.6, dim)
    return inputs, commands, times, fallbacks, clearance


def _replay(controller, inputs):
    """Feed recorded situations to ``controller``; returns its commands, times and fallbacks."""
    commands, times, fallbacks = [], [], 0
    for step, (p, v, goal, obstacles) in enumerate(inputs):
        start = time.perf_counter()
        if isinstance(controller, RawOSQPReference):
            command, _, ok = controller.solve(p, v, goal, obstacles)
        else:
            result = controller.solve(p, v, goal, obstacles)
            command, ok = result.command, not result.fallback
        elapsed = 1e3 * (time.perf_counter() - start)
        commands.append(command)
        if step > 0:
            times.append(elapsed)
            fallbacks += not ok
    return commands, times, fallbacks


def run_case(dim: int, horizon: int, steps: int = 200, repeats: int = 1, seed: int = 0) -> dict:
    """Time the three controllers on the same closed-loop situations; return stats in ms."""
    base = MPCConfig(horizon=horizon)
    low, high = -np.ones(dim), np.ones(dim)
    times = {name: [] for name in CONTROLLERS}
    fallbacks = dict.fromkeys(CONTROLLERS, 0)
    diffs = {"raw_osqp": [], "cvxpy_clarabel": []}
    clearance = np.inf
    for rep in range(repeats):
        gc.collect()
        driver = MPCController(base, dim, low, high)
        rng = np.random.default_rng(seed + rep)
        inputs, driven, t, fb, c = _drive(driver, dim, steps, rng, base.dt)
        times["cvxpy_osqp"] += t
        fallbacks["cvxpy_osqp"] += fb
        clearance = min(clearance, c)
        replayed = {
            "cvxpy_clarabel": MPCController(replace(base, solver="CLARABEL"), dim, low, high),
            "raw_osqp": RawOSQPReference(base, dim, low, high),
        }
        for name, controller in replayed.items():
            gc.collect()
            commands, t, fb = _replay(controller, inputs)
            times[name] += t
            fallbacks[name] += fb
            diffs[name] += [float(np.linalg.norm(a - b)) for a, b in zip(commands[1:], driven[1:])]

    stats = {
        name: {
            "median_ms": float(np.median(t)),
            "p95_ms": float(np.percentile(t, 95)),
            "fallbacks": int(fallbacks[name]),
            "solves": len(t),
        }
        for name, t in times.items()
    }
    return {
        "dim": dim,
        "horizon": horizon,
        "obstacles": 3,
        "steps": steps,
        "repeats": repeats,
        **stats,
        "ratio_cvxpy_over_raw": stats["cvxpy_osqp"]["median_ms"] / stats["raw_osqp"]["median_ms"],
        "command_diff_raw_vs_cvxpy": {
            "median": float(np.median(diffs["raw_osqp"])), "max": float(np.max(diffs["raw_osqp"]))
        },
        "command_diff_clarabel_vs_osqp": {
            "median": float(np.median(diffs["cvxpy_clarabel"])),
            "max": float(np.max(diffs["cvxpy_clarabel"])),
        },
        "min_clearance_m": clearance,
        "meets_bar": horizon != 10 or stats["cvxpy_osqp"]["median_ms"] <= BAR_MS,
    }


def run_benchmark(
    steps: int = 200, repeats: int = 1, dims=(2, 3), horizons=(10, 20), seed: int = 0
) -> dict:
    """All (dim, horizon) cases; returns a JSON-ready dict (no printing)."""
    import clarabel
    import cvxpy

    cases = [run_case(d, h, steps, repeats, seed) for d in dims for h in horizons]
    return {
        "benchmark": "mpc",
        "bar_ms": BAR_MS,
        "config": asdict(MPCConfig()),
        "versions": {
            "python": platform.python_version(),
            "cvxpy": cvxpy.__version__,
            "osqp": osqp.__version__,
            "clarabel": getattr(clarabel, "__version__", "?"),
            "numpy": np.__version__,
        },
        "cpu_affinity": (
            sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
        ),
        "cases": cases,
    }


def format_table(results: dict) -> str:
    """Markdown table of the cases in ``run_benchmark`` output."""
    lines = [
        (
            "| dim | H | CVXPY+OSQP warm med / p95 ms | CVXPY+Clarabel med / p95 ms "
            "| raw OSQP med / p95 ms | CVXPY/raw | fallbacks osqp/clar/raw "
            "| max |d cmd| raw, clar (m/s) |"
        ),
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in results["cases"]:
        cells = [str(c["dim"]), str(c["horizon"])]
        for name in CONTROLLERS:
            cells.append(f"{c[name]['median_ms']:.2f} / {c[name]['p95_ms']:.2f}")
        if c["horizon"] == 10:
            cells[2] += " ok" if c["meets_bar"] else " OVER BAR"
        cells.append(f"{c['ratio_cvxpy_over_raw']:.1f}x")
        cells.append("/".join(str(c[name]["fallbacks"]) for name in CONTROLLERS))
        raw, clarabel = c["command_diff_raw_vs_cvxpy"], c["command_diff_clarabel_vs_osqp"]
        cells.append(f"{raw['max']:.3f}, {clarabel['max']:.3f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> dict:
    """Command-line entry (``arl bench mpc``): run, print the table, optionally save JSON."""
    parser = argparse.ArgumentParser(prog="arl bench mpc", description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=200, help="timed closed-loop steps per repeat")
    parser.add_argument("--repeats", type=int, default=1, help="closed loops with different seeds")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    parser.add_argument("--horizons", type=int, nargs="+", default=[10, 20])
    parser.add_argument("--json", metavar="OUT", help="also write the results to this JSON file")
    parser.add_argument("--all-cores", action="store_true",
                        help="do not pin the process to one core")
    args = parser.parse_args(argv)

    pinned = None
    if not args.all_cores and hasattr(os, "sched_setaffinity"):
        pinned = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {min(pinned)})
    try:
        results = run_benchmark(
            args.steps, args.repeats, tuple(args.dims), tuple(args.horizons), args.seed
        )
    finally:
        if pinned is not None:
            os.sched_setaffinity(0, pinned)

    print(format_table(results))
    print(f"bar: CVXPY+OSQP median <= {BAR_MS} ms at H=10 with 3 obstacles; "
          f"{'met' if all(c['meets_bar'] for c in results['cases']) else 'NOT met'}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return results


if __name__ == "__main__":
    main()
