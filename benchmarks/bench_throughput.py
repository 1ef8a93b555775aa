"""Training throughput: our PPO against Stable-Baselines3's PPO on the 2D reaching env.

Both train ``ARL/PlanarArmReach-v0`` with the same rollout length (2048), minibatch
(64), epochs (10), network (separate actor and critic MLPs 128-128, tanh) and one
env copy, on one torch thread, interleaved round by round in this process so
machine noise hits both alike. Env-steps/s is timesteps over the wall time of a
whole training call (construction, rollouts, updates). Bar: ours >= 1.5x SB3.

    python benchmarks/bench_throughput.py [--steps 8192] [--rounds 3]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch

N_STEPS, BATCH, EPOCHS, HIDDEN = 2048, 64, 10, [128, 128]


def run_ours(steps: int, out: Path, vector: str = "serial", num_envs: int = 1) -> float:
    import shared  # noqa: F401 - registers the env ids
    from shared.rl.ppo import PPOConfig
    from shared.runs.training import TrainConfig, train

    cfg = TrainConfig(algo="ppo", stage="2d", total_timesteps=steps, n_steps=N_STEPS // num_envs,
                      num_envs=num_envs, vector=vector, eval_episodes=0, checkpoint_every=0,
                      ppo=PPOConfig(batch_size=BATCH, n_epochs=EPOCHS, hidden=tuple(HIDDEN)))
    t0 = time.perf_counter()
    train(cfg, out, progress=False)
    return steps / (time.perf_counter() - t0)


def run_sb3(steps: int) -> float:
    import gymnasium as gym
    from stable_baselines3 import PPO

    import shared  # noqa: F401

    t0 = time.perf_counter()
    env = gym.make("ARL/PlanarArmReach-v0")
    model = PPO("MlpPolicy", env, n_steps=N_STEPS, batch_size=BATCH, n_epochs=EPOCHS, learning_rate=3e-4,
                gamma=0.99, gae_lambda=0.95, ent_coef=0.01, clip_range=0.2, device="cpu", seed=0, verbose=0,
                policy_kwargs=dict(net_arch=dict(pi=HIDDEN, vf=HIDDEN), activation_fn=torch.nn.Tanh))
    model.learn(total_timesteps=steps)
    env.close()
    return steps / (time.perf_counter() - t0)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=8192, help="timesteps per training call")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds (median reported)")
    parser.add_argument("--async-envs", action="store_true", help="also time ours with 2 async env copies")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    ours, sb3, ours_async = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.rounds):
            ours.append(run_ours(args.steps, Path(tmp) / f"ours{k}"))
            sb3.append(run_sb3(args.steps))
            if args.async_envs:
                ours_async.append(run_ours(args.steps, Path(tmp) / f"async{k}", "async", 2))
            print(f"round {k + 1}: ours {ours[-1]:7.0f} env-steps/s   sb3 {sb3[-1]:7.0f} env-steps/s"
                  + (f"   ours async x2 {ours_async[-1]:7.0f}" if ours_async else ""))
    result = {"ours": statistics.median(ours), "sb3": statistics.median(sb3)}
    result["ratio"] = result["ours"] / result["sb3"]
    if ours_async:
        result["ours_async2"] = statistics.median(ours_async)
    print(f"median: ours {result['ours']:.0f}  sb3 {result['sb3']:.0f}  ratio {result['ratio']:.2f}x "
          f"(bar >= 1.5x: {'PASS' if result['ratio'] >= 1.5 else 'FAIL'})")
    return result


if __name__ == "__main__":
    main()
