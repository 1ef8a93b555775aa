"""A new user's check: Stable-Baselines3's PPO, all its defaults, on the registered env with all of ours.

This is what someone outside the toolkit does first::

    env = gym.make("ARL/PlanarArmReach-v0")
    model = stable_baselines3.PPO("MlpPolicy", env).learn(240_000)

Nothing is tuned on either side: SB3's PPO defaults (rollout 2048, minibatch
64, 10 epochs, Adam 3e-4, MLP 64-64 tanh, no normalisation) and the env's
defaults (:class:`arl.shared.task.env.EnvConfig`: observation layout, reward
preset, difficulty, episode length). The deterministic policy is measured at
each ``--at`` mark of one run per seed (SB3's default learning rate and clip
range are constants, so the policy at 60k steps of a 240k-step run is the
policy of a 60k-step run) on ``--episodes`` scenarios that the env itself draws
from its own defaults, one per reset seed ``EVAL_SEED + k`` (apart from the
training resets, which SB3 seeds from ``seed``): success and collision rates
from the env's ``is_success`` / ``collision`` infos.

    python benchmarks/bench_sb3_defaults.py [--at 60000 240000] [--seeds 0] [--episodes 40]

``--set KEY=VALUE`` and ``--reward PRESET`` measure a changed env instead
(``gym.make(env_id, config=...)``), e.g. to see what each default does.

Measured on 2 shared cores (4-25 min per run), success / collisions of the
deterministic policy on 40 episodes after 60k and 240k steps, per seed:

* former defaults (commit d8132d0: plain 15-value observation, ``toolkit``
  reward, difficulty 2 = two or three moving obstacles, 400 steps), seeds 0, 1,
  2: 10, 0, 2.5 % / 40, 65, 32.5 %, then 5, 0, 0 % / 37.5, 55, 72.5 %;
* the defaults now (the 39-value observation with the joints and the time
  left, ``shaped`` reward, level 9 ``wide-starter``: any start pose, any
  reachable goal; 400 steps), seed 0 (``arl bench sb3 --seeds 0 --json
  docs/results/bench_sb3_defaults_2d.json``): 10 % / 60 %, then 22.5 % /
  57.5 %: most episodes end in a collision;
* the earlier defaults (extended observation, ``shaped`` reward, ``starter``
  mix of the narrow family, 400 steps), seeds 0, 1, 2: 55, 35, 27.5 % / 17.5, 20, 12.5 %,
  then 82.5, 35, 30 % / 17.5, 17.5, 15 %;
* one default changed back at a time, seed 0 (``--set`` / ``--reward`` /
  ``--max-episode-steps``): plain observation 17.5 % / 15 %, then 32.5 % / 15 %
  (at 200 steps); ``toolkit`` reward 2.5 % / 7.5 %, then 35 % / 5 % (at 200
  steps); difficulty 3 (three moving obstacles) 2.5 % / 70 %, then 2.5 % /
  77.5 % (at 200 steps); 200-step episodes, seeds 0, 1, 2: 35, 35, 22.5 % / 12.5 %
  each, then 40, 35, 37.5 % / 7.5, 12.5, 7.5 %; every kind mixed (difficulty 6,
  200 steps): 20 % / 32.5 %, then 30 % / 32.5 %;
* ``ARL/KukaReach-v0``, seed 0, 30 episodes: current defaults 3 % / 7 %, then
  40 % / 20 %; with 200-step episodes 33 % / 17 % at both marks.
"""

from __future__ import annotations

import argparse
import json
import time
from multiprocessing import get_context

import numpy as np
from arl.bench import at_least_one, write_json

#: first reset seed of the evaluation episodes (training resets are seeded from the run's seed)
EVAL_SEED = 50_000


def make_env(env_id: str, overrides: list[str] | None = None, reward: str | None = None,
             max_episode_steps: int | None = None):
    """``gym.make(env_id)``, or with an EnvConfig changed by ``KEY=VALUE`` overrides and a reward preset
    (and another episode limit than the registered one)."""
    import arl.shared  # noqa: F401  (registers the env ids)
    import gymnasium as gym

    limit = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    if not overrides and reward is None:
        return gym.make(env_id, **limit)
    from dataclasses import replace

    from arl.shared.config import apply_overrides
    from arl.shared.task.env import EnvConfig
    from arl.shared.task.reward import reward_preset

    config = EnvConfig() if reward is None else replace(EnvConfig(), reward=reward_preset(reward))
    return gym.make(env_id, config=apply_overrides(config, overrides), **limit)


def evaluate_policy(model, env_id: str, episodes: int, overrides=None, reward=None,
                    max_episode_steps=None) -> dict[str, float]:
    """Success and collision rates of ``model``'s deterministic policy on ``episodes`` seeded resets."""
    env = make_env(env_id, overrides, reward, max_episode_steps)
    success = collision = 0
    lengths = []
    for k in range(episodes):
        obs, info = env.reset(seed=EVAL_SEED + k)
        done, n = False, 0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done, n = terminated or truncated, n + 1
        success += bool(info["is_success"])
        collision += bool(info["collision"])
        lengths.append(n)
    env.close()
    return {"success": success / episodes, "collision": collision / episodes,
            "episode_length": float(np.mean(lengths))}


def run_seed(job: tuple) -> dict:
    """Train SB3 PPO with its defaults on ``env_id`` and evaluate at every mark of ``at``."""
    seed, env_id, at, episodes, overrides, reward, limit = job
    import arl.shared  # noqa: F401
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)

    class Outcomes(BaseCallback):
        """Training-episode outcomes (the Monitor's episode ends), to report what the agent saw."""

        def __init__(self):
            super().__init__()
            self.success: list[bool] = []
            self.collision: list[bool] = []

        def _on_step(self) -> bool:
            for info, done in zip(self.locals["infos"], self.locals["dones"]):
                if done:
                    self.success.append(bool(info.get("is_success")))
                    self.collision.append(bool(info.get("collision")))
            return True

    env = make_env(env_id, overrides, reward, limit)
    model = PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0)
    outcomes = Outcomes()
    marks, start, trained = {}, time.perf_counter(), 0
    for mark in sorted(at):
        model.learn(mark - trained, callback=outcomes, reset_num_timesteps=False, progress_bar=False)
        trained = model.num_timesteps
        recent = slice(-100, None)
        marks[mark] = {**evaluate_policy(model, env_id, episodes, overrides, reward, limit), "timesteps": trained,
                       "train_success_last100": float(np.mean(outcomes.success[recent] or [0.0])),
                       "train_collision_last100": float(np.mean(outcomes.collision[recent] or [0.0])),
                       "wall_s": time.perf_counter() - start}
        print(f"seed {seed}, {trained} steps: success {100 * marks[mark]['success']:.0f} %, collisions "
              f"{100 * marks[mark]['collision']:.0f} %", flush=True)
    env.close()
    return {"seed": seed, "marks": marks}


def env_defaults(env_id: str, overrides=None, reward=None, limit=None) -> dict:
    """What the env is built with (for the report)."""
    env = make_env(env_id, overrides, reward, limit)
    cfg = env.unwrapped.config
    out = {"observation_size": int(env.observation_space.shape[0]), "extended_obs": cfg.extended_obs,
           "difficulty": cfg.difficulty, "max_steps": cfg.max_steps,
           "max_episode_steps": env.spec.max_episode_steps if env.spec else None, "reward": cfg.reward.to_dict()}
    env.close()
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env-id", default="ARL/PlanarArmReach-v0")
    parser.add_argument("--at", type=int, nargs="+", default=[60_000, 240_000],
                        help="timesteps at which the deterministic policy is evaluated")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--episodes", type=at_least_one, default=40, help="evaluation episodes per mark")
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="change an EnvConfig default (e.g. difficulty=0); repeatable. Default: none")
    parser.add_argument("--reward", help="reward preset instead of the env's default (paper, toolkit, shaped)")
    parser.add_argument("--max-episode-steps", type=int,
                        help="episode limit instead of the registered one (gym.make's max_episode_steps)")
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args(argv)
    jobs = [(s, args.env_id, tuple(args.at), args.episodes, args.set, args.reward, args.max_episode_steps)
            for s in args.seeds]
    if len(jobs) == 1:
        results = [run_seed(jobs[0])]
    else:
        with get_context("spawn").Pool(min(args.processes, len(jobs))) as pool:
            results = pool.map(run_seed, jobs)
    summary = {"env_id": args.env_id, "env": env_defaults(args.env_id, args.set, args.reward, args.max_episode_steps), "seeds": args.seeds,
               "episodes": args.episodes, "runs": results}
    print(f"SB3 PPO (all defaults) on {args.env_id} {summary['env']}")
    for mark in sorted(args.at):
        rows = [r["marks"][mark] for r in results]
        succ = [r["success"] for r in rows]
        coll = [r["collision"] for r in rows]
        print(f"after {mark // 1000}k steps: success {100 * np.mean(succ):.1f} %, collisions "
              f"{100 * np.mean(coll):.1f} % over seeds {args.seeds} ({args.episodes} episodes each; "
              f"per seed {[round(100 * s) for s in succ]} / {[round(100 * c) for c in coll]}); training "
              f"episodes (last 100): success {100 * np.mean([r['train_success_last100'] for r in rows]):.0f} %, "
              f"collisions {100 * np.mean([r['train_collision_last100'] for r in rows]):.0f} %; "
              f"{np.mean([r['wall_s'] for r in rows]):.0f} s")
    if args.json:
        write_json(args.json, "sb3", json.loads(json.dumps(summary, default=str)), argv)
    return summary


if __name__ == "__main__":
    main()
