"""The env step reproduces recorded episodes: what a user sees does not change when the step gets faster.

``tests/data/reference_steps_2d.npz`` and ``_3d.npz`` hold short episodes
recorded with the step as it was before its optimisation (commit
d2ef4a5; the 2D ones again when its end-effector commands became joint-limit aware): per stage, a few scenarios with moving obstacles (bouncing off the
workspace walls, crossing the arm, a generated level-3 scene), driven by the
greedy controller, by seeded random actions and by random joint-rate
commands, ~100 control steps each, under explicit :class:`EnvConfig` values
(stored beside them, so a change of the config defaults does not change what
is replayed). Each step records the observation, the reward and its seven
terms, clearance, collision, success, termination and truncation, the goal
distance, the link points (the picture) and the link distances (the MPC's rows).

The test replays the recorded actions (and joint-rate commands) and compares:

* exactly: collision, success, termination, truncation and the episode length;
* to 1e-9 (absolute): every float64 figure. Not exactly, because the optimised
  step computes the same formulas with other rounding: the closed-form damped
  least squares rounds differently from LAPACK's solve, and OpenBLAS's dot
  (behind ``np.linalg.norm`` and ``@``) fuses multiply-adds where plain float
  arithmetic does not; so the joints drift by ~1e-15 from the first step on;
* observations (float32) to one float32 rounding step: a float64 value that
  moved by 1e-15 can round to the neighbouring float32. The recorded extended
  layout is a prefix of today's (the joint configuration and the time left
  come after it).

Re-record only when the numbers are meant to change:
``python tests/test_env_reference.py --record``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from arl.shared.task.env import REWARD_TERMS, ArmReachEnv, EnvConfig
from arl.shared.task.reward import RewardConfig
from arl.shared.task.scenario import ObstacleSpec, Scenario
from arl.shared.task.suites import sample_scenario

DATA = Path(__file__).parent / "data"
STEPS = 100
FLOAT_FIELDS = ("reward", "terms", "clearance", "goal_distance", "links", "distances")
EXACT_FIELDS = ("collision", "success", "terminated", "truncated")


def _reward(w_expl: float) -> RewardConfig:
    return RewardConfig(w_dist=1.0, w_prog=30.0, w_goal=500.0, w_time=0.1, w_coll=500.0, w_move=0.05,
                        w_expl=w_expl, expl_cell=0.1)


def _config(extended: bool, terminate: bool, w_expl: float = 0.0) -> EnvConfig:
    """Every field given: a change of EnvConfig's defaults must not change the replay."""
    return EnvConfig(speed_limit=0.5, delta_goal=0.05, terminate_on_collision=terminate, max_steps=STEPS,
                     extended_obs=extended, difficulty=2, reward=_reward(w_expl), world={})


def _scenarios(stage: str) -> dict[str, Scenario]:
    if stage == "2d":
        bounce = Scenario("bounce", "2d", (0.2, -0.7), start_joints=(0.3, 1.0, 0.8),
                          obstacles=(ObstacleSpec((0.9, 0.9), 0.08, (0.2, -0.15)),
                                     ObstacleSpec((-0.9, 0.6), 0.07, (0.15, 0.2)),
                                     ObstacleSpec((1.1, -0.9), 0.09, (0.25, 0.1))))
        crossing = Scenario("crossing", "2d", (0.9, -0.3), start_joints=(1.8, 0.8, 0.6),
                            obstacles=(ObstacleSpec((0.3, 1.1), 0.1, (0.0, -0.25)),
                                       ObstacleSpec((0.2, -0.8), 0.06, (0.1, 0.2))))
        stretch = Scenario("stretch", "2d", (1.25, -0.2), start_joints=(0.3, 1.0, 0.8),
                           obstacles=(ObstacleSpec((1.0, 0.9), 0.08, (0.0, -0.2)),))
    else:
        bounce = Scenario("bounce", "3d", (0.5, 0.2, 0.5),
                          obstacles=(ObstacleSpec((0.7, 0.5, 0.9), 0.08, (0.1, -0.15, 0.05)),
                                     ObstacleSpec((-0.2, 0.6, 0.4), 0.07, (0.15, 0.1, -0.1)),
                                     ObstacleSpec((0.85, -0.6, 0.3), 0.09, (0.2, 0.1, 0.1))))
        crossing = Scenario("crossing", "3d", (0.4, -0.5, 0.4), start_joints=(1.2, 0.5, 0.0, -1.5, 0.0, 0.6, 0.0),
                            obstacles=(ObstacleSpec((0.55, 0.2, 0.85), 0.1, (0.0, -0.05, -0.2)),
                                       ObstacleSpec((0.3, -0.5, 0.9), 0.07, (0.05, 0.05, -0.2))))
        stretch = Scenario("stretch", "3d", (0.95, 0.3, 0.9),
                           obstacles=(ObstacleSpec((0.7, 0.6, 0.8), 0.08, (0.0, -0.2, 0.0)),))
    generated = sample_scenario(stage, 3, np.random.default_rng(5), name="level3")
    return {"bounce": bounce, "crossing": crossing, "stretch": stretch, "level3": generated}


def cases(stage: str) -> list[dict]:
    """(scenario, driver, config) of every recorded episode; both observation layouts appear."""
    s = _scenarios(stage)
    return [
        {"name": "bounce-greedy", "scenario": s["bounce"], "driver": "greedy-moving-goal",
         "config": _config(False, False, 0.3)},
        {"name": "bounce-random", "scenario": s["bounce"], "driver": "random", "config": _config(True, False)},
        {"name": "crossing-greedy", "scenario": s["crossing"], "driver": "greedy", "config": _config(True, True)},
        {"name": "crossing-random", "scenario": s["crossing"], "driver": "random", "config": _config(False, False)},
        {"name": "stretch-greedy", "scenario": s["stretch"], "driver": "greedy", "config": _config(False, False)},
        {"name": "level3-greedy", "scenario": s["level3"], "driver": "greedy", "config": _config(False, True, 0.3)},
        {"name": "level3-joint-rates", "scenario": s["level3"], "driver": "joint_rates",
         "config": _config(True, False)},
    ]


def run_episode(stage: str, scenario: Scenario, config: EnvConfig, driver: str,
                replay: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """One episode of up to STEPS steps; replays the ``action``, ``qdot`` and ``goal`` of ``replay`` when given.

    ``greedy-moving-goal`` moves the goal every 10 steps (as ``arl bench env`` does) so the arm keeps moving.
    """
    env = ArmReachEnv(stage, config)
    obs, info = env.reset(seed=0, options={"scenario": scenario})
    rng = np.random.default_rng(1)
    controller = None
    if driver.startswith("greedy") and replay is None:
        from arl.shared.control.baselines import GreedyController

        controller = GreedyController(env.dim)
        controller.reset(env)
    rec: dict[str, list] = {k: [] for k in ("action", "qdot", "goal", "obs", *FLOAT_FIELDS, *EXACT_FIELDS)}
    rec["obs"].append(obs)
    rec["clearance"].append(info["clearance"])
    rec["goal_distance"].append(info["goal_distance"])
    rec["links"].append(env.world.link_points().ravel())
    rec["distances"].append(env.world.link_distances().distance)
    for t in range(STEPS):
        qdot = np.zeros(env.world.n_joints)
        if replay is not None:
            env.goal = replay["goal"][t].copy()
            action = replay["action"][t]
            if driver == "joint_rates":
                qdot = replay["qdot"][t]
                env.command_joint_rates(qdot)
        elif driver.startswith("greedy"):
            if driver == "greedy-moving-goal" and t % 10 == 9:
                env.goal = np.asarray(scenario.goal) + rng.uniform(-0.3, 0.3, env.dim)
            action = np.asarray(controller.act(obs, info), dtype=float)
        elif driver == "random":
            action = rng.uniform(-1.0, 1.0, env.dim)
        else:
            qdot = rng.uniform(-0.5, 0.5, env.world.n_joints) * env.world.joint_rate_limits
            action = env.action_from_command(env.world.ee_jacobian() @ qdot)
            env.command_joint_rates(qdot)
        rec["goal"].append(env.goal.copy())
        obs, reward, terminated, truncated, info = env.step(action)
        rec["action"].append(action)
        rec["qdot"].append(qdot)
        rec["obs"].append(obs)
        rec["reward"].append(reward)
        rec["terms"].append([info[k] for k in REWARD_TERMS])
        rec["clearance"].append(info["clearance"])
        rec["goal_distance"].append(info["goal_distance"])
        rec["links"].append(env.world.link_points().ravel())
        rec["distances"].append(env.world.link_distances().distance)
        rec["collision"].append(info["collision"])
        rec["success"].append(info["is_success"])
        rec["terminated"].append(terminated)
        rec["truncated"].append(truncated)
        if terminated or truncated:
            break
    env.close()
    out = {k: np.asarray(v) for k, v in rec.items()}
    out["obs"] = out["obs"].astype(np.float32)
    return out


def record(stage: str) -> Path:
    """Write ``tests/data/reference_steps_<stage>.npz`` from the current implementation."""
    arrays = {}
    for case in cases(stage):
        ep = run_episode(stage, case["scenario"], case["config"], case["driver"])
        for key, value in ep.items():
            arrays[f"{case['name']}/{key}"] = value
        arrays[f"{case['name']}/scenario"] = np.array(json.dumps(case["scenario"].to_dict()))
        arrays[f"{case['name']}/config"] = np.array(json.dumps(case["config"].to_dict()))
        arrays[f"{case['name']}/driver"] = np.array(case["driver"])
    DATA.mkdir(exist_ok=True)
    path = DATA / f"reference_steps_{stage}.npz"
    np.savez_compressed(path, **arrays)
    return path


def _scenario(raw: dict) -> Scenario:
    """The stored scenario as it was (not validated: ``stretch`` aims beyond the reach on purpose)."""
    ws = raw.get("workspace")
    return Scenario(raw["name"], raw["stage"], tuple(raw["goal"]), seed=raw["seed"],
                    start_joints=tuple(raw["start_joints"]) if "start_joints" in raw else None,
                    workspace_low=tuple(ws["low"]) if ws else None, workspace_high=tuple(ws["high"]) if ws else None,
                    obstacles=tuple(ObstacleSpec(tuple(o["position"]), o["radius"], tuple(o["velocity"]))
                                    for o in raw["obstacles"]),
                    max_steps=raw["max_steps"])


def _load(stage: str) -> tuple[dict, list[str]]:
    ref = np.load(DATA / f"reference_steps_{stage}.npz")
    names = sorted({key.split("/")[0] for key in ref.files})
    return ref, names


def _one_float32_step(new: np.ndarray, ref: np.ndarray) -> bool:
    return bool(np.all((new == ref) | (new == np.nextafter(ref, np.float32(np.inf)))
                       | (new == np.nextafter(ref, np.float32(-np.inf)))))


@pytest.mark.parametrize("stage", ["2d", "3d"])
def test_optimised_step_reproduces_the_recorded_episodes(stage):
    ref, names = _load(stage)
    assert len(names) == len(cases(stage))
    for name in names:
        scenario = _scenario(json.loads(str(ref[f"{name}/scenario"])))
        config = EnvConfig.from_dict(json.loads(str(ref[f"{name}/config"])))
        new = run_episode(stage, scenario, config, str(ref[f"{name}/driver"]),
                          replay={k: ref[f"{name}/{k}"] for k in ("action", "qdot", "goal")})
        for key in EXACT_FIELDS:
            np.testing.assert_array_equal(new[key], ref[f"{name}/{key}"], err_msg=f"{stage} {name}: {key}")
        for key in FLOAT_FIELDS:
            np.testing.assert_allclose(new[key], ref[f"{name}/{key}"], rtol=0, atol=1e-9,
                                       err_msg=f"{stage} {name}: {key}")
        # the recorded layout is a prefix of today's extended one (the joint configuration and the time left
        # were appended after it: tests/test_env.py checks them)
        recorded = ref[f"{name}/obs"]
        assert _one_float32_step(new["obs"][:, :recorded.shape[1]], recorded), f"{stage} {name}: observations"


def test_reference_episodes_see_what_they_should():
    """The recordings are worth replaying: collisions, wall bounces and both layouts occur."""
    for stage in ("2d", "3d"):
        ref, names = _load(stage)
        assert any(ref[f"{n}/collision"].any() for n in names), stage
        paper, extended_before = 6 * int(stage[0]) + 3, 13 * int(stage[0]) + 6
        widths = {ref[f"{n}/obs"].shape[1] for n in names}
        assert paper in widths and len(widths) == 2 and max(widths) >= extended_before
        assert sum(ref[f"{n}/action"].shape[0] for n in names) >= 4 * STEPS


if __name__ == "__main__":
    if "--record" not in sys.argv:
        raise SystemExit("usage: python tests/test_env_reference.py --record  (overwrites tests/data/)")
    for stage_name in ("2d", "3d"):
        print(record(stage_name))
