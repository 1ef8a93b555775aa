"""The ``arl`` commands: evaluate, suite, train, plot, compare, promote, bench, demo and robustness.

Each ``cmd_NAME(args)`` checks its options and destinations first
(:mod:`arl.shared.cli_checks`), then does the work through the library and
prints what it wrote; ``arl replay`` is :mod:`arl.shared.cli_replay`. The
parser and the error handling are :mod:`arl.shared.cli`.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

from arl.shared.cli_checks import (
    MAX_SCENARIOS,
    check_count,
    check_out_file,
    check_out_folder,
    check_seed,
    contact_checked,
    stage_dim,
)
from arl.shared.cli_replay import check_record_and_render, evaluation_source, replay_options
from arl.shared.errors import ToolkitError
from arl.shared.runs.registry import LEARNED


def _suite_from_args(args) -> list:
    from arl.shared.task.scenario import load_suite_for_stage
    from arl.shared.task.suites import default_suite

    if args.suite:
        return contact_checked(load_suite_for_stage(args.suite, args.stage), str(args.suite), args)
    per_level = max(1, -(-args.episodes // 4))
    return default_suite(args.stage, per_level=per_level, seed=args.seed)[: args.episodes]


def _progress_bar(total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="ep", leave=False, disable=None)


def cmd_evaluate(args) -> int:
    check_record_and_render(args)
    check_count("--episodes", args.episodes, MAX_SCENARIOS)
    check_seed("--seed", args.seed)
    if args.out:
        check_out_file(args.out, inputs=((args.suite, "--suite"), (args.checkpoint, "--checkpoint")))
    if args.record:
        check_out_folder(args.record, "--record")
    from arl.shared.runs.evaluation import evaluate, format_summary_table, save_results
    from arl.shared.runs.registry import controller_names, make_controller
    from arl.shared.task.env import EnvConfig

    env_config = EnvConfig()
    if args.checkpoint:
        from arl.shared.runs.agents import load_agent, make_policy_controller

        controller = make_policy_controller(args.checkpoint, algo=args.controller)
        train_config = load_agent(args.checkpoint)[1]
        if train_config.stage != args.stage:
            raise ToolkitError(f"{args.checkpoint} was trained on stage {train_config.stage}; "
                               f"use --stage {train_config.stage}")
        # the trained env's settings (observation layout, reward, speed), each scenario's own max_steps
        env_config = replace(train_config.env, max_steps=None)
    elif args.controller in LEARNED:
        raise ToolkitError(f"--controller {args.controller} needs --checkpoint PATH (a run directory or .pt file)")
    else:
        if args.controller not in controller_names():
            raise ToolkitError(f"unknown controller {args.controller!r}; known: "
                               f"{', '.join(n for n in controller_names() if n not in LEARNED)}, "
                               f"and with --checkpoint: {', '.join(LEARNED)}")
        controller = make_controller(args.controller, stage_dim(args.stage), seed=args.seed)
    suite = _suite_from_args(args)
    with _progress_bar(len(suite), f"evaluate {args.controller}") as bar:
        results = evaluate(controller, suite, env_config, args.stage, record_dir=args.record,
                           progress=lambda i: bar.update(1), replay=replay_options(args) if args.record else None,
                           render_mode=args.render, source=evaluation_source(args))
    print(format_summary_table(results, f"{args.controller} on {len(suite)} scenarios (stage {args.stage})"))
    if args.out:
        print(f"results written to {save_results(results, args.out)}")
    if args.record:
        print(f"trajectory pictures and replays in {args.record}/")
    return 0


def cmd_suite(args) -> int:
    from arl.shared.task.scenario import MAX_EPISODE_STEPS, save_suite
    from arl.shared.task.suites import default_suite, generate_suite, kind_suite

    if args.kind and args.level is not None:
        raise ToolkitError("give --kind or --level, not both")
    from arl.shared.task.suites import LEVELS

    check_count("-n", args.n, MAX_SCENARIOS)
    check_count("--max-steps", args.max_steps, MAX_EPISODE_STEPS)
    check_seed("--seed", args.seed)
    if args.level is not None and not 0 <= args.level < len(LEVELS):
        raise ToolkitError(f"--level must be 0..{len(LEVELS) - 1} (arl.shared.task.suites.LEVELS), got {args.level}")
    check_out_file(args.out)
    if args.kind:
        kinds = "all" if "all" in args.kind else args.kind
        suite = kind_suite(args.stage, kinds, per_kind=args.n, seed=args.seed, max_steps=args.max_steps,
                           distribution=args.family)
    elif args.family != "wide":
        raise ToolkitError("--family goes with --kind (a level names its own family)")
    elif args.level is None:
        suite = default_suite(args.stage, per_level=args.n, seed=args.seed, max_steps=args.max_steps)
    else:
        suite = generate_suite(args.stage, args.level, args.n, seed=args.seed, max_steps=args.max_steps)
    save_suite(suite, args.out)
    print(f"wrote {len(suite)} scenarios to {args.out}")
    return 0


def _train_config(args):
    """The run's TrainConfig: --config FILE or the preset, then the named options, then --set KEY=VALUE."""
    from arl.shared.config import (
        apply_overrides,
        config_from_dict,
        config_to_dict,
        load_config_file,
    )
    from arl.shared.runs.config import TrainConfig, default_vector, make_preset
    from arl.shared.runs.env_ids import check_env_id

    for name, value in (("--timesteps", args.timesteps), ("--num-envs", args.num_envs)):
        if value is not None and value < 1:
            raise ToolkitError(f"{name} must be >= 1, got {value}")
    check_seed("--seed", args.seed)
    args.algo, args.preset = args.algo or "ppo", args.preset or "quick"
    if args.config:
        config = load_config_file(TrainConfig, args.config)
        check_env_id(config.env_id, f"{args.config}: field 'env_id'")   # a file names it: not imported
    elif args.env is not None:
        if not args.env.strip():
            raise ToolkitError("--env needs a gymnasium id, e.g. --env Pendulum-v1")
        if args.algo != "ppo":
            raise ToolkitError(f"--env trains flat PPO only; {args.algo} needs a reaching stage (--stage)")
        base = make_preset(args.preset, "ppo", "2d")
        # a generic gymnasium env: the preset's PPO settings, none of its reaching-task settings
        config = TrainConfig(algo="ppo", env_id=args.env, ppo=base.ppo, total_timesteps=base.total_timesteps,
                             num_envs=base.num_envs, n_steps=base.n_steps, eval_every=base.eval_every,
                             eval_episodes=10, preset=args.preset)
    else:
        config = make_preset(args.preset, args.algo, args.stage)
    overrides = {"seed": args.seed, "total_timesteps": args.timesteps, "num_envs": args.num_envs,
                 "vector": args.vector}
    config = replace(config, **{k: v for k, v in overrides.items() if v is not None})
    if args.vector is None and not args.config:   # the faster mode for this algorithm (arl.shared.runs.config)
        config = replace(config, vector=default_vector(config))
    if args.no_curriculum:
        config = replace(config, curriculum=replace(config.curriculum, enabled=False))
    config = apply_overrides(config, args.set)
    # the options above bypass the conversion (dataclasses.replace): one round trip checks them like --set
    return config_from_dict(TrainConfig, config_to_dict(config), "the command line")


def cmd_train(args) -> int:
    from arl.shared.files import safe_name
    from arl.shared.runs.training import train

    name = safe_name(args.env) if args.env else args.stage or "2d"
    out = check_out_folder(args.out or f"runs/{name}_{args.algo or 'ppo'}_s{args.seed or 0}")
    if args.tensorboard:
        check_out_folder(args.tensorboard, "--tensorboard")
    given_stage, args.stage = args.stage, args.stage or "2d"
    config = _resume_config(args, out) if args.resume else _train_config(args)
    if config is not None and config.env_id is not None:
        from arl.shared.runs.vector_env import make_env

        make_env(config).close()   # an env that cannot be made fails here, before the run folder exists
    tensorboard = None if args.tensorboard is None else (args.tensorboard or out / "tensorboard")
    run = train(config, out, resume=args.resume, progress=True, tensorboard=tensorboard,
                stage=given_stage if args.resume else None, notify=_note)
    _report_run(run)
    return 0


def _note(message: str) -> None:
    print(f"arl: {message}", file=sys.stderr)


def _resume_config(args, out: Path):
    """On ``--resume``: the run's saved config with what the command line asks to change, or None.

    Only what is given counts (``--timesteps``, ``--set``, ``--algo``, ``--seed``, ...); the training
    loop refuses any change but a longer run, naming the fields (:func:`arl.shared.runs.training.train`).
    """
    from arl.shared.config import apply_overrides, load_config_file
    from arl.shared.runs.config import TrainConfig

    if args.config:
        return _train_config(args)
    saved_file = out / "config.json"
    if not saved_file.is_file():
        return None   # the training loop says what is missing
    config = load_config_file(TrainConfig, saved_file)
    given = {"algo": args.algo, "preset": args.preset, "seed": args.seed, "total_timesteps": args.timesteps,
             "num_envs": args.num_envs, "vector": args.vector}
    config = replace(config, **{k: v for k, v in given.items() if v is not None})
    if args.no_curriculum:
        config = replace(config, curriculum=replace(config.curriculum, enabled=False))
    return apply_overrides(config, args.set)


def _report_run(run: Path) -> None:
    from arl.shared.viz.curves import plot_learning_curves

    curve = plot_learning_curves([run], run / "learning_curve.png")
    print(f"run directory: {run}/ (config.json, progress.csv, checkpoints/, eval.json)")
    print(f"learning curve: {curve}")
    eval_file = run / "eval.json"
    if eval_file.exists():
        from arl.shared.files import parse_json, read_text

        data = parse_json(read_text(eval_file), str(eval_file))
        summary = data.get("summary", {}) if isinstance(data, dict) else {}
        summary = summary if isinstance(summary, dict) else {}
        keys = ("success_rate", "average_reward", "return_mean", "episode_length", "collision_rate")
        shown = [f"{k} {summary[k]:.3g}" for k in keys
                 if isinstance(summary.get(k), (int, float)) and summary[k] == summary[k]]  # drop NaN
        print("final evaluation: " + ", ".join(shown))


def cmd_plot(args) -> int:
    from arl.shared.viz import FIGURE_SUFFIXES
    from arl.shared.viz.curves import plot_learning_curves

    check_out_file(args.out, suffixes=FIGURE_SUFFIXES)
    if args.options:
        return _plot_options(args)
    path = plot_learning_curves(args.runs, args.out, labels=args.labels, column=args.column)
    print(f"learning curves written to {path}")
    return 0


def _plot_options(args) -> int:
    """``arl plot RUN --options``: option shares and durations over training, plus a map and a histogram
    of the final policy's decisions on the run's validation scenarios."""
    from arl.shared.control.options import OPTION_NAMES
    from arl.shared.runs.agents import make_policy_controller
    from arl.shared.runs.checkpoints import read_checkpoint
    from arl.shared.runs.config import TrainConfig
    from arl.shared.runs.evaluation import run_episode
    from arl.shared.runs.hooks import validation_suite
    from arl.shared.task.env import ArmReachEnv
    from arl.shared.viz.curves import read_progress
    from arl.shared.viz.options import plot_options

    if len(args.runs) != 1:
        raise ToolkitError(f"--options draws one run; got {len(args.runs)}")
    check_count("--episodes", args.episodes, MAX_SCENARIOS)
    run = Path(args.runs[0])
    progress = read_progress(run)
    config = TrainConfig.from_dict(read_checkpoint(run)["config"], f"{run}/checkpoints/latest.pt (config)")
    if not config.smdp:
        raise ToolkitError(f"{run} is a {config.algo} run; --options needs ppo-smdp or ppo-smdp-mpc")
    controller = make_policy_controller(run)
    env = ArmReachEnv(config.stage, replace(config.env, max_steps=None))
    suite = validation_suite(config)[: args.episodes]
    trajectories = [run_episode(env, controller, scenario, record=True)[1] for scenario in suite]
    env.close()
    path = plot_options(progress, trajectories, args.out, OPTION_NAMES, title=f"{run.name} ({config.algo})")
    print(f"option inspection written to {path} ({len(trajectories)} evaluation episodes)")
    return 0


def cmd_compare(args) -> int:
    from arl.shared.experiments.compare import run_compare

    if args.override:
        print("arl: warning: --override is deprecated; use --set KEY=VALUE ... (the syntax of arl train)",
              file=sys.stderr)
    for seed in args.seeds:
        check_seed("--seeds", seed)
    check_seed("--suite-seed", args.suite_seed)
    for name, value, most in (("--per-level", args.per_level, MAX_SCENARIOS), ("--workers", args.workers, None),
                              ("--timesteps", args.timesteps, None)):
        check_count(name, value, most)
    out = check_out_folder(args.out)
    if args.suite:
        from arl.shared.task.scenario import load_suite_for_stage

        contact_checked(load_suite_for_stage(args.suite, args.stage), str(args.suite), args)
    results = run_compare(args)
    print((out / "table.md").read_text())
    print(f"jobs run {results['jobs_run']} on the {results['backend']} backend, reused {results['jobs_reused']}; "
          f"wall clock {results['wall_clock_s']:.0f} s")
    print(f"outputs in {out}/: table.md, table.csv, results.json, comparison.png, learning_curves.png, "
          "suite.json, runs/, evals/, baselines/")
    return 0


def cmd_promote(args) -> int:
    from arl.shared.experiments.promotion import start_promoted_run
    from arl.shared.runs.training import train

    check_count("--timesteps", args.timesteps)
    check_out_folder(args.out)
    run, info = start_promoted_run(args.run_2d, args.out, timesteps=args.timesteps,
                                   from_scratch=args.from_scratch)
    config = json.loads((run / "config.json").read_text())
    how = "fresh weights (the control run)" if args.from_scratch else "weights lifted from 2D with z = 0"
    print(f"promoting {info['promoted_from']} ({info['algo']}, {info['source_timesteps']:,} 2D steps) to 3D: "
          f"{how}, seed {info['seed']}, {config['total_timesteps']:,} steps -> {run}/")
    train(None, run, resume=True, progress=True)
    _report_run(run)
    print(f"provenance: {run / 'promotion.json'}")
    return 0


def cmd_bench(args, rest: list[str]) -> int:
    import importlib

    names = {"env": "arl.bench.bench_env", "mpc": "arl.bench.bench_mpc",
             "pendulum": "arl.bench.bench_pendulum", "throughput": "arl.bench.bench_throughput",
             "hybrid": "arl.bench.bench_hybrid", "promote": "arl.bench.bench_promote",
             "options": "arl.bench.bench_options", "sb3": "arl.bench.bench_sb3_defaults",
             "cores": "arl.bench.bench_cores", "recovery": "arl.bench.bench_recovery",
             "slack": "arl.bench.bench_slack"}
    # "all" is what `make bench` runs: the speed figures (sb3, options, recovery and slack measure learning and
    # reach, minutes each; cores trains every algorithm in both stages twice over, minutes too)
    targets = [n for n in names if n not in ("options", "sb3", "cores", "recovery", "slack")] \
        if args.what == "all" else [args.what]
    for what in targets:
        if what not in names:
            raise ToolkitError(f"unknown benchmark {what!r}; known: {', '.join(names)}, all")
        try:   # a benchmark imports its optional packages (stable-baselines3, ...) when it reaches them
            importlib.import_module(names[what]).main(rest)
        except ModuleNotFoundError as err:
            if (err.name or "").split(".")[0] == "arl":
                raise
            raise ToolkitError(f"benchmark {what!r} needs the {err.name!r} package: "
                               "pip install -e '.[bench]' (or `make bench`)") from None
    return 0


def cmd_demo(args) -> int:
    """The main job on built-in defaults: the 2D quick check of the paper's full system.

    Trains PPO+SMDP+MPC with the ``quick`` preset (its 100k steps, about a minute on 2 cores since its 2D
    high level trains on the options' P-control; ``--vector`` the faster mode), then evaluates it on the
    task as defined: the first two scenes of each kind of ``suites/heldout_wide_2d.json`` (any start
    within the joint limits, any reachable goal), beside the shipped ``standard`` hybrid, the MPC alone,
    the planner row and greedy, with pictures.
    """
    from arl.shared.errors import ToolkitError
    from arl.shared.files import write_json
    from arl.shared.resources import checkpoints_dir, packaged_suite
    from arl.shared.runs.agents import make_policy_controller
    from arl.shared.runs.config import default_vector, make_preset
    from arl.shared.runs.evaluation import evaluate, format_summary_table, run_episode, save_results
    from arl.shared.runs.registry import make_controller
    from arl.shared.runs.training import train
    from arl.shared.task.env import ArmReachEnv
    from arl.shared.task.scenario import load_suite_for_stage
    from arl.shared.viz.curves import plot_learning_curves
    from arl.shared.viz.scenes import plot_trajectory

    check_count("--timesteps", args.timesteps)
    out = check_out_folder(args.out)
    run = out / "run_ppo-smdp-mpc"
    config = make_preset("quick", "ppo-smdp-mpc", "2d", total_timesteps=args.timesteps)
    config = replace(config, vector=default_vector(config))
    print(f"1/3 training PPO+SMDP+MPC on the 2D arm ({config.total_timesteps:,} steps, quick preset) -> {run}/")
    resume = (run / "checkpoints" / "latest.pt").exists()
    train(config, run, resume=resume, progress=True)
    plot_learning_curves([run], out / "learning_curve.png", labels=["PPO+SMDP+MPC"])

    scenes = load_suite_for_stage(packaged_suite("heldout_wide_2d"), "2d")
    suite = [s for kind in dict.fromkeys(s.group for s in scenes) for s in [x for x in scenes if x.group == kind][:2]]
    print(f"2/3 evaluating on {len(suite)} scenes of suites/heldout_wide_2d.json (two of each kind: "
          f"{', '.join(dict.fromkeys(s.group for s in suite))}; any start, any reachable goal)")
    controllers = {"ppo-smdp-mpc (quick, this run)": make_policy_controller(run),
                   "ppo-smdp-mpc (standard, shipped)": make_policy_controller(
                       checkpoints_dir() / "standard_2d_ppo-smdp-mpc_s0.pt"),
                   "mpc": make_controller("mpc", 2), "greedy": make_controller("greedy", 2)}
    try:
        controllers["planner"] = make_controller("planner", 2)
    except ToolkitError as error:   # the planner row needs OMPL (the test extra)
        print(f"  (no planner row: {error})")
    summary = {}
    for name, controller in controllers.items():
        results = evaluate(controller, suite, stage="2d")
        save_results(results, out / f"eval_{name.split(' ')[0]}{'_shipped' if 'shipped' in name else ''}.json")
        summary[name] = results["summary"]
        print(format_summary_table(results, f"\n{name}"))

    print("3/3 drawing trajectories")
    env = ArmReachEnv("2d")
    for scenario in [s for s in suite if s.group in ("blocker", "wall")][::2]:
        for name, controller in controllers.items():
            _, trajectory = run_episode(env, controller, scenario, record=True)
            short = name.split(" ")[0] + ("_shipped" if "shipped" in name else "")
            plot_trajectory(trajectory, out / f"trajectory_{scenario.name}_{short}.png",
                            title=f"{name} on {scenario.name}")
    write_json(out / "summary.json", summary)
    print(f"\noutputs: {out}/ (learning_curve.png, eval_*.json, summary.json, trajectory_*.png, run_ppo-smdp-mpc/)")
    return 0


def cmd_robustness(args) -> int:
    from arl.shared.experiments.robustness import run_robustness_from_args

    if args.suite:  # the checks of arl evaluate and compare: a suite that starts in contact is refused
        from arl.shared.task.scenario import load_suite_for_stage

        contact_checked(load_suite_for_stage(args.suite, args.stage), str(args.suite), args)
    results = run_robustness_from_args(args)
    out = Path(args.out)
    print((out / "table.md").read_text())
    print(f"outputs in {out}/: table.md, table.csv, results.json, robustness.png, suite.json, evals/ "
          f"({results['jobs_run']} evaluations run, {results['jobs_reused']} reused)")
    return 0
