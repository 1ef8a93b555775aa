"""Tutorial 09: learning curves across both stages, and promoted against from-scratch (paper section VII).

Run:  python tutorials/09_curves_across_stages.py [--quick] [--out outputs/tutorials]

Does the 2D training help on the 3D arm? The paper promotes its core from 2D to
3D; whether the *weights* should come along is an empirical question, and this
tutorial measures it on one seed (``arl bench promote`` does it on several):
1. the runs: the 2D run and its promoted 3D run from tutorial 08 (made here,
   small, when they are not in --out) and a from-scratch 3D control run --
   ``arl promote --from-scratch``: the same config and seed, fresh weights;
2. one agent's curve across both stages: 2D training, then 3D training after
   the promotion point, on one timestep axis;
3. promoted against from-scratch on the 3D stage: training return and
   validation success, side by side (``shared.viz.curves``), and the final
   evaluation of both on the same seeded 3D suite.

--quick: 10k steps per run (under a minute); without it, the 3D quick preset's
100k steps per 3D run (~2-3 min each for ppo-smdp).
"""

from __future__ import annotations

import json
from argparse import ArgumentParser
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from shared.experiments.promotion import read_provenance, start_promoted_run  # noqa: E402
from shared.runs.agents import load_agent, make_policy_controller  # noqa: E402
from shared.runs.checkpoints import read_checkpoint  # noqa: E402
from shared.runs.config import TrainConfig, make_preset  # noqa: E402
from shared.runs.evaluation import evaluate, format_summary_table  # noqa: E402
from shared.runs.training import evaluate_agent, train  # noqa: E402
from shared.task.suites import default_suite  # noqa: E402
from shared.viz.curves import plot_learning_curves, read_progress, smooth  # noqa: E402


def finished(run: Path, steps: int) -> bool:
    latest = run / "checkpoints" / "latest.pt"
    return latest.exists() and read_checkpoint(latest)["timesteps"] >= steps


def train_to(run: Path, steps: int) -> None:
    """Train an existing run directory (step-0 checkpoint or partly trained) up to ``steps``."""
    if not finished(run, steps):
        config = TrainConfig.from_dict(read_checkpoint(run)["config"])
        train(replace(config, total_timesteps=max(steps, config.total_timesteps)), run, resume=True, progress=True)


def the_runs(out: Path, quick: bool) -> tuple[Path, Path, Path, str]:
    """(2D run, promoted 3D run, from-scratch 3D run, how they were found)."""
    promoted = out / "run_08_promoted"
    if (promoted / "promotion.json").exists() and finished(promoted, 1):
        run_2d = Path(read_provenance(promoted)["promoted_from"])
        steps_3d = read_checkpoint(promoted)["config"]["total_timesteps"]
        how = "tutorial 08's 2D and promoted runs"
    else:
        run_2d, promoted = out / "run_09_2d", out / "run_09_promoted"
        steps_3d = 10_000 if quick else make_preset("quick", "ppo-smdp", "3d").total_timesteps
        config = make_preset("quick", "ppo-smdp", "2d")
        if quick:
            config = replace(config, total_timesteps=10_000, eval_every=5_000)
        if not finished(run_2d, config.total_timesteps):
            train(config, run_2d, resume=(run_2d / "checkpoints" / "latest.pt").exists(), progress=True)
        if not (promoted / "checkpoints" / "latest.pt").exists():
            start_promoted_run(run_2d, promoted, timesteps=steps_3d)
        how = "runs made here (tutorial 08's are not in --out)"
    train_to(promoted, steps_3d)
    scratch = out / "run_09_scratch"
    if not (scratch / "checkpoints" / "latest.pt").exists():
        start_promoted_run(run_2d, scratch, timesteps=steps_3d, from_scratch=True)
    train_to(scratch, steps_3d)
    return run_2d, promoted, scratch, how


def plot_across_stages(run_2d: Path, run_3d: Path, path: Path) -> Path:
    """Training return and validation success of one agent through 2D, then 3D, on one axis."""
    p2, p3 = read_progress(run_2d), read_progress(run_3d)
    offset = p2["timesteps"][-1]
    # the lifted agent before any 3D training, on the 3D run's own validation suite
    lifted, config = load_agent(run_3d / "checkpoints" / "step_00000000.pt")
    at_promotion = evaluate_agent(lifted, config)["success_rate"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for ax, column, name in ((axes[0], "return_mean", "training return"),
                             (axes[1], "eval_success_rate", "validation success (deterministic)")):
        for data, shift, label, color in ((p2, 0.0, "2D planar arm", "C0"), (p3, offset, "3D KUKA (promoted)", "C1")):
            x, y = data["timesteps"] + shift, data[column]
            keep = ~np.isnan(y)
            if keep.sum() >= 6:
                ax.plot(x[keep], y[keep], color=color, alpha=0.3, lw=1)
                ax.plot(x[keep], smooth(y[keep]), color=color, lw=2, label=label)
            elif keep.any():  # too few points to smooth: draw them as they are
                ax.plot(x[keep], y[keep], color=color, lw=2, marker="o", label=label)
        if column == "eval_success_rate":
            ax.plot([offset], [at_promotion], "D", color="C1", ms=8, label="3D, lifted, before 3D training")
            ax.set_ylim(-0.03, 1.03)
        ax.axvline(offset, color="k", ls="--", lw=1)
        ax.annotate("promotion (weights lifted, z = 0)", (offset, 0.02), xycoords=("data", "axes fraction"),
                    xytext=(4, 0), textcoords="offset points", fontsize=8)
        ax.set_xlabel("timesteps (2D, then 3D)")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=9)
    fig.suptitle("one agent across both stages")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None):
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10k steps per run instead of the presets' budgets")
    parser.add_argument("--out", default="outputs/tutorials")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    print("Step 1. The runs.")
    run_2d, promoted, scratch, how = the_runs(out, args.quick)
    for name, run in (("2D", run_2d), ("3D promoted", promoted), ("3D from scratch", scratch)):
        state = read_checkpoint(run)
        print(f"  {name:<16} {run}  ({state['algo']}, {state['timesteps']:,} steps, seed {state['config']['seed']})")
    same = json.loads((scratch / "config.json").read_text()) == json.loads((promoted / "config.json").read_text())
    print(f"  ({how})")
    print(f"  Same config.json for both 3D runs: {same}. promotion.json says how each started: from_scratch ="
          f" {read_provenance(promoted)['from_scratch']} (promoted), {read_provenance(scratch)['from_scratch']} (control).")

    print("\nStep 2. One agent across both stages.")
    across = plot_across_stages(run_2d, promoted, out / "09_curves_across_stages.png")
    print(f"  {across}: the 2D curve, then the promoted 3D curve from the promotion point on; the diamond")
    print("  is the lifted agent on the 3D validation suite before any 3D training. A drop at the")
    print("  promotion is the cost of the new stage (new dynamics, goals off the plane, the whole 7-link arm")
    print("  to keep clear); how far it drops and how fast it recovers is what the lifted weights buy.")

    print("\nStep 3. Promoted against from-scratch on the 3D stage.")
    labels = ["promoted from 2D", "from scratch"]
    curves = [plot_learning_curves([promoted, scratch], out / f"09_promoted_vs_scratch_{column}.png",
                                   labels=labels, column=column, title=f"3D KUKA: {title}")
              for column, title in (("return_mean", "training return"),
                                    ("eval_success_rate", "validation success (deterministic)"))]
    config = TrainConfig.from_dict(read_checkpoint(promoted)["config"])
    suite = default_suite("3d", per_level=3 if args.quick else 10, seed=0, levels=tuple(config.curriculum.levels))
    env_config = replace(config.env, max_steps=None)
    finals = {}
    for label, run in zip(labels, (promoted, scratch)):
        results = evaluate(make_policy_controller(run), suite, env_config, "3d")
        finals[label] = results["summary"]
        print(format_summary_table(results, f"\n  {label} ({len(suite)} held-out 3D scenarios, seed 0)"))
    a, b = (finals[k]["success_rate"] for k in labels)
    n = len(suite)
    print(f"\n  final success: promoted {a:.2f}, from scratch {b:.2f} ({round(a * n)} vs {round(b * n)} of {n} episodes).")
    print("  A few episodes on one seed decide nothing: `arl bench promote` repeats this on several seeds")
    print("  and also reports the training return early and late in the run, where a head start shows first.")
    print("  Whatever it shows, the control run is what makes the claim testable: same config, same seed,")
    print("  only the starting weights differ.")
    print(f"\nPictures: {across}, {curves[0]}, {curves[1]}")


if __name__ == "__main__":
    main()
