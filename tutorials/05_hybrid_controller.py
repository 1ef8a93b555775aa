"""Tutorial 05: the hybrid controller at work (paper section III-C), with shipped trained weights.

Run:  python tutorials/05_hybrid_controller.py [--quick] [--checkpoint PATH] [--out outputs/tutorials]

    RL policy:   global planning: picks a macro-action (option), its parameter and its duration;
    MPC module:  local precision and obstacle avoidance (eq. 7), here under every option step.

The checkpoint is the ``standard`` hybrid that ships in checkpoints/ (its record, the command
that trained it and its held-out figures are in checkpoints/README.md), so nothing trains here:
the script runs in seconds.

Steps:
1. the three options and which layer executes them (``HybridConfig.mpc_role = "filter"``);
2. a held-out blocker scene where the MPC alone stalls in front of the obstacle and the hybrid
   reaches the goal: the path coloured by the acting layer, the decisions marked;
3. a wall: the MPC alone, the trained hybrid, and a fixed option sequence (Move to
   Configuration, then Move to Waypoint) -- what the options can do, and why the learned high
   level does it only when it trained without the MPC under it;
4. the same comparison over several scenes of each kind.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
from arl.bench.bench_options import episode as fixed_sequence  # noqa: E402
from arl.shared.control.hybrid import HybridLowLevel, MPCBaselineController  # noqa: E402
from arl.shared.control.options import OPTION_NAMES, OptionsConfig, OptionsWrapper  # noqa: E402
from arl.shared.experiments.shipped import CHECKPOINT_DIR, read_record  # noqa: E402
from arl.shared.resources import suites_dir  # noqa: E402
from arl.shared.runs.agents import controller_for_agent, load_agent  # noqa: E402
from arl.shared.runs.evaluation import run_episode  # noqa: E402
from arl.shared.task.env import ArmReachEnv  # noqa: E402
from arl.shared.task.scenario import load_suite_for_stage  # noqa: E402
from arl.shared.viz.replay import save_replay  # noqa: E402
from arl.shared.viz.scenes import plot_trajectory  # noqa: E402
from expected_output import WhatYouShouldSee, compare_counts, sample  # noqa: E402

CHECKPOINT = CHECKPOINT_DIR / "standard_2d_ppo-smdp-mpc_s0.pt"
SUITE = suites_dir() / "heldout_2d.json"


def outcome(ep) -> str:
    return "success" if ep["success"] else ("collision" if ep["collided"] else "timeout")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 scenes per kind in step 4 instead of 10")
    parser.add_argument("--checkpoint", default=str(CHECKPOINT), help="a ppo-smdp-mpc checkpoint (2D)")
    parser.add_argument("--out", default="outputs/tutorials")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    see = WhatYouShouldSee()

    agent, config = load_agent(args.checkpoint)
    env = ArmReachEnv("2d", config.env)
    suite = load_suite_for_stage(SUITE, "2d")
    print(f"Step 1. The learned high level ({config.algo}, {config.total_timesteps:,} steps, preset "
          f"{config.preset}) picks one of {config.options.num_options} options:")
    for k, name in enumerate(OPTION_NAMES[:config.options.num_options]):
        print(f"  {k} {name}")
    print("  and the whole-arm MPC executes every step of it (mpc_role 'filter'): Move to Waypoint and Avoid")
    print("  Obstacle give it an end-effector reference (layer mpc-filter; the goal itself within "
          f"{config.hybrid.goal_radius} m, layer mpc-goal), Move to Configuration a joint-space target")
    print("  (layer mpc-configuration). The learned part decides WHERE to go; the MPC only ever moves the")
    print("  arm in ways that keep every link clear.")

    print("\nStep 2. A held-out blocker scene where the MPC alone stalls and the hybrid gets through.")
    found = None
    for scenario in [s for s in suite if s.group == "blocker"]:
        alone, alone_traj = run_episode(env, MPCBaselineController(2), scenario, record=True)
        if alone["success"]:
            continue
        hybrid, hybrid_traj = run_episode(env, controller_for_agent(agent, config), scenario, record=True)
        if hybrid["success"]:
            found = (scenario, alone, alone_traj, hybrid, hybrid_traj)
            break
    see.check("on a held-out blocker scene the hybrid reaches the goal where the MPC alone does not",
              found is not None, "the learned waypoints lead the MPC round the local minimum it stalls in")
    if found is not None:
        scenario, alone, alone_traj, hybrid, hybrid_traj = found
        pictures = []
        for name, ep, traj in (("mpc_alone", alone, alone_traj), ("hybrid", hybrid, hybrid_traj)):
            pictures.append(plot_trajectory(traj, out / f"05_{name}_{scenario.name}.png",
                                            title=f"{name} on {scenario.name}: {outcome(ep)} after {ep['steps']} steps"))
            replay = save_replay(traj, out / f"05_{name}_{scenario.name}.gif",
                                 title=f"{name} on {scenario.name}: {outcome(ep)}")
            print(f"  {name:9s}: {outcome(ep)} after {ep['steps']} steps, {ep['decisions']} decisions, "
                  f"layers {ep.get('layers', {})}; replay {replay}")
        options = [o for o in hybrid_traj["option"] if o is not None]
        switches = sum(1 for a, b in zip(hybrid_traj["layer"], hybrid_traj["layer"][1:]) if a != b)
        print(f"  the hybrid's steps by option: { {o: options.count(o) for o in sorted(set(options))} }; "
              f"{switches} switches of the acting layer")
        print(f"  pictures: {', '.join(map(str, pictures))}")
        see.number(f"{scenario.name}: MPC alone {outcome(alone)} ({alone['steps']} steps), hybrid "
                   f"{outcome(hybrid)} ({hybrid['steps']} steps, {hybrid['decisions']} decisions)",
                   "a reactive MPC toward the goal is pulled straight at the obstacle; a waypoint to one side is not")

    print("\nStep 3. A wall: three discs across the straight path (the first held-out wall the hybrid solves).")
    walls = [s for s in suite if s.group == "wall"]
    wall, hybrid, hybrid_traj, tried = walls[0], None, None, 0
    for scenario in walls:
        tried += 1
        hybrid, hybrid_traj = run_episode(env, controller_for_agent(agent, config), scenario, record=True)
        if hybrid["success"]:
            wall = scenario
            break
    alone, _ = run_episode(env, MPCBaselineController(2), wall)
    options_env = OptionsWrapper(ArmReachEnv("2d", config.env), OptionsConfig(low_level=HybridLowLevel()))
    fixed = fixed_sequence(options_env, wall, (-1.0, -1.0))
    chosen = [o for o, before in zip(hybrid_traj["option"], [None] + hybrid_traj["option"][:-1])
              if o is not None and o != before]
    print(f"  {wall.name} ({tried} held-out wall(s) tried)")
    print(f"  MPC alone         : {outcome(alone)} after {alone['steps']} steps")
    print(f"  trained hybrid    : {outcome(hybrid)} after {hybrid['steps']} steps; options in the order chosen: "
          f"{chosen}")
    print(f"  fixed sequence    : {'success' if fixed[0] else ('collision' if fixed[1] else 'timeout')} after "
          f"{fixed[2]} steps (Move to Configuration with parameter (-1, -1): base the other way, elbow "
          "flipped; then Move to Waypoint to the goal)")
    print("  A wall is a local minimum for every reactive controller, and an end-effector waypoint does not")
    print("  choose how the links wrap round it; a change of configuration can. This high level trained with")
    print(f"  the options' own P-control under it (hybrid.train_low_level = {config.hybrid.train_low_level!r}),")
    print("  where pushing a waypoint into a wall ends in a crash; trained with the MPC in the loop, the arm almost never")
    print("  collides, PPO settles for waypoints and solves few of the held-out walls (checkpoints/README.md).")
    see.check(f"{wall.name}: the trained hybrid gets round a wall the MPC alone cannot pass",
              hybrid["success"] and not alone["success"],
              "the high level changes the arm's configuration (option 2), then the MPC finishes the reach")

    per_kind = 3 if args.quick else 10
    kinds = ("blocker", "wall")
    print(f"\nStep 4. The three on the first {per_kind} held-out scenes of each of {', '.join(kinds)}.")
    counts = {name: {k: 0 for k in kinds} for name in ("mpc", "hybrid", "fixed")}
    for kind in kinds:
        for scenario in [s for s in suite if s.group == kind][:per_kind]:
            counts["mpc"][kind] += run_episode(env, MPCBaselineController(2), scenario)[0]["success"]
            counts["hybrid"][kind] += run_episode(env, controller_for_agent(agent, config), scenario)[0]["success"]
            counts["fixed"][kind] += fixed_sequence(options_env, scenario, (-1.0, -1.0))[0]
    for kind in kinds:
        print(f"  {kind:8s} MPC alone {counts['mpc'][kind]}/{per_kind}   hybrid {counts['hybrid'][kind]}/{per_kind}"
              f"   fixed sequence {counts['fixed'][kind]}/{per_kind}")
    n = per_kind * len(kinds)
    total = {name: sum(c.values()) for name, c in counts.items()}
    see.number(f"MPC alone {sample(total['mpc'], n)}", "its local minima: in front of a blocker, at a wall")
    see.number(compare_counts("hybrid", total["hybrid"], "MPC alone", total["mpc"], n),
               "what the learned high level adds on these kinds (checkpoints/README.md: the whole held-out suite)")
    see.check("the fixed configuration sequence gets round more of these scenes than the MPC alone",
              total["fixed"] > total["mpc"], "the options can solve what the reactive layer cannot")
    walls = [e["success"] for name, e in read_record(CHECKPOINT.with_suffix(".json"))["episodes"].items()
             if name.startswith("wall-")]
    see.number(compare_counts("trained hybrid", counts["hybrid"]["wall"], "fixed sequence", counts["fixed"]["wall"],
                              per_kind) + " on walls",
               "how much of what Move to Configuration can do the learned policy uses (on the whole held-out "
               f"suite the shipped seed solves {sum(walls)} of {len(walls)} walls: its record, "
               f"{CHECKPOINT.with_suffix('.json').relative_to(CHECKPOINT.parents[1])})")
    see.noise(f"{per_kind} scenes per kind: one episode = {100 / per_kind:.3g} % of a kind; one checkpoint (seed 0)")
    see.exercise("the scenes: the shipped hybrid on the whole held-out suite.",
                 "about 90 % success, blockers and walls far above the MPC alone, a collision or two among "
                 "the three moving obstacles.",
                 f"arl evaluate --controller ppo-smdp-mpc --checkpoint {CHECKPOINT.relative_to(CHECKPOINT.parents[1])} "
                 "--suite suites/heldout_2d.json",
                 "with `arl evaluate --controller mpc --suite suites/heldout_2d.json` kind by kind.")
    see.exercise("the sample: all 10 held-out scenes of each kind in step 4 (no --quick).",
                 "the fixed sequence well above the MPC alone on blockers; on walls one fixed side is not enough.",
                 "python tutorials/05_hybrid_controller.py",
                 "with `python -m arl.bench.bench_options --stage 2d` (every side, and the best per scene).")
    see.exercise("what the high level trains on: the MPC in the training loop (hybrid.train_low_level=mpc).",
                 "far fewer walls than the shipped hybrid: nothing collides, so a waypoint against the wall only "
                 "costs time.",
                 "arl train --algo ppo-smdp-mpc --preset standard --set hybrid.train_low_level=mpc "
                 "--out runs/ex05_mpc_loop",
                 "arl evaluate --controller ppo-smdp-mpc --checkpoint runs/ex05_mpc_loop --suite "
                 "suites/heldout_2d.json, the wall row, with exercise 1's.")
    see.show()


if __name__ == "__main__":
    main()
