"""The ``arl`` command line: evaluate, train, plot, bench, suite and demo.

Every user mistake (a bad suite file, a missing checkpoint, an unknown
controller) ends in one line ``arl: error: ...`` and exit status 2, never a
traceback. Only this module and the tutorials print.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from shared.errors import ToolkitError

EXIT_USAGE = 2


def _set_threads() -> None:
    # Small networks and simulators: one thread is faster on this class of machine (ANCHORS.md).
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


def _suite_from_args(args) -> list:
    from shared.scenario import load_suite
    from shared.suites import default_suite

    if args.suite:
        suite = load_suite(args.suite)
        stages = {s.stage for s in suite}
        if stages != {args.stage}:
            raise ToolkitError(f"{args.suite}: its scenarios are for stage {', '.join(sorted(stages))}, "
                               f"but --stage is {args.stage}")
        return suite
    per_level = max(1, -(-args.episodes // 4))
    return default_suite(args.stage, per_level=per_level, seed=args.seed)[: args.episodes]


def _progress_bar(total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="ep", leave=False, disable=None)


def cmd_evaluate(args) -> int:
    from shared.controllers import controller_names, make_controller
    from shared.env import EnvConfig
    from shared.evaluation import evaluate, format_summary_table, save_results

    suite = _suite_from_args(args)
    env_config = EnvConfig()
    if args.checkpoint:
        from shared.agents import make_policy_controller

        controller, env_config = make_policy_controller(args.checkpoint, expected_algo=args.controller)
    elif args.controller in ("ppo", "ppo-smdp", "ppo-smdp-mpc"):
        raise ToolkitError(f"--controller {args.controller} needs --checkpoint PATH (a run directory or .pt file)")
    else:
        if args.controller not in controller_names():
            raise ToolkitError(f"unknown controller {args.controller!r}; known: "
                               f"{', '.join(controller_names() + ['ppo', 'ppo-smdp'])}")
        controller = make_controller(args.controller, _dim(args.stage), seed=args.seed)
    with _progress_bar(len(suite), f"evaluate {args.controller}") as bar:
        results = evaluate(controller, suite, env_config, args.stage, record_dir=args.record,
                           progress=lambda i: bar.update(1))
    print(format_summary_table(results, f"{args.controller} on {len(suite)} scenarios (stage {args.stage})"))
    if args.out:
        print(f"results written to {save_results(results, args.out)}")
    if args.record:
        print(f"trajectory pictures in {args.record}/")
    return 0


def _dim(stage: str) -> int:
    from shared.stages import get_stage

    return get_stage(stage).dim


def cmd_suite(args) -> int:
    from shared.scenario import save_suite
    from shared.suites import default_suite, generate_suite

    if args.level is None:
        suite = default_suite(args.stage, per_level=args.n, seed=args.seed)
    else:
        suite = generate_suite(args.stage, args.level, args.n, seed=args.seed)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    save_suite(suite, args.out)
    print(f"wrote {len(suite)} scenarios to {args.out}")
    return 0


def cmd_bench(args, rest: list[str]) -> int:
    import importlib

    names = {"env": "benchmarks.bench_env", "mpc": "benchmarks.bench_mpc",
             "pendulum": "benchmarks.bench_pendulum", "throughput": "benchmarks.bench_throughput"}
    targets = list(names) if args.what == "all" else [args.what]
    for what in targets:
        if what not in names:
            raise ToolkitError(f"unknown benchmark {what!r}; known: {', '.join(names)}, all")
        try:
            module = importlib.import_module(names[what])
        except ModuleNotFoundError as err:
            raise ToolkitError(f"benchmark {what!r} needs {err.name!r}; run it from the repository root "
                               "(benchmarks/ lives there) or `make bench`") from None
        module.main(rest)
    return 0


def cmd_demo(args) -> int:
    """The main job on built-in defaults: baselines on the default 2D suite, with pictures."""
    from shared.controllers import make_controller
    from shared.evaluation import evaluate, format_summary_table, run_episode, save_results
    from shared.plotting import plot_trajectory
    from shared.suites import default_suite

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    suite = default_suite("2d", per_level=5, seed=0)
    summary = {}
    for name in ("hold", "random", "greedy"):
        controller = make_controller(name, 2, seed=0)
        results = evaluate(controller, suite, stage="2d")
        save_results(results, out / f"eval_{name}.json")
        summary[name] = results["summary"]
        print(format_summary_table(results, f"\n{name} on the default 2D suite ({len(suite)} scenarios)"))
    from shared.env import ArmReachEnv

    env = ArmReachEnv("2d")
    for scenario in (suite[5], suite[10]):
        _, trajectory = run_episode(env, make_controller("greedy", 2), scenario, record=True)
        plot_trajectory(trajectory, out / f"trajectory_greedy_{scenario.name}.png",
                        title=f"greedy on {scenario.name}")
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(f"\noutputs: {out}/ (eval_*.json, summary.json, trajectory_*.png)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="arl", description="ARL Toolkit: PPO + SMDP + MPC arm reaching.")
    sub = parser.add_subparsers(dest="command", required=True)

    ev = sub.add_parser("evaluate", help="evaluate a controller on a scenario suite")
    ev.add_argument("--stage", default="2d")
    ev.add_argument("--controller", default="greedy", help="hold, random, greedy, ppo, ppo-smdp, ...")
    ev.add_argument("--checkpoint", help="checkpoint file or run directory of a trained agent")
    ev.add_argument("--suite", help="JSON suite file (default: the built-in seeded suite)")
    ev.add_argument("--episodes", type=int, default=20, help="episodes of the built-in suite")
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--out", help="write results JSON here")
    ev.add_argument("--record", help="write one trajectory PNG per episode into this directory")
    ev.set_defaults(func=cmd_evaluate)

    su = sub.add_parser("suite", help="write a seeded scenario suite to JSON")
    su.add_argument("--stage", default="2d")
    su.add_argument("--level", type=int, help="difficulty 0-3 (default: all levels)")
    su.add_argument("-n", type=int, default=5, help="scenarios (per level without --level)")
    su.add_argument("--seed", type=int, default=0)
    su.add_argument("--out", required=True)
    su.set_defaults(func=cmd_suite)

    be = sub.add_parser("bench", help="benchmarks: env, mpc, pendulum, throughput, all")
    be.add_argument("what")
    be.set_defaults(func=cmd_bench, passthrough=True)

    de = sub.add_parser("demo", help="the main job on built-in defaults")
    de.add_argument("--out", default="outputs/demo")
    de.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    if rest and not getattr(args, "passthrough", False):
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    _set_threads()
    try:
        code = args.func(args, rest) if getattr(args, "passthrough", False) else args.func(args)
    except ToolkitError as err:
        print(f"arl: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("arl: interrupted", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
