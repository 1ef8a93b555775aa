"""The wide held-out suites, ``heldout_wide_2d.json`` and ``heldout_wide_3d.json``: the task as defined.

    python -m arl.suites.heldout_wide --stage 2d --out suites/heldout_wide_2d.json

These scenes are written from the task's definition, not drawn by the training
generator (:mod:`arl.shared.task.suites` is not called): their own scene
families and their own parameter ranges, so a result on them says "the arm
reaches", not "new scenes of the family it trained on".

* start pose uniform within the joint limits (either elbow side, any base angle);
* goal uniform in the reachable annulus (2D, 0.25-1.1 m from the base) or shell
  (3D, from 0.05 m past the smallest reach to 0.95 of the reach, at least 0.1 m
  above the floor), independent of the start;
* obstacle radii 0.05-0.12 m, speeds 0.05-0.3 m/s;
* the families, per scene: ``open``; ``blocker``, one static obstacle on the
  straight line 30-70 % along it; ``crossing``, one obstacle crossing the line
  at 45-135 degrees 30-80 % along it, 0.5-2.5 s into the episode;
  ``three-moving``, three obstacles within 0.5 m of the line's middle moving in
  any direction; ``wall`` (2D), three touching static discs across the line,
  40-75 % along it; ``shield`` (3D), a triangle of three spheres across the
  line just before the goal; ``collision-course``, one obstacle aimed at a
  point of the resting arm, arriving in 1.2-2.5 s, under a 100-step limit and
  with the goal at most 1 m away.

A scene is kept if it is fair (:func:`arl.shared.task.feasibility.rejection_reason`:
no contact at the start, no obstacle through the fixed base, the goal not
covered to the end) and shown solvable: the planner row solves it, or else the
MPC alone or one of the fixed option sequences of ``arl bench options`` does.
What was dropped and why is printed and written beside the suite (``.log``).
Nothing of the reported figures was tuned on these scenes.

The same code with another seed draws the tuning suites of this family,
``tune_indep_2d.json`` and ``tune_indep_3d.json`` (``--seed 1``): new scenes of the
task as defined to tune on, none of them in the held-out suites; and, with ``--kinds``,
``tune_shield_course_3d.json``, more of the two 3D families a handful of scenes decides
(``--stage 3d --seed 2 --kinds collision-course=40 shield=30``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from arl.shared.task.feasibility import rejection_reason
from arl.shared.task.scenario import ObstacleSpec, Scenario, save_suite
from arl.shared.world.stages import get_stage

#: scenes per family, per stage
COUNTS = {"2d": {"open": 15, "blocker": 15, "crossing": 15, "three-moving": 15, "wall": 15, "collision-course": 10},
          "3d": {"open": 10, "blocker": 10, "crossing": 10, "three-moving": 10, "shield": 15, "collision-course": 10}}
RADIUS = (0.05, 0.12)
SPEED = (0.05, 0.30)
COURSE_STEPS = 100
DT = 0.05


def _unit(v):
    return v / np.linalg.norm(v)


def _any_perpendicular(u, rng):
    if u.shape[0] == 2:
        return np.array([-u[1], u[0]]) * rng.choice([-1.0, 1.0])
    v = rng.normal(size=3)
    return _unit(v - (v @ u) * u)


def _start(spec, rng):
    low = np.where(np.isfinite(spec.joint_low), spec.joint_low, -np.pi)
    high = np.where(np.isfinite(spec.joint_high), spec.joint_high, np.pi)
    return rng.uniform(low, high)


def _goal(spec, rng):
    base = np.asarray(spec.base, dtype=float)
    if spec.dim == 2:
        r_lo, r_hi = 0.25, 1.1
    else:
        r_lo, r_hi = spec.reachable_radii[0] - 0.05, 0.95 * spec.reach
    while True:
        r = rng.uniform(r_lo**spec.dim, r_hi**spec.dim) ** (1 / spec.dim)
        goal = base + r * _unit(rng.normal(size=spec.dim))
        if spec.dim == 3 and goal[2] < 0.1:
            continue
        if np.all(goal > np.asarray(spec.workspace_low) + 0.05) and np.all(goal < np.asarray(spec.workspace_high) - 0.05):
            return goal


def _static(c, r):
    return ObstacleSpec(tuple(float(x) for x in c), float(r), (0.0,) * len(c))


def _moving(c, r, v):
    return ObstacleSpec(tuple(float(x) for x in c), float(r), tuple(float(x) for x in v))


def _family(kind, spec, rng, start_ee, goal, arm):
    """The obstacles of one scene of ``kind`` (a list), given its start and goal."""
    line = goal - start_ee
    u = _unit(line)
    r = rng.uniform(*RADIUS)
    if kind == "open":
        return []
    if kind == "blocker":
        return [_static(start_ee + rng.uniform(0.3, 0.7) * line + rng.uniform(-0.5, 0.5) * r * _any_perpendicular(u, rng), r)]
    if kind == "crossing":
        at = start_ee + rng.uniform(0.3, 0.8) * line
        angle = np.radians(rng.uniform(45, 135))
        heading = np.cos(angle) * u + np.sin(angle) * _any_perpendicular(u, rng)
        speed, seconds = rng.uniform(0.1, SPEED[1]), rng.uniform(0.5, 2.5)
        return [_moving(at - heading * speed * seconds, r, heading * speed)]
    if kind == "three-moving":
        middle = start_ee + 0.5 * line
        out = []
        for _ in range(3):
            ri = rng.uniform(*RADIUS)
            centre = middle + rng.uniform(0, 0.5) * _unit(rng.normal(size=spec.dim))
            out.append(_moving(centre, ri, rng.uniform(*SPEED) * _unit(rng.normal(size=spec.dim))))
        return out
    if kind == "wall":
        e = _any_perpendicular(u, rng)
        spacing = rng.uniform(1.8, 2.1) * r
        middle = start_ee + rng.uniform(0.4, 0.75) * line + rng.uniform(-0.3, 0.3) * spacing * e
        return [_static(middle + k * spacing * e, r) for k in (-1, 0, 1)]
    if kind == "shield":
        e = _any_perpendicular(u, rng)
        e2 = np.cross(u, e)
        spacing = rng.uniform(1.2, 1.5) * r
        middle = goal - (r + rng.uniform(0.12, 0.2)) * u
        phase = rng.uniform(0, 2 * np.pi)
        return [_static(middle + spacing / np.sqrt(3) * (np.cos(a) * e + np.sin(a) * e2), r)
                for a in phase + 2 * np.pi * np.arange(3) / 3]
    if kind == "collision-course":
        j = int(rng.integers(1, arm.shape[0] - 1))
        aim = arm[j] + rng.uniform(0.0, 1.0) * (arm[j + 1] - arm[j])
        heading = _unit(rng.normal(size=spec.dim))
        speed, seconds = rng.uniform(0.1, SPEED[1]), rng.uniform(1.2, 2.5)
        return [_moving(aim - heading * speed * seconds, r, heading * speed)]
    raise ValueError(kind)


def draw(stage: str, kind: str, rng, name: str) -> Scenario:
    """One fair scene of ``kind`` (redrawn until :func:`rejection_reason` passes it)."""
    spec = get_stage(stage)
    while True:
        q0 = _start(spec, rng)
        arm = np.asarray(spec.link_points(q0), dtype=float)
        goal = _goal(spec, rng)
        distance = float(np.linalg.norm(goal - arm[-1]))
        if distance < 0.2 or (kind != "open" and distance < 0.4):
            continue
        steps = COURSE_STEPS if kind == "collision-course" else 400
        if kind == "collision-course" and distance > 1.0:
            continue
        obstacles = _family(kind, spec, rng, arm[-1], goal, arm)
        scene = Scenario(name, stage, tuple(float(x) for x in goal), seed=int(rng.integers(2**31 - 1)),
                         start_joints=tuple(float(x) for x in q0), obstacles=tuple(obstacles), max_steps=steps)
        if rejection_reason(scene) is None:
            return scene


def solved_by(scene: Scenario) -> str | None:
    """Which controller solves ``scene`` first: the planner, the MPC alone, or a fixed option sequence."""
    from arl.bench.bench_options import SEQUENCES, episode
    from arl.shared.control.hybrid import HybridLowLevel
    from arl.shared.control.options import OptionsConfig, OptionsWrapper
    from arl.shared.runs.evaluation import evaluate
    from arl.shared.runs.registry import make_controller
    from arl.shared.task.env import ArmReachEnv, EnvConfig

    dim = get_stage(scene.stage).dim
    for name in ("planner", "mpc"):
        if evaluate(make_controller(name, dim), [scene], EnvConfig(), scene.stage)["episodes"][0]["success"]:
            return name
    env = OptionsWrapper(ArmReachEnv(scene.stage, EnvConfig()), OptionsConfig(low_level=HybridLowLevel()))
    try:
        for name, sides in SEQUENCES.items():
            if sides is not None and episode(env, scene, sides)[0]:
                return name
    finally:
        env.close()
    return None


def keep_solvable(draw_one, names, what: str) -> tuple[list[Scenario], list[str]]:
    """One scene of ``draw_one(name)`` per name, redrawn until :func:`solved_by` solves it, and the log of what
    was kept and dropped (``what``: the family, for the log)."""
    suite, log = [], []
    for name in names:
        scene = draw_one(name)
        while (who := solved_by(scene)) is None:
            log.append(f"dropped a {what} scene no controller solved (goal {list(scene.goal)})")
            scene = draw_one(name)
        log.append(f"{scene.name}: solved by {who}")
        suite.append(scene)
    return suite, log


def build(stage: str, seed: int, counts: dict[str, int] | None = None) -> tuple[list[Scenario], list[str]]:
    """The suite of ``counts`` scenes per family (default :data:`COUNTS`, the held-out suites') and its log."""
    rng = np.random.default_rng([seed, 7, 2024])
    suite, log = [], []
    for kind, count in (counts or COUNTS[stage]).items():
        kept, said = keep_solvable(lambda name, kind=kind: draw(stage, kind, rng, name),
                                   [f"{kind}-{k + 1:02d}" for k in range(count)], kind)
        suite += kept
        log += said
    return suite, log


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stage", default="2d", choices=tuple(COUNTS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--kinds", nargs="+", metavar="KIND=N",
                        help="only these families, N scenes each, in this order (default: the held-out counts)")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    counts = None
    if args.kinds:
        counts = {}
        for item in args.kinds:
            kind, _, n = item.partition("=")
            if kind not in COUNTS[args.stage] or not n.isdigit() or int(n) < 1:
                parser.error(f"--kinds {item}: expected KIND=N with KIND one of {', '.join(COUNTS[args.stage])} "
                             "and N a whole number >= 1")
            counts[kind] = int(n)
    suite, log = build(args.stage, args.seed, counts)
    save_suite(suite, args.out)
    Path(args.out).with_suffix(".log").write_text("\n".join(log) + "\n")
    dropped = sum(line.startswith("dropped") for line in log)
    print(json.dumps({"scenes": len(suite), "dropped_unsolved": dropped, "out": args.out}))


if __name__ == "__main__":
    main()
