"""Training throughput: our PPO against Stable-Baselines3's PPO on the same task with the same settings.

The task (both sides): the 2D planar arm, ``ArmReachEnv("2d", EnvConfig())``,
i.e. what ``gym.make("ARL/PlanarArmReach-v0")`` builds: the default difficulty
(``EnvConfig.difficulty``, 7, "starter": open scenes, a static blocker, or one or
two obstacles crossing the path), the default reward and observation, each
scenario's 400-step limit, scenarios drawn by the env itself; no curriculum.

The settings (both sides): one env copy, rollout 2048 steps, minibatch 64,
10 epochs, Adam 3e-4 (constant), gamma 0.99, GAE lambda 0.95, clip 0.2, no value
clipping, entropy 0.01, value coefficient 0.5, gradient-norm clip 0.5,
per-minibatch advantage normalisation, no observation or reward
normalisation (SB3's defaults; ours switched off to match), separate actor
and critic MLPs 128-128 tanh with orthogonal init (ours stores the two side by
side and evaluates both in one batched matmul per layer,
``arl.shared.rl.networks.StackedLinear``: the same networks and gradients, fewer
kernel calls), state-independent log-std starting at 0, actions clipped to the
box; CPU, one torch thread.
:func:`our_settings` and :func:`sb3_settings` read these back from the two
configs, and ``tests/test_benchmarks.py`` asserts they are equal.

The figure is env steps trained over the time of a whole training call
(construction, rollouts, updates), interleaved round by round in this process
so machine noise hits both alike; steps are counted, not requested (ours:
progress.csv's last ``timesteps``; SB3: ``model.num_timesteps``). Both wall
time and this process's CPU time are reported: on a machine shared with other
jobs the CPU-time ratio is the steadier one (each side runs on one thread, so
on an idle machine the two agree). Bar: ours >= 2x SB3 in CPU time.

    python benchmarks/bench_throughput.py [--steps 8192] [--rounds 3]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import torch
from arl.bench import at_least_one, write_json

N_STEPS, BATCH, EPOCHS, HIDDEN = 2048, 64, 10, (128, 128)
STAGE = "2d"


def task_env_config():
    """The one EnvConfig both sides train on."""
    from arl.shared.task.env import EnvConfig

    return EnvConfig()


def our_config(steps: int, vector: str = "serial", num_envs: int = 1):
    """Our TrainConfig of the benchmark (no evaluation, one checkpoint at the end)."""
    from arl.shared.rl.ppo import PPOConfig
    from arl.shared.runs.config import TrainConfig
    from arl.shared.task.curriculum import CurriculumConfig

    return TrainConfig(algo="ppo", stage=STAGE, total_timesteps=steps, n_steps=N_STEPS // num_envs,
                       num_envs=num_envs, vector=vector, eval_episodes=0, checkpoint_every=0,
                       env=task_env_config(), curriculum=CurriculumConfig(enabled=False),
                       ppo=PPOConfig(learning_rate=3e-4, batch_size=BATCH, n_epochs=EPOCHS, gamma=0.99,
                                     gae_lambda=0.95, clip_coef=0.2, clip_vloss=False, ent_coef=0.01,
                                     vf_coef=0.5, max_grad_norm=0.5, norm_adv=True, normalize_obs=False,
                                     normalize_reward=False, anneal_lr=False, target_kl=None,
                                     hidden=HIDDEN, activation="tanh", orthogonal_init=True,
                                     log_std_init=0.0))


def sb3_kwargs() -> dict[str, Any]:
    """Keyword arguments of SB3's ``PPO("MlpPolicy", env, **kwargs)`` in the benchmark."""
    return dict(n_steps=N_STEPS, batch_size=BATCH, n_epochs=EPOCHS, learning_rate=3e-4, gamma=0.99,
                gae_lambda=0.95, clip_range=0.2, clip_range_vf=None, ent_coef=0.01, vf_coef=0.5,
                max_grad_norm=0.5, normalize_advantage=True, target_kl=None, use_sde=False, device="cpu",
                seed=0, verbose=0,
                policy_kwargs=dict(net_arch=dict(pi=list(HIDDEN), vf=list(HIDDEN)), activation_fn=torch.nn.Tanh,
                                   ortho_init=True, log_std_init=0.0))


def make_sb3_env():
    """SB3's env: the same stage env with the same EnvConfig (SB3 adds its Monitor and DummyVecEnv)."""
    from arl.shared.task.env import ArmReachEnv

    return ArmReachEnv(STAGE, task_env_config())


def our_settings(config) -> dict[str, Any]:
    """The task and settings of our side, read from its TrainConfig."""
    from arl.shared.config import config_to_dict

    p = config.ppo
    return {"stage": config.stage, "env": config_to_dict(config.env),
            "difficulty": config.env.difficulty if not config.curriculum.enabled else "curriculum",
            "num_envs": config.num_envs, "rollout": config.n_steps * config.num_envs, "batch": p.batch_size,
            "epochs": p.n_epochs, "lr": p.learning_rate, "lr_schedule": "linear" if p.anneal_lr else "constant",
            "gamma": p.gamma, "gae_lambda": p.gae_lambda, "clip": p.clip_coef,
            "clip_value": p.clip_coef if p.clip_vloss else None, "ent_coef": p.ent_coef, "vf_coef": p.vf_coef,
            "max_grad_norm": p.max_grad_norm, "norm_adv": p.norm_adv, "normalize_obs": p.normalize_obs,
            "normalize_reward": p.normalize_reward, "target_kl": p.target_kl, "hidden_pi": tuple(p.hidden),
            "hidden_vf": tuple(p.hidden), "activation": p.activation, "ortho_init": p.orthogonal_init,
            "log_std_init": p.log_std_init}


def _wrapper_chain(env) -> list:
    """``env`` and every env it wraps (gymnasium's ``.env``, SB3's VecEnv ``.venv``), outermost first."""
    chain = [env]
    while True:
        inner = getattr(chain[-1], "venv", None) or getattr(chain[-1], "env", None)
        if inner is None or inner is chain[-1]:
            return chain
        chain.append(inner)


def normalisation_of(env) -> tuple[bool, bool]:
    """(observations normalised, rewards normalised) by a wrapper around ``env``: SB3's ``VecNormalize``
    (its ``norm_obs`` / ``norm_reward``) or gymnasium's ``NormalizeObservation`` / ``NormalizeReward``."""
    obs = reward = False
    for layer in _wrapper_chain(env):
        name = type(layer).__name__
        if name == "VecNormalize":
            obs, reward = obs or bool(layer.norm_obs), reward or bool(layer.norm_reward)
        obs = obs or name == "NormalizeObservation"
        reward = reward or name == "NormalizeReward"
    return obs, reward


def sb3_settings(kwargs: dict[str, Any], env) -> dict[str, Any]:
    """The task and settings of SB3's side, read from its PPO arguments and the env it is given.

    SB3 trains as many copies as the env it is given holds (one plain env: one,
    in a DummyVecEnv) and normalises only what a normalising wrapper around it does.
    """
    from arl.shared.config import config_to_dict

    pk = kwargs["policy_kwargs"]
    activation = {torch.nn.Tanh: "tanh", torch.nn.ReLU: "relu"}[pk.get("activation_fn", torch.nn.Tanh)]
    lr = kwargs["learning_rate"]
    num_envs = int(getattr(env, "num_envs", 1))
    normalize_obs, normalize_reward = normalisation_of(env)
    copies = getattr(env, "envs", None)  # a vector env (gymnasium's or SB3's): its first copy's task
    env = (copies[0] if copies else env).unwrapped
    return {"stage": env.stage.name, "env": config_to_dict(env.config),
            "difficulty": env.config.difficulty, "num_envs": num_envs, "rollout": kwargs["n_steps"] * num_envs,
            "batch": kwargs["batch_size"], "epochs": kwargs["n_epochs"], "lr": lr,
            "lr_schedule": "constant" if isinstance(lr, float) else "schedule", "gamma": kwargs["gamma"],
            "gae_lambda": kwargs["gae_lambda"], "clip": kwargs["clip_range"], "clip_value": kwargs["clip_range_vf"],
            "ent_coef": kwargs["ent_coef"], "vf_coef": kwargs["vf_coef"], "max_grad_norm": kwargs["max_grad_norm"],
            "norm_adv": kwargs["normalize_advantage"], "normalize_obs": normalize_obs, "normalize_reward": normalize_reward,
            "target_kl": kwargs["target_kl"], "hidden_pi": tuple(pk["net_arch"]["pi"]),
            "hidden_vf": tuple(pk["net_arch"]["vf"]), "activation": activation,
            "ortho_init": pk.get("ortho_init", True), "log_std_init": pk.get("log_std_init", 0.0)}


def run_ours(steps: int, out: Path, vector: str = "serial", num_envs: int = 1) -> tuple[float, float, int]:
    """(env steps per wall second, per CPU second of this process, steps trained) of one call of ours."""
    from arl.shared.runs.training import train
    from arl.shared.viz.curves import read_progress

    cfg = our_config(steps, vector, num_envs)
    t0, c0 = time.perf_counter(), time.process_time()
    train(cfg, out, progress=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    trained = int(read_progress(out)["timesteps"][-1])
    return trained / wall, trained / cpu, trained


def run_sb3(steps: int) -> tuple[float, float, int]:
    """(env steps per wall second, per CPU second of this process, steps trained) of one call of SB3's."""
    from stable_baselines3 import PPO

    t0, c0 = time.perf_counter(), time.process_time()
    env = make_sb3_env()
    model = PPO("MlpPolicy", env, **sb3_kwargs())
    model.learn(total_timesteps=steps)
    env.close()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return model.num_timesteps / wall, model.num_timesteps / cpu, int(model.num_timesteps)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=at_least_one, default=8192, help="timesteps per training call (a multiple of 2048)")
    parser.add_argument("--rounds", type=at_least_one, default=3, help="interleaved rounds (median reported)")
    parser.add_argument("--async-envs", action="store_true", help="also time ours with 2 async env copies")
    parser.add_argument("--profile", action="store_true", help="also print the top entries of a profile of ours")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    ours_cfg = our_config(args.steps)
    env = make_sb3_env()
    same = our_settings(ours_cfg) == sb3_settings(sb3_kwargs(), env)
    env.close()
    if not same:
        raise SystemExit("bench_throughput: the two sides would train different tasks or settings")
    print(f"task: stage {STAGE}, difficulty {ours_cfg.env.difficulty}, no curriculum; rollout {N_STEPS}, "
          f"minibatch {BATCH}, {EPOCHS} epochs, MLP {HIDDEN} tanh, one env copy, one torch thread")
    ours, sb3, ours_cpu, sb3_cpu, ours_async = [], [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        # untimed warm-up of both sides: one-time imports (torch's optimiser pulls in torch._dynamo, ~1.4 s;
        # stable_baselines3 its own) would otherwise be charged to whichever first round comes first
        run_ours(N_STEPS, Path(tmp) / "warmup")
        run_sb3(N_STEPS)
        for k in range(args.rounds):
            rate, cpu_rate, n_ours = run_ours(args.steps, Path(tmp) / f"ours{k}")
            ours.append(rate)
            ours_cpu.append(cpu_rate)
            rate, cpu_rate, n_sb3 = run_sb3(args.steps)
            sb3.append(rate)
            sb3_cpu.append(cpu_rate)
            if args.async_envs:
                ours_async.append(run_ours(args.steps, Path(tmp) / f"async{k}", "async", 2)[0])
            print(f"round {k + 1}: ours {ours[-1]:6.0f} env-steps/s ({ours_cpu[-1]:.0f} per CPU-s, {n_ours} steps)   "
                  f"sb3 {sb3[-1]:6.0f} env-steps/s ({sb3_cpu[-1]:.0f} per CPU-s, {n_sb3} steps)"
                  + (f"   ours async x2 {ours_async[-1]:7.0f}" if ours_async else ""))
    result = {"ours": statistics.median(ours), "sb3": statistics.median(sb3), "steps": args.steps,
              "rounds": args.rounds, "ours_cpu": statistics.median(ours_cpu), "sb3_cpu": statistics.median(sb3_cpu)}
    result["ratio"] = result["ours"] / result["sb3"]
    result["ratio_cpu"] = result["ours_cpu"] / result["sb3_cpu"]
    # each round times both back to back, so its ratio sees one machine load
    result["ratio_per_round"] = [o / s for o, s in zip(ours, sb3)]
    result["ratio_median_of_rounds"] = statistics.median(result["ratio_per_round"])
    if ours_async:
        result["ours_async2"] = statistics.median(ours_async)
    if args.profile:  # one more training call of ours, under cProfile (arl.bench.bench_env.profile_top)
        from arl.bench.bench_env import profile_top

        with tempfile.TemporaryDirectory() as tmp:
            result["profile"] = profile_top(lambda: run_ours(args.steps, Path(tmp) / "profile"))
        print("profile of one training call of ours (cProfile, CPU time, by own time):\n" + result["profile"])
    print(f"median: ours {result['ours']:.0f}  sb3 {result['sb3']:.0f} env-steps/s: ratio {result['ratio']:.2f}x wall "
          f"(median of the rounds' {result['ratio_median_of_rounds']:.2f}x), {result['ratio_cpu']:.2f}x CPU time "
          f"(bar >= 2x: {'PASS' if result['ratio_cpu'] >= 2.0 else 'FAIL'})")
    if args.json:
        write_json(args.json, "throughput", result, argv)
    return result


if __name__ == "__main__":
    main()
