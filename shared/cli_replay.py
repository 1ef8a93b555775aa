"""``arl replay``, and ``arl evaluate``'s ``--record`` and ``--render``: one episode run again and animated.

A replay comes from a run directory (or checkpoint ``.pt``: its controller on
its validation suite, or ``--suite``) or from a results JSON written by
``arl evaluate --out`` (the controller and scenarios its ``source`` section
records). The animation options are :class:`~arl.shared.viz.replay.ReplayOptions`.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from arl.shared.cli_checks import check_out_file, check_seed, contact_checked, stage_dim
from arl.shared.errors import ToolkitError


def replay_options(args):
    from arl.shared.viz.replay import ReplayOptions, parse_size

    return ReplayOptions(fps=args.fps, size=parse_size(args.size), stride=args.stride, length=args.length,
                         format=getattr(args, "record_format", "auto"))


def check_record_and_render(args) -> None:
    """Refuse a bad --render or replay option before anything is loaded or run."""
    if args.record:
        options = replay_options(args)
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


def evaluation_source(args) -> dict:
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
        contact_checked(scenarios, str(args.suite), args)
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
    stage_dim(stage)   # an unknown stage is one line naming it
    scenarios = parse_suite(source["scenarios"], f"{path} (source.scenarios)")
    others = sorted({s.stage for s in scenarios} - {stage})
    if others:
        raise ToolkitError(f"{path}: field 'source.stage' is {stage!r} but its scenarios are for stage "
                           f"{', '.join(others)}; the file was edited or mixed up, evaluate again with --out")
    name = _source_field(source, "controller", str, path)
    seed = _source_field(source, "seed", int, path, 0)
    check_seed(f"{path}: field 'source.seed'", seed)
    env_data = _source_field(source, "env_config", dict, path, None)
    env_config = EnvConfig.from_dict(env_data, f"{path} (source.env_config)") if env_data else EnvConfig()
    checkpoint = _source_field(source, "checkpoint", str, path, None)
    if checkpoint:
        controller = make_policy_controller(checkpoint, algo=name)
    else:
        controller = make_controller(name, stage_dim(stage), seed=seed)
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

    options = replay_options(args)
    if args.out:
        replay_suffix(args.out)  # a bad file name fails now, not after the episode
        check_out_file(args.out, suffixes=(".gif", ".mp4"))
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
        check_out_file(out, "the replay")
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
