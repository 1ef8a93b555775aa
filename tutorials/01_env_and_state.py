"""Tutorial 01: the 2D reaching env and its state vector (paper section III-A).

Run:  python tutorials/01_env_and_state.py [--quick] [--seed 3] [--level 1] [--out outputs/tutorials]

What you will see:
1. the gymnasium env ``ARL/PlanarArmReach-v0`` built on the pymunk 3-link arm;
2. the observation, index by index: the paper's state
   S_t = {end-effector position, obstacle positions, goal position, velocity}
   plus the occupancy mask this toolkit adds for absent obstacles (and, when
   ``EnvConfig.extended_obs`` is on, the relative vectors, obstacle velocities
   and radii the paper's state leaves the network to infer);
3. the greedy baseline (a straight line toward the goal) on an open scene and
   on a scene with obstacles, drawn as pictures and saved as GIF replays.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import arl.shared  # noqa: F401  (registers ARL/PlanarArmReach-v0)
import gymnasium as gym
import numpy as np
from arl.shared.runs.evaluation import outcome_of, run_episode
from arl.shared.runs.registry import make_controller
from arl.shared.task.observation import observation_labels, observation_size, unpack_observation
from arl.shared.task.suites import generate_suite
from arl.shared.viz.replay import save_replay
from arl.shared.viz.scenes import plot_trajectory
from expected_output import WhatYouShouldSee


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="(this tutorial is always quick)")
    parser.add_argument("--seed", type=int, default=3, help="seed of the obstacle scene (default 3)")
    parser.add_argument("--level", type=int, default=1, help="difficulty level of the obstacle scene (default 1)")
    parser.add_argument("--out", default="outputs/tutorials")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    see = WhatYouShouldSee()

    print("Step 1. Make the env. Importing `shared` registers it with gymnasium.")
    env = gym.make("ARL/PlanarArmReach-v0")
    print(f"  observation space: {env.observation_space}")
    print(f"  action space:      {env.action_space}  (normalised end-effector velocity)")

    scenario = generate_suite("2d", args.level, 1, seed=args.seed)[0]
    n_obstacles = len(scenario.obstacles)
    print(f"\nStep 2. Reset on scenario {scenario.name} (level {args.level}, seed {args.seed}, "
          f"{n_obstacles} obstacle{'s' if n_obstacles != 1 else ''}) and read the state vector.")
    obs, info = env.reset(seed=scenario.seed, options={"scenario": scenario})
    extended = bool(env.unwrapped.config.extended_obs)
    labels = observation_labels(2, extended, env.unwrapped.world.n_joints)
    for i, (label, value) in enumerate(zip(labels, obs)):
        print(f"  obs[{i:2d}] {label:<18} {value:+.3f}")
    parts = unpack_observation(obs, 2)
    ee_at_reset = env.unwrapped.world.ee_position.copy()
    print("  obs[0:12] is the paper's state; obs[12:15] say which obstacle slots are used, so an obstacle")
    print("  slot at (0, 0) with mask 0 means 'absent', not 'an obstacle at the origin'.")
    if extended:
        print(f"  obs[15:{len(obs)}] (EnvConfig.extended_obs, on here): goal - ee, obstacle - ee per slot, obstacle")
        print("  velocities and radii -- what a single frame of the paper's state cannot show.")
    print(f"  Goal distance {info['goal_distance']:.3f} m, clearance {info['clearance']:.3f} m "
          "(the smallest gap between any link's surface and any obstacle's surface).")

    print("\nStep 3. Run the greedy baseline (no avoidance) on an open scene and on this one.")
    open_scene = generate_suite("2d", 0, 1, seed=args.seed)[0]
    episodes = {}
    for scene in (open_scene, scenario):
        episode, trajectory = run_episode(env.unwrapped, make_controller("greedy", 2), scene, record=True)
        outcome = outcome_of(episode)
        clear = episode["min_clearance"]
        print(f"  greedy on {scene.name}: {outcome} after {episode['steps']} steps, return {episode['return']:.1f}, "
              f"min clearance {'-' if clear is None else f'{clear:+.3f} m'}")
        picture = plot_trajectory(trajectory, out / f"01_greedy_{scene.name}.png",
                                  title=f"greedy on {scene.name}: {outcome}")
        replay = save_replay(trajectory, out / f"01_greedy_{scene.name}.gif", title=f"greedy on {scene.name}")
        print(f"    picture: {picture}\n    replay:  {replay} ({episode['steps'] + 1} frames, one per state)")
        episodes[scene.name] = episode
    env.close()

    greedy_open, greedy_obst = episodes[open_scene.name], episodes[scenario.name]
    see.check(f"the observation has {len(obs)} values: 12 of the paper's state + 3 mask entries"
              + (f" + {len(obs) - 15} extended ones" if extended else ""),
              len(obs) == observation_size(2, extended, 3) == len(labels) and observation_size(2) == 15)
    see.check(f"the mask marks {int(parts['mask'].sum())} of 3 slots used = the scene's {n_obstacles} obstacle(s)",
              int(parts["mask"].sum()) == n_obstacles)
    see.check("obs[0:2] is the end effector's position and obs[8:10] the goal: their distance "
              f"{np.linalg.norm(parts['ee'] - parts['goal']):.3f} m is info['goal_distance']",
              abs(np.linalg.norm(parts["ee"] - parts["goal"]) - info["goal_distance"]) < 1e-5
              and np.allclose(parts["ee"], ee_at_reset, atol=1e-5))
    see.check(f"greedy reaches the open scene {open_scene.name} ({greedy_open['steps']} steps, "
              f"return {greedy_open['return']:+.1f})", greedy_open["success"],
              "a straight line is all an open scene needs; the return is high because of the goal bonus of eq. (8)")
    obst_outcome = outcome_of(greedy_obst)
    see.number(f"greedy on {scenario.name}: {obst_outcome} after {greedy_obst['steps']} steps, "
               f"return {greedy_obst['return']:+.1f}",
               "a collision ends the episode (terminate_on_collision) with the collision penalty; a negative min "
               "clearance is how far a link overlapped the obstacle in the step it touched"
               if greedy_obst["collided"] else
               "no obstacle was in the straight line's way on this scene; try another --seed")
    see.number("one episode each: a picture, not a rate. Tutorial 07 measures greedy on a whole suite.")
    see.exercise("the scene's seed (--seed 5, 6, 7 ...).",
                 "from the picture before the run: is an obstacle on the straight line? Then greedy collides.",
                 "python tutorials/01_env_and_state.py --seed 5",
                 "the outcome line of Step 3 and the new 01_greedy_*.png / .gif.")
    see.exercise("the difficulty level (--level 2: obstacles that move).",
                 "greedy collides more often when obstacles cross its path; the mask now has more slots used.",
                 "python tutorials/01_env_and_state.py --level 2 --seed 3",
                 "the mask entries of Step 2 and the outcome of Step 3.")
    see.exercise("from one episode to a suite: evaluate greedy on 8 built-in scenarios and record them.",
                 "success on the open scenes, collisions on the obstacle ones.",
                 "arl evaluate --controller greedy --episodes 8 --record outputs/ex01",
                 "the summary table, then the GIFs in outputs/ex01/ (one per episode).")
    see.show()


if __name__ == "__main__":
    main()
