"""Benchmark of the MPC re-solve, both models, both stages: against the raw OSQP floor on the same QP.

Whole-arm model (``shared/control/arm_mpc.py``, the default)
------------------------------------------------------------
The real world of each stage (pymunk 2D, PyBullet 3D) is driven by
``EnvMPC`` (the ``mpc`` baseline's controller) toward a sequence of random
goals among 3 moving obstacles. Per control step, interleaved on the same QP:

* ``arm_step``   the whole ``ArmMPC.solve``: distance queries against the
                 predicted obstacles, parameters -> OSQP data, OSQP, unpacking
* ``arm_qp``     of that, the fast path alone: theta -> data mat-vec, OSQP update and solve
* ``raw_osqp``   the floor: a second persistent OSQP solver set up on the same
                 data, timed on ``update`` + ``solve`` only (data precomputed)
* ``cvxpy``      ``problem.solve(solver=OSQP, warm_start=True)`` on the same
                 parameter values: what CVXPY's own re-solve path costs

Ratio = ``arm_step`` / ``raw_osqp`` (medians). Bars (H = 10, 3 moving obstacles,
one core): 2D median <= 1 ms, 3D median <= 2 ms, each <= 3x the floor.

Point model (``shared/control/mpc.py``)
---------------------------------------
A closed loop of ``--steps`` control steps (default 200) in which the EE point
chases a sequence of random goals while 3 obstacles move at constant velocity
and bounce off the workspace walls. Three controllers solve the same
situations:

* ``cvxpy_osqp``     MPCController, DPP problem built once, OSQP warm-started;
                     it drives the loop, and every situation it saw is recorded
* ``cvxpy_clarabel`` MPCController with solver="CLARABEL", replayed on the record
* ``raw_osqp``       RawOSQPReference (:mod:`arl.bench.raw_osqp`), replayed: the same QP written by hand with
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

Scene suites (``--suites``)
---------------------------
Success and collision rates of the MPC alone (arm and point model), greedy
and hold per scene kind of the committed held-out suites
(``suites/heldout_<stage>.json``, what results are reported on; ``--draw``
draws ``kind_suite`` scenes instead): a static blocker on the straight line,
obstacles crossing the path, three moving obstacles, an obstacle on a
collision course with the resting arm, and the wall and open
kinds; ``--roles`` runs the hybrid's two MPC roles under a fixed option
sequence instead.

Usage: ``python -m arl.bench.bench_mpc --steps 200 --json out.json`` (the
CLI runs it as ``arl bench mpc``); ``--suites [--per-kind 10]`` for the
scene suites.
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
import platform
import time
from dataclasses import asdict, replace

import numpy as np
import osqp
from arl.bench import at_least_one, write_json
from arl.bench.raw_osqp import RawOSQPReference
from arl.shared.control.mpc import MPCController, PointMPCConfig
from arl.shared.resources import suites_dir

BAR_MS = 3.0
CONTROLLERS = ("cvxpy_osqp", "cvxpy_clarabel", "raw_osqp")
ARM_BARS_MS = {2: 1.0, 3: 2.0}
ARM_BAR_RATIO = 3.0
ARM_TIMERS = ("arm_step", "arm_qp", "raw_osqp", "cvxpy")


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
    base = PointMPCConfig(horizon=horizon)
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


# -- whole-arm model ----------------------------------------------------------------------------
def _three_moving(stage: str, rng: np.random.Generator):
    """A scenario of ``stage`` with 3 obstacles moving at 0.15 m/s around the arm, clear of it at the start."""
    from arl.shared.task.scenario import ObstacleSpec, Scenario
    from arl.shared.world.geometry import points_to_polyline_distance
    from arl.shared.world.stages import get_stage

    spec = get_stage(stage)
    q0 = np.asarray(spec.default_start_joints)
    arm = np.asarray(spec.link_points(q0))
    low, high = np.asarray(spec.workspace_low), np.asarray(spec.workspace_high)
    obstacles = []
    while len(obstacles) < 3:
        centre = arm[-1] + rng.uniform(-0.5, 0.5, spec.dim)
        radius = float(rng.uniform(0.06, 0.1))
        if (np.any(centre < low + radius) or np.any(centre > high - radius)
                or points_to_polyline_distance(centre[None], arm)[0] < radius + 0.2
                or any(np.linalg.norm(centre - np.asarray(o.position)) < radius + o.radius + 0.05
                       for o in obstacles)):
            continue
        heading = rng.normal(size=spec.dim)
        obstacles.append(ObstacleSpec(tuple(centre), radius, tuple(0.15 * heading / np.linalg.norm(heading))))
    return Scenario("bench-three-moving", stage, tuple(arm[-1]), start_joints=tuple(q0),
                    obstacles=tuple(obstacles), max_steps=10_000)


def _random_goal(stage: str, rng: np.random.Generator) -> np.ndarray:
    from arl.shared.task.suites import sample_scenario

    return np.asarray(sample_scenario(stage, 0, rng).goal)


def run_arm_case(stage: str, horizon: int, steps: int = 200, seed: int = 0, **overrides) -> dict:
    """Time the arm MPC against the raw OSQP floor and CVXPY's own re-solve on the same QPs.

    ``overrides`` are ArmMPCConfig fields (e.g. ``link_pairs=6``)."""
    import cvxpy as cp
    from arl.shared.control.config import ArmMPCConfig as Config
    from arl.shared.control.hybrid import EnvMPC
    from arl.shared.task.env import ArmReachEnv

    rng = np.random.default_rng(seed)
    env = ArmReachEnv(stage)
    env.reset(options={"scenario": _three_moving(stage, rng)})
    # one episode for the whole timing (the env refuses a step after the end): collisions are counted,
    # and arriving moves the goal on instead of ending it
    env.config.terminate_on_collision, env.config.delta_goal = False, 1e-9
    env_mpc = EnvMPC(Config(horizon=horizon, **overrides))
    goal = _random_goal(stage, rng)
    env_mpc.command(env, goal)  # compiles the problem (not timed)
    mpc = env_mpc.mpc
    fast = mpc.fast
    floor = osqp.OSQP()
    data = fast.data()
    floor.setup(data["P"], data["q"], data["A"], data["l"], data["u"], **fast.settings)
    cvxpy_settings = {k: v for k, v in fast.settings.items() if k != "verbose"}
    times = {name: [] for name in ARM_TIMERS}
    iterations, fallbacks, collisions, differences = [], 0, 0, []
    for _ in range(steps):
        start = time.perf_counter()
        action = env_mpc.command(env, goal)
        times["arm_step"].append(1e3 * (time.perf_counter() - start))
        result = env_mpc.last
        times["arm_qp"].append(result.qp_ms)
        iterations.append(fast.iterations)
        fallbacks += int(result.fallback)
        # the floor: the same data handed to a persistent raw OSQP solver
        px, ax, q, lower, upper = fast._data()
        raw = floor._solver
        start = time.perf_counter()
        raw.update_data_vec(q=q, l=lower, u=upper)
        raw.update_data_mat(P_x=None, P_i=None, A_x=ax, A_i=None)
        raw.solve()
        times["raw_osqp"].append(1e3 * (time.perf_counter() - start))
        # CVXPY's own path on the same parameter values
        fast.sync()
        start = time.perf_counter()
        mpc.problem.solve(solver=cp.OSQP, warm_start=True, **cvxpy_settings)
        times["cvxpy"].append(1e3 * (time.perf_counter() - start))
        if mpc.rates.value is not None and not result.fallback:
            differences.append(float(np.abs(mpc.rates.value[0] - result.joint_rates).max()))
        _, _, terminated, _, info = env.step(action)
        collisions += int(info["collision"])
        if np.linalg.norm(env.world.ee_position - goal) < 0.05 or terminated:
            goal = _random_goal(stage, rng)
    env.close()
    stats = {name: {"median_ms": float(np.median(t)), "p95_ms": float(np.percentile(t, 95))}
             for name, t in times.items()}
    dim = 2 if stage == "2d" else 3
    ratio = stats["arm_step"]["median_ms"] / stats["raw_osqp"]["median_ms"]
    return {
        "model": "arm", "stage": stage, "dim": dim, "horizon": horizon, "obstacles": 3, "steps": steps,
        **stats, "ratio_step_over_raw": ratio,
        "ratio_qp_over_raw": stats["arm_qp"]["median_ms"] / stats["raw_osqp"]["median_ms"],
        "ratio_cvxpy_over_raw": stats["cvxpy"]["median_ms"] / stats["raw_osqp"]["median_ms"],
        "osqp_iterations_median": float(np.median(iterations)),
        "osqp_iterations_p95": float(np.percentile(iterations, 95)),
        "qp_size": {"variables": fast.n_var, "constraints": fast.n_con, "nnz_A": int(fast.a_pattern.nnz)},
        "fallbacks": fallbacks, "collision_steps": collisions,
        "max_rate_diff_vs_cvxpy": float(np.max(differences)) if differences else None,
        "meets_bar": horizon != 10 or (stats["arm_step"]["median_ms"] <= ARM_BARS_MS[dim]
                                       and ratio <= ARM_BAR_RATIO),
    }


def format_arm_table(cases: list[dict]) -> str:
    """Markdown table of ``run_arm_case`` results."""
    lines = ["| stage | H | MPC step med / p95 ms | fast path (data+OSQP) | raw OSQP floor | CVXPY solve "
             "| step / floor | CVXPY / floor | OSQP iters med / p95 | fallbacks |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for c in cases:
        cells = [c["stage"], str(c["horizon"])]
        for name in ARM_TIMERS:
            cells.append(f"{c[name]['median_ms']:.2f} / {c[name]['p95_ms']:.2f}")
        if c["horizon"] == 10:
            cells[2] += " ok" if c["meets_bar"] else " OVER BAR"
        cells += [f"{c['ratio_step_over_raw']:.1f}x", f"{c['ratio_cvxpy_over_raw']:.1f}x",
                  f"{c['osqp_iterations_median']:.0f} / {c['osqp_iterations_p95']:.0f}", str(c["fallbacks"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# -- scene suites -------------------------------------------------------------------------------
SUITE_KINDS = ("blocker", "crossing", "three-moving", "collision-course", "wall", "open")


def _kind_scenes(stage: str, kind: str, per_kind: int, seed: int, source: str):
    """The scenes of one kind: from the committed held-out suite (``source="heldout"``) or drawn anew."""

    from arl.shared.task.scenario import load_suite_for_stage
    from arl.shared.task.suites import kind_suite

    if source == "heldout":
        path = suites_dir() / f"heldout_{stage}.json"
        return [s for s in load_suite_for_stage(path, stage) if s.group == kind][:per_kind]
    return kind_suite(stage, [kind], per_kind=per_kind, seed=seed)


def run_suites(stages=("2d", "3d"), per_kind: int = 10, seed: int = 0,
               controllers=("mpc", "mpc-point", "greedy", "hold"), source: str = "heldout") -> dict:
    """Success and collision rates per scene kind of the MPC alone (both models), greedy and hold.

    ``source="heldout"`` (default): the committed ``suites/heldout_<stage>.json``
    (what results are reported on, suites/README.md); ``"draw"``: ``kind_suite(seed)``.
    """
    from arl.shared.control.config import point_mpc_config
    from arl.shared.runs.evaluation import evaluate
    from arl.shared.runs.registry import make_controller

    rows = []
    for stage in stages:
        dim = 2 if stage == "2d" else 3
        for kind in SUITE_KINDS:
            suite = _kind_scenes(stage, kind, per_kind, seed, source)
            for name in controllers:
                controller = (make_controller("mpc", dim, config=point_mpc_config()) if name == "mpc-point"
                              else make_controller(name, dim))
                summary = evaluate(controller, suite, stage=stage)["summary"]
                rows.append({"stage": stage, "kind": kind, "controller": name, "episodes": summary["episodes"],
                             "success_rate": summary["success_rate"], "collision_rate": summary["collision_rate"],
                             "episode_length": summary["episode_length"],
                             "mpc_solve_ms_median": summary.get("mpc_solve_ms_median"),
                             "mpc_fallbacks": summary.get("mpc_fallbacks")})
    return {"benchmark": "mpc-suites", "source": source, "per_kind": per_kind, "seed": seed, "rows": rows}


def run_roles(stages=("2d", "3d"), per_kind: int = 10, seed: int = 0, source: str = "heldout") -> dict:
    """The hybrid's MPC roles ("filter", "switch") under one fixed option sequence on the same scenes.

    The high level is a stand-in for a learned policy: Move to Waypoint toward
    the goal with a 5-step duration, every decision (what an untrained agent
    that has learned only to head for the goal does).
    """
    from arl.shared.control.config import HybridConfig
    from arl.shared.control.hybrid import HybridLowLevel
    from arl.shared.control.options import OptionsConfig, OptionsWrapper
    from arl.shared.task.env import ArmReachEnv

    rows = []
    for stage in stages:
        dim = 2 if stage == "2d" else 3
        decision = np.zeros(dim + 2, dtype=np.float32)
        decision[-1] = 5
        for role in ("filter", "switch"):
            for kind in SUITE_KINDS:
                low = HybridLowLevel(HybridConfig(mpc_role=role))
                env = OptionsWrapper(ArmReachEnv(stage), OptionsConfig(low_level=low))
                outcomes = []
                for scenario in _kind_scenes(stage, kind, per_kind, seed, source):
                    env.reset(seed=scenario.seed, options={"scenario": scenario})
                    collided = success = False
                    while True:
                        _, _, terminated, truncated, info = env.step(decision)
                        collided |= info["collision"]
                        success |= info["is_success"]
                        if terminated or truncated:
                            break
                    outcomes.append((success, collided, info["primitive_steps"]))
                env.close()
                rows.append({"stage": stage, "role": role, "kind": kind, "episodes": len(outcomes),
                             "success_rate": float(np.mean([s for s, _, _ in outcomes])),
                             "collision_rate": float(np.mean([c for _, c, _ in outcomes])),
                             "episode_length": float(np.mean([t for _, _, t in outcomes])),
                             "mpc_fallbacks": low.diagnostics()["mpc_fallbacks"]})
    return {"benchmark": "mpc-roles", "source": source, "per_kind": per_kind, "seed": seed, "rows": rows}


def format_rows(rows: list[dict], key: str) -> str:
    lines = [f"| stage | kind | {key} | success | collisions | length | MPC ms | fallbacks |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ms = r.get("mpc_solve_ms_median")
        lines.append(f"| {r['stage']} | {r['kind']} | {r[key]} | {100 * r['success_rate']:.0f} % "
                     f"| {100 * r['collision_rate']:.0f} % | {r.get('episode_length', float('nan')):.0f} "
                     f"| {'-' if ms is None else f'{ms:.2f}'} | {r.get('mpc_fallbacks') or 0} |")
    return "\n".join(lines)


def run_benchmark(
    steps: int = 200, repeats: int = 1, dims=(2, 3), horizons=(10, 20), seed: int = 0
) -> dict:
    """All (dim, horizon) cases; returns a JSON-ready dict (no printing)."""
    import clarabel
    import cvxpy

    cases = [run_case(d, h, steps, repeats, seed) for d in dims for h in horizons]
    arm_cases = [run_arm_case("2d" if d == 2 else "3d", h, steps, seed) for d in dims for h in horizons]
    return {
        "arm_cases": arm_cases,
        "benchmark": "mpc",
        "bar_ms": BAR_MS,
        "config": asdict(PointMPCConfig()),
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
    parser.add_argument("--steps", type=at_least_one, default=200, help="timed closed-loop steps per repeat")
    parser.add_argument("--repeats", type=at_least_one, default=1, help="closed loops with different seeds")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    parser.add_argument("--horizons", type=int, nargs="+", default=[10, 20])
    parser.add_argument("--json", metavar="OUT", help="also write the results to this JSON file")
    parser.add_argument("--all-cores", action="store_true",
                        help="do not pin the process to one core")
    parser.add_argument("--suites", action="store_true",
                        help="instead: success/collision rates on the scene suites (MPC alone vs greedy/hold)")
    parser.add_argument("--roles", action="store_true", help="with --suites: the hybrid's filter vs switch")
    parser.add_argument("--per-kind", type=int, default=10, help="scenes per kind for --suites")
    parser.add_argument("--draw", action="store_true",
                        help="with --suites: draw kind_suite(--seed) scenes instead of the held-out suites")
    args = parser.parse_args(argv)
    stages = tuple("2d" if d == 2 else "3d" for d in args.dims)
    if args.suites:
        source = "draw" if args.draw else "heldout"
        results = run_roles(stages, args.per_kind, args.seed, source=source) if args.roles else \
            run_suites(stages, args.per_kind, args.seed, source=source)
        print(format_rows(results["rows"], "role" if args.roles else "controller"))
        if args.json:
            write_json(args.json, "mpc", results, argv)
        return results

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

    print("whole-arm model (default):")
    print(format_arm_table(results["arm_cases"]))
    print("bars (H=10, 3 moving obstacles): 2D median <= 1 ms, 3D <= 2 ms, each <= 3x the raw OSQP floor; "
          f"{'met' if all(c['meets_bar'] for c in results['arm_cases']) else 'NOT met'}")
    print("\npoint model:")
    print(format_table(results))
    print(f"bar: CVXPY+OSQP median <= {BAR_MS} ms at H=10 with 3 obstacles; "
          f"{'met' if all(c['meets_bar'] for c in results['cases']) else 'NOT met'}")
    if args.json:
        write_json(args.json, "mpc", results, argv)
    return results


if __name__ == "__main__":
    main()
