"""The ``arl`` command line: train, evaluate, plot, compare, promote, bench, suite and demo.

Every user mistake (a bad suite file, a missing checkpoint, an unknown
controller, a bad option, an output path that cannot be written) ends in one
line ``arl: error: ...`` and exit status 2, never a traceback. Only the command
line and the tutorials print.

This module is the parser (one ``_add_NAME_parser`` per subcommand) and
:func:`main`; the commands are :mod:`arl.shared.cli_commands` and
:mod:`arl.shared.cli_replay`, the checks they share :mod:`arl.shared.cli_checks`.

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
import os
import sys

from arl.shared.cli_commands import (
    _train_config as _train_config,  # a run's config as arl train builds it
)
from arl.shared.cli_commands import (
    cmd_bench,
    cmd_compare,
    cmd_demo,
    cmd_evaluate,
    cmd_plot,
    cmd_promote,
    cmd_robustness,
    cmd_suite,
    cmd_train,
)
from arl.shared.cli_replay import cmd_replay
from arl.shared.errors import ToolkitError
from arl.shared.runs.registry import LEARNED, PRESET_NAMES

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse with the toolkit's one-line errors: ``arl: error: ...`` and exit status 2, no usage block."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"arl: error: {self.prog}: {message} (see {self.prog} --help)\n")


def _set_threads() -> None:
    # Small networks and simulators: one thread is as fast as two for a 2048-sample PPO epoch here
    # (python -m arl.bench.bench_throughput measures it) and leaves the other core to a second env or job.
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def build_parser() -> argparse.ArgumentParser:
    """The ``arl`` parser: one subcommand each, in the order ``arl --help`` lists them."""
    parser = _Parser(prog="arl", description="ARL Toolkit: PPO + SMDP + MPC arm reaching.")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (_add_evaluate_parser, _add_train_parser, _add_plot_parser, _add_compare_parser,
                _add_promote_parser, _add_replay_parser, _add_suite_parser, _add_bench_parser,
                _add_demo_parser, _add_robustness_parser):
        add(sub)
    return parser


def _add_evaluate_parser(sub) -> None:
    """``arl evaluate``: a controller on a scenario suite."""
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


def _add_train_parser(sub) -> None:
    """``arl train``: PPO, PPO+SMDP or PPO+SMDP+MPC from a preset or a config file."""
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


def _add_plot_parser(sub) -> None:
    """``arl plot``: learning curves, or with ``--options`` an options run's decisions."""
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


def _add_compare_parser(sub) -> None:
    """``arl compare``: the three learned methods and the baselines trained and evaluated alike."""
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


def _add_promote_parser(sub) -> None:
    """``arl promote``: a 3D run started from a 2D run."""
    pr = sub.add_parser("promote", help="start a 3D run from a 2D run (lifted weights, same config)")
    pr.add_argument("run_2d", help="2D run directory (or checkpoint .pt) written by `arl train --stage 2d`")
    pr.add_argument("--out", required=True, help="the new 3D run directory")
    pr.add_argument("--timesteps", type=int, help="3D training steps (default: the 3D preset's)")
    pr.add_argument("--from-scratch", action="store_true", help="the control run: same config and seed, fresh weights")
    pr.set_defaults(func=cmd_promote)


def _add_suite_parser(sub) -> None:
    """``arl suite``: a seeded scenario suite written to JSON."""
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
    su.add_argument("--max-steps", type=int, default=400,
                    help="each scene's time limit in control steps (default 400; a wide collision course draws "
                         "its own, 100-200, up to this)")
    su.add_argument("--out", required=True)
    su.set_defaults(func=cmd_suite)


def _add_bench_parser(sub) -> None:
    """``arl bench``: a benchmark by name; its own options pass through."""
    be = sub.add_parser("bench", help="benchmarks: env, mpc, pendulum, throughput, hybrid, promote, options, recovery, slack, sb3, cores, all")
    be.add_argument("what")
    be.set_defaults(func=cmd_bench, passthrough=True)


def _add_demo_parser(sub) -> None:
    """``arl demo``: the main job on built-in defaults."""
    de = sub.add_parser("demo", help="the main job on built-in defaults")
    de.add_argument("--out", default="outputs/demo")
    de.add_argument("--timesteps", type=int, default=100_000, help="training steps of the quick check")
    de.set_defaults(func=cmd_demo)


def _add_robustness_parser(sub) -> None:
    """``arl robustness``: controllers across the perturbation levels."""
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
    ro.add_argument("--draws", type=int, default=1,
                    help="evaluations of every perturbed level, each with independent noise and obstacle motion "
                         "(perturb.draw 0..N-1; default 1)")
    ro.add_argument("--set", nargs="+", action="extend", metavar="KEY=VALUE",
                    help="set an EnvConfig field at every level, e.g. perturb.obstacle_noise=0.02")
    ro.add_argument("--backend", default="local", choices=("local", "ray"),
                    help="local: a process pool here (default); ray: one Ray task per controller and level")
    ro.add_argument("--address", help="with --backend ray: the cluster to join (default: a local Ray instance)")
    ro.add_argument("--workers", type=int, default=2, help="evaluations at once (default 2)")
    ro.add_argument("--out", required=True)
    _add_allow_contact(ro)
    ro.set_defaults(func=cmd_robustness)


def _add_allow_env(parser) -> None:
    """``--allow-env ID``: a gymnasium id a file may name with a module to import."""
    parser.add_argument("--allow-env", action="append", default=[], metavar="ID",
                        help="open this gymnasium id even when a checkpoint or config file names it with a "
                             "module to import (module:Env-v0); repeat for several. Without it only "
                             "registered ids are opened from a file")


def _add_allow_contact(parser) -> None:
    """``--allow-contact``: run suite scenarios that start in contact, with a warning."""
    parser.add_argument("--allow-contact", action="store_true",
                        help="run --suite scenarios whose arm starts touching an obstacle or whose goal lies "
                             "inside one (a warning each) instead of refusing the suite")


# -- arl replay, and evaluate's --record/--render ------------------------------------------------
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


def _add_replay_parser(sub) -> None:
    """``arl replay``: one episode of a run or of evaluation results, animated."""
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


def main(argv: list[str] | None = None) -> int:
    """Run one ``arl`` command; a user mistake is one line on stderr and exit status 2."""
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
