"""What the stall recovery adds to a trained high level: its checkpoint with and without it, on tuning suites.

    arl bench recovery --checkpoint checkpoints/standard_3d_ppo-smdp-mpc_s0.pt \
        --suite suites/tune_walls_3d.json --suite suites/tune_wide_3d.json [--windows 15 25 40]

Each suite runs the checkpoint's high level (its own config, the MPC executing it for ppo-smdp-mpc) once
without the recovery and once per window with it (``OptionsConfig.recovery``: the sides given, or the
checkpoint's own, else every detour the stage has, tried in turn where the end effector has not come
``progress`` closer to the goal over the window and no obstacle moves; ``--while-moving`` adds each window
with detours started among moving obstacles too; ``--reconfigure`` adds each window with a stall at a joint
limit met first by Move to Configuration, ``RecoveryConfig.reconfigure``; with ``--no-detours`` as well,
Move to Configuration alone; ``--clear-configuration`` sets ``RecoveryConfig.clear_configuration`` in every
row but ``off``: a stall among static obstacles met first by Move to Configuration to a goal configuration
clear of them), on the unperturbed env. Each row:
success and collisions per scene kind, and the detours, reconfigurations and clear configurations the
recovery started. Run it on
tuning suites, never on a held-out one.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from arl.bench import outcome_counts, write_json
from arl.shared.control.options import DETOUR_SIDES, PLANAR_SIDES, RecoveryConfig
from arl.shared.runs.agents import controller_for_agent, load_agent
from arl.shared.runs.evaluation import evaluate
from arl.shared.task.env import EnvConfig
from arl.shared.task.scenario import load_suite_for_stage
from arl.shared.world.stages import get_stage


def variants(config, sides: list[str] | None, windows: list[int], while_moving: bool = False,
             reconfigure: bool = False, detours: bool = True, clear: bool = False) -> dict[str, RecoveryConfig]:
    """``off`` and one recovery per window (detours only), named by it; with ``while_moving`` each window
    also with ``RecoveryConfig.while_moving`` set (``"window N, moving too"``), with ``reconfigure`` also
    with ``RecoveryConfig.reconfigure`` set (``"window N, reconfigure"``). Without ``detours`` no row tries
    a detour, and only the reconfiguring rows are run beside ``off``. ``clear`` sets
    ``RecoveryConfig.clear_configuration`` in every row but ``off``."""
    own = config.options.recovery
    sides = tuple(sides or own.sides or (PLANAR_SIDES if get_stage(config.stage).dim == 2 else DETOUR_SIDES))
    sides = sides if detours else ()
    rows = {"off": RecoveryConfig()}
    kinds = [("", False, False)] * detours + [(", moving too", True, False)] * (while_moving and detours) \
        + [(", reconfigure", False, True)] * reconfigure          # (name suffix, while_moving, reconfigure)
    for w in windows:
        for suffix, moving, reconfiguring in kinds:
            rows[f"window {w}{suffix}"] = replace(own, sides=sides, window=w, while_moving=moving,
                                                  reconfigure=reconfiguring, clear_configuration=clear)
    return rows


def run(checkpoint: str, suites: list[str], sides: list[str] | None = None,
        windows: list[int] | None = None, while_moving: bool = False, reconfigure: bool = False,
        detours: bool = True, clear: bool = False) -> dict:
    agent, config = load_agent(checkpoint)
    rows = variants(config, sides, windows or [config.options.recovery.window], while_moving, reconfigure,
                    detours, clear)
    out = {"checkpoint": checkpoint, "stage": config.stage, "suites": {}}
    for path in suites:
        scenarios = load_suite_for_stage(path, config.stage)
        table = out["suites"][path] = {}
        for name, recovery in rows.items():
            controller = controller_for_agent(agent, replace(config, options=replace(config.options,
                                                                                    recovery=recovery)))
            result = evaluate(controller, scenarios, EnvConfig(), config.stage)
            counts = outcome_counts(result["episodes"])
            table[name] = {"sides": list(recovery.sides), "window": recovery.window,
                           "while_moving": recovery.while_moving, "reconfigure": recovery.reconfigure,
                           "clear_configuration": recovery.clear_configuration,
                           "success": counts["success"], "collision": counts["collision"], "n": counts["n"],
                           "detours": result["summary"].get("recovery_detours", 0),
                           "reconfigurations": result["summary"].get("recovery_reconfigurations", 0),
                           "clear_configurations": result["summary"].get("recovery_clear_configurations", 0),
                           "by_kind": counts["by_kind"]}
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True, help="checkpoint file or run directory of an options agent")
    parser.add_argument("--suite", action="append", required=True, help="suite file (repeat for several)")
    parser.add_argument("--sides", nargs="+", choices=DETOUR_SIDES, help="the detours, in order (default: "
                        "the checkpoint's own, else every detour the stage has)")
    parser.add_argument("--windows", nargs="+", type=int, help="stall windows in steps (default: the checkpoint's)")
    parser.add_argument("--while-moving", action="store_true",
                        help="also run each window with detours started while obstacles move")
    parser.add_argument("--reconfigure", action="store_true",
                        help="also run each window with a stall at a joint limit met first by Move to Configuration")
    parser.add_argument("--no-detours", action="store_true",
                        help="no detours in any row: with --reconfigure, Move to Configuration alone")
    parser.add_argument("--clear-configuration", action="store_true",
                        help="every row but off meets a stall among static obstacles first by Move to "
                             "Configuration to a goal configuration clear of them")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    if args.no_detours and not args.reconfigure:
        parser.error("--no-detours needs --reconfigure (without either there is no recovery to measure)")
    out = run(args.checkpoint, args.suite, args.sides, args.windows, args.while_moving, args.reconfigure,
              not args.no_detours, args.clear_configuration)
    for path, table in out["suites"].items():
        print(f"{path}: successes / scenes (collisions), per kind; detours, reconfigurations and clear "
              "configurations started")
        for name, row in table.items():
            kinds = " ".join(f"{k} {s}/{n}" for k, (s, n) in row["by_kind"].items())
            print(f"  {name:22s} {row['success']:>3d}/{row['n']} ({row['collision']})  {kinds}  "
                  f"detours {row['detours']}  reconfigurations {row['reconfigurations']}  "
                  f"clear {row['clear_configurations']}")
    if args.json:
        write_json(args.json, "recovery", out, argv)
    return out


if __name__ == "__main__":
    main()
