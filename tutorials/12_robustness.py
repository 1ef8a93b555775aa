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
# # Tutorial 12: beyond the perfect simulator: sensing noise, delays, obstacles that change course, domain randomisation
#
# The paper's limitations and future work.
# `python tutorials/12_robustness.py [--quick] [--turn-rate DEG] [--train-steps N] [--out DIR]`
#
# The paper names its first limitation as the gap between simulation and reality ("sensor
# noise, actuation delays, and environmental variability"), and names domain randomisation
# as future work. Until this tutorial every controller lived in a perfect world: obstacles
# moving at exactly constant velocity, their velocities handed to the MPC, exact joint
# angles, and every command acting on the step it is sent. Here the env perturbs that world
# (`EnvConfig.perturb`, `shared/world/perturbation.py`). A perturbation changes what the
# controllers *sense* and how their commands *act*. It never changes what the task measures:
# the reward, success, collisions and the clearance in `info` all read the true simulator.
#
# 1. the named levels and the sensed view: what a controller reads (`env.world`) against
#    what is (`env.simulator`);
# 2. one held-out crossing scene under every level, driven by the MPC alone: its path and
#    its clearance;
# 3. what the MPC predicts (constant velocity) against what a weaving obstacle does, and
#    the margin the MPC grows to cover the difference (`planning_obstacles`);
# 4. what domain randomisation buys: flat PPO trained once in the perfect simulator and
#    once with a level drawn per episode (`env.perturb.randomize`), both evaluated at
#    every level.
#
# `--quick` trains each policy of Step 4 for a few PPO updates (the tutorial prints how
# many). That is far too short to learn anything: it shows how the comparison works, not
# what it finds. Without `--quick` each run gets the budget of the `quick` preset.

# %%
import shutil
from dataclasses import replace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from arl.shared.control.config import ArmMPCConfig  # noqa: E402
from arl.shared.control.hybrid import UNCERTAINTY_SIGMAS, planning_obstacles  # noqa: E402
from arl.shared.experiments.shipped import CHECKPOINT_DIR  # noqa: E402
from arl.shared.resources import suites_dir  # noqa: E402
from arl.shared.runs.agents import make_policy_controller  # noqa: E402
from arl.shared.runs.checkpoints import read_checkpoint  # noqa: E402
from arl.shared.runs.config import make_preset  # noqa: E402
from arl.shared.runs.evaluation import evaluate, outcome_of, run_episode  # noqa: E402
from arl.shared.runs.registry import make_controller  # noqa: E402
from arl.shared.runs.training import train  # noqa: E402
from arl.shared.task.env import ArmReachEnv, EnvConfig  # noqa: E402
from arl.shared.task.scenario import ObstacleSpec, Scenario, load_suite_for_stage  # noqa: E402
from arl.shared.task.suites import kind_suite  # noqa: E402
from arl.shared.viz import save_figure  # noqa: E402
from arl.shared.viz.curves import read_progress  # noqa: E402
from arl.shared.viz.replay import save_replay  # noqa: E402
from arl.shared.world.perturbation import LEVEL_NAMES, PERTURBATION_FIELDS, PERTURBATION_LEVELS  # noqa: E402
from expected_output import WhatYouShouldSee, compare_counts, sample  # noqa: E402
from tutorial_setup import arguments, drop_unloadable_run, parser, show  # noqa: E402

LEVEL_COLOURS = {"none": "tab:green", "mild": "tab:blue", "moderate": "tab:orange", "harsh": "tab:red"}


def draw_path(ax, trajectory, title):
    """The true arm over time (faint to dark), the obstacles' paths and the end effector's path."""
    links, ee, obst = trajectory["links"], trajectory["ee"], trajectory["obstacles"]
    for t in np.linspace(0, len(links) - 1, min(len(links), 6)).astype(int):
        ax.plot(links[t][:, 0], links[t][:, 1], "-o", color="tab:blue", lw=2, ms=3,
                alpha=0.15 + 0.85 * t / max(len(links) - 1, 1))
    for j in range(obst.shape[1]):
        ax.plot(obst[:, j, 0], obst[:, j, 1], ":", color="tab:red", lw=1)
        ax.add_patch(plt.Circle(obst[-1, j], trajectory["radii"][j], color="tab:red", alpha=0.3))
    ax.plot(ee[:, 0], ee[:, 1], "-", color="black", lw=1.5)
    ax.plot(*trajectory["goal"], "*", color="tab:green", ms=14)
    ax.set_xlim(trajectory["low"][0], trajectory["high"][0])
    ax.set_ylim(trajectory["low"][1], trajectory["high"][1])
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)


def fresh_run(run, config):
    """``(reuse, what)``: a finished run of the same budget is reused; anything else is trained again."""
    drop_unloadable_run(run)
    latest = run / "checkpoints" / "latest.pt"
    if latest.exists() and read_checkpoint(latest)["timesteps"] >= config.total_timesteps:
        return True, f"reusing the finished run (delete {run} to train again)"
    if run.exists():
        shutil.rmtree(run)
    return False, "training"


cli = parser("Tutorial 12: sensing noise, delays, obstacles that change course, domain randomisation.")
cli.add_argument("--turn-rate", type=float, help="Step 3's weave: turn rate in degrees/s (default: moderate's)")
cli.add_argument("--train-steps", type=int,
                 help="Step 4: training steps per policy (default: a few updates with --quick, else the quick "
                      "preset's budget)")
args = arguments(cli)
out = args.out
see = WhatYouShouldSee()
mpc_cfg = ArmMPCConfig()
H, DT = mpc_cfg.horizon, mpc_cfg.dt
MID = 0.5 * H * DT   # where the hybrid takes the prediction's uncertainty: the middle of the horizon
heldout = load_suite_for_stage(suites_dir() / "heldout_2d.json", "2d")
scene = next(s for s in heldout if s.group == "crossing")

# %% [markdown]
# ## Step 1. The levels, and what a controller senses
# Each named level sets every field of the table below. The fields come in four families:
#
# * **sensing**: Gaussian noise on the joint angles and on the obstacle centres; obstacle
#   velocities estimated from the noisy centres by a constant-velocity Kalman filter
#   instead of handed over;
# * **latency**: the observation is some control steps old, and a command acts some steps
#   after it is sent;
# * **actuation**: every joint tracks its commanded rate with a gain drawn per episode and
#   noise every step (in 3D also the link masses and the joint damping);
# * **obstacle motion**: random acceleration, a weave, sudden stops and turns, and
#   pursuers that steer at the end effector.
#
# Under a perturbation `env.world` is a `SensedWorld` (`shared/world/sensing.py`): it holds
# the estimates every controller reads. `env.simulator` is the truth, and the reward and the
# collision check read it. The joints are filtered too, using the joint rates, which are
# read exactly. Below the arm holds still in a held-out crossing scene at `moderate`, and
# the tutorial measures how far the sensed view is from the truth.

# %%
print("The levels (PERTURBATION_LEVELS; the README's table explains each field):")
print("  " + f"{'field':<20}" + "".join(f"{level:>10}" for level in LEVEL_NAMES))
for name in PERTURBATION_FIELDS:
    print("  " + f"{name:<20}" + "".join(f"{str(PERTURBATION_LEVELS[level][name]):>10}" for level in LEVEL_NAMES))

env = ArmReachEnv("2d", EnvConfig(perturb="moderate", terminate_on_collision=False))
env.reset(seed=scene.seed, options={"scenario": scene})
print(f"\nenv.world is a {type(env.world).__name__}, env.simulator a {type(env.simulator).__name__}; "
      f"this episode's level: {env.perturbation.level}")
raw, filtered, centre, velocity = [], [], [], []
SENSE_STEPS, SETTLE = 60, 10
for _ in range(SENSE_STEPS):  # the arm holds still, the obstacles move
    env.step(np.zeros(2))
    sim, world = env.simulator, env.world
    raw.append(np.degrees(world.measured_joints - sim.joint_positions))
    filtered.append(np.degrees(world.joint_positions - sim.joint_positions))
    centre.append(np.linalg.norm(world.obstacles.positions - sim.obstacles.positions, axis=1))
    velocity.append(np.linalg.norm(world.obstacles.velocities - sim.obstacles.velocities, axis=1))
env.close()
raw, filtered, centre, velocity = map(np.asarray, (raw, filtered, centre, velocity))
raw_sd, filtered_sd = float(raw[SETTLE:].std()), float(filtered[SETTLE:].std())
early_v, late_v = float(velocity[:5].mean()), float(velocity[-20:].mean())
print(f"{scene.name} at moderate, {SENSE_STEPS} steps ({SENSE_STEPS * DT:g} s), the arm still; sensed minus true:")
print(f"  joint angles: raw readings {raw_sd:.2f} deg (sd; the level's noise is "
      f"{PERTURBATION_LEVELS['moderate']['joint_noise_deg']:g} deg), filtered {filtered_sd:.2f} deg")
print(f"  obstacle centres: {centre[SETTLE:].mean() * 100:.2f} cm on average (filtered)")
print(f"  obstacle velocities: {early_v * 100:.1f} cm/s in the first 5 steps, {late_v * 100:.1f} cm/s in the "
      "last 20: the Kalman filter converging")

fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
t = np.arange(1, SENSE_STEPS + 1) * DT
axes[0].plot(t, raw[:, 0], ".", color="tab:gray", ms=4, label="raw reading, joint 1")
axes[0].plot(t, filtered[:, 0], "-", color="tab:blue", label="filtered, joint 1")
axes[0].axhline(0, color="black", lw=0.8)
axes[0].set_xlabel("time (s)")
axes[0].set_ylabel("sensed minus true (deg)")
axes[0].set_title("a joint angle: the reading and the filter", fontsize=10)
axes[0].legend(fontsize=8)
for j in range(velocity.shape[1]):
    axes[1].plot(t, velocity[:, j] * 100, label=f"obstacle {j}")
axes[1].set_xlabel("time (s)")
axes[1].set_ylabel("velocity error (cm/s)")
axes[1].set_title("estimated obstacle velocities (Kalman filter)", fontsize=10)
axes[1].legend(fontsize=8)
sensed_picture = save_figure(fig, out / "12_sensed_view.png")
show(sensed_picture, "picture")

# %% [markdown]
# ## Step 2. One held-out crossing scene under every level, the MPC alone
# The same scene and the same seed at every level, so each level perturbs the episode the
# same way for any controller. The pictures draw the *true* arm and obstacles. The MPC
# plans against the sensed view, with every obstacle grown by the estimate's uncertainty
# (Step 3), so as the level rises it should keep more room. Whether it still reaches the
# goal is computed below.

# %%
episodes, trajectories = {}, {}
for level in LEVEL_NAMES:
    level_env = ArmReachEnv("2d", EnvConfig(perturb=level))
    episodes[level], trajectories[level] = run_episode(level_env, make_controller("mpc", 2), scene, record=True)
    level_env.close()
    ep = episodes[level]
    print(f"  {level:<9} {outcome_of(ep):<9} after {ep['steps']:>3} steps, smallest clearance "
          f"{ep['min_clearance']:+.3f} m")

fig = plt.figure(figsize=(16, 7.5))
grid = fig.add_gridspec(2, len(LEVEL_NAMES), height_ratios=(3, 2))
for k, level in enumerate(LEVEL_NAMES):
    ep = episodes[level]
    draw_path(fig.add_subplot(grid[0, k]), trajectories[level],
              f"{level}: {outcome_of(ep)} after {ep['steps']} steps")
ax = fig.add_subplot(grid[1, :])
for level in LEVEL_NAMES:
    clearance = np.asarray(trajectories[level]["clearance"])
    ax.plot(np.arange(len(clearance)) * DT, clearance, color=LEVEL_COLOURS[level], label=level)
ax.axhline(mpc_cfg.obstacle_margin, color="black", ls="--", lw=1,
           label=f"MPC obstacle margin ({mpc_cfg.obstacle_margin} m)")
ax.axhline(0, color="black", lw=0.8)
ax.set_xlabel("time (s)")
ax.set_ylabel("true clearance (m)")
ax.set_ylim(-0.05, min(0.5, ax.get_ylim()[1]))
ax.legend(fontsize=8, ncol=5)
fig.suptitle(f"the MPC alone on {scene.name} (held out) at every level", fontsize=11)
levels_picture = save_figure(fig, out / f"12_levels_{scene.name}.png")
show(levels_picture, "picture")
for level in ("none", "harsh"):
    show(save_replay(trajectories[level], out / f"12_{level}_{scene.name}.gif",
                     title=f"MPC alone at {level} on {scene.name}: {outcome_of(episodes[level])}"),
         f"replay at {level}")

# %% [markdown]
# ## Step 3. What the MPC predicts, what a weaving obstacle does, and the grown margin
# The MPC (`shared/control/link_constraints.py`, `predicted_obstacles`) assumes every obstacle keeps
# its velocity, o + k dt v, over its horizon. Suppose an obstacle moves at speed v and turns
# at rate omega. After t seconds it has left that straight line by about v omega t^2 / 2.
# The miss is zero at the start and grows with the square of the look-ahead, and its side
# is the side of the turn. Filtering the measurements cannot remove it, because the error
# is in the model, not in the sensor.
#
# The hybrid's MPC therefore plans against obstacles grown by `planning_obstacles`
# (`shared/control/hybrid.py`), each radius enlarged by
#
#     UNCERTAINTY_SIGMAS * sqrt(s^2 + (t u)^2 + (||J||_F s_q)^2)  +  a t^2 / 2,    t = H dt / 2
#
# Here s and u are the standard deviations of the sensed centre and velocity, and s_q is
# the joints' standard deviation, carried to the arm by the Jacobian. The last term, a t^2 / 2,
# is the drift of an obstacle accelerating at the filter's `filter_accel`. The simulator
# itself reports no uncertainty, so at `none` nothing is grown.
#
# Below, one obstacle crosses an empty workspace. At each of many start times the prediction
# is set beside the true path, once straight and once weaving. The velocities are first handed
# over exactly, then estimated from noisy centres at moderate's noise. `--turn-rate 90` (harsh's
# rate) weaves harder: guess first what happens to the error and to the growth.

# %%
turn_rate = PERTURBATION_LEVELS["moderate"]["turn_rate_deg"] if args.turn_rate is None else args.turn_rate
weave_scene = Scenario("weave", "2d", (0.6, 0.3), start_joints=(0.3, 0.9, 0.6),
                       obstacles=(ObstacleSpec((-1.0, -0.6), 0.08, (0.12, 0.05)),))
speed = float(np.linalg.norm(weave_scene.obstacles[0].velocity))
starts = range(30, 150, 6)
mid_k = int(round(MID / DT))   # look-ahead index of the middle of the horizon (k = 1..H)


def prediction_errors(turn_deg: float, estimated: bool):
    """The constant-velocity prediction's error (m) 1..H steps ahead from every start, the paths, and the
    growth planning_obstacles gives the obstacle at each start."""
    perturb = {"turn_rate_deg": turn_deg}
    if estimated:
        perturb.update(obstacle_noise=PERTURBATION_LEVELS["moderate"]["obstacle_noise"], estimate_velocities=True)
    weave_env = ArmReachEnv("2d", EnvConfig(perturb=perturb, terminate_on_collision=False, max_steps=400))
    weave_env.reset(seed=3, options={"scenario": weave_scene})
    truth, sensed, growth = [], [], []
    for _ in range(max(starts) + H + 1):
        truth.append(weave_env.simulator.obstacles.positions[0].copy())
        world = weave_env.world
        sensed.append((world.obstacles.positions[0].copy(), world.obstacles.velocities[0].copy()))
        growth.append(float(planning_obstacles(world, MID).radii[0] - world.obstacles.radii[0]))
        weave_env.step(np.zeros(2))
    weave_env.close()
    ahead = np.arange(1, H + 1)[:, None] * DT
    errors, paths = [], []
    for s in starts:
        position, v = sensed[s]
        predicted = position + ahead * v             # what predicted_obstacles assumes
        actual = np.asarray(truth[s + 1:s + H + 1])
        errors.append(np.linalg.norm(predicted - actual, axis=1))
        paths.append((predicted, actual))
    return np.asarray(errors), paths, np.asarray([growth[s] for s in starts])


errors, paths, growths = {}, {}, {}
for turn in (0.0, turn_rate):
    for estimated in (False, True):
        key = (turn, estimated)
        errors[key], paths[key], growths[key] = prediction_errors(turn, estimated)
        e = errors[key]
        print(f"  {'weaving' if turn else 'straight':<9}{'estimated' if estimated else 'exact':<10}velocity: error "
              f"{DT:g} s ahead {e[:, 0].mean() * 100:.2f} cm, {MID:g} s {e[:, mid_k - 1].mean() * 100:.2f} cm, "
              f"{H * DT:g} s {e[:, -1].mean() * 100:.2f} cm (mean of {len(e)} predictions)")
bound = speed * np.radians(turn_rate) * (H * DT) ** 2 / 2
print(f"  v omega t^2 / 2 at this obstacle's speed {speed:.3f} m/s, the weave's largest turn rate {turn_rate:g} deg/s "
      f"and t = {H * DT:g} s: {bound * 100:.2f} cm (the weave turns at that rate only at its extremes)")
weave_estimated = (turn_rate, True)
covered = growths[weave_estimated] > errors[weave_estimated][:, mid_k - 1]
print(f"  planning_obstacles grows the estimated obstacle by {growths[weave_estimated].mean() * 100:.1f} cm on "
      f"average ({UNCERTAINTY_SIGMAS:g} sd plus the drift, at t = {MID:g} s); that covers the prediction's error at "
      f"t = {MID:g} s in {covered.sum()} of {len(covered)} predictions")
print(f"  with the velocities handed over exactly no estimate reports an uncertainty, and the growth is "
      f"{growths[(turn_rate, False)].max() * 100:.1f} cm even for the weave: the drift term comes with the filter")

level_growth, GROWTH_STEPS = {}, 40
for level in LEVEL_NAMES:  # the growth on Step 2's scene, the arm still, at every level
    level_env = ArmReachEnv("2d", EnvConfig(perturb=level, terminate_on_collision=False))
    level_env.reset(seed=scene.seed, options={"scenario": scene})
    for _ in range(GROWTH_STEPS):
        level_env.step(np.zeros(2))
    level_growth[level] = float(np.mean(planning_obstacles(level_env.world, MID).radii
                                        - level_env.world.obstacles.radii))
    level_env.close()
print(f"  on {scene.name}, {GROWTH_STEPS * DT:g} s in (the arm still), the mean growth by level: "
      + ", ".join(f"{lv} {g * 100:.1f} cm" for lv, g in level_growth.items()))

fig, axes = plt.subplots(1, 2, figsize=(11, 4.8))
for i, (predicted, actual) in enumerate(paths[weave_estimated]):
    axes[0].plot(actual[:, 0], actual[:, 1], color="tab:red", lw=2, label="what the obstacle does" if i == 0 else None)
    axes[0].plot(predicted[:, 0], predicted[:, 1], color="tab:blue", lw=1, ls="--",
                 label=f"constant-velocity prediction ({H * DT:g} s)" if i == 0 else None)
axes[0].set_aspect("equal")
axes[0].set_xlabel("x (m)")
axes[0].set_ylabel("y (m)")
axes[0].legend(fontsize=8)
axes[0].set_title(f"a weave at up to {turn_rate:g} deg/s, estimated velocities", fontsize=9)
look = np.arange(1, H + 1) * DT
for (turn, estimated), e in errors.items():
    axes[1].plot(look, e.mean(axis=0) * 100, "-o" if estimated else "--", ms=3,
                 label=f"{'weaving' if turn else 'straight'}, {'estimated' if estimated else 'exact'}")
axes[1].plot(MID, growths[weave_estimated].mean() * 100, "k*", ms=12, label="growth (weaving, estimated)")
axes[1].set_xlabel("look-ahead (s)")
axes[1].set_ylabel("mean prediction error (cm)")
axes[1].set_title("the constant-velocity prediction's error", fontsize=9)
axes[1].legend(fontsize=8)
prediction_picture = save_figure(fig, out / "12_prediction.png")
show(prediction_picture, "picture")

# %% [markdown]
# ## Step 4. What domain randomisation buys
# Flat PPO (`quick` preset) is trained twice on open reaching (difficulty 0, without the
# curriculum). The first run trains in the perfect simulator. The second draws one level per
# episode from the episode's own seed (`env.perturb.randomize`: every level). There are no
# obstacles in open reaching, so only the arm's perturbations act here: joint noise, delays
# and tracking error. Both policies are then evaluated at every level on the same generated
# open scenes, with the same seeds at each level.

# %%
base = make_preset("quick", "ppo", "2d", eval_episodes=0)
base = replace(base, curriculum=replace(base.curriculum, enabled=False))
per_update = base.n_steps * base.num_envs
steps = args.train_steps or (6 * per_update if args.quick else base.total_timesteps)
base = replace(base, total_timesteps=steps)
levels = list(LEVEL_NAMES)
runs = {"nominal": base, "randomised": replace(base, env=replace(base.env, perturb={"randomize": levels}))}
draw_env = ArmReachEnv("2d", runs["randomised"].env)
drawn = []
for seed in range(40):  # what the randomised run's episodes meet: one level per episode, from its seed
    draw_env.reset(seed=seed)
    drawn.append(draw_env.perturbation.level if draw_env.perturbation else "none")
draw_env.close()
print("the randomised run's first 40 episode seeds draw: "
      + ", ".join(f"{lv} {drawn.count(lv)}" for lv in levels))
suite = kind_suite("2d", ["open"], per_kind=12 if args.quick else 40, seed=12)
n = len(suite)
table, updates = {}, {}
for name, config in runs.items():
    run = out / f"run_12_{name}_{steps}"
    reuse, what = fresh_run(run, config)
    print(f"{name}: {steps:,} steps into {run}/ ({what})")
    if not reuse:
        train(config, run, progress=False)
    updates[name] = len(read_progress(run)["timesteps"])
    controller = make_policy_controller(run)
    table[name] = {level: evaluate(controller, suite, replace(config.env, max_steps=None, perturb=level), "2d")
                   for level in levels}
print(f"\n{updates['nominal']} PPO updates per run ({per_update:,} steps each)"
      + (": far too few to learn; these are barely trained policies, and the table shows the comparison's "
         "mechanism, not its answer" if args.quick else ""))
print(f"success on {n} open scenes, evaluated at each level (mean steps per episode in brackets):")
print(f"  {'trained':<12}" + "".join(f"{lv:>16}" for lv in levels))
counts = {}
for name in runs:
    counts[name] = {lv: sum(e["success"] for e in table[name][lv]["episodes"]) for lv in levels}
    print(f"  {name:<12}" + "".join(
        f"{counts[name][lv]:>6}/{n:<3}({table[name][lv]['summary']['episode_length']:>4.0f})" for lv in levels))

fig, ax = plt.subplots(figsize=(7, 4))
width = 0.38
for k, name in enumerate(runs):
    ax.bar(np.arange(len(levels)) + (k - 0.5) * width, [counts[name][lv] / n for lv in levels], width,
           label=f"trained {name}")
ax.set_xticks(np.arange(len(levels)), levels)
ax.set_xlabel("evaluated at level")
ax.set_ylabel(f"success rate ({n} open scenes)")
ax.set_ylim(0, 1.05)
ax.set_title(f"flat PPO, {steps:,} steps ({updates['nominal']} updates) per run", fontsize=10)
ax.legend(fontsize=8)
randomisation_picture = save_figure(fig, out / "12_randomisation.png")
show(randomisation_picture, "picture")

# %% [markdown]
# ## What you should see

# %%
changed = args.turn_rate is not None


def check(text, holds, meaning=""):  # claims for the defaults; with another --turn-rate they are reported only
    if changed:
        return see.number(f"{text} ({'holds' if holds else 'does not hold'})", meaning)
    return see.check(text, holds, meaning)


see.number(f"moderate, the arm still: joint readings off by {raw_sd:.2f} deg (sd), filtered {filtered_sd:.2f} deg; "
           f"obstacle velocity error {early_v * 100:.1f} cm/s in the first 5 steps, {late_v * 100:.1f} in the last 20",
           "the sensed view estimates what it is not told; the MPC grows each obstacle by what is left")
see.check("filtering the joints with their exact rates removes more than half of the reading noise",
          filtered_sd < raw_sd / 2)
see.check("the estimated obstacle velocities converge (the last 20 steps' error under half the first 5 steps')",
          late_v < 0.5 * early_v)
see.number(f"{scene.name}, MPC alone: " + "; ".join(
    f"{lv} {outcome_of(episodes[lv])}, smallest clearance {episodes[lv]['min_clearance']:+.3f} m" for lv in levels),
    f"{sample(1, 1, 'scene')} per level: a picture of one episode, not a rate (exercise 1 sweeps a suite)")
see.check(f"at every perturbed level the MPC's smallest clearance on {scene.name} exceeds its clearance at none",
          all(episodes[lv]["min_clearance"] > episodes["none"]["min_clearance"] for lv in levels[1:]),
          "it plans against obstacles grown by the uncertainty of its estimates, so it keeps more room")
see.check("the growth is zero at none and rises with the level: "
          + ", ".join(f"{lv} {g * 100:.1f} cm" for lv, g in level_growth.items()),
          level_growth["none"] == 0 and all(a < b for a, b in zip(list(level_growth.values()),
                                                                  list(level_growth.values())[1:])))
exact_straight, exact_weave = errors[(0.0, False)], errors[(turn_rate, False)]
see.check(f"exact velocities: the straight obstacle's prediction is exact ({exact_straight.max():.1e} m at most), "
          f"the weaving one's is {exact_weave[:, -1].mean() * 100:.2f} cm off after {H * DT:g} s",
          exact_straight.max() < 1e-9 and exact_weave[:, -1].mean() > 1e-3,
          "no sensor fixes a wrong model")
check(f"the weave's error grows faster than linearly: {exact_weave[:, -1].mean() * 100:.2f} cm at {H * DT:g} s, "
      f"more than twice the {exact_weave[:, mid_k - 1].mean() * 100:.2f} cm at {MID:g} s",
      exact_weave[:, -1].mean() > 2 * exact_weave[:, mid_k - 1].mean(), "the t^2 of a turn, not the t of a velocity error")
check(f"and it stays under v omega t^2 / 2 = {bound * 100:.2f} cm, the miss at the weave's largest turn rate",
      exact_weave[:, -1].max() <= bound * 1.05)
check(f"planning_obstacles' growth covers the weaving obstacle's prediction error at the middle of the horizon in "
      f"{covered.sum()} of {len(covered)} predictions (estimated velocities)", covered.mean() >= 0.8)
see.number(f"{steps:,} training steps per run, {updates['nominal']} PPO updates"
           + ("; far too few to learn, so Step 4's numbers show how the comparison is made, not what it finds"
              if args.quick else ""))
for level in ("none", "harsh"):
    see.number(compare_counts("randomised", counts["randomised"][level], "nominal", counts["nominal"][level], n)
               + f", evaluated at {level}",
               "in the perfect simulator, where randomising can only cost" if level == "none"
               else "at the harshest level, where randomising should pay")
see.check(f"the randomised run's episodes meet every level ({', '.join(f'{lv} {drawn.count(lv)}' for lv in levels)} "
          "of 40 seeds); the nominal run's never leave none; budgets and scenes are the same",
          set(drawn) == set(levels) and not runs["nominal"].env.perturb.enabled
          and runs["randomised"].total_timesteps == runs["nominal"].total_timesteps
          and runs["randomised"].env.difficulty == runs["nominal"].env.difficulty)
see.noise(f"{n} scenes and one seed per run, one episode = {100 / n:.3g} %; a learned policy's robustness is a claim "
          "over several seeds")

shipped = CHECKPOINT_DIR / "standard_2d_ppo-smdp-mpc_s0.pt"
see.exercise("the scenes: every controller without learning on the whole held-out suite at every level, "
             "each perturbed level seen through three independent draws of its noise and obstacle motion.",
             "the MPC alone loses some success as the level rises; greedy, which ignores obstacles, collides at "
             "every level; the planner plans against one snapshot of the obstacles and suffers most where they weave. "
             "Guess first how far apart one level's three draws are: a scene solved only now and then counts 0 or 1 "
             "by its draw's luck, which is why the table pools them.",
             f"arl robustness --stage 2d --controllers mpc greedy planner --suite suites/heldout_2d.json "
             f"--draws 3 --workers 1 --out {out / 'ex12_rob_2d'}",
             f"{out / 'ex12_rob_2d'}/table.md and robustness.png with Step 2's single scene, and the per-draw files "
             f"{out / 'ex12_rob_2d'}/evals/mpc_moderate*.json against the pooled cell.")
see.exercise("the 2D hybrid's MPC where its QP needs slack: the QP is always feasible (a slack takes any "
             "violation), yet at its slack penalty of 1e5 OSQP calls it infeasible wherever a plan would need "
             "slack, and the arm brakes there (mpc_fallbacks). Hand those QPs to CLARABEL and follow their "
             "slack plans instead.",
             "guess first: fewer collisions (the plan keeps the goal in view) or more (the brake was doing the "
             "avoiding)? checkpoints/README.md measured three seeds on two tuning suites. At the MPC alone's "
             "penalty of 1e3 OSQP solves every step, and the setting changes nothing.",
             f"arl bench slack --checkpoint {shipped} --mpc --penalties 1e3 1e5 --suite suites/tune_wide_2d.json "
             f"--on-infeasible brake clarabel --level moderate --draws 3 --json {out / 'ex12_infeasible.json'}",
             "each row's successes and collisions, and its fallbacks and re-solves, brake against clarabel at "
             "each penalty.")
see.exercise("the hybrid with domain randomisation: the standard preset with a level drawn per episode.",
             "guess first: above the shipped hybrid at harsh? docs/results/robustness_dr_2d.md measured three "
             "seeds of each: no gain at harsh, where the failures happen under the MPC (time run out, or collisions), "
             "which the 2D high level never trains with (it trains over the options' P-control).",
             "arl train --algo ppo-smdp-mpc --preset standard --set "
             f"'env.perturb.randomize=[\"none\",\"mild\",\"moderate\",\"harsh\"]' --out {out / 'ex12_dr'}",
             f"arl robustness --controllers mpc ppo-smdp-mpc --checkpoint {out / 'ex12_dr'} --out "
             f"{out / 'ex12_rob_dr'}, and the same with --checkpoint {shipped}.")
see.show()
