"""Peer check on a task nobody here wrote: our PPO on gymnasium Pendulum-v1.

Reference: rl-baselines3-zoo's tuned PPO, -172 +- 104 mean return after 100k
steps. We use the zoo's hyperparameters (n_envs 4, n_steps 1024, gae_lambda
0.95, gamma 0.9, n_epochs 10, ent_coef 0, lr 1e-3, clip 0.2, minibatch 64)
*without* gSDE (use_sde / sde_sample_freq 4), which this PPO does not have:
a plain state-independent Gaussian instead. Each seed evaluates its
deterministic policy on 10 episodes at 100k and 200k steps; seeds run in two
processes (the machine has 2 cores).

    python benchmarks/bench_pendulum.py [--seeds 0 1 2] [--steps 200000]
"""

from __future__ import annotations

import argparse
import csv
import tempfile
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from arl.bench import at_least_one, write_json


def run_seed(args: tuple[int, int, str]) -> dict[int, float]:
    seed, steps, tmp = args
    import torch
    from arl.shared.rl.ppo import PPOConfig
    from arl.shared.runs.config import TrainConfig
    from arl.shared.runs.training import train

    torch.set_num_threads(1)
    ppo = PPOConfig(learning_rate=1e-3, batch_size=64, n_epochs=10, gamma=0.9, gae_lambda=0.95, ent_coef=0.0,
                    clip_coef=0.2)
    cfg = TrainConfig(env_id="Pendulum-v1", seed=seed, total_timesteps=steps, num_envs=4, n_steps=1024,
                      eval_every=100_000, eval_episodes=10, checkpoint_every=0, ppo=ppo)
    run = train(cfg, Path(tmp) / f"seed{seed}", progress=False)
    with (run / "progress.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r["eval_return_mean"] != ""]
    # evaluations happen at the first update past each 100k boundary (timesteps 102400, 204800)
    return {int(r["timesteps"]): float(r["eval_return_mean"]) for r in rows}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=at_least_one, default=200_000)
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        with get_context("spawn").Pool(args.processes) as pool:
            results = pool.map(run_seed, [(s, args.steps, tmp) for s in args.seeds])
    summary = {}
    for mark in range(100_000, args.steps + 1, 100_000):
        vals = [min(r.items(), key=lambda kv: abs(kv[0] - mark))[1] for r in results]
        summary[mark] = (float(np.mean(vals)), float(np.std(vals)), vals)
        print(f"after {mark // 1000}k steps: mean eval return {np.mean(vals):.0f} +- {np.std(vals):.0f} "
              f"over seeds {args.seeds}: {[round(v) for v in vals]}  (rl-zoo PPO at 100k: -172 +- 104)")
    if args.json:
        write_json(args.json, "pendulum", {str(k): v for k, v in summary.items()}, argv)
    return summary


if __name__ == "__main__":
    main()
