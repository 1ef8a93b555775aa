"""The trained weights that ship with the toolkit (``checkpoints/``), and the check that they reproduce.

Background
----------
A shipped checkpoint's deterministic policy, run on a held-out suite, is a
closed loop of policy, MPC (OSQP) and simulator. Floating-point results can
differ in their last bits between CPU families (vectorised kernels in BLAS,
the simulators and the solver), and a closed loop amplifies a last-bit
difference into a different trajectory: a few steps more or fewer, and now
and then another outcome. So a record states what holds everywhere and what
holds bit for bit only on the machine that made it.

The record
----------
Each ``checkpoints/<name>.pt`` has ``<name>.json`` beside it (:func:`record`):

* ``command``: the ``arl train`` command that trains these weights, derived
  from the config saved in the checkpoint (:func:`train_command`);
* ``machine`` and ``code``: the fingerprints of the machine and code that
  made the record (:mod:`arl.shared.runs.provenance`);
* ``episodes``: success, collision and steps of every scenario of the whole
  held-out suite named by ``suite``, and under ``perturbed`` the outcome and
  steps under ``PERTURBATIONS`` start poses moved by ``PERTURBATION_RAD`` per
  joint (random signs);
  ``stable`` says the outcome never changed and the steps stayed within the
  tolerance;
* ``aggregate``: the whole suite's success and collision rates;
* ``slice``: the first ``PER_KIND`` stable scenarios of each kind;
* ``tolerance``: how far a machine with another fingerprint may drift.

The check
---------
:func:`check` compares a fresh evaluation with the record and returns the
differences (empty: it reproduces). On the slice, outcomes must match
exactly everywhere; steps must match exactly where the machine fingerprint
matches (:func:`arl.shared.runs.provenance.same_machine`), else within
``max(STEPS_ABSOLUTE, STEPS_RELATIVE x steps)``. Over the whole suite, where
the fingerprint matches every scenario must match exactly; elsewhere the
success and collision counts must be within ``aggregate_episodes`` episodes
of the record's: at least ``AGGREGATE_EPISODES``, more when the record found
more outcome-unstable scenarios.

Re-record every shipped checkpoint (after new weights, or after a change
that moves the numbers on purpose) with one command::

    python -m arl.shared.experiments.shipped --record

and check them all, whole suites included, with ``--check``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from arl.shared.errors import ToolkitError
from arl.shared.resources import checkpoints_dir
from arl.shared.runs.provenance import (
    code_fingerprint,
    describe_machine,
    machine_differences,
    machine_fingerprint,
    same_machine,
)

#: where the shipped checkpoints live (``checkpoints/`` in the repository, ``arl.checkpoints`` installed)
CHECKPOINT_DIR = checkpoints_dir()
#: stable scenarios per scene kind in the reproduction slice
PER_KIND = 2
#: perturbed start poses a scenario's outcome must survive to be called stable
PERTURBATIONS = 4
#: how far the stability probe moves each start joint angle (radians, random signs). One ulp is not
#: enough: the first decisions see the state through a float32 observation and an OSQP solve to 1e-3,
#: which absorb it, and the episodes come out bit-identical; 1e-9 rad (a nanometre at a metre's reach)
#: is the smallest scale at which the 3D closed loop measurably diverges, as it does on another CPU
PERTURBATION_RAD = 1e-9
#: steps tolerance on a machine with another fingerprint: max(absolute, relative x recorded steps)
STEPS_ABSOLUTE = 5
STEPS_RELATIVE = 0.10
#: the least whole-suite drift (in episodes of success or collision count) allowed on another machine
AGGREGATE_EPISODES = 3


# -- running the episodes ---------------------------------------------------------------------------
def perturb_start_pose(scenario, noise: float | str, seed: int):
    """``scenario`` with every start joint angle moved by ``noise`` (signs drawn from ``seed``).

    ``noise``: radians, or ``"ulp"`` for one unit in the last place of each
    angle. A test hook and the record's stability probe: it stands in for the
    rounding differences between CPU families by feeding a tiny difference in
    at the start of the closed loop.
    """
    resolved = scenario.resolved()
    q = np.asarray(resolved.start_joints, dtype=float)
    signs = np.random.default_rng(seed).choice((-1.0, 1.0), size=q.shape)
    moved = np.nextafter(q, q + signs * np.inf) if noise == "ulp" else q + signs * float(noise)
    return replace(resolved, start_joints=tuple(float(x) for x in moved))


def suite_of(record_data: dict[str, Any]) -> Path:
    """The held-out suite a record names (``suites/heldout_2d.json``), found through the package."""
    from arl.shared.resources import suites_dir

    return suites_dir() / Path(record_data["suite"]).name


def reproduce(checkpoint: str | Path, suite_path: str | Path, start_pose_noise: float | str | None = None,
              perturbation_seed: int = 0) -> dict[str, dict[str, Any]]:
    """Evaluate the checkpoint's deterministic policy on the whole suite, in its order:
    ``{scenario: {success, collided, steps}}``.

    Always the whole suite in order: one controller and env run every episode,
    and what an episode leaves in them (the MPC solver's internal state) reaches
    the next one in the last bits, so an episode run on its own can take a step
    or two more or fewer than inside the suite. ``start_pose_noise`` (a test
    hook, None in normal use): move every start joint angle by that many
    radians, or by one ulp (``"ulp"``), signs drawn from ``perturbation_seed``
    and the scenario's place in the suite (:func:`perturb_start_pose`), to stand
    in for another machine's rounding.
    """
    from arl.shared.runs.agents import controller_for_agent, load_agent
    from arl.shared.runs.evaluation import evaluate
    from arl.shared.task.scenario import load_suite_for_stage

    agent, config = load_agent(checkpoint)
    suite = load_suite_for_stage(suite_path, config.stage)
    if start_pose_noise is not None:
        suite = [perturb_start_pose(s, start_pose_noise, perturbation_seed + i) for i, s in enumerate(suite)]
    results = evaluate(controller_for_agent(agent, config), suite, config.env, config.stage)
    return {e["scenario"]: {"success": bool(e["success"]), "collided": bool(e["collided"]), "steps": int(e["steps"])}
            for e in results["episodes"]}


def aggregate(episodes: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Success and collision counts and rates over a set of episodes."""
    n = len(episodes)
    wins = sum(e["success"] for e in episodes.values())
    crashes = sum(e["collided"] for e in episodes.values())
    return {"episodes": n, "successes": wins, "collisions": crashes,
            "success_rate": wins / n if n else None, "collision_rate": crashes / n if n else None}


def steps_tolerance(steps: int) -> int:
    """How many steps an episode may drift on a machine with another fingerprint."""
    return max(STEPS_ABSOLUTE, int(round(STEPS_RELATIVE * steps)))


def _outcome(e: dict[str, Any]) -> str:
    return "success" if e["success"] else ("collision" if e["collided"] else "timeout")


# -- the command that trained it ------------------------------------------------------------------
def _leaves(data: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(data, dict):
        out: dict[str, Any] = {}
        for key, value in data.items():
            out.update(_leaves(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: data}


def train_command(config) -> str:
    """The ``arl train`` command whose resolved config is ``config``: its preset, algo, stage, seed, vector
    mode, and a ``--set`` for every field that differs from the preset."""
    from arl.shared.config import config_to_dict
    from arl.shared.runs.config import PRESETS, make_preset

    if config.preset not in PRESETS:
        raise ToolkitError(f"the checkpoint's config names no preset ({config.preset!r}); its command "
                           "cannot be derived")
    base = make_preset(config.preset, config.algo, config.stage, seed=config.seed, vector=config.vector)
    words = ["arl", "train", "--algo", config.algo, "--preset", config.preset]
    if config.stage != "2d":
        words += ["--stage", config.stage]
    words += ["--seed", str(config.seed), "--vector", config.vector]
    if config.total_timesteps != base.total_timesteps:
        words += ["--timesteps", str(config.total_timesteps)]
        base = replace(base, total_timesteps=config.total_timesteps)
    wanted, given = _leaves(config_to_dict(config)), _leaves(config_to_dict(base))
    changed = [f"{k}={json.dumps(v, separators=(',', ':'))}" for k, v in wanted.items() if given.get(k) != v]
    if changed:
        words += ["--set", *changed]
    return " ".join(words)


# -- recording ------------------------------------------------------------------------------------
def with_stability(base: dict[str, dict[str, Any]], trials: list[dict[str, dict[str, Any]]]) -> dict[str, Any]:
    """Each episode of ``base`` with ``perturbed`` (its outcome and steps in each trial) and ``stable``:
    the same outcome in every trial, and steps within :func:`steps_tolerance`."""
    episodes: dict[str, Any] = {}
    for name, e in base.items():
        seen = [t[name] for t in trials]
        stable = all(_outcome(t) == _outcome(e) and abs(t["steps"] - e["steps"]) <= steps_tolerance(e["steps"])
                     for t in seen)
        episodes[name] = {**e, "stable": stable, "perturbed": [[_outcome(t), t["steps"]] for t in seen]}
    return episodes


def choose_slice(order: list[tuple[str, str]], episodes: dict[str, Any], per_kind: int = PER_KIND) -> list[str]:
    """The first ``per_kind`` stable scenarios of each kind, in suite order (``order``: (name, kind) pairs)."""
    taken: dict[str, int] = {}
    chosen = []
    for name, kind in order:
        if episodes[name]["stable"] and taken.get(kind, 0) < per_kind:
            taken[kind] = taken.get(kind, 0) + 1
            chosen.append(name)
    return chosen


def record(checkpoint: str | Path, suite_path: str | Path, perturbations: int = PERTURBATIONS,
           per_kind: int = PER_KIND) -> dict[str, Any]:
    """The record of a checkpoint on the whole suite (see the module docstring); not written."""
    from arl.shared.runs.agents import load_agent
    from arl.shared.task.scenario import load_suite_for_stage

    checkpoint = Path(checkpoint)
    if not checkpoint.is_file():
        raise ToolkitError(f"{checkpoint}: no such checkpoint file")
    _, config = load_agent(checkpoint)
    suite = load_suite_for_stage(suite_path, config.stage)
    base = reproduce(checkpoint, suite_path)
    trials = [reproduce(checkpoint, suite_path, start_pose_noise=PERTURBATION_RAD, perturbation_seed=1000 * (k + 1))
              for k in range(perturbations)]
    episodes = with_stability(base, trials)
    chosen = choose_slice([(s.name, s.group) for s in suite], episodes, per_kind)
    unstable = sum(not e["stable"] for e in episodes.values())
    return {
        "checkpoint": checkpoint.name,
        "command": train_command(config),
        "suite": f"suites/{Path(suite_path).name}",
        "machine": machine_fingerprint(),
        "code": code_fingerprint(),
        "perturbation": {"trials": perturbations, "radians": PERTURBATION_RAD,
                         "how": "every start joint angle moved by this many radians, random signs, seeded per "
                                "trial and scenario (perturbation_seed 1000, 2000, ...)"},
        "tolerance": {"steps_absolute": STEPS_ABSOLUTE, "steps_relative": STEPS_RELATIVE,
                      "aggregate_episodes": max(AGGREGATE_EPISODES, unstable)},
        "aggregate": aggregate(base),
        "unstable": [n for n, e in episodes.items() if not e["stable"]],
        "slice": chosen,
        "episodes": episodes,
    }


def write_record(checkpoint: str | Path, suite_path: str | Path | None = None) -> Path:
    """Record ``checkpoint`` on its suite (the one in its existing record, else its stage's held-out suite)."""
    checkpoint = Path(checkpoint)
    out = checkpoint.with_suffix(".json")
    if suite_path is None:
        try:  # the suite the record names already, whatever else its layout holds
            suite_path = suite_of({"suite": json.loads(out.read_text())["suite"]})
        except (OSError, ValueError, KeyError, TypeError):
            from arl.shared.resources import suites_dir
            from arl.shared.runs.agents import load_agent

            suite_path = suites_dir() / f"heldout_{load_agent(checkpoint)[1].stage}.json"
    data = record(checkpoint, suite_path)
    tmp = out.with_name(f".{out.name}.partial")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(out)
    return out


def read_record(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ToolkitError(f"{path}: cannot read the record ({err})") from None
    for key in ("suite", "machine", "tolerance", "aggregate", "slice", "episodes"):
        if key not in data:
            raise ToolkitError(f"{path}: the record has no {key!r} (re-record it: "
                               "python -m arl.shared.experiments.shipped --record)")
    return data


# -- checking -------------------------------------------------------------------------------------
def check(record_data: dict[str, Any], observed: dict[str, dict[str, Any]],
          machine: dict[str, Any] | None = None) -> list[str]:
    """What in ``observed`` (a :func:`reproduce` result on the record's suite) disagrees with the record.

    Empty when it reproduces. On the record's machine (``machine``, default:
    this one's fingerprint, equal to the record's) every scenario must match
    exactly; elsewhere the slice's outcomes exactly and its steps within the
    tolerance, and the whole suite's success and collision counts within
    ``aggregate_episodes`` of the record's.
    """
    machine = machine if machine is not None else machine_fingerprint()
    exact = same_machine(record_data["machine"], machine)
    episodes, tol = record_data["episodes"], record_data["tolerance"]
    missing = [n for n in episodes if n not in observed]
    if missing:
        return [f"not evaluated: {', '.join(missing)} (the check needs the whole suite)"]
    problems = []
    for name in (list(episodes) if exact else record_data["slice"]):
        want, got = episodes[name], observed[name]
        if _outcome(got) != _outcome(want):
            problems.append(f"{name}: {_outcome(got)} where the record has {_outcome(want)}")
            continue
        allowed = 0 if exact else max(tol["steps_absolute"], int(round(tol["steps_relative"] * want["steps"])))
        if abs(got["steps"] - want["steps"]) > allowed:
            how = "exactly, on the record's machine" if exact else f"within {allowed}"
            problems.append(f"{name}: {got['steps']} steps where the record has {want['steps']} ({how})")
    got, want = aggregate({n: observed[n] for n in episodes}), record_data["aggregate"]
    allowed = 0 if exact else tol["aggregate_episodes"]
    for key in ("successes", "collisions"):
        if abs(got[key] - want[key]) > allowed:
            problems.append(f"whole suite: {got[key]} {key} of {got['episodes']} where the record has "
                            f"{want[key]} (within {allowed})")
    return problems


def shipped() -> list[Path]:
    """The shipped checkpoint files."""
    return sorted(CHECKPOINT_DIR.glob("*.pt"))


# -- the command ----------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    """``python -m arl.shared.experiments.shipped --record | --check [NAME ...]``."""
    parser = argparse.ArgumentParser(prog="python -m arl.shared.experiments.shipped",
                                     description="Record the shipped checkpoints' reproduction records, or check them.")
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--record", action="store_true", help="evaluate and write <name>.json beside each checkpoint")
    what.add_argument("--check", action="store_true", help="evaluate the whole suites and compare with the records")
    parser.add_argument("names", nargs="*", metavar="NAME", help="checkpoints by name (default: every shipped one)")
    args = parser.parse_args(argv)
    try:
        paths = shipped()
        if args.names:
            by_name = {p.stem: p for p in paths}
            unknown = [n for n in args.names if n.removesuffix(".pt") not in by_name]
            if unknown:
                raise ToolkitError(f"no shipped checkpoint {', '.join(unknown)}; shipped: {', '.join(by_name)}")
            paths = [by_name[n.removesuffix(".pt")] for n in args.names]
        failed = False
        for path in paths:
            if args.record:
                out = write_record(path)
                data = read_record(out)
                agg = data["aggregate"]
                print(f"{path.name}: {agg['successes']}/{agg['episodes']} successes, {agg['collisions']} collisions; "
                      f"{len(data['unstable'])} unstable under perturbed start poses; slice of {len(data['slice'])} "
                      f"stable scenarios -> {out}")
            else:
                data = read_record(path.with_suffix(".json"))
                problems = check(data, reproduce(path, suite_of(data)))
                same = same_machine(data["machine"], machine_fingerprint())
                where = "the record's machine: exact" if same else (
                    "another machine (" + ", ".join(machine_differences(data["machine"], machine_fingerprint()))
                    + " differ): within tolerance")
                print(f"{path.name}: {'reproduces' if not problems else 'DIFFERS'} ({where})")
                for p in problems:
                    print(f"  {p}")
                failed |= bool(problems)
        if args.record:
            print(f"recorded on {describe_machine(machine_fingerprint())}")
        return 1 if failed else 0
    except ToolkitError as err:
        print(f"arl: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
