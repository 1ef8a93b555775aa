"""Demonstrations: a warm start for the high level before PPO (behaviour cloning of option sequences).

Background
----------
On the wide family (any start within the joint limits, any reachable goal) what
the high level has to get right is mostly one choice per scene: which way round
the arm goes. The macro-actions can already make it: one of five fixed option
sequences solves nearly every scene (``python -m arl.bench.bench_options``),
but PPO, starting from the default decision (the MPC alone), finds that choice
slowly and seed by seed. So before PPO starts, the high level can learn it from
demonstrations (``ppo.imitation``, :class:`arl.shared.rl.imitation.ImitationConfig`):

1. draw ``scenes`` training scenes from the run's last curriculum level (the
   training generator, the run's own seed; never a suite file);
2. run each under every sequence below, with the low level the agent is
   evaluated with (for ``ppo-smdp-mpc`` the MPC, whatever it trains on);
3. label the scene with the sequence that reached the goal in the fewest steps
   (:func:`label`; a scene no sequence solves is left out);
4. behaviour cloning: maximise eq. (5)'s ``log pi(o, a, d | s)`` of the label's
   decisions at the observations where they were taken
   (:func:`arl.shared.rl.imitation.behaviour_clone`).

========================  ====================================================================
sequence                  decisions
========================  ====================================================================
``goal``                  Move to Waypoint with parameter 0 (the goal itself), the longest
                          duration: under the hybrid, the MPC alone
``configuration++`` ...   Move to Configuration with parameter (+-1, +-1) (which way the base
                          turns, which way the elbow bends), decided again until the option ends
                          at its target, then as ``goal``
``detour-left`` ...       Move to Waypoint with a unit parameter perpendicular to the line from the
                          end effector to the goal (:func:`detour_parameter`: left, right, and in
                          3D over, under, "over" the side of world up), the longest duration,
                          decided again until the option ends at its waypoint or for
                          ``DETOUR_DECISIONS`` decisions, then as ``goal``: the way past the rim of
                          a bowl of obstacles in front of the goal (the 3D shield), where the
                          whole-arm MPC alone stops at the bowl's bottom
========================  ====================================================================

``ppo.imitation.sequences`` names the sequences a run demonstrates (default: ``goal`` and the four
configuration turns).

PPO then trains the cloned policy as it would an untrained one; the cloned
policy is the run's step-0 checkpoint. The run folder keeps what the
demonstrations found, per scene kind, and the primitive steps they ran
(``demonstrations.json``): those steps are not counted in ``total_timesteps``,
which counts PPO's.
"""

from __future__ import annotations

import multiprocessing as mp
from contextlib import nullcontext
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from tqdm.auto import tqdm
from arl.shared.control.options import (DETOUR_DECISIONS, MOVE_TO_CONFIGURATION, MOVE_TO_WAYPOINT,  # noqa: F401
                                        OptionsWrapper, detour_parameter)
from arl.shared.files import write_json
from arl.shared.rl.imitation import DETOUR_SEQUENCES, behaviour_clone
from arl.shared.runs.config import TrainConfig, training_levels
from arl.shared.runs.processes import die_with_parent
from arl.shared.runs.vector_env import options_for
from arl.shared.task.env import ArmReachEnv
from arl.shared.task.scenario import Scenario
from arl.shared.task.suites import sample_scenario

#: the fixed option sequences: None is the goal itself throughout, a pair the signs of Move to Configuration's
#: first two parameters (base turn, elbow side) before it
SEQUENCES: dict[str, tuple[float, float] | None] = {
    "goal": None, "configuration++": (1.0, 1.0), "configuration+-": (1.0, -1.0),
    "configuration-+": (-1.0, 1.0), "configuration--": (-1.0, -1.0)}
#: the detours (:func:`detour_parameter`): the side of the straight path each passes on
DETOURS: dict[str, str] = {name: name.removeprefix("detour-") for name in DETOUR_SEQUENCES}
#: the stream of the demonstration scenes beside the run's seed (the env copies draw from others)
DEMONSTRATION_STREAM = 5531
#: scenes per run of :func:`demonstrate` (one env each)
CHUNK = 10


@dataclass
class Demonstration:
    """One scene run under one fixed sequence: its outcome and the high level's (observation, decision) pairs."""

    success: bool
    collision: bool
    steps: int
    observations: np.ndarray
    decisions: np.ndarray


def run_sequence(env: OptionsWrapper, scenario: Scenario, sides: tuple[float, float] | str | None) -> Demonstration:
    """Run ``scenario`` in ``env`` (the options env with the hybrid's low level) under one fixed sequence:
    ``sides`` None (the goal), a configuration turn's signs or a detour's side (:data:`DETOURS`)."""
    dim, longest = env.unwrapped.dim, float(env.config.max_duration)
    reach = np.array([MOVE_TO_WAYPOINT, *np.zeros(dim), longest], dtype=np.float32)
    decision = reach
    obs, _ = env.reset(options={"scenario": scenario})
    if isinstance(sides, str):
        world = env.unwrapped.world
        param = detour_parameter(world.ee_position, env.unwrapped.goal, sides)
        decision = np.array([MOVE_TO_WAYPOINT, *param, longest], dtype=np.float32)
    elif sides is not None:
        param = np.zeros(dim)
        param[:2] = sides
        decision = np.array([MOVE_TO_CONFIGURATION, *param, longest], dtype=np.float32)
    observations, decisions = [], []
    while True:
        observations.append(np.asarray(obs, dtype=np.float32))
        decisions.append(decision)
        obs, _, terminated, truncated, info = env.step(decision)
        if isinstance(sides, str):
            if info["ended_by"] == "waypoint" or len(decisions) >= DETOUR_DECISIONS:
                decision = reach
        elif info["option"] != MOVE_TO_CONFIGURATION or info["ended_by"] == "configuration":
            decision = reach
        if terminated or truncated:
            return Demonstration(bool(info["is_success"]), bool(info["collision"]), int(info["primitive_steps"]),
                                 np.array(observations), np.array(decisions))


def sides_of(name: str) -> tuple[float, float] | str | None:
    """What :func:`run_sequence` runs for the sequence called ``name``."""
    return DETOURS[name] if name in DETOURS else SEQUENCES[name]


def label(demonstrations: dict[str, Demonstration]) -> str | None:
    """The scene's label: the sequence that reached the goal in the fewest steps (ties: the order they were
    run in), or None when none did."""
    solved = [name for name in demonstrations if demonstrations[name].success]
    return min(solved, key=lambda name: demonstrations[name].steps) if solved else None


def demonstration_scenes(config: TrainConfig) -> list[Scenario]:
    """``config.ppo.imitation.scenes`` scenes of the run's last training level, drawn from the run's seed."""
    rng = np.random.default_rng([config.seed, DEMONSTRATION_STREAM])
    top = training_levels(config)[-1]
    scenes = [sample_scenario(config.stage, top, rng, max_steps=config.env.max_steps or 400)
              for _ in range(config.ppo.imitation.scenes)]
    return [replace(scene, name=f"{scene.name}-{i + 1:04d}") for i, scene in enumerate(scenes)]


def _demonstrate_all(job: tuple[dict, list[Scenario]]) -> list[dict[str, Demonstration]]:
    """Every sequence on each of ``scenes``, in order, in one new env (one run of scenes)."""
    config_dict, scenes = job
    torch.set_num_threads(1)
    config = TrainConfig.from_dict(config_dict)
    env = OptionsWrapper(ArmReachEnv(config.stage, config.env), options_for(config))
    try:
        return [{name: run_sequence(env, scene, sides_of(name)) for name in config.ppo.imitation.sequences}
                for scene in scenes]
    finally:
        env.close()


def demonstrate(config: TrainConfig, scenes: list[Scenario], workers: int = 1,
                progress: bool = False) -> list[dict[str, Demonstration]]:
    """:func:`run_sequence` of every sequence on every scene, in ``workers`` processes.

    The scenes go out in runs of ``CHUNK``, each run in an env of its own, so the result does not depend
    on how many processes there are or how they are scheduled (the MPC keeps solver state from one episode
    to the next). ``progress`` shows a bar of the scenes done. A daemonic process (a pool's worker) may not
    start processes of its own, and runs them all itself.
    """
    jobs = [(config.to_dict(), scenes[i:i + CHUNK]) for i in range(0, len(scenes), CHUNK)]
    serial = workers <= 1 or len(jobs) <= 1 or mp.current_process().daemon
    pool = nullcontext() if serial else mp.get_context("fork").Pool(min(workers, len(jobs)),
                                                                     initializer=die_with_parent)
    out: list[dict[str, Demonstration]] = []
    with pool, tqdm(total=len(scenes), desc="demonstrations", unit="scene", disable=not progress,
                    leave=False) as bar:
        for share in (map if serial else pool.imap)(_demonstrate_all, jobs):
            out += share
            bar.update(len(share))
    return out


def summary(scenes: list[Scenario], demonstrations: list[dict[str, Demonstration]]) -> dict:
    """Per scene kind: scenes, what each sequence solved, the labels chosen (``demonstrations.json``)."""
    kinds: dict[str, dict] = {}
    for scene, demos in zip(scenes, demonstrations):
        row = kinds.setdefault(scene.group, {"scenes": 0, "solved": {n: 0 for n in demos}, "unsolved": 0,
                                             "labels": {n: 0 for n in demos}})
        row["scenes"] += 1
        for name in demos:
            row["solved"][name] += demos[name].success
        chosen = label(demos)
        if chosen is None:
            row["unsolved"] += 1
        else:
            row["labels"][chosen] += 1
    return kinds


def warm_start(agent, config: TrainConfig, out: Path, notify: Callable[[str], None], progress: bool = False) -> None:
    """Demonstrate, label and clone (module docstring) into ``agent``; write ``out/demonstrations.json``."""
    cfg = config.ppo.imitation
    scenes = demonstration_scenes(config)
    notify(f"demonstrations: {len(scenes)} scenes x {len(cfg.sequences)} option sequences, {config.num_envs} "
           "process(es) ...")
    demonstrations = demonstrate(config, scenes, workers=config.num_envs, progress=progress)
    labelled = [demos[name] for demos in demonstrations if (name := label(demos)) is not None]
    losses = behaviour_clone(agent, np.concatenate([d.observations for d in labelled]),
                             np.concatenate([d.decisions for d in labelled]), cfg, config.seed) if labelled else []
    steps = sum(d.steps for demos in demonstrations for d in demos.values())
    write_json(out / "demonstrations.json", {"kinds": summary(scenes, demonstrations), "primitive_steps": steps,
                                            "losses": losses}, indent=2)
    if not labelled:
        notify("demonstrations: no scene was solved by any sequence; PPO starts from the untrained policy")
        return
    notify(f"demonstrations: {len(labelled)} of {len(scenes)} scenes solved; cloned "
           f"{sum(len(d.decisions) for d in labelled)} decisions in {cfg.epochs} epochs "
           f"(loss {losses[0]:.2f} -> {losses[-1]:.2f})")
