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
# # Tutorial 05: the hybrid controller, and what its learning adds
#
# Paper section III-C.
# `python tutorials/05_hybrid_controller.py [--quick] [--checkpoint PATH] [--checkpoint-3d PATH] [--out DIR]`
#
#     RL policy:   global planning: picks a macro-action (option), its parameter and its duration;
#     MPC module:  local precision and obstacle avoidance (eq. 7), here under every option step.
#
# The question this tutorial asks of the trained hybrid: **on the same scenes, how much
# better is it than what needs no learning?** Four rows, each on the same held-out scenes:
#
# * the MPC alone (eq. 7 toward the goal: no high level at all);
# * fixed option scripts, typed by hand: Move to Configuration on one of its four sides
#   (`c++`, `c+-`, `c-+`, `c--`: which way the base turns, which way the elbow bends), then
#   Move to Waypoint to the goal; the *best single script* is the one that solves the most of
#   these scenes (picked on these scenes, so it is an optimistic hand-written row);
# * the trained hybrid (the shipped `standard` checkpoint, nothing trains here);
# * the planner row: OMPL's RRT-Connect in joint space, tracked by the same MPC.
#
# Everything is computed when the tutorial runs, from whatever checkpoint it is given.

# %%
from dataclasses import replace

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from arl.bench.bench_options import SEQUENCES  # noqa: E402
from arl.bench.bench_options import episode as fixed_script  # noqa: E402
from arl.bench.bench_options import sequences as fixed_sequences  # noqa: E402
from arl.shared.control.hybrid import HybridLowLevel  # noqa: E402
from arl.shared.control.options import (  # noqa: E402
    MOVE_TO_CONFIGURATION,
    MOVE_TO_WAYPOINT,
    OPTION_NAMES,
    OptionsConfig,
    OptionsWrapper,
    RecoveryConfig,
)
from arl.shared.errors import ToolkitError  # noqa: E402
from arl.shared.experiments.shipped import CHECKPOINT_DIR  # noqa: E402
from arl.shared.resources import suites_dir  # noqa: E402
from arl.shared.runs.agents import controller_for_agent, load_agent  # noqa: E402
from arl.shared.runs.evaluation import outcome_of, run_episode  # noqa: E402
from arl.shared.runs.registry import make_controller  # noqa: E402
from arl.shared.task.env import ArmReachEnv  # noqa: E402
from arl.shared.task.scenario import load_suite_for_stage  # noqa: E402
from arl.shared.viz.replay import save_replay  # noqa: E402
from arl.shared.viz.scenes import plot_trajectory  # noqa: E402
from expected_output import WhatYouShouldSee, compare_counts, sample  # noqa: E402
from tutorial_setup import arguments, parser, show  # noqa: E402

SHIPPED = {stage: CHECKPOINT_DIR / f"standard_{stage}_ppo-smdp-mpc_s0.pt" for stage in ("2d", "3d")}

cli = parser("Tutorial 05: the hybrid controller, and what its learning adds (paper section III-C).")
cli.add_argument("--checkpoint", default=str(SHIPPED["2d"]), help="a 2D ppo-smdp-mpc checkpoint (default: the shipped one)")
cli.add_argument("--checkpoint-3d", default=str(SHIPPED["3d"]),
                 help="a 3D ppo-smdp-mpc checkpoint (default: the shipped one)")
args = arguments(cli)
out = args.out
see = WhatYouShouldSee()


def load(path: str, stage: str):
    """The agent and its config; a checkpoint that does not load ends the tutorial with the reason."""
    try:
        agent, config = load_agent(path)
    except ToolkitError as error:
        raise SystemExit(f"{path} does not load ({error}); pass another with --checkpoint"
                         + ("" if stage == "2d" else "-3d")) from None
    if config.algo != "ppo-smdp-mpc" or config.stage != stage:
        raise SystemExit(f"{path} holds a {config.stage} {config.algo} agent; this tutorial needs a {stage} ppo-smdp-mpc one")
    return agent, config


def signature(option: int, param) -> str:
    """A decision in words: which option, and for Move to Configuration which side (the signs of its parameter)."""
    if option == MOVE_TO_CONFIGURATION:
        signs = "".join("+" if p > 0 else ("-" if p < 0 else "0") for p in np.asarray(param)[:2])
        return f"configuration {signs}"
    if option == MOVE_TO_WAYPOINT:
        return "waypoint at the goal" if float(np.linalg.norm(param)) < 1e-3 else "waypoint off the goal"
    return OPTION_NAMES[option].replace("_", " ")


def compressed(decisions: list[str]) -> list[str]:
    """Consecutive equal decisions merged: a script's shape, whatever the number of repeats."""
    return [d for k, d in enumerate(decisions) if k == 0 or d != decisions[k - 1]]


class RecordingHybrid:
    """The trained hybrid's controller, keeping each decision's option and parameter from its executor."""

    def __init__(self, controller):
        self.inner = controller
        self.log: list[tuple[int, np.ndarray, int]] = []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def reset(self, env):
        self.log = []
        self.inner.reset(env)

    def act(self, obs, info):
        before = self.inner.decisions
        action = self.inner.act(obs, info)
        if self.inner.decisions > before:
            ex = self.inner.executor
            self.log.append((int(ex.option), np.array(ex.param, dtype=float), int(ex.duration)))
        return action


def script_decisions(name: str) -> list[str]:
    """What a fixed script decides, in the words of :func:`signature`."""
    sides = SEQUENCES[name]
    reach = signature(MOVE_TO_WAYPOINT, np.zeros(2))
    return [reach] if sides is None else [signature(MOVE_TO_CONFIGURATION, np.array(sides)), reach]


# %% [markdown]
# ## Step 1. What is learned and what is hand-written
# The MPC (eq. 7, its weights chosen by hand), the three options' targets, Move to
# Configuration's four sides and every fixed script are hand-written. The trained high level
# learns only the choice: per state, which option, its parameter and its duration.

# %%
agent, config = load(args.checkpoint, "2d")
print(f"checkpoint {args.checkpoint}: {config.algo}, {config.total_timesteps:,} steps, preset {config.preset!r}, "
      f"seed {config.seed}; its high level picks one of {config.options.num_options} options:")
for k, name in enumerate(OPTION_NAMES[:config.options.num_options]):
    print(f"  {k} {name}")
print(f"The whole-arm MPC executes every step of them (mpc_role {config.hybrid.mpc_role!r}): Move to Waypoint and")
print(f"Avoid Obstacle give it an end-effector reference (layer mpc-filter; the goal itself within "
      f"{config.hybrid.goal_radius} m, layer mpc-goal), Move to Configuration a joint target (layer mpc-configuration).")
print(f"It trained with {config.hybrid.train_low_level!r} under its options (hybrid.train_low_level).")
print(f"Its MPC pays {config.hybrid.mpc.slack_penalty:g} per metre a plan cuts into an obstacle's margin "
      f"(hybrid.mpc.slack_penalty; the default is {type(config.hybrid.mpc)().slack_penalty:g}): the larger, the "
      "harder the constraint. `arl bench slack` measures what it does (checkpoints/README.md).")
recovery = config.options.recovery
print(f"Hand-written too, in use only: where the arm stalls with a joint at its limit, Move to Configuration "
      f"once ({'on' if recovery.reconfigure else 'off'}, options.recovery.reconfigure); where it stalls among "
      f"still obstacles, Move to Configuration once to a goal configuration clear of them "
      f"({'on' if recovery.clear_configuration else 'off'}, options.recovery.clear_configuration), then detours "
      f"({', '.join(recovery.sides) or 'none'}, options.recovery.sides).")
if config.ppo.imitation.scenes:
    print(f"Before PPO its high level was cloned from {config.ppo.imitation.scenes} demonstrated training scenes "
          "(ppo.imitation): each scene run under the fixed scripts of Step 2, the fastest one that reached the goal "
          f"imitated; PPO then trained it at learning rate {config.ppo.learning_rate:g}.")

# %% [markdown]
# ## Step 2. The four rows on the same held-out scenes

# %%
suite = load_suite_for_stage(suites_dir() / "heldout_2d.json", "2d")
# --quick: the first blocker and the first two walls (the kinds where the MPC alone stalls); else every scene
per_kind = {"blocker": 1, "wall": 2} if args.quick else {kind: None for kind in dict.fromkeys(s.group for s in suite)}
kinds = tuple(per_kind)
scenes = [s for kind in kinds for s in [s for s in suite if s.group == kind][:per_kind[kind]]]
print(f"{len(scenes)} held-out scenes: " + ", ".join(f"{sum(s.group == k for s in scenes)} {k}" for k in kinds))
env = ArmReachEnv("2d", config.env)
options_env = OptionsWrapper(ArmReachEnv("2d", config.env), OptionsConfig(low_level=HybridLowLevel()))
hybrid = RecordingHybrid(controller_for_agent(agent, config))
rows: dict[str, list[dict]] = {name: [] for name in [*SEQUENCES, "hybrid", "planner"]}
hybrid_decisions: list[list[str]] = []
for scene in scenes:
    for name, sides in SEQUENCES.items():
        success, collided, steps = fixed_script(options_env, scene, sides)
        rows[name].append({"success": success, "collided": collided, "steps": steps})
    episode, _ = run_episode(env, hybrid, scene)
    rows["hybrid"].append(episode)
    hybrid_decisions.append([signature(o, p) for o, p, _ in hybrid.log])
    rows["planner"].append(run_episode(env, make_controller("planner", 2), scene)[0])


def successes(name, kind=None):
    return sum(r["success"] for r, s in zip(rows[name], scenes) if kind is None or s.group == kind)


scripts = [name for name in SEQUENCES if name != "mpc"]
best_script = max(scripts, key=lambda name: (successes(name), -sum(r["steps"] for r in rows[name])))
oracle = sum(any(rows[name][i]["success"] for name in SEQUENCES) for i in range(len(scenes)))
n = len(scenes)
label = {"mpc": "MPC alone", "hybrid": "trained hybrid", "planner": "planner (RRT-Connect + MPC)",
         **{name: f"script {name}" for name in scripts}}
print(f"  {'row':<30}" + "".join(f"{k:>10}" for k in kinds) + f"{'all':>8}")
for name in rows:
    mark = "  <- best single script" if name == best_script else ""
    print(f"  {label[name]:<30}" + "".join(f"{successes(name, k):>7}/{sum(s.group == k for s in scenes):<2}"
                                           for k in kinds) + f"{successes(name):>5}/{n}{mark}")
print(f"  {'best script per scene':<30}{'':>{10 * len(kinds)}}{oracle:>5}/{n}  (a high level that always picked "
      "the right script)")
gain_total = successes("hybrid") - successes("mpc")
gain_script = successes(best_script) - successes("mpc")
gain_learned = successes("hybrid") - successes(best_script)
print(f"\nOver the MPC alone the trained hybrid gains {gain_total:+d} scene(s). The best single script, typed by "
      f"hand, gains {gain_script:+d}: that part needs no learning. What the learned choice adds beyond it: "
      f"{gain_learned:+d}.")

# %% [markdown]
# ## Step 3. A scene where the learned choice is none of the scripts, and wins
# The hybrid's decisions come from its executor (option and parameter at each new decision).
# A scene qualifies when the hybrid's sequence of decisions is none of the fixed scripts' and it
# succeeds where every script fails, or, failing that, succeeds in fewer steps than every
# script that succeeds.

# %%
found, how = None, ""
for strict in (True, False):
    for i in range(len(scenes)):
        h = rows["hybrid"][i]
        if not h["success"] or any(compressed(hybrid_decisions[i]) == script_decisions(name) for name in SEQUENCES):
            continue
        solved = [name for name in SEQUENCES if rows[name][i]["success"]]
        if strict and not solved:
            found, how = i, "every fixed script fails here"
        elif not strict and all(h["steps"] < rows[name][i]["steps"] for name in solved):
            found, how = i, (f"it takes {h['steps']} steps, the fastest script "
                             f"{min(rows[name][i]['steps'] for name in solved)}")
        if found is not None:
            break
    if found is not None:
        break
learned_win = found is not None
if not learned_win:
    print("On these scenes no such scene exists: wherever the hybrid succeeds, it either decides like one of the "
          "fixed scripts or a script does as well. Its gains here are the scripts'.")
    found = 0
    print(f"The trained hybrid's own episode on the first scene, {scenes[0].name}, to look at all the same:")
else:
    print(f"{scenes[found].name}: {how}.")
scene = scenes[found]
print(f"  the hybrid decided: {' -> '.join(compressed(hybrid_decisions[found]))}")
for name in SEQUENCES:
    r = rows[name][found]
    print(f"  script {name:<4} ({' -> '.join(script_decisions(name))}): "
          f"{'success' if r['success'] else ('collision' if r['collided'] else 'timeout')} after {r['steps']} steps")
episode, trajectory = run_episode(env, hybrid, scene, record=True)
options = [o for o in trajectory["option"] if o is not None]
by_option = {name: options.count(name) for name in OPTION_NAMES if options.count(name)}
decided = [o for o, new in zip(trajectory["option"], trajectory["decision"]) if new]
print(f"  the replayed episode: {outcome_of(episode)} after {episode['steps']} steps, {episode['decisions']} "
      f"decisions; steps by option {by_option}; layers {episode.get('layers', {})}")
show(plot_trajectory(trajectory, out / f"05_hybrid_{scene.name}.png",
                     title=f"trained hybrid on {scene.name}: {outcome_of(episode)} after {episode['steps']} steps"),
     "picture")
show(save_replay(trajectory, out / f"05_hybrid_{scene.name}.gif",
                 title=f"trained hybrid on {scene.name}: {outcome_of(episode)}"),
     "replay (its caption names the running option at every step)")
_, alone_trajectory = run_episode(env, make_controller("mpc", 2), scene, record=True)
show(save_replay(alone_trajectory, out / f"05_mpc_alone_{scene.name}.gif",
                 title=f"MPC alone on {scene.name}: {alone_trajectory['outcome']}"), "replay of the MPC alone")
env.close()
options_env.close()

# %% [markdown]
# ## Step 4. The same question in 3D
# The 3D hybrid (KUKA iiwa) against the same hand-written rows, on held-out 3D scenes, and four more:
# the detours (`d-left`, `d-right`, `d-over`, `d-under`), Move to Waypoint first to a point beside
# the goal on that side of the straight path, then the goal. A 3D wall is a shield, a bowl of three
# spheres in front of the goal: the MPC alone stops at its bottom, and a configuration turn does not
# lift the end effector over its rim, but a detour does. The 3D `standard` hybrid is cloned from
# demonstrations of the goal and the four detours before PPO (`ppo.imitation.sequences`), and in use
# it hands a stall to a hand-written fallback (`options.recovery`): where the end effector has not
# come 2 cm closer to the goal in 25 steps, the next decisions are, once, Move to Configuration to the
# goal's inverse-kinematics solution if a joint is at its limit (a base swung to the end of its range
# cannot reach a goal beyond it by small motions), else, where no obstacle moves, once Move to
# Configuration to the goal solution nearest the joints that keeps every link clear of the obstacles
# (an arm a few centimetres short of the goal is held by a link on the shield's rim, not by its end
# effector), then a detour on a side not yet tried. The row `hybrid, no recovery` is the same
# checkpoint without it: what the learned choice does on its own.

# %%
agent_3d, config_3d = load(args.checkpoint_3d, "3d")
suite_3d = load_suite_for_stage(suites_dir() / "heldout_3d.json", "3d")
kinds_3d = ("wall",) if args.quick else tuple(dict.fromkeys(s.group for s in suite_3d))  # --quick: one wall
scenes_3d = [s for kind in kinds_3d for s in [s for s in suite_3d if s.group == kind][:(1 if args.quick else None)]]
env_3d = ArmReachEnv("3d", config_3d.env)
options_3d = OptionsWrapper(ArmReachEnv("3d", config_3d.env), OptionsConfig(low_level=HybridLowLevel()))
sequences_3d = fixed_sequences("3d", detours=True)
rows_3d: dict[str, list[bool]] = {name: [] for name in [*sequences_3d, "hybrid", "no recovery", "planner"]}
alone_3d = replace(config_3d, options=replace(config_3d.options, recovery=RecoveryConfig()))
hybrid_3d = controller_for_agent(agent_3d, config_3d)
hybrid_3d.reset_diagnostics()
for scene in scenes_3d:
    for name, sides in sequences_3d.items():
        rows_3d[name].append(fixed_script(options_3d, scene, sides)[0])
    rows_3d["hybrid"].append(run_episode(env_3d, hybrid_3d, scene)[0]["success"])
    rows_3d["no recovery"].append(run_episode(env_3d, controller_for_agent(agent_3d, alone_3d), scene)[0]["success"])
    rows_3d["planner"].append(run_episode(env_3d, make_controller("planner", 3), scene)[0]["success"])
env_3d.close()
options_3d.close()
n_3d = len(scenes_3d)
scripts_3d = [name for name in sequences_3d if name != "mpc"]
best_3d = max(scripts_3d, key=lambda name: sum(rows_3d[name]))
detours_3d = hybrid_3d.diagnostics().get("recovery_detours", 0)
reconfigurations_3d = hybrid_3d.diagnostics().get("recovery_reconfigurations", 0)
clear_3d = hybrid_3d.diagnostics().get("recovery_clear_configurations", 0)
label_3d = {**label, "no recovery": "hybrid, no recovery", **{name: f"script {name}" for name in scripts_3d}}
print(f"checkpoint {args.checkpoint_3d}: {config_3d.total_timesteps:,} 3D steps; {n_3d} held-out 3D scene(s) "
      f"({', '.join(kinds_3d)})")
for name, results in rows_3d.items():
    print(f"  {label_3d[name]:<30} {sum(results)}/{n_3d}" + ("  <- best single script" if name == best_3d else ""))

# %% [markdown]
# ## What you should see

# %%
see.number(f"MPC alone {sample(successes('mpc'), n)}", "its local minima: in front of a blocker, at a wall")
see.number(f"best single script ({best_script}, hand-written, picked on these scenes) {sample(successes(best_script), n)}")
see.number(compare_counts("trained hybrid", successes("hybrid"), "MPC alone", successes("mpc"), n),
           f"the whole gain over the MPC alone: {gain_total:+d} scene(s)")
see.number(compare_counts("trained hybrid", successes("hybrid"), f"script {best_script}", successes(best_script), n),
           f"what the learned choice adds beyond the best hand-written script: {gain_learned:+d} scene(s); "
           f"the best script per scene would reach {oracle}/{n}")
see.number(compare_counts("planner", successes("planner"), "trained hybrid", successes("hybrid"), n),
           "the planner needs no training but a model of every obstacle and a planning call every half second")
walls = [i for i, s in enumerate(scenes) if s.group == "wall"]
wall_scripts = sum(any(rows[name][i]["success"] for name in scripts) for i in walls)
wall_mpc = sum(rows["mpc"][i]["success"] for i in walls)
see.check(f"on the {len(walls)} wall(s) some fixed configuration script succeeds {wall_scripts} time(s), the MPC "
          f"alone {wall_mpc}", wall_scripts > wall_mpc,
          "Move to Configuration, hand-written, gets round what the reactive MPC cannot: that gain is not learned")
if not learned_win:
    see.number("no scene here where the learned choice differs from every script and wins",
               "the hybrid's successes on these scenes are decisions a fixed script also makes")
else:
    see.check(f"{scenes[found].name}: the learned decisions ({' -> '.join(compressed(hybrid_decisions[found]))}) are "
              f"none of the fixed scripts', and the hybrid wins ({how})", True,
              "what a high level that decides per state can do and a script cannot")
per_decision = {name: decided.count(name) for name in dict.fromkeys(decided)}
see.check(f"the replay's counts come from the executor's own record: {episode['decisions']} decisions "
          f"({', '.join(f'{k} {name}' for name, k in per_decision.items())}), {episode['steps']} steps "
          f"({', '.join(f'{k} {name}' for name, k in by_option.items())})",
          len(decided) == episode["decisions"] and sum(by_option.values()) == episode["steps"])
see.number(f"3D: MPC alone {sum(rows_3d['mpc'])}/{n_3d}, best script ({best_3d}) {sum(rows_3d[best_3d])}/{n_3d}, "
           f"trained hybrid {sum(rows_3d['hybrid'])}/{n_3d}, planner {sum(rows_3d['planner'])}/{n_3d}")
see.number(compare_counts("3D hybrid", sum(rows_3d["hybrid"]), "the same without its recovery",
                          sum(rows_3d["no recovery"]), n_3d),
           f"the hand-written fallback started {detours_3d} detour(s), {reconfigurations_3d} reconfiguration(s) and "
           f"{clear_3d} move(s) to a clear configuration on these scenes (recovery sides: "
           f"{', '.join(config_3d.options.recovery.sides) or 'none'}; reconfiguration at a joint limit: "
           f"{'on' if config_3d.options.recovery.reconfigure else 'off'}; clear configuration: "
           f"{'on' if config_3d.options.recovery.clear_configuration else 'off'}): what it adds is not learned")
see.noise(f"{n} 2D scenes: one scene = {100 / n:.3g} %; one checkpoint (seed {config.seed}); the best script was "
          "picked on the same scenes it is scored on, which flatters it")
see.exercise("the scenes: every held-out kind, 10 scenes each (no --quick).",
             "the MPC alone fails mostly on blockers and walls; the best script gains walls; whether the hybrid "
             "beats the best script, and by how much, is the question.",
             "python tutorials/05_hybrid_controller.py",
             "the table of Step 2 against the quick one, and whether Step 3 finds a scene.")
see.exercise("what the warm start does: the same run without its demonstrations, at the paper's step size.",
             "PPO alone finds the side round a wall later and not on every seed: fewer walls and blockers than "
             "the shipped hybrid; the run's own step-0 checkpoint (cloned, before PPO) is already close to it.",
             "arl train --algo ppo-smdp-mpc --preset standard --set ppo.imitation.scenes=0 ppo.learning_rate=3e-4 "
             f"--out {out / 'ex05_no_demos'}",
             f"python tutorials/05_hybrid_controller.py --checkpoint {out / 'ex05_no_demos'} against the shipped "
             "checkpoint's Step 2.")
see.exercise("the 3D stall recovery's window, on the tuning shields.",
             "without it the learned high level gets round few shields; a short window also fires where an "
             "obstacle passes, a long one leaves less time for the detour.",
             f"python -m arl.bench.bench_recovery --checkpoint {args.checkpoint_3d} --suite suites/tune_walls_3d.json "
             "--suite suites/tune_moving_3d.json --windows 10 25 60",
             "its off row against its window rows, suite by suite.")
see.show()
