"""Tutorial 06: a small version of the paper's comparison, and how to read it (section VI, Table I, Figs. 5-9).

Run:  python tutorials/06_small_comparison.py [--quick] [--seeds 0 1] [--out outputs/tutorials]

The paper's ablation trains PPO, PPO+SMDP and PPO+SMDP+MPC and reports
success rate, average reward, episode length and the goal distance of failed
episodes. A comparison only means something if the methods get the same
budget, seeds, curriculum and test scenarios, and if something simpler is
measured beside them. ``shared.experiments.compare`` (the engine of ``arl compare``) does
exactly that, adding three baselines the paper does not report: the MPC
alone, greedy (straight line) and random.
1. the comparison's settings;
2. run it: train every learned method, evaluate all six on one seeded suite;
3. read table.md: our numbers beside the paper's Table I, the verdict in words;
4. read the per-level results: where does each method fail?
5. run it again: finished runs and evaluations are reused (resumable).

--quick: one seed, 6k steps per method and an 8-scenario suite (about a
minute) -- far too little to rank the methods; it shows the machinery. Without
--quick: the ``quick`` preset (100k steps) with seeds 0 and 1 on the default
40-scenario suite (~10-15 minutes on 2 cores, PPO+SMDP+MPC being the slow one).
The full three-seed run is ``arl compare --stage 2d --preset quick --seeds 0 1 2 --out DIR``.
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

from shared.experiments.compare import LABELS, CompareConfig, run_comparison


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1 seed, 6k steps, 8 scenarios (about a minute)")
    parser.add_argument("--seeds", type=int, nargs="+", help="training seeds (default: 0 with --quick, else 0 1)")
    parser.add_argument("--out", default="outputs/tutorials")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    if args.quick:
        # tiny on purpose: 2 scenarios per level, shorter rollouts so 6k steps are several updates
        config = CompareConfig(seeds=tuple(args.seeds or (0,)), timesteps=6_000, per_level=2,
                               train_overrides={"n_steps": 256, "eval_episodes": 6})
    else:
        config = CompareConfig(seeds=tuple(args.seeds or (0, 1)))
    target = out / "compare_06"

    print("Step 1. The settings every method shares.")
    budget = f"{config.timesteps:,}" if config.timesteps else "the preset's"
    print(f"  stage {config.stage}, preset {config.preset}, seeds {list(config.seeds)}, {budget} training steps "
          f"per run, curriculum {'on' if config.curriculum else 'off'}")
    print(f"  evaluation suite: default_suite('2d', per_level={config.per_level}, seed={config.suite_seed}) -- "
          "every difficulty level, including the moving and fast obstacles the quick curriculum never trains on")
    print(f"  {config.workers} worker processes with one torch thread each; the slow PPO+SMDP+MPC runs start first")
    if config.train_overrides:
        print(f"  tutorial-only overrides for a short run: {config.train_overrides}")

    print(f"\nStep 2. Run the comparison into {target}/ (a progress bar covers the whole job).")
    t0 = time.perf_counter()
    results = run_comparison(config, target)
    print(f"  done in {time.perf_counter() - t0:.0f} s: {results['jobs_run']} jobs run, {results['jobs_reused']} reused")

    print("\nStep 3. table.md: one row per method, mean ± std over seeds (no std from one seed; always 0 for")
    print("        the deterministic mpc and greedy baselines).\n")
    print((target / "table.md").read_text())

    print("Step 4. Reading it.")
    methods = results["methods"]
    hybrid, alone = methods["ppo-smdp-mpc"], methods["mpc"]
    for group in results["suite"]["groups"]:
        h = hybrid["groups"][group]["success_rate_mean"]
        m = alone["groups"][group]["success_rate_mean"]
        print(f"  level {group:<7} success: PPO+SMDP+MPC {100 * h:5.1f} %   MPC alone {100 * m:5.1f} %")
    best = results["verdict"]["best_success"]
    print(f"  Best on success rate: {', '.join(LABELS[b] for b in best)}.")
    print("  Questions worth asking of any such table: is the gap larger than the spread over seeds? does the")
    print("  learned hybrid beat the MPC it contains (if not, what did learning add)? were the hard levels")
    print("  ever trained on? The paper's Table I comes from 10M steps on the 3D arm, so compare orderings,")
    print("  not numbers; average rewards also differ because the paper's reward weights differ.")

    print("\nStep 5. Run it again: nothing is retrained or re-evaluated.")
    t0 = time.perf_counter()
    again = run_comparison(config, target, progress=False)
    print(f"  {again['jobs_run']} jobs run, {again['jobs_reused']} reused, {time.perf_counter() - t0:.1f} s")

    for name in ("comparison.png", "learning_curves.png"):
        shutil.copy(target / name, out / f"06_{name}")
    print(f"\nPictures: {out / '06_comparison.png'} (Fig. 5 style), {out / '06_learning_curves.png'} (Figs. 6-9)")
    print(f"Everything else (table.csv, results.json, runs/, evals/, baselines/) is in {target}/")


if __name__ == "__main__":
    main()
