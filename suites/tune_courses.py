"""Two 2D tuning suites of short collision courses that a controller can solve.

    python -m arl.suites.tune_courses --spread 40 --out suites/tune_course_solvable_2d.json
    python -m arl.suites.tune_courses --spread 180 --out suites/tune_course_any_2d.json

``tune_course_2d.json`` holds the training generator's wide collision courses under a 100-step limit, but
only about one in five of them can be solved at all (the MPC alone, the planner and the fixed option
sequences leave most of them unsolved), so two recipes differ there by a scene or two of luck. These suites
keep only scenes that a controller solves (the same check as the wide held-out suites,
:func:`arl.suites.heldout_wide.solved_by`):

* ``--spread 40``: the training generator's own courses (:func:`arl.shared.task.suites.sample_kind`, the wide
  family, 100 steps): the obstacle comes from the goal's side, within 40 degrees of the straight line;
* ``--spread 180``: the same draw with the obstacle's heading turned up to 180 degrees, so it comes from any
  direction (a family the training generator does not draw).

What was dropped is written beside the suite (``.log``). These are tuning suites: recipes are chosen on
them, so nothing is reported from them as a result.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from arl.shared.task import suites as generator
from arl.shared.task.scenario import save_suite

STEPS = 100
SEED = 4242


def course_builder(spread_deg: float):
    """The generator's collision-course obstacle with its heading turned up to ``spread_deg`` off the line."""

    def course(f, rng):
        r, v = f.radius(rng), f.speed(rng)
        _, b, _ = generator.base_segment(f.spec)
        first = int(np.flatnonzero(np.linalg.norm(f.arm - b, axis=1) < 1e-6).max())
        j = int(rng.integers(first, f.arm.shape[0] - 1))
        aim = f.arm[j] + rng.uniform(0.2, 0.8) * (f.arm[j + 1] - f.arm[j])
        if np.linalg.norm(aim - f.start) < r + 0.1:
            return None
        heading = -generator._turned(f.u, np.radians(rng.uniform(0.0, spread_deg)), rng)
        seconds = rng.uniform(0.2, 0.5) / v
        obstacle = f.timed(aim, heading, seconds, v, r) if seconds < generator.COURSE_HIT_BY else None
        return None if obstacle is None else [obstacle]

    return course


def build(spread_deg: float, n: int, seed: int = SEED):
    """``n`` solvable 2D collision courses and the log of what was kept and dropped."""
    from arl.suites.heldout_wide import solved_by

    original = generator._BUILDERS["collision-course"]
    generator._BUILDERS["collision-course"] = course_builder(spread_deg)
    try:
        rng = np.random.default_rng(seed)
        suite, log = [], []
        while len(suite) < n:
            scene = generator.sample_kind("2d", "collision-course", rng, f"collision-course-{len(suite) + 1:02d}",
                                          STEPS, "wide")
            who = solved_by(scene)
            if who is None:
                log.append(f"dropped a scene no controller solved (goal {list(scene.goal)})")
                continue
            log.append(f"{scene.name}: solved by {who}")
            suite.append(scene)
    finally:
        generator._BUILDERS["collision-course"] = original
    return suite, log


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spread", type=float, required=True, help="largest heading off the line (degrees)")
    parser.add_argument("-n", type=int, default=40)
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    suite, log = build(args.spread, args.n, args.seed)
    save_suite(suite, args.out)
    Path(args.out).with_suffix(".log").write_text("\n".join(log) + "\n")
    print(json.dumps({"scenes": len(suite), "dropped_unsolved": sum(x.startswith("dropped") for x in log),
                      "out": args.out}))


if __name__ == "__main__":
    main()
