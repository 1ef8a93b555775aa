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
# # Tutorial 07: a training run, its learning curve and its evaluation
#
# Paper sections IV-B/C, V, VI, VII-A.
# `python tutorials/07_quick_check_training.py [--quick] [--algo ppo-smdp] [--curve CSV] [--out DIR]`
#
# The paper trains for 10M steps on the 3D KUKA. The toolkit's first question is smaller:
# does the whole loop learn at all, in minutes, on the 2D arm?
#
# 1. the `quick` preset: what it changes from the paper's section V and why;
# 2. train (the same `train()` as `arl train`) into `OUT/run_07/`, with the curriculum of
#    section VII-A (open reaching, then static obstacles);
# 3. read the run's progress.csv, and the learning curve of a full run: the shipped
#    `standard` hybrid's training (`--curve`), the curve a student should see;
# 4. evaluate the tutorial's agent beside the greedy and random baselines on a held-out
#    seeded suite, with the paper's four metrics (section VI);
# 5. one episode it wins and one it loses, drawn and replayed.
#
# `--quick` trains a few updates (6k steps, 128 decisions per update and env copy): the
# mechanism, not learning, and the tutorial says so. Without it, the preset's 100k steps
# (1-2 minutes for ppo or ppo-smdp). The run directory is kept: tutorial 10 promotes it.

# %%
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
from arl.shared.control.options import OPTION_NAMES
from arl.shared.runs.agents import make_policy_controller
from arl.shared.runs.checkpoints import read_checkpoint
from arl.shared.runs.config import make_preset
from arl.shared.runs.evaluation import evaluate, format_summary_table, outcome_of, run_episode
from arl.shared.runs.registry import make_controller
from arl.shared.runs.training import train
from arl.shared.task.env import ArmReachEnv
from arl.shared.task.suites import default_suite
from arl.shared.viz.curves import read_progress
from arl.shared.viz.replay import save_replay
from arl.shared.viz.scenes import plot_trajectory
from expected_output import WhatYouShouldSee, compare_counts, sample, verdict_line, within_noise
from tutorial_setup import (
    arguments,
    describe_curve,
    drop_unloadable_run,
    parser,
    plot_curve,
    read_curve,
    shipped_curve,
    show,
)


def prepare_run(run: Path, config) -> tuple[bool, str]:
    """``(resume, what)``: reuse a finished run, resume an unfinished one, or start afresh."""
    drop_unloadable_run(run)
    latest = run / "checkpoints" / "latest.pt"
    if not latest.exists():
        if run.exists():
            shutil.rmtree(run)  # stopped before its first checkpoint: nothing worth keeping
        return False, "training a new run"
    state = read_checkpoint(latest)
    if state["algo"] != config.algo:
        raise SystemExit(f"{run} holds a {state['algo']} run; pass --algo {state['algo']} or another --out")
    if state["timesteps"] >= config.total_timesteps:
        return True, f"reusing the finished run ({state['timesteps']:,} steps; delete {run} to retrain)"
    return True, f"resuming the run from step {state['timesteps']:,}"


cli = parser("Tutorial 07: a training run, its learning curve and its evaluation (sections IV-B/C, V, VI, VII-A).")
cli.add_argument("--algo", default="ppo-smdp", choices=("ppo", "ppo-smdp", "ppo-smdp-mpc"),
                 help="ppo-smdp-mpc is slower per step (its MPC); see `arl demo`")
cli.add_argument("--curve", default=str(shipped_curve("2d")),
                 help="a full run's progress.csv for Step 3's learning curve (default: the shipped 2D run's)")
args = arguments(cli)
out = args.out
see = WhatYouShouldSee()

# %% [markdown]
# ## Step 1. The quick preset against the paper's configuration (section V)

# %%
config = make_preset("quick", args.algo, "2d")
paper = make_preset("paper", args.algo, "2d")
for name in ("learning_rate", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_coef", "ent_coef",
             "normalize_reward"):
    print(f"  {name:<17} paper {str(getattr(paper.ppo, name)):<8} quick {getattr(config.ppo, name)}")
print(f"  {'total_timesteps':<17} paper {paper.total_timesteps:<8,} quick {config.total_timesteps:,}")
print(f"  reward weights: paper {paper.env.reward.w_coll:g} per collision, "
      f"quick {config.env.reward.w_coll:g} (tutorial 02 shows why)")
cur = config.curriculum
print(f"  curriculum (section VII-A): levels {list(cur.levels)} (0 open, 1 static obstacles); "
      f"promote when {cur.window} episodes at a level succeed >= {cur.promote_at:.0%}")
print(f"  options: {config.options.num_options} ({', '.join(OPTION_NAMES[:config.options.num_options])})"
      if config.smdp else "  flat PPO: one velocity command per step")

# %% [markdown]
# ## Step 2. Train
# Each update: collect a rollout, estimate advantages (GAE, eqs. 3-4; SMDP GAE for options),
# run the clipped PPO update (eq. 2), log a row of progress.csv, checkpoint.

# %%
if args.quick:  # a few updates: the mechanism; the learning curve comes from a full run in Step 3
    config = replace(config, total_timesteps=6_000, n_steps=128, eval_every=3_000, eval_episodes=6)
steps = config.total_timesteps
run = out / ("run_07_quick" if args.quick else "run_07")
resume, what = prepare_run(run, config)
print(f"train {args.algo} for {steps:,} steps into {run}/ ({what})")
train(config, run, resume=resume, progress=False)

# %% [markdown]
# ## Step 3. Read the run, and a full run's learning curve

# %%
progress = read_progress(run)
last = {k: v[-1] for k, v in progress.items()}
print(f"the tutorial's run: {len(progress['timesteps'])} updates, {int(last['timesteps']):,} steps, "
      f"{int(last['episodes'])} episodes, {last['time_s']:.0f} s of training")
levels = progress["level"]
promoted = levels > cur.levels[0]
if promoted.any():
    at = progress["timesteps"][promoted][0]
    print(f"  the curriculum reached level {int(levels.max())} in the update ending at step {int(at):,}")
else:
    print(f"  the curriculum stayed at level {cur.levels[0]} (promotion needs {cur.promote_at:.0%} success)")
summary = json.loads((run / "eval.json").read_text())["summary"]
print(f"  eval.json (validation suite, the trained levels): success {summary['success_rate']:.2f}, "
      f"average reward {summary['average_reward']:.1f}")
full = read_curve(args.curve)
print(f"a full run's curve: {describe_curve(full, '2d')}")
fifth = max(1, len(full["timesteps"]) // 5)
early_success, late_success = (float(np.nanmean(full["success_rate"][part]))
                               for part in (slice(None, fifth), slice(-fifth, None)))
early_return, late_return = (float(np.nanmean(full["return_mean"][part]))
                             for part in (slice(None, fifth), slice(-fifth, None)))
print(f"  training success {early_success:.2f} in its first fifth of updates, {late_success:.2f} in its last; "
      f"training return {early_return:+.0f} -> {late_return:+.0f}")
verdict = verdict_line(full)
print(f"  {verdict}")
show(plot_curve(full, ["return_mean", "success_rate", "eval_success_rate"], out / "07_learning_curve.png",
                f"a full run's learning curve ({len(full['timesteps'])} updates)",
                {"return_mean": "training return (stochastic policy)", "success_rate": "training success rate",
                 "eval_success_rate": "validation success (deterministic)"}), "picture")
share_columns = [c for c in full if c.startswith("option_share_")]
if share_columns:
    show(plot_curve(full, share_columns, out / "07_option_shares.png", "which option the policy picks, per update",
                    {c: c.replace("option_share_", "share: ") for c in share_columns}), "picture")

# %% [markdown]
# ## Step 4. Evaluate on a held-out suite of the trained levels, beside the baselines

# %%
suite = default_suite("2d", per_level=3 if args.quick else 10, seed=0, levels=tuple(cur.levels))
env_config = replace(config.env, max_steps=None)  # the trained settings, each scenario's own limit
print(f"  {len(suite)} scenarios (seed 0, not the training or validation seeds), every controller with the")
print("  run's env settings (reward weights, speed), so the average rewards compare.")
agent = make_policy_controller(run, args.algo)
results = {}
for name, controller in ((args.algo, agent), ("greedy", make_controller("greedy", 2)),
                         ("random", make_controller("random", 2, seed=0))):
    results[name] = evaluate(controller, suite, env_config, "2d")
    print(format_summary_table(results[name], f"\n  {name}"))
groups = sorted(results["greedy"]["groups"])

def successes(name, group=None):
    return sum(e["success"] for e in results[name]["episodes"] if group is None or e["group"] == group)

print("\n  Per scene kind, the agent against greedy (which knows the goal and drives straight at it):")
for group in groups:
    n_group = results["greedy"]["groups"][group]["episodes"]
    print(f"    {group:<10} " + compare_counts(args.algo, successes(args.algo, group), "greedy",
                                               successes("greedy", group), n_group))
print("  A learned agent has to beat greedy where obstacles are in the way to be worth training.")
print("  The paper's claims are about moving obstacles: tutorial 08 evaluates on every level.")

# %% [markdown]
# ## Step 5. What the agent does: one episode it wins and one it loses

# %%
shown_counts = []
episodes = results[args.algo]["episodes"]
by_name = {s.name: s for s in suite}
won = next((e for e in episodes if e["success"] and by_name[e["scenario"]].obstacles),
           next((e for e in episodes if e["success"]), None))
lost = next((e for e in episodes if not e["success"]), None)
env = ArmReachEnv("2d", env_config)
shown = []
for tag, record in (("won", won), ("lost", lost)):
    if record is None:
        print(f"  (no episode {tag}: nothing to show)")
        continue
    scenario = by_name[record["scenario"]]
    episode, trajectory = run_episode(env, agent, scenario, record=True)
    outcome = outcome_of(episode)
    title = f"{args.algo} on {scenario.name}: {outcome}, {episode['decisions']} decisions, {episode['steps']} steps"
    picture = plot_trajectory(trajectory, out / f"07_trained_agent_{tag}.png", title=title)
    replay = save_replay(trajectory, out / f"07_trained_agent_{tag}.gif", title=title)
    decided = [o for o, new in zip(trajectory["option"], trajectory["decision"]) if new]
    per_option = {name: decided.count(name) for name in OPTION_NAMES if decided.count(name)}
    shown_counts.append((len(decided), episode["decisions"]))
    print(f"  {scenario.name}: {outcome} after {episode['steps']} steps and {episode['decisions']} decisions"
          + (f" ({', '.join(f'{k} {name}' for name, k in per_option.items())}; counted from the executor's record)"
             if per_option else ""))
    if outcome == "collision":
        print("    it drove into the obstacle: the agent has not learned to detour here. Watch the replay: the "
              "waypoint cross shows where each decision aimed.")
    elif outcome == "timeout":
        print("    it never arrived: its waypoints did not lead past the obstacle before the step limit.")
    elif scenario.obstacles:
        on_obstacles = [e for e in episodes if by_name[e["scenario"]].obstacles]
        print(f"    it got past the obstacle, as on {sum(e['success'] for e in on_obstacles)} of the "
              f"{len(on_obstacles)} obstacle scenes of the suite.")
    show(picture, "picture")
    show(replay, "replay (its caption names the running option)")
    shown.append(outcome)
env.close()
print(f"Run directory (tutorial 10 promotes it to 3D): {run.resolve()}")

# %% [markdown]
# ## What you should see

# %%
n = len(suite)
n_eval = int(summary.get("episodes", config.eval_episodes))
see.number(f"the tutorial's run: {len(progress['timesteps'])} updates, {int(last['timesteps']):,} steps"
           + ("; too few to learn, so the held-out numbers below are a barely trained agent's" if args.quick else ""),
           "the curriculum "
           + (f"reached level {int(levels.max())} at step {int(at):,}" if promoted.any() else
              f"stayed at level {cur.levels[0]}")
           + f" (promotion needs {cur.promote_at:.0%} training success over {cur.window} episodes)")
see.number(f"validation (eval.json): {sample(round(summary['success_rate'] * n_eval), n_eval)}",
           "the deterministic policy on the run's own validation suite, the trained levels")
for name in (args.algo, "greedy", "random"):
    see.number(f"held-out suite, {name}: {sample(successes(name), n)}")
for group in groups:
    n_group = results["greedy"]["groups"][group]["episodes"]
    k_a, k_g = successes(args.algo, group), successes("greedy", group)
    text = compare_counts(args.algo, k_a, "greedy", k_g, n_group)
    if k_a != k_g and not within_noise(k_a, k_g, n_group):
        see.number(f"{group}: {text}")
    else:
        see.noise(f"{group}: {text}")
greedy_open = results["greedy"]["groups"].get("open")
if greedy_open:
    see.check(f"greedy reaches every open scene ({round(greedy_open['success_rate'] * greedy_open['episodes'])} "
              f"of {greedy_open['episodes']})", greedy_open["success_rate"] == 1.0,
              "without obstacles the straight line is optimal: open scenes only test that the agent reaches")
see.check(f"the full run learned: training success {early_success:.2f} in its first fifth of updates, "
          f"{late_success:.2f} in its last (training return {early_return:+.0f} -> {late_return:+.0f})",
          late_success > early_success or late_return > early_return,
          f"{describe_curve(full, '2d')}: the curve a student should see; the tutorial's own run shows the mechanism")
see.number(verdict, f"computed from {describe_curve(full, '2d')} (tutorial 06: the ranges and what leaving them mean)")
see.check(f"Step 5's decision counts, from the executor's record, match the episodes' "
          f"({', '.join(f'{a} = {b}' for a, b in shown_counts)})", all(a == b for a, b in shown_counts))
see.number(f"Step 5 shows {', then '.join(shown)}: one episode each, a picture of a failure mode, not a rate")
see.exercise("the training budget: the preset's full 100k steps (drop --quick).",
             "success on the obstacle scenes rises above greedy's; open stays near 100 %.",
             f"arl train --algo ppo-smdp --timesteps 100000 --out {out / 'ex07_100k'}",
             f"arl evaluate --controller ppo-smdp --checkpoint {out / 'ex07_100k'} --record {out / 'ex07'} (summary "
             "table, then the GIFs of the scenes greedy fails).")
see.exercise("the entropy bonus back to the paper's 0.01 (the quick preset uses 0).",
             "with actions clipped to [-1, 1], the std grows at no cost: the policy stays imprecise near the "
             "5 cm goal radius and the validation success drops.",
             f"arl train --algo ppo-smdp --timesteps 20000 --set ppo.ent_coef=0.01 --out {out / 'ex07_ent'}",
             f"the eval_success_rate and entropy columns of {out / 'ex07_ent' / 'progress.csv'} against a run "
             "without --set.")
see.exercise("no curriculum: train on static obstacles (level 1) from the start.",
             "slower start (no easy open scenes to learn reaching first), maybe more collisions early.",
             "arl train --algo ppo-smdp --timesteps 20000 --no-curriculum --set env.difficulty=1 "
             f"--out {out / 'ex07_nocur'}",
             f"arl plot {out / 'ex07_nocur'} {out / 'ex07_ent'} --column success_rate --out {out / 'ex07_curriculum.png'}")
see.show()
