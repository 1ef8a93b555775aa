"""Evaluation of any controller on a scenario suite, with the paper's metrics (section VI).

Per episode: success, collision, return, steps, final goal distance, minimum
clearance, high-level decisions. Summaries (over all episodes and per group,
a group being the scenario name without its trailing ``-NN``):

* ``success_rate`` -- fraction of episodes that reached the goal (paper);
* ``average_reward`` -- mean episode return (paper);
* ``episode_length`` -- mean control steps per episode (paper);
* ``goal_distance_unsuccessful`` -- mean final goal distance of failed episodes (paper);
* ``collision_rate`` and ``mean_min_clearance`` -- safety, added by this toolkit;
* ``decisions_per_episode`` -- how often the controller decided (SMDP fewer).

Each episode resets with the scenario's own seed, so the same controller,
suite and seed give the same numbers.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from arl.shared.files import safe_name, write_json
from arl.shared.task.env import ArmReachEnv, EnvConfig
from arl.shared.task.scenario import Scenario

if TYPE_CHECKING:  # matplotlib loads only when a replay is drawn
    from arl.shared.viz.replay import ReplayOptions


def is_mpc_layer(layer: str | None) -> bool:
    """True for the MPC's layers ("mpc", "mpc-goal", "mpc-avoid", ...): their steps carry its predicted path."""
    return layer is not None and str(layer).startswith("mpc")


def controller_mpc(controller):
    """The :class:`~arl.shared.control.hybrid.EnvMPC` behind a controller, or None.

    The ``mpc`` baseline has its own (``controller.env_mpc``); ``ppo-smdp-mpc``
    has one in its options' hybrid low level (``controller.executor.config.low_level.env_mpc``).
    Read defensively: any controller may have neither.
    """
    mpc = getattr(controller, "env_mpc", None)
    if mpc is None:
        config = getattr(getattr(controller, "executor", None), "config", None)
        mpc = getattr(getattr(config, "low_level", None), "env_mpc", None)
    return mpc


class TrajectoryRecorder:
    """Collects what :func:`arl.shared.viz.scenes.plot_trajectory` and :mod:`arl.shared.viz.replay` draw.

    Two kinds of entries, kept aligned by step index ``t``:

    * states, ``T + 1`` of them (after reset, then after every step), recorded by
      :meth:`record`: ``links`` (k, dim), ``ee``, ``obstacles`` (n, dim),
      ``joints``, ``clearance`` (m, ``inf`` without obstacles), ``goal_distance``, ``collision``;
    * decisions, ``T`` of them (what the controller did in state ``t``), recorded
      by :meth:`record_action` after ``controller.act``: ``layer`` (which layer
      acted: "option", "mpc-goal", "mpc-avoid", "mpc", "policy" or None),
      ``option`` (the running macro-action's name or None), ``waypoint`` (its
      target, NaN without one), ``duration`` and ``remaining`` (chosen steps and
      the steps left including this one, 0 without an option), ``decision``
      (a new macro-action began here) and ``predicted`` (the MPC's planned
      end-effector positions (H+1, dim) when the MPC acted this step, else None).
    """

    def __init__(self, env: ArmReachEnv, controller=None):
        self.env = env
        self.controller = controller
        self.data: dict[str, list] = {"links": [], "ee": [], "obstacles": [], "joints": [], "clearance": [],
                                      "goal_distance": [], "collision": []}
        self.actions: dict[str, list] = {"layer": [], "option": [], "waypoint": [], "duration": [],
                                         "remaining": [], "decision": [], "predicted": []}
        self._decisions = 0

    def record(self, info: dict | None = None) -> None:
        """Record the current state (``info`` from reset/step supplies clearance and collision).

        The simulator's true state, also under a perturbation (where the controllers read a sensed view).
        """
        world, info = self.env.simulator, info or {}
        self.data["links"].append(world.link_points())
        self.data["ee"].append(world.ee_position)
        self.data["obstacles"].append(world.obstacles.positions)
        self.data["joints"].append(world.joint_positions)
        self.data["clearance"].append(float(info.get("clearance", world.clearance())))
        self.data["goal_distance"].append(float(info.get("goal_distance", np.nan)))
        self.data["collision"].append(bool(info.get("collision", False)))

    def record_action(self, controller=None) -> None:
        """Record what ``controller`` did in the current state, right after its ``act``."""
        controller = controller if controller is not None else self.controller
        dim = self.env.dim
        layer = getattr(controller, "layer", None)
        executor = getattr(controller, "executor", None)
        option, waypoint, duration, remaining = None, np.full(dim, np.nan), 0, 0
        if executor is not None:
            from arl.shared.control.options import OPTION_NAMES

            index = int(getattr(executor, "option", 0))
            option = OPTION_NAMES[index] if 0 <= index < len(OPTION_NAMES) else str(index)
            waypoint = np.asarray(getattr(executor, "waypoint", waypoint), dtype=float).copy()
            duration = int(getattr(executor, "duration", 0))
            # act() counts the step it is about to take only at the next act(): steps is the count before it
            remaining = max(duration - int(getattr(executor, "steps", 0)), 0)
        decisions = int(getattr(controller, "decisions", 0))
        predicted = None
        if is_mpc_layer(layer):
            plan = getattr(getattr(controller_mpc(controller), "last", None), "predicted", None)
            if plan is not None:
                plan = np.array(plan, dtype=float)
                predicted = plan if plan.ndim == 2 and plan.shape[1] == dim else None
        self.actions["layer"].append(None if layer is None else str(layer))
        self.actions["option"].append(option)
        self.actions["waypoint"].append(waypoint)
        self.actions["duration"].append(duration)
        self.actions["remaining"].append(remaining)
        self.actions["decision"].append(executor is not None and decisions > self._decisions)
        self.actions["predicted"].append(predicted)
        self._decisions = decisions

    def result(self) -> dict[str, Any]:
        """The recorded episode: the arrays above plus ``radii``, ``goal``, ``low``, ``high`` and
        ``dim``, ``stage``, ``link_radius``, ``ee_radius``, ``delta_goal``, ``dt`` (control period, s), ``scenario``, ``controller``."""
        env = self.env
        arrays = {k: np.asarray(v) for k, v in self.data.items()}
        actions = {k: v for k, v in self.actions.items()}
        actions["waypoint"] = np.asarray(actions["waypoint"], dtype=float).reshape(-1, env.dim)
        for key in ("duration", "remaining"):
            actions[key] = np.asarray(actions[key], dtype=int)
        actions["decision"] = np.asarray(actions["decision"], dtype=bool)
        return {**arrays, **actions,
                "radii": env.simulator.obstacles.radii, "goal": env.goal,
                "low": env.scenario.workspace_low, "high": env.scenario.workspace_high,
                "dim": env.dim, "stage": env.stage.name, "link_radius": float(env.stage.link_radius),
                "ee_radius": None if env.stage.ee_radius is None else float(env.stage.ee_radius),
                "delta_goal": float(env.config.delta_goal), "dt": float(env.world.control_period),
                "scenario": env.scenario.name, "controller": getattr(self.controller, "name", "")}


def run_episode(env: ArmReachEnv, controller, scenario: Scenario, record: bool = False,
                step_hook: Callable[[dict], None] | None = None) -> tuple[dict[str, Any], dict | None]:
    """Run one episode of ``scenario``; returns its record and, if asked, its trajectory
    (:meth:`TrajectoryRecorder.result`)."""
    obs, info = env.reset(seed=scenario.seed, options={"scenario": scenario})
    controller.reset(env)
    recorder = TrajectoryRecorder(env, controller) if record else None
    if recorder:
        recorder.record(info)
    total, min_clearance, collided, success = 0.0, info["clearance"], False, False
    terminated = truncated = False
    layers: dict[str, int] = {}
    while not (terminated or truncated):
        action = controller.act(obs, info)
        layer = getattr(controller, "layer", None)  # which control layer acted (hybrid, MPC)
        if layer is not None:
            layers[layer] = layers.get(layer, 0) + 1
        if recorder:
            recorder.record_action()
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        min_clearance = min(min_clearance, info["clearance"])
        collided |= info["collision"]
        success |= info["is_success"]
        if recorder:
            recorder.record(info)
        if step_hook:
            step_hook(info)
    episode = {
        "scenario": scenario.name, "group": scenario.group, "success": bool(success),
        "collided": bool(collided), "return": float(total), "steps": int(info["steps"]),
        "final_goal_distance": float(info["goal_distance"]),
        "min_clearance": float(min_clearance) if np.isfinite(min_clearance) else None,
        "decisions": int(getattr(controller, "decisions", info["steps"])),
    }
    if layers:
        episode["layers"] = layers
    trajectory = None
    if recorder:
        trajectory = recorder.result()
        trajectory["outcome"] = outcome_of(episode)
    return episode, trajectory


def outcome_of(episode: dict[str, Any]) -> str:
    """``"success"``, ``"collision"`` or ``"timeout"``."""
    return "success" if episode["success"] else ("collision" if episode["collided"] else "timeout")


def summarize(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """The paper's four metrics plus collision rate, clearance and decisions."""
    if not episodes:
        return {"episodes": 0}
    failed = [e["final_goal_distance"] for e in episodes if not e["success"]]
    clear = [e["min_clearance"] for e in episodes if e["min_clearance"] is not None]
    return {
        "episodes": len(episodes),
        "success_rate": float(np.mean([e["success"] for e in episodes])),
        "average_reward": float(np.mean([e["return"] for e in episodes])),
        "episode_length": float(np.mean([e["steps"] for e in episodes])),
        "goal_distance_unsuccessful": float(np.mean(failed)) if failed else None,
        "collision_rate": float(np.mean([e["collided"] for e in episodes])),
        "mean_min_clearance": float(np.mean(clear)) if clear else None,
        "decisions_per_episode": float(np.mean([e["decisions"] for e in episodes])),
    }


def evaluate(controller, scenarios: list[Scenario], env_config: EnvConfig | None = None,
             stage: str | None = None, record_dir: str | Path | None = None,
             progress: Callable[[int], None] | None = None, env: ArmReachEnv | None = None, *,
             replay: ReplayOptions | None = None, render_mode: str | None = None, source: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run ``controller`` once on every scenario; returns ``{summary, groups, episodes}``.

    ``record_dir`` saves, per episode ``i``, the trajectory picture ``iii_<scenario>.png``
    (the name made safe by :func:`arl.shared.files.safe_name`)
    and beside it its replay ``iii_<scenario>.gif`` (or ``.mp4``), drawn with ``replay``
    (:class:`arl.shared.viz.replay.ReplayOptions`; its ``format="none"`` keeps the PNGs only).
    ``render_mode="human"`` shows 3D episodes in PyBullet's GUI as they run.
    ``source`` (what built the controller: ``controller``, ``checkpoint``, ...) is kept
    under ``results["source"]`` with the stage, the env config and the scenarios, so
    that ``arl replay`` can run any of these episodes again; without it the results
    hold exactly the three keys above. ``progress(i)`` is called after episode i.
    """
    stage = stage or scenarios[0].stage
    own_env = env is None
    env = env or ArmReachEnv(stage=stage, config=env_config or EnvConfig(), render_mode=render_mode)
    if hasattr(controller, "reset_diagnostics"):
        controller.reset_diagnostics()
    episodes = []
    name = getattr(controller, "name", "")
    for i, scenario in enumerate(scenarios):
        episode, trajectory = run_episode(env, controller, scenario, record=record_dir is not None)
        episodes.append(episode)
        if trajectory is not None:
            from arl.shared.viz.replay import ReplayOptions, save_replay
            from arl.shared.viz.scenes import plot_trajectory

            # the scenario's name made safe: "../../x" or 300 characters stay one file inside record_dir
            stem = f"{i:03d}_{safe_name(scenario.name)}"
            plot_trajectory(trajectory, Path(record_dir) / f"{stem}.png",
                            title=f"{name} on {scenario.name}: {trajectory['outcome']}, "
                                  f"{episode['steps']} steps, return {episode['return']:.1f}")
            options = replay or ReplayOptions()
            if options.format != "none":
                save_replay(trajectory, Path(record_dir) / f"{stem}.{options.resolved_format()}", options,
                            title=f"{name} on {scenario.name}")
        if progress:
            progress(i)
    if own_env:
        env.close()
    groups = defaultdict(list)
    for e in episodes:
        groups[e["group"]].append(e)
    summary = summarize(episodes)
    if hasattr(controller, "diagnostics"):  # e.g. mpc_steps, mpc_solve_ms_median, mpc_fallbacks
        summary.update(controller.diagnostics())
    results = {"summary": summary,
               "groups": {g: summarize(es) for g, es in groups.items()},
               "episodes": episodes}
    if source is not None:
        results["source"] = {"controller": name, **source, "stage": stage, "env_config": env.config.to_dict(),
                             "scenarios": [s.to_dict() for s in scenarios]}
    return results


def format_summary_table(results: dict[str, Any], title: str = "") -> str:
    """A fixed-width text table of the overall and per-group summaries."""
    cols = [("success_rate", "success", "{:.2f}"), ("average_reward", "avg reward", "{:.1f}"),
            ("episode_length", "length", "{:.1f}"), ("goal_distance_unsuccessful", "fail dist", "{:.3f}"),
            ("collision_rate", "collisions", "{:.2f}"), ("mean_min_clearance", "min clear", "{:.3f}"),
            ("decisions_per_episode", "decisions", "{:.1f}")]
    rows = [("all", results["summary"])] + sorted(results["groups"].items())
    head = f"{'group':<10} {'n':>4} " + " ".join(f"{h:>10}" for _, h, _ in cols)
    lines = [title, head, "-" * len(head)] if title else [head, "-" * len(head)]
    for name, s in rows:
        vals = " ".join(f"{(f.format(s[k]) if s.get(k) is not None else '-'):>10}" for k, _, f in cols)
        lines.append(f"{name:<10} {s['episodes']:>4} {vals}")
    summary = results["summary"]
    if summary.get("mpc_steps"):  # the MPC's own counters (arl.shared.control.hybrid.EnvMPC.diagnostics)
        median = summary.get("mpc_solve_ms_median")
        lines.append(f"MPC: {summary['mpc_steps']} solves, median {'-' if median is None else f'{median:.2f}'} ms, "
                     f"{summary.get('mpc_fallbacks', 0)} braking fallbacks (failed QP)")
    return "\n".join(lines)


def save_results(results: dict[str, Any], path: str | Path) -> Path:
    """Write ``results`` as JSON, atomically; a non-finite number is written ``null``, never a bare NaN."""
    return write_json(path, results)
