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
# # Tutorial 08: a small version of the paper's comparison, and how to read it
#
# Section VI, Table I, Figs. 5-9.
# `python tutorials/08_small_comparison.py [--quick] [--seeds 0 1] [--out DIR]`
#
# The paper's ablation trains PPO, PPO+SMDP and PPO+SMDP+MPC and reports
# success rate, average reward, episode length and the goal distance of failed
# episodes. A comparison only means something if the methods get the same
# budget, seeds, curriculum and test scenarios, and if something simpler is
# measured beside them. `arl.shared.experiments.compare` (the engine of `arl compare`) does
# exactly that, adding three baselines the paper does not report: the MPC
# alone, greedy (straight line) and random.
#
# 1. the comparison's settings;
# 2. run it: train every learned method, evaluate all six on one seeded suite;
# 3. read table.md: intervals, the verdict in words, our numbers beside the paper's Table I;
# 4. read it scenario by scenario: which methods did the same thing, and why;
# 5. run it again: finished runs and evaluations are reused (resumable);
# 6. one scenario replayed under the hybrid and under the MPC alone.
#
# `--quick`: one seed, 3k steps per method (a few updates each, printed) and one scenario
# per difficulty level -- far too little to learn or to rank the methods; it shows the
# machinery, and Step 4 says what the numbers it gives mean (a learned method that wins
# here wins with what its hand-written options do, not with what it learned). Without
# `--quick`: the `quick` preset (100k steps) with seeds 0 and 1 on the default 40-scenario
# suite (10-15 minutes on 2 cores). The full three-seed run is
# `arl compare --stage 2d --preset quick --seeds 0 1 2 --out DIR`; docs/results holds the
# `standard` comparisons.

# %%
import json
import shutil
import time
from pathlib import Path

import numpy as np
from arl.shared.control.config import HybridConfig
from arl.shared.control.options import OPTION_NAMES
from arl.shared.errors import ToolkitError
from arl.shared.experiments.compare import (
    LABELS,
    LEARNED,
    CompareConfig,
    comparison_suite,
    evaluation_env_config,
    run_comparison,
)
from arl.shared.runs.agents import make_policy_controller
from arl.shared.runs.evaluation import outcome_of, run_episode
from arl.shared.runs.registry import make_controller
from arl.shared.task.env import ArmReachEnv
from arl.shared.viz.curves import read_progress
from arl.shared.viz.replay import ReplayOptions, save_replay
from expected_output import WhatYouShouldSee, sample
from tutorial_setup import SpawnedWorkersSkipThisFile, arguments, parser, show


def label(name: str) -> str:
    return LABELS.get(name, name)


def episodes_of(target: Path, name: str, seed: int) -> list[dict]:
    """One method's per-scenario evaluation records (suite order), from the comparison's cache."""
    folder = "evals" if name in LEARNED else "baselines"
    return json.loads((target / folder / f"{name}_s{seed}.json").read_text())["episodes"]


def decision_profile(controller, suite, env) -> dict:
    """An options agent's deterministic decisions over the suite, per option, from the executor's record
    (the recorded episodes' ``option`` and ``duration`` at each new decision)."""
    per_option = {name: {"decisions": 0, "durations": [], "steps": 0} for name in OPTION_NAMES}
    offsets = []
    for scenario in suite:
        _, tr = run_episode(env, controller, scenario, record=True)
        for name in tr["option"]:
            if name is not None:
                per_option[name]["steps"] += 1
        for t in np.flatnonzero(tr["decision"]):
            name = tr["option"][t]
            per_option[name]["decisions"] += 1
            per_option[name]["durations"].append(int(tr["duration"][t]))
            if name == "move_to_waypoint":
                distance = float(np.linalg.norm(tr["ee"][t] - tr["goal"]))
                offsets.append(float(np.linalg.norm(tr["waypoint"][t] - tr["goal"])) / max(distance, 1e-9))
    decisions = sum(v["decisions"] for v in per_option.values())
    return {"decisions": decisions,
            "share": {k: v["decisions"] / max(decisions, 1) for k, v in per_option.items()},
            "steps": {k: v["steps"] for k, v in per_option.items()},
            "duration": {k: float(np.mean(v["durations"])) if v["durations"] else float("nan")
                         for k, v in per_option.items()},
            "offset": float(np.mean(offsets)) if offsets else float("nan")}


cli = parser("Tutorial 08: a small version of the paper's comparison, and how to read it (section VI, Table I).")
cli.add_argument("--seeds", type=int, nargs="+", help="training seeds (default: 0 with --quick, else 0 1)")
args = arguments(cli)
out = args.out
see = WhatYouShouldSee()

if args.quick:
    # tiny on purpose: 1 scenario per level, short rollouts so 3k steps are a few updates
    config = CompareConfig(seeds=tuple(args.seeds or (0,)), timesteps=3_000, per_level=1, workers=1,
                           overrides=("n_steps=64", "eval_episodes=4"))
else:
    config = CompareConfig(seeds=tuple(args.seeds or (0, 1)))
target = out / "compare_08"


# %% [markdown]
# ## Step 1. The settings every method shares

# %%
budget = f"{config.timesteps:,}" if config.timesteps else "the preset's"
print(f"  stage {config.stage}, preset {config.preset}, seeds {list(config.seeds)}, {budget} training steps "
      f"per run, curriculum {'on' if config.curriculum else 'off'}")
print(f"  evaluation suite: default_suite('2d', per_level={config.per_level}, seed={config.suite_seed}) -- "
      "every difficulty level, including the moving obstacles the quick curriculum never trains on")
print(f"  {config.workers} worker processes with one torch thread each; the slow PPO+SMDP+MPC runs start first")
if config.overrides:
    print(f"  tutorial-only overrides for a short run (arl compare --set): {' '.join(config.overrides)}")


# %% [markdown]
# ## Step 2. Run the comparison

# %%
t0 = time.perf_counter()
with SpawnedWorkersSkipThisFile():  # the jobs run in worker processes (tutorial_setup says why this is needed)
    try:
        results = run_comparison(config, target, progress=False)
    except ToolkitError as err:   # a folder from an earlier execution with other settings or another version
        print(f"  {target} cannot be reused ({err}); running the comparison again")
        shutil.rmtree(target)
        results = run_comparison(config, target, progress=False)
print(f"into {target}: done in {time.perf_counter() - t0:.0f} s, {results['jobs_run']} jobs run, "
      f"{results['jobs_reused']} reused")
updates = {m: [len(read_progress(target / "runs" / f"{m}_s{r['seed']}")["timesteps"]) for r in results["methods"][m]["runs"]]
           for m in LEARNED}
print("  PPO updates per learned run: " + ", ".join(f"{label(m)} {u}" for m, u in updates.items()))


# %% [markdown]
# ## Step 3. table.md
# One row per method, mean [95 % CI] by a stratified bootstrap over scenarios (and seeds); the
# verdict paragraph compares the intervals, not the means.

# %%
print((target / "table.md").read_text())


# %% [markdown]
# ## Step 4. Reading it scenario by scenario (the first seed of each learned method)

# %%
methods = results["methods"]
suite = comparison_suite(config)
seed = config.seeds[0]
records = {name: episodes_of(target, name, seed if name in LEARNED else methods[name]["runs"][0]["seed"])
           for name in methods}
outcomes = {name: tuple(outcome_of(e) for e in eps) for name, eps in records.items()}
print("  " + f"{'scenario':<16}" + "".join(f"{label(m):>14}" for m in methods))
for i, scenario in enumerate(suite):
    print("  " + f"{scenario.name:<16}" + "".join(f"{outcomes[m][i]:>14}" for m in methods))
twins = [(a, b) for i, a in enumerate(methods) for b in list(methods)[i + 1:] if outcomes[a] == outcomes[b]]
for a, b in twins:
    print(f"  {label(a)} and {label(b)} have the same outcome on every scenario.")
env_config = evaluation_env_config(config)
env = ArmReachEnv("2d", env_config)
smdp_run = target / "runs" / f"ppo-smdp_s{seed}"
profile = decision_profile(make_policy_controller(smdp_run, "ppo-smdp"), suite, env)
move = "move_to_waypoint"
collapsed = profile["share"][move] >= 0.9 and profile["offset"] < 0.15
print(f"  PPO+SMDP's deterministic decisions over the suite: {profile['decisions']}, by option (share of decisions, "
      "mean chosen duration in steps):")
for name in OPTION_NAMES:
    if profile["share"][name]:
        print(f"    {name:<22} {100 * profile['share'][name]:5.1f} %   {profile['duration'][name]:6.1f} steps")
if collapsed:
    print("  That is 'go to the goal for a few steps, again and again': the options agent has collapsed into")
    print("  greedy (Move to Waypoint with parameter ~0 aims at the goal itself), which is what a policy")
    print("  learns first on open scenes.")
most = max(OPTION_NAMES, key=lambda k: profile["share"][k])
print(f"  Its most frequent decision is {most}.")
hybrid, alone = records["ppo-smdp-mpc"], records["mpc"]
differ = [i for i in range(len(suite)) if outcome_of(hybrid[i]) != outcome_of(alone[i])]
for i in differ:
    layers = hybrid[i].get("layers", {})
    total = max(sum(layers.values()), 1)
    share = ", ".join(f"layer {k} {100 * v / total:.0f} %" for k, v in sorted(layers.items()))
    print(f"  {suite[i].name}: PPO+SMDP+MPC {outcome_of(hybrid[i])} ({share} of its steps), MPC alone "
          f"{outcome_of(alone[i])}.")
if not differ:
    print("  PPO+SMDP+MPC and the MPC alone end every scenario the same way.")
configuration_steps = sum(e.get("layers", {}).get("mpc-configuration", 0) for e in hybrid)
all_steps = sum(sum(e.get("layers", {}).values()) for e in hybrid)
hybrid_wins = sum(h["success"] and not a["success"] for h, a in zip(hybrid, alone))
print(f"  Over the suite {configuration_steps} of PPO+SMDP+MPC's {all_steps} steps were Move to Configuration's "
      f"(layer mpc-configuration), after {updates['ppo-smdp-mpc'][0]} update(s).")
if configuration_steps and hybrid_wins:
    print(f"  It beats the MPC alone on {hybrid_wins} scene(s) this early: there the hand-written option does the work,")
    print("  not something the high level learned.")
elif not configuration_steps:
    print("  It decides like its untrained policy (Move to Waypoint toward the goal, which under the MPC is the MPC")
    print("  alone), which is why its outcomes follow the MPC alone's.")
print("  Questions worth asking of any such table: is the gap larger than the interval? does the learned")
print("  hybrid beat the MPC it contains (if not, what did learning add)? were the hard levels ever trained")
print("  on? The paper's Table I comes from 10M steps on the 3D arm, so compare orderings, not numbers.")


# %% [markdown]
# ## Step 5. Run it again: nothing is retrained or re-evaluated

# %%
t0 = time.perf_counter()
with SpawnedWorkersSkipThisFile():
    again = run_comparison(config, target, progress=False)
print(f"  {again['jobs_run']} jobs run, {again['jobs_reused']} reused, {time.perf_counter() - t0:.1f} s")


# %% [markdown]
# ## Step 6. One scenario under the hybrid and under the MPC alone, replayed

# %%
pick = differ[0] if differ else next((i for i, s in enumerate(suite) if s.obstacles), 0)
scenario = suite[pick]
for name, controller in (("ppo-smdp-mpc", make_policy_controller(target / "runs" / f"ppo-smdp-mpc_s{seed}",
                                                                 "ppo-smdp-mpc")),
                         ("mpc", make_controller("mpc", 2))):
    episode, trajectory = run_episode(env, controller, scenario, record=True)
    replay = save_replay(trajectory, out / f"08_{name}_{scenario.name}.gif",
                         ReplayOptions(length=8.0) if args.quick else None,
                         title=f"{label(name)} on {scenario.name}: {outcome_of(episode)}")
    print(f"  {label(name):<13} {outcome_of(episode)} after {episode['steps']} steps")
    show(replay, "replay")
print("  (in a replay the arm's colour is the layer that acted: the option's P-control or the MPC)")
env.close()

shutil.copy(target / "comparison.png", out / "08_comparison.png")
show(out / "08_comparison.png", "picture (Fig. 5 style)")
if min(min(u) for u in updates.values()) >= 6:
    shutil.copy(target / "learning_curves.png", out / "08_learning_curves.png")
    show(out / "08_learning_curves.png", "picture (Figs. 6-9 style)")
else:
    print(f"  (no learning curves: the fewest updates of a run is {min(min(u) for u in updates.values())}; tutorial "
          "07 draws a full run's)")
print(f"Everything else (table.csv, results.json, runs/, evals/, baselines/) is in {target}/")

n = len(suite)
n_runs = len(config.seeds)
for name, m in methods.items():
    k = sum(e["success"] for e in records[name])
    est = m["estimates"]["success_rate"]
    lo, hi = est["mean_ci"] or (float("nan"), float("nan"))
    see.number(f"{label(name)}: success {100 * est['mean']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] over "
               f"{m['n']} run(s); seed {seed if name in LEARNED else m['runs'][0]['seed']}: {sample(k, n)}")
trained = {m: [r["steps_trained"] for r in methods[m]["runs"]] for m in LEARNED}
target_steps = results["total_timesteps"]
see.check(f"every learned method trained exactly {target_steps:,} steps per seed ({trained})",
          all(steps == target_steps for runs in trained.values() for steps in runs),
          "identical budgets are what make the rows comparable (counted in primitive steps, so an SMDP "
          "decision of d steps counts d)")
see.number(f"verdict: {results['verdict']['text']}")
if len(results["verdict"]["best"]) > 1:
    see.noise(f"{n} scenarios x {n_runs} seed(s): one episode = {100 / (n * n_runs):.3g} % and one scene kind "
              f"has {config.per_level * n_runs} episode(s); the intervals overlap, so this size ranks nothing -- "
              "it shows the machinery")
see.number("PPO updates per learned run: " + ", ".join(f"{label(m)} {u}" for m, u in updates.items()),
           "too few to learn: every learned row is close to its untrained policy" if args.quick else
           "a run of the quick preset: enough to learn open reaching and a static blocker")
see.number("PPO+SMDP's decisions: " + ", ".join(f"{name} {100 * profile['share'][name]:.0f} % (mean duration "
                                                   f"{profile['duration'][name]:.1f})" for name in OPTION_NAMES
                                                   if profile["share"][name]),
           f"counted from the executor's record over the {n} scenarios; Move to Configuration runs to its own end, "
           "so its duration is long whatever d was chosen")
see.check(f"the per-option decision counts add up to the {profile['decisions']} decisions and the per-option steps "
          f"to the {sum(profile['steps'].values())} steps recorded",
          abs(sum(profile["share"].values()) - 1.0) < 1e-9 or profile["decisions"] == 0)
see.number(f"PPO+SMDP+MPC spent {configuration_steps} of {all_steps} steps in Move to Configuration and beat the MPC "
           f"alone on {hybrid_wins} scene(s)",
           ("Move to Configuration is hand-written: what it achieves after a few updates is not learning"
            if configuration_steps else "with no configuration change its decisions are the MPC alone's"))
see.number(f"hybrid against the MPC alone: different outcomes on {len(differ)} of {n} scenarios"
           + (f" ({', '.join(suite[i].name for i in differ)})" if differ else ""),
           "where the learned high level steers the hybrid somewhere the MPC alone would not go (or the reverse); "
           "Step 4 lists which layer acted how often")
see.check(f"running it again reused every job ({again['jobs_run']} run, {again['jobs_reused']} reused)",
          again["jobs_run"] == 0)
see.exercise("the budget and the sample: 2 seeds, 20k steps, 5 scenarios per level.",
             "the intervals shrink (roughly by sqrt of the episodes) and PPO+SMDP starts to leave greedy behind "
             "on the obstacle kinds; the ordering of the means may still change.",
                 f"arl compare --stage 2d --preset quick --seeds 0 1 --timesteps 20000 --per-level 5 --out {out / 'ex08'}",
             f"{out / 'ex08' / 'table.md'} against this tutorial's table.md: interval widths and the verdict paragraph.")
role = getattr(HybridConfig(), "mpc_role", "switch")
see.exercise(f"the hybrid's goal radius (the MPC tracks the goal itself below it), "
             f"{HybridConfig().goal_radius} m -> 0.4 m.",
             ("the MPC already executes every step (mpc_role 'filter'); within 0.4 m it tracks the goal instead of "
              "the option's waypoint, so the learned high level steers less" if role == "filter" else
              "the MPC acts on more steps")
             + ": PPO+SMDP+MPC's outcomes move toward the MPC alone's.",
                 "arl compare --stage 2d --preset quick --seeds 0 --timesteps 6000 --per-level 2 "
             f"--methods ppo-smdp-mpc mpc --set n_steps=256 hybrid.goal_radius=0.4 --out {out / 'ex08_radius'}",
             f"the PPO+SMDP+MPC row of {out / 'ex08_radius' / 'table.md'} against this one's.")
see.exercise("watch every episode of the hybrid instead of one.",
             "its failures are where its options stall or steer it wrong, not MPC collisions (collision rate 0).",
             f"arl evaluate --controller ppo-smdp-mpc --checkpoint {target / 'runs' / f'ppo-smdp-mpc_s{seed}'} "
                 f"--episodes 8 --record {out / 'ex08_record'}",
             f"the GIFs in {out / 'ex08_record'}: the arm's colour names the layer that acted.")
see.show()
