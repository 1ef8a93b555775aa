"""P3: GAE across an episode end, eqs. (3)-(4), by the backward recursion."""

REWARDS = (1.0, 1.0, 1.0, 1.0)
VALUES = (2.0, 2.0, 2.0, 2.0)
DONES = (0.0, 1.0, 0.0, 0.0)   # the episode ends after step 1
LAST_VALUE, GAMMA, LAM = 2.0, 0.9, 0.5


def gae_by_hand(dones) -> list[float]:
    advantages, following = [0.0] * 4, 0.0
    for t in reversed(range(4)):
        v_next = LAST_VALUE if t == 3 else VALUES[t + 1]
        keep = 1.0 - dones[t]
        delta = REWARDS[t] + GAMMA * v_next * keep - VALUES[t]     # eq. (4), no bootstrap across the end
        following = delta + GAMMA * LAM * keep * following         # eq. (3), the trace cut at the end
        advantages[t] = following
    return advantages


def answer() -> dict:
    with_end, without_end = gae_by_hand(DONES), gae_by_hand((0.0, 0.0, 0.0, 0.0))
    changed = [t for t in range(4) if abs(with_end[t] - without_end[t]) > 1e-12]
    return {"advantages": with_end, "without_the_end": without_end, "changed": changed}


def check() -> dict:
    import numpy as np
    from arl.shared.rl.ppo import gae

    mine = answer()
    theirs, _ = gae(np.array(REWARDS), np.array(VALUES), np.array(DONES), np.array(LAST_VALUE), GAMMA, LAM)
    assert np.allclose(mine["advantages"], theirs, atol=1e-12), (mine, theirs)
    # without the end only the steps before it change: A_1 (its bootstrap) and A_0 (its trace)
    assert mine["changed"] == [0, 1], mine["changed"]
    return mine


if __name__ == "__main__":
    print(check())
