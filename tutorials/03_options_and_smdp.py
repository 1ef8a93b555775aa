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
# # Tutorial 03: options (macro-actions) and the SMDP by hand
#
# Paper sections III-A and IV-C, eqs. 5-6.
# `python tutorials/03_options_and_smdp.py [--quick] [--gamma 0.99] [--avoid-param 0.5 -0.5] [--out DIR]`
#
# The SMDP agent does not pick a velocity every 0.05 s. It picks a macro-action (an
# *option*), its parameter and a duration d; a low-level controller then runs it for up
# to d primitive steps, and the agent sees ONE transition whose reward is
#
#     R(s, a, d, s') = sum_{i=0}^{d-1} gamma^i r(s_i, a)                      (6)
#
# The options (`arl.shared.control.options`); the paper names the first two, the third
# is the toolkit's:
#
# | o | option | target | ends when |
# |---|---|---|---|
# | 0 | Move to Waypoint | the end-effector waypoint `goal + c \|goal - ee\| clip1(param)`, c = 0.8, fixed when it starts | the EE is within `waypoint_reached` of it, or after d steps |
# | 1 | Avoid Obstacle | a point on the circle of radius r + `avoid_margin` round the nearest obstacle, direction `unit(t + param)` (t: the tangent toward the goal's side), recomputed every step | after d steps |
# | 2 | Move to Configuration | a joint-space target: the goal's inverse-kinematics solution on the side the parameter picks (sign of param[0]: which way the base turns, the long way round included; sign of param[1]: which way the elbow bends) | its own termination, whatever d: the joints within `configuration_reached` of the target, or no 0.05 rad of progress in `configuration_patience` steps (a stall), or `configuration_time_share` of the steps left used |
#
# Every option also ends on success, collision, truncation and when an obstacle enters
# the safety radius (the rolling-horizon re-evaluation). You play the agent yourself:
#
# 1. the wrapper's action vector `[o, param_x, param_y, d]` and where each option steers;
# 2. one macro-action run step by step, eq. (6) by hand against `OptionsWrapper`;
# 3. R for every duration d = 1..8, and gamma^d (the discount of the next value in SMDP GAE);
# 4. Move to Waypoint ending at its waypoint, before its duration;
# 5. a macro-action cut short by the safety radius, then Avoid Obstacle with two parameters;
# 6. Move to Configuration: its four targets, a run to its own termination with d = 1,
#    a stall, and the share of the time left.

# %%
from dataclasses import replace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from arl.shared.control.hybrid import HybridLowLevel  # noqa: E402
from arl.shared.control.options import (  # noqa: E402
    AVOID_OBSTACLE,
    MOVE_TO_CONFIGURATION,
    MOVE_TO_WAYPOINT,
    OPTION_NAMES,
    STALL_PROGRESS,
    SWEEP_FROM,
    OptionExecutor,
    OptionsConfig,
    OptionsWrapper,
    avoid_obstacle_target,
    configuration_path_clear,
    configuration_seconds,
    configuration_target,
    move_to_waypoint_target,
)
from arl.shared.rl.smdp import smdp_return  # noqa: E402
from arl.shared.runs.evaluation import TrajectoryRecorder  # noqa: E402
from arl.shared.task.env import ArmReachEnv  # noqa: E402
from arl.shared.task.scenario import ObstacleSpec  # noqa: E402
from arl.shared.task.suites import generate_suite  # noqa: E402
from arl.shared.viz.replay import save_replay  # noqa: E402
from arl.shared.world.stages import get_stage  # noqa: E402
from expected_output import WhatYouShouldSee  # noqa: E402
from tutorial_setup import arguments, parser, show  # noqa: E402

GAMMA = 0.99  # PPO's gamma; training ties eq. (6)'s gamma to it (arl.shared.runs.vector_env.options_for)


class HandPlayer:
    """You, as the agent: what TrajectoryRecorder reads from a controller (the executor, the layer, decisions)."""

    name = "by hand"

    def __init__(self, executor: OptionExecutor):
        self.executor = executor
        self.decisions = 0

    @property
    def layer(self):
        return self.executor.layer


def run_macro_action(env: ArmReachEnv, executor: OptionExecutor, decision, recorder=None, player=None) -> dict:
    """One macro-action, primitive step by primitive step: what OptionsWrapper.step does inside."""
    executor.begin(env, decision)
    if player is not None:
        player.decisions += 1
    rewards, path, waypoints = [], [env.world.ee_position.copy()], []
    done = False
    while True:
        action = executor.action(env)
        waypoints.append(executor.waypoint.copy())
        if recorder is not None:
            recorder.record_action(player)
        _, reward, terminated, truncated, info = env.step(action)
        if recorder is not None:
            recorder.record(info)
        rewards.append(float(reward))
        path.append(env.world.ee_position.copy())
        done = terminated or truncated
        if executor.advance(info, terminated, truncated):
            break
    obstacles = env.world.obstacles
    ee_clearance = (float(np.min(np.linalg.norm(obstacles.positions - path[-1], axis=1) - obstacles.radii))
                    - env.stage.link_radius if len(obstacles.radii) else np.inf)
    return {"rewards": rewards, "path": np.array(path), "waypoints": np.array(waypoints), "done": done,
            "ended_by": executor.ended_by, "clearance": info["clearance"], "ee_clearance": ee_clearance,
            "arm": env.world.link_points().copy(), "option": executor.option,
            "goal_distance": info["goal_distance"]}


def blocked_scenario():
    """An open-level reach with one static obstacle put on the straight line to the goal."""
    base = generate_suite("2d", 0, 1, seed=3)[0].resolved()
    ee0 = get_stage("2d").link_points(np.asarray(base.start_joints))[-1]
    centre = ee0 + 0.65 * (np.asarray(base.goal) - ee0)
    return replace(base, name="blocked-01", obstacles=(ObstacleSpec(tuple(map(float, centre)), 0.06, (0.0, 0.0)),))


def play(env, executor, scenario, plan):
    """Reset on ``scenario`` and run the macro-actions of ``plan`` (then keep moving to the goal);
    returns the per-option log and the recorded trajectory (for the replay)."""
    _, info = env.reset(seed=scenario.seed, options={"scenario": scenario})
    player = HandPlayer(executor)
    recorder = TrajectoryRecorder(env, player)
    recorder.record(info)
    log = []
    for decision in plan + [[0, 0.0, 0.0, 8]] * 10:
        step = run_macro_action(env, executor, decision, recorder, player)
        log.append(step)
        if step["done"]:
            break
    trajectory = recorder.result()
    trajectory["outcome"] = {"success": "success", "collision": "collision"}.get(log[-1]["ended_by"], "timeout")
    return log, trajectory


def describe(log) -> str:
    return ", ".join(f"{OPTION_NAMES[s['option']]} ran {len(s['rewards'])} ({s['ended_by']})" for s in log)


cli = parser("Tutorial 03: options (macro-actions) and the SMDP by hand (paper sections III-A and IV-C, eqs. 5-6).")
cli.add_argument("--gamma", type=float, default=GAMMA, help=f"discount of eq. (6) (default {GAMMA})")
cli.add_argument("--avoid-param", type=float, nargs=2, default=(0.5, -0.5), metavar=("PX", "PY"),
                 help="the Avoid Obstacle parameter of Step 5's first plan (default 0.5 -0.5)")
args = arguments(cli)
out = args.out
gamma = args.gamma
config = OptionsConfig(gamma=gamma)
see = WhatYouShouldSee()

# %% [markdown]
# ## Step 1. One step() is one macro-action

# %%
wrapped = OptionsWrapper(ArmReachEnv("2d"), config)
print(f"action space {wrapped.action_space}: [option o, param_x, param_y, duration d]")
print("o rounds to " + ", ".join(f"{k} = {OPTION_NAMES[k]}" for k in range(config.num_options))
      + f"; d rounds to 1..{config.max_duration} (x duration_unit = {config.duration_unit} step(s)).")
c = config.waypoint_contraction
print(f"Move to Waypoint steers to goal + {c} |goal - ee| clip1(param): param 0 is the goal itself, and")
print(f"any param puts the waypoint within {c} x the goal distance of the goal. Avoid Obstacle steers to")
print(f"a point at the FIXED distance r + {config.avoid_margin} m from the nearest obstacle's centre; its")
print("parameter tilts the direction of that point away from the tangent toward the goal's side.")
print("Move to Configuration (Step 6) gives the low level a joint-space target instead.")
scenario = generate_suite("2d", 0, 1, seed=1)[0]
env = ArmReachEnv("2d")
env.reset(seed=scenario.seed, options={"scenario": scenario})
ee, goal = env.world.ee_position.copy(), np.asarray(env.goal, dtype=float)
distance = float(np.linalg.norm(goal - ee))
print(f"On {scenario.name} (goal distance {distance:.3f} m) the Move to Waypoint waypoints of a few params:")
offsets = []
for param in ((0.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.7, 0.7), (1.0, 1.0)):
    w = move_to_waypoint_target(ee, goal, np.array(param), config)
    offsets.append(float(np.linalg.norm(w - goal)))
    print(f"  param {param}: waypoint ({w[0]:+.3f}, {w[1]:+.3f}), {offsets[-1]:.3f} m from the goal "
          f"= {offsets[-1] / distance:.2f} x the goal distance")
centre, radius = np.array([0.0, 0.55]), 0.08  # a made-up obstacle, only to show the geometry
radii = []
for param in ((0.0, 0.0), (0.5, -0.5), (-1.0, 1.0)):
    w = avoid_obstacle_target(ee, goal, centre, radius, np.array(param), config)
    radii.append(float(np.linalg.norm(w - centre)))
    print(f"  Avoid Obstacle round a made-up obstacle at ({centre[0]:g}, {centre[1]:g}), r {radius}, param {param}: point "
          f"({w[0]:+.3f}, {w[1]:+.3f}), {radii[-1]:.3f} m from its centre")

# %% [markdown]
# ## Step 2. 'Move to Waypoint, param 0, d = 8' by hand, and eq. (6) on its rewards

# %%
executor = OptionExecutor(config, 2)
env.reset(seed=scenario.seed, options={"scenario": scenario})
by_hand = run_macro_action(env, executor, [0, 0.0, 0.0, 8])
rewards = by_hand["rewards"]
for i, r in enumerate(rewards):
    print(f"  i={i}  r_i = {r:+8.3f}   gamma^i r_i = {gamma ** i * r:+8.3f}")
R = smdp_return(rewards, gamma)
print(f"eq. (6): R = {R:.4f}   (plain sum {sum(rewards):.4f}; ended by {by_hand['ended_by']!r})")
wrapped.reset(seed=scenario.seed, options={"scenario": scenario})
_, R_wrapper, _, _, info = wrapped.step(np.array([0, 0.0, 0.0, 8]))
print(f"OptionsWrapper.step returns reward {R_wrapper:.4f}, info['duration'] = {info['duration']}, "
      f"info['undiscounted_reward'] = {info['undiscounted_reward']:.4f}")

# %% [markdown]
# ## Step 3. The same start, every duration d = 1..8

# %%
print(" d   plain sum   eq.(6) R   gamma^d (next value's discount in SMDP GAE)")
table = []
for d in range(1, config.max_duration + 1):
    env.reset(seed=scenario.seed, options={"scenario": scenario})
    rs = run_macro_action(env, executor, [0, 0.0, 0.0, d])["rewards"]
    table.append((d, sum(rs), smdp_return(rs, gamma), gamma ** len(rs)))
    print(f"  {d:2d}   {sum(rs):9.3f}  {table[-1][2]:9.3f}   {gamma ** len(rs):.4f}")
d_max, plain_max, R_max, g_max = table[-1]
trim = 1.0 - R_max / plain_max
print(f"With gamma {gamma} and d = {d_max} eq. (6) trims R by {100 * trim:.1f} %; the bigger effect of a long")
print("macro-action is gamma^d on the next state's value (shared/rl/smdp.py: smdp_gae), and one")
print("decision replacing d -- fewer, longer decisions is the point of temporal abstraction.")

# %% [markdown]
# ## Step 4. Move to Waypoint ends at its waypoint (its termination condition), not at d

# %%
env.reset(seed=scenario.seed, options={"scenario": scenario})
toward_ee = (ee - goal) / distance  # the param that puts the waypoint nearest the end effector
near = run_macro_action(env, executor, [0, *toward_ee, 8])
print(f"param ({toward_ee[0]:+.3f}, {toward_ee[1]:+.3f}) (unit, pointing from the goal back at the end effector): the")
print(f"waypoint lies {c} x {distance:.3f} = {c * distance:.3f} m from the goal, {(1 - c) * distance:.3f} m ahead of the")
print(f"end effector. Asked for d = 8, it ran {len(near['rewards'])} steps, ended by {near['ended_by']!r}: the end "
      f"effector came within {config.waypoint_reached} m of the waypoint;")
print(f"the goal distance went {distance:.3f} -> {near['goal_distance']:.3f} m (<= {c} x, plus the "
      f"{config.waypoint_reached} m tolerance). A deterministic policy cannot park its waypoint short of")
print("the goal: each reached waypoint is at least 20 % closer, so the next decision starts nearer.")

# %% [markdown]
# ## Step 5. A macro-action cut short
# An obstacle sits on the straight line to the goal. Options end early when the arm's
# clearance falls below the safety radius (having started outside it): the agent
# re-decides instead of driving on blindly.

# %%
blocked = blocked_scenario()
print(f"Options end early when the arm's clearance falls below safety_radius = {config.safety_radius} m")
print("(having started outside it): the agent re-decides instead of driving on blindly.")
px, py = args.avoid_param
plans = {f"avoid with param ({px:g}, {py:g})": [[0, 0.0, 0.0, 8], [1, px, py, 4], [1, px, py, 4]],
         "avoid with param (0, 0)": [[0, 0.0, 0.0, 8], [1, 0.0, 0.0, 4], [1, 0.0, 0.0, 4]]}
logs, replays = {}, {}
for k, (name, plan) in enumerate(plans.items()):
    logs[name], trajectory = play(env, executor, blocked, plan)
    outcome = logs[name][-1]["ended_by"]
    print(f"{name}: {describe(logs[name])} -> {outcome}")
    replays[name] = save_replay(trajectory, out / f"03_plan_{k + 1}.gif", title=f"{name}: {outcome}")
    print(f"  replay: {replays[name]} (the cross is the running option's waypoint)")
first_name = next(iter(plans))
first = logs[first_name][0]
print(f"The first Move to Waypoint asked for 8 steps and ran {len(first['rewards'])}: the arm's clearance "
      f"fell to {first['clearance']:.3f} m.")
if first["ee_clearance"] - first["clearance"] > 1e-3:
    print(f"The end effector itself was {first['ee_clearance']:.3f} m clear: clearance counts every link.")
else:
    print("Here the end effector is the arm's closest point; clearance counts every link, though.")
for name, log in logs.items():
    last = log[-1]
    if last["ended_by"] == "collision":
        who = "the end effector's own link" if last["ee_clearance"] <= 0.0 else "a link behind the end effector"
        print(f"{name}: at the collision the end effector was {last['ee_clearance']:+.3f} m from the obstacle,")
        print(f"so {who} touched it.")
obstacle = blocked.obstacles[0]
aimed = {name: sorted({round(float(np.linalg.norm(w - np.asarray(obstacle.position))), 4)
                       for step in log if step["option"] == AVOID_OBSTACLE for w in step["waypoints"]})
         for name, log in logs.items()}
outcomes = {name: log[-1]["ended_by"] for name, log in logs.items()}
print(f"Every Avoid Obstacle waypoint of both plans lies on the circle of radius r + {config.avoid_margin} m = "
      f"{obstacle.radius + config.avoid_margin:.3f} m (distances from the centre: {aimed});")
print("the parameter only tilts the direction of that point, and so the path taken on the way: "
      + ", ".join(f"{name} ended by {o}" for name, o in outcomes.items()) + ".")
print("Choosing option, parameter and duration per state is what the SMDP agent learns")
print("(eq. 5: pi(a, d | s) = pi_a(a | s) pi_d(d | s); tutorial 06 draws its network).")

# %% [markdown]
# ## Step 6. Move to Configuration
# Its parameter picks a side: the sign of param[0] which way the base turns (the long way
# round included: joint 1 of the planar arm turns freely), the sign of param[1] which way
# the elbow bends. Its target is the goal's inverse-kinematics solution on that side,
# fixed when it starts. It runs to its own termination whatever d: a change of
# configuration cut short would leave the arm between two sides.

# %%
sides = {}
for side in ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)):
    env.reset(seed=scenario.seed, options={"scenario": scenario})
    target = configuration_target(env, np.array(side))
    sides[side] = {"target": target}
    print(f"param {side}: target joints {np.round(target, 2)} (start {np.round(env.world.joint_positions, 2)})")
# asked for d = 1, the option runs on to its own end (here with the options' P-control as the low level)
asked = [MOVE_TO_CONFIGURATION, -1.0, 1.0, 1]
env.reset(seed=scenario.seed, options={"scenario": scenario})
configuration_run = run_macro_action(env, executor, asked)
allowed = executor.duration
print(f"Move to Configuration, param (-1, 1), asked for d = {asked[-1]}: ran {len(configuration_run['rewards'])} "
      f"steps, ended by {configuration_run['ended_by']!r} (it may run up to {allowed} steps: "
      f"{config.configuration_time_share:g} of the {scenario.resolved().max_steps} steps left)")
print(f"  the joints ended {np.linalg.norm(env.world.joint_positions - sides[(-1.0, 1.0)]['target']):.3f} rad from "
      f"the target (configuration_reached = {config.configuration_reached} rad), the end effector "
      f"{configuration_run['goal_distance']:.3f} m from the goal")
player = HandPlayer(executor)
recorder = TrajectoryRecorder(env, player)
env.reset(seed=scenario.seed, options={"scenario": scenario})
recorder.record({})
configuration_replay = run_macro_action(env, executor, asked, recorder, player)
trajectory = recorder.result()
trajectory["outcome"] = configuration_replay["ended_by"]
show(save_replay(trajectory, out / "03_move_to_configuration.gif",
                 title="Move to Configuration, param (-1, 1), d = 1"), "replay")

# a stall: a static obstacle on the swing of the first link, the whole-arm MPC as the low level (as in the
# hybrid): the MPC keeps every link clear, so the arm stops short and the option hands back
start_joints = np.asarray(scenario.resolved().start_joints, dtype=float)
swing = start_joints.copy()
swing[0] -= 0.7
in_the_way = get_stage("2d").link_points(swing)[1]
walled = replace(scenario.resolved(), name="swing-blocked",
                 obstacles=(ObstacleSpec(tuple(map(float, in_the_way)), 0.06, (0.0, 0.0)),))
mpc_executor = OptionExecutor(replace(config, low_level=HybridLowLevel()), 2)
env.reset(seed=walled.seed, options={"scenario": walled})
stall = run_macro_action(env, mpc_executor, asked)
print(f"with an obstacle on the first link's swing and the MPC underneath: ran {len(stall['rewards'])} steps, ended "
      f"by {stall['ended_by']!r}, clearance {stall['clearance']:.3f} m (no {STALL_PROGRESS} rad of progress in "
      f"{config.configuration_patience} steps)")
# the share of the time left: 40 steps into a 60-step episode, at most half of the 20 left
short = replace(scenario.resolved(), max_steps=60)
env.reset(seed=short.seed, options={"scenario": short})
for _ in range(40):
    env.step(np.zeros(2))
late = run_macro_action(env, executor, asked)
print(f"started with {short.max_steps - 40} of {short.max_steps} steps left: ran {len(late['rewards'])} steps, "
      f"ended by {late['ended_by']!r} (its share, {config.configuration_time_share:g} x {short.max_steps - 40})")
# an option is a triple (I, pi, beta) (Sutton, Precup and Singh 1999): where it may start, what it does, when
# it ends. With its initiation set on (options.configuration_initiation), Move to Configuration starts only
# where the joints' distance at its rate fits in its share of the time left; the same
# late decision then runs the default, Move to Waypoint with parameter 0 (the goal itself)
env.reset(seed=short.seed, options={"scenario": short})
for _ in range(40):
    env.step(np.zeros(2))
need = configuration_seconds(env, configuration_target(env, np.asarray(asked[1:3], dtype=float)),
                             config.configuration_rate)
budget = config.configuration_time_share * (short.max_steps - 40) * env.stage.control_period
initiation_executor = OptionExecutor(replace(config, configuration_initiation=True), 2)
refused = run_macro_action(env, initiation_executor, asked)
print(f"with its initiation set: the move needs at least {need:.2f} s, its share of the time left is {budget:.2f} s; "
      f"the decision ran {OPTION_NAMES[refused['option']]} for {len(refused['rewards'])} steps instead")
# its second condition (options.configuration_sweep, on in the 2D standard hybrid): the move's straight joint
# path, with every moving obstacle predicted at constant velocity, keeps clear from the MPC's horizon
# (SWEEP_FROM) to configuration_sweep seconds ahead. The MPC executing the move sees only its horizon ahead,
# and a link near the base cannot get out of the way of an obstacle crossing the base's side once it comes.
# Here an obstacle falls onto the middle of the first link where the move will have put it after 1 s:
env.reset(seed=scenario.seed, options={"scenario": scenario})
target = configuration_target(env, np.asarray(asked[1:3], dtype=float))
move_seconds = configuration_seconds(env, target, config.configuration_rate)
after_one_second = start_joints + (target - start_joints) * min(1.0 / move_seconds, 1.0)
link_middle = 0.5 * get_stage("2d").link_points(after_one_second)[1]
for speed in (0.3, 0.0):
    obstacle = ObstacleSpec((float(link_middle[0]), float(link_middle[1] + 0.3)), 0.05, (0.0, -speed))
    falling = replace(scenario.resolved(), name="falling", obstacles=(obstacle,))
    env.reset(seed=falling.seed, options={"scenario": falling})
    clear = configuration_path_clear(env, target, config.configuration_rate, 3.0)
    swept = run_macro_action(env, OptionExecutor(replace(config, configuration_sweep=3.0), 2), asked)
    print(f"an obstacle 0.3 m above the link's place at 1 s, falling at {speed} m/s: path clear {clear} from "
          f"{SWEEP_FROM} s to 3 s ahead, the decision ran {OPTION_NAMES[swept['option']]}")
env.close()
wrapped.close()

# %%
fig, axes = plt.subplots(1, 4, figsize=(21, 5))
ax = axes[0]
i = np.arange(len(rewards))
ax.bar(i - 0.2, rewards, width=0.4, label="r_i (per step)")
ax.bar(i + 0.2, gamma ** i * np.asarray(rewards), width=0.4, label="gamma^i r_i")
ax.set_xlabel("primitive step i inside the macro-action")
ax.set_ylabel("reward")
ax.set_title(f"eq. (6): one macro-action, R = {R:.2f} (sum {sum(rewards):.2f})")
ax.legend()
ax = axes[1]
d, plain, disc, g = map(np.array, zip(*table))
ax.plot(d, plain, "o-", label="plain sum of r_i")
ax.plot(d, disc, "s-", label="R(s, a, d, s'), eq. (6)")
ax.set_xlabel("duration d")
ax.set_ylabel("reward of the transition")
ax2 = ax.twinx()
ax2.plot(d, g, "k:", label="gamma^d")
ax2.set_ylabel("gamma^d")
ax.set_title("longer macro-actions: one transition, discounted")
ax.legend(loc="upper left")
ax = axes[2]
ax.add_patch(plt.Circle(obstacle.position, obstacle.radius, color="tab:red", alpha=0.35))
ring = obstacle.radius + get_stage("2d").link_radius + config.safety_radius
ax.add_patch(plt.Circle(obstacle.position, ring, color="tab:red", fill=False, linestyle="--",
                        label="safety radius (+ link half-thickness)"))
ax.add_patch(plt.Circle(obstacle.position, obstacle.radius + config.avoid_margin, color="tab:orange", fill=False,
                        linestyle=":", label=f"Avoid Obstacle's circle, r + {config.avoid_margin} m"))
arm = first["arm"]
ax.plot(arm[:, 0], arm[:, 1], "-o", color="gray", lw=3, ms=4, alpha=0.6, label="arm when the option ended")
ax.plot(*blocked.goal, "*", color="tab:green", ms=16, label="goal")
for (name, log), style in zip(logs.items(), ("-", ":")):
    for k, step in enumerate(log):
        color = "tab:blue" if step["option"] == 0 else "tab:orange"
        ax.plot(step["path"][:, 0], step["path"][:, 1], style, color=color, lw=2,
                label=(f"{name}: " + ("move" if step["option"] == 0 else "avoid")) if k < 2 else None)
        ax.plot(*step["path"][-1], "o", color=color, ms=3)
    ax.annotate(log[-1]["ended_by"], log[-1]["path"][-1], fontsize=8, xytext=(4, 4), textcoords="offset points")
ax.annotate("safety: option ended", first["path"][-1], fontsize=8, xytext=(-10, -14), textcoords="offset points")
ax.set_aspect("equal")
ax.set_title("end-effector path, one colour per option")
ax.legend(fontsize=7, loc="best")
ax = axes[3]
stage = get_stage("2d")
for (side, info_side), colour in zip(sides.items(), ("tab:purple", "tab:pink", "tab:brown", "tab:olive")):
    pose = stage.link_points(info_side["target"])
    ax.plot(pose[:, 0], pose[:, 1], "-o", color=colour, lw=2, ms=3, label=f"target, param {side}")
start_pose = stage.link_points(np.asarray(scenario.resolved().start_joints))
ax.plot(start_pose[:, 0], start_pose[:, 1], "-o", color="gray", lw=4, alpha=0.5, label="start")
ax.plot(*scenario.goal, "*", color="tab:green", ms=16, label="goal")
ax.set_aspect("equal")
ax.set_title("Move to Configuration: the four sides' joint targets")
ax.legend(fontsize=7, loc="best")
fig.tight_layout()
path = out / "03_options_and_smdp.png"
fig.savefig(path, dpi=110)
plt.close(fig)
show(path, "picture")

# %% [markdown]
# ## What you should see

# %%
see.check(f"every Move to Waypoint waypoint lies within {c} x the goal distance of the goal (largest "
          f"{max(offsets) / distance:.2f} x)", max(offsets) <= c * distance + 1e-9,
          "param is clipped to the unit ball and scaled by c |goal - ee|; param 0 is the goal")
see.check(f"Avoid Obstacle's point is {radii[0]:.3f} m from the centre for every param (r + avoid_margin = "
          f"{radius + config.avoid_margin:.3f})", max(abs(r - radius - config.avoid_margin) for r in radii) < 1e-9,
          "the parameter tilts the direction, never the radius")
see.check(f"eq. (6) by hand, R = {R:.4f}, is OptionsWrapper's reward to 1e-9 (difference "
          f"{abs(R - R_wrapper):.1e})", abs(R - R_wrapper) < 1e-9)
see.check(f"at d = {d_max}, gamma^d = {g_max:.4f} and eq. (6) keeps {100 * (1 - trim):.1f} % of the plain sum "
          f"(trims {100 * trim:.1f} %)", 0.0 <= trim <= 1.0 - gamma ** (d_max - 1) + 1e-9,
          f"with positive rewards the trim is at most 1 - gamma^{d_max - 1} = {1 - gamma ** (d_max - 1):.1%}")
see.check(f"Move to Waypoint toward the end effector ended by 'waypoint' after {len(near['rewards'])} of 8 steps,"
          f" the goal distance {distance:.3f} -> {near['goal_distance']:.3f} m",
          near["ended_by"] == "waypoint" and len(near["rewards"]) < 8
          and near["goal_distance"] <= c * distance + config.waypoint_reached + 1e-9)
see.check(f"the first option of Step 5 was cut by the safety radius after {len(first['rewards'])} of 8 steps",
          first["ended_by"] == "safety" and len(first["rewards"]) < 8)
if tuple(args.avoid_param) == (0.5, -0.5):
    see.check(f"the two Avoid parameters end differently: {outcomes}",
              sorted(outcomes.values()) == ["collision", "success"],
              "same radius, different tilt: the tilt decides whether the links clear the obstacle")
else:
    see.number(f"your Avoid parameter {tuple(args.avoid_param)}: {outcomes[first_name]} "
               f"(param (0, 0): {outcomes['avoid with param (0, 0)']})")
see.check(f"Move to Configuration asked for d = 1 ran {len(configuration_run['rewards'])} steps and ended by "
          f"{configuration_run['ended_by']!r}", len(configuration_run["rewards"]) > 1
          and configuration_run["ended_by"] in ("configuration", "success"),
          "it runs to its own termination, whatever d: the joints reached the target (or the goal was reached)")
see.check(f"with the swing blocked under the MPC it ended by 'stalled' after {len(stall['rewards'])} steps, no collision",
          stall["ended_by"] == "stalled" and stall["clearance"] > 0,
          f"no {STALL_PROGRESS} rad closer in {config.configuration_patience} steps: the arm hands back to the high level")
see.check(f"started with {short.max_steps - 40} steps left it ran {len(late['rewards'])}, its share "
          f"({config.configuration_time_share:g} of them)",
          late["ended_by"] == "duration" and len(late["rewards"]) == int(config.configuration_time_share * (short.max_steps - 40)),
          "leaving the rest of the episode for the reach")
see.check(f"with the initiation set the same late decision ran {OPTION_NAMES[refused['option']]}: the move needs "
          f"{need:.2f} s, more than its {budget:.2f} s", need > budget and refused["option"] == MOVE_TO_WAYPOINT,
          "a move it cannot finish is never started; the arm heads for the goal instead")
targets = np.array([v["target"] for v in sides.values()])
see.check(f"the four sides give {len({tuple(np.round(t, 2)) for t in targets})} different joint targets, each "
          f"putting the end effector on the goal (largest miss "
          f"{max(np.linalg.norm(get_stage('2d').link_points(t)[-1] - np.asarray(scenario.goal)) for t in targets):.1e} m)",
          len({tuple(np.round(t, 2)) for t in targets}) == 4
          and max(np.linalg.norm(get_stage("2d").link_points(t)[-1] - np.asarray(scenario.goal)) for t in targets) < 0.01)
see.number("everything here is deterministic: one scene, no sampling, so no spread to report")
see.exercise("the discount of eq. (6), --gamma 0.9.",
             f"with positive rewards R keeps between gamma^7 = {0.9 ** 7:.0%} and 100 % of the plain sum "
             f"(now {100 * (1 - trim):.0f} %), and gamma^8 = {0.9 ** 8:.2f} discounts the next state's value.",
             "python tutorials/03_options_and_smdp.py --gamma 0.9",
             "the Step 3 table and the middle panel of 03_options_and_smdp.png.")
see.exercise("the Avoid Obstacle parameter, e.g. --avoid-param -0.5 0.5 (tilt toward the other side).",
             "sketch the circle and the tangent first: does the tilt send the arm round the obstacle or into it?",
             "python tutorials/03_options_and_smdp.py --avoid-param -0.5 0.5",
             "Step 5's outcome line and 03_plan_1.gif.")
see.exercise("Move to Configuration's share of the time left (configuration_time_share 1.0 in the 2D standard preset -> 0.2) in training.",
             "a configuration change that needs more than a fifth of the remaining steps now ends by 'duration' "
             "half-way between two sides; the hybrid solves fewer walls.",
             "arl train --algo ppo-smdp-mpc --preset standard --set options.configuration_time_share=0.2 "
             f"--out {out / 'ex03_share'}",
             f"the option_share_move_to_configuration column of {out / 'ex03_share' / 'progress.csv'}, and "
             f"arl evaluate --controller ppo-smdp-mpc --checkpoint {out / 'ex03_share'} --suite suites/heldout_2d.json "
             "against the shipped checkpoint's walls.")
see.show()
