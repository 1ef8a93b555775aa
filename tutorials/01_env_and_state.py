# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Tutorial 01: the 2D reaching env and its state vector
#
# Paper section III-A. Run as a script,
# `python tutorials/01_env_and_state.py [--quick] [--seed 3] [--level 1] [--out DIR]`,
# or open it as a notebook (flags from `ARL_TUTORIAL_ARGS`).
#
# What you will see:
#
# 1. the gymnasium env `ARL/PlanarArmReach-v0`, built on the pymunk 3-link arm;
# 2. the observation index by index: the paper's state
#    S_t = {end-effector position, obstacle positions, goal position, velocity},
#    the occupancy mask this toolkit adds for absent obstacles, and (with
#    `EnvConfig.extended_obs`, on by default) what one frame of the paper's state
#    cannot show: relative vectors, obstacle velocities and radii, the joint
#    configuration and the share of the episode left;
# 3. the greedy baseline (a straight line toward the goal) on an open scene and on a
#    scene with obstacles, with the return split into the terms of eq. (8).

# %%
import arl.shared  # noqa: F401  (registers ARL/PlanarArmReach-v0)
import gymnasium as gym
import numpy as np
from arl.shared.runs.evaluation import outcome_of, run_episode
from arl.shared.runs.registry import make_controller
from arl.shared.task.env import REWARD_TERMS
from arl.shared.task.observation import (
    observation_labels,
    observation_size,
    observation_slices,
    unpack_observation,
)
from arl.shared.task.reward import REWARD_PRESETS
from arl.shared.task.suites import generate_suite
from arl.shared.viz.replay import save_replay
from arl.shared.viz.scenes import plot_trajectory
from expected_output import WhatYouShouldSee
from tutorial_setup import arguments, parser, show

cli = parser("Tutorial 01: the 2D reaching env and its state vector (paper section III-A).")
cli.add_argument("--seed", type=int, default=3, help="seed of the obstacle scene (default 3)")
cli.add_argument("--level", type=int, default=1, help="difficulty level of the obstacle scene (default 1)")
args = arguments(cli)
out = args.out
see = WhatYouShouldSee()

# %% [markdown]
# ## Step 1. Make the env
# Importing `arl.shared` registers it with gymnasium. The action is a normalised
# end-effector velocity: 1 means the speed limit.

# %%
env = gym.make("ARL/PlanarArmReach-v0")
print(f"observation space: {env.observation_space}")
print(f"action space:      {env.action_space}  (normalised end-effector velocity)")
weights = env.unwrapped.config.reward
preset = next((name for name, w in REWARD_PRESETS.items() if w == weights), "custom")
print(f"reward weights of the registered env: the {preset!r} preset "
      f"(w_goal {weights.w_goal:g}, w_prog {weights.w_prog:g}, w_dist {weights.w_dist:g})")

# %% [markdown]
# ## Step 2. Reset on a scene and read the state vector
# An obstacle slot at (0, 0) with mask 0 means "absent", not "an obstacle at the origin".

# %%
scenario = generate_suite("2d", args.level, 1, seed=args.seed)[0]
n_obstacles = len(scenario.obstacles)
print(f"scenario {scenario.name} (level {args.level}, seed {args.seed}, {n_obstacles} "
      f"obstacle{'s' if n_obstacles != 1 else ''})")
obs, info = env.reset(seed=scenario.seed, options={"scenario": scenario})
extended = bool(env.unwrapped.config.extended_obs)
n_joints = env.unwrapped.world.n_joints
labels = observation_labels(2, extended, n_joints)
for i, (label, value) in enumerate(zip(labels, obs)):
    print(f"  obs[{i:2d}] {label:<18} {value:+.3f}")
parts = unpack_observation(obs, 2)
ee_at_reset = env.unwrapped.world.ee_position.copy()
blocks = observation_slices(2, extended, n_joints)
paper_end = blocks["mask"].start
print(f"obs[0:{paper_end}] is the paper's state; obs[{blocks['mask'].start}:{blocks['mask'].stop}] say which "
      "obstacle slots are used.")
if extended:
    print(f"obs[{blocks['mask'].stop}:{len(obs)}] (EnvConfig.extended_obs, on here): "
          + ", ".join(name for name in blocks if blocks[name].start >= blocks["mask"].stop) + ".")
print(f"goal distance {info['goal_distance']:.3f} m, clearance {info['clearance']:.3f} m "
      "(the smallest gap between any link's surface and any obstacle's surface)")
present = parts["obstacles"][parts["mask"] > 0]
ee, goal = parts["ee"], parts["goal"]
line = goal - ee
along = np.clip(((present - ee) @ line) / max(line @ line, 1e-12), 0.0, 1.0) if len(present) else np.zeros(0)
radii = np.asarray([o.radius for o in scenario.obstacles])
gaps = np.linalg.norm(present - (ee + along[:, None] * line), axis=1) - radii if len(present) else np.zeros(0)
for k, gap in enumerate(gaps):
    print(f"  obstacle {k + 1}: its surface is {gap:+.3f} m from the straight segment end effector -> goal")

# %% [markdown]
# ## Step 3. Greedy on an open scene and on this one
# Greedy drives straight at the goal. Its return is the sum of the seven terms of
# eq. (8) over the episode (the env puts each term in `info`), here with the
# registered env's weights.

# %%
open_scene = generate_suite("2d", 0, 1, seed=args.seed)[0]
episodes, term_sums = {}, {}
for scene in (open_scene, scenario):
    sums = dict.fromkeys(REWARD_TERMS, 0.0)

    def add(step_info, sums=sums):
        for k in REWARD_TERMS:
            sums[k] += step_info[k]
    episode, trajectory = run_episode(env.unwrapped, make_controller("greedy", 2), scene, record=True, step_hook=add)
    outcome = outcome_of(episode)
    clear = episode["min_clearance"]
    print(f"greedy on {scene.name}: {outcome} after {episode['steps']} steps, return {episode['return']:.1f}, "
          f"min clearance {'-' if clear is None else f'{clear:+.3f} m'}")
    print("  the return by term: " + ", ".join(f"{k} {v:+.2f}" for k, v in sums.items() if abs(v) > 5e-3))
    show(plot_trajectory(trajectory, out / f"01_greedy_{scene.name}.png", title=f"greedy on {scene.name}: {outcome}"),
         "picture")
    show(save_replay(trajectory, out / f"01_greedy_{scene.name}.gif", title=f"greedy on {scene.name}"),
         f"replay ({episode['steps'] + 1} frames, one per state)")
    episodes[scene.name], term_sums[scene.name] = episode, sums
env.close()

# %% [markdown]
# ## What you should see

# %%
greedy_open, greedy_obst = episodes[open_scene.name], episodes[scenario.name]
sums_open = term_sums[open_scene.name]
see.check(f"the observation has {len(obs)} values: {paper_end} of the paper's state + 3 mask entries"
          + (f" + {len(obs) - paper_end - 3} extended ones" if extended else ""),
          len(obs) == observation_size(2, extended, n_joints) == len(labels) and observation_size(2) == 15)
see.check(f"the mask marks {int(parts['mask'].sum())} of 3 slots used = the scene's {n_obstacles} obstacle(s)",
          int(parts["mask"].sum()) == n_obstacles)
see.check("obs[0:2] is the end effector's position and obs[8:10] the goal: their distance "
          f"{np.linalg.norm(parts['ee'] - parts['goal']):.3f} m is info['goal_distance']",
          abs(np.linalg.norm(parts["ee"] - parts["goal"]) - info["goal_distance"]) < 1e-5
          and np.allclose(parts["ee"], ee_at_reset, atol=1e-5))
biggest = max(sums_open, key=lambda k: abs(sums_open[k]))
see.check(f"greedy reaches the open scene {open_scene.name} ({greedy_open['steps']} steps, return "
          f"{greedy_open['return']:+.1f} = r_goal {sums_open['r_goal']:+.1f} + r_prog {sums_open['r_prog']:+.1f} + "
          f"the rest {greedy_open['return'] - sums_open['r_goal'] - sums_open['r_prog']:+.2f})",
          greedy_open["success"] and abs(sum(sums_open.values()) - greedy_open["return"]) < 1e-6,
          f"with the {preset!r} weights the goal bonus is w_goal = {weights.w_goal:g} and the progress term pays "
          f"{weights.w_prog:g} per metre closed; the largest term here is {biggest}")
obst_outcome = outcome_of(greedy_obst)
blocked = bool(len(gaps) and gaps.min() < 0.0)
see.number(f"greedy on {scenario.name}: {obst_outcome} after {greedy_obst['steps']} steps, "
           f"return {greedy_obst['return']:+.1f}",
           "a collision ends the episode (terminate_on_collision) with the collision penalty; a negative min "
           "clearance is how far a link overlapped the obstacle in the step it touched"
           if greedy_obst["collided"] else
           "no obstacle stopped the straight line on this scene; try another --seed")
see.number(f"Step 2's geometry: an obstacle {'cuts' if blocked else 'does not cut'} the straight segment to the goal "
           f"(smallest gap {gaps.min() if len(gaps) else float('nan'):+.3f} m); greedy's outcome: {obst_outcome}",
           "the end effector's segment is only part of the story: the links behind it sweep a wider area")
see.number("one episode each: a picture, not a rate. Tutorial 07 measures greedy on a whole suite.")
see.exercise("the scene's seed (--seed 5, 6, 7 ...).",
             "from Step 2's printout, before looking at Step 3: does an obstacle's surface come within 0 m of the "
             "straight segment (a negative gap)? Then greedy collides; a small positive gap may still catch a link.",
             "python tutorials/01_env_and_state.py --seed 5",
             "the gaps of Step 2 with the outcome line of Step 3 and the new 01_greedy_*.png / .gif.")
see.exercise("the difficulty level (--level 2: obstacles that move).",
             "greedy collides more often when obstacles cross its path; the mask now has more slots used.",
             "python tutorials/01_env_and_state.py --level 2 --seed 3",
             "the mask entries of Step 2 and the outcome of Step 3.")
see.exercise("from one episode to a suite: evaluate greedy on 8 built-in scenarios and record them.",
             "success on the open scenes, collisions on the obstacle ones.",
             f"arl evaluate --controller greedy --episodes 8 --record {out / 'ex01'}",
             f"the summary table, then the GIFs in {out / 'ex01'} (one per episode).")
see.show()
