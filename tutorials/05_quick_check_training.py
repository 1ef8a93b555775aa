"""Tutorial 05: the 2D quick-check training run and its evaluation (paper sections IV-B/C, V, VI, VII-A).

Run:  python tutorials/05_quick_check_training.py [--quick] [--algo ppo-smdp] [--out outputs/tutorials]

The paper trains for 10M steps on the 3D KUKA. The toolkit's first question
is smaller: does the whole loop learn at all, in minutes, on the 2D arm?
1. the ``quick`` preset: what it changes from the paper's section V and why;
2. train (the same ``train()`` as ``arl train``) into ``OUT/run_05/``, with the
   curriculum of section VII-A (open reaching, then static obstacles);
3. read the run: learning curve, curriculum level, PPO's diagnostics;
4. evaluate the trained agent beside the greedy and random baselines on a
   held-out seeded suite, with the paper's four metrics (section VI).

--quick trains 20k steps (under a minute); without it, the preset's 100k
(~1-2 minutes for ppo or ppo-smdp). The run directory is kept: tutorial 08
promotes it to the 3D stage. Run it again and a finished run is reused.
"""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import replace
from pathlib import Path

from shared.runs.agents import make_policy_controller
from shared.runs.checkpoints import read_checkpoint
from shared.runs.config import make_preset, paper_preset
from shared.runs.evaluation import evaluate, format_summary_table, run_episode
from shared.runs.registry import make_controller
from shared.runs.training import train
from shared.task.env import ArmReachEnv
from shared.task.suites import default_suite
from shared.viz.curves import plot_learning_curves, read_progress
from shared.viz.scenes import plot_trajectory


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

    print("Step 1. The quick preset against the paper's configuration (section V).")
    config = make_preset("quick", args.algo, "2d")
    paper = paper_preset(args.algo, "2d")
    for name in ("learning_rate", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_coef", "ent_coef",
                 "normalize_reward"):
        print(f"  {name:<17} paper {str(getattr(paper.ppo, name)):<8} quick {getattr(config.ppo, name)}")
    print(f"  {'total_timesteps':<17} paper {paper.total_timesteps:<8,} quick {config.total_timesteps:,}")
    print(f"  reward weights: paper {paper.env.reward.w_coll:g} per collision, "
          f"quick {config.env.reward.w_coll:g} (tutorial 02 shows why)")
    cur = config.curriculum
    print(f"  curriculum (section VII-A): levels {list(cur.levels)} (0 open, 1 static obstacles); "
          f"promote when {cur.window} episodes at a level succeed >= {cur.promote_at:.0%}")
    print("  The docstring of shared.runs.training.quick_preset gives the measurement behind every choice.")

    steps = 20_000 if args.quick else config.total_timesteps
    # evaluate every 5k steps so the short run still draws a validation curve
    config = replace(config, total_timesteps=steps, eval_every=5_000 if args.quick else config.eval_every)
    run = out / "run_05"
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
    print("  (a KL far above ~0.02 or a clip fraction above ~0.3 means updates too large; explained")
    print("  variance near 1 means the critic predicts returns well)")
    curve = plot_learning_curves([run], out / "05_learning_curve.png", labels=[args.algo],
                                 title=f"{args.algo} on the 2D arm: training return")
    success = plot_learning_curves([run], out / "05_success_curve.png", labels=[args.algo], column="eval_success_rate",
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
    for name, controller in ((args.algo, agent), ("greedy", make_controller("greedy", 2)),
                             ("random", make_controller("random", 2, seed=0))):
        results = evaluate(controller, suite, env_config, "2d")
        print(format_summary_table(results, f"\n  {name}"))
    print("\n  greedy knows the goal and drives straight at it, so it is strong on open reaching and fails")
    print("  when an obstacle is in the way; a learned agent has to beat it there to be worth training.")
    print("  The paper's claims are about moving obstacles (levels 2-3): tutorial 06 evaluates on those too.")

    env = ArmReachEnv("2d", env_config)
    scenario = next(s for s in suite if s.obstacles)
    episode, trajectory = run_episode(env, agent, scenario, record=True)
    outcome = "success" if episode["success"] else ("collision" if episode["collided"] else "timeout")
    picture = plot_trajectory(trajectory, out / "05_trained_agent.png",
                              title=f"{args.algo} on {scenario.name}: {outcome}, {episode['decisions']} decisions")
    env.close()
    print(f"\nPictures: {curve}, {success}, {picture}")
    print(f"Run directory (tutorial 08 promotes it to 3D): {run.resolve()}")


if __name__ == "__main__":
    main()
