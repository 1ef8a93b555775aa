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

import json
from collections import defaultdict
from pathlib import Path
from typing import Any, Callable

import numpy as np

from shared.task.env import ArmReachEnv, EnvConfig
from shared.task.scenario import Scenario


class TrajectoryRecorder:
    """Collects what :func:`shared.viz.scenes.plot_trajectory` draws, one entry per control step."""

    def __init__(self, env: ArmReachEnv):
        self.env = env
        self.data: dict[str, list] = {"links": [], "ee": [], "obstacles": []}

    def record(self) -> None:
        world = self.env.world
        self.data["links"].append(world.link_points())
        self.data["ee"].append(world.ee_position)
        self.data["obstacles"].append(world.obstacles.positions)

    def result(self) -> dict[str, Any]:
        env = self.env
        return {**{k: np.asarray(v) for k, v in self.data.items()},
                "radii": env.world.obstacles.radii, "goal": env.goal,
                "low": env.scenario.workspace_low, "high": env.scenario.workspace_high}


def run_episode(env: ArmReachEnv, controller, scenario: Scenario, record: bool = False,
                step_hook: Callable[[dict], None] | None = None) -> tuple[dict[str, Any], dict | None]:
    """Run one episode of ``scenario``; returns its record and, if asked, its trajectory."""
    obs, info = env.reset(seed=scenario.seed, options={"scenario": scenario})
    controller.reset(env)
    recorder = TrajectoryRecorder(env) if record else None
    if recorder:
        recorder.record()
    total, min_clearance, collided, success = 0.0, info["clearance"], False, False
    terminated = truncated = False
    layers: dict[str, int] = {}
    while not (terminated or truncated):
        action = controller.act(obs, info)
        layer = getattr(controller, "layer", None)  # which control layer acted (hybrid, MPC)
        if layer is not None:
            layers[layer] = layers.get(layer, 0) + 1
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        min_clearance = min(min_clearance, info["clearance"])
        collided |= info["collision"]
        success |= info["is_success"]
        if recorder:
            recorder.record()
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
    return episode, (recorder.result() if recorder else None)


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
             progress: Callable[[int], None] | None = None, env: ArmReachEnv | None = None) -> dict[str, Any]:
    """Run ``controller`` once on every scenario; returns ``{summary, groups, episodes}``.

    ``record_dir`` saves one trajectory PNG per episode. ``progress(i)`` is called after episode i.
    """
    stage = stage or scenarios[0].stage
    own_env = env is None
    env = env or ArmReachEnv(stage=stage, config=env_config or EnvConfig())
    if hasattr(controller, "reset_diagnostics"):
        controller.reset_diagnostics()
    episodes = []
    for i, scenario in enumerate(scenarios):
        episode, trajectory = run_episode(env, controller, scenario, record=record_dir is not None)
        episodes.append(episode)
        if trajectory is not None:
            from shared.viz.scenes import plot_trajectory

            outcome = "success" if episode["success"] else ("collision" if episode["collided"] else "timeout")
            plot_trajectory(trajectory, Path(record_dir) / f"{i:03d}_{scenario.name}.png",
                            title=f"{getattr(controller, 'name', '')} on {scenario.name}: {outcome}, "
                                  f"{episode['steps']} steps, return {episode['return']:.1f}")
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
    return {"summary": summary,
            "groups": {g: summarize(es) for g, es in groups.items()},
            "episodes": episodes}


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
    return "\n".join(lines)


def save_results(results: dict[str, Any], path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(results, indent=1) + "\n")
    return path
