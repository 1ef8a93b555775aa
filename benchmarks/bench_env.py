"""Control steps per second of the reaching env, beside the raw simulator cost inside it.

    arl bench env --stage 2d            # or: python -m benchmarks.bench_env --stage 2d

Scenario: 3 moving obstacles, the greedy controller, one core. The "raw" line
times only the simulator calls one control step makes (pymunk substeps), so
the difference is the toolkit's own overhead per step.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from shared.runs.registry import make_controller  # noqa: E402
from shared.task.env import ArmReachEnv  # noqa: E402
from shared.task.scenario import ObstacleSpec, Scenario  # noqa: E402
from shared.world.stages import get_stage  # noqa: E402


def bench_scenario(stage: str) -> Scenario:
    """Three obstacles that keep moving (they bounce) and a goal the greedy arm keeps chasing."""
    spec = get_stage(stage)
    dim = spec.dim
    if dim == 2:
        obstacles = (ObstacleSpec((0.9, 0.9), 0.08, (0.2, -0.15)),
                     ObstacleSpec((-0.9, 0.6), 0.07, (0.15, 0.2)),
                     ObstacleSpec((0.5, -0.9), 0.09, (-0.2, 0.1)))
        goal = (0.2, -0.7)
    else:
        obstacles = (ObstacleSpec((0.7, 0.5, 0.9), 0.08, (0.1, -0.15, 0.05)),
                     ObstacleSpec((-0.2, 0.6, 0.4), 0.07, (0.15, 0.1, -0.1)),
                     ObstacleSpec((0.6, -0.6, 0.3), 0.09, (-0.1, 0.1, 0.1)))
        goal = (0.5, 0.2, 0.5)
    return Scenario("bench-01", stage, goal, obstacles=obstacles, max_steps=10**9)


def time_env_steps(env: ArmReachEnv, steps: int) -> float:
    """Seconds per control step of env.step driven by greedy, goal moved to keep the arm busy."""
    scenario = bench_scenario(env.stage.name)
    controller = make_controller("greedy", env.dim)
    obs, info = env.reset(seed=0, options={"scenario": scenario})
    controller.reset(env)
    env.config.terminate_on_collision = False
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for i in range(steps):
        obs, _, terminated, truncated, info = env.step(controller.act(obs, info))
        if i % 40 == 0 or terminated:  # a new goal keeps the arm moving instead of resting
            env.goal = np.asarray(env.scenario.goal) + rng.uniform(-0.3, 0.3, env.dim)
    return (time.perf_counter() - t0) / steps


def time_raw_2d(env: ArmReachEnv, steps: int) -> float:
    """Seconds per control step spent in pymunk ``space.step`` alone (same substeps)."""
    world = env.world
    world.reset(env.scenario)
    for motor, rate in zip(world.motors, (0.5, -0.4, 0.3)):
        motor.rate = rate
    dt, n = world._dt, world.config.substeps
    t0 = time.perf_counter()
    for _ in range(steps):
        for _ in range(n):
            world.space.step(dt)
    return (time.perf_counter() - t0) / steps


def time_raw_3d(env: ArmReachEnv, steps: int) -> float:
    """Seconds per control step spent in PyBullet calls alone, replaying what the env's steps made.

    The greedy drive of :func:`time_env_steps` is recorded (joint-rate targets,
    sphere positions, clearance search distances) and replayed as bare
    PyBullet calls: motor targets, sphere moves, the 12 substeps, the state
    reads (joint states, EE link state, Jacobian) and the distance queries
    (closest points to each sphere, floor contacts).
    """
    import pybullet as pb

    world = env.world
    controller = make_controller("greedy", env.dim)
    obs, info = env.reset(seed=0, options={"scenario": bench_scenario(env.stage.name)})
    controller.reset(env)
    env.config.terminate_on_collision = False
    rng = np.random.default_rng(0)
    record = []
    for i in range(steps):
        obs, _, terminated, _, info = env.step(controller.act(obs, info))
        record.append((world.last_joint_rates.tolist(), world.field.positions.tolist(), world.last_search))
        if i % 40 == 0 or terminated:
            env.goal = np.asarray(env.scenario.goal) + rng.uniform(-0.3, 0.3, env.dim)
    world.reset(env.scenario)
    c, arm, joints = world.client, world.arm, list(range(world.n_joints))
    forces, zeros, orn = [world.config.motor_force] * len(joints), [0.0] * len(joints), (0.0, 0.0, 0.0, 1.0)
    t0 = time.perf_counter()
    for rates, positions, search in record:
        pb.setJointMotorControlArray(arm, joints, pb.VELOCITY_CONTROL, targetVelocities=rates, forces=forces,
                                     physicsClientId=c)
        for body, p in zip(world.obstacle_bodies, positions):
            pb.resetBasePositionAndOrientation(body, p, orn, physicsClientId=c)
        for _ in range(world.substeps):
            pb.stepSimulation(physicsClientId=c)
        q = [s[0] for s in pb.getJointStates(arm, joints, physicsClientId=c)]
        pb.getLinkState(arm, joints[-1], computeForwardKinematics=True, physicsClientId=c)
        pb.calculateJacobian(arm, joints[-1], world.jacobian_point, q, zeros, zeros, physicsClientId=c)
        world._measure_clearance(search)
        pb.getContactPoints(arm, world.plane, physicsClientId=c)
    return (time.perf_counter() - t0) / steps


RAW_TIMERS = {"2d": time_raw_2d, "3d": time_raw_3d}


def run(stage: str = "2d", steps: int = 4000, repeats: int = 5) -> dict:
    env = ArmReachEnv(stage=stage)
    env.reset(seed=0, options={"scenario": bench_scenario(stage)})
    raw_timer = RAW_TIMERS.get(stage)
    env_times, raw_times = [], []
    for _ in range(repeats):  # interleaved so machine noise hits both alike
        env_times.append(time_env_steps(env, steps))
        if raw_timer:
            raw_times.append(raw_timer(env, steps))
    env.close()
    out = {"stage": stage, "steps": steps, "repeats": repeats,
           "env_steps_per_s": 1.0 / statistics.median(env_times),
           "env_us_per_step": 1e6 * statistics.median(env_times)}
    if raw_times:
        out["raw_sim_us_per_step"] = 1e6 * statistics.median(raw_times)
        out["raw_sim_steps_per_s"] = 1.0 / statistics.median(raw_times)
        out["overhead_us_per_step"] = out["env_us_per_step"] - out["raw_sim_us_per_step"]
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stage", default="2d")
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    out = run(args.stage, args.steps, args.repeats)
    print(f"stage {out['stage']}: {out['env_steps_per_s']:,.0f} control steps/s "
          f"({out['env_us_per_step']:.1f} us/step, median of {args.repeats} x {args.steps})")
    if "raw_sim_us_per_step" in out:
        print(f"  raw simulator calls: {out['raw_sim_us_per_step']:.1f} us/step "
              f"({out['raw_sim_steps_per_s']:,.0f}/s); toolkit overhead {out['overhead_us_per_step']:.1f} us/step")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return out


if __name__ == "__main__":
    main()
