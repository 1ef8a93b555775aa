"""P5: how many reached Move to Waypoint waypoints bring a 0.6 m reach within the 5 cm goal radius."""

import math

START, RADIUS, C = 0.6, 0.05, 0.8


def answer() -> dict:
    # worst case: each waypoint sits c times the current goal distance from the goal, so after k reached
    # waypoints the distance is at most c^k d_0; the smallest k with c^k d_0 < delta
    k = math.ceil(math.log(RADIUS / START) / math.log(C))
    if C ** k * START >= RADIUS:
        k += 1
    return {"decisions": k, "distance_after": C ** k * START, "distance_one_before": C ** (k - 1) * START}


def check() -> dict:
    import numpy as np
    from arl.shared.control.options import OptionsConfig, move_to_waypoint_target

    mine = answer()
    cfg = OptionsConfig()
    assert cfg.waypoint_contraction == C
    ee, goal = np.array([START, 0.0]), np.zeros(2)
    for _ in range(mine["decisions"]):
        ee = move_to_waypoint_target(ee, goal, np.array([1.0, 0.0]), cfg)   # the farthest waypoint allowed
    assert abs(float(np.linalg.norm(ee - goal)) - mine["distance_after"]) < 1e-12
    assert mine["distance_after"] < RADIUS <= mine["distance_one_before"]
    return mine


if __name__ == "__main__":
    print(check())
