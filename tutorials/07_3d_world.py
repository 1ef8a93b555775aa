"""Tutorial 07: the 3D world -- the KUKA LBR iiwa in PyBullet, its state vector, the 2D baselines on it.

Run:  python tutorials/07_3d_world.py [--quick] [--out outputs/tutorials]

The paper's second stage (sections III-A, V, VII) moves the same task to a
7-joint KUKA arm in 3D. Only the world changes: the observation, reward (eq. 8),
options, MPC (eq. 7) and agents are the shared ones of tutorials 01-06.
1. make ``ARL/KukaReach-v0`` and read what the stage knows about the arm (URDF
   joint limits, reach measured on the URDF, physics settings);
2. the observation index by index: the paper's state with 3-vectors (18 values)
   plus the obstacle mask;
3. pictures from PyBullet's TinyRenderer (headless) along a greedy episode;
4. the same greedy and MPC baselines as in 2D on a seeded 3D suite.

--quick evaluates 1 scenario per difficulty level instead of 5.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import asdict
from pathlib import Path

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import shared  # noqa: F401,E402  (registers ARL/KukaReach-v0)
from shared.runs.evaluation import evaluate, format_summary_table, run_episode  # noqa: E402
from shared.runs.registry import make_controller  # noqa: E402
from shared.task.observation import observation_labels  # noqa: E402
from shared.task.suites import default_suite, generate_suite  # noqa: E402
from shared.viz.scenes import plot_trajectory  # noqa: E402
from shared.world.stages import get_stage  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1 evaluation scenario per level instead of 5")
    parser.add_argument("--out", default="outputs/tutorials")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    print("Step 1. Make the 3D env. Importing `shared` registers it with gymnasium.")
    env = gym.make("ARL/KukaReach-v0", render_mode="rgb_array")
    kuka = env.unwrapped
    stage = get_stage("3d")
    print(f"  observation space: {env.observation_space}")
    print(f"  action space:      {env.action_space}  (normalised end-effector velocity, now with z)")
    print(f"  arm: kuka_iiwa/model.urdf from pybullet_data, {stage.n_joints} revolute joints, base on the floor")
    print("  joint limits (rad, read from the URDF): "
          + ", ".join(f"[{lo:+.2f}, {hi:+.2f}]" for lo, hi in zip(stage.joint_low, stage.joint_high)))
    print(f"  reach {stage.reach:.3f} m from the shoulder at {tuple(round(x, 3) for x in stage.base)} "
          f"(measured on the URDF, not a guessed constant); link half-thickness {stage.link_radius:.3f} m")
    physics = asdict(kuka.world.config)
    print(f"  physics (KukaPhysicsConfig, the paper's 'customizable physics'): time step "
          f"{physics['time_step']:.5f} s, {kuka.world.substeps} substeps per 0.05 s control step "
          f"(as in 2D), gravity {physics['gravity'][2]} m/s^2, motor force {physics['motor_force']:g} N m")
    print("  An end-effector velocity command becomes 7 joint rates by damped least squares on the 3x7")
    print("  Jacobian; collision is any link touching a sphere (or a link other than the base the floor).")

    print("\nStep 2. Reset on a scenario with static obstacles and read the state vector.")
    scenario = generate_suite("3d", 1, 1, seed=4)[0]
    obs, info = env.reset(seed=scenario.seed, options={"scenario": scenario})
    for i, (label, value) in enumerate(zip(observation_labels(3), obs)):
        print(f"  obs[{i:2d}] {label:<14} {value:+.3f}")
    print("  The first 18 values are the paper's state S_t = {EE position, 3 obstacle positions, goal,")
    print("  EE velocity} in 3D (12 in 2D); the last 3 mark which obstacle slots are used. Same layout as")
    print(f"  tutorial 01 with a z after every x, y. Goal distance {info['goal_distance']:.3f} m, "
          f"clearance {info['clearance']:.3f} m.")

    print("\nStep 3. A greedy episode, pictured by PyBullet's TinyRenderer (no display needed).")
    greedy = make_controller("greedy", 3)
    greedy.reset(kuka)
    frames, done, render_s = [env.render()], False, 0.0
    while not done:
        obs, _, terminated, truncated, info = env.step(greedy.act(obs, info))
        done = terminated or truncated
        if kuka.steps % 4 == 0 or done:
            t0 = time.perf_counter()
            frames.append(env.render())
            render_s += time.perf_counter() - t0
    shown = [frames[i] for i in np.linspace(0, len(frames) - 1, 4).round().astype(int)]
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.4))
    for k, (ax, image) in enumerate(zip(axes, shown)):
        ax.imshow(image)
        ax.set_axis_off()
        ax.set_title(["start", "", "", "end"][k] or f"step {k}/3 of the episode", fontsize=9)
    outcome = "reached the goal" if info["is_success"] else ("collided" if info["collision"] else "timed out")
    fig.suptitle(f"greedy on {scenario.name} (KUKA iiwa, TinyRenderer): {outcome} after {kuka.steps} steps")
    fig.tight_layout()
    frames_png = out / "07_kuka_frames.png"
    fig.savefig(frames_png, dpi=100)
    plt.close(fig)
    width, height = kuka.world.config.image_size
    print(f"  greedy {outcome} after {kuka.steps} control steps; {len(frames)} frames of {width}x{height} px,"
          f" {1e3 * render_s / max(len(frames) - 1, 1):.0f} ms per getCameraImage (CPU TinyRenderer)")
    print(f"  picture: {frames_png}")
    env.close()

    print("\nStep 4. The 2D baselines, unchanged, on a seeded 3D suite (section VI's metrics).")
    per_level = 1 if args.quick else 5
    suite = default_suite("3d", per_level=per_level, seed=0)
    print(f"  {len(suite)} scenarios: levels 0 open, 1 static, 2 moving, 3 fast obstacles")
    print("  greedy: straight line to the goal, no avoidance. mpc: eq. (7), the same CVXPY QP as in 2D with")
    print("  3D point dynamics and the spheres as linearised constraints (tutorial 04).")
    collisions = {}
    for name in ("greedy", "mpc"):
        t0 = time.perf_counter()
        results = evaluate(make_controller(name, 3), suite, stage="3d")
        elapsed = time.perf_counter() - t0
        print(format_summary_table(results, f"\n  {name} ({elapsed:.1f} s)"))
        collisions[name] = sum(e["collided"] for e in results["episodes"])
        if name == "mpc":
            s = results["summary"]
            print(f"  MPC: {s['mpc_steps']} solves, median {s['mpc_solve_ms_median']:.1f} ms, "
                  f"{s['mpc_fallbacks']} braking fallbacks")
    print(f"\n  Collisions: greedy {collisions['greedy']}, mpc {collisions['mpc']} of {len(suite)} episodes. The MPC")
    print("  keeps only the hand clear (obstacles inflated by the hand's thickness, StageSpec.ee_radius);")
    print("  the other six links can still be struck, which is the RL policy's job in the hybrid.")

    env3 = gym.make("ARL/KukaReach-v0").unwrapped
    moving = next(s for s in suite if len(s.obstacles) >= 2)
    episode, trajectory = run_episode(env3, make_controller("mpc", 3), moving, record=True)
    outcome = "success" if episode["success"] else ("collision" if episode["collided"] else "timeout")
    top = plot_trajectory(trajectory, out / "07_mpc_top_view.png",
                          title=f"mpc on {moving.name} (3D, seen from above): {outcome}")
    env3.close()
    print(f"\nPictures: {frames_png}, {top} (top view: x-y projection of the 3D episode)")


if __name__ == "__main__":
    main()
