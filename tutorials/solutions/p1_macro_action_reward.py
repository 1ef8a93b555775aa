"""P1: the reward of one macro-action, eq. (6), and the discount gamma^tau of the next value."""

REWARDS = (2.0, 1.0, -0.5, 3.0)
GAMMA = 0.99


def answer() -> dict:
    # R = sum_{i=0}^{tau-1} gamma^i r_i = 2 + 0.99 x 1 + 0.99^2 x (-0.5) + 0.99^3 x 3
    r = sum(GAMMA ** i * x for i, x in enumerate(REWARDS))
    return {"R": r, "next_value_discount": GAMMA ** len(REWARDS)}


def check() -> dict:
    from arl.shared.task.reward import smdp_return

    mine = answer()
    assert abs(mine["R"] - smdp_return(REWARDS, GAMMA)) < 1e-12, mine
    assert abs(mine["next_value_discount"] - 0.99 ** 4) < 1e-15
    return mine


if __name__ == "__main__":
    print(check())
