"""Tutorial 03: options (macro-actions) and the SMDP by hand (paper sections III-A and IV-C, eqs. 5-6).

Run:  python tutorials/03_options_and_smdp.py [--quick] [--out outputs/tutorials]

The SMDP agent does not pick a velocity every 0.05 s. It picks a macro-action
(an *option*: Move to Waypoint or Avoid Obstacle), its parameter and a
duration d; a low-level controller then runs it for up to d primitive steps,
and the agent sees ONE transition whose reward is

    R(s, a, d, s') = sum_{i=0}^{d-1} gamma^i r(s_i, a)                      (6)

Here you play the agent yourself:
1. the wrapper's action vector [o, param_x, param_y, d];
2. one macro-action run step by step with the executor, eq. (6) computed by
   hand, and the same macro-action through ``OptionsWrapper`` (same number);
3. R for every duration d = 1..8 beside the plain sum, and gamma^d, the
   discount of the next state's value in SMDP GAE;
4. a macro-action cut short: an obstacle entering the safety radius ends the
   option early (the rolling-horizon re-evaluation), then Avoid Obstacle and
   Move to Waypoint finish the reach -- or, with another parameter, crash.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from shared.control.options import OPTION_NAMES, OptionExecutor, OptionsConfig, OptionsWrapper  # noqa: E402
from shared.rl.smdp import smdp_return  # noqa: E402
from shared.task.env import ArmReachEnv  # noqa: E402
from shared.task.scenario import ObstacleSpec  # noqa: E402
from shared.task.suites import generate_suite  # noqa: E402
from shared.world.stages import get_stage  # noqa: E402

GAMMA = 0.99  # PPO's gamma; training ties eq. (6)'s gamma to it (shared.runs.training.options_for)


def run_macro_action(env: ArmReachEnv, executor: OptionExecutor, decision) -> dict:
    """One macro-action, primitive step by primitive step: what OptionsWrapper.step does inside."""
    executor.begin(env, decision)
    rewards, path, waypoints = [], [env.world.ee_position.copy()], []
    done = False
    while True:
        action = executor.action(env)
        waypoints.append(executor.waypoint.copy())
        _, reward, terminated, truncated, info = env.step(action)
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
            "arm": env.world.link_points().copy(), "option": executor.option}


def blocked_scenario():
    """An open-level reach with one static obstacle put on the straight line to the goal."""
    base = generate_suite("2d", 0, 1, seed=3)[0].resolved()
    ee0 = get_stage("2d").link_points(np.asarray(base.start_joints))[-1]
    centre = ee0 + 0.65 * (np.asarray(base.goal) - ee0)
    return replace(base, name="blocked-01", obstacles=(ObstacleSpec(tuple(map(float, centre)), 0.06, (0.0, 0.0)),))


def play(env, executor, scenario, plan):
    """Reset on ``scenario`` and run the macro-actions of ``plan`` (then keep moving to the goal)."""
    env.reset(seed=scenario.seed, options={"scenario": scenario})
    log = []
    for decision in plan + [[0, 0.0, 0.0, 8]] * 10:
        step = run_macro_action(env, executor, decision)
        log.append(step)
        if step["done"]:
            break
    return log


def describe(log) -> str:
    return ", ".join(f"{OPTION_NAMES[s['option']]} ran {len(s['rewards'])} ({s['ended_by']})" for s in log)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="(this tutorial is always quick)")
    parser.add_argument("--out", default="outputs/tutorials")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config = OptionsConfig(gamma=GAMMA)

    print("Step 1. Wrap the 2D env so that one step() is one macro-action (section III-A: the action")
    print("        space is {Move to Waypoint, Avoid Obstacle}, each temporally extended).")
    wrapped = OptionsWrapper(ArmReachEnv("2d"), config)
    print(f"  action space {wrapped.action_space}: [option o, param_x, param_y, duration d]")
    print(f"  o rounds to 0 = {OPTION_NAMES[0]}, 1 = {OPTION_NAMES[1]}; d rounds to 1..{config.max_duration}.")
    print(f"  Move to Waypoint steers to goal + param * {config.waypoint_scale} m; param 0 means the goal itself.")

    print("\nStep 2. Run 'Move to Waypoint, param 0, d = 8' by hand and apply eq. (6) to its rewards.")
    scenario = generate_suite("2d", 0, 1, seed=1)[0]
    env = ArmReachEnv("2d")
    executor = OptionExecutor(config, 2)
    env.reset(seed=scenario.seed, options={"scenario": scenario})
    by_hand = run_macro_action(env, executor, [0, 0.0, 0.0, 8])
    rewards = by_hand["rewards"]
    for i, r in enumerate(rewards):
        print(f"  i={i}  r_i = {r:+8.3f}   gamma^i r_i = {GAMMA ** i * r:+8.3f}")
    R = smdp_return(rewards, GAMMA)
    print(f"  eq. (6): R = {R:.4f}   (plain sum {sum(rewards):.4f}; ended by {by_hand['ended_by']!r})")
    wrapped.reset(seed=scenario.seed, options={"scenario": scenario})
    _, R_wrapper, _, _, info = wrapped.step(np.array([0, 0.0, 0.0, 8]))
    print(f"  OptionsWrapper.step returns reward {R_wrapper:.4f}, info['duration'] = {info['duration']}, "
          f"info['undiscounted_reward'] = {info['undiscounted_reward']:.4f}")
    assert abs(R - R_wrapper) < 1e-9, "the wrapper computes exactly eq. (6)"

    print("\nStep 3. The same start, every duration d = 1..8. What does the discount change?")
    print("   d   plain sum   eq.(6) R   gamma^d (next value's discount in SMDP GAE)")
    table = []
    for d in range(1, config.max_duration + 1):
        env.reset(seed=scenario.seed, options={"scenario": scenario})
        rs = run_macro_action(env, executor, [0, 0.0, 0.0, d])["rewards"]
        table.append((d, sum(rs), smdp_return(rs, GAMMA), GAMMA ** len(rs)))
        print(f"  {d:2d}   {sum(rs):9.3f}  {table[-1][2]:9.3f}   {GAMMA ** len(rs):.4f}")
    print("  With gamma 0.99 and d <= 8 eq. (6) trims R by under 8 %; the bigger effect of a long")
    print("  macro-action is gamma^d on the next state's value (shared/smdp.py: smdp_gae), and one")
    print("  decision replacing d -- fewer, longer decisions is the point of temporal abstraction.")

    print("\nStep 4. A macro-action cut short. An obstacle sits on the straight line to the goal.")
    blocked = blocked_scenario()
    print(f"  Options end early when the arm's clearance falls below safety_radius = {config.safety_radius} m")
    print("  (having started outside it): the agent re-decides instead of driving on blindly.")
    plans = {"avoid with param (0.5, -0.5)": [[0, 0.0, 0.0, 8], [1, 0.5, -0.5, 4], [1, 0.5, -0.5, 4]],
             "avoid with param (0, 0)": [[0, 0.0, 0.0, 8], [1, 0.0, 0.0, 4], [1, 0.0, 0.0, 4]]}
    logs = {}
    for name, plan in plans.items():
        logs[name] = play(env, executor, blocked, plan)
        outcome = logs[name][-1]["ended_by"]
        print(f"  {name}: {describe(logs[name])} -> {outcome}")
    first = logs["avoid with param (0.5, -0.5)"][0]
    assert first["ended_by"] == "safety" and len(first["rewards"]) < 8, "the safety radius ends the option early"
    print("  The first Move to Waypoint asked for 8 steps and ran "
          f"{len(first['rewards'])}: the arm's clearance fell to {first['clearance']:.3f} m.")
    if first["ee_clearance"] - first["clearance"] > 1e-3:
        print(f"  The end effector itself was {first['ee_clearance']:.3f} m clear: clearance counts every link.")
    else:
        print("  Here the end effector is the arm's closest point; clearance counts every link, though.")
    for name, log in logs.items():
        last = log[-1]
        if last["ended_by"] == "collision":
            who = "the end effector's own link" if last["ee_clearance"] <= 0.0 else "a link behind the end effector"
            print(f"  {name}: at the collision the end effector was {last['ee_clearance']:+.3f} m from the obstacle,")
            print(f"  so {who} touched it.")
    print("  Which Avoid parameter works depends on the state: the orbit radius and side decide whether")
    print("  the arm clears the obstacle. Choosing option, parameter and duration per state is exactly")
    print("  what the SMDP agent learns (eq. 5: pi(a, d | s) = pi_a(a | s) pi_d(d | s)).")
    env.close()
    wrapped.close()

    fig, axes = plt.subplots(1, 3, figsize=(16, 5))
    ax = axes[0]
    i = np.arange(len(rewards))
    ax.bar(i - 0.2, rewards, width=0.4, label="r_i (per step)")
    ax.bar(i + 0.2, GAMMA ** i * np.asarray(rewards), width=0.4, label="gamma^i r_i")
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
    obstacle = blocked.obstacles[0]
    ax.add_patch(plt.Circle(obstacle.position, obstacle.radius, color="tab:red", alpha=0.35))
    ring = obstacle.radius + get_stage("2d").link_radius + config.safety_radius
    ax.add_patch(plt.Circle(obstacle.position, ring, color="tab:red", fill=False, linestyle="--",
                            label="safety radius (+ link half-thickness)"))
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
    fig.tight_layout()
    path = out / "03_options_and_smdp.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"\nPicture: {path}")


if __name__ == "__main__":
    main()
