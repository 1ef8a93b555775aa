"""Tutorial 04: the MPC alone steering the end effector among obstacles (paper section IV-D, eq. 7).

Run:  python tutorials/04_mpc_alone.py [--quick] [--out outputs/tutorials]

    min_{a_0..a_{H-1}}  sum_{t=0}^{H-1} c(s_t, a_t) + c_f(s_H)   s.t.  s_{t+1} = f(s_t, a_t)     (7)

In the paper the MPC is the hybrid controller's local layer, "activated for
precise positioning near the goal and for obstacle avoidance". Before mixing
it with a policy, look at it on its own (the ``mpc`` baseline, which the
paper does not report):
1. what it is here: a point model of the end effector, horizon H = 10, every
   obstacle predicted at constant velocity and linearised into a half-space,
   a QP solved by OSQP every control step (shared/mpc.py);
2. one scenario with moving obstacles, greedy (straight line) vs the MPC, with
   the MPC's planned horizon drawn every few steps (receding horizon);
3. the suite: greedy vs MPC on every difficulty level, and what the MPC's
   collisions are -- it plans for the end-effector POINT, so the links behind
   it can still hit an obstacle (shared/hybrid.py says so); that is the gap
   the RL policy is meant to cover;
4. solve time per step: is eq. (7) cheap enough for a 20 Hz control loop?
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from shared.runs.evaluation import evaluate, format_summary_table, run_episode  # noqa: E402
from shared.runs.registry import make_controller  # noqa: E402
from shared.task.env import ArmReachEnv  # noqa: E402
from shared.task.suites import default_suite  # noqa: E402


def ee_clearance(env: ArmReachEnv) -> float:
    """Distance (m) from the end effector's disc to the nearest obstacle surface (inf without obstacles)."""
    obstacles = env.world.obstacles
    if not len(obstacles.radii):
        return float("inf")
    gaps = np.linalg.norm(obstacles.positions - env.world.ee_position, axis=1) - obstacles.radii
    return float(gaps.min() - env.stage.link_radius)


def draw_episode(ax, trajectory, title, plans=(), collided=False):
    links, ee, obst = trajectory["links"], trajectory["ee"], trajectory["obstacles"]
    for t in np.linspace(0, len(links) - 1, min(len(links), 6)).astype(int):
        ax.plot(links[t][:, 0], links[t][:, 1], "-o", color="tab:blue", lw=2, ms=3,
                alpha=0.15 + 0.85 * t / max(len(links) - 1, 1))
    for j in range(obst.shape[1]):
        ax.plot(obst[:, j, 0], obst[:, j, 1], ":", color="tab:red", lw=1)
        ax.add_patch(plt.Circle(obst[-1, j], trajectory["radii"][j], color="tab:red", alpha=0.3))
    ax.plot(ee[:, 0], ee[:, 1], "-", color="black", lw=1.5, label="end effector")
    for k, plan in enumerate(plans):
        ax.plot(plan[:, 0], plan[:, 1], "-", color="tab:orange", lw=1, alpha=0.8,
                label="MPC plan (H = 10)" if k == 0 else None)
    if collided:
        ax.plot(links[-1][:, 0], links[-1][:, 1], "-o", color="tab:red", lw=3, ms=4, label="arm at the collision")
    ax.plot(*trajectory["goal"], "*", color="tab:green", ms=14, label="goal")
    # zoom on what moved (the workspace is 2.6 m wide; the action is in a corner of it)
    points = np.concatenate([links.reshape(-1, 2), obst.reshape(-1, 2), np.asarray(trajectory["goal"])[None]])
    centre = (points.min(axis=0) + points.max(axis=0)) / 2
    half = (points.max(axis=0) - points.min(axis=0)).max() / 2 + 0.15
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="lower left")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="5 scenarios per level instead of 10")
    parser.add_argument("--out", default="outputs/tutorials")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    print("Step 1. The MPC controller (shared/mpc.py, set up for the arm in shared/hybrid.py).")
    mpc = make_controller("mpc", 2)
    cfg = mpc.env_mpc.base_config
    print(f"  model {cfg.model} (state: EE position and velocity, input: acceleration), horizon H = {cfg.horizon},")
    print(f"  dt = {cfg.dt} s; stage cost c = q ||p - p_goal||^2 + r ||a||^2 + smoothness (q = {cfg.q_track});")
    print("  terminal cost c_f from the Riccati equation; speed, acceleration and workspace limits;")
    print(f"  each obstacle predicted at constant velocity, inflated by {cfg.obstacle_margin} m plus the link")
    print("  half-thickness, and linearised into a half-space so that eq. (7) stays a QP (OSQP).")

    suite = default_suite("2d", per_level=10, seed=0)
    by_name = {s.name: s for s in suite}
    env = ArmReachEnv("2d")
    greedy = make_controller("greedy", 2)

    print("\nStep 2. Scenario moving-06 (two moving obstacles): greedy drives straight, the MPC plans.")
    scenario = by_name["moving-06"]
    episode_g, traj_g = run_episode(env, greedy, scenario, record=True)
    plans, times, active = [], [], []

    def keep_plan(info):
        last = mpc.env_mpc.last
        times.append(last.solve_ms)
        active.append(last.active_obstacles)
        if len(times) % 6 == 1:
            plans.append(last.predicted.copy())

    episode_m, traj_m = run_episode(env, mpc, scenario, record=True, step_hook=keep_plan)
    for name, ep in (("greedy", episode_g), ("mpc", episode_m)):
        outcome = "reached the goal" if ep["success"] else ("collided" if ep["collided"] else "timed out")
        print(f"  {name:6s} {outcome} after {ep['steps']} steps, min clearance {ep['min_clearance']:+.3f} m")
    print("  Only the first planned input is applied; the plan is redone at the next step from the")
    print("  measured state (the orange lines are plans made at different steps).")

    episodes = 5 if args.quick else 10
    small = [s for s in suite if int(s.name.rsplit("-", 1)[1]) <= episodes]
    print(f"\nStep 3. Greedy vs MPC on {len(small)} scenarios ({episodes} per level: open, static, moving, fast).")
    results = {}
    for name, controller in (("greedy", greedy), ("mpc", mpc)):
        results[name] = evaluate(controller, small, stage="2d")  # resets the MPC's solve-time log first
        print(format_summary_table(results[name], f"\n  {name}"))
    all_ms = np.asarray(mpc.env_mpc.solve_ms)  # the suite's MPC steps only
    print("\n  Why does the MPC still collide? For every MPC episode that ended in a collision, how far was")
    print("  the end effector itself from the obstacle when the arm touched it?")
    link_hits, link_example = 0, None
    collisions = [s for s, e in zip(small, results["mpc"]["episodes"]) if e["collided"]]
    for s in collisions:
        episode, trajectory = run_episode(env, mpc, s, record=True)
        gap = ee_clearance(env)
        link_hits += gap > 0
        if gap > 0 and link_example is None:
            link_example = (s, trajectory)
        print(f"    {s.name}: end effector {gap:+.3f} m from the obstacle -> "
              + ("a link behind it hit" if gap > 0 else "the end effector hit"))
    print(f"  {link_hits} of {len(collisions)} MPC collisions were links, with the end effector clear: the MPC")
    print("  keeps its point out of the obstacles (that is all eq. (7) models); the rest of the arm is the")
    print("  RL policy's job in the hybrid controller (tutorial 05-06).")

    print("\nStep 4. Solve time of eq. (7) per control step.")
    print(f"  {all_ms.size} MPC steps of step 3: median {np.median(all_ms):.2f} ms, "
          f"95th percentile {np.percentile(all_ms, 95):.2f} ms, max {all_ms.max():.1f} ms")
    print(f"  The control period is {env.world.control_period * 1000:.0f} ms, so the MPC uses a small part of it")
    print("  (rare slow steps: the first solves of a process, or a busy machine). The first solve (step 2) compiled the cvxpy")
    print(f"  problem: {times[0]:.0f} ms; after that cvxpy's DPP only maps new parameters into the built problem")
    print("  (ANCHORS.md: ~2.5 ms per step, of which the raw OSQP solve is ~0.3 ms).")

    fig, axes = plt.subplots(1, 3, figsize=(16, 5.5))
    draw_episode(axes[0], traj_g, f"greedy on {scenario.name}: "
                 + ("success" if episode_g["success"] else "collision"), collided=episode_g["collided"])
    draw_episode(axes[1], traj_m, f"MPC on {scenario.name}: " + ("success" if episode_m["success"] else "collision"),
                 plans=plans, collided=episode_m["collided"])
    if link_example is not None:
        s, trajectory = link_example
        draw_episode(axes[2], trajectory, f"MPC on {s.name}: a link hits, the end effector is clear",
                     collided=True)
    else:
        axes[2].set_axis_off()
    fig.tight_layout()
    picture = out / "04_mpc_trajectories.png"
    fig.savefig(picture, dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    axes[0].hist(all_ms, bins=40, color="tab:purple", alpha=0.8)
    for q, style in ((50, "-"), (95, "--")):
        axes[0].axvline(np.percentile(all_ms, q), color="black", linestyle=style, label=f"{q}th percentile")
    axes[0].set_xlabel("solve time per control step (ms)")
    axes[0].set_ylabel("MPC steps")
    axes[0].set_title(f"eq. (7) solve times over {len(small)} scenarios")
    axes[0].legend()
    axes[1].plot(times, "-o", ms=3, color="tab:purple", label="solve time (ms)")
    axes[1].set_xlabel(f"control step in {scenario.name}")
    axes[1].set_ylabel("ms")
    ax2 = axes[1].twinx()
    ax2.step(range(len(active)), active, where="mid", color="tab:red", alpha=0.6, label="active obstacle constraints")
    ax2.set_ylabel("active obstacle constraints")
    ax2.set_yticks(range(max(active) + 2 if active else 2))
    axes[1].set_title("one episode: the first solve compiles, constraints cost little")
    axes[1].legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    timing = out / "04_mpc_solve_times.png"
    fig.savefig(timing, dpi=110)
    plt.close(fig)
    env.close()
    print(f"\nPictures: {picture}, {timing}")


if __name__ == "__main__":
    main()
