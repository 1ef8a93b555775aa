"""Control steps per second of the reaching env, both stages, against its bars; the raw simulator cost beside it.

    arl bench env                         # both stages: figures and bars in one run
    arl bench env --stage 2d --profile    # one stage, and the top entries of a profile of the env step
    python -m arl.bench.bench_env ...    # the same without the CLI

Scenario: 3 moving obstacles that bounce off the walls, the greedy controller
(its goal moved every 40 steps so the arm keeps moving), one core. Each figure
is the median of ``--repeats`` timings, interleaved with the raw simulator
timing so machine noise hits both alike, in wall-clock time and in this
process's CPU time. The bars (2D >= 12,000 control steps/s with 3
moving obstacles, aim 20,000; 3D >= 3,000, aim 4,000; one core) are judged
on the CPU figure, which is what one core spends on a step and stays put when
other processes share the machine; the load average is printed beside it.
The "raw" line times only the simulator calls a control step makes (pymunk
substeps; in 3D the recorded PyBullet calls replayed), so the difference is
the toolkit's own overhead per step.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import statistics
import time

from arl.bench import at_least_one, write_json

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from arl.shared.runs.registry import make_controller  # noqa: E402
from arl.shared.task.env import ArmReachEnv, EnvConfig  # noqa: E402
from arl.shared.task.scenario import ObstacleSpec, Scenario  # noqa: E402
from arl.shared.world.stages import get_stage  # noqa: E402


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


#: the bars and aims, control steps/s on one core
BARS = {"2d": (12_000, 20_000), "3d": (3_000, 4_000)}


def _endless(env: ArmReachEnv) -> None:
    """One episode for the whole timing: no collision or arrival ends it (the env refuses a step after the
    end), and the drive moves the goal on before the arm settles."""
    env.config.terminate_on_collision = False
    env.config.delta_goal = 1e-9


def time_env_steps(env: ArmReachEnv, steps: int) -> float:
    """Seconds per control step (wall clock) of env.step driven by greedy, goal moved to keep the arm busy."""
    return time_env_steps_cpu(env, steps)[0]


def time_env_steps_cpu(env: ArmReachEnv, steps: int) -> tuple[float, float]:
    """Wall-clock and CPU seconds per control step of :func:`time_env_steps`'s drive."""
    scenario = bench_scenario(env.stage.name)
    controller = make_controller("greedy", env.dim)
    obs, info = env.reset(seed=0, options={"scenario": scenario})
    controller.reset(env)
    _endless(env)
    rng = np.random.default_rng(0)
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(steps):
        obs, _, terminated, truncated, info = env.step(controller.act(obs, info))
        if i % 40 == 0 or terminated:  # a new goal keeps the arm moving instead of resting
            env.goal = np.asarray(env.scenario.goal) + rng.uniform(-0.3, 0.3, env.dim)
    return (time.perf_counter() - t0) / steps, (time.process_time() - c0) / steps


def profile_top(fn, top: int = 15) -> str:
    """The ``top`` entries of a cProfile of ``fn()`` by own time (the profiler's overhead inflates Python
    calls against C ones: read it for where the time goes, not for the totals)."""
    profiler = cProfile.Profile(time.process_time)
    profiler.runcall(fn)
    text = io.StringIO()
    stats = pstats.Stats(profiler, stream=text)
    stats.strip_dirs().sort_stats("tottime").print_stats(top)
    lines = text.getvalue().splitlines()
    start = next(i for i, line in enumerate(lines) if line.lstrip().startswith("ncalls"))
    return "\n".join(lines[start:start + top + 1])


def time_raw_2d(env: ArmReachEnv, steps: int) -> tuple[float, float]:
    """Wall-clock and CPU seconds per control step spent in pymunk ``space.step`` alone (same substeps)."""
    world = env.world
    world.reset(env.scenario)
    for motor, rate in zip(world.motors, (0.5, -0.4, 0.3)):
        motor.rate = rate
    dt, n = world._dt, world.config.substeps
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        for _ in range(n):
            world.space.step(dt)
    return (time.perf_counter() - t0) / steps, (time.process_time() - c0) / steps


def time_raw_3d(env: ArmReachEnv, steps: int) -> tuple[float, float]:
    """Wall-clock and CPU seconds per control step spent in PyBullet calls alone, replaying what the env's
    steps made.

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
    _endless(env)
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
    t0, c0 = time.perf_counter(), time.process_time()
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
    return (time.perf_counter() - t0) / steps, (time.process_time() - c0) / steps


RAW_TIMERS = {"2d": time_raw_2d, "3d": time_raw_3d}


def run(stage: str = "2d", steps: int = 4000, repeats: int = 5, extended_obs: bool = False) -> dict:
    """The env's control steps/s (median wall and CPU), the raw simulator's and the bar verdict of ``stage``."""
    env = ArmReachEnv(stage=stage, config=EnvConfig(extended_obs=extended_obs))
    env.reset(seed=0, options={"scenario": bench_scenario(stage)})
    raw_timer = RAW_TIMERS.get(stage)
    env_times, cpu_times, raw_times = [], [], []
    load = os.getloadavg()[0]
    for _ in range(repeats):  # interleaved so machine noise hits both alike
        wall, cpu = time_env_steps_cpu(env, steps)
        env_times.append(wall)
        cpu_times.append(cpu)
        if raw_timer:
            raw_times.append(raw_timer(env, steps))
    env.close()
    bar, aim = BARS[stage]
    out = {"stage": stage, "steps": steps, "repeats": repeats, "extended_obs": extended_obs,
           "env_steps_per_s": 1.0 / statistics.median(env_times),
           "env_us_per_step": 1e6 * statistics.median(env_times),
           "env_cpu_steps_per_s": 1.0 / statistics.median(cpu_times),
           "env_cpu_us_per_step": 1e6 * statistics.median(cpu_times),
           "bar": bar, "aim": aim, "load_average": [load, os.getloadavg()[0]]}
    out["passes_bar"] = out["env_cpu_steps_per_s"] >= bar
    if raw_times:  # CPU time, as the bar: the difference is what the toolkit's Python adds to a step
        raw = statistics.median(cpu for _, cpu in raw_times)
        out["raw_sim_us_per_step"] = 1e6 * raw
        out["raw_sim_steps_per_s"] = 1.0 / raw
        out["overhead_us_per_step"] = out["env_cpu_us_per_step"] - out["raw_sim_us_per_step"]
    return out


def profile_env(stage: str, steps: int, top: int = 15, extended_obs: bool = False) -> str:
    """The top entries of a profile of ``steps`` control steps of the benchmark's drive."""
    env = ArmReachEnv(stage=stage, config=EnvConfig(extended_obs=extended_obs))
    env.reset(seed=0, options={"scenario": bench_scenario(stage)})
    time_env_steps_cpu(env, min(steps, 200))  # warm up (imports, caches) outside the profile
    text = profile_top(lambda: time_env_steps_cpu(env, steps), top)
    env.close()
    return text


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stage", choices=sorted(BARS), help="one stage (default: both)")
    parser.add_argument("--steps", type=at_least_one, help="control steps per timing (default 4000 in 2D, 1000 in 3D)")
    parser.add_argument("--repeats", type=at_least_one, default=5)
    parser.add_argument("--extended-obs", action="store_true", help="time the extended observation layout")
    parser.add_argument("--profile", action="store_true", help="also print the profile's top entries per stage")
    parser.add_argument("--top", type=int, default=15, help="profile entries to print")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    results = {}
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    for stage in [args.stage] if args.stage else sorted(BARS):
        steps = args.steps or (4000 if stage == "2d" else 1000)
        out = results[stage] = run(stage, steps, args.repeats, args.extended_obs)
        verdict = "PASS" if out["passes_bar"] else "FAIL"
        print(f"stage {stage}: {out['env_cpu_steps_per_s']:,.0f} control steps/s on one core "
              f"({out['env_cpu_us_per_step']:.1f} us CPU/step; wall {out['env_steps_per_s']:,.0f}/s, "
              f"{out['env_us_per_step']:.1f} us/step; median of {args.repeats} x {steps}; "
              f"load {out['load_average'][0]:.2f} -> {out['load_average'][1]:.2f})")
        print(f"  bar >= {out['bar']:,}/s (aim {out['aim']:,}): {verdict}")
        if "raw_sim_us_per_step" in out:
            print(f"  raw simulator calls: {out['raw_sim_us_per_step']:.1f} us CPU/step "
                  f"({out['raw_sim_steps_per_s']:,.0f}/s); toolkit overhead {out['overhead_us_per_step']:.1f} us/step")
        if args.profile:
            out["profile"] = profile_env(stage, steps, args.top, args.extended_obs)
            print(f"  profile of {steps} steps (cProfile, CPU time, by own time):")
            print("\n".join("    " + line for line in out["profile"].splitlines()))
    if args.json:
        write_json(args.json, "env", results, argv)
    return results if len(results) > 1 else next(iter(results.values()))


if __name__ == "__main__":
    main()
