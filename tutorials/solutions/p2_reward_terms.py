"""P2: the seven terms of eq. (8) for one step, with the paper's weights (and w_expl = 0.2)."""

import math

D_PREV, D_CURR, DELTA_GOAL = 0.30, 0.26, 0.05
ACTION, PREV_ACTION = (0.5, 0.3), (0.6, 0.0)
VISITS, W_EXPL = 4, 0.2


def answer() -> dict:
    w_dist, w_prog, w_goal, w_time, w_coll, w_move = 10.0, 30.0, 500.0, 0.1, 100.0, 0.05
    terms = {
        "r_dist": -w_dist * D_CURR,                       # -2.6
        "r_prog": w_prog * (D_PREV - D_CURR),             # +1.2
        "r_goal": w_goal if D_CURR < DELTA_GOAL else 0.0,  # 0: not within 5 cm
        "r_time": -w_time,                                # -0.1
        "r_coll": -w_coll * 0.0,                          # no collision: 1[collision] = 0
        "r_move": -w_move * sum((a - b) ** 2 for a, b in zip(ACTION, PREV_ACTION)),  # -0.05 x 0.1
        "r_expl": W_EXPL / math.sqrt(VISITS),             # +0.1
    }
    return {**terms, "sum": sum(terms.values())}


def check() -> dict:
    from dataclasses import replace

    from arl.shared.task.reward import PAPER, reward_terms, total_reward

    mine = answer()
    theirs = reward_terms(replace(PAPER, w_expl=W_EXPL), d_prev=D_PREV, d_curr=D_CURR, delta_goal=DELTA_GOAL,
                          collided=False, action=list(ACTION), prev_action=list(PREV_ACTION), visits=VISITS)
    for key, value in theirs.items():
        assert abs(mine[key] - value) < 1e-12, (key, mine[key], value)
    assert abs(mine["sum"] - total_reward(theirs)) < 1e-12
    return mine


if __name__ == "__main__":
    print(check())
