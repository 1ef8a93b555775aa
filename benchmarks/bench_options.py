"""What the macro-actions can do under a fixed high level: the ceiling a learned one can reach.

    arl bench options --stage 2d [--suite suites/tune_2d.json] [--kinds wall blocker]

Each scene of the suite runs under fixed option sequences through the real
``OptionsWrapper`` with the hybrid's low level (the whole-arm MPC):

* ``mpc``: Move to Waypoint with parameter 0 (the goal itself) at every decision, i.e. the MPC alone;
* ``c++``, ``c+-``, ``c-+``, ``c--``: first Move to Configuration with parameter (+-1, +-1) (which way
  the base turns, which way the elbow bends), chosen again until the option ends at its target, then
  Move to Waypoint to the goal.

* with ``--detours``: ``d-left``, ``d-right`` (and in 3D ``d-over``, ``d-under``): first Move to Waypoint
  beside the goal on that side of the straight path, then to the goal
  (:func:`arl.shared.runs.demonstrations.detour_parameter`).

``best`` counts the scenes that at least one sequence solves: what a high level that picks the right
sequence per scene would score. Run it on the tuning suite, not on the held-out one.
"""

from __future__ import annotations

import argparse

from arl.bench import write_json
from arl.shared.control.hybrid import HybridLowLevel
from arl.shared.control.options import OptionsConfig, OptionsWrapper
from arl.shared.rl.imitation import PLANAR_DETOURS
from arl.shared.runs import demonstrations
from arl.shared.task.env import ArmReachEnv, EnvConfig
from arl.shared.task.scenario import load_suite_for_stage
from arl.shared.world.stages import get_stage

#: the demonstrations' sequences (:data:`arl.shared.runs.demonstrations.SEQUENCES`) under this table's short names
SEQUENCES = dict(zip(("mpc", "c++", "c+-", "c-+", "c--"), demonstrations.SEQUENCES.values()))


def episode(env: OptionsWrapper, scenario, sides) -> tuple[bool, bool, int]:
    """One scene under one fixed sequence (:func:`arl.shared.runs.demonstrations.run_sequence`):
    ``(success, collision, primitive steps)``."""
    run = demonstrations.run_sequence(env, scenario, sides)
    return run.success, run.collision, run.steps


#: the detours under this table's short names
DETOURS = {f"d-{side}": (name, side) for name, side in demonstrations.DETOURS.items()}


def sequences(stage: str, detours: bool) -> dict:
    """The sequences a run of the table compares: :data:`SEQUENCES`, with ``detours`` the stage's detours too."""
    planar = get_stage(stage).dim == 2
    return {**SEQUENCES, **{short: side for short, (name, side) in DETOURS.items()
                            if detours and (not planar or name in PLANAR_DETOURS)}}


def run(stage: str = "2d", suite: str | None = None, kinds: list[str] | None = None,
        detours: bool = False) -> dict:
    path = suite or f"suites/tune_{stage}.json"
    names = sequences(stage, detours)
    scenarios = [s for s in load_suite_for_stage(path, stage) if kinds is None or s.group in kinds]
    env = OptionsWrapper(ArmReachEnv(stage, EnvConfig()), OptionsConfig(low_level=HybridLowLevel()))
    table: dict[str, dict[str, list]] = {}
    for scenario in scenarios:
        row = table.setdefault(scenario.group, {name: [] for name in names})
        for name, sides in names.items():
            row[name].append(episode(env, scenario, sides))
    env.close()
    out = {"stage": stage, "suite": path, "sequences": list(names), "kinds": {}}
    for kind, row in table.items():
        n = len(next(iter(row.values())))
        best = sum(any(row[name][i][0] for name in names) for i in range(n))
        out["kinds"][kind] = {"n": n, "best": best,
                              **{name: {"success": sum(r[0] for r in rs), "collision": sum(r[1] for r in rs)}
                                 for name, rs in row.items()}}
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stage", default="2d")
    parser.add_argument("--suite", help="suite file (default suites/tune_<stage>.json)")
    parser.add_argument("--kinds", nargs="+", help="scene kinds to run (default: all in the suite)")
    parser.add_argument("--detours", action="store_true", help="also run the detour sequences")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    out = run(args.stage, args.suite, args.kinds, args.detours)
    print(f"stage {out['stage']}, {out['suite']}: successes (collisions) per fixed option sequence")
    names = out["sequences"]
    print(f"{'kind':18s} {'n':>3s} " + " ".join(f"{name:>8s}" for name in names) + "     best")
    for kind, row in out["kinds"].items():
        cells = " ".join(f"{row[name]['success']:>4d} ({row[name]['collision']})" for name in names)
        print(f"{kind:18s} {row['n']:>3d} {cells} {row['best']:>8d}")
    if args.json:
        write_json(args.json, "options", out, argv)
    return out


if __name__ == "__main__":
    main()
