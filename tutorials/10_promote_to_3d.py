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
# # Tutorial 10: promote the 2D run to the 3D KUKA and train it there
#
# Paper sections V and VII. `python tutorials/10_promote_to_3d.py [--quick] [--curve CSV] [--out DIR]`
#
# The paper develops on a planar arm and moves to the 3D KUKA "with the same core
# promoted unchanged". `arl promote RUN_2D --out DIR` does that for one run:
#
# 1. take tutorial 07's 2D run (``OUT/run_07``; without it, train a small one here);
# 2. lift its networks to 3D: every 2D vector of the state gets z = 0, and the new
#    weights are set so the 3D network computes the 2D network's function on the
#    z = 0 plane (the table in ``arl.shared.experiments.promotion``); check that, number by number;
# 3. watch the lifted agent act in 3D before any 3D training (and replay one episode);
# 4. train the promoted run on the 3D stage (the same ``train()``) and evaluate it.
#
# `--quick`: tutorial 07's quick run, or a 3k-step 2D run if it is missing, then 3k 3D steps:
# a few updates, the mechanism of the promotion (the tutorial prints how many and says so);
# the learning curve is a full 3D run's (`--curve`, by default the one shipped beside the 3D
# checkpoint). Without it: the 3D quick preset's 100k steps (a few minutes for ppo-smdp).
# Tutorial 11 compares the promoted run with a 3D run trained from scratch.

# %%
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from arl.shared.experiments.promotion import (
    embed_observation,
    new_observation_indices,
    observation_index_map,
    start_promoted_run,
)
from arl.shared.runs.agents import load_agent, make_policy_controller
from arl.shared.runs.checkpoints import read_checkpoint
from arl.shared.runs.config import TrainConfig, make_preset
from arl.shared.runs.evaluation import evaluate, format_summary_table, outcome_of, run_episode
from arl.shared.runs.training import train
from arl.shared.task.env import ArmReachEnv
from arl.shared.task.observation import observation_labels
from arl.shared.task.suites import default_suite
from arl.shared.viz.curves import read_progress
from arl.shared.viz.replay import save_replay
from expected_output import WhatYouShouldSee, compare_counts, sample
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


def source_2d_run(out: Path, quick: bool) -> tuple[Path, str]:
    """Tutorial 07's run if it is there, else a 2D run trained here (reused when run again)."""
    run_07 = out / ("run_07_quick" if quick else "run_07")
    if (run_07 / "checkpoints" / "latest.pt").exists() and read_checkpoint(run_07)["config"]["stage"] == "2d":
        return run_07, "tutorial 07's run"
    run = out / ("run_10_2d_quick" if quick else "run_10_2d")
    config = make_preset("quick", "ppo-smdp", "2d")
    if quick:  # a few updates (64 decisions per update and copy): the promotion needs a run, not a trained one
        config = replace(config, total_timesteps=3_000, n_steps=64, eval_every=1_500, eval_episodes=4)
    drop_unloadable_run(run)
    latest = run / "checkpoints" / "latest.pt"
    if latest.exists() and read_checkpoint(latest)["timesteps"] >= config.total_timesteps:
        return run, "the 2D run this tutorial trained before"
    train(config, run, resume=latest.exists(), progress=False)
    return run, f"a {config.total_timesteps:,}-step ppo-smdp 2D run trained just now (tutorial 07's is not in --out)"


def outputs(agent, obs_norm: np.ndarray) -> dict[str, np.ndarray]:
    """What the equal-output check compares: value and the policy's distribution parameters."""
    x = torch.from_numpy(obs_norm)
    p = agent.policy
    with torch.no_grad():
        out = {"value": p.value(x).numpy()}
        if hasattr(p, "_heads"):
            means, values, option_logits, duration_logits = p._heads(x)
            out.update(option_logits=option_logits.numpy(), duration_logits=duration_logits.numpy(),
                       param_means=means.numpy(), log_stds=p.log_stds.numpy())
        else:
            out.update(action_mean=p._mean_value(x)[0].numpy(), log_std=p.log_std.numpy())
    return out


cli = parser("Tutorial 10: promote the 2D run to the 3D KUKA and train it there (paper sections V, VII).")
cli.add_argument("--curve", default=str(shipped_curve("3d")),
                 help="a full 3D run's progress.csv for Step 4's learning curve (default: the shipped 3D run's)")
args = arguments(cli)
out = args.out
see = WhatYouShouldSee()


# %% [markdown]
# ## Step 1. The 2D run to promote.

# %%
run_2d, what = source_2d_run(out, args.quick)
state_2d = read_checkpoint(run_2d)
config_2d = TrainConfig.from_dict(state_2d["config"])
print(f"  {run_2d}: {what}; {config_2d.algo}, {state_2d['timesteps']:,} steps, seed {config_2d.seed}")


# %% [markdown]
# ## Step 2. Lift the networks from 2D to 3D (arl.shared.experiments.promotion).

# %%
extended = bool(config_2d.env.extended_obs)  # the run's observation layout (tutorial 01)
index_map = observation_index_map(extended)
labels2, labels3 = observation_labels(2, extended, 3), observation_labels(3, extended, 7)
print("  2D index -> 3D index of the same quantity (z entries are new):")
print("   " + "  ".join(f"{labels2[i]}:{i}->{j}" for i, j in enumerate(index_map)))
print("   new z inputs: " + ", ".join(f"{labels3[j]}:{j}" for j in new_observation_indices(extended)))
print("  input layers: 2D columns copied, z columns 0; normaliser: z mean 0, var 1 (so z = 0 stays 0);")
print("  action (or option-parameter) heads: x, y rows copied, z row 0; the new log-std copies the mean")
print("  of the 2D ones; hidden layers, critics, option selector and duration head copied unchanged.")
steps_3d = 3_000 if args.quick else make_preset("quick", config_2d.algo, "3d").total_timesteps
run = out / ("run_10_promoted_quick" if args.quick else "run_10_promoted")
drop_unloadable_run(run)
latest = run / "checkpoints" / "latest.pt"
if not latest.exists():
    start_promoted_run(run_2d, run, timesteps=steps_3d)
provenance = json.loads((run / "promotion.json").read_text())
print(f"  -> {run}/ (promotion.json: promoted_from {provenance['promoted_from']})")

# the equal-output check on real 2D states, embedded with z = 0
agent_2d, _ = load_agent(run_2d)
lifted = load_agent(run / "checkpoints" / "step_00000000.pt")[0]
env_2d = ArmReachEnv("2d", config_2d.env)
obs2 = np.array([env_2d.reset(options={"scenario": s})[0] for s in default_suite("2d", 2, seed=1)])
env_2d.close()
before = outputs(agent_2d, agent_2d.obs_rms.normalize(obs2))
after = outputs(lifted, lifted.obs_rms.normalize(embed_observation(obs2, extended)))
print(f"  check on {len(obs2)} real 2D states embedded with z = 0 (largest |2D - lifted| per output):")
gaps = {}
for name, value in before.items():
    lifted_value = after[name]
    if lifted_value.shape != value.shape:  # the action-like outputs gained a z entry: compare x, y
        lifted_value = lifted_value[..., :2]
    gaps[name] = float(np.abs(lifted_value - value).max())
    print(f"    {name:<16} {gaps[name]:.1e}")
print("  (float rounding only: on the plane the 3D network is the 2D network)")


# %% [markdown]
# ## Step 3. The lifted agent in 3D, before any 3D training.

# %%
config = TrainConfig.from_dict(read_checkpoint(run)["config"])
suite = default_suite("3d", per_level=1 if args.quick else 5, seed=0, levels=tuple(config.curriculum.levels))
env_config = replace(config.env, max_steps=None)
lifted_controller = make_policy_controller(run / "checkpoints" / "step_00000000.pt")
zero_shot = evaluate(lifted_controller, suite, env_config, "3d")
print(format_summary_table(zero_shot, f"  lifted {config.algo}, no 3D training ({len(suite)} 3D scenarios)"))
env_3d = ArmReachEnv("3d", env_config)
shown = next((s for s in suite if s.obstacles), suite[0])
replays = []
episode, trajectory = run_episode(env_3d, lifted_controller, shown, record=True)
replays.append(save_replay(trajectory, out / f"10_lifted_{shown.name}.gif",
                           title=f"lifted {config.algo}, no 3D training, on {shown.name}: {outcome_of(episode)}"))
show(replays[-1], f"replay of the lifted agent on {shown.name} ({outcome_of(episode)})")
if config.algo == "ppo":
    print("  Flat PPO commands z velocity 0 at first: it can only reach goals at its start height.")
else:
    print("  The options agent picks waypoints, not velocities: Move to Waypoint aims at")
    print("  goal + 0.8 |goal - ee| clip1(param) with param_z = 0, i.e. level with the goal, so the 2D policy")
    print("  already reaches open goals in 3D.")


# %% [markdown]
# ## Step 4. Train the promoted run on the 3D stage, and a full 3D run's learning curve

# %%
state = read_checkpoint(run)
if state["timesteps"] < steps_3d:
    print("  (the same loop as `arl train --out DIR --resume`: it starts from step 0's lifted checkpoint)")
    train(replace(config, total_timesteps=max(steps_3d, config.total_timesteps)), run, resume=True,
          progress=False)
else:
    print(f"  reusing the finished run in {run} (delete it to retrain)")
trained_steps = read_checkpoint(run)["timesteps"]
trained = evaluate(make_policy_controller(run), suite, env_config, "3d")
print(format_summary_table(trained, f"  promoted {config.algo} after {trained_steps:,} 3D steps"))
run_updates = len(read_progress(run)["timesteps"])
print(f"  the promoted run: {run_updates} update(s) of 3D training"
      + (": the mechanism, too few to learn; the curve below is a full 3D run's" if args.quick else ""))
full = read_curve(args.curve)
print(f"  a full 3D run's curve: {describe_curve(full, '3d')}")
curve = plot_curve(full, ["return_mean", "success_rate", "eval_success_rate"], out / "10_3d_learning_curve.png",
                   f"a full run on the 3D KUKA ({len(full['timesteps'])} updates)",
                   {"return_mean": "training return", "success_rate": "training success",
                    "eval_success_rate": "validation success (deterministic)"})
show(curve, "picture")
trained_controller = make_policy_controller(run)
episode, trajectory = run_episode(env_3d, trained_controller, shown, record=True)
replays.append(save_replay(trajectory, out / f"10_promoted_{shown.name}.gif",
                           title=f"promoted {config.algo} after {trained_steps:,} 3D steps on {shown.name}: "
                                 f"{outcome_of(episode)}"))
show(replays[-1], f"replay of the trained agent on {shown.name} ({outcome_of(episode)})")
env_3d.close()
n = len(suite)
k_before = sum(e["success"] for e in zero_shot["episodes"])
k_after = sum(e["success"] for e in trained["episodes"])
progress = read_progress(run)
returns = progress["return_mean"][~np.isnan(progress["return_mean"])]
quarter = max(1, len(returns) // 4)
early, late = float(returns[:quarter].mean()), float(returns[-quarter:].mean())
print(f"\n  success on the 3D suite: {k_before}/{n} lifted as is, {k_after}/{n} after 3D training")
print(f"  training return (stochastic policy): {early:.0f} in the first quarter of the run, {late:.0f} in the last")
timeouts = sum(outcome_of(e) == "timeout" for e in trained["episodes"])
if k_after < k_before and late > early and config.algo != "ppo":
    fail = trained["summary"]["goal_distance_unsuccessful"]
    print("  The stochastic policy improved, the deterministic one got worse: "
          f"{timeouts} timeout(s), failed episodes ending {fail:.2f} m from the goal on average")
    print("  (the mean decision is not what the sampled ones were rewarded for).")

see.check(f"the lifted network computes the 2D network's outputs on z = 0 states (largest gap "
          f"{max(gaps.values()):.1e} over {', '.join(gaps)})", max(gaps.values()) < 1e-5,
          "promotion copies the 2D weights and zeroes the z columns: same function on the plane")
see.number(f"lifted, before any 3D training: {sample(k_before, n)}")
see.number(f"after {trained_steps:,} 3D steps: {sample(k_after, n)}")
words = compare_counts("after", k_after, "before", k_before, n)
if "larger than the noise" in words:
    see.number(words)
else:
    see.noise(words)
see.number(f"the promoted run's training return (stochastic policy): {early:.0f} in the first quarter, {late:.0f} "
           f"in the last ({len(returns)} updates)" + ("; too few updates to call it learning" if len(returns) < 10 else ""),
           "the training return is the sampled policy on the curriculum's level; the success above is the "
           "deterministic one on the held-out suite, so the two can move apart")
fifth = max(1, len(full["timesteps"]) // 5)
first_success, last_success = (float(np.nanmean(full["success_rate"][part])) for part in (slice(None, fifth),
                                                                                          slice(-fifth, None)))
see.check(f"the full 3D run's training success: {first_success:.2f} in its first fifth, {last_success:.2f} in its last",
          len(full["timesteps"]) >= 3 and np.isfinite(last_success), f"{describe_curve(full, '3d')}")
see.exercise("the 3D budget: train the promoted run to the 3D quick preset's 100k steps.",
             "deterministic success on the obstacle scenes rises; open stays high.",
             f"arl promote {run_2d} --out {out / 'ex10_promoted'} --timesteps 100000",
             f"arl evaluate --stage 3d --controller ppo-smdp --checkpoint {out / 'ex10_promoted'} --episodes 20 "
             "against this tutorial's numbers.")
see.exercise("the starting weights: the control run, same config and seed, fresh weights.",
             "without the lifted weights the agent starts from 0 % and needs the 3D steps to learn reaching.",
             f"arl promote {run_2d} --out {out / 'ex10_scratch'} --timesteps 10000 --from-scratch",
             f"{out / 'ex10_scratch' / 'progress.csv'} against this run's (tutorial 11 draws both).")
see.exercise("which 2D run is promoted: a flat PPO one instead of the options agent.",
             "flat PPO commands z velocity 0 at first, so the lifted agent only reaches goals at its start height.",
             f"arl train --algo ppo --timesteps 20000 --out {out / 'ex10_ppo_2d'}",
             f"then arl promote {out / 'ex10_ppo_2d'} --out {out / 'ex10_ppo_3d'} --timesteps 10000 and its "
             "zero-shot evaluation.")
print(f"Run directory (tutorial 11 compares it with a from-scratch run): {run.resolve()}")
see.show()
