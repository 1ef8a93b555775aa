"""Training on both cores: ``--vector async`` (a subprocess per env copy) against ``serial``, interleaved.

    arl bench cores [--stage 2d 3d] [--algo ppo ppo-smdp ppo-smdp-mpc] [--steps 6000] [--repeats 2]
                    [--preset quick]

Each algorithm trains from its preset (two env copies, no evaluation, no
checkpoint but the last) once with the copies in this process (``serial``: one
core) and once with each copy in its own process stepping its own decisions
(``async``, :mod:`arl.shared.runs.copies`); the two alternate, so the
machine's noise hits both alike. The figure is env steps trained (progress.csv)
per second of the whole ``train`` call, and the ratio async / serial per
algorithm and stage. Bar: the hybrid >= 1.6x on 2 cores.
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

ALGOS = ("ppo", "ppo-smdp", "ppo-smdp-mpc")
MODES = ("serial", "async")


def _config(preset: str, algo: str, stage: str, vector: str, **fields):
    return replace(make_preset(preset, algo, stage), eval_episodes=0, checkpoint_every=10**12, vector=vector,
                   num_envs=2, **fields)


def _rate(config) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        train(config, f"{tmp}/run", progress=False)
        elapsed = time.perf_counter() - t0
        return int(read_progress(f"{tmp}/run")["timesteps"][-1]) / elapsed   # counted, not requested


def run(stages=("2d", "3d"), algos=ALGOS, steps: int = 6000, repeats: int = 2, preset: str = "quick") -> dict:
    out: dict = {"steps": steps, "repeats": repeats, "preset": preset, "rows": []}
    for stage in stages:
        for algo in algos:
            for vector in MODES:   # untimed warm-up: imports, the MPC's first canonicalisation
                _rate(_config(preset, algo, stage, vector, total_timesteps=64, n_steps=16))
            rates: dict[str, list[float]] = {vector: [] for vector in MODES}
            for r in range(repeats):
                for vector in MODES:
                    rates[vector].append(_rate(_config(preset, algo, stage, vector, total_timesteps=steps, seed=r)))
            row = {"stage": stage, "algo": algo, **{f"{v}_steps_per_s": statistics.median(rates[v]) for v in MODES}}
            row["ratio_async_over_serial"] = row["async_steps_per_s"] / row["serial_steps_per_s"]
            out["rows"].append(row)
            print(f"{stage} {algo:13s} serial {row['serial_steps_per_s']:7.0f}  async {row['async_steps_per_s']:7.0f} "
                  f"env steps/s  ({row['ratio_async_over_serial']:.2f}x)", flush=True)
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stage", nargs="+", default=["2d", "3d"])
    parser.add_argument("--algo", nargs="+", default=list(ALGOS), choices=ALGOS)
    parser.add_argument("--steps", type=at_least_one, default=6000)
    parser.add_argument("--repeats", type=at_least_one, default=2)
    parser.add_argument("--preset", default="quick", choices=PRESET_NAMES)
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    print(f"preset {args.preset}, 2 env copies, {args.steps} steps x {args.repeats} (median), serial vs async:")
    out = run(tuple(args.stage), tuple(args.algo), args.steps, args.repeats, args.preset)
    if args.json:
        write_json(args.json, "cores", out, argv)
    return out


if __name__ == "__main__":
    main()
