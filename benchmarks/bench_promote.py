"""Does promotion help? Promoted (2D weights lifted to 3D) against from-scratch 3D runs, same seeds.

For each seed: train a 2D run with the quick preset, then two 3D runs from it
with ``arl.shared.experiments.promotion`` -- the promoted one (lifted weights, normaliser and
reward-scaler statistics) and the control (``--from-scratch``: the same
config and seed, fresh weights) -- for the same number of steps. Reports the
learning curves (training return and validation success, all runs on one
plot each) and the success of both, side by side, whatever they show: on each
run's validation suite at step 0 (before any 3D training) and at the end
(``eval.json``), and at the end on a held-out seeded 3D suite. Also measures the 3D training speed of ``ppo-smdp`` against the
hybrid ``ppo-smdp-mpc`` (fresh policies, interleaved in this process), which
is why the default algorithm is ``ppo-smdp``: the hybrid's MPC makes its 3D
runs several times slower.

    python benchmarks/bench_promote.py [--algo ppo-smdp] [--seeds 0 1] [--steps-2d 100000]
        [--steps-3d 100000] [--out outputs/bench_promote] [--no-speed]

Default budget: the speed check (~1 min), 2 x 2D quick runs (~1 min each) and
4 x 100k-step 3D runs (~1-2 min each for ppo-smdp), one after another: about
ten minutes on two AMD EPYC cores beside one other training process.
Finished runs in --out are reused (then only the evaluations run again).
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from arl.bench import at_least_one, write_json


def _finished(run: Path, steps: int) -> bool:
    from arl.shared.runs.checkpoints import read_checkpoint

    latest = run / "checkpoints" / "latest.pt"
    return latest.exists() and read_checkpoint(latest)["timesteps"] >= steps


def training_speed(steps: int = 3000, rounds: int = 2) -> dict[str, float]:
    """3D training steps/s of ppo-smdp and ppo-smdp-mpc, fresh policies, interleaved round by round."""
    from arl.shared.runs.config import make_preset
    from arl.shared.runs.training import train

    speeds: dict[str, list[float]] = {"ppo-smdp": [], "ppo-smdp-mpc": []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):
            for algo in speeds:
                cfg = make_preset("quick", algo, "3d", total_timesteps=steps, eval_episodes=0, checkpoint_every=0)
                cfg = replace(cfg, n_steps=128)  # several updates within the short run
                t0 = time.perf_counter()
                run = train(cfg, Path(tmp) / f"{algo}_{r}", progress=False)
                with (run / "progress.csv").open() as f:
                    last = f.readlines()[-1].split(",")
                speeds[algo].append(int(last[0]) / (time.perf_counter() - t0))
    return {algo: statistics.median(v) for algo, v in speeds.items()}


def run_seed(algo: str, seed: int, steps_2d: int, steps_3d: int, out: Path) -> dict[str, Path]:
    """The 2D run and its promoted and from-scratch 3D runs for one seed (reused when finished)."""
    from arl.shared.experiments.promotion import start_promoted_run
    from arl.shared.runs.checkpoints import read_checkpoint
    from arl.shared.runs.config import TrainConfig, make_preset
    from arl.shared.runs.training import train

    run_2d = out / f"2d_s{seed}"
    if not _finished(run_2d, steps_2d):
        config = make_preset("quick", algo, "2d", seed=seed, total_timesteps=steps_2d)
        train(config, run_2d, resume=(run_2d / "checkpoints" / "latest.pt").exists(), progress=True)
    runs = {"2d": run_2d}
    for kind, scratch in (("promoted", False), ("scratch", True)):
        run = out / f"{kind}_s{seed}"
        if not (run / "checkpoints" / "latest.pt").exists():
            start_promoted_run(run_2d, run, timesteps=steps_3d, from_scratch=scratch)
        if not _finished(run, steps_3d):
            config = TrainConfig.from_dict(read_checkpoint(run)["config"])
            train(replace(config, total_timesteps=max(steps_3d, config.total_timesteps)), run, resume=True,
                  progress=True)
        runs[kind] = run
    return runs


def start_success(run: Path) -> float:
    """Validation success of the run's step-0 agent (lifted or fresh), before any 3D training."""
    from arl.shared.runs.agents import load_agent
    from arl.shared.runs.hooks import evaluate_agent

    agent, config = load_agent(run / "checkpoints" / "step_00000000.pt")
    return float(evaluate_agent(agent, config)["success_rate"])


def held_out_success(run: Path, per_level: int = 10) -> float:
    """Success of the run's final policy on a held-out seeded 3D suite of its training levels."""
    from arl.shared.runs.agents import make_policy_controller
    from arl.shared.runs.checkpoints import read_checkpoint
    from arl.shared.runs.config import TrainConfig
    from arl.shared.runs.evaluation import evaluate
    from arl.shared.task.suites import default_suite

    config = TrainConfig.from_dict(read_checkpoint(run)["config"])
    suite = default_suite("3d", per_level=per_level, seed=0, levels=tuple(config.curriculum.levels))
    env_config = replace(config.env, max_steps=None)
    return float(evaluate(make_policy_controller(run), suite, env_config, "3d")["summary"]["success_rate"])


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", default="ppo-smdp", choices=("ppo", "ppo-smdp", "ppo-smdp-mpc"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--steps-2d", type=at_least_one, default=100_000, help="2D training steps (the 2D quick preset's)")
    parser.add_argument("--steps-3d", type=at_least_one, default=100_000, help="3D training steps of each 3D run")
    parser.add_argument("--out", default="outputs/bench_promote")
    parser.add_argument("--no-speed", action="store_true", help="skip the ppo-smdp vs ppo-smdp-mpc speed check")
    parser.add_argument("--json", help="also write the figures to this JSON file (besides OUT/summary.json)")
    args = parser.parse_args(argv)
    import torch
    from arl.shared.viz.curves import plot_learning_curves, read_progress

    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    result: dict = {"algo": args.algo, "seeds": args.seeds, "steps_2d": args.steps_2d, "steps_3d": args.steps_3d}
    if not args.no_speed:
        speed = training_speed()
        result["training_steps_per_s_3d"] = speed
        print("3D training speed, fresh policies, interleaved: "
              + ", ".join(f"{a} {v:.0f} steps/s" for a, v in speed.items())
              + f" (hybrid / options = {speed['ppo-smdp-mpc'] / speed['ppo-smdp']:.2f})")

    rows, all_runs, labels = [], [], []
    for seed in args.seeds:
        runs = run_seed(args.algo, seed, args.steps_2d, args.steps_3d, out)
        row = {"seed": seed, "2d_eval_success": json.loads((runs["2d"] / "eval.json").read_text())["summary"]
               ["success_rate"]}
        for kind in ("promoted", "scratch"):
            progress = read_progress(runs[kind])
            row[f"{kind}_start_eval_success"] = start_success(runs[kind])
            row[f"{kind}_eval_success"] = json.loads((runs[kind] / "eval.json").read_text())["summary"]["success_rate"]
            row[f"{kind}_held_out_success"] = held_out_success(runs[kind])
            row[f"{kind}_train_time_s"] = float(progress["time_s"][-1])
            # jump start and end point of the training curve: mean return of the first / last quarter
            x, ret = progress["timesteps"], progress["return_mean"]
            quarter = x[-1] / 4
            row[f"{kind}_return_first_quarter"] = float(np.nanmean(ret[x <= quarter]))
            row[f"{kind}_return_last_quarter"] = float(np.nanmean(ret[x >= x[-1] - quarter]))
            all_runs.append(runs[kind])
            labels.append(f"{kind} s{seed}")
        rows.append(row)
    result["per_seed"] = rows
    for key in ("promoted_eval_success", "scratch_eval_success", "promoted_held_out_success",
                "scratch_held_out_success", "promoted_return_first_quarter", "scratch_return_first_quarter",
                "promoted_return_last_quarter", "scratch_return_last_quarter"):
        result[f"mean_{key}"] = statistics.mean(r[key] for r in rows)
    curves = {column: str(plot_learning_curves(all_runs, out / f"promoted_vs_scratch_{column}.png", labels=labels,
                                               column=column, title=f"{args.algo} on 3D: {title}"))
              for column, title in (("return_mean", "training return, promoted vs from scratch"),
                                    ("eval_success_rate", "validation success, promoted vs from scratch"))}
    result["curves"] = curves
    result["wall_s"] = time.perf_counter() - t_start
    (out / "summary.json").write_text(json.dumps(result, indent=2) + "\n")
    if args.json:
        write_json(args.json, "promote", result, argv)

    print(f"\n{args.algo}: 2D {args.steps_2d:,} steps, then 3D {args.steps_3d:,} steps, promoted vs from scratch")
    head = (f"{'seed':>4} {'2D eval':>8} | {'at step 0':>9} {'final':>6} {'held-out':>8} {'ret 1st q':>9} "
            f"{'ret 4th q':>9} | {'at step 0':>9} {'final':>6} {'held-out':>8} {'ret 1st q':>9} {'ret 4th q':>9}")
    print(f"{'':>13} | {'promoted':^46} | {'from scratch':^46}")
    print(head)
    print("-" * len(head))

    def cells(r, kind):
        return (f"{r[f'{kind}_start_eval_success']:>9.2f} {r[f'{kind}_eval_success']:>6.2f} "
                f"{r[f'{kind}_held_out_success']:>8.2f} {r[f'{kind}_return_first_quarter']:>9.0f} "
                f"{r[f'{kind}_return_last_quarter']:>9.0f}")
    for r in rows:
        print(f"{r['seed']:>4} {r['2d_eval_success']:>8.2f} | {cells(r, 'promoted')} | {cells(r, 'scratch')}")
    m = {k[5:]: v for k, v in result.items() if k.startswith("mean_")}
    print(f"mean over seeds, promoted vs from scratch: final success {m['promoted_eval_success']:.2f} vs "
          f"{m['scratch_eval_success']:.2f}, held-out {m['promoted_held_out_success']:.2f} vs "
          f"{m['scratch_held_out_success']:.2f}; training return in the first quarter "
          f"{m['promoted_return_first_quarter']:.0f} vs {m['scratch_return_first_quarter']:.0f}, "
          f"in the last {m['promoted_return_last_quarter']:.0f} vs {m['scratch_return_last_quarter']:.0f}")
    print("(success: deterministic policy; 'at step 0' and 'final' on each run's 20-episode validation suite,")
    print(" 'held-out' on 10 scenarios per trained level, seed 0; 'ret' = mean training return, stochastic policy)")
    print(f"curves: {curves['return_mean']}, {curves['eval_success_rate']}; summary: {out / 'summary.json'}; "
          f"{result['wall_s'] / 60:.1f} min")
    return result


if __name__ == "__main__":
    main()
