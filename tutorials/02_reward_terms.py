"""Tutorial 02: the reward terms of eq. (8) along an episode, and a weakness of the paper's weights.

Run:  python tutorials/02_reward_terms.py [--quick] [--out outputs/tutorials]

    r = r_dist + r_prog + r_goal + r_time + r_coll + r_move + r_expl        (8)

1. One greedy episode: every term per step, plotted (info carries each term).
2. A measurement: three behaviours an untrained agent can stumble on --
   *crash* (drive into the nearest obstacle), *wander* (random commands for the
   whole episode) and *reach* (greedy to the goal) -- scored with the paper's
   weights and with the toolkit's. With the paper's weights and termination on
   collision, crashing beats wandering, so the first thing PPO can learn is to
   crash. The toolkit preset reverses that order.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from shared.runs.registry import make_controller  # noqa: E402
from shared.task.env import REWARD_TERMS, ArmReachEnv, EnvConfig  # noqa: E402
from shared.task.observation import unpack_observation  # noqa: E402
from shared.task.reward import PAPER, TOOLKIT  # noqa: E402
from shared.task.suites import generate_suite  # noqa: E402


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


def episode_return(env, controller, scenario):
    obs, info = env.reset(seed=scenario.seed, options={"scenario": scenario})
    controller.reset(env)
    total, done, info = 0.0, False, {}
    while not done:
        obs, r, te, tr, info = env.step(controller.act(obs, info))
        total += r
        done = te or tr
    return total, info


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer scenarios (under a minute)")
    parser.add_argument("--out", default="outputs/tutorials")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    print("Step 1. The terms of eq. (8) along one greedy episode (paper weights).")
    env = ArmReachEnv("2d", EnvConfig(reward=PAPER))
    scenario = generate_suite("2d", 0, 1, seed=1)[0]
    obs, info = env.reset(seed=0, options={"scenario": scenario})
    greedy = make_controller("greedy", 2)
    greedy.reset(env)
    rows, done = [], False
    while not done:
        obs, r, te, tr, info = env.step(greedy.act(obs, info))
        rows.append([info[k] for k in REWARD_TERMS])
        done = te or tr
    rows = np.array(rows)
    fig, axes = plt.subplots(len(REWARD_TERMS), 1, figsize=(6, 9), sharex=True)
    for ax, name, col in zip(axes, REWARD_TERMS, rows.T):
        ax.plot(col, color="tab:blue")
        ax.set_ylabel(name, rotation=0, ha="right", fontsize=8)
    axes[-1].set_xlabel("control step")
    fig.suptitle("eq. (8) terms along a greedy episode (paper weights)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "02_reward_terms.png", dpi=100)
    plt.close(fig)
    for name, col in zip(REWARD_TERMS, rows.T):
        print(f"  {name:<7} sum {col.sum():+9.2f}")
    print(f"  picture: {out / '02_reward_terms.png'}")

    print("\nStep 2. Crash, wander or reach: which scores best? (mean episode return)")
    n = 4 if args.quick else 12
    suite = generate_suite("2d", 1, n, seed=7)
    behaviours = {"crash": lambda: CrashController(), "wander": lambda: make_controller("random", 2),
                  "reach (greedy)": lambda: make_controller("greedy", 2)}
    table = {}
    for preset_name, weights in (("paper", PAPER), ("toolkit", TOOLKIT)):
        env = ArmReachEnv("2d", EnvConfig(reward=weights))
        for label, make in behaviours.items():
            returns = [episode_return(env, make(), s)[0] for s in suite]
            table[(preset_name, label)] = float(np.mean(returns))
    print(f"  {'behaviour':<16} {'paper weights':>14} {'toolkit weights':>16}")
    for label in behaviours:
        print(f"  {label:<16} {table[('paper', label)]:>14.1f} {table[('toolkit', label)]:>16.1f}")
    paper_crash_wins = table[("paper", "crash")] > table[("paper", "wander")]
    toolkit_crash_wins = table[("toolkit", "crash")] > table[("toolkit", "wander")]
    print(f"\n  With the paper's weights crashing {'BEATS' if paper_crash_wins else 'does not beat'} wandering;"
          f" with the toolkit's it {'still beats' if toolkit_crash_wins else 'does not'}.")
    print("  Why: r_dist = -10 d is paid every step, so 400 steps far from the goal cost thousands,")
    print("  while a crash costs -100 once and ends the episode. Use --preset paper to train with them anyway.")


if __name__ == "__main__":
    main()
