"""Tutorial 07: the 2D quick-check training run and its evaluation (paper sections IV-B/C, V, VI, VII-A).

Run:  python tutorials/07_quick_check_training.py [--quick] [--algo ppo-smdp] [--out outputs/tutorials]

The paper trains for 10M steps on the 3D KUKA. The toolkit's first question
is smaller: does the whole loop learn at all, in minutes, on the 2D arm?
1. the ``quick`` preset: what it changes from the paper's section V and why;
2. train (the same ``train()`` as ``arl train``) into ``OUT/run_07/``, with the
   curriculum of section VII-A (open reaching, then static obstacles);
3. read the run: learning curve, curriculum level, PPO's diagnostics with the
   verdict of tutorial 06's healthy ranges;
4. evaluate the trained agent beside the greedy and random baselines on a
   held-out seeded suite, with the paper's four metrics (section VI);
5. look at what the agent does: one episode it wins and one it loses, drawn
   and replayed.

--quick trains 20k steps (under a minute); without it, the preset's 100k
(~1-2 minutes for ppo or ppo-smdp). The run directory is kept: tutorial 10
promotes it to the 3D stage. Run it again and a finished run is reused.
"""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import replace
from pathlib import Path

from arl.shared.runs.agents import make_policy_controller
from arl.shared.runs.checkpoints import read_checkpoint
from arl.shared.runs.config import make_preset
from arl.shared.runs.evaluation import evaluate, format_summary_table, outcome_of, run_episode
from arl.shared.runs.registry import make_controller
from arl.shared.runs.training import train
from arl.shared.task.env import ArmReachEnv
from arl.shared.task.suites import default_suite
from arl.shared.viz.curves import plot_learning_curves, read_progress
from arl.shared.viz.replay import save_replay
from arl.shared.viz.scenes import plot_trajectory
from expected_output import (
    WhatYouShouldSee,
    compare_counts,
    diagnose,
    sample,
    verdict_line,
    within_noise,
)


def prepare_run(run: Path, config) -> tuple[bool, str]:
    """``(resume, what)``: reuse a finished run, resume an unfinished one, or start afresh."""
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


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="20k training steps instead of the preset's 100k")
    parser.add_argument("--algo", default="ppo-smdp", choices=("ppo", "ppo-smdp", "ppo-smdp-mpc"),
                        help="ppo-smdp-mpc is ~10x slower per step (its MPC); see `arl demo`")
    parser.add_argument("--out", default="outputs/tutorials")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    see = WhatYouShouldSee()

    print("Step 1. The quick preset against the paper's configuration (section V).")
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
    print("  arl.shared.runs.config.PRESETS holds every preset as one literal per stage.")

    steps = 20_000 if args.quick else config.total_timesteps
    # evaluate every 5k steps so the short run still draws a validation curve
    config = replace(config, total_timesteps=steps, eval_every=5_000 if args.quick else config.eval_every)
    run = out / "run_07"
    resume, what = prepare_run(run, config)
    print(f"\nStep 2. Train {args.algo} for {steps:,} steps into {run}/ ({what}).")
    print("  Each update: collect a rollout, estimate advantages (GAE, eqs. 3-4; SMDP GAE for options),")
    print("  run the clipped PPO update (eq. 2), log a row of progress.csv, checkpoint.")
    train(config, run, resume=resume, progress=True)

    print("\nStep 3. Read the run directory.")
    progress = read_progress(run)
    last = {k: v[-1] for k, v in progress.items()}
    print(f"  {len(progress['timesteps'])} updates, {int(last['timesteps']):,} steps, {int(last['episodes'])} episodes, "
          f"{last['time_s']:.0f} s of training ({last['steps_per_s']:.0f} steps/s in the last update)")
    if last["timesteps"] > steps + 2048:
        print(f"  (an SMDP update collects n_steps decisions of several steps each, so it overshoots {steps:,})")
    levels = progress["level"]
    promoted = levels > cur.levels[0]
    if promoted.any():
        at = progress["timesteps"][promoted][0]
        print(f"  the curriculum reached level {int(levels.max())} in the update ending at step {int(at):,}")
    else:
        print(f"  the curriculum stayed at level {cur.levels[0]} (promotion needs {cur.promote_at:.0%} success)")
    print(f"  last update: approx KL {last['approx_kl']:.4f}, clip fraction {last['clip_fraction']:.3f}, "
          f"explained variance {last['explained_variance']:.2f}")
    verdict = verdict_line(progress)
    print(f"  {verdict}")
    print("  (tutorial 06 explains each diagnostic and where its healthy range comes from)")
    curve = plot_learning_curves([run], out / "07_learning_curve.png", labels=[args.algo],
                                 title=f"{args.algo} on the 2D arm: training return")
    success = plot_learning_curves([run], out / "07_success_curve.png", labels=[args.algo], column="eval_success_rate",
                                   title="validation success rate (deterministic policy)")
    summary = json.loads((run / "eval.json").read_text())["summary"]
    print(f"  eval.json (validation suite, the trained levels): success {summary['success_rate']:.2f}, "
          f"average reward {summary['average_reward']:.1f}")

    print("\nStep 4. Evaluate on a held-out suite of the trained levels, beside the baselines.")
    suite = default_suite("2d", per_level=10, seed=0, levels=tuple(cur.levels))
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

    print("\nStep 5. What the agent does: one episode it wins and one it loses (from the suite above).")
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
        options = [o for o, new in zip(trajectory["option"], trajectory["decision"]) if new]
        moves = sum(o == "move_to_waypoint" for o in options)
        print(f"  {scenario.name}: {outcome} after {episode['steps']} steps and {episode['decisions']} decisions "
              f"({moves} Move to Waypoint, {len(options) - moves} Avoid Obstacle)")
        if outcome == "collision":
            print("    it drove into the obstacle: the agent has not learned to detour here. Watch the replay: the "
                  "waypoint cross shows where each decision aimed.")
        elif outcome == "timeout":
            print("    it never arrived: its waypoints did not lead past the obstacle before the step limit.")
        elif scenario.obstacles:
            on_obstacles = [e for e in episodes if by_name[e["scenario"]].obstacles]
            print(f"    it got past the obstacle, as on {sum(e['success'] for e in on_obstacles)} of the "
                  f"{len(on_obstacles)} obstacle scenes of the suite.")
        print(f"    picture: {picture}\n    replay:  {replay}")
        shown.append(outcome)
    env.close()
    print(f"\nPictures: {curve}, {success}")
    print(f"Run directory (tutorial 10 promotes it to 3D): {run.resolve()}")

    n = len(suite)
    n_eval = int(summary.get("episodes", config.eval_episodes))
    see.number(f"training: {len(progress['timesteps'])} updates; the curriculum "
               + (f"reached level {int(levels.max())} at step {int(at):,}" if promoted.any() else
                  f"stayed at level {cur.levels[0]}"),
               f"promotion needs {cur.promote_at:.0%} training success over {cur.window} episodes"
               + (f"; open reaching is learned fast, so {100 * (1 - at / last['timesteps']):.0f} % of the run was "
                  f"spent at level {int(levels.max())}" if promoted.any() else ""))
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
    see.number(verdict, "computed from progress.csv (tutorial 06: the ranges and what leaving them means)")
    low_ev = any(b.column == "explained_variance" and v == "low" for b, _, _, v in diagnose(progress))
    if low_ev:
        see.noise("a short run's critic lags behind its returns, more so after a curriculum promotion changed them")
    see.number(f"Step 5 shows {', then '.join(shown)}: one episode each, a picture of a failure mode, not a rate")
    see.exercise("the training budget: the preset's full 100k steps (drop --quick).",
                 "success on the obstacle scenes rises above greedy's; open stays near 100 %.",
                 "arl train --algo ppo-smdp --timesteps 100000 --out runs/ex07_100k",
                 "arl evaluate --controller ppo-smdp --checkpoint runs/ex07_100k --record outputs/ex07 (summary table,"
                 " then the GIFs of the scenes greedy fails).")
    see.exercise("the entropy bonus back to the paper's 0.01 (the quick preset uses 0).",
                 "with actions clipped to [-1, 1], the std grows at no cost: the policy stays imprecise near the "
                 "5 cm goal radius and the validation success drops.",
                 "arl train --algo ppo-smdp --timesteps 20000 --set ppo.ent_coef=0.01 --out runs/ex07_ent",
                 "the eval_success_rate and entropy columns of runs/ex07_ent/progress.csv against this run's.")
    see.exercise("no curriculum: train on static obstacles (level 1) from the start.",
                 "slower start (no easy open scenes to learn reaching first), maybe more collisions early.",
                 "arl train --algo ppo-smdp --timesteps 20000 --no-curriculum --set env.difficulty=1 "
                 "--out runs/ex07_nocur",
                 f"arl plot runs/ex07_nocur {run} --column success_rate --out outputs/ex07_curriculum.png")
    see.show()


if __name__ == "__main__":
    main()
