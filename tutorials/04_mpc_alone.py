"""Tutorial 04: the MPC alone, point model vs whole-arm model (paper section III-C, eq. 7).

Run:  python tutorials/04_mpc_alone.py [--quick] [--horizon H] [--margin M] [--out outputs/tutorials]

    min_{a_0..a_{H-1}}  sum_{t=0}^{H-1} c(s_t, a_t) + c_f(s_H)   s.t.  s_{t+1} = f(s_t, a_t)     (7)

In the paper the MPC is the hybrid controller's local layer, "activated for
precise positioning near the goal and for obstacle avoidance". Eq. (7) leaves
open what the state s is. This tutorial puts two answers side by side:

* ``mpc.model = "point"`` (shared/control/mpc.py): s is the end-effector POINT
  (position and velocity); the obstacles are kept away from that point, and
  the arm's links follow whatever damped least squares makes of the point's
  velocity command -- they are not in the model, so they can hit;
* ``mpc.model = "arm"`` (shared/control/arm_mpc.py, the default): s is the
  joint vector q, the input the joint rates; every link x obstacle pair is one
  linearised constraint d + n^T J_c (q_k - q_0) >= margin (distance, normal,
  the closest point's Jacobian), each obstacle predicted at constant velocity.

Steps:
1. the two models' settings;
2. one scene with an obstacle flying at the resting arm's middle link: what
   each model does (pictures, with the planned horizon);
3. greedy vs point model vs arm model on every scene kind, and for
   the point model's collisions, how far the end effector itself was;
4. the price: solve time per control step of both.

``--horizon`` and ``--margin`` change the arm model's H and obstacle margin
(the exercises at the end use them).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from arl.shared.control.config import ArmMPCConfig, point_mpc_config  # noqa: E402
from arl.shared.runs.evaluation import evaluate, run_episode  # noqa: E402
from arl.shared.runs.registry import make_controller  # noqa: E402
from arl.shared.task.env import ArmReachEnv  # noqa: E402
from arl.shared.task.suites import kind_suite  # noqa: E402
from arl.shared.viz.replay import save_replay  # noqa: E402
from arl.shared.world.stages import get_stage  # noqa: E402
from expected_output import WhatYouShouldSee, sample  # noqa: E402

KINDS = ("blocker", "crossing", "three-moving", "collision-course")


def ee_clearance(env: ArmReachEnv) -> float:
    """Distance (m) from the end effector's disc to the nearest obstacle surface (inf without obstacles)."""
    obstacles = env.world.obstacles
    if not len(obstacles.radii):
        return float("inf")
    gaps = np.linalg.norm(obstacles.positions - env.world.ee_position, axis=1) - obstacles.radii
    return float(gaps.min() - env.stage.link_radius)


def draw_episode(ax, trajectory, title, plans=(), arm_plans=(), collided=False):
    """Arm poses over time (faint to dark), obstacle paths, the EE path and the MPC's plans."""
    links, ee, obst = trajectory["links"], trajectory["ee"], trajectory["obstacles"]
    for t in np.linspace(0, len(links) - 1, min(len(links), 7)).astype(int):
        ax.plot(links[t][:, 0], links[t][:, 1], "-o", color="tab:blue", lw=2, ms=3,
                alpha=0.15 + 0.85 * t / max(len(links) - 1, 1))
    for j in range(obst.shape[1]):
        ax.plot(obst[:, j, 0], obst[:, j, 1], ":", color="tab:red", lw=1)
        for t in (0, len(obst) - 1):
            ax.add_patch(plt.Circle(obst[t, j], trajectory["radii"][j], color="tab:red",
                                    alpha=0.12 if t == 0 else 0.35))
    ax.plot(ee[:, 0], ee[:, 1], "-", color="black", lw=1.5, label="end effector")
    for k, plan in enumerate(plans):
        ax.plot(plan[:, 0], plan[:, 1], "-", color="tab:orange", lw=1.2, alpha=0.9,
                label="planned EE (H steps)" if k == 0 else None)
    for k, poses in enumerate(arm_plans):
        ax.plot(poses[:, 0], poses[:, 1], "--", color="tab:green", lw=1, alpha=0.8,
                label="planned arm at step H" if k == 0 else None)
    if collided:
        ax.plot(links[-1][:, 0], links[-1][:, 1], "-o", color="tab:red", lw=3, ms=4, label="arm at the collision")
    ax.plot(*trajectory["goal"], "*", color="tab:green", ms=14, label="goal")
    points = np.concatenate([links.reshape(-1, 2), obst.reshape(-1, 2), np.asarray(trajectory["goal"])[None]])
    centre = (points.min(axis=0) + points.max(axis=0)) / 2
    half = (points.max(axis=0) - points.min(axis=0)).max() / 2 + 0.15
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="lower left")


def outcome(episode) -> str:
    return "success" if episode["success"] else ("collision" if episode["collided"] else "timeout")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 scenes per kind instead of 10")
    parser.add_argument("--horizon", type=int, help="the arm model's horizon H (default: ArmMPCConfig's)")
    parser.add_argument("--margin", type=float, help="the arm model's obstacle margin in m (default: ArmMPCConfig's)")
    parser.add_argument("--out", default="outputs/tutorials")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    spec = get_stage("2d")
    see = WhatYouShouldSee()
    changed = args.horizon is not None or args.margin is not None

    print("Step 1. Two models for the state s of eq. (7).")
    arm_cfg, point_cfg = ArmMPCConfig(), point_mpc_config()
    if args.horizon is not None:
        arm_cfg = replace(arm_cfg, horizon=args.horizon)
    if args.margin is not None:
        arm_cfg = replace(arm_cfg, obstacle_margin=args.margin)
    print(f"  arm   (default): joint rates of the {spec.n_joints}-joint arm over H = {arm_cfg.horizon} steps of "
          f"{arm_cfg.dt} s; every link x obstacle distance >= {arm_cfg.obstacle_margin} m, linearised at the")
    print("                   current joints; joint limits, joint-rate limits, the EE speed limit; slack with an")
    print("                   L1 penalty so the QP is always feasible (shared/control/arm_mpc.py)")
    print(f"  point          : the EE point as a {point_cfg.point_dynamics}; each obstacle inflated by "
          f"{point_cfg.obstacle_margin} m + the link half-thickness")
    print("                   around that point only; the links follow damped least squares (shared/control/mpc.py)")

    env = ArmReachEnv("2d")
    course = kind_suite("2d", ["collision-course"], per_kind=1, seed=2, distribution="narrow")[0]
    print(f"\nStep 2. Scene {course.name}: the arm starts at rest and a disc flies at one of its links.")
    pictures = {}
    for name, cfg in (("point", point_cfg), ("arm", arm_cfg)):
        controller = make_controller("mpc", 2, config=cfg)
        plans, arm_plans = [], []

        def keep_plan(info, controller=controller, plans=plans, arm_plans=arm_plans):
            last = controller.env_mpc.last
            if len(plans) < 12 and controller.env_mpc.steps % 6 == 1:
                plans.append(np.asarray(last.predicted))
                if hasattr(last, "predicted_joints"):  # the arm model plans every joint: draw its pose at H
                    arm_plans.append(spec.link_points(last.predicted_joints[-1]))

        episode, trajectory = run_episode(env, controller, course, record=True, step_hook=keep_plan)
        pictures[name] = (episode, trajectory, plans, arm_plans)
        replay = save_replay(trajectory, out / f"04_{name}_model_{course.name}.gif",
                             title=f"{name} model on {course.name}: {outcome(episode)}")
        print(f"  {name:5s} model: {outcome(episode)} after {episode['steps']} steps, "
              f"min clearance {episode['min_clearance']:+.3f} m; replay: {replay}")
    print("  The point model sees the disc only when it comes near the END EFFECTOR; the link it flies at is not")
    print("  in its model. The arm model has a constraint for that link and moves it out of the way.")

    per_kind = 3 if args.quick else 10
    suite = kind_suite("2d", KINDS, per_kind=per_kind, seed=0, max_steps=300, distribution="narrow")
    print(f"\nStep 3. Greedy vs point vs arm on {len(suite)} scenes ({per_kind} per kind: {', '.join(KINDS)}).")
    results, controllers = {}, {}
    for name, make in (("greedy", lambda: make_controller("greedy", 2)),
                       ("point", lambda: make_controller("mpc", 2, config=point_cfg)),
                       ("arm", lambda: make_controller("mpc", 2, config=arm_cfg))):
        controllers[name] = make()
        results[name] = evaluate(controllers[name], suite, stage="2d")
    print(f"  {'kind':18s}" + "".join(f"{name:>22s}" for name in results))
    print(f"  {'':18s}" + "".join(f"{'success / collisions':>22s}" for _ in results))
    for kind in KINDS:
        cells = []
        for name in results:
            group = results[name]["groups"][kind]
            cells.append(f"{100 * group['success_rate']:5.0f} % / {100 * group['collision_rate']:3.0f} %")
        print(f"  {kind:18s}" + "".join(f"{c:>22s}" for c in cells))
    link_hits, collisions, link_example = 0, 0, None
    for scenario, episode in zip(suite, results["point"]["episodes"]):
        if not episode["collided"]:
            continue
        collisions += 1
        _, trajectory = run_episode(env, controllers["point"], scenario, record=True)
        if ee_clearance(env) > 0:
            link_hits += 1
            link_example = link_example or (scenario, trajectory)
    print(f"  {link_hits} of the point model's {collisions} collisions were links, with the end effector clear:")
    print("  the point model keeps its point out of the obstacles, which is all it models.")

    print("\nStep 4. The price of the whole arm: solve time per control step (median / 95th percentile).")
    times = {name: np.asarray(controllers[name].env_mpc.solve_ms) for name in ("point", "arm")}
    for name, ms in times.items():
        print(f"  {name:5s}: {np.median(ms):.2f} / {np.percentile(ms, 95):.2f} ms over {ms.size} steps")
    print("  The arm model's QP is bigger (joint rates x horizon, one row per link x obstacle x step) yet not slower:")
    print("  CVXPY canonicalises it once and each step only rewrites OSQP's data in place; the point model goes")
    print("  through problem.solve every step (python -m arl.bench.bench_mpc compares both with raw OSQP).")

    fig, axes = plt.subplots(1, 3, figsize=(17, 5.8))
    for ax, name in zip(axes[:2], ("point", "arm")):
        episode, trajectory, plans, arm_plans = pictures[name]
        draw_episode(ax, trajectory, f"{name} model on {course.name}: {outcome(episode)}", plans=plans,
                     arm_plans=arm_plans, collided=episode["collided"])
    if link_example is not None:
        scenario, trajectory = link_example
        draw_episode(axes[2], trajectory, f"point model on {scenario.name}: a link hits, the EE is clear",
                     collided=True)
    else:
        axes[2].set_axis_off()
    fig.tight_layout()
    picture = out / "04_mpc_point_vs_arm.png"
    fig.savefig(picture, dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name, colour in (("point", "tab:purple"), ("arm", "tab:green")):
        ax.hist(times[name], bins=40, range=(0, np.percentile(np.concatenate(list(times.values())), 99)),
                color=colour, alpha=0.6, label=f"{name} model (median {np.median(times[name]):.2f} ms)")
    ax.set_xlabel("solve time per control step (ms)")
    ax.set_ylabel("MPC steps")
    ax.set_title("eq. (7) solve times on the suite of step 3")
    ax.legend()
    fig.tight_layout()
    timing = out / "04_mpc_solve_times.png"
    fig.savefig(timing, dpi=110)
    plt.close(fig)
    env.close()
    print(f"\nPictures: {picture}, {timing}")

    point_2, arm_2 = pictures["point"][0], pictures["arm"][0]

    def check(text, holds, meaning=""):  # the defaults' claims; other settings only report them
        return see.number(f"{text} ({'holds' if holds else 'does not hold'})", meaning) if changed else \
            see.check(text, holds, meaning)
    if changed:
        see.number(f"your arm model: horizon {arm_cfg.horizon}, obstacle margin {arm_cfg.obstacle_margin} m "
                   "(the claims below are reported, not checked, for settings other than the defaults)")
    check(f"{course.name}: the point model ends in a {outcome(point_2)}, the arm model in a {outcome(arm_2)}",
          point_2["collided"] and not arm_2["collided"],
          "the disc flies at a link, not at the end effector: only the arm model has a constraint for it")
    n = len(suite)
    for name in results:
        episodes = results[name]["episodes"]
        k = sum(e["success"] for e in episodes)
        c = sum(e["collided"] for e in episodes)
        see.number(f"{name}: success {sample(k, n)}; {c} collision(s)")
    if collisions:
        check(f"all {collisions} of the point model's collisions were links, with the end effector clear "
              f"({link_hits} of {collisions})", link_hits == collisions,
              "the point model keeps its point out of the obstacles, which is all it models")
    arm_collisions = sum(e["collided"] for e in results["arm"]["episodes"])
    arm_timeouts = sum(outcome(e) == "timeout" for e in results["arm"]["episodes"])
    check(f"the arm model keeps every link clear on all {n} scenes ({arm_collisions} collisions)", arm_collisions == 0,
          (f"its {arm_timeouts} timeout(s) are stalls in front of an obstacle: a local minimum of the short horizon "
           "that only planning (the learned high level) gets out of") if arm_timeouts else
          "and it reached every goal")
    see.noise(f"{per_kind} scenes per kind: one episode = {100 / per_kind:.3g} % of a kind's success; the per-kind "
              "table shows which kinds fail, not rates to compare closely")
    med = {name: float(np.median(ms)) for name, ms in times.items()}
    see.number(f"median solve time per step: point {med['point']:.2f} ms, arm {med['arm']:.2f} ms: the arm model is "
               f"{'faster' if med['arm'] < med['point'] else 'slower'} by {max(med.values()) / min(med.values()):.1f}x",
               "wall-clock on a shared machine: compare the ratio, not the milliseconds")
    see.exercise("the arm model's obstacle margin, to 0 m (--margin 0).",
                 "the plan may now touch the obstacles, and touching already counts as a collision (the "
                 "constraint is also only linearised): how many of the 12 scenes still succeed?",
                 "python tutorials/04_mpc_alone.py --quick --margin 0",
                 "the arm column of Step 3 and its collision count in the block.")
    see.exercise("the arm model's horizon, to 3 steps (--horizon 3: 0.15 s of look-ahead).",
                 "a shorter look-ahead sees less of the way round an obstacle: more stalls (timeouts), perhaps a "
                 "collision with a fast obstacle, and shorter solve times.",
                 "python tutorials/04_mpc_alone.py --quick --horizon 3",
                 "Step 3's arm column and Step 4's solve times against the default run.")
    see.exercise("the scenes: the arm model alone on 8 built-in scenes, recorded.",
                 "no collisions; any failure is a timeout in front of an obstacle.",
                 "arl evaluate --controller mpc --episodes 8 --record outputs/ex04",
                 "the GIFs in outputs/ex04/ (the arm's colour marks the MPC layer).")
    see.show()


if __name__ == "__main__":
    main()
