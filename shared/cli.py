"""The ``arl`` command line: train, evaluate, plot, compare, promote, bench, suite and demo.

Every user mistake (a bad suite file, a missing checkpoint, an unknown
controller, a bad option, an output path that cannot be written) ends in one
line ``arl: error: ...`` and exit status 2, never a traceback. Only this module
and the tutorials print.

Every destination is checked before any work starts (:mod:`arl.shared.files`):
a file where a folder is expected and the reverse, a path under a file, a
folder that cannot be written in, and for ``arl evaluate --out`` (and every
other file output) a run's own files (``RUN/config.json``, ``progress.csv``,
``eval.json``, checkpoints). Nothing a file names is imported: a checkpoint's
or ``--config`` file's ``env_id`` must be a registered gymnasium id unless the
user allows it with ``--allow-env ID`` (:mod:`arl.shared.runs.env_ids`); an id
typed as ``arl train --env ID`` is the user's own choice and is allowed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace
from pathlib import Path

from arl.shared.errors import ToolkitError
from arl.shared.runs.registry import LEARNED, PRESET_NAMES

EXIT_USAGE = 2
#: seeds go to numpy's seeders, which take 0 .. 2^32 - 1
MAX_SEED = 2**32 - 1
#: the most scenarios a command generates or runs at once (a suite of this many takes hours to evaluate)
MAX_SCENARIOS = 10_000


class _Parser(argparse.ArgumentParser):
    """argparse with the toolkit's one-line errors: ``arl: error: ...`` and exit status 2, no usage block."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"arl: error: {self.prog}: {message} (see {self.prog} --help)\n")


def _check_seed(name: str, value: int | None) -> None:
    if value is not None and not 0 <= value <= MAX_SEED:
        raise ToolkitError(f"{name} must be 0 to {MAX_SEED} (numpy's seed range), got {value}")


def _check_count(name: str, value: int | None, most: int | None = None) -> None:
    if value is not None and value < 1:
        raise ToolkitError(f"{name} must be >= 1, got {value}")
    if value is not None and most is not None and value > most:
        raise ToolkitError(f"{name} must be at most {most:,}, got {value}")


def _check_out_file(path, what: str = "--out", suffixes: tuple[str, ...] | None = None,
                    inputs: tuple = ()) -> Path:
    """An output file that may be written: a good destination, not a run's own file, not an input."""
    from arl.shared.files import check_file_target
    from arl.shared.runs.checkpoints import run_file_owner

    path = check_file_target(path, what, suffixes)
    owner = run_file_owner(path)
    if owner is not None:
        raise ToolkitError(f"{what} {path} is a file of the training run {owner}; write elsewhere (a run's "
                           "config, progress, evaluation and checkpoints are training's own)")
    for given, name in inputs:
        if given and Path(given).resolve() == path.resolve():
            raise ToolkitError(f"{what} {path} is the {name} file read by this command; write elsewhere")
    return path


def _check_out_folder(path, what: str = "--out") -> Path:
    from arl.shared.files import check_folder_target

    return check_folder_target(path, what)


def _contact_checked(suite: list, source: str, args) -> list:
    """``suite`` refused if a scenario starts in contact, or with ``--allow-contact`` a warning per scenario."""
    from arl.shared.task.checks import check_contact

    for line in check_contact(suite, source, allow=getattr(args, "allow_contact", False)):
        print(f"arl: warning: {line} (run anyway: --allow-contact)", file=sys.stderr)
    return suite


def _set_threads() -> None:
    # Small networks and simulators: one thread is as fast as two for a 2048-sample PPO epoch here
    # (python -m arl.bench.bench_throughput measures it) and leaves the other core to a second env or job.
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _suite_from_args(args) -> list:
    from arl.shared.task.scenario import load_suite_for_stage
    from arl.shared.task.suites import default_suite

    if args.suite:
        return _contact_checked(load_suite_for_stage(args.suite, args.stage), str(args.suite), args)
    per_level = max(1, -(-args.episodes // 4))
    return default_suite(args.stage, per_level=per_level, seed=args.seed)[: args.episodes]


def _progress_bar(total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="ep", leave=False, disable=None)


def cmd_evaluate(args) -> int:
    _check_record_and_render(args)
    _check_count("--episodes", args.episodes, MAX_SCENARIOS)
    _check_seed("--seed", args.seed)
    if args.out:
        _check_out_file(args.out, inputs=((args.suite, "--suite"), (args.checkpoint, "--checkpoint")))
    if args.record:
        _check_out_folder(args.record, "--record")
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
        controller = make_controller(args.controller, _dim(args.stage), seed=args.seed)
    suite = _suite_from_args(args)
    with _progress_bar(len(suite), f"evaluate {args.controller}") as bar:
        results = evaluate(controller, suite, env_config, args.stage, record_dir=args.record,
                           progress=lambda i: bar.update(1), replay=_replay_options(args) if args.record else None,
                           render_mode=args.render, source=_evaluation_source(args))
    print(format_summary_table(results, f"{args.controller} on {len(suite)} scenarios (stage {args.stage})"))
    if args.out:
        print(f"results written to {save_results(results, args.out)}")
    if args.record:
        print(f"trajectory pictures and replays in {args.record}/")
    return 0


def _dim(stage: str) -> int:
    from arl.shared.world.stages import get_stage

    return get_stage(stage).dim


def cmd_suite(args) -> int:
    from arl.shared.task.scenario import save_suite
    from arl.shared.task.suites import default_suite, generate_suite, kind_suite

    if args.kind and args.level is not None:
        raise ToolkitError("give --kind or --level, not both")
    from arl.shared.task.suites import LEVELS

    _check_count("-n", args.n, MAX_SCENARIOS)
    _check_seed("--seed", args.seed)
    if args.level is not None and not 0 <= args.level < len(LEVELS):
        raise ToolkitError(f"--level must be 0..{len(LEVELS) - 1} (arl.shared.task.suites.LEVELS), got {args.level}")
    _check_out_file(args.out)
    if args.kind:
        kinds = "all" if "all" in args.kind else args.kind
        suite = kind_suite(args.stage, kinds, per_kind=args.n, seed=args.seed, distribution=args.family)
    elif args.family != "wide":
        raise ToolkitError("--family goes with --kind (a level names its own family)")
    elif args.level is None:
        suite = default_suite(args.stage, per_level=args.n, seed=args.seed)
    else:
        suite = generate_suite(args.stage, args.level, args.n, seed=args.seed)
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
    _check_seed("--seed", args.seed)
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
    out = _check_out_folder(args.out or f"runs/{name}_{args.algo or 'ppo'}_s{args.seed or 0}")
    if args.tensorboard:
        _check_out_folder(args.tensorboard, "--tensorboard")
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

    _check_out_file(args.out, suffixes=FIGURE_SUFFIXES)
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
    _check_count("--episodes", args.episodes, MAX_SCENARIOS)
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
        _check_seed("--seeds", seed)
    _check_seed("--suite-seed", args.suite_seed)
    for name, value, most in (("--per-level", args.per_level, MAX_SCENARIOS), ("--workers", args.workers, None),
                              ("--timesteps", args.timesteps, None)):
        _check_count(name, value, most)
    out = _check_out_folder(args.out)
    if args.suite:
        from arl.shared.task.scenario import load_suite_for_stage

        _contact_checked(load_suite_for_stage(args.suite, args.stage), str(args.suite), args)
    results = run_compare(args)
    print((out / "table.md").read_text())
    print(f"jobs run {results['jobs_run']} on the {results['backend']} backend, reused {results['jobs_reused']}; "
          f"wall clock {results['wall_clock_s']:.0f} s")
    print(f"outputs in {out}/: table.md, table.csv, results.json, comparison.png, learning_curves.png, "
          "suite.json, runs/, evals/, baselines/")
    return 0


def _add_compare_parser(sub) -> None:
    co = sub.add_parser("compare", help="train and compare PPO, PPO+SMDP, PPO+SMDP+MPC and baselines",
                        description="Train PPO, PPO+SMDP and PPO+SMDP+MPC with identical budgets, seeds, "
                                    "curriculum and suite, evaluate them and the baselines (mpc, greedy, "
                                    "random), and write the paper's Table I with 95 % bootstrap intervals "
                                    "and Figs. 5-9 (resumable, on a local process pool or on Ray).")
    co.add_argument("--stage", default="2d")
    co.add_argument("--preset", default="quick", choices=tuple(PRESET_NAMES))
    co.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    co.add_argument("--methods", nargs="+", metavar="NAME",
                    help="rows to run (default: ppo ppo-smdp ppo-smdp-mpc and every registered baseline)")
    co.add_argument("--suite", help="JSON suite file to evaluate on (default: the built-in seeded suite)")
    _add_allow_contact(co)
    co.add_argument("--per-level", type=int, default=10, help="scenarios per level of the built-in suite")
    co.add_argument("--suite-seed", type=int, default=0, help="seed of the built-in suite")
    co.add_argument("--timesteps", type=int, help="override the preset's training steps")
    co.add_argument("--no-curriculum", action="store_true", help="train at the preset's difficulty throughout")
    co.add_argument("--set", nargs="+", action="extend", metavar="KEY=VALUE",
                    help="set a TrainConfig field for every learned method, e.g. n_steps=256 ppo.n_epochs=4 "
                         "env.difficulty=2 (the syntax of arl train --set)")
    co.add_argument("--override", action="append", metavar="KEY=VALUE", help=argparse.SUPPRESS)  # old --set
    co.add_argument("--backend", default="local", choices=("local", "ray"),
                    help="local: a process pool here (default); ray: one Ray task per method and seed")
    co.add_argument("--address", help="with --backend ray: the cluster to join (HOST:PORT, ray://HOST:PORT "
                                      "or auto; default: start a local Ray instance)")
    co.add_argument("--workers", type=int, default=2,
                    help="jobs at once: local processes, or the CPUs of a local Ray instance (default 2)")
    co.add_argument("--reuse-stale", action="store_true",
                    help="reuse finished rows made by other code (marked stale in table.md) instead of redoing them")
    co.add_argument("--out", required=True)
    co.set_defaults(func=cmd_compare)


def cmd_promote(args) -> int:
    from arl.shared.experiments.promotion import start_promoted_run
    from arl.shared.runs.training import train

    _check_count("--timesteps", args.timesteps)
    _check_out_folder(args.out)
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


def _add_promote_parser(sub) -> None:
    pr = sub.add_parser("promote", help="start a 3D run from a 2D run (lifted weights, same config)")
    pr.add_argument("run_2d", help="2D run directory (or checkpoint .pt) written by `arl train --stage 2d`")
    pr.add_argument("--out", required=True, help="the new 3D run directory")
    pr.add_argument("--timesteps", type=int, help="3D training steps (default: the 3D preset's)")
    pr.add_argument("--from-scratch", action="store_true", help="the control run: same config and seed, fresh weights")
    pr.set_defaults(func=cmd_promote)


# == arl replay, and evaluate's --record/--render (owned by the issue-14 replay work; keep edits inside
# this block) =================================================================================
def _add_replay_options(parser, record: bool = False) -> None:
    """The animation options of ``arl replay`` and ``arl evaluate --record`` (:class:`ReplayOptions`)."""
    group = parser.add_argument_group("replay animation" + (" (with --record)" if record else ""))
    group.add_argument("--fps", type=int, default=20, help="frames per second (default 20: real time at stride 1)")
    group.add_argument("--size", default="480x480", help="frame size WIDTHxHEIGHT in px (default 480x480)")
    group.add_argument("--stride", type=int, default=1, help="draw every N-th control step (default 1)")
    group.add_argument("--length", type=float, metavar="SECONDS",
                       help="longest animation; the stride grows to fit (default: the whole episode)")
    if record:
        group.add_argument("--record-format", default="auto", choices=("auto", "gif", "mp4", "none"),
                           help="animation beside each PNG: auto (MP4 where ffmpeg is on PATH, else GIF), "
                                "gif, mp4 or none")


def _replay_options(args):
    from arl.shared.viz.replay import ReplayOptions, parse_size

    return ReplayOptions(fps=args.fps, size=parse_size(args.size), stride=args.stride, length=args.length,
                         format=getattr(args, "record_format", "auto"))


def _check_record_and_render(args) -> None:
    """Refuse a bad --render or replay option before anything is loaded or run."""
    if args.record:
        options = _replay_options(args)
        if options.format == "mp4":
            from arl.shared.viz.replay import ffmpeg_available

            if not ffmpeg_available():
                raise ToolkitError("--record-format mp4 needs ffmpeg on PATH (e.g. apt-get install ffmpeg); "
                                   "use --record-format gif")
    if args.render == "human":
        from arl.shared.world.stages import get_stage

        if "human" not in get_stage(args.stage).render_modes:
            raise ToolkitError(f"--render human opens a window, which stage {args.stage} cannot here (it has none, "
                               "or there is no display: DISPLAY is not set); use --record DIR for replays")


def _evaluation_source(args) -> dict:
    """What ``arl replay RESULTS.json`` needs to build the same controller again."""
    return {"controller": args.controller,
            "checkpoint": str(Path(args.checkpoint).resolve()) if args.checkpoint else None,
            "suite": str(Path(args.suite).resolve()) if args.suite else None,
            "episodes": args.episodes, "seed": args.seed}


def _run_env_config(config):
    # the run's env settings (observation layout, reward, speed); each scenario's own max_steps, as arl evaluate
    return replace(config.env, max_steps=None)


def _replay_from_run(path: Path, args):
    from arl.shared.files import safe_name
    from arl.shared.runs.agents import controller_for_agent, load_agent
    from arl.shared.runs.hooks import validation_suite
    from arl.shared.task.scenario import load_suite_for_stage

    agent, config = load_agent(path)
    if config.env_id is not None:
        raise ToolkitError(f"{path} was trained on {config.env_id}, not a reaching stage; "
                           "arl replay shows reaching episodes only")
    controller = controller_for_agent(agent, config)
    if args.suite:
        scenarios, where = load_suite_for_stage(args.suite, config.stage), args.suite
        _contact_checked(scenarios, str(args.suite), args)
    else:
        scenarios, where = validation_suite(config), f"the validation suite of {path}"
    name = safe_name(args.scenario)   # the default file stays beside its source, whatever the name
    out = path / "replays" / f"{name}.gif" if path.is_dir() else path.parent / f"{path.stem}_{name}.gif"
    return controller, _run_env_config(config), config.stage, scenarios, where, out


def _replay_from_results(path: Path, args):
    from arl.shared.files import parse_json, read_text, safe_name
    from arl.shared.runs.agents import make_policy_controller
    from arl.shared.runs.registry import make_controller
    from arl.shared.task.env import EnvConfig
    from arl.shared.task.scenario import parse_suite

    try:
        results = parse_json(read_text(path), str(path))
    except OSError as err:
        raise ToolkitError(f"cannot read {path} as results JSON ({err.__class__.__name__}: {err})") from None
    except ToolkitError as err:   # not UTF-8, not JSON, a 5,000-digit number, a device
        raise ToolkitError(f"cannot read results JSON: {err}") from None
    source = results.get("source") if isinstance(results, dict) else None
    if not isinstance(source, dict) or "scenarios" not in source:
        raise ToolkitError(f"{path} has no 'source' section (what arl evaluate --out writes since replays "
                           "exist); evaluate again with --out, or replay the run directory")
    if args.suite:
        raise ToolkitError("--suite applies to a run directory; a results JSON replays its own scenarios")
    stage = _source_field(source, "stage", str, path, "2d")
    _dim(stage)   # an unknown stage is one line naming it
    scenarios = parse_suite(source["scenarios"], f"{path} (source.scenarios)")
    others = sorted({s.stage for s in scenarios} - {stage})
    if others:
        raise ToolkitError(f"{path}: field 'source.stage' is {stage!r} but its scenarios are for stage "
                           f"{', '.join(others)}; the file was edited or mixed up, evaluate again with --out")
    name = _source_field(source, "controller", str, path)
    seed = _source_field(source, "seed", int, path, 0)
    _check_seed(f"{path}: field 'source.seed'", seed)
    env_data = _source_field(source, "env_config", dict, path, None)
    env_config = EnvConfig.from_dict(env_data, f"{path} (source.env_config)") if env_data else EnvConfig()
    checkpoint = _source_field(source, "checkpoint", str, path, None)
    if checkpoint:
        controller = make_policy_controller(checkpoint, algo=name)
    else:
        controller = make_controller(name, _dim(stage), seed=seed)
    out = path.parent / f"{path.stem}_{safe_name(args.scenario)}.gif"
    return controller, env_config, stage, scenarios, str(path), out


def _source_field(source: dict, key: str, kind: type, path: Path, default=...):
    """``source[key]`` of a results file, of type ``kind``; a missing key takes ``default`` if one is given."""
    value = source.get(key, None if default is ... else default)
    if value is None and default is not ...:
        return default
    if isinstance(value, bool) or not isinstance(value, kind):
        raise ToolkitError(f"{path}: field 'source.{key}' must be a {kind.__name__}, got {repr(value)[:40]}")
    return value


def cmd_replay(args) -> int:
    from arl.shared.runs.evaluation import run_episode
    from arl.shared.task.env import ArmReachEnv
    from arl.shared.viz.replay import replay_suffix, save_replay

    options = _replay_options(args)
    if args.out:
        replay_suffix(args.out)  # a bad file name fails now, not after the episode
        _check_out_file(args.out, suffixes=(".gif", ".mp4"))
    path = Path(args.source)
    if not path.exists():
        raise ToolkitError(f"{path} does not exist; pass a run directory, a checkpoint .pt or a results "
                           "JSON written by arl evaluate --out")
    load = _replay_from_results if path.suffix.lower() == ".json" else _replay_from_run
    controller, env_config, stage, scenarios, where, default_out = load(path, args)
    by_name = {s.name: s for s in scenarios}
    if args.scenario not in by_name:
        names = list(by_name)
        shown = ", ".join(names[:12]) + (f", ... ({len(names)} in all)" if len(names) > 12 else "")
        raise ToolkitError(f"no scenario {args.scenario!r} in {where}; its scenarios: {shown}")
    scenario = by_name[args.scenario]
    out = args.out or default_out
    if not args.out:
        _check_out_file(out, "the replay")
    env = ArmReachEnv(stage, env_config)
    try:
        episode, trajectory = run_episode(env, controller, scenario, record=True)
    finally:
        env.close()
    name = getattr(controller, "name", "controller")
    out = save_replay(trajectory, out, options, title=f"{name} on {scenario.name}")
    print(f"{name} on {scenario.name}: {trajectory['outcome']} after {episode['steps']} steps; "
          f"replay written to {out}")
    return 0


def _add_replay_parser(sub) -> None:
    re_ = sub.add_parser("replay", help="animate one episode of a run or of evaluation results (GIF/MP4)",
                         description="Run one scenario again and write its replay: the arm coloured by the "
                                     "acting layer, obstacles with trails, goal, the option's waypoint, the "
                                     "MPC's plan and a caption. From a run directory (or .pt): its checkpoint "
                                     "on its validation suite (or --suite); from a results JSON of arl "
                                     "evaluate --out: the controller and scenarios recorded there.")
    re_.add_argument("source", metavar="RESULTS_OR_RUN",
                     help="a run directory, a checkpoint .pt, or a results JSON written by arl evaluate --out")
    re_.add_argument("--scenario", required=True, help="scenario name, e.g. blocker-01")
    re_.add_argument("--out", help="the .gif or .mp4 to write (default: RUN/replays/NAME.gif or beside the JSON)")
    re_.add_argument("--suite", help="with a run: take the scenario from this suite file instead")
    _add_allow_contact(re_)
    _add_allow_env(re_)
    _add_replay_options(re_)
    re_.set_defaults(func=cmd_replay)
# == end arl replay ===========================================================================


def cmd_bench(args, rest: list[str]) -> int:
    import importlib

    names = {"env": "arl.bench.bench_env", "mpc": "arl.bench.bench_mpc",
             "pendulum": "arl.bench.bench_pendulum", "throughput": "arl.bench.bench_throughput",
             "hybrid": "arl.bench.bench_hybrid", "promote": "arl.bench.bench_promote",
             "options": "arl.bench.bench_options", "sb3": "arl.bench.bench_sb3_defaults",
             "cores": "arl.bench.bench_cores"}
    # "all" is what `make bench` runs: the speed figures (sb3 and options measure learning and reach, minutes
    # each; cores trains every algorithm in both stages twice over, minutes too)
    targets = [n for n in names if n not in ("options", "sb3", "cores")] if args.what == "all" else [args.what]
    for what in targets:
        if what not in names:
            raise ToolkitError(f"unknown benchmark {what!r}; known: {', '.join(names)}, all")
        try:
            module = importlib.import_module(names[what])
        except ModuleNotFoundError as err:
            raise ToolkitError(f"benchmark {what!r} needs the {err.name!r} package: "
                               "pip install -e '.[bench]' (or `make bench`)") from None
        module.main(rest)
    return 0


def cmd_demo(args) -> int:
    """The main job on built-in defaults: the 2D quick check of the paper's full system.

    Trains PPO+SMDP+MPC with the ``quick`` preset (its 100k steps, under a minute on 2 cores since its 2D
    high level trains on the options' P-control; ``--vector`` the faster mode), then evaluates it beside the ``greedy`` and
    ``mpc`` baselines on the default seeded 2D suite, with pictures.
    """
    from arl.shared.files import write_json
    from arl.shared.runs.agents import make_policy_controller
    from arl.shared.runs.config import default_vector, make_preset
    from arl.shared.runs.evaluation import evaluate, format_summary_table, run_episode, save_results
    from arl.shared.runs.registry import make_controller
    from arl.shared.runs.training import train
    from arl.shared.task.env import ArmReachEnv
    from arl.shared.task.suites import default_suite
    from arl.shared.viz.curves import plot_learning_curves
    from arl.shared.viz.scenes import plot_trajectory

    _check_count("--timesteps", args.timesteps)
    out = _check_out_folder(args.out)
    run = out / "run_ppo-smdp-mpc"
    config = make_preset("quick", "ppo-smdp-mpc", "2d", total_timesteps=args.timesteps)
    config = replace(config, vector=default_vector(config))
    print(f"1/3 training PPO+SMDP+MPC on the 2D arm ({config.total_timesteps:,} steps, quick preset) -> {run}/")
    resume = (run / "checkpoints" / "latest.pt").exists()
    train(config, run, resume=resume, progress=True)
    plot_learning_curves([run], out / "learning_curve.png", labels=["PPO+SMDP+MPC"])

    suite = default_suite("2d", per_level=5, seed=0)
    kinds = sorted({scenario.name.rsplit("-", 1)[0] for scenario in suite})
    print(f"2/3 evaluating on the default 2D suite ({len(suite)} scenarios: {', '.join(kinds)})")
    controllers = {"greedy": make_controller("greedy", 2), "mpc": make_controller("mpc", 2),
                   "ppo-smdp-mpc": make_policy_controller(run)}
    summary = {}
    for name, controller in controllers.items():
        results = evaluate(controller, suite, stage="2d")
        save_results(results, out / f"eval_{name}.json")
        summary[name] = results["summary"]
        print(format_summary_table(results, f"\n{name}"))

    print("3/3 drawing trajectories")
    env = ArmReachEnv("2d")
    for scenario in (suite[6], suite[11]):
        for name, controller in controllers.items():
            _, trajectory = run_episode(env, controller, scenario, record=True)
            plot_trajectory(trajectory, out / f"trajectory_{scenario.name}_{name}.png",
                            title=f"{name} on {scenario.name}")
    write_json(out / "summary.json", summary)
    print(f"\noutputs: {out}/ (learning_curve.png, eval_*.json, summary.json, trajectory_*.png, run_ppo-smdp-mpc/)")
    return 0


def _add_allow_env(parser) -> None:
    parser.add_argument("--allow-env", action="append", default=[], metavar="ID",
                        help="open this gymnasium id even when a checkpoint or config file names it with a "
                             "module to import (module:Env-v0); repeat for several. Without it only "
                             "registered ids are opened from a file")


def _add_allow_contact(parser) -> None:
    parser.add_argument("--allow-contact", action="store_true",
                        help="run --suite scenarios whose arm starts touching an obstacle or whose goal lies "
                             "inside one (a warning each) instead of refusing the suite")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="arl", description="ARL Toolkit: PPO + SMDP + MPC arm reaching.")
    sub = parser.add_subparsers(dest="command", required=True)

    ev = sub.add_parser("evaluate", help="evaluate a controller on a scenario suite")
    ev.add_argument("--stage", default="2d")
    ev.add_argument("--controller", default="greedy",
                    help="hold, random, greedy, mpc, planner, or with --checkpoint: ppo, ppo-smdp, ppo-smdp-mpc")
    ev.add_argument("--checkpoint", help="checkpoint file or run directory of a trained agent")
    ev.add_argument("--suite", help="JSON suite file (default: the built-in seeded suite)")
    ev.add_argument("--episodes", type=int, default=20, help="episodes of the built-in suite")
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--out", help="write results JSON here")
    ev.add_argument("--record", metavar="DIR",
                    help="write per episode a trajectory PNG and its replay animation into this directory")
    ev.add_argument("--render", choices=("human",),
                    help="human: watch the 3D episodes in PyBullet's GUI (needs a display)")
    _add_allow_contact(ev)
    _add_allow_env(ev)
    _add_replay_options(ev, record=True)
    ev.set_defaults(func=cmd_evaluate)

    tr = sub.add_parser("train", help="train PPO, PPO+SMDP or PPO+SMDP+MPC")
    tr.add_argument("--stage", default=None, help="2d (default) or 3d")
    tr.add_argument("--env", help="train flat PPO on any gymnasium env with a Box action space instead")
    tr.add_argument("--algo", choices=LEARNED, help="ppo (default), ppo-smdp or ppo-smdp-mpc")
    tr.add_argument("--preset", choices=tuple(PRESET_NAMES), help="quick (default), standard or paper")
    tr.add_argument("--seed", type=int)
    tr.add_argument("--timesteps", type=int, help="override the preset's total timesteps")
    tr.add_argument("--num-envs", type=int, help="env copies stepped together")
    tr.add_argument("--vector", choices=("serial", "async"),
                    help="env copies in this process, in lockstep, or each collecting its rollout in its own "
                         "process (default: async with two or more copies and cores, measured faster for every "
                         "algorithm; serial for --env)")
    tr.add_argument("--no-curriculum", action="store_true", help="train at the preset's difficulty throughout")
    tr.add_argument("--out", help="run directory (default runs/<stage>_<algo>_s<seed>)")
    tr.add_argument("--resume", action="store_true", help="continue the run in --out from its latest checkpoint")
    tr.add_argument("--config", help="start from this TrainConfig JSON (e.g. a run's config.json) instead of --preset")
    tr.add_argument("--set", nargs="+", action="extend", metavar="KEY=VALUE",
                    help="override any config field, dotted, e.g. --set ppo.learning_rate=1e-3 env.difficulty=2")
    tr.add_argument("--tensorboard", nargs="?", const="", metavar="DIR",
                    help="also log the progress.csv scalars to TensorBoard (default DIR: <run>/tensorboard)")
    _add_allow_env(tr)
    tr.set_defaults(func=cmd_train)

    pl = sub.add_parser("plot", help="learning curves of one or more runs")
    pl.add_argument("runs", nargs="+")
    pl.add_argument("--out", required=True)
    pl.add_argument("--labels", nargs="+")
    pl.add_argument("--column", default="return_mean", help="progress.csv column to draw")
    pl.add_argument("--options", action="store_true",
                    help="an options run: option shares, durations and MPC share over training, where each "
                         "option is chosen and the duration histogram (from evaluation episodes)")
    pl.add_argument("--episodes", type=int, default=8, help="with --options: validation episodes to map")
    _add_allow_env(pl)
    pl.set_defaults(func=cmd_plot)

    _add_compare_parser(sub)
    _add_promote_parser(sub)
    _add_replay_parser(sub)

    su = sub.add_parser("suite", help="write a seeded scenario suite to JSON")
    su.add_argument("--stage", default="2d")
    su.add_argument("--level", type=int, help="difficulty level 0-10 (see arl.shared.task.suites.LEVELS; "
                                              "default: levels 0-3)")
    su.add_argument("--kind", action="append", metavar="KIND",
                    help="scene kind (open, blocker, wall, crossing, three-moving, collision-course, or all); "
                         "repeat for several")
    su.add_argument("--family", choices=("wide", "narrow"), default="wide",
                    help="with --kind: wide (any start within the joint limits, any reachable goal; default) or "
                         "narrow (start near home, goal near the start: the held-out suites heldout_2d/3d)")
    su.add_argument("-n", type=int, default=5, help="scenarios (per level without --level, per kind with --kind)")
    su.add_argument("--seed", type=int, default=0)
    su.add_argument("--out", required=True)
    su.set_defaults(func=cmd_suite)

    be = sub.add_parser("bench", help="benchmarks: env, mpc, pendulum, throughput, all")
    be.add_argument("what")
    be.set_defaults(func=cmd_bench, passthrough=True)

    de = sub.add_parser("demo", help="the main job on built-in defaults")
    de.add_argument("--out", default="outputs/demo")
    de.add_argument("--timesteps", type=int, default=100_000, help="training steps of the quick check")
    de.set_defaults(func=cmd_demo)
    _add_robustness_parser(sub)
    return parser


def cmd_robustness(args) -> int:
    from arl.shared.experiments.robustness import run_robustness_from_args

    results = run_robustness_from_args(args)
    out = Path(args.out)
    print((out / "table.md").read_text())
    print(f"outputs in {out}/: table.md, table.csv, results.json, robustness.png, suite.json, evals/ "
          f"({results['jobs_run']} evaluations run, {results['jobs_reused']} reused)")
    return 0


def _add_robustness_parser(sub) -> None:
    from arl.shared.world.perturbation import LEVEL_NAMES

    ro = sub.add_parser("robustness", help="controllers across perturbation levels: success and collisions",
                        description="Evaluate each controller at each perturbation level (sensing noise, delays, "
                                    "tracking error, obstacle motion; the README's table) on one suite with the "
                                    "same seeds, and write a table and a plot of success and collision rate "
                                    "against level with 95 % intervals (resumable, locally or on Ray).")
    ro.add_argument("--stage", default="2d")
    ro.add_argument("--controllers", nargs="+", default=["mpc", "greedy", "planner", "random"], metavar="NAME",
                    help="controllers in table order (learned ones need --checkpoint)")
    ro.add_argument("--checkpoint", help="checkpoint or run directory of the learned controller named")
    ro.add_argument("--levels", nargs="+", default=list(LEVEL_NAMES), metavar="LEVEL",
                    help=f"perturbation levels ({', '.join(LEVEL_NAMES)})")
    ro.add_argument("--suite", help="JSON suite file (default: the stage's held-out suite)")
    ro.add_argument("--seed", type=int, default=0, help="controller seed of random and planner")
    ro.add_argument("--set", nargs="+", action="extend", metavar="KEY=VALUE",
                    help="set an EnvConfig field at every level, e.g. perturb.obstacle_noise=0.02")
    ro.add_argument("--backend", default="local", choices=("local", "ray"),
                    help="local: a process pool here (default); ray: one Ray task per controller and level")
    ro.add_argument("--address", help="with --backend ray: the cluster to join (default: a local Ray instance)")
    ro.add_argument("--workers", type=int, default=2, help="evaluations at once (default 2)")
    ro.add_argument("--out", required=True)
    ro.set_defaults(func=cmd_robustness)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    try:
        args, rest = parser.parse_known_args(argv)
        if rest and not getattr(args, "passthrough", False):
            parser.error(f"unrecognized arguments: {' '.join(rest)}")
    except SystemExit as done:   # --help (0) or a usage error (2, already printed on one line)
        return done.code if isinstance(done.code, int) else EXIT_USAGE
    _set_threads()
    from arl.shared.runs.env_ids import trust_env_ids

    # ids the user typed are theirs to open; ids read from files must be registered (or allowed here)
    trust_env_ids([*getattr(args, "allow_env", ()), *([args.env] if getattr(args, "env", None) else [])])
    try:
        code = args.func(args, rest) if getattr(args, "passthrough", False) else args.func(args)
    except ToolkitError as err:
        print(f"arl: error: {_one_line(str(err))}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:   # a file or folder that cannot be read or written, wherever it was met
        where = f"{err.filename}: " if err.filename else ""
        print(f"arl: error: {where}{_one_line(err.strerror or str(err))} ({type(err).__name__})", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("arl: interrupted", file=sys.stderr)
        return 130
    return code


def _one_line(message: str) -> str:
    """An error message on one line (a file's content can put a line break into it)."""
    return " ".join(message.split("\n")).strip()


if __name__ == "__main__":
    sys.exit(main())
