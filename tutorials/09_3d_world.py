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
# # Tutorial 09: the 3D world -- the KUKA LBR iiwa in PyBullet, its state vector, the 2D baselines on it
#
# `python tutorials/09_3d_world.py [--quick] [--out DIR]`
#
# The paper's second stage (sections III-A, V, VII) moves the same task to a
# 7-joint KUKA arm in 3D. Only the world changes: the observation, reward (eq. 8),
# options, MPC (eq. 7) and agents are the shared ones of tutorials 01-08.
#
# 1. make ``ARL/KukaReach-v0`` and read what the stage knows about the arm (URDF
#    joint limits, reach measured on the URDF, physics settings);
# 2. the observation index by index: the paper's state with 3-vectors (18 values)
#    plus the obstacle mask;
# 3. pictures from PyBullet's TinyRenderer (headless) along a greedy episode,
#    and the same episode as a GIF replay (``arl.shared.viz.replay``);
# 4. the same greedy and MPC baselines as in 2D on a seeded 3D suite, plus one
#    hand-made scene in which an obstacle comes at the elbow, not the hand: which
#    link does each controller let it strike?
#
# --quick evaluates 1 scenario per difficulty level instead of 5 (plus the
# hand-made scene).

# %%
import time
from dataclasses import asdict

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import arl.shared  # noqa: F401,E402  (registers ARL/KukaReach-v0)
import arl.shared.control.config as control_config  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pybullet as pb  # noqa: E402
from arl.shared.control.hybrid import MPCBaselineController  # noqa: E402
from arl.shared.runs.evaluation import outcome_of, run_episode  # noqa: E402
from arl.shared.runs.registry import make_controller  # noqa: E402
from arl.shared.task.env import ArmReachEnv  # noqa: E402
from arl.shared.task.observation import observation_labels, observation_size  # noqa: E402
from arl.shared.task.scenario import ObstacleSpec, Scenario  # noqa: E402
from arl.shared.task.suites import default_suite  # noqa: E402
from arl.shared.viz.replay import save_replay  # noqa: E402
from arl.shared.world.stages import get_stage  # noqa: E402
from expected_output import WhatYouShouldSee  # noqa: E402
from tutorial_setup import arguments, parser, show  # noqa: E402

#: a hand-made scene, written out so that it does not change with the scene generator: a start pose, a goal
#: behind a static sphere (so the hand has to detour), and a second sphere launched at the elbow
STRIKE_JOINTS = (0.2785, 0.4283, -0.1134, -1.2068, 0.0264, 0.6898, 0.0224)
STRIKE_GOAL = (0.2233, 0.4188, 0.6727)
STRIKE_BLOCKER = ObstacleSpec((0.4036, 0.2898, 0.6631), 0.064, (0.0, 0.0, 0.0))


def link_strike_scene() -> Scenario:
    """The sphere at the elbow (link 4 of the start pose) starts 0.45 m to its side at 0.2 m/s: it arrives after
    about a second, while the hand is busy with the blocker, so it tests the links, not the hand."""
    elbow = get_stage("3d").link_points(np.asarray(STRIKE_JOINTS))[4]
    start = elbow + np.array([0.0, 0.45, 0.0])
    at_elbow = ObstacleSpec(tuple(map(float, start)), 0.07, (0.0, -0.2, 0.0))
    return Scenario(name="elbow-strike-01", stage="3d", goal=STRIKE_GOAL, seed=1, start_joints=STRIKE_JOINTS,
                    obstacles=(STRIKE_BLOCKER, at_elbow))


def struck(env) -> dict:
    """After a collision: which link touched which obstacle, and how clear the hand (the last link) was."""
    rows = env.world.link_distances()
    r = int(np.argmin(rows.distance))
    hand = int(rows.link.max())
    return {"link": int(rows.link[r]), "hand": hand, "obstacle": int(rows.obstacle[r]),
            "hand_clearance": float(rows.distance[rows.link == hand].min())}


cli = parser("Tutorial 09: the 3D world -- the KUKA LBR iiwa in PyBullet, its state vector, the 2D baselines on it.")
args = arguments(cli)
out = args.out
see = WhatYouShouldSee()


# %% [markdown]
# ## Step 1. Make the 3D env
# Importing `arl.shared` registers it with gymnasium.

# %%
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

per_level = 1 if args.quick else 5
suite = default_suite("3d", per_level=per_level, seed=0)
scenario = next(s for s in suite if s.obstacles)

# %% [markdown]
# ## Step 2. Reset on a scene of the suite of Step 4 and read the state vector

# %%
obs, info = env.reset(seed=scenario.seed, options={"scenario": scenario})
extended = bool(kuka.config.extended_obs)
for i, (label, value) in enumerate(zip(observation_labels(3, extended, 7), obs)):
    print(f"  obs[{i:2d}] {label:<18} {value:+.3f}")
print("  The first 18 values are the paper's state S_t = {EE position, 3 obstacle positions, goal,")
print("  EE velocity} in 3D (12 in 2D); obs[18:21] mark which obstacle slots are used"
      + (f", and obs[21:{len(obs)}] are the extended values (relative vectors, velocities, radii)." if extended
         else "."))
print(f"  Same layout as tutorial 01 with a z after every x, y. Goal distance {info['goal_distance']:.3f} m, "
      f"clearance {info['clearance']:.3f} m.")


# %% [markdown]
# ## Step 3. A greedy episode, pictured by PyBullet's TinyRenderer (no display needed)

# %%
every = 4
# env.render() looks from a fixed camera, from which the arm can hide an obstacle; this camera looks at the
# scene from the side that shows the obstacles best (the yaw whose start frame holds the most obstacle
# pixels, counted in TinyRenderer's segmentation mask)
world = kuka.world
width, height = world.config.image_size


def camera(yaw: float):
    """(RGB image, obstacle pixels) from a camera at ``yaw`` degrees round the arm, looking at the scene's middle."""
    points = np.vstack([world.link_points(), world.obstacles.positions, np.asarray(kuka.goal)[None]])
    target = ((points.min(axis=0) + points.max(axis=0)) / 2).tolist()
    view = pb.computeViewMatrixFromYawPitchRoll(target, 1.8, yaw, -20.0, 0.0, 2, physicsClientId=world.client)
    projection = pb.computeProjectionMatrixFOV(50.0, width / height, 0.05, 10.0, physicsClientId=world.client)
    _, _, rgba, _, segmentation = pb.getCameraImage(width, height, view, projection,
                                                    renderer=pb.ER_TINY_RENDERER, physicsClientId=world.client)
    mask = np.asarray(segmentation).reshape(height, width)
    image = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3].copy()
    return image, int(np.isin(mask, world.obstacle_bodies).sum())


obs, info = env.reset(seed=scenario.seed, options={"scenario": scenario})
yaw = max((20.0, 110.0, 200.0, 290.0), key=lambda y: camera(y)[1])
first, first_px = camera(yaw)
frames, sphere_px, render_s = [first], [first_px], [0.0]

def capture(step_info):
    if kuka.steps % every == 0 or step_info.get("collision") or step_info.get("is_success"):
        t0 = time.perf_counter()
        image, pixels = camera(yaw)
        frames.append(image)
        sphere_px.append(pixels)
        render_s[0] += time.perf_counter() - t0
greedy_episode, greedy_trajectory = run_episode(kuka, make_controller("greedy", 3), scenario, record=True,
                                                step_hook=capture)
if kuka.steps % every != 0 and not (greedy_episode["success"] or greedy_episode["collided"]):
    image, pixels = camera(yaw)  # the last state (a timeout) when it fell between captures
    frames.append(image)
    sphere_px.append(pixels)
n_show = min(4, len(frames))
picks = np.linspace(0, len(frames) - 1, n_show).round().astype(int)
fig, axes = plt.subplots(1, n_show, figsize=(3.5 * n_show, 3.4), squeeze=False)
for k, (ax, i) in enumerate(zip(axes[0], picks)):
    ax.imshow(frames[i])
    ax.set_axis_off()
    ax.set_title("start" if k == 0 else ("end" if k == n_show - 1 else f"frame {i} of {len(frames) - 1}"),
                 fontsize=9)
outcome = outcome_of(greedy_episode)
fig.suptitle(f"greedy on {scenario.name} (KUKA iiwa, TinyRenderer): {outcome} after {greedy_episode['steps']} "
             "steps")
fig.tight_layout()
frames_png = out / "09_kuka_frames.png"
fig.savefig(frames_png, dpi=100)
plt.close(fig)
print(f"  camera yaw {yaw:g} degrees; obstacle pixels per frame: {sphere_px}")
print(f"  greedy: {outcome} after {greedy_episode['steps']} control steps; {len(frames)} frames of {width}x{height}"
      f" px captured (the start, every {every}th step and the last), {n_show} of them shown; "
      f"{1e3 * render_s[0] / max(len(frames) - 1, 1):.0f} ms per getCameraImage (CPU TinyRenderer)")
show(frames_png, "picture")
replay = save_replay(greedy_trajectory, out / f"09_greedy_{scenario.name}.gif", title=f"greedy on {scenario.name}")
show(replay, f"replay ({greedy_episode['steps'] + 1} frames, one per state; drawn from the recorded episode, not by "
     "PyBullet)")
env.close()

strike = link_strike_scene()
scenes = [*suite, strike]

# %% [markdown]
# ## Step 4. The 2D baselines, unchanged, on the seeded 3D suite (section VI's metrics), plus a hand-made scene

# %%
print(f"  {len(suite)} scenarios, one per level ({', '.join(s.name for s in suite)}), and {strike.name}: "
      "a hand-made scene, a static sphere before the goal and a second one launched at the elbow.")
mpc_baseline = make_controller("mpc", 3)
model = getattr(mpc_baseline.env_mpc.base_config, "model", "point")
print(f"  greedy: straight line to the goal, no avoidance. mpc: eq. (7), its '{model}' model "
      + ("(joint rates, every link constrained)" if model == "arm" else
         "(the end-effector point, obstacles inflated by the hand's thickness)") + ".")
controllers = {"greedy": make_controller("greedy", 3), "mpc": mpc_baseline}
point = getattr(control_config, "point_mpc_config", None)
if model == "arm" and point is not None:  # the end-effector point model beside it, for contrast
    controllers["mpc (point model)"] = MPCBaselineController(3, config=point())
env3 = ArmReachEnv("3d")
rows, hits, gifs = {}, {}, []
for name, controller in controllers.items():
    t0 = time.perf_counter()
    rows[name], hits[name] = [], {}
    for scene in scenes if name != "mpc (point model)" else [strike]:
        episode, trajectory = run_episode(env3, controller, scene, record=scene is strike)
        rows[name].append(episode)
        if episode["collided"]:
            hits[name][scene.name] = struck(env3)
        if scene is strike:
            gifs.append(save_replay(trajectory, out / f"09_{name.split()[0]}{'_point' if 'point' in name else ''}"
                                    f"_{strike.name}.gif", title=f"{name} on {strike.name}: {outcome_of(episode)}"))
    elapsed = time.perf_counter() - t0
    print(f"\n  {name} ({elapsed:.1f} s)")
    for episode in rows[name]:
        hit = hits[name].get(episode["scenario"])
        where = ""
        if hit:
            where = (f"  the hand (link {hit['hand']})" if hit["link"] == hit["hand"] else
                     f"  link {hit['link']} struck, the hand {hit['hand_clearance']:+.3f} m clear")
        print(f"    {episode['scenario']:<18} {outcome_of(episode):<9} {episode['steps']:>4} steps{where}")
env3.close()
for gif in gifs:
    show(gif, f"replay of {strike.name}")

link_hits = {name: [n for n, h in hit.items() if h["link"] != h["hand"]] for name, hit in hits.items()}
suite_names = [s.name for s in scenes]
see.check(f"{len(suite_names)} scenes, each name once ({', '.join(suite_names)})",
          len(set(suite_names)) == len(suite_names))
see.check(f"the observation has {len(obs)} values: 18 of the paper's state (3-vectors) + 3 mask entries"
          + (f" + {len(obs) - 21} extended ones (EnvConfig.extended_obs)" if extended else ""),
          len(obs) == observation_size(3, extended, 7) and observation_size(3) == 21)
see.check(f"Step 3 captured {len(frames)} TinyRenderer frames and the picture shows {n_show} of them, the obstacle "
          f"in view in every one ({min(sphere_px[i] for i in picks)} px at the least)",
          len(picks) == n_show == min(4, len(frames)) and min(sphere_px[i] for i in picks) > 0)
greedy_coll = sum(e["collided"] for e in rows["greedy"][:-1])
mpc_coll = sum(e["collided"] for e in rows["mpc"][:-1])
see.number(f"on the {len(suite)}-scene suite: greedy {greedy_coll} collision(s), mpc {mpc_coll}",
           ("greedy drives straight through whatever is in its way" if greedy_coll else
            "no obstacle of this small suite lay on greedy's straight line")
           + "; the MPC plans around the obstacles it constrains")
see.noise(f"{len(suite)} scenes, one per level: one episode = {100 / len(suite):.3g} % of the suite; Step 4 "
          "shows kinds of failure, not rates (drop --quick for 5 per level)")
strike_mpc = rows["mpc"][-1]
if model == "arm":
    see.number(f"{strike.name}: mpc (arm model) {outcome_of(strike_mpc)}"
               + (f", link {hits['mpc'][strike.name]['link']} struck" if strike_mpc["collided"] else ""),
               "the whole-arm MPC constrains every link, so the sphere at the elbow is in its QP too")
    if "mpc (point model)" in rows:
        point_episode = rows["mpc (point model)"][0]
        see.check(f"{strike.name}: the point-model MPC lets a link behind the hand be struck "
                  f"({', '.join(link_hits['mpc (point model)']) or 'no link strike'})",
                  bool(link_hits["mpc (point model)"]),
                  "it protects the end-effector point only; the links follow damped least squares, blind to "
                  f"the obstacle (outcome {outcome_of(point_episode)})")
else:
    see.check(f"{strike.name}: the MPC keeps the hand clear and lets another link be struck "
              f"({', '.join(link_hits['mpc']) or 'no link strike'})", bool(link_hits["mpc"]),
              "it protects only the end-effector point (obstacles inflated by StageSpec.ee_radius); the other "
              "six links are not in its QP -- in the hybrid they are the learned policy's job")
see.exercise("the suite seed: 8 other 3D scenes under the MPC alone, recorded.",
             "greedy collides wherever an obstacle lies on its straight line; the MPC "
             + ("keeps every link clear, so its failures are timeouts (stuck behind an obstacle), not collisions."
                if model == "arm" else "avoids the hand's obstacles but not the ones that come at a link."),
             f"arl evaluate --stage 3d --controller mpc --episodes 8 --seed 3 --record {out / 'ex09'}",
             f"the summary table, then the GIFs in {out / 'ex09'} (one per episode).")
see.exercise("the sample: greedy and mpc on 20 built-in 3D scenes each (run the command, then again with "
             "--controller greedy).",
             "mpc's success well above greedy's on the obstacle levels; the same on open reaching.",
             "arl evaluate --stage 3d --controller mpc --episodes 20",
             "the two summary tables, group by group (n per group is now 5: one episode = 20 %).")
see.exercise("a trained 3D hybrid without waiting: the standard PPO+SMDP+MPC that ships in checkpoints/ "
             "(checkpoints/README.md: its command and figures) on the held-out 3D suite.",
             "success above the MPC alone's (next command) on the walls, the triangle shields before the "
             "goal; the same elsewhere, no collisions.",
             "arl evaluate --stage 3d --controller ppo-smdp-mpc --checkpoint "
             "checkpoints/standard_3d_ppo-smdp-mpc_s0.pt --suite suites/heldout_3d.json",
             "arl evaluate --stage 3d --controller mpc --suite suites/heldout_3d.json, kind by kind.")
see.show()
