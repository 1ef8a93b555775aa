"""What the MPC's slack penalty does to trained hybrids and to the MPC alone, on tuning suites.

    arl bench slack --checkpoint checkpoints/standard_2d_ppo-smdp-mpc_s0.pt \
        --suite suites/tune_2d.json --suite suites/tune_moving_2d.json [--penalties 1e3 1e5] [--mpc] \
        [--on-infeasible brake clarabel] [--level moderate --draws 3]

The obstacle constraints of the whole-arm MPC are soft: a plan may violate them by a slack that costs
``slack_penalty`` per metre (``ArmMPCConfig.slack_penalty``, an exact L1 penalty: above the constraint's
multiplier the plan keeps the constraint wherever it can). Each checkpoint's high level runs with its own
config but its MPC's penalty set to each value given; with ``--mpc`` the MPC alone (its default config, the
penalty set the same way) runs too. ``--on-infeasible`` runs every row once per setting of
``solver_options["on_infeasible"]`` of the MPC's config (the QPs OSQP calls primal infeasible: braked, or
handed to CLARABEL and its slack plan followed; default: the checkpoint's own, and the MPC alone's default). The suites' own scenes, on the
unperturbed env or at one perturbation ``--level`` (``EnvConfig.perturb``) pooled over ``--draws`` of its
noise and obstacle motion. Each row: successes and collisions per scene kind, the MPC's braking
fallbacks and the QPs CLARABEL solved instead (re-solves), and the scenes it failed (``*``: by a collision; with draws, ``@d`` names the
draw). Run it on tuning suites, never on a held-out one.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from arl.bench import at_least_one, outcome_counts, write_json
from arl.shared.control.config import ON_INFEASIBLE, ArmMPCConfig
from arl.shared.control.hybrid import MPCBaselineController
from arl.shared.errors import ToolkitError
from arl.shared.runs.agents import controller_for_agent, load_agent
from arl.shared.runs.evaluation import evaluate
from arl.shared.task.env import EnvConfig
from arl.shared.task.scenario import load_suite_for_stage
from arl.shared.world.perturbation import LEVEL_NAMES, PerturbConfig
from arl.shared.world.stages import get_stage


def row(controller, scenarios, stage: str, level: str = "none", draws: int = 1) -> dict:
    """Successes, collisions, successes per scene kind and the MPC's fallbacks and re-solves of one
    controller on one suite, pooled over ``draws`` of perturbation ``level``."""
    episodes, failed, fallbacks, resolves = [], [], 0, 0
    for draw in range(draws):
        env = EnvConfig(perturb=PerturbConfig(level=level, draw=draw))
        result = evaluate(controller, scenarios, env, stage)
        episodes += result["episodes"]
        failed += [e["scenario"] + ("*" if e["collided"] else "") + (f"@{draw}" if draws > 1 else "")
                   for e in result["episodes"] if not e["success"]]
        fallbacks += result["summary"].get("mpc_fallbacks") or 0
        resolves += result["summary"].get("mpc_resolves", 0)
    return {**outcome_counts(episodes), "fallbacks": fallbacks, "resolves": resolves, "failed": failed}


def with_on_infeasible(mpc_config, on_infeasible: str | None):
    """``mpc_config`` with ``solver_options["on_infeasible"]`` set (None: unchanged)."""
    if on_infeasible is None:
        return mpc_config
    return replace(mpc_config, solver_options={**mpc_config.solver_options, "on_infeasible": on_infeasible})


def run(checkpoints: list[str], suites: list[str], penalties: list[float], mpc: bool = False,
        on_infeasible: list[str] | None = None, level: str = "none", draws: int = 1) -> dict:
    agents = {path: load_agent(path) for path in checkpoints}
    stages = {config.stage for _, config in agents.values()}
    if len(stages) != 1:
        raise ToolkitError(f"the checkpoints are of different stages ({', '.join(sorted(stages))}); give one stage")
    stage = stages.pop()
    settings = list(on_infeasible or [None])
    out = {"stage": stage, "penalties": penalties, "on_infeasible": settings, "level": level, "draws": draws,
           "suites": {}}
    for path in suites:
        scenarios = load_suite_for_stage(path, stage)
        table = out["suites"][path] = {}
        for setting in settings:
            suffix = f", {setting}" if setting else ""
            for checkpoint, (agent, config) in agents.items():
                for penalty in penalties:
                    mpc_config = with_on_infeasible(replace(config.hybrid.mpc, slack_penalty=penalty), setting)
                    hybrid = replace(config.hybrid, mpc=mpc_config)
                    table[f"{checkpoint}, penalty {penalty:g}{suffix}"] = row(
                        controller_for_agent(agent, replace(config, hybrid=hybrid)), scenarios, stage, level, draws)
            if mpc:
                for penalty in penalties:
                    mpc_config = with_on_infeasible(ArmMPCConfig(slack_penalty=penalty), setting)
                    controller = MPCBaselineController(get_stage(stage).dim, config=mpc_config)
                    table[f"MPC alone, penalty {penalty:g}{suffix}"] = row(controller, scenarios, stage, level, draws)
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="arl bench slack", description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", action="append", required=True,
                        help="checkpoint file or run directory of a ppo-smdp-mpc agent (repeat for several)")
    parser.add_argument("--suite", action="append", required=True, help="suite file (repeat for several)")
    parser.add_argument("--penalties", nargs="+", type=float, default=[1e3, 1e5],
                        help="slack penalties to run (default: 1e3 1e5)")
    parser.add_argument("--mpc", action="store_true", help="also run the MPC alone at each penalty")
    parser.add_argument("--on-infeasible", nargs="+", choices=ON_INFEASIBLE,
                        help="run every row once per setting of the MPC's solver_options.on_infeasible "
                        "(default: as configured)")
    parser.add_argument("--level", default="none", choices=LEVEL_NAMES,
                        help="perturbation level of the env (default: none)")
    parser.add_argument("--draws", type=at_least_one, default=1,
                        help="draws of the level's noise and obstacle motion, pooled (default 1)")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    return parser


def main(argv=None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    for penalty in args.penalties:
        if not 0 < penalty < float("inf"):
            parser.error(f"--penalties: each must be a number > 0, got {penalty:g}")
    out = run(args.checkpoint, args.suite, args.penalties, args.mpc, args.on_infeasible, args.level, args.draws)
    for path, table in out["suites"].items():
        print(f"{path} at {args.level}: successes / episodes (collisions), per kind; MPC fallbacks, re-solves")
        for name, r in table.items():
            kinds = " ".join(f"{k} {s}/{n}" for k, (s, n) in r["by_kind"].items())
            print(f"  {name}: {r['success']:>3d}/{r['n']} ({r['collision']})  {kinds}  "
                  f"fallbacks {r['fallbacks']}  re-solves {r['resolves']}")
    if args.json:
        write_json(args.json, "slack", out, argv)
    return out


if __name__ == "__main__":
    main()
