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
* ``--spread 180``: the same draw with the obstacle's heading turned up to 180 degrees
  (``COURSE_HEADING_DEG`` of the generator, for the draw only), so it comes from any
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


def build(spread_deg: float, n: int, seed: int = SEED):
    """``n`` solvable 2D collision courses, the obstacle's heading up to ``spread_deg`` off the line, and the
    log of what was kept and dropped."""
    from arl.suites.heldout_wide import keep_solvable

    rng = np.random.default_rng(seed)
    spread, generator.COURSE_HEADING_DEG = generator.COURSE_HEADING_DEG, spread_deg
    try:
        return keep_solvable(lambda name: generator.sample_kind("2d", "collision-course", rng, name, STEPS, "wide"),
                             [f"collision-course-{i + 1:02d}" for i in range(n)], "collision-course")
    finally:
        generator.COURSE_HEADING_DEG = spread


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
