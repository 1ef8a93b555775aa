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
# # Tutorial 06: PPO by hand -- eq. (1) and what PPO estimates of it, eqs. (2)-(5), the options network, the diagnostics
#
# `python tutorials/06_ppo_by_hand.py [--quick] [--gamma 0.9] [--lam 0.8] [--clip 0.2] [--checkpoint PATH] [--curve CSV] [--out DIR]`
#
# Spinning Up's order: background, key equations, then the numbers. Steps 1-4 are small
# enough to redo with a pencil; the script prints every intermediate number and checks its
# hand computation against the library's function (`arl.shared.rl.ppo`, `arl.shared.rl.smdp`,
# `arl.shared.rl.networks`).
#
#     pi* = argmax_pi E_{tau ~ pi}[ sum_{t=0}^{T} gamma^t r_t ]                (1)
#     delta_t = r_t + gamma V(s_{t+1}) - V(s_t)                                  (4)
#     A_t     = sum_l (gamma lambda)^l delta_{t+l}                                (3)
#     L^CLIP  = E_t[ min(r_t(theta) A_t, clip(r_t(theta), 1-eps, 1+eps) A_t) ]    (2)
#     pi(a, d | s) = pi_a(a | s) pi_d(d | s)                                     (5)
#
# 1. GAE on a 5-step rollout with an episode end in the middle, by hand, against `gae`;
# 2. the clipped surrogate on six samples, against `clipped_surrogate_loss` and `ppo_losses`;
# 3. SMDP GAE with gamma^tau on four macro-actions, against `smdp_gae`;
# 4. the options network of section V with the toolkit's three options, its parameter
#    counts, and eq. (5) on one decision, against `factorised_log_prob`;
# 5. eq. (1) on the shipped hybrid: the objective estimated by the Monte-Carlo return of
#    seeded episodes, beside the critic's value of their first states;
# 6. PPO's diagnostics with their healthy ranges: a tiny real run (the mechanism) and the
#    shipped full run's progress.csv (the verdict).
#
# Steps 1-3 use gamma 0.9 and lambda 0.8 (round numbers for paper); training uses the
# paper's 0.99 and 0.95.

# %%
import math
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from arl.shared.control.options import OptionsConfig, OptionsWrapper  # noqa: E402
from arl.shared.rl.networks import (  # noqa: E402
    ActorCritic,
    OptionsActorCritic,
    factorised_log_prob,
    gaussian_log_prob,
)
from arl.shared.rl.ppo import PPOConfig, clipped_surrogate_loss, gae, ppo_losses  # noqa: E402
from arl.shared.rl.smdp import smdp_gae  # noqa: E402
from arl.shared.runs.agents import load_agent, make_policy_controller  # noqa: E402
from arl.shared.runs.checkpoints import read_checkpoint  # noqa: E402
from arl.shared.runs.config import TrainConfig, make_preset  # noqa: E402
from arl.shared.runs.evaluation import outcome_of, run_episode  # noqa: E402
from arl.shared.runs.training import train  # noqa: E402
from arl.shared.runs.vector_env import options_for  # noqa: E402
from arl.shared.task.env import ArmReachEnv  # noqa: E402
from arl.shared.task.reward import smdp_return  # noqa: E402
from arl.shared.task.suites import generate_suite  # noqa: E402
from arl.shared.viz.curves import read_progress  # noqa: E402
from arl.shared.viz.replay import save_replay  # noqa: E402
from by_hand import discounted_return  # noqa: E402
from expected_output import PPO_HEALTHY, WhatYouShouldSee, verdict_line  # noqa: E402
from matplotlib.patches import FancyBboxPatch  # noqa: E402
from tutorial_setup import (  # noqa: E402
    arguments,
    describe_curve,
    drop_unloadable_run,
    parser,
    read_curve,
    shipped_curve,
    show,
)

SHIPPED = Path(shipped_curve("2d")).with_name("standard_2d_ppo-smdp-mpc_s0.pt")

class FixedPolicy:
    """Stands in for a network in ``ppo_losses``: returns the given log-probs (the 'new policy')."""

    def __init__(self, logp: torch.Tensor):
        self.logp = logp

    def evaluate(self, obs, action):
        n = self.logp.shape[0]
        return self.logp, torch.zeros(n), torch.zeros(n)


def step1_gae(gamma: float, lam: float) -> dict:
    rewards = np.array([1.0, 0.0, 2.0, -1.0, 0.5])
    values = np.array([0.5, 0.8, 1.0, 0.2, 0.4])
    dones = np.array([0.0, 0.0, 1.0, 0.0, 0.0])  # the episode ends after step 2; a new one starts at step 3
    last_value = 0.6                               # V(s_5), the state after the rollout (bootstrap)
    print(f"  rollout (T = 5, one env), gamma {gamma}, lambda {lam}, gamma*lambda = {gamma * lam:g}")
    print("    t    r_t    V(s_t)  done_t")
    for t in range(5):
        print(f"    {t}  {rewards[t]:+5.1f}   {values[t]:5.2f}   {int(dones[t])}")
    print(f"    V(s_5) = {last_value} (bootstrap: the rollout stopped mid-episode)")
    print("  backwards, eq. (4) then the recursion form of eq. (3), A_t = delta_t + gamma lambda (1 - done_t) A_{t+1}:")
    hand = np.zeros(5)
    deltas = np.zeros(5)
    following = 0.0
    for t in reversed(range(5)):
        v_next = last_value if t == 4 else values[t + 1]
        keep = 1.0 - dones[t]
        deltas[t] = rewards[t] + gamma * v_next * keep - values[t]
        hand[t] = deltas[t] + gamma * lam * keep * following
        print(f"    t={t}: delta = {rewards[t]:+.1f} + {gamma} x {v_next:.2f} x {keep:.0f} - {values[t]:.2f} = "
              f"{deltas[t]:+.4f};  A = {deltas[t]:+.4f} + {gamma * lam:g} x {keep:.0f} x {following:+.4f} "
              f"= {hand[t]:+.4f}")
        following = hand[t]
    sum_form = deltas[0] + gamma * lam * deltas[1] + (gamma * lam) ** 2 * deltas[2]
    print(f"  eq. (3) as a sum for t = 0 (it stops at the episode end, t = 2): delta_0 + {gamma * lam:g} delta_1 + "
          f"{gamma * lam:g}^2 delta_2 = {sum_form:+.4f}")
    adv, returns = gae(rewards, values, dones, np.array(last_value), gamma, lam)
    print(f"  arl.shared.rl.ppo.gae:  A = {np.round(adv, 4)}")
    print(f"  value targets R_t = A_t + V(s_t) = {np.round(returns, 4)}")
    return {"hand": hand, "adv": adv, "sum_form": sum_form, "returns": returns, "values": values}


def step2_clip(eps: float) -> dict:
    ratios = np.array([0.6, 0.7, 0.95, 1.1, 1.4, 1.5])
    advantages = np.array([-1.0, 1.0, -2.0, 0.5, -1.0, 1.0])
    old_logp = np.array([-1.0, -0.5, -2.0, -1.2, -0.7, -1.5])
    new_logp = old_logp + np.log(ratios)
    n = len(ratios)
    print(f"  six samples, clip epsilon {eps} (ratio kept in [{1 - eps:g}, {1 + eps:g}] where that is pessimistic):")
    print("    i  ratio     A    r*A   clip(r)*A   min   term      d loss / d log pi")
    logp = torch.tensor(new_logp, requires_grad=True)
    loss = clipped_surrogate_loss(logp, torch.tensor(old_logp), torch.tensor(advantages), eps)
    loss.backward()
    grads = logp.grad.numpy()
    hand_min, clipped_by_min = [], []
    for i, (r, a) in enumerate(zip(ratios, advantages)):
        unclipped, clipped = r * a, min(max(r, 1 - eps), 1 + eps) * a
        m = min(unclipped, clipped)
        is_clipped = clipped < unclipped
        hand_min.append(m)
        clipped_by_min.append(is_clipped)
        term = "clipped" if is_clipped else ("both" if clipped == unclipped else "r*A")
        print(f"    {i}  {r:4.2f}  {a:+5.1f}  {unclipped:+5.2f}     {clipped:+5.2f}   {m:+5.2f}   {term:<8}  "
              f"{grads[i]:+.4f}")
    hand_loss = -float(np.mean(hand_min))
    print(f"  loss = -mean(min) = {hand_loss:+.4f};  arl.shared.rl.ppo.clipped_surrogate_loss = {float(loss.detach()):+.4f}")
    print("  A clipped sample contributes a constant: its gradient is exactly 0, so the update cannot push")
    print("  that ratio further out. The clip only bites in the direction that would profit (A > 0 and r > 1+eps,")
    outside = np.abs(ratios - 1) > eps
    wrong_way = [i for i in range(n) if outside[i] and not clipped_by_min[i]]
    print("  or A < 0 and r < 1-eps); a ratio outside the range that moved the wrong way (samples "
          f"{', '.join(map(str, wrong_way))}) keeps its gradient (-r A / n) and is pulled back.")
    k3 = float(np.mean((ratios - 1) - np.log(ratios)))
    frac = float(np.mean(outside))
    cfg = replace(PPOConfig(), clip_coef=eps, norm_adv=False)
    batch = {"obs": torch.zeros(n, 1), "actions": torch.zeros(n, 1), "logprobs": torch.tensor(old_logp),
             "advantages": torch.tensor(advantages), "returns": torch.zeros(n), "values": torch.zeros(n)}
    _, stats = ppo_losses(FixedPolicy(torch.tensor(new_logp)), batch, cfg)
    print(f"  approx KL (k3 estimator) = mean((r - 1) - log r) = {k3:.4f};  clip fraction = share of |r - 1| > "
          f"{eps:g} = {frac:.3f}")
    print(f"  (the clip fraction counts the {int(outside.sum())} samples outside the range; only "
          f"{int(np.sum(clipped_by_min))} of them lose their gradient)")
    print(f"  arl.shared.rl.ppo.ppo_losses reports approx_kl {float(stats['approx_kl']):.4f}, clip_fraction "
          f"{float(stats['clip_fraction']):.3f}")
    expected_grads = np.where(clipped_by_min, 0.0, -ratios * advantages / n)
    return {"hand_loss": hand_loss, "loss": float(loss.detach()), "grads": grads, "expected_grads": expected_grads,
            "k3": k3, "frac": frac, "stats": {k: float(v) for k, v in stats.items()},
            "n_clipped": int(np.sum(clipped_by_min))}


def step3_smdp(gamma: float, lam: float) -> dict:
    steps = [[1.0, 0.5, 0.6], [-0.5], [0.5] * 8, [1.0, 0.2]]   # primitive rewards inside each macro-action
    taus = np.array([len(s) for s in steps], dtype=float)
    R = np.array([smdp_return(s, gamma) for s in steps])       # eq. (6)
    values = np.array([1.0, 1.5, 1.2, 3.0])
    dones = np.zeros(4)
    last_value = 2.0
    print("  four decisions; R_k by eq. (6) from the primitive rewards inside each:")
    for k, s in enumerate(steps):
        terms = " + ".join(f"{gamma}^{i} x {r:g}" for i, r in enumerate(s[:3])) + (" + ..." if len(s) > 3 else "")
        print(f"    k={k}: tau = {len(s)}, R = {terms} = {R[k]:+.4f},  V(s_k) = {values[k]}")
    print(f"    V(s_4) = {last_value} (bootstrap)")
    print("  backwards: delta_k = R_k + gamma^tau V(s_{k+1}) - V(s_k);  A_k = delta_k + (gamma lambda)^tau A_{k+1}")
    hand = np.zeros(4)
    following = 0.0
    for k in reversed(range(4)):
        v_next = last_value if k == 3 else values[k + 1]
        g, gl = gamma ** taus[k], (gamma * lam) ** taus[k]
        delta = R[k] + g * v_next - values[k]
        hand[k] = delta + gl * following
        print(f"    k={k}: gamma^{taus[k]:.0f} = {g:.4f}, (gamma lambda)^{taus[k]:.0f} = {gl:.4f};  delta = "
              f"{R[k]:+.4f} + {g:.4f} x {v_next} - {values[k]} = {delta:+.4f};  A = {hand[k]:+.4f}")
        following = hand[k]
    adv, _ = smdp_gae(R, values, dones, taus, np.array(last_value), gamma, lam)
    flat, _ = gae(R, values, dones, np.array(last_value), gamma, lam)
    ones, _ = smdp_gae(R, values, dones, np.ones(4), np.array(last_value), gamma, lam)
    print(f"  arl.shared.rl.smdp.smdp_gae: A = {np.round(adv, 4)}")
    print(f"  ignoring tau (flat gae on the same transitions):   {np.round(flat, 4)}")
    print(f"  The 8-step macro-action (k=2) sees the next value discounted by {gamma ** 8:.3f}, not {gamma}: "
          "treating it as one step would")
    print(f"  overvalue what follows it by {(gamma - gamma ** 8) * values[3]:.3f} and credit it for the future it "
          "did not wait for.")
    return {"hand": hand, "adv": adv, "flat": flat, "ones": ones, "R": R}


def count(module) -> int:
    return sum(p.numel() for p in module.parameters()) if hasattr(module, "parameters") else module.numel()


def step4_network(obs: np.ndarray, options: OptionsConfig) -> dict:
    obs_dim, param_dim, k, d_max = len(obs), 2, options.num_options, options.max_duration
    torch.manual_seed(0)
    net = OptionsActorCritic(obs_dim, param_dim, k, d_max)
    print(net)
    parts = {"backbone": (net.backbone, f"{obs_dim}x128 + 128 + 128x128 + 128", obs_dim * 128 + 128 + 128 * 128 + 128),
             "actor heads": (net.actor_heads, f"{k} x (128x{param_dim} + {param_dim})", k * (128 * param_dim + param_dim)),
             "log_stds": (net.log_stds, f"{k} x {param_dim}", k * param_dim),
             "critic heads": (net.critic_heads, f"{k} x (128 + 1)", k * (128 + 1)),
             "option selector": (net.selector, f"{obs_dim}x64 + 64 + 64x{k} + {k}", obs_dim * 64 + 64 + 64 * k + k),
             "duration head": (net.duration_head, f"128x{k * d_max} + {k * d_max}", 128 * k * d_max + k * d_max)}
    counts = {name: count(m) for name, (m, _, _) in parts.items()}
    by_formula = {name: value for name, (_, _, value) in parts.items()}
    print("  parameter counts (formula = count):")
    for name, (_, formula, value) in parts.items():
        print(f"    {name:<16} {formula:<28} = {value:>6,}   (counted: {counts[name]:,})")
    total = count(net)
    print(f"    {'total':<16} {'':<28} = {total:>6,}")
    flat = ActorCritic(obs_dim, param_dim)
    padding = count(flat.heads) - (128 * param_dim + param_dim) - (128 + 1)   # the critic's head, padded
    flat_trained = count(flat) - padding
    print(f"  for contrast, flat PPO's ActorCritic (separate 128-128 tanh actor and critic): {flat_trained:,} "
          f"parameters that train ({count(flat):,} stored: the critic's head is padded to the actor's width with "
          f"{padding} zeros that never train)")

    x = torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0)
    with torch.no_grad():
        means, values, option_logits, duration_logits = net._heads(x)
        decision, logp, value = net.act(x, generator=torch.Generator().manual_seed(1))
    option, d = int(decision[0, 0]), int(decision[0, -1])
    param = decision[0, 1:1 + param_dim]
    option_logp = torch.log_softmax(option_logits[0], -1)[option]
    duration_logp = torch.log_softmax(duration_logits[0, option], -1)[d - 1]
    param_logp = gaussian_log_prob(param, means[0, option], net.log_stds[option].detach())
    by_hand = float(option_logp + param_logp + duration_logp)
    library = float(factorised_log_prob(option_logp, param_logp, duration_logp))
    with torch.no_grad():
        evaluated = float(net.evaluate(x, decision)[0][0])
    print("  one decision of the untrained network on a real observation (level-1 scene):")
    print(f"    pi_o = {np.round(torch.softmax(option_logits[0], -1).numpy(), 3)} (the untrained selector favours "
          f"option 0, Move to Waypoint, by its bias default_bias = {OptionsConfig().default_bias:g})")
    print(f"    pi_d(. | o={option}) = {np.round(torch.softmax(duration_logits[0, option], -1).numpy(), 3)} "
          f"(near uniform over d = 1..{d_max})")
    print(f"    param mean of option {option} = {np.round(means[0, option].numpy(), 4)} (near 0: the waypoint is "
          "the goal itself)")
    print(f"    sampled decision [o, param_x, param_y, d] = {np.round(decision[0].numpy(), 3)}")
    print(f"    eq. (5): log pi_o(o) {float(option_logp):+.4f} + log pi_a(param | o) {float(param_logp):+.4f} + "
          f"log pi_d(d | o) {float(duration_logp):+.4f} = {by_hand:+.4f}")
    print(f"    factorised_log_prob = {library:+.4f}; the network's own act() = {float(logp[0]):+.4f}, "
          f"evaluate() = {evaluated:+.4f}")
    print(f"    V(s) = sum_o pi_o V_o = {float(value[0]):+.4f} (option critics {np.round(values[0].numpy(), 4)})")
    return {"counts": counts, "by_formula": by_formula, "total": total, "flat": flat_trained, "flat_stored": count(flat),
            "num_options": k, "d_max": d_max,
            "logps": (by_hand, library, float(logp[0]), evaluated), "obs_dim": obs_dim}


def draw_network(counts: dict, obs_dim: int, k: int, d_max: int, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(12, 6))
    ax.set_xlim(0, 12)
    ax.set_ylim(0.5, 7.6)
    ax.set_axis_off()

    def box(x, y, w, h, text, color):
        ax.add_patch(FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.05", fc=color, ec="k", lw=1))
        ax.text(x + w / 2, y + h / 2, text, ha="center", va="center", fontsize=8.5)

    def arrow(x0, y0, x1, y1):
        ax.annotate("", (x1, y1), (x0, y0), arrowprops=dict(arrowstyle="->", lw=1.2))

    box(0.2, 3.0, 1.6, 1.0, f"state s\n({obs_dim} values)", "#eeeeee")
    box(2.5, 3.6, 2.4, 1.3, f"backbone\nLinear({obs_dim},128)-ReLU\nLinear(128,128)-ReLU\n"
        f"{counts['backbone']:,} params", "#c6dbef")
    box(2.5, 0.9, 2.4, 1.3, f"option selector\nLinear({obs_dim},64)-ReLU\nLinear(64,{k})\n"
        f"{counts['option selector']:,} params", "#fdd0a2")
    arrow(1.8, 3.6, 2.5, 4.2)
    arrow(1.8, 3.4, 2.5, 1.6)
    ax.text(5.2, 4.35, "h (128)", fontsize=8)
    names = ", ".join(str(o) for o in range(k))
    heads = [(5.9, 5.6, f"actor heads, options {names}\n{k} x Linear(128,2)-Tanh: param means\n{counts['actor heads']} params"),
             (5.9, 4.5, f"critic heads, options {names}\n{k} x Linear(128,1): V_o(s)\n{counts['critic heads']} params"),
             (5.9, 3.4, f"duration head (ours)\nLinear(128, {k}x{d_max}): logits of d | o\n"
                        f"{counts['duration head']:,} params")]
    for x, y, text in heads:
        box(x, y, 3.0, 0.9, text, "#c7e9c0")
        arrow(4.9, 4.25, x, y + 0.45)
    box(5.9, 6.65, 3.0, 0.7, f"log_stds ({k}x2): std of each option's param, {counts['log_stds']} params", "#e5e5e5")
    box(9.5, 4.9, 2.3, 1.4, "pi_a(param | s, o)\nGaussian(mean, std)", "#ffffff")
    box(9.5, 3.2, 2.3, 1.2, "V(s) = sum_o pi_o(o|s) V_o(s)\n(weights detached)", "#ffffff")
    box(9.5, 1.4, 2.3, 1.4, "pi_o(o | s)   pi_d(d | s, o)\neq. (5): log pi =\nlog pi_o + log pi_a + log pi_d",
        "#ffffff")
    arrow(8.9, 6.05, 9.5, 5.6)
    arrow(8.9, 4.95, 9.5, 3.8)
    arrow(8.9, 3.85, 9.5, 2.3)
    arrow(8.9, 7.0, 9.5, 6.1)
    arrow(4.9, 1.55, 9.5, 1.9)
    ax.set_title(f"the options network of section V (OptionsActorCritic): {sum(counts.values()):,} parameters",
                 fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def short_run(out: Path, quick: bool) -> Path:
    """A real flat-PPO run on the 2D arm, small: 4 updates with --quick (the mechanism only), else 40."""
    run = out / ("run_06_ppo_quick" if quick else "run_06_ppo")
    steps = 4_096 if quick else 40_960
    config = make_preset("quick", "ppo", "2d")
    config = replace(config, total_timesteps=steps, n_steps=512, eval_every=10 ** 9, eval_episodes=10,
                     checkpoint_every=10 ** 9)
    drop_unloadable_run(run)
    latest = run / "checkpoints" / "latest.pt"
    if latest.exists() and read_checkpoint(latest)["timesteps"] >= steps:
        print(f"  reusing {run} ({read_checkpoint(latest)['timesteps']:,} steps; delete it to retrain)")
    else:
        train(config, run, resume=latest.exists(), progress=False)
    return run


def plot_diagnostics(progress: dict, path: Path, title: str) -> Path:
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.6))
    for ax, band in zip(axes, PPO_HEALTHY):
        x, y = progress["timesteps"], progress[band.column]
        ax.axhspan(band.low, band.high, color="tab:green", alpha=0.15, label=f"healthy {band.low:g}-{band.high:g}")
        ax.plot(x, y, "o-", color="tab:blue", label=band.column)
        ax.set_xlabel("timesteps")
        ax.set_title(band.column.replace("_", " ").replace("approx kl", "approx KL"))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[2].set_ylim(min(-0.2, np.nanmin(progress["explained_variance"]) - 0.05), 1.05)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path

def eq1_monte_carlo(path: str, n: int) -> dict:
    """Eq. (1) on a trained options agent: the discounted return of ``n`` seeded episodes of its stochastic
    policy, run as it trained (its training low level), beside its critic's value of their first states.

    A decision's reward is eq. (6)'s R = sum_i gamma^i r_i over its tau steps, so the episode's
    sum_t gamma^t r_t is sum_k gamma^(t_k) R_k, t_k the primitive steps before decision k."""
    agent, config = load_agent(path)
    state = read_checkpoint(path)
    gamma = config.ppo.gamma
    # the critic learned returns of rewards divided by the running std of the return (ppo.normalize_reward)
    scaler = state.get("reward_scaler") if config.ppo.normalize_reward else None
    scale = math.sqrt(float(scaler["var"]) + float(scaler.get("eps", 1e-8))) if scaler else 1.0
    env = OptionsWrapper(ArmReachEnv(config.stage, config.env), options_for(config, training=True))
    level = config.curriculum.levels[-1]
    scenes = generate_suite(config.stage, level, n, seed=2024)
    returns, values, plain, steps = [], [], [], []
    for k, scene in enumerate(scenes):
        agent.generator.manual_seed(k)   # the policy samples: seeded, so the estimate is the same every run
        obs, _ = env.reset(seed=scene.seed, options={"scenario": scene})
        values.append(float(np.asarray(agent.value(agent.obs_rms.normalize(obs[None]))).reshape(-1)[0]) * scale)
        g, t, total, done = 0.0, 0, 0.0, False
        while not done:
            decision, _, _ = agent.act(agent.obs_rms.normalize(obs[None]))
            obs, reward, terminated, truncated, info = env.step(decision[0])
            g += gamma ** t * reward
            t += info["duration"]
            total += info["undiscounted_reward"]
            done = terminated or truncated
        returns.append(g)
        plain.append(total)
        steps.append(t)
    env.close()
    returns, values = np.array(returns), np.array(values)
    return {"config": config, "level": level, "n": n, "gamma": gamma, "scale": scale, "returns": returns,
            "values": values, "plain": np.array(plain), "steps": np.array(steps),
            "mean": float(returns.mean()), "se": float(returns.std(ddof=1) / math.sqrt(n)) if n > 1 else float("nan"),
            "value_mean": float(values.mean())}


cli = parser("Tutorial 06: PPO by hand -- eq. (1), eqs. (2)-(5), the options network, the diagnostics.")
cli.add_argument("--gamma", type=float, default=0.9, help="discount of Steps 1-3 (default 0.9)")
cli.add_argument("--lam", type=float, default=0.8, help="GAE lambda of Steps 1 and 3 (default 0.8)")
cli.add_argument("--clip", type=float, default=0.2, help="clip epsilon of Step 2 (default 0.2)")
cli.add_argument("--checkpoint", default=str(SHIPPED), help="the options agent of Step 5 (default: the shipped 2D hybrid)")
cli.add_argument("--curve", default=str(shipped_curve("2d")),
                 help="a full run's progress.csv for Step 6's verdict (default: the shipped 2D run's)")
args = arguments(cli)
out = args.out
see = WhatYouShouldSee()

# %% [markdown]
# ## Step 1. GAE, eqs. (3)-(4), on a toy rollout

# %%
g = step1_gae(args.gamma, args.lam)

# %% [markdown]
# ## Step 2. The clipped surrogate objective, eq. (2), on six samples

# %%
c = step2_clip(args.clip)

# %% [markdown]
# ## Step 3. SMDP GAE: the same recursion over macro-actions, every discount raised to the duration tau

# %%
s = step3_smdp(args.gamma, args.lam)

# %% [markdown]
# ## Step 4. The options network (section V, "Neural Network Architecture")
# With the toolkit's default option set: Move to Waypoint, Avoid Obstacle, Move to Configuration.

# %%
scene = generate_suite("2d", 1, 1, seed=3)[0]
env = ArmReachEnv("2d")
obs, _ = env.reset(seed=scene.seed, options={"scenario": scene})
env.close()
n = step4_network(obs, OptionsConfig())
show(draw_network(n["counts"], n["obs_dim"], n["num_options"], n["d_max"], out / "06_options_network.png"), "diagram")

# %% [markdown]
# ## Step 5. Eq. (1): the objective, and what PPO estimates of it
# J(pi) = E[sum_t gamma^t r_t] over the episodes the policy produces. Nothing in training
# computes J exactly. The rollouts give a Monte-Carlo sample of it (one discounted return per
# episode); the critic V(s) is trained to predict the same expectation from a state, and the
# advantages (Step 1) say which decisions did better than V predicted. Here: the shipped
# hybrid's stochastic policy on seeded scenes of its last curriculum level, run as it trained.

# %%
m = eq1_monte_carlo(args.checkpoint, 8 if args.quick else 40)
print(f"{args.checkpoint}: {m['config'].algo}, level {m['level']} scenes, gamma {m['gamma']}, {m['n']} seeded episodes")
for k in range(min(m["n"], 8)):
    print(f"  episode {k}: {m['steps'][k]:>3} steps, sum gamma^t r_t = {m['returns'][k]:+9.2f} (plain sum "
          f"{m['plain'][k]:+9.2f}); critic V(s_0) = {m['values'][k]:+9.2f}")
print(f"Monte-Carlo estimate of J: {m['mean']:+.1f} +- {m['se']:.1f} (standard error over {m['n']} episodes)")
print(f"the critic's mean V(s_0): {m['value_mean']:+.1f} (its output times the reward scale "
      f"{m['scale']:.1f}: the critic learned returns of normalised rewards)")

# %% [markdown]
# ## Step 6. PPO's diagnostics
# approx KL: mean((r - 1) - log r) over the update's minibatches (Step 2's k3), how far the
# policy moved from the one that collected the rollout. Clip fraction: the share of samples
# with |r - 1| > eps, how often the trust region was reached. Explained variance:
# 1 - Var[R - V] / Var[R] over the rollout; 1 = the critic predicts the value targets, 0 = no
# better than their mean, < 0 = worse. First a tiny real run, to see where the numbers come
# from; then the verdict on a full run.

# %%
for band in PPO_HEALTHY:
    print(f"healthy {band.column:<19} {band.low:g} .. {band.high:g};  below: {band.below}")
    if band.column != "explained_variance":
        print(f"{'':<27}above: {band.above}")
run = short_run(out, args.quick)
progress = read_progress(run)
n_updates = len(progress["timesteps"])
print(f"the tiny run: flat PPO, the quick preset, {n_updates} updates of 512 x 2 steps "
      f"({int(progress['timesteps'][-1]):,} steps): too few to learn; it shows the columns")
print("  update  timesteps  approx_kl  clip_fraction  explained_variance")
for i, t in enumerate(progress["timesteps"]):
    print(f"  {i + 1:>6}  {int(t):>9,}  {progress['approx_kl'][i]:>9.4f}  {progress['clip_fraction'][i]:>13.3f}"
          f"  {progress['explained_variance'][i]:>18.2f}")
agent = make_policy_controller(run, "ppo")
open_scene = generate_suite("2d", 0, 1, seed=2)[0]
run_env = ArmReachEnv("2d", TrainConfig.from_dict(read_checkpoint(run)["config"]).env)  # the run's own settings
episode, trajectory = run_episode(run_env, agent, open_scene, record=True)
run_env.close()
print(f"its deterministic policy on {open_scene.name}: {outcome_of(episode)} after {episode['steps']} steps")
show(save_replay(trajectory, out / "06_short_run_agent.gif",
                 title=f"flat PPO after {int(progress['timesteps'][-1]):,} steps on {open_scene.name}"), "replay")
full = read_curve(args.curve)
print(f"the full run: {describe_curve(full, '2d')}")
verdict = verdict_line(full)
print(f"  {verdict}")
show(plot_diagnostics(full, out / "06_ppo_diagnostics.png",
                      f"PPO diagnostics of a full run, one point per update ({len(full['timesteps'])} updates)"),
     "picture")

# %% [markdown]
# ## What you should see

# %%
see.check(f"Step 1: the hand recursion equals arl.shared.rl.ppo.gae (largest difference "
          f"{np.abs(g['hand'] - g['adv']).max():.1e}), and eq. (3)'s sum form gives A_0 = {g['sum_form']:+.4f}",
          np.allclose(g["hand"], g["adv"], atol=1e-12) and abs(g["sum_form"] - g["adv"][0]) < 1e-12,
          "the episode end (done_2 = 1) cuts both the bootstrap and the trace: A_2 = delta_2")
see.check(f"Step 2: -mean(min) = {c['hand_loss']:+.4f} equals clipped_surrogate_loss {c['loss']:+.4f}; the "
          f"{c['n_clipped']} clipped samples have gradient exactly 0, the others -r A / n",
          abs(c["hand_loss"] - c["loss"]) < 1e-12 and np.allclose(c["grads"], c["expected_grads"], atol=1e-12))
see.check(f"Step 2: approx KL {c['k3']:.4f} and clip fraction {c['frac']:.3f} by hand equal ppo_losses' "
          f"{c['stats']['approx_kl']:.4f} and {c['stats']['clip_fraction']:.3f}",
          abs(c["k3"] - c["stats"]["approx_kl"]) < 1e-6 and abs(c["frac"] - c["stats"]["clip_fraction"]) < 1e-6)
see.check(f"Step 3: the hand SMDP recursion equals smdp_gae (largest difference "
          f"{np.abs(s['hand'] - s['adv']).max():.1e}); with every tau = 1 smdp_gae is gae",
          np.allclose(s["hand"], s["adv"], atol=1e-12) and np.allclose(s["ones"], s["flat"], atol=1e-12))
see.number(f"Step 3: ignoring tau changes the advantages by up to {np.abs(s['flat'] - s['adv']).max():.3f} "
           f"(A_2: {s['adv'][2]:+.3f} with gamma^8, {s['flat'][2]:+.3f} without)",
           "why SMDP GAE needs the durations in the rollout buffer (RolloutBuffer.durations)")
see.check(f"Step 4: with {n['num_options']} options the network has {n['total']:,} parameters, each part equal to its "
          f"formula (backbone {n['counts']['backbone']:,}, duration head {n['counts']['duration head']:,}, selector "
          f"{n['counts']['option selector']:,}); flat PPO's trains {n['flat']:,} ({n['flat_stored']:,} stored)",
          n["counts"] == n["by_formula"] and n["total"] == sum(n["counts"].values())
          and n["num_options"] == OptionsConfig().num_options)
see.check(f"Step 4: eq. (5) by hand = factorised_log_prob = act() = evaluate() = {n['logps'][0]:+.4f}",
          max(n["logps"]) - min(n["logps"]) < 1e-5)
hand_g = discounted_return([1.0, 0.0, 2.0], 0.9)
see.check(f"Step 5: sum_t gamma^t r_t by hand on r = (1, 0, 2), gamma 0.9: 1 + 0 + 0.81 x 2 = {hand_g:.2f}; the "
          f"Monte-Carlo estimate of eq. (1) over {m['n']} episodes is {m['mean']:+.1f} +- {m['se']:.1f}",
          abs(hand_g - 2.62) < 1e-12 and np.isfinite(m["mean"]))
gap = m["value_mean"] - m["mean"]
see.number(f"Step 5: the critic's mean V(s_0) {m['value_mean']:+.1f} against the Monte-Carlo {m['mean']:+.1f}: a gap of "
           f"{gap:+.1f}, {abs(gap) / m['se']:.1f} standard errors" if m["se"] > 0 else "Step 5: one episode, no spread",
           "the critic is a learned estimate of the same expectation: trained on the same level's scenes, it should "
           "sit within a few standard errors; a critic far off is what a low explained variance says")
see.number(f"Step 6, the tiny run: {n_updates} updates of 1,024 steps; it cannot learn, it shows where the columns "
           "come from")
see.number(verdict, f"{describe_curve(full, '2d')}; the verdict is the median of the last half of the updates")
see.exercise("GAE's lambda: --lam 0 (one-step TD) and --lam 1 (Monte Carlo until the episode end).",
             "with lambda 0 every A_t equals delta_t; with lambda 1, A_0 = r_0 + gamma r_1 + gamma^2 r_2 - V(s_0) "
             "(work it out on paper: 1 + 0 + 0.81 x 2 - 0.5).",
             "python tutorials/06_ppo_by_hand.py --lam 0 --quick",
             "the A column of Step 1 against your numbers.")
see.exercise("PPO's learning rate, ten times the quick preset's.",
             "approx KL and clip fraction rise above their healthy ranges; training return gets noisier.",
             f"arl train --algo ppo --timesteps 20000 --set ppo.learning_rate=0.01 --out {out / 'ex06_lr'}",
             f"arl plot {out / 'ex06_lr'} --column approx_kl --out {out / 'ex06_kl.png'} against the same for a run "
             "without --set (and the clip_fraction column).")
see.exercise("the clip epsilon: --clip 0.05, then in training ppo.clip_coef=0.05.",
             "more of Step 2's samples are clipped (their gradient becomes 0); in training the clip fraction "
             "rises while the approx KL falls.",
             f"arl train --algo ppo --timesteps 20000 --set ppo.clip_coef=0.05 --out {out / 'ex06_clip'}",
             "python tutorials/06_ppo_by_hand.py --clip 0.05 --quick for Step 2, then the clip_fraction column of "
             f"{out / 'ex06_clip' / 'progress.csv'}.")
see.show()
