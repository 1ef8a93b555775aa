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
# # Tutorial 04: the MPC of eq. (7) on its own, written out, solved by hand, point model against whole arm
#
# Paper sections III-C and IV-D.
# `python tutorials/04_mpc_alone.py [--quick] [--horizon H] [--margin M] [--out DIR]`
#
#     min_{a_0..a_{H-1}}  sum_{t=0}^{H-1} c(s_t, a_t) + c_f(s_H)   s.t.  s_{t+1} = f(s_t, a_t)     (7)
#
# The paper gives eq. (7) in this general form. The toolkit's default (`mpc.model = "arm"`,
# `shared/control/arm_mpc.py`) takes the joint vector q as the state and the joint rates
# qdot as the input a, and writes c, c_f and the constraints as follows
# (`arm_mpc_objective`), with dq_k = q_k - q_0, J the end-effector Jacobian at q_0 and
# e = p_ref - p_0:
#
#     min  sum_{k=1}^{H-1} q_track ||J dq_k - e||^2                        tracking   c(s, a)
#        + P_H ||J dq_H - e||^2                                            terminal   c_f(s_H)
#        + joint_effort sum_k ||qdot_k||^2 + joint_smooth sum_k ||qdot_k - qdot_{k-1}||^2
#        + slack_penalty sum_s sigma_s                                     exact L1 penalty
#     s.t. dq_{k+1} = dq_k + dt qdot_k                                     the model f
#          q_low <= q_0 + dq_k <= q_high,  |qdot_k| <= rate limits,  |D J qdot_0| <= speed limit
#          d_s + n_s^T J_s dq_k + sigma_s >= margin,  sigma_s >= 0         every link x obstacle pair s
#
# P_H is the Riccati cost-to-go of the end effector as a single integrator with the same
# weights: the solution P of the discrete algebraic Riccati equation (python-control's
# `dare`). Steps:
#
# 1. the weights and limits of the default, and P_H by hand against `dare`;
# 2. a one-joint arm, one step of horizon: the QP solved by hand (a parabola clipped to an
#    interval) against the toolkit's `ArmMPC`;
# 3. a disc flying at the resting arm's middle link: the end-effector *point* model
#    (`shared/control/mpc.py`, the links left to damped least squares) against the arm model;
# 4. greedy, point and arm models on every scene kind;
# 5. the price: solve time per control step.

# %%
from dataclasses import replace

import matplotlib

matplotlib.use("Agg")
import control  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from arl.shared.control.arm_mpc import arm_terminal_weight  # noqa: E402
from arl.shared.control.config import ArmMPCConfig, point_mpc_config  # noqa: E402
from arl.shared.control.mpc_model import point_model, riccati_terminal_weight  # noqa: E402
from arl.shared.runs.evaluation import evaluate, run_episode  # noqa: E402
from arl.shared.runs.registry import make_controller  # noqa: E402
from arl.shared.task.env import ArmReachEnv  # noqa: E402
from arl.shared.task.suites import kind_suite  # noqa: E402
from arl.shared.viz.replay import save_replay  # noqa: E402
from arl.shared.world.stages import get_stage  # noqa: E402
from by_hand import OneLinkProblem, one_link_mpc_by_hand, one_link_mpc_toolkit, riccati_scalar  # noqa: E402
from expected_output import WhatYouShouldSee, sample  # noqa: E402
from tutorial_setup import arguments, parser, show  # noqa: E402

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


cli = parser("Tutorial 04: the MPC of eq. (7) alone, point model vs whole-arm model (paper sections III-C, IV-D).")
cli.add_argument("--horizon", type=int, help="the arm model's horizon H (default: ArmMPCConfig's)")
cli.add_argument("--margin", type=float, help="the arm model's obstacle margin in m (default: ArmMPCConfig's)")
args = arguments(cli)
out = args.out
spec = get_stage("2d")
see = WhatYouShouldSee()
changed = args.horizon is not None or args.margin is not None
arm_cfg, point_cfg = ArmMPCConfig(), point_mpc_config()
if args.horizon is not None:
    arm_cfg = replace(arm_cfg, horizon=args.horizon)
if args.margin is not None:
    arm_cfg = replace(arm_cfg, obstacle_margin=args.margin)

# %% [markdown]
# ## Step 1. Eq. (7)'s weights and limits, and the Riccati terminal weight by hand
# For one axis of a single integrator x_{k+1} = x_k + dt u_k with stage cost
# q x^2 + r u^2, the DARE `P = P - P^2 dt^2 / (r + dt^2 P) + q` is the quadratic
# `dt^2 P^2 - q dt^2 P - q r = 0`; its positive root is P_H.

# %%
for name in ("horizon", "dt", "q_track", "joint_effort", "joint_smooth", "terminal_scale", "obstacle_margin",
             "slack_penalty", "speed_limit", "speed_constraint", "link_pairs"):
    print(f"  {name:<17} {getattr(arm_cfg, name)}")
q, r, dt = arm_cfg.q_track, arm_cfg.joint_effort, arm_cfg.dt
p_by_hand = riccati_scalar(q, r, dt)
ad, bd = point_model("single_integrator", 2, dt)
p_dare = np.asarray(control.dare(ad, bd, q * np.eye(2), r * np.eye(2))[0])
p_toolkit = arm_terminal_weight(arm_cfg, 2)
print(f"P_H by hand: (q dt^2 + sqrt(q^2 dt^4 + 4 dt^2 q r)) / (2 dt^2) = ({q:g} x {dt:g}^2 + sqrt(...)) / "
      f"(2 x {dt:g}^2) = {p_by_hand:.6f}")
print(f"control.dare on the 2D single integrator: P = {np.round(p_dare, 6).tolist()} (P_H times the identity)")
print(f"riccati_terminal_weight: {riccati_terminal_weight(ad, bd, q * np.eye(2), r * np.eye(2))[0, 0]:.6f}; "
      f"arm_terminal_weight (what ArmMPC uses): {p_toolkit:.6f}")
print(f"The terminal cost weighs the end point {p_by_hand / q:.2f} times as much as one tracking step: the cost of "
      "the infinite-horizon LQR that would follow the horizon.")

# %% [markdown]
# ## Step 2. One joint, one step of horizon, solved by hand
# A single link of length L turning about the origin: p_ee = L (cos q, sin q), J = L (-sin q,
# cos q). With H = 1 the tracking sum is empty; with no obstacle there is no slack. With
# u = qdot_0 the objective is a parabola, f(u) = P_H ||dt J u - e||^2 + w_e u^2 + w_s (u - qdot_prev)^2,
# whose minimum is u* = (P_H dt J.e + w_s qdot_prev) / (P_H dt^2 |J|^2 + w_e + w_s); the
# constraints are bounds on u (the rate limit, the speed polytope rows), so the solution is u*
# clipped to them.

# %%
hand_cases = {}
tight = replace(arm_cfg, solver_options={"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 100000})
for label, problem in (("near reference", OneLinkProblem()),
                       ("far reference", OneLinkProblem(reference=(-0.3, 0.4), previous_rate=0.3))):
    hand = one_link_mpc_by_hand(problem, arm_cfg)
    toolkit = one_link_mpc_toolkit(problem, arm_cfg)
    toolkit_tight = one_link_mpc_toolkit(problem, tight)
    hand_cases[label] = (hand, toolkit, toolkit_tight)
    print(f"{label}: q_0 = {problem.angle} rad, p_0 = {np.round(problem.ee(), 4).tolist()}, p_ref = "
          f"{list(problem.reference)}, qdot_prev = {problem.previous_rate}")
    print(f"  J = {np.round(hand['j'], 4).tolist()}, e = {np.round(hand['e'], 4).tolist()}")
    print(f"  u* = ({hand['P_H']:.4f} x {dt:g} x {float(hand['j'] @ hand['e']):.4f} + {arm_cfg.joint_smooth:g} x "
          f"{problem.previous_rate:g}) / ({hand['P_H']:.4f} x {dt:g}^2 x {float(hand['j'] @ hand['j']):.4f} + "
          f"{arm_cfg.joint_effort:g} + {arm_cfg.joint_smooth:g}) = {hand['numerator']:.5f} / "
          f"{hand['denominator']:.5f} = {hand['unconstrained']:+.6f} rad/s")
    print(f"  bounds: rate limit {problem.rate_limit:g}, speed polytope {hand['speed_bound']:.6f} -> |u| <= "
          f"{hand['bound']:.6f}; clipped: {hand['rate']:+.6f} rad/s")
    print(f"  ArmMPC.solve: {toolkit:+.6f} rad/s (default OSQP tolerance {arm_cfg.solver_options['eps_abs']:g}); "
          f"{toolkit_tight:+.9f} with eps 1e-9")

# %% [markdown]
# ## Step 3. Two models for the state s of eq. (7), on one scene
# The point model keeps the end-effector *point* away from the obstacles; the links follow
# whatever damped least squares makes of its velocity. The arm model has one constraint per
# link x obstacle pair.

# %%
print(f"arm   (default): joint rates of the {spec.n_joints}-joint arm over H = {arm_cfg.horizon} steps of "
      f"{arm_cfg.dt} s; every link x obstacle distance >= {arm_cfg.obstacle_margin} m")
print(f"point          : the EE point as a {point_cfg.point_dynamics}; each obstacle inflated by "
      f"{point_cfg.obstacle_margin} m + the link half-thickness around that point only")
env = ArmReachEnv("2d")
course = kind_suite("2d", ["collision-course"], per_kind=1, seed=2, distribution="narrow")[0]
print(f"Scene {course.name}: the arm starts at rest and a disc flies at one of its links.")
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

# %% [markdown]
# ## Step 4. Greedy, point model and arm model on every scene kind

# %%
per_kind = 2 if args.quick else 10
suite = kind_suite("2d", KINDS, per_kind=per_kind, seed=0, max_steps=300, distribution="narrow")
print(f"Greedy vs point vs arm on {len(suite)} scenes ({per_kind} per kind: {', '.join(KINDS)}).")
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

# %% [markdown]
# ## Step 5. The price of the whole arm: solve time per control step (median / 95th percentile)

# %%
times = {name: np.asarray(controllers[name].env_mpc.solve_ms) for name in ("point", "arm")}
for name, ms in times.items():
    print(f"  {name:5s}: {np.median(ms):.2f} / {np.percentile(ms, 95):.2f} ms over {ms.size} steps")
print("  The arm model's QP is bigger (joint rates x horizon, one row per link x obstacle x step) yet not slower:")
print("  CVXPY canonicalises it once and each step only rewrites OSQP's data in place; the point model goes")
print("  through problem.solve every step (python -m arl.bench.bench_mpc compares both with raw OSQP).")

# %%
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
show(picture, "picture")
show(timing, "picture")

# %% [markdown]
# ## What you should see

# %%
point_2, arm_2 = pictures["point"][0], pictures["arm"][0]

def check(text, holds, meaning=""):  # the defaults' claims; other settings only report them
    return see.number(f"{text} ({'holds' if holds else 'does not hold'})", meaning) if changed else \
        see.check(text, holds, meaning)
if changed:
    see.number(f"your arm model: horizon {arm_cfg.horizon}, obstacle margin {arm_cfg.obstacle_margin} m "
               "(the claims below are reported, not checked, for settings other than the defaults)")
see.check(f"P_H by hand {p_by_hand:.6f} = control.dare's {p_dare[0, 0]:.6f} = arm_terminal_weight's {p_toolkit:.6f}",
          abs(p_by_hand - p_dare[0, 0]) < 1e-9 and abs(p_by_hand - p_toolkit) < 1e-9
          and np.allclose(p_dare, p_by_hand * np.eye(2), atol=1e-9),
          "the terminal cost c_f of eq. (7) is the LQR cost-to-go of the same model")
near_hand, near_toolkit, _ = hand_cases["near reference"]
far_hand, far_toolkit, far_tight = hand_cases["far reference"]
see.check(f"one joint, no bound active: the hand solution {near_hand['rate']:+.6f} rad/s equals ArmMPC's "
          f"{near_toolkit:+.6f} (difference {abs(near_hand['rate'] - near_toolkit):.1e})",
          abs(near_hand["unconstrained"]) < near_hand["bound"] and abs(near_hand["rate"] - near_toolkit) < 1e-5)
see.check(f"one joint, the speed bound active: by hand {far_hand['rate']:+.6f} rad/s, ArmMPC {far_toolkit:+.6f} "
          f"(default tolerance), {far_tight:+.9f} with eps 1e-9 (difference {abs(far_hand['rate'] - far_tight):.1e})",
          abs(far_hand["unconstrained"]) > far_hand["bound"] and abs(far_hand["rate"] - far_tight) < 1e-7
          and far_hand["objective"](far_hand["rate"]) <= far_hand["objective"](far_tight) + 1e-9,
          "OSQP meets each constraint row to its tolerance (rows in metres per step), so at a bound the default "
          "solve may sit a little outside it; tightened, it lands on the hand value")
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
arm_successes = sum(e["success"] for e in results["arm"]["episodes"])
arm_words = [f"{arm_successes} of {n} reached the goal"]
if arm_timeouts:
    arm_words.append(f"{arm_timeouts} timeout(s): stalls in front of an obstacle, a local minimum of the short "
                     "horizon that only planning (the learned high level) gets out of")
if arm_collisions:
    arm_words.append(f"{arm_collisions} collision(s): with these settings the constraints did not keep every link clear")
check(f"the arm model keeps every link clear on all {n} scenes ({arm_collisions} collisions)", arm_collisions == 0,
      "; ".join(arm_words))
see.noise(f"{per_kind} scenes per kind: one episode = {100 / per_kind:.3g} % of a kind's success; the per-kind "
          "table shows which kinds fail, not rates to compare closely")
med = {name: float(np.median(ms)) for name, ms in times.items()}
see.number(f"median solve time per step: point {med['point']:.2f} ms, arm {med['arm']:.2f} ms: the arm model is "
           f"{'faster' if med['arm'] < med['point'] else 'slower'} by {max(med.values()) / min(med.values()):.1f}x",
           "wall-clock on a shared machine: compare the ratio, not the milliseconds")
see.exercise("the arm model's obstacle margin, to 0 m (--margin 0).",
             "the plan may now touch the obstacles, and touching already counts as a collision (the "
             "constraint is also only linearised): how many of the scenes still succeed?",
             "python tutorials/04_mpc_alone.py --quick --margin 0",
             "the arm column of Step 4 and its collision count in the block.")
see.exercise("the arm model's horizon, to 3 steps (--horizon 3: 0.15 s of look-ahead).",
             "a shorter look-ahead sees less of the way round an obstacle: more stalls (timeouts), perhaps a "
             "collision with a fast obstacle, and shorter solve times.",
             "python tutorials/04_mpc_alone.py --quick --horizon 3",
             "Step 4's arm column and Step 5's solve times against the default run.")
see.exercise("the scenes: the arm model alone on 8 built-in scenes, recorded.",
             "no collisions; any failure is a timeout in front of an obstacle.",
             f"arl evaluate --controller mpc --episodes 8 --record {out / 'ex04'}",
             f"the GIFs in {out / 'ex04'} (the arm's colour marks the MPC layer).")
see.show()
