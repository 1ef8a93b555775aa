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
# # Tutorial 11: learning curves across both stages, and promoted against from-scratch
#
# Paper section VII. `python tutorials/11_curves_across_stages.py [--quick] [--out DIR]`
#
# Does the 2D training help on the 3D arm? The paper promotes its core from 2D to
# 3D; whether the *weights* should come along is an empirical question, and this
# tutorial measures it on one seed (``arl bench promote`` does it on several):
#
# 1. the runs: the 2D run and its promoted 3D run from tutorial 10 (made here,
#    small, when they are not in --out) and a from-scratch 3D control run --
#    ``arl promote --from-scratch``: the same config and seed, fresh weights;
# 2. one agent's curve across both stages: 2D training, then 3D training after
#    the promotion point, on one timestep axis;
# 3. promoted against from-scratch on the 3D stage: training return and
#    validation success, side by side (each run's curriculum promotions marked),
#    and the final evaluation of both on the same seeded 3D suite, with a replay
#    of each on one scene.
#
# `--quick`: 3k 2D steps and 4k steps per 3D run, a few updates each (printed): the
# mechanism of the comparison, not its answer. Without it: the 3D quick preset's 100k steps
# per 3D run (a few minutes each for ppo-smdp).

# %%
import json
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from arl.shared.experiments.promotion import read_provenance, start_promoted_run  # noqa: E402
from arl.shared.runs.agents import load_agent, make_policy_controller  # noqa: E402
from arl.shared.runs.checkpoints import read_checkpoint  # noqa: E402
from arl.shared.runs.config import TrainConfig, make_preset  # noqa: E402
from arl.shared.runs.evaluation import evaluate, format_summary_table, outcome_of, run_episode  # noqa: E402
from arl.shared.runs.hooks import evaluate_agent  # noqa: E402
from arl.shared.runs.training import train  # noqa: E402
from arl.shared.task.env import ArmReachEnv  # noqa: E402
from arl.shared.task.suites import default_suite  # noqa: E402
from arl.shared.viz.curves import read_progress, smooth  # noqa: E402
from arl.shared.viz.replay import save_replay  # noqa: E402
from expected_output import WhatYouShouldSee, compare_counts, sample  # noqa: E402
from tutorial_setup import arguments, drop_unloadable_run, parser, show  # noqa: E402


def finished(run: Path, steps: int) -> bool:
    drop_unloadable_run(run)
    latest = run / "checkpoints" / "latest.pt"
    return latest.exists() and read_checkpoint(latest)["timesteps"] >= steps


def train_to(run: Path, steps: int) -> None:
    """Train an existing run directory (step-0 checkpoint or partly trained) up to ``steps``."""
    if not finished(run, steps):
        config = TrainConfig.from_dict(read_checkpoint(run)["config"])
        train(replace(config, total_timesteps=max(steps, config.total_timesteps)), run, resume=True, progress=False)


def the_runs(out: Path, quick: bool) -> tuple[Path, Path, Path, str]:
    """(2D run, promoted 3D run, from-scratch 3D run, how they were found)."""
    promoted = out / ("run_10_promoted_quick" if quick else "run_10_promoted")
    if (promoted / "promotion.json").exists() and finished(promoted, 1):
        run_2d = Path(read_provenance(promoted)["promoted_from"])
        steps_3d = read_checkpoint(promoted)["config"]["total_timesteps"]
        how = "tutorial 10's 2D and promoted runs"
    else:
        tag = "_quick" if quick else ""
        run_2d, promoted = out / f"run_11_2d{tag}", out / f"run_11_promoted{tag}"
        steps_3d = 4_000 if quick else make_preset("quick", "ppo-smdp", "3d").total_timesteps
        config = make_preset("quick", "ppo-smdp", "2d")
        if quick:  # a few updates of 64 decisions per copy: the mechanism of the comparison, not its answer
            config = replace(config, total_timesteps=3_000, n_steps=64, eval_every=1_000, eval_episodes=4)
        if not finished(run_2d, config.total_timesteps):
            train(config, run_2d, resume=(run_2d / "checkpoints" / "latest.pt").exists(), progress=False)
        drop_unloadable_run(promoted)
        if not (promoted / "checkpoints" / "latest.pt").exists():
            start_promoted_run(run_2d, promoted, timesteps=steps_3d)
        how = "runs made here (tutorial 10's are not in --out)"
    train_to(promoted, steps_3d)
    scratch = out / ("run_11_scratch_quick" if quick else "run_11_scratch")
    drop_unloadable_run(scratch)
    if not (scratch / "checkpoints" / "latest.pt").exists():
        start_promoted_run(run_2d, scratch, timesteps=steps_3d, from_scratch=True)
    train_to(scratch, steps_3d)
    return run_2d, promoted, scratch, how


def draw_curve(ax, x, y, color, label):
    keep = ~np.isnan(y)
    if keep.sum() >= 6:
        ax.plot(x[keep], y[keep], color=color, alpha=0.3, lw=1)
        ax.plot(x[keep], smooth(y[keep]), color=color, lw=2, label=label)
    elif keep.any():  # too few points to smooth: draw them as they are
        ax.plot(x[keep], y[keep], color=color, lw=2, marker="o", label=label)


def level_changes(progress: dict, first_level: int) -> list[tuple[float, int]]:
    """``(timestep, new level)`` where the curriculum moved up (a promotion in the first update included)."""
    levels = np.r_[first_level, progress["level"]]
    steps = np.r_[0.0, progress["timesteps"]]
    return [(float(steps[i]), int(levels[i])) for i in np.flatnonzero(np.diff(levels) > 0) + 1]


def mark_levels(ax, changes, color, row: int, shift: float = 0.0) -> None:
    """Dotted lines at the level changes, each run's labels on its own row (they do not overlap)."""
    for t, lvl in changes:
        ax.axvline(t + shift, color=color, ls=":", lw=1, alpha=0.8)
        ax.annotate(f"level {lvl}", (t + shift, 0.03 + 0.07 * row), xycoords=("data", "axes fraction"),
                    xytext=(3, 0), textcoords="offset points", fontsize=7, color=color)


def plot_across_stages(run_2d: Path, run_3d: Path, path: Path) -> dict:
    """Training return and validation success of one agent through 2D, then 3D, on one axis."""
    p2, p3 = read_progress(run_2d), read_progress(run_3d)
    offset = p2["timesteps"][-1]
    # the lifted agent before any 3D training, on the 3D run's own validation suite
    lifted, config = load_agent(run_3d / "checkpoints" / "step_00000000.pt")
    at_promotion = evaluate_agent(lifted, config)["success_rate"]
    first = config.curriculum.levels[0]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for ax, column, name in ((axes[0], "return_mean", "training return"),
                             (axes[1], "eval_success_rate", "validation success (deterministic)")):
        for row, (data, shift, label, color) in enumerate(((p2, 0.0, "2D planar arm", "C0"),
                                                           (p3, offset, "3D KUKA (promoted)", "C1"))):
            draw_curve(ax, data["timesteps"] + shift, data[column], color, label)
            mark_levels(ax, level_changes(data, first), color, row + 1, shift)
        if column == "eval_success_rate":
            ax.plot([offset], [at_promotion], "D", color="C1", ms=8, label="3D, lifted, before 3D training")
            ax.set_ylim(-0.03, 1.03)
        ax.axvline(offset, color="k", ls="--", lw=1)
        ax.annotate("promotion (weights lifted, z = 0)", (offset, 0.03), xycoords=("data", "axes fraction"),
                    xytext=(4, 0), textcoords="offset points", fontsize=8)
        ax.set_xlabel("timesteps (2D, then 3D)")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=9)
    fig.suptitle("one agent across both stages (dotted: each stage's curriculum promotions)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    r2 = p2["return_mean"][~np.isnan(p2["return_mean"])]
    r3 = p3["return_mean"][~np.isnan(p3["return_mean"])]
    e2 = p2["eval_success_rate"][~np.isnan(p2["eval_success_rate"])]
    return {"path": path, "at_promotion": float(at_promotion), "last_2d_return": float(r2[-1]),
            "first_3d_return": float(r3[0]), "last_2d_success": float(e2[-1]) if len(e2) else float("nan"),
            "last_2d_level": int(p2["level"][-1]), "first_3d_level": int(p3["level"][0]),
            "eval_episodes": int(config.eval_episodes)}


def plot_pair(runs, labels, column: str, title: str, path: Path) -> Path:
    """Two runs' curves of ``column`` on one axis, each run's level changes labelled on its own row."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for row, (run, label) in enumerate(zip(runs, labels)):
        data = read_progress(run)
        config = TrainConfig.from_dict(read_checkpoint(run)["config"])
        color = f"C{row}"
        draw_curve(ax, data["timesteps"], data[column], color, label)
        if config.curriculum.enabled:
            mark_levels(ax, level_changes(data, config.curriculum.levels[0]), color, row)
    if column.endswith("success_rate"):
        ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("timesteps")
    ax.set_ylabel(column.replace("_", " "))
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


cli = parser("Tutorial 11: learning curves across both stages, and promoted against from-scratch (section VII).")
args = arguments(cli)
out = args.out
see = WhatYouShouldSee()


# %% [markdown]
# ## Step 1. The runs.

# %%
run_2d, promoted, scratch, how = the_runs(out, args.quick)
for name, run in (("2D", run_2d), ("3D promoted", promoted), ("3D from scratch", scratch)):
    state = read_checkpoint(run)
    print(f"  {name:<16} {run}  ({state['algo']}, {state['timesteps']:,} steps, seed {state['config']['seed']})")
same = json.loads((scratch / "config.json").read_text()) == json.loads((promoted / "config.json").read_text())
print(f"  ({how})")
print(f"  Same config.json for both 3D runs: {same}. promotion.json says how each started: from_scratch ="
      f" {read_provenance(promoted)['from_scratch']} (promoted), {read_provenance(scratch)['from_scratch']} (control).")


# %% [markdown]
# ## Step 2. One agent across both stages.

# %%
a = plot_across_stages(run_2d, promoted, out / "11_curves_across_stages.png")
change = a["first_3d_return"] - a["last_2d_return"]
jump = "jumps up" if change > 0 else "drops"
print(f"  {a['path']}: the 2D curve, then the promoted 3D curve from the promotion point on; the diamond")
print("  is the lifted agent on the 3D validation suite before any 3D training.")
print(f"  At the promotion the training return {jump}: {a['last_2d_return']:.0f} in the last 2D update, "
      f"{a['first_3d_return']:.0f} in the first 3D one.")
if a["first_3d_level"] < a["last_2d_level"]:
    print(f"  The 2D run ended at curriculum level {a['last_2d_level']}; the 3D run's curriculum starts over at "
          f"level {a['first_3d_level']}, so its first episodes are easier scenes --")
    print("  a return measured on other scenes, not a skill gained or lost.")
else:
    print(f"  Both stages train at level {a['first_3d_level']} there, so the change is the new stage itself "
          "(new dynamics, goals off the plane, the whole 7-link arm to keep clear).")
print(f"  Validation success: {a['last_2d_success']:.2f} at the end of 2D (2D suite), {a['at_promotion']:.2f} "
      "for the lifted agent on the 3D validation suite: what the lifted weights carry over before any 3D step.")


p_promoted, p_scratch = read_progress(promoted), read_progress(scratch)
first_p, first_s = float(p_promoted["return_mean"][0]), float(p_scratch["return_mean"][0])
updates_3d = (len(p_promoted["timesteps"]), len(p_scratch["timesteps"]))
print(f"  First 3D update's training return: promoted {first_p:.0f}, from scratch {first_s:.0f} "
      f"({'the promoted run higher' if first_p > first_s else 'the from-scratch run higher or equal'}).")
if first_s >= first_p:
    print("  One update's return is the mean of the few episodes that ended in it, on the curriculum's first level,")
    print("  under a stochastic policy: a head start of the lifted weights, if any, is smaller than that noise.")
print(f"  3D updates: promoted {updates_3d[0]}, from scratch {updates_3d[1]}"
      + (": a few, the mechanism; the answer needs the full budgets (drop --quick)" if args.quick else "") + ".")

# %% [markdown]
# ## Step 3. Promoted against from-scratch on the 3D stage

# %%
labels = ["promoted from 2D", "from scratch"]
curves = [plot_pair([promoted, scratch], labels, column, f"3D KUKA: {title}",
                    out / f"11_promoted_vs_scratch_{column}.png")
          for column, title in (("return_mean", "training return"),
                                ("eval_success_rate", "validation success (deterministic)"))]
config = TrainConfig.from_dict(read_checkpoint(promoted)["config"])
suite = default_suite("3d", per_level=1 if args.quick else 10, seed=0, levels=tuple(config.curriculum.levels))
env_config = replace(config.env, max_steps=None)
finals = {}
env = ArmReachEnv("3d", env_config)
shown = next((s for s in suite if s.obstacles), suite[0])
for label, run in zip(labels, (promoted, scratch)):
    controller = make_policy_controller(run)
    results = evaluate(controller, suite, env_config, "3d", env=env)
    finals[label] = results
    print(format_summary_table(results, f"\n  {label} ({len(suite)} held-out 3D scenarios, seed 0)"))
    episode, trajectory = run_episode(env, controller, shown, record=True)
    tag = "promoted" if label.startswith("promoted") else "scratch"
    replay = save_replay(trajectory, out / f"11_{tag}_{shown.name}.gif",
                         title=f"{label} on {shown.name}: {outcome_of(episode)}")
    show(replay, f"replay on {shown.name} ({outcome_of(episode)})")
env.close()
n = len(suite)
k_p, k_s = (sum(e["success"] for e in finals[k]["episodes"]) for k in labels)
print(f"\n  final success: promoted {k_p}/{n}, from scratch {k_s}/{n}.")
print("  A few episodes on one seed decide nothing: `arl bench promote` repeats this on several seeds")
print("  and also reports the training return early and late in the run, where a head start shows first.")
print("  Whatever it shows, the control run is what makes the claim testable: same config, same seed,")
print("  only the starting weights differ.")
for picture in (a["path"], *curves):
    show(picture, "picture")

see.check("both 3D runs have the same config.json and seed; only promotion.json's from_scratch differs",
          same and read_provenance(scratch)["from_scratch"] and not read_provenance(promoted)["from_scratch"])
see.number(f"at the promotion the training return {jump} ({a['last_2d_return']:.0f} -> {a['first_3d_return']:.0f})",
           "the 3D curriculum starts over at its first level" if a["first_3d_level"] < a["last_2d_level"] else
           "same curriculum level on both sides: the cost (or gain) of the new stage itself")
see.number(f"the lifted agent before any 3D training: validation success {a['at_promotion']:.2f} over "
           f"{a['eval_episodes']} episodes (one episode = {100 / a['eval_episodes']:.3g} %)")
see.number(f"first 3D update's training return: promoted {first_p:.0f}, from scratch {first_s:.0f}; "
           f"{updates_3d[0]} and {updates_3d[1]} 3D updates",
           "the first update's return is the mean of a few episodes of a stochastic policy: noise, not a verdict"
           + ("; too few updates to learn" if min(updates_3d) < 10 else ""))
see.number(f"final, promoted: {sample(k_p, n)}")
see.number(f"final, from scratch: {sample(k_s, n)}")
words = compare_counts("promoted", k_p, "from scratch", k_s, n)
if "larger than the noise" in words:
    see.number(words + " on one seed: a head start worth repeating on more seeds")
else:
    see.noise(words + "; one seed, so nothing is decided (arl bench promote runs several)")
see.exercise("the 3D budget: 100k steps per 3D run (the 3D quick preset's) instead of this run's.",
             "the from-scratch run catches up; the promoted one's head start shows early in the curve, if at all.",
             f"arl promote {run_2d} --out {out / 'ex11_promoted'} --timesteps 100000",
             f"then the same with --from-scratch --out {out / 'ex11_scratch'}, and arl plot {out / 'ex11_promoted'} "
             f"{out / 'ex11_scratch'} --out {out / 'ex11.png'}")
see.exercise("several seeds: the promotion benchmark.",
             "the gap between promoted and from-scratch shrinks relative to its spread over seeds.",
             "arl bench promote",
             "its table of success and early/late training return per seed.")
see.show()
