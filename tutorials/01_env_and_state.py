"""Tutorial 01: the 2D reaching env and its state vector (paper section III-A).

Run:  python tutorials/01_env_and_state.py [--quick] [--out outputs/tutorials]

What you will see:
1. the gymnasium env ``ARL/PlanarArmReach-v0`` built on the pymunk 3-link arm;
2. the observation, index by index: the paper's state
   S_t = {end-effector position, obstacle positions, goal position, velocity}
   plus the occupancy mask this toolkit adds for absent obstacles;
3. one greedy episode (straight line toward the goal), drawn as a picture.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

import shared  # noqa: F401  (registers ARL/PlanarArmReach-v0)
from shared.runs.evaluation import run_episode
from shared.runs.registry import make_controller
from shared.task.observation import observation_labels
from shared.task.suites import generate_suite
from shared.viz.scenes import plot_trajectory


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="(this tutorial is always quick)")
    parser.add_argument("--out", default="outputs/tutorials")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    print("Step 1. Make the env. Importing `shared` registers it with gymnasium.")
    env = gym.make("ARL/PlanarArmReach-v0")
    print(f"  observation space: {env.observation_space}")
    print(f"  action space:      {env.action_space}  (normalised end-effector velocity)")

    print("\nStep 2. Reset on a scenario with two static obstacles and read the state vector.")
    scenario = generate_suite("2d", 1, 1, seed=3)[0]
    obs, info = env.reset(seed=scenario.seed, options={"scenario": scenario})
    for i, (label, value) in enumerate(zip(observation_labels(2), obs)):
        print(f"  obs[{i:2d}] {label:<14} {value:+.3f}")
    print("  The first 12 values are the paper's state; the last 3 say which obstacle slots are used,")
    print(f"  so obstacle 3 at (0, 0) with mask 0 means 'absent'. Goal distance {info['goal_distance']:.3f} m.")

    print("\nStep 3. Run the greedy baseline (no avoidance) and draw the episode.")
    episode, trajectory = run_episode(env.unwrapped, make_controller("greedy", 2), scenario, record=True)
    outcome = "reached the goal" if episode["success"] else ("collided" if episode["collided"] else "timed out")
    print(f"  greedy {outcome} after {episode['steps']} steps, return {episode['return']:.1f}, "
          f"min clearance {episode['min_clearance']:.3f} m")
    path = plot_trajectory(trajectory, out / "01_greedy_episode.png", title=f"greedy on {scenario.name}")
    print(f"  picture: {path}")
    assert np.isfinite(episode["return"])
    env.close()


if __name__ == "__main__":
    main()
