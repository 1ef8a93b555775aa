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
# # Tutorial 02: the reward of eq. (8), term by term, and a weakness of the paper's weights
#
# `python tutorials/02_reward_terms.py [--quick] [--w-coll 100] [--out DIR]`
#
#     r = r_dist + r_prog + r_goal + r_time + r_coll + r_move + r_expl        (8)
#
# | term | formula | paper's weight | where it comes from |
# |---|---|---|---|
# | r_dist | -w_dist \|\|p_ee - p_goal\|\| | 10 | paper |
# | r_prog | w_prog (d_prev - d_curr) | 30 | paper |
# | r_goal | w_goal 1[d_curr < delta_goal] | 500 | paper |
# | r_time | -w_time per step | 0.1 | paper |
# | r_coll | -w_coll 1[collision] | 100 | paper |
# | r_move | -w_move \|\|a_t - a_{t-1}\|\|^2 | none given | the toolkit's definition (0.05) |
# | r_expl | w_expl / sqrt(N(cell)) | none given | the toolkit's definition (off: 0) |
#
# The paper names r_move and r_expl without defining them (`shared/task/reward.py`
# says what the toolkit made of them). This tutorial:
#
# 1. computes every term of one step by hand, from the step's numbers, against the env;
# 2. plots every term along a greedy episode;
# 3. measures behaviours an untrained agent can stumble on -- *crash* (drive into
#    the nearest obstacle), *wander* (random commands) -- beside two that reach for
#    the goal (*greedy* and the *MPC*), scored with the paper's weights and the
#    toolkit's. With the paper's weights and termination on collision, crashing beats
#    wandering, so the first thing PPO can learn is to crash.

# %%
from dataclasses import replace

import matplotlib

matplotlib.use("Agg")
import math  # noqa: E402

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from arl.shared.runs.evaluation import outcome_of, run_episode  # noqa: E402
from arl.shared.runs.registry import make_controller  # noqa: E402
from arl.shared.task.env import REWARD_TERMS, ArmReachEnv, EnvConfig  # noqa: E402
from arl.shared.task.observation import unpack_observation  # noqa: E402
from arl.shared.task.reward import PAPER, TOOLKIT  # noqa: E402
from arl.shared.task.suites import generate_suite  # noqa: E402
from arl.shared.viz.replay import save_replay  # noqa: E402
from expected_output import WhatYouShouldSee, mean_spread  # noqa: E402
from tutorial_setup import arguments, parser, show  # noqa: E402

cli = parser("Tutorial 02: the reward terms of eq. (8), and a weakness of the paper's weights.")
cli.add_argument("--w-coll", type=float, default=PAPER.w_coll,
                 help=f"collision penalty of the 'paper' column (the paper's: {PAPER.w_coll:g})")
args = arguments(cli)
out = args.out
see = WhatYouShouldSee()
paper = replace(PAPER, w_coll=args.w_coll)


class CrashController:
    """Drives straight at the nearest obstacle: the 'learn to crash' behaviour."""

    name = "crash"

    def reset(self, env):
        self.decisions = 0

    def act(self, obs, info):
        self.decisions += 1
        p = unpack_observation(obs, 2)
        present = p["obstacles"][p["mask"] > 0]
        target = present[np.argmin(np.linalg.norm(present - p["ee"], axis=1))]
        d = target - p["ee"]
        return d / max(np.linalg.norm(d), 1e-9)


BEHAVIOURS = {"crash": lambda: CrashController(), "wander (random)": lambda: make_controller("random", 2),
              "reach (greedy)": lambda: make_controller("greedy", 2), "reach (mpc)": lambda: make_controller("mpc", 2)}

# %% [markdown]
# ## Step 1. Eq. (8) by hand on one step
# Greedy reaches an open goal; we stop at the step that reaches it, so that r_goal
# pays, and recompute each term from that step's numbers: the distances before and
# after, the command and the one before it, the visit count of the end effector's
# grid cell. r_expl is switched on here (w_expl = 0.5) so that it shows; the other
# weights are the paper's, with the toolkit's w_move for r_move.

# %%
hand_weights = replace(paper, w_expl=0.5)
env = ArmReachEnv("2d", EnvConfig(reward=hand_weights))
scenario = generate_suite("2d", 0, 1, seed=1)[0]
greedy = make_controller("greedy", 2)
obs, info = env.reset(seed=scenario.seed, options={"scenario": scenario})
greedy.reset(env)
rows, done = [], False
while not done:
    d_prev, a_prev = env.goal_distance, env.prev_action.copy()
    counts_before = dict(env.visits.counts)
    action = np.clip(greedy.act(obs, info), -1.0, 1.0)
    obs, reward, terminated, truncated, info = env.step(action)
    done = terminated or truncated
    cell = tuple(math.floor(x / hand_weights.expl_cell) for x in env.world.ee_position)
    rows.append({"d_prev": d_prev, "d_curr": info["goal_distance"], "a": action.astype(float), "a_prev": a_prev,
                 "visits": counts_before.get(cell, 0) + 1, "collision": info["collision"], "reward": reward,
                 "info": {k: info[k] for k in REWARD_TERMS}})
last = rows[-1]
w = hand_weights
by_hand = {
    "r_dist": -w.w_dist * last["d_curr"],
    "r_prog": w.w_prog * (last["d_prev"] - last["d_curr"]),
    "r_goal": w.w_goal * float(last["d_curr"] < env.config.delta_goal),
    "r_time": -w.w_time,
    "r_coll": -w.w_coll if last["collision"] else 0.0,
    "r_move": -w.w_move * float(np.sum((last["a"] - last["a_prev"]) ** 2)),
    "r_expl": w.w_expl / math.sqrt(last["visits"]),
}
formulas = {
    "r_dist": f"-{w.w_dist:g} x {last['d_curr']:.4f}",
    "r_prog": f"{w.w_prog:g} x ({last['d_prev']:.4f} - {last['d_curr']:.4f})",
    "r_goal": f"{w.w_goal:g} x 1[{last['d_curr']:.4f} < {env.config.delta_goal:g}]",
    "r_time": f"-{w.w_time:g}",
    "r_coll": f"-{w.w_coll:g} x 1[collision = {bool(last['collision'])}]",
    "r_move": f"-{w.w_move:g} x ||{np.round(last['a'], 3)} - {np.round(last['a_prev'], 3)}||^2",
    "r_expl": f"{w.w_expl:g} / sqrt({last['visits']})",
}
print(f"step {len(rows)} of greedy on {scenario.name} ({outcome_of({'success': info['is_success'], 'collided': info['collision']})}):")
for term in REWARD_TERMS:
    print(f"  {term:<7} = {formulas[term]:<52} = {by_hand[term]:+9.4f}   env: {last['info'][term]:+9.4f}")
print(f"  sum     = {sum(by_hand.values()):+.4f}   the env's reward for the step: {last['reward']:+.4f}")
env.close()

# %% [markdown]
# ## Step 2. The terms along one greedy episode (paper weights)

# %%
env = ArmReachEnv("2d", EnvConfig(reward=paper))
terms = []
episode, trajectory = run_episode(env, make_controller("greedy", 2), scenario, record=True,
                                  step_hook=lambda info: terms.append([info[k] for k in REWARD_TERMS]))
terms = np.array(terms)
fig, axes = plt.subplots(len(REWARD_TERMS), 1, figsize=(6, 9), sharex=True)
for ax, name, col in zip(axes, REWARD_TERMS, terms.T):
    ax.plot(col, color="tab:blue")
    ax.set_ylabel(name, rotation=0, ha="right", fontsize=8)
axes[-1].set_xlabel("control step")
fig.suptitle(f"eq. (8) terms along a greedy episode on {scenario.name} (paper weights)", fontsize=10)
fig.tight_layout()
fig.savefig(out / "02_reward_terms.png", dpi=100)
plt.close(fig)
sums = dict(zip(REWARD_TERMS, terms.sum(axis=0)))
for name, total in sums.items():
    print(f"  {name:<7} sum {total:+9.2f}")
print(f"  total   {terms.sum():+9.2f} = the episode's return {episode['return']:+.2f} "
      f"({outcome_of(episode)} after {episode['steps']} steps)")
show(out / "02_reward_terms.png", "picture")
show(save_replay(trajectory, out / "02_greedy_episode.gif", title=f"greedy on {scenario.name}"), "replay")

# %% [markdown]
# ## Step 3. Crash, wander or reach: which scores best?
# Every term of eq. (8) is its weight times a quantity of the episode, and the weights
# do not change what the arm does: each behaviour runs once (paper weights) and its term
# sums are rescored with the toolkit's.

# %%
n = 4 if args.quick else 12
suite = generate_suite("2d", 1, n, seed=7)
print(f"{n} scenarios of level 1 ({suite[0].group}), mean episode return and outcomes")
if args.w_coll != PAPER.w_coll:
    print(f"(the 'paper' column uses w_coll = {args.w_coll:g} instead of the paper's {PAPER.w_coll:g})")
presets = {"paper": paper, "toolkit": TOOLKIT}
runs: dict[str, list[dict]] = {}
for label, make in BEHAVIOURS.items():
    runs[label] = []
    for s in suite:
        term_sums = dict.fromkeys(REWARD_TERMS, 0.0)

        def add(info, term_sums=term_sums):
            for k in REWARD_TERMS:
                term_sums[k] += info[k]
        record = run_episode(env, make(), s, step_hook=add)[0]
        runs[label].append({**record, "terms": term_sums})
env.close()


def rescored(e, weights):
    total = 0.0
    for term, value in e["terms"].items():
        w_run, w_new = getattr(paper, "w" + term[1:]), getattr(weights, "w" + term[1:])
        assert w_run != 0 or w_new == 0, f"cannot rescore {term}: it was weighted 0 in the run"
        total += value * (w_new / w_run if w_run else 0.0)
    return total


table = {(p, label): [rescored(e, w) for e in eps] for p, w in presets.items() for label, eps in runs.items()}
assert all(abs(r - e["return"]) < 1e-6 for label, eps in runs.items()
           for r, e in zip(table[("paper", label)], eps)), "rescoring with the run's own weights is the return"


def mean(preset, label):
    return float(np.mean(table[(preset, label)]))


def counts(label):  # outcomes do not depend on the weights: the same commands in the same scenes
    eps = runs[label]
    s, c = sum(e["success"] for e in eps), sum(e["collided"] for e in eps)
    return s, c, len(eps) - s - c


print(f"  {'behaviour':<16} {'paper weights':>14} {'toolkit weights':>16}   success collision timeout")
for label in BEHAVIOURS:
    s, c, t = counts(label)
    print(f"  {label:<16} {mean('paper', label):>14.1f} {mean('toolkit', label):>16.1f}   "
          f"{s:>7} {c:>9} {t:>7}   (of {n})")
crash_p, wander_p = mean("paper", "crash"), mean("paper", "wander (random)")
crash_t, wander_t = mean("toolkit", "crash"), mean("toolkit", "wander (random)")
paper_crash_wins, toolkit_crash_wins = crash_p > wander_p, crash_t > wander_t
which = "the paper's weights" if args.w_coll == PAPER.w_coll else f"the paper's weights with w_coll {args.w_coll:g}"
print(f"\nWith {which} crashing {'BEATS' if paper_crash_wins else 'does not beat'} wandering;"
      f" with the toolkit's it {'still beats' if toolkit_crash_wins else 'does not'}.")
print(f"Why: r_dist = -{paper.w_dist:g} d is paid every step, so {suite[0].max_steps} steps far from the goal "
      f"cost thousands, while a crash costs -{paper.w_coll:g} once and ends the episode.")
env = ArmReachEnv("2d", EnvConfig(reward=paper))
_, crash_trajectory = run_episode(env, CrashController(), suite[0], record=True)
env.close()
show(save_replay(crash_trajectory, out / "02_crash.gif", title=f"crash on {suite[0].name}"), "replay of a crash")

# %% [markdown]
# ## What you should see

# %%
wander_paper, crash_paper = table[("paper", "wander (random)")], table[("paper", "crash")]
hand_gap = max(abs(by_hand[k] - last["info"][k]) for k in REWARD_TERMS)
see.check(f"Step 1: every term by hand equals the env's for the goal step (largest difference {hand_gap:.1e}); "
          f"r_goal {by_hand['r_goal']:+.0f}, r_prog {by_hand['r_prog']:+.3f}, r_dist {by_hand['r_dist']:+.3f}, "
          f"r_move {by_hand['r_move']:+.5f}, r_expl {by_hand['r_expl']:+.3f}",
          hand_gap < 1e-9 and abs(sum(by_hand.values()) - last["reward"]) < 1e-9 and by_hand["r_goal"] > 0,
          "r_move and r_expl are the toolkit's definitions of two terms the paper only names")
see.check(f"Step 2's terms sum to the episode's return ({terms.sum():+.2f})",
          abs(terms.sum() - episode["return"]) < 1e-6, "eq. (8) is exactly the sum of its seven terms")
see.check(f"r_goal pays {sums['r_goal']:+.0f} once, at the step the end effector comes within "
          f"{env.config.delta_goal:g} m of the goal", sums["r_goal"] == paper.w_goal and episode["success"])
see.number(f"paper weights: crash {mean_spread(crash_paper)}",
           "a crash costs w_coll once plus a few steps of r_dist: every crash scores about the same")
see.number(f"paper weights: wander {mean_spread(wander_paper)}",
           f"wandering pays r_dist = -{paper.w_dist:g} x distance for all {suite[0].max_steps} steps: "
           "thousands, spread by how far from the goal the random walk drifts")
check = see.check if args.w_coll == PAPER.w_coll else (lambda text, holds, meaning="": see.number(text, meaning))
check(f"with the paper's weights crashing beats wandering ({crash_p:.1f} > {wander_p:.1f})", paper_crash_wins,
      "so a policy that has not yet found the goal gains by crashing sooner: the weakness this tutorial shows")
see.check(f"with the toolkit's weights (w_dist {TOOLKIT.w_dist:g}, w_coll {TOOLKIT.w_coll:g}) crashing is "
          f"worse than wandering ({crash_t:.1f} < {wander_t:.1f})", not toolkit_crash_wins)
s_g, c_g, t_g = counts("reach (greedy)")
s_m, c_m, t_m = counts("reach (mpc)")
greedy_words = ("every greedy episode ended in the obstacle: on this level the straight line scores like a crash"
                if c_g == n else f"greedy got past the obstacle {s_g} time(s): the obstacle is near, not always "
                "on, its straight line")
mpc_words = (f"the MPC goes round the obstacle and collects the goal bonus {s_m} time(s)"
             + (f"; its {t_m} timeout(s) are stalls behind the obstacle, a local minimum of eq. (7)'s short "
                "horizon with no plan around it" if t_m else "")
             + (f"; its {c_m} collision(s) are links it did not keep clear" if c_m else ""))
see.number(f"reach (greedy): {s_g} success, {c_g} collisions, {t_g} timeouts of {n}; reach (mpc): {s_m} success, "
           f"{c_m} collisions, {t_m} timeouts", f"{greedy_words}; {mpc_words}")
reached = [e["return"] for label in BEHAVIOURS for e in runs[label] if e["success"]]
if reached:
    see.check(f"every successful episode ({len(reached)}) outscores the mean crash and the mean wander under "
              f"the paper's weights (lowest success {min(reached):.1f})", min(reached) > max(crash_p, wander_p),
              "reaching is always best; the weights only decide which failure is less bad")
see.noise(f"{n} scenarios: one episode moves a count by 1 and a mean by ~1/{n} of its spread; the crash/wander "
          "gap is thousands against a spread of hundreds, so it is not noise")
see.exercise(f"the paper's collision penalty w_coll (now {args.w_coll:g}).",
             f"wandering costs about {-wander_p:.0f}; a crash costs about w_coll + {-(crash_p + paper.w_coll):.0f}, "
             "so crashing stops paying once w_coll exceeds their difference (careful: a wander that collides pays "
             "w_coll too). Work that number out first.",
             "python tutorials/02_reward_terms.py --w-coll 2000",
             "which of 'BEATS' / 'does not beat' Step 3 prints, and your break-even estimate.")
see.exercise("train with the paper's reward weights instead of the toolkit's.",
             "the collision rate during training rises: the agent learns to crash early.",
             "arl train --algo ppo --timesteps 20000 --set env.reward.w_dist=10 env.reward.w_coll=100 "
             f"--out {out / 'ex02_paper_weights'}",
             f"arl evaluate --controller ppo --checkpoint {out / 'ex02_paper_weights'} against the same run without "
             "--set (collision rate and average reward).")
see.exercise("turn on the exploration bonus r_expl (off by default).",
             "wandering now earns w_expl / sqrt(visits) per step: its return rises, a crash's barely changes.",
             f"arl train --algo ppo --timesteps 20000 --set env.reward.w_expl=0.5 --out {out / 'ex02_expl'}",
             f"the return_mean column of {out / 'ex02_expl' / 'progress.csv'} against a run without it.")
see.show()
