"""What the MPC's slack penalty does to trained hybrids and to the MPC alone, on tuning suites.

    arl bench slack --checkpoint checkpoints/standard_2d_ppo-smdp-mpc_s0.pt \
        --suite suites/tune_2d.json --suite suites/tune_moving_2d.json [--penalties 1e3 1e5] [--mpc]

The obstacle constraints of the whole-arm MPC are soft: a plan may violate them by a slack that costs
``slack_penalty`` per metre (``ArmMPCConfig.slack_penalty``, an exact L1 penalty: above the constraint's
multiplier the plan keeps the constraint wherever it can). Each checkpoint's high level runs with its own
config but its MPC's penalty set to each value given; with ``--mpc`` the MPC alone (its default config, the
penalty set the same way) runs too. Unperturbed env, the suites' own scenes. Each row: successes and
collisions per scene kind, and the scenes it failed (``*``: by a collision). Run it on tuning suites, never on a held-out one.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from arl.bench import outcome_counts, write_json
from arl.shared.control.config import ArmMPCConfig
from arl.shared.control.hybrid import MPCBaselineController
from arl.shared.errors import ToolkitError
from arl.shared.runs.agents import controller_for_agent, load_agent
from arl.shared.runs.evaluation import evaluate
from arl.shared.task.env import EnvConfig
from arl.shared.task.scenario import load_suite_for_stage
from arl.shared.world.stages import get_stage


def row(controller, scenarios, stage: str) -> dict:
    """Successes, collisions and successes per scene kind of one controller on one suite."""
    episodes = evaluate(controller, scenarios, EnvConfig(), stage)["episodes"]
    return {**outcome_counts(episodes),
            "failed": [e["scenario"] + ("*" if e["collided"] else "") for e in episodes if not e["success"]]}


def run(checkpoints: list[str], suites: list[str], penalties: list[float], mpc: bool = False) -> dict:
    agents = {path: load_agent(path) for path in checkpoints}
    stages = {config.stage for _, config in agents.values()}
    if len(stages) != 1:
        raise ToolkitError(f"the checkpoints are of different stages ({', '.join(sorted(stages))}); give one stage")
    stage = stages.pop()
    out = {"stage": stage, "penalties": penalties, "suites": {}}
    for path in suites:
        scenarios = load_suite_for_stage(path, stage)
        table = out["suites"][path] = {}
        for checkpoint, (agent, config) in agents.items():
            for penalty in penalties:
                hybrid = replace(config.hybrid, mpc=replace(config.hybrid.mpc, slack_penalty=penalty))
                table[f"{checkpoint}, penalty {penalty:g}"] = row(
                    controller_for_agent(agent, replace(config, hybrid=hybrid)), scenarios, stage)
        if mpc:
            for penalty in penalties:
                controller = MPCBaselineController(get_stage(stage).dim, config=ArmMPCConfig(slack_penalty=penalty))
                table[f"MPC alone, penalty {penalty:g}"] = row(controller, scenarios, stage)
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", action="append", required=True,
                        help="checkpoint file or run directory of a ppo-smdp-mpc agent (repeat for several)")
    parser.add_argument("--suite", action="append", required=True, help="suite file (repeat for several)")
    parser.add_argument("--penalties", nargs="+", type=float, default=[1e3, 1e5],
                        help="slack penalties to run (default: 1e3 1e5)")
    parser.add_argument("--mpc", action="store_true", help="also run the MPC alone at each penalty")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    for penalty in args.penalties:
        if not 0 < penalty < float("inf"):
            parser.error(f"--penalties: each must be a number > 0, got {penalty:g}")
    out = run(args.checkpoint, args.suite, args.penalties, args.mpc)
    for path, table in out["suites"].items():
        print(f"{path}: successes / scenes (collisions), per kind")
        for name, r in table.items():
            kinds = " ".join(f"{k} {s}/{n}" for k, (s, n) in r["by_kind"].items())
            print(f"  {name}: {r['success']:>3d}/{r['n']} ({r['collision']})  {kinds}")
    if args.json:
        write_json(args.json, "slack", out, argv)
    return out


if __name__ == "__main__":
    main()
