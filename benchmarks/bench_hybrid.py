"""Training throughput of PPO+SMDP+MPC against PPO+SMDP, interleaved in one run.

    arl bench hybrid --stage 2d [--steps 8000] [--repeats 2] [--preset quick|standard]

Both train from scratch with the ``quick`` preset (or ``--preset``; no evaluation, no
checkpoints but the last) for the same requested number of env steps; the two
are alternated so the machine's noise hits both alike. The figure is env steps
*trained* (the run's progress.csv, last ``timesteps``) per second of the whole
training loop (rollout with the MPC in it, plus PPO updates), so a loop that
overshoots or stops short of the request is not credited for steps it did not
train. The 2D hybrid (``quick`` and ``standard``) trains its high level on the options' P-control
(``hybrid.train_low_level = "option"``), so its training runs no MPC and the ratio is about 1; the 3D
``quick`` hybrid keeps the MPC in the loop and follows its plans between solves
(``hybrid.train_free_replan_every``).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from dataclasses import replace

from arl.bench import at_least_one, write_json
from arl.shared.runs.config import make_preset
from arl.shared.runs.registry import PRESET_NAMES
from arl.shared.runs.training import train
from arl.shared.viz.curves import read_progress


def _config(preset: str, algo: str, stage: str, **fields):
    """The preset's run with no evaluation and no checkpoint but the last, ``fields`` overridden."""
    return replace(make_preset(preset, algo, stage), eval_episodes=0, checkpoint_every=10**12, **fields)


def run(stage: str = "2d", steps: int = 8000, repeats: int = 2, preset: str = "quick") -> dict:
    rates: dict[str, list[float]] = {"ppo-smdp": [], "ppo-smdp-mpc": []}
    trained: dict[str, list[int]] = {algo: [] for algo in rates}
    for algo in rates:  # warm-up, untimed: one-time imports (torch's optimiser pulls in torch._dynamo, ~1.4 s;
        # cvxpy for the MPC) would otherwise be charged to whichever run comes first
        with tempfile.TemporaryDirectory() as tmp:
            train(_config(preset, algo, stage, total_timesteps=64, n_steps=16), f"{tmp}/run", progress=False)
    for r in range(repeats):
        for algo in rates:
            cfg = _config(preset, algo, stage, total_timesteps=steps, seed=r)
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                train(cfg, f"{tmp}/run", progress=False)
                elapsed = time.perf_counter() - t0
                n = int(read_progress(f"{tmp}/run")["timesteps"][-1])  # counted, not requested
            trained[algo].append(n)
            rates[algo].append(n / elapsed)
    out = {"stage": stage, "steps": steps, "repeats": repeats, "preset": preset}
    for algo, rs in rates.items():
        out[f"{algo}_steps_trained"] = trained[algo]
        out[f"{algo}_steps_per_s"] = statistics.median(rs)
    out["ratio_hybrid_over_smdp"] = out["ppo-smdp-mpc_steps_per_s"] / out["ppo-smdp_steps_per_s"]
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stage", default="2d")
    parser.add_argument("--steps", type=at_least_one, default=8000)
    parser.add_argument("--repeats", type=at_least_one, default=2)
    parser.add_argument("--preset", default="quick", choices=PRESET_NAMES)
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    out = run(args.stage, args.steps, args.repeats, args.preset)
    print(f"stage {out['stage']}, preset {out['preset']}, {out['steps']} steps requested x {out['repeats']} (median):")
    print(f"  ppo-smdp      {out['ppo-smdp_steps_per_s']:8.0f} env steps/s  "
          f"(trained {', '.join(map(str, out['ppo-smdp_steps_trained']))} steps)")
    print(f"  ppo-smdp-mpc  {out['ppo-smdp-mpc_steps_per_s']:8.0f} env steps/s  "
          f"(trained {', '.join(map(str, out['ppo-smdp-mpc_steps_trained']))} steps; "
          f"{out['ratio_hybrid_over_smdp']:.2f}x of ppo-smdp)")
    if args.json:
        write_json(args.json, "hybrid", out, argv)
    return out


if __name__ == "__main__":
    main()
